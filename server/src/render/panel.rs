//! The right 450 × 600 part of a frame: the status of the episode — step and limit, τ, the
//! rule set, the outcome, both entities' position, altitude and speed, the radar track and
//! its ζ, the last reward and its terms — with an altitude bar and an altitude-over-time plot.

use super::canvas::{Canvas, Color, PixelRect};
use super::draw::{convex_polygon, polyline, Point};
use super::font::{draw_text, draw_text_right, text_width, Face, TextStyle};
use super::map_view::outcome_color;
use super::scene::{EntityView, Scene};
use super::theme::{
    BOUNDARY_BAND, DESTROYED, FRAME_HEIGHT, HEADING, MAP_SIZE, OUTLINE, PANEL_BG, PANEL_RULE,
    PANEL_WIDTH, SEARCHING, STATION, TEXT, TEXT_DIM, TRACKED, UCAV,
};
use explorer_model::{DEPTH, H_MAX, H_MIN};

/// The panel's rectangle in the frame.
pub const PANEL_RECT: PixelRect =
    PixelRect::new(MAP_SIZE as i32, 0, PANEL_WIDTH as i32, FRAME_HEIGHT as i32);

/// Left edge of the panel's text, frame px.
const LEFT: f32 = MAP_SIZE as f32 + 18.0;
/// Right edge of the panel's text columns, frame px (the altitude bar lies beyond).
const RIGHT: f32 = MAP_SIZE as f32 + 382.0;

/// Where the step number starts (x, baseline), frame px: nothing else is drawn in the box
/// of its digits, so a test can find them there.
pub const STEP_VALUE_ORIGIN: (f32, f32) = (LEFT, 106.0);
/// The style of the step number.
pub const STEP_VALUE_STYLE: TextStyle = TextStyle::new(Face::Bold, 26.0, TEXT);

const TITLE: TextStyle = TextStyle::new(Face::Bold, 20.0, TEXT);
const SUBTITLE: TextStyle = TextStyle::new(Face::Book, 12.0, TEXT_DIM);
const LABEL: TextStyle = TextStyle::new(Face::Bold, 11.0, HEADING);
const BODY: TextStyle = TextStyle::new(Face::Book, 13.0, TEXT);
const DIM: TextStyle = TextStyle::new(Face::Book, 13.0, TEXT_DIM);
const STRONG: TextStyle = TextStyle::new(Face::Bold, 15.0, TEXT);

fn with_color(style: TextStyle, color: Color) -> TextStyle {
    TextStyle { color, ..style }
}

/// Draws the status panel of `scene` into [`PANEL_RECT`] of `canvas`.
pub fn draw_panel(canvas: &mut Canvas, scene: &Scene) {
    canvas.set_clip(PANEL_RECT);
    canvas.fill_rect(PANEL_RECT, PANEL_BG);
    canvas.fill_rect(
        PixelRect::new(PANEL_RECT.x, 0, 1, PANEL_RECT.height),
        PANEL_RULE,
    );
    draw_header(canvas, scene);
    draw_progress(canvas, scene);
    draw_entities(canvas, scene, 152.0);
    draw_radar(canvas, scene, 244.0);
    draw_reward(canvas, scene, 372.0);
    draw_altitude_plot(
        canvas,
        scene,
        PixelRect::new(LEFT as i32, 462, (RIGHT - LEFT) as i32, 118),
    );
    draw_altitude_bar(canvas, scene);
    canvas.reset_clip();
}

fn rule(canvas: &mut Canvas, y: i32) {
    canvas.fill_rect(
        PixelRect::new(LEFT as i32, y, (RIGHT - LEFT) as i32, 1),
        PANEL_RULE,
    );
}

/// Title, level and τ, rule set, caption.
fn draw_header(canvas: &mut Canvas, scene: &Scene) {
    draw_text(canvas, TITLE, LEFT, 30.0, "EXPLORER");
    let level = scene
        .level
        .map_or_else(|| "custom".to_owned(), |l| l.to_string());
    let right = format!("{level} · τ = {} s", trim_float(scene.tau));
    draw_text_right(canvas, with_color(STRONG, HEADING), RIGHT, 30.0, &right);
    let located = match scene.located_after {
        0 => "off".to_owned(),
        n => format!("{n} det."),
    };
    let rules = format!(
        "rules {} · collision {} · located {located}",
        scene.rules.name(),
        scene.collision_sampling.name()
    );
    draw_text(canvas, SUBTITLE, LEFT, 49.0, &rules);
    if let Some(caption) = &scene.caption {
        let style = with_color(SUBTITLE, TEXT);
        draw_text(
            canvas,
            style,
            LEFT,
            64.0,
            &fit(style, caption, RIGHT - LEFT),
        );
    }
}

/// Step / limit, flight time, outcome badge and a progress bar.
fn draw_progress(canvas: &mut Canvas, scene: &Scene) {
    draw_text(canvas, LABEL, LEFT, 80.0, "STEP");
    draw_text(canvas, LABEL, LEFT + 150.0, 80.0, "FLIGHT TIME");
    draw_text(canvas, LABEL, LEFT + 262.0, 80.0, "OUTCOME");
    let (x, baseline) = STEP_VALUE_ORIGIN;
    let end = draw_text(
        canvas,
        STEP_VALUE_STYLE,
        x,
        baseline,
        &scene.step.to_string(),
    );
    draw_text(
        canvas,
        DIM,
        end + 8.0,
        baseline,
        &format!("/ {}", scene.step_limit),
    );
    let time = f64::from(scene.step) * scene.tau;
    draw_text(
        canvas,
        with_color(STRONG, TEXT),
        LEFT + 150.0,
        baseline - 2.0,
        &format!("{time:.1} s"),
    );
    let (text, color) = match scene.outcome {
        Some(o) => (o.name().to_uppercase(), outcome_color(o)),
        None => ("RUNNING".to_owned(), SEARCHING),
    };
    let badge = TextStyle::new(Face::Bold, 13.0, color);
    let w = text_width(badge, &text);
    let bx = (LEFT + 262.0) as i32;
    canvas.fill_rect(
        PixelRect::new(bx, 87, w as i32 + 16, 22),
        color.with_alpha(40),
    );
    canvas.fill_rect(PixelRect::new(bx, 87, 3, 22), color);
    draw_text(canvas, badge, bx as f32 + 10.0, 103.0, &text);

    let bar = PixelRect::new(LEFT as i32, 116, (RIGHT - LEFT) as i32, 4);
    canvas.fill_rect(bar, PANEL_RULE);
    let frac = if scene.step_limit > 0 {
        (f64::from(scene.step) / f64::from(scene.step_limit)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let done = PixelRect::new(
        bar.x,
        bar.y,
        (f64::from(bar.width) * frac).round() as i32,
        4,
    );
    canvas.fill_rect(done, HEADING);
}

/// The table of both entities: x, y, h, speed, climb.
fn draw_entities(canvas: &mut Canvas, scene: &Scene, top: f32) {
    rule(canvas, top as i32 - 18);
    let columns = [
        LEFT + 140.0,
        LEFT + 200.0,
        LEFT + 260.0,
        LEFT + 316.0,
        RIGHT,
    ];
    let heads = ["x km", "y km", "h km", "v m/s", "climb"];
    for (x, h) in columns.iter().zip(heads) {
        draw_text_right(canvas, LABEL, *x, top, h);
    }
    draw_text(canvas, LABEL, LEFT, top, "TRUTH");
    let row = |canvas: &mut Canvas, y: f32, name: &str, e: &EntityView, color: Color| {
        canvas.fill_rect(PixelRect::new(LEFT as i32, y as i32 - 10, 4, 12), color);
        draw_text(canvas, with_color(BODY, color), LEFT + 10.0, y, name);
        let values = [
            format!("{:.3}", e.position.x),
            format!("{:.3}", e.position.y),
            format!("{:.3}", e.position.h),
            format!("{:.1}", e.speed * 1000.0),
            format!("{:+.1}", e.climb_rate * 1000.0 + 0.0),
        ];
        for (x, v) in columns.iter().zip(values) {
            draw_text_right(canvas, BODY, *x, y, &v);
        }
    };
    row(canvas, top + 20.0, "UCAV", &scene.ucav, UCAV);
    row(canvas, top + 40.0, "station", &scene.station, STATION);
    let line = format!(
        "distance {:.3} km · radar ρmax {} km",
        scene.distance,
        trim_float(scene.rho_max)
    );
    draw_text(canvas, DIM, LEFT, top + 62.0, &line);
}

/// The UCAV radar: tracked or searching, ζ, the estimate and its error, detections; and
/// whether the station's radar sees the UCAV.
fn draw_radar(canvas: &mut Canvas, scene: &Scene, top: f32) {
    rule(canvas, top as i32 - 18);
    draw_text(canvas, LABEL, LEFT, top, "UCAV RADAR");
    let (state, color) = if scene.tracked() {
        ("TRACKED", TRACKED)
    } else {
        ("SEARCHING", SEARCHING)
    };
    let big = TextStyle::new(Face::Bold, 18.0, color);
    let end = draw_text(canvas, big, LEFT, top + 26.0, state);
    let zeta = scene
        .track
        .map_or_else(|| "ζ  —".to_owned(), |t| format!("ζ = {:.4}", t.zeta));
    draw_text(
        canvas,
        with_color(STRONG, color),
        end + 18.0,
        top + 25.0,
        &zeta,
    );
    let detected = if scene.detected {
        "detected"
    } else {
        "not detected"
    };
    draw_text_right(
        canvas,
        with_color(DIM, if scene.detected { TRACKED } else { TEXT_DIM }),
        RIGHT,
        top + 25.0,
        detected,
    );
    match scene.track {
        Some(t) => {
            let e = t.estimate;
            let est = format!("estimate  x {:.3}  y {:.3}  h {:.3}", e.x, e.y, e.h);
            draw_text(canvas, BODY, LEFT, top + 48.0, &est);
            let err = format!("estimate error {:.3} km", t.error);
            draw_text(canvas, DIM, LEFT, top + 66.0, &err);
        }
        None => {
            draw_text(
                canvas,
                DIM,
                LEFT,
                top + 48.0,
                "no track: the observation is own state only",
            );
        }
    }
    let det = format!("detection steps {}", scene.detection_steps);
    draw_text_right(canvas, DIM, RIGHT, top + 66.0, &det);
    let (seen, seen_color) = if scene.station_detects {
        ("station radar sees the UCAV", STATION)
    } else {
        ("station radar: UCAV not seen", TEXT_DIM)
    };
    draw_text(canvas, with_color(DIM, seen_color), LEFT, top + 86.0, seen);
}

/// The last reward R_t, its three terms (Eq. 21–23) and the return so far.
fn draw_reward(canvas: &mut Canvas, scene: &Scene, top: f32) {
    rule(canvas, top as i32 - 18);
    draw_text(canvas, LABEL, LEFT, top, "LAST REWARD");
    let r = scene.reward;
    let total = r.total();
    let color = if total < 0.0 { DESTROYED } else { TRACKED };
    draw_text(
        canvas,
        TextStyle::new(Face::Bold, 18.0, color),
        LEFT,
        top + 26.0,
        &format!("R = {:+.4}", total + 0.0),
    );
    let ret = format!("return Σ {:+.2}", scene.total_return + 0.0);
    draw_text_right(canvas, STRONG, RIGHT, top + 25.0, &ret);
    // Adding 0.0 turns the boundary term's −0 (a sum of negated zeros) into 0.
    let terms = format!(
        "esR {:+.3}   trR {:+.3}   saR {:+.0}",
        r.boundary + 0.0,
        r.tracking + 0.0,
        r.sacrifice + 0.0
    );
    draw_text(canvas, BODY, LEFT, top + 48.0, &terms);
}

/// Altitude (0.5–8 km) against steps (0–limit) of both entities.
fn draw_altitude_plot(canvas: &mut Canvas, scene: &Scene, area: PixelRect) {
    rule(canvas, area.y - 24);
    draw_text(
        canvas,
        LABEL,
        LEFT,
        area.y as f32 - 6.0,
        "ALTITUDE OVER TIME",
    );
    draw_text_right(
        canvas,
        with_color(LABEL, TEXT_DIM),
        RIGHT,
        area.y as f32 - 6.0,
        &format!(
            "h {}–{} km · steps 0–{}",
            trim_float(H_MIN),
            trim_float(H_MAX),
            scene.step_limit
        ),
    );
    canvas.fill_rect(area, Color::hex(0x0e1520));
    for km in [2.0, 4.0, 6.0, 8.0] {
        let y = plot_y(area, km) as i32;
        canvas.fill_rect(PixelRect::new(area.x, y, area.width, 1), PANEL_RULE);
    }
    let limit = f64::from(scene.step_limit.max(1));
    let x_of = |step: u32| area.x as f32 + (f64::from(step) / limit) as f32 * area.width as f32;
    let station: Vec<Point> = scene
        .trail
        .iter()
        .map(|s| (x_of(s.step), plot_y(area, s.station.h)))
        .collect();
    let ucav: Vec<Point> = scene
        .trail
        .iter()
        .map(|s| (x_of(s.step), plot_y(area, s.ucav.h)))
        .collect();
    polyline(canvas, &station, 1.5, STATION);
    polyline(canvas, &ucav, 1.5, UCAV);
}

fn plot_y(area: PixelRect, h: f64) -> f32 {
    let frac = ((h - H_MIN) / DEPTH).clamp(0.0, 1.0) as f32;
    area.y as f32 + (1.0 - frac) * (area.height - 1) as f32 + 0.5
}

/// A vertical bar of the altitude band with both entities' altitudes and the estimate's.
fn draw_altitude_bar(canvas: &mut Canvas, scene: &Scene) {
    let bar = PixelRect::new(MAP_SIZE as i32 + 404, 134, 10, 446);
    canvas.fill_rect(bar, PANEL_RULE);
    // Eq. 21's band at the floor and the ceiling.
    let band = ((scene.boundary_band / DEPTH) * f64::from(bar.height))
        .round()
        .max(1.0) as i32;
    canvas.fill_rect(PixelRect::new(bar.x, bar.y, bar.width, band), BOUNDARY_BAND);
    canvas.fill_rect(
        PixelRect::new(bar.x, bar.y + bar.height - band, bar.width, band),
        BOUNDARY_BAND,
    );
    let y_of = |h: f64| plot_y(bar, h);
    let tick = TextStyle::new(Face::Book, 10.0, TEXT_DIM);
    for km in 1..=8 {
        let y = y_of(f64::from(km)) as i32;
        canvas.fill_rect(PixelRect::new(bar.x + bar.width, y, 4, 1), TEXT_DIM);
        if km % 2 == 0 {
            draw_text(
                canvas,
                tick,
                (bar.x + bar.width + 6) as f32,
                y as f32 + 4.0,
                &km.to_string(),
            );
        }
    }
    draw_text(
        canvas,
        LABEL,
        (bar.x - 6) as f32,
        (bar.y - 8) as f32,
        "h km",
    );
    let marker = |canvas: &mut Canvas, h: f64, color: Color, hollow: bool| {
        let y = y_of(h);
        let x = bar.x as f32 - 1.0;
        let tri = [(x, y), (x - 10.0, y - 6.0), (x - 10.0, y + 6.0)];
        convex_polygon(canvas, &tri, if hollow { OUTLINE } else { color });
        if hollow {
            polyline(canvas, &[tri[0], tri[1], tri[2], tri[0]], 1.5, color);
        }
        canvas.fill_rect(PixelRect::new(bar.x, y as i32, bar.width, 2), color);
    };
    if let Some(t) = scene.track {
        marker(canvas, t.estimate.h, TRACKED, true);
    }
    marker(canvas, scene.station.position.h, STATION, false);
    marker(canvas, scene.ucav.position.h, UCAV, false);
}

/// `text`, cut and ended with "…" if it is wider than `width` px.
fn fit(style: TextStyle, text: &str, width: f32) -> String {
    if text_width(style, text) <= width {
        return text.to_owned();
    }
    let mut cut: String = text.to_owned();
    while !cut.is_empty() && text_width(style, &cut) + text_width(style, "…") > width {
        cut.pop();
    }
    cut.push('…');
    cut
}

/// `1` for 1.0, `0.1` for 0.1: a parameter as a person writes it.
fn trim_float(v: f64) -> String {
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_text_is_cut_to_fit() {
        let style = SUBTITLE;
        assert_eq!(fit(style, "short", 300.0), "short");
        let long = "x".repeat(200);
        let cut = fit(style, &long, 300.0);
        assert!(cut.ends_with('…'));
        assert!(text_width(style, &cut) <= 300.0);
        assert!(cut.chars().count() > 30);
    }

    #[test]
    fn parameters_print_as_written() {
        assert_eq!(trim_float(1.0), "1");
        assert_eq!(trim_float(0.1), "0.1");
        assert_eq!(trim_float(0.25), "0.25");
        assert_eq!(trim_float(3.0), "3");
    }
}
