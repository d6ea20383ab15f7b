//! The left 600 × 600 part of a frame: the top view of the 15 × 15 km task region at
//! 1 px = 25 m (Sec. III-A), with both trajectories, the station, the UCAV's 3 km radar circle
//! (solid green while it tracks, dashed grey while it searches), the track's estimate, and
//! each entity's altitude beside its marker.

use super::canvas::{Canvas, Color, PixelRect};
use super::draw::{convex_polygon, dashed_line, disc, polyline, ring, Point};
use super::font::{draw_text, draw_text_centred, text_width, Face, TextStyle};
use super::scene::Scene;
use super::theme::{
    km_to_px, map_to_pixel, BOUNDARY_BAND, DESTROYED, GRID, GRID_MAJOR, MAP_BG, MAP_SIZE, OUTLINE,
    SEARCHING, STATION, STATION_RANGE, TEXT_DIM, TIMEOUT, TRACKED, TRAIL_TRACKED, UCAV, UCAV_TRAIL,
};
use explorer_model::{MapPoint, Outcome, HALF_WIDTH};

/// The map's rectangle in the frame.
pub const MAP_RECT: PixelRect = PixelRect::new(0, 0, MAP_SIZE as i32, MAP_SIZE as i32);

/// Smallest radius a marker is drawn with, px (Table 1's bodies are under 3 px).
const MIN_MARKER_RADIUS: f32 = 4.0;

fn pixel(p: MapPoint) -> Point {
    map_to_pixel(p.x, p.y)
}

/// Draws the map of `scene` into [`MAP_RECT`] of `canvas`.
pub fn draw_map(canvas: &mut Canvas, scene: &Scene) {
    canvas.set_clip(MAP_RECT);
    canvas.fill_rect(MAP_RECT, MAP_BG);
    draw_boundary_band(canvas, scene.boundary_band);
    draw_grid(canvas);
    draw_station_range(canvas, scene);
    draw_trails(canvas, scene);
    draw_radar(canvas, scene);
    // The banner and the legend go under the markers, so that they never hide them.
    draw_outcome_banner(canvas, scene);
    draw_legend(canvas, scene);
    draw_station(canvas, scene);
    draw_ucav(canvas, scene);
    canvas.reset_clip();
}

/// Eq. 21's band: within l = V_max τ of an edge the boundary penalty is non-zero.
fn draw_boundary_band(canvas: &mut Canvas, band_km: f64) {
    let w = km_to_px(band_km).round().max(1.0) as i32;
    let s = MAP_SIZE as i32;
    for r in [
        PixelRect::new(0, 0, s, w),
        PixelRect::new(0, s - w, s, w),
        PixelRect::new(0, 0, w, s),
        PixelRect::new(s - w, 0, w, s),
    ] {
        canvas.fill_rect(r, BOUNDARY_BAND);
    }
}

/// A line every km, brighter through the pole and at ±5 km, labelled along two edges.
fn draw_grid(canvas: &mut Canvas) {
    let label = TextStyle::new(Face::Book, 10.0, TEXT_DIM);
    let s = MAP_SIZE as i32;
    let half = HALF_WIDTH.floor() as i32;
    for km in -half..=half {
        let color = if km % 5 == 0 { GRID_MAJOR } else { GRID };
        let (px, py) = map_to_pixel(f64::from(km), f64::from(km));
        canvas.fill_rect(PixelRect::new(px as i32, 0, 1, s), color);
        canvas.fill_rect(PixelRect::new(0, py as i32, s, 1), color);
        if km % 5 == 0 {
            let text = format!("{km}");
            draw_text_centred(canvas, label, px, s as f32 - 6.0, &text);
            draw_text(canvas, label, 4.0, py - 3.0, &text);
        }
    }
}

/// One line along the top: what each mark means, and the scale.
fn draw_legend(canvas: &mut Canvas, scene: &Scene) {
    let style = TextStyle::new(Face::Book, 10.0, TEXT_DIM);
    canvas.fill_rect(
        PixelRect::new(0, 0, MAP_SIZE as i32, 17),
        OUTLINE.with_alpha(170),
    );
    let y = 8.5;
    let mut x = 8.0;
    let label = |canvas: &mut Canvas, x: &mut f32, text: &str| {
        *x = draw_text(canvas, style, *x + 5.0, 12.0, text) + 12.0;
    };
    disc(canvas, (x + 3.0, y), 3.5, UCAV);
    x += 6.0;
    label(canvas, &mut x, "UCAV");
    convex_polygon(
        canvas,
        &[
            (x + 4.0, y - 4.5),
            (x + 8.5, y),
            (x + 4.0, y + 4.5),
            (x - 0.5, y),
        ],
        STATION,
    );
    x += 8.0;
    label(canvas, &mut x, "station");
    polyline(canvas, &[(x, y), (x + 14.0, y)], 1.6, UCAV_TRAIL);
    x += 14.0;
    label(canvas, &mut x, "searching");
    polyline(canvas, &[(x, y), (x + 14.0, y)], 1.6, TRAIL_TRACKED);
    x += 14.0;
    label(canvas, &mut x, "tracked");
    ring(canvas, (x + 5.0, y), 4.5, 1.2, None, TRACKED);
    x += 10.0;
    let radar = format!("radar {} km", scene.rho_max);
    label(canvas, &mut x, &radar);
    let note = "grid 1 km · 1 px = 25 m";
    let w = text_width(style, note);
    draw_text(canvas, style, MAP_SIZE as f32 - w - 8.0, 12.0, note);
}

/// The station's own search radar: it sees the UCAV within ρ_max ξ^¼ (ξ depends on aspect),
/// so the circle is the range against a broadside UCAV.
fn draw_station_range(canvas: &mut Canvas, scene: &Scene) {
    let color = if scene.station_detects {
        STATION.with_alpha(150)
    } else {
        STATION_RANGE
    };
    ring(
        canvas,
        pixel(scene.station.position),
        km_to_px(scene.rho_max),
        1.0,
        Some((3.0, 5.0)),
        color,
    );
}

/// Both trajectories; the UCAV's is green where its radar held a track.
fn draw_trails(canvas: &mut Canvas, scene: &Scene) {
    let station: Vec<Point> = scene.trail.iter().map(|s| pixel(s.station)).collect();
    if station.windows(2).any(|w| w[0] != w[1]) {
        polyline(canvas, &station, 1.5, STATION.with_alpha(160));
    }
    // Runs of equal `tracked`; consecutive runs share their boundary point so that the trail
    // stays connected.
    let trail = &scene.trail;
    let mut runs = Vec::new();
    let mut start = 0;
    while start + 1 < trail.len() {
        let tracked = trail[start + 1].tracked;
        let mut end = start + 1;
        while end + 1 < trail.len() && trail[end + 1].tracked == tracked {
            end += 1;
        }
        runs.push((start, end, tracked));
        start = end;
    }
    // Each run costs about the area of its bounding box. An ordinary trail has a few runs; a
    // trail whose track flickers on every step across the whole map would have thousands of
    // canvas-sized ones, so only the newest runs within the budget are drawn.
    let area = |&(start, end, _): &(usize, usize, bool)| {
        let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for s in &trail[start..=end] {
            let (x, y) = pixel(s.ucav);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        f64::from((x1 - x0 + 4.0).clamp(0.0, MAP_SIZE as f32))
            * f64::from((y1 - y0 + 4.0).clamp(0.0, MAP_SIZE as f32))
    };
    let mut spent = 0.0;
    let first = runs
        .iter()
        .rposition(|run| {
            spent += area(run);
            spent > TRAIL_PIXEL_BUDGET
        })
        .map_or(0, |i| i + 1);
    for &(start, end, tracked) in &runs[first..] {
        let points: Vec<Point> = trail[start..=end].iter().map(|s| pixel(s.ucav)).collect();
        let color = if tracked { TRAIL_TRACKED } else { UCAV_TRAIL };
        polyline(canvas, &points, 1.6, color);
    }
}

/// The most pixels (bounding-box area, summed over the trail's runs) drawn for the UCAV's
/// trail: 40 map-sized boxes.
const TRAIL_PIXEL_BUDGET: f64 = 40.0 * (MAP_SIZE as f64) * (MAP_SIZE as f64);

/// The UCAV radar's ρ_max circle, and while it tracks: the estimate, a dashed line to it and
/// a circle of radius ζ·(estimated distance), the size of the ranging error of docs/model.md Sec. 5.
fn draw_radar(canvas: &mut Canvas, scene: &Scene) {
    let centre = pixel(scene.ucav.position);
    let radius = km_to_px(scene.rho_max);
    if scene.detected {
        disc(canvas, centre, radius, TRACKED.with_alpha(18));
    }
    match scene.track {
        Some(track) => {
            ring(canvas, centre, radius, 1.6, None, TRACKED);
            let est = pixel(track.estimate);
            dashed_line(canvas, centre, est, 1.0, 4.0, 4.0, TRACKED.with_alpha(170));
            let own = scene.ucav.position;
            let d = own.displacement_to(track.estimate);
            let est_distance = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            ring(
                canvas,
                est,
                km_to_px(est_distance * track.zeta).max(3.0),
                1.0,
                None,
                TRACKED.with_alpha(140),
            );
            let arm = 5.0;
            for (dx, dy) in [(arm, arm), (arm, -arm)] {
                let a = (est.0 - dx, est.1 - dy);
                let b = (est.0 + dx, est.1 + dy);
                polyline(canvas, &[a, b], 3.5, OUTLINE);
                polyline(canvas, &[a, b], 1.8, TRACKED);
            }
        }
        None => ring(canvas, centre, radius, 1.4, Some((6.0, 5.0)), SEARCHING),
    }
}

/// The station: an amber diamond the size of its body, with its altitude.
fn draw_station(canvas: &mut Canvas, scene: &Scene) {
    let (x, y) = pixel(scene.station.position);
    let r = km_to_px(scene.station.body_radius).max(MIN_MARKER_RADIUS) + 1.5;
    let diamond = |r: f32| [(x, y - r), (x + r, y), (x, y + r), (x - r, y)];
    convex_polygon(canvas, &diamond(r + 2.0), OUTLINE);
    convex_polygon(canvas, &diamond(r), STATION);
    altitude_label(canvas, (x, y), r, scene.station.position.h, STATION, false);
}

/// The UCAV: a cyan disc the size of its body with a heading tick, and its altitude. Drawn
/// last, so the pixel at its position always has its colour.
fn draw_ucav(canvas: &mut Canvas, scene: &Scene) {
    let c = pixel(scene.ucav.position);
    let r = km_to_px(scene.ucav.body_radius).max(MIN_MARKER_RADIUS);
    let [vx, vy, _] = scene.ucav.velocity;
    let horizontal = (vx * vx + vy * vy).sqrt();
    if horizontal > 1e-9 {
        let len = r + 10.0;
        let tip = (
            c.0 + (vx / horizontal) as f32 * len,
            c.1 - (vy / horizontal) as f32 * len,
        );
        polyline(canvas, &[c, tip], 4.0, OUTLINE);
        polyline(canvas, &[c, tip], 2.0, UCAV);
    }
    disc(canvas, c, r + 1.5, OUTLINE);
    disc(canvas, c, r, UCAV);
    altitude_label(canvas, c, r, scene.ucav.position.h, UCAV, true);
}

/// "h 4.25" beside a marker: above it (`above`) or below it, flipped to the left near the
/// right edge, so that the UCAV's and the station's labels do not overlap when they meet.
fn altitude_label(canvas: &mut Canvas, (x, y): Point, r: f32, h: f64, color: Color, above: bool) {
    let style = TextStyle::new(Face::Bold, 11.0, color);
    let text = format!("h {h:.2}");
    let w = text_width(style, &text);
    let left = if x + r + 4.0 + w < MAP_SIZE as f32 - 2.0 {
        x + r + 4.0
    } else {
        x - r - 4.0 - w
    };
    let baseline = if above {
        (y - r - 2.0).max(29.0)
    } else {
        (y + r + 11.0).min(MAP_SIZE as f32 - 3.0)
    };
    let shadow = TextStyle {
        color: OUTLINE,
        ..style
    };
    draw_text(canvas, shadow, left + 1.0, baseline + 1.0, &text);
    draw_text(canvas, style, left, baseline, &text);
}

/// When the episode has ended: a ring at the station for `destroyed`/`located` and a banner.
fn draw_outcome_banner(canvas: &mut Canvas, scene: &Scene) {
    let Some(outcome) = scene.outcome else {
        return;
    };
    let color = outcome_color(outcome);
    if outcome != Outcome::Timeout {
        let at = pixel(scene.station.position);
        ring(canvas, at, 16.0, 3.0, None, color);
        ring(canvas, at, 24.0, 1.5, Some((4.0, 4.0)), color);
    }
    let style = TextStyle::new(Face::Bold, 18.0, color);
    let text = format!("{} at step {}", outcome.name().to_uppercase(), scene.step);
    let w = text_width(style, &text);
    let x = (MAP_SIZE as f32 - w) / 2.0;
    let bx = (x - 12.0) as i32;
    canvas.fill_rect(
        PixelRect::new(bx, 24, (w + 24.0) as i32, 32),
        OUTLINE.with_alpha(210),
    );
    canvas.fill_rect(PixelRect::new(bx, 54, (w + 24.0) as i32, 2), color);
    draw_text(canvas, style, x, 47.0, &text);
}

/// The colour that stands for an outcome, on the map and in the panel.
pub fn outcome_color(outcome: Outcome) -> Color {
    match outcome {
        Outcome::Destroyed => DESTROYED,
        Outcome::Located => TRACKED,
        Outcome::Timeout => TIMEOUT,
    }
}
