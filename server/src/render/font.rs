//! The embedded typeface — DejaVu Sans Mono, Book and Bold (Bitstream Vera licence, see
//! `fonts/LICENSE`) — and text drawing on a [`Canvas`]. A monospaced face keeps the status
//! panel's columns of numbers aligned without any layout engine.

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};

use super::canvas::Canvas;
use super::canvas::Color;

static BOOK_TTF: &[u8] = include_bytes!("fonts/DejaVuSansMono.ttf");
static BOLD_TTF: &[u8] = include_bytes!("fonts/DejaVuSansMono-Bold.ttf");

/// A weight of the embedded typeface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Face {
    /// DejaVu Sans Mono Book.
    Book,
    /// DejaVu Sans Mono Bold.
    Bold,
}

/// One run of text: face, size and colour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TextStyle {
    /// Weight.
    pub face: Face,
    /// Em size, px.
    pub size: f32,
    /// Colour.
    pub color: Color,
}

impl TextStyle {
    /// A style of `face` at `size` px in `color`.
    pub const fn new(face: Face, size: f32, color: Color) -> TextStyle {
        TextStyle { face, size, color }
    }
}

fn font(face: Face) -> &'static FontRef<'static> {
    static BOOK: OnceLock<FontRef<'static>> = OnceLock::new();
    static BOLD: OnceLock<FontRef<'static>> = OnceLock::new();
    let (cell, bytes) = match face {
        Face::Book => (&BOOK, BOOK_TTF),
        Face::Bold => (&BOLD, BOLD_TTF),
    };
    cell.get_or_init(|| {
        FontRef::try_from_slice(bytes).expect("the embedded DejaVu Sans Mono font parses")
    })
}

/// Width of `text` set in `style`, px.
pub fn text_width(style: TextStyle, text: &str) -> f32 {
    let font = font(style.face).as_scaled(PxScale::from(style.size));
    text.chars().map(|c| font.h_advance(font.glyph_id(c))).sum()
}

/// Draws `text` in `style` starting at `x` on the baseline `baseline` (rounded to a whole
/// row so that identical text at the same place gives identical pixels); returns the x where
/// the next character would start.
pub fn draw_text(canvas: &mut Canvas, style: TextStyle, x: f32, baseline: f32, text: &str) -> f32 {
    let face = font(style.face);
    let scale = PxScale::from(style.size);
    let scaled = face.as_scaled(scale);
    let baseline = baseline.round();
    let mut pen = x;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        let glyph = id.with_scale_and_position(scale, point(pen, baseline));
        if let Some(outlined) = face.outline_glyph(glyph) {
            let bounds = outlined.px_bounds();
            let (left, top) = (bounds.min.x as i32, bounds.min.y as i32);
            outlined.draw(|gx, gy, cov| {
                // Light text on a dark ground looks thin when coverage is blended linearly
                // in sRGB; a mild boost restores the face's weight.
                canvas.blend(
                    left + gx as i32,
                    top + gy as i32,
                    style.color,
                    cov.powf(0.8),
                );
            });
        }
        pen += scaled.h_advance(id);
    }
    pen
}

/// Draws `text` so that it ends at `right`; returns where it starts.
pub fn draw_text_right(
    canvas: &mut Canvas,
    style: TextStyle,
    right: f32,
    baseline: f32,
    text: &str,
) -> f32 {
    let x = right - text_width(style, text);
    draw_text(canvas, style, x, baseline, text);
    x
}

/// Draws `text` centred on `centre`.
pub fn draw_text_centred(
    canvas: &mut Canvas,
    style: TextStyle,
    centre: f32,
    baseline: f32,
    text: &str,
) {
    let x = centre - text_width(style, text) / 2.0;
    draw_text(canvas, style, x, baseline, text);
}

#[cfg(test)]
mod tests {
    use super::*;

    const BG: Color = Color::hex(0x000000);
    const INK: Color = Color::hex(0xffffff);

    #[test]
    fn both_faces_parse_and_cover_the_panel_symbols() {
        for face in [Face::Book, Face::Bold] {
            let f = font(face);
            for c in "τζΣ·×−0123456789km/s".chars() {
                assert_ne!(f.glyph_id(c).0, 0, "{face:?} lacks {c:?}");
            }
        }
    }

    #[test]
    fn monospaced_text_widths_add_up() {
        let style = TextStyle::new(Face::Book, 14.0, INK);
        let one = text_width(style, "0");
        assert!(one > 7.0 && one < 10.0, "advance {one}");
        assert!((text_width(style, "0123456789") - 10.0 * one).abs() < 1e-3);
    }

    #[test]
    fn text_leaves_ink_where_it_is_drawn_and_nowhere_else() {
        let mut c = Canvas::new(100, 30, BG);
        let style = TextStyle::new(Face::Bold, 16.0, INK);
        let end = draw_text(&mut c, style, 10.0, 20.0, "88");
        assert!(end > 10.0 + 2.0 * 8.0);
        let inked = |x0: i32, x1: i32| {
            (x0..x1).any(|x| (0..30).any(|y| c.pixel(x, y).is_some_and(|p| p.r > 128)))
        };
        assert!(inked(10, 30));
        assert!(!inked(0, 9));
        assert!(!inked(40, 100));
    }

    #[test]
    fn different_text_gives_different_pixels() {
        let style = TextStyle::new(Face::Book, 14.0, INK);
        let draw = |s: &str| {
            let mut c = Canvas::new(60, 20, BG);
            draw_text(&mut c, style, 2.0, 15.0, s);
            c
        };
        assert_eq!(draw("123"), draw("123"));
        assert_ne!(draw("123"), draw("124"));
    }
}
