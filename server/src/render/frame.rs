//! One frame of the display, laid out as the paper's Fig. 1: the 600 × 600 top-view map on
//! the left and the 450-wide status panel on the right, 1050 × 600 in all.

use super::canvas::Canvas;
use super::map_view::draw_map;
use super::panel::draw_panel;
use super::scene::Scene;
use super::theme::{FRAME_HEIGHT, FRAME_WIDTH, MAP_BG};

/// Draws `scene` on a new 1050 × 600 canvas.
pub fn render(scene: &Scene) -> Canvas {
    let mut canvas = Canvas::new(FRAME_WIDTH, FRAME_HEIGHT, MAP_BG);
    draw_map(&mut canvas, scene);
    draw_panel(&mut canvas, scene);
    canvas
}

/// Draws `scene` and returns (width, height, RGBA bytes, rows top to bottom).
pub fn render_rgba(scene: &Scene) -> (u32, u32, Vec<u8>) {
    let canvas = render(scene);
    (canvas.width(), canvas.height(), canvas.into_rgba())
}
