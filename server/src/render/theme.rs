//! The display's geometry (Fig. 1: a 600 × 600 map at 1 px = 25 m beside a 450-wide panel)
//! and its colours. The GIF palette is built from these colours, so a new colour belongs
//! here and in [`INKS`].

use super::canvas::Color;
use explorer_model::{HALF_WIDTH, WIDTH};

/// Width of a frame, px (Fig. 1).
pub const FRAME_WIDTH: u32 = 1050;
/// Height of a frame, px (Fig. 1).
pub const FRAME_HEIGHT: u32 = 600;
/// Side of the square top-view map on the left, px.
pub const MAP_SIZE: u32 = 600;
/// Width of the status panel on the right, px.
pub const PANEL_WIDTH: u32 = FRAME_WIDTH - MAP_SIZE;
/// Map scale: metres of ground per pixel (Sec. III-A: 1 : 25).
pub const METRES_PER_PIXEL: f64 = 1000.0 * WIDTH / MAP_SIZE as f64;

/// The frame pixel of map point (`x`, `y`) km: x to the right, y up (north), the map's
/// centre (the pole) at (300, 300).
pub fn map_to_pixel(x: f64, y: f64) -> (f32, f32) {
    let k = 1000.0 / METRES_PER_PIXEL;
    (((x + HALF_WIDTH) * k) as f32, ((HALF_WIDTH - y) * k) as f32)
}

/// A length on the map, km, in pixels.
pub fn km_to_px(km: f64) -> f32 {
    (km * 1000.0 / METRES_PER_PIXEL) as f32
}

/// Map background.
pub const MAP_BG: Color = Color::hex(0x0c1420);
/// The 1 km grid.
pub const GRID: Color = Color::hex(0x18243a);
/// The axes through the pole and the 5 km lines.
pub const GRID_MAJOR: Color = Color::hex(0x24344f);
/// The band along the edges where the boundary penalty (Eq. 21) is non-zero.
pub const BOUNDARY_BAND: Color = Color::hex(0x2a1622);
/// Panel background.
pub const PANEL_BG: Color = Color::hex(0x121a27);
/// Rules and boxes in the panel.
pub const PANEL_RULE: Color = Color::hex(0x2b3b54);
/// Main text.
pub const TEXT: Color = Color::hex(0xe8eef6);
/// Labels and units.
pub const TEXT_DIM: Color = Color::hex(0x8a9bb2);
/// Section headings.
pub const HEADING: Color = Color::hex(0x6fa8dc);
/// The UCAV's marker and its rows in the panel.
pub const UCAV: Color = Color::hex(0x36cfff);
/// The UCAV's trail while it has no track.
pub const UCAV_TRAIL: Color = Color::hex(0x2387b0);
/// The UCAV's trail while its radar tracks the station.
pub const TRAIL_TRACKED: Color = Color::hex(0x7ee0a1);
/// The station's marker and its rows.
pub const STATION: Color = Color::hex(0xffb340);
/// The station radar's range.
pub const STATION_RANGE: Color = Color::hex(0x6b4f27);
/// The UCAV radar's circle and the estimate while a track exists.
pub const TRACKED: Color = Color::hex(0x4fe08c);
/// The UCAV radar's circle while searching.
pub const SEARCHING: Color = Color::hex(0x64779a);
/// Outcome `destroyed` and negative rewards.
pub const DESTROYED: Color = Color::hex(0xff5c5c);
/// Outcome `timeout`.
pub const TIMEOUT: Color = Color::hex(0xe0c050);
/// Dark outlines that lift markers off the trails.
pub const OUTLINE: Color = Color::hex(0x05080d);

/// Every colour the renderer draws with: the GIF palette holds each of them exactly.
pub const INKS: [Color; 21] = [
    MAP_BG,
    PANEL_BG,
    GRID,
    GRID_MAJOR,
    BOUNDARY_BAND,
    PANEL_RULE,
    TEXT,
    TEXT_DIM,
    HEADING,
    UCAV,
    UCAV_TRAIL,
    TRAIL_TRACKED,
    STATION,
    STATION_RANGE,
    TRACKED,
    SEARCHING,
    DESTROYED,
    TIMEOUT,
    OUTLINE,
    Color::hex(0x000000),
    Color::hex(0xffffff),
];

/// The colours drawn anti-aliased over the two backgrounds (text, lines, markers): the
/// palette also holds their blends over [`MAP_BG`] and [`PANEL_BG`].
pub const FOREGROUNDS: [Color; 13] = [
    TEXT,
    TEXT_DIM,
    HEADING,
    UCAV,
    UCAV_TRAIL,
    TRAIL_TRACKED,
    STATION,
    STATION_RANGE,
    TRACKED,
    SEARCHING,
    DESTROYED,
    TIMEOUT,
    OUTLINE,
];

/// The lines that cross the grid often (trails and circles): the palette also holds their
/// blends over [`GRID`].
pub const OVER_GRID: [Color; 5] = [UCAV_TRAIL, TRAIL_TRACKED, STATION_RANGE, TRACKED, SEARCHING];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_map_is_600_px_at_25_m_a_pixel() {
        assert_eq!(METRES_PER_PIXEL, 25.0);
        assert_eq!(map_to_pixel(0.0, 0.0), (300.0, 300.0));
        assert_eq!(map_to_pixel(-7.5, 7.5), (0.0, 0.0));
        assert_eq!(map_to_pixel(7.5, -7.5), (600.0, 600.0));
        assert_eq!(map_to_pixel(1.0, 2.0), (340.0, 220.0));
        assert_eq!(km_to_px(3.0), 120.0);
        assert_eq!(MAP_SIZE + PANEL_WIDTH, 1050);
    }
}
