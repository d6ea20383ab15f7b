//! Tests of whole frames and GIFs: the size of Fig. 1, the UCAV where the model puts it, the
//! step number in the panel, the radar circle's state, PNG and GIF round trips.

use super::colors::{PANEL_BG, SEARCHING, STATION, TRACKED, UCAV};
use super::font::draw_text;
use super::palette::Palette;
use super::panel::{STEP_VALUE_ORIGIN, STEP_VALUE_STYLE};
use super::*;
use explorer_model::policy::PolicyKind;
use explorer_model::{play_baseline_with, Episode, Level, MapPoint, Params, RuleSet};

/// A scene of a real episode of the random baseline after `steps` steps (or its end).
fn scene_after(params: &Params, seed: u64, steps: u32) -> Scene {
    let mut policy = PolicyKind::Random.build(seed);
    let mut episode = Episode::new(params.clone(), seed).expect("valid params");
    let mut history = TrajectoryRecorder::new();
    history.record(&episode);
    while episode.steps() < steps && episode.outcome().is_none() {
        let action = policy.act(&episode.observation(), None);
        episode.step(action).expect("running");
        history.record(&episode);
    }
    Scene::new(&episode, &history)
}

fn d0() -> Params {
    Params::for_level(Level::D0, RuleSet::Paper)
}

/// The frame pixel under map point `p` (the map's right and bottom edges belong to the
/// last column and row).
fn pixel_under(p: MapPoint) -> (i32, i32) {
    let (x, y) = map_to_pixel(p.x, p.y);
    let last = MAP_SIZE as i32 - 1;
    ((x.floor() as i32).min(last), (y.floor() as i32).min(last))
}

#[test]
fn a_frame_is_1050_by_600_like_fig_1() {
    let (w, h, rgba) = render_rgba(&scene_after(&d0(), 1, 10));
    assert_eq!((w, h), (1050, 600));
    assert_eq!(rgba.len(), 1050 * 600 * 4);
    assert_eq!((FRAME_WIDTH, FRAME_HEIGHT), (1050, 600));
    assert_eq!(MAP_RECT, PixelRect::new(0, 0, 600, 600));
    assert_eq!(PANEL_RECT, PixelRect::new(600, 0, 450, 600));
}

#[test]
fn the_pixel_at_the_ucavs_position_has_the_ucav_colour() {
    for (seed, steps) in [(1, 0), (2, 37), (3, 150), (4, 400)] {
        let scene = scene_after(&d0(), seed, steps);
        let canvas = render(&scene);
        let (x, y) = pixel_under(scene.ucav.position);
        assert_eq!(
            canvas.pixel(x, y),
            Some(UCAV),
            "seed {seed} step {}",
            scene.step
        );
        // The station is drawn in its own colour where it is (unless the UCAV sits on it).
        let (sx, sy) = pixel_under(scene.station.position);
        if (sx - x).abs() > 12 || (sy - y).abs() > 12 {
            assert_eq!(canvas.pixel(sx, sy), Some(STATION), "seed {seed}");
        }
    }
}

#[test]
fn the_ucav_is_drawn_where_its_coordinates_say_at_25_m_a_pixel() {
    let mut scene = scene_after(&d0(), 5, 3);
    scene.trail.clear();
    scene.track = None;
    for (x, y) in [
        (1.0125, 2.0125),
        (-7.4875, 7.4875),
        (7.4875, -7.4875),
        (0.0125, 0.0125),
    ] {
        scene.ucav.position = MapPoint { x, y, h: 4.0 };
        scene.station.position = MapPoint {
            x: -x,
            y: -y,
            h: 3.0,
        };
        let canvas = render(&scene);
        // (x + 7.5) / 0.025 and (7.5 − y) / 0.025 land on the centre of this pixel.
        let px = ((x + 7.5) / 0.025).floor() as i32;
        let py = ((7.5 - y) / 0.025).floor() as i32;
        assert_eq!(canvas.pixel(px, py), Some(UCAV), "({x}, {y})");
        // 1 km = 40 px away is map, not UCAV.
        let away = if px > 300 { px - 40 } else { px + 40 };
        assert_ne!(canvas.pixel(away, py), Some(UCAV), "({x}, {y})");
    }
}

/// The ink box of `text` drawn in the step number's style at its place on a blank panel.
fn step_digits(text: &str) -> (Canvas, PixelRect) {
    let mut blank = Canvas::new(FRAME_WIDTH, FRAME_HEIGHT, PANEL_BG);
    let (x, baseline) = STEP_VALUE_ORIGIN;
    draw_text(&mut blank, STEP_VALUE_STYLE, x, baseline, text);
    let inked: Vec<(i32, i32)> = (0..FRAME_HEIGHT as i32)
        .flat_map(|y| (PANEL_RECT.x..FRAME_WIDTH as i32).map(move |x| (x, y)))
        .filter(|&(x, y)| blank.pixel(x, y) != Some(PANEL_BG))
        .collect();
    assert!(!inked.is_empty(), "the digits leave ink");
    let x0 = inked.iter().map(|p| p.0).min().expect("ink");
    let x1 = inked.iter().map(|p| p.0).max().expect("ink");
    let y0 = inked.iter().map(|p| p.1).min().expect("ink");
    let y1 = inked.iter().map(|p| p.1).max().expect("ink");
    // One pixel of margin on each side, which must be blank in the frame too.
    let rect = PixelRect::new(x0 - 1, y0 - 1, x1 - x0 + 3, y1 - y0 + 3);
    (blank, rect)
}

#[test]
fn the_panel_shows_the_step_number() {
    let mut scene = scene_after(&d0(), 6, 123);
    assert_eq!(scene.step, 123);
    let frame = render(&scene);
    let (expected, rect) = step_digits("123");
    assert_eq!(frame.region(rect), expected.region(rect));

    // Another step gives other pixels there, and they are that step's digits.
    scene.step = 124;
    let other = render(&scene);
    assert_ne!(other.region(rect), expected.region(rect));
    let (expected_124, rect_124) = step_digits("124");
    assert_eq!(other.region(rect_124), expected_124.region(rect_124));
}

#[test]
fn the_radar_circle_is_solid_green_when_tracked_and_dashed_grey_when_searching() {
    let mut scene = scene_after(&d0(), 7, 2);
    scene.trail.clear();
    scene.detected = false;
    scene.ucav.position = MapPoint {
        x: 0.0125,
        y: 0.0125,
        h: 4.0,
    };
    scene.station.position = MapPoint {
        x: 2.0,
        y: 1.0,
        h: 4.0,
    };
    // Pixels whose centres lie on the 3 km (120 px) circle around (300.5, 299.5).
    let on_circle: Vec<(i32, i32)> = (0..720)
        .map(|i| {
            let t = (i as f64 / 2.0).to_radians();
            let (x, y) = (300.5 + 120.0 * t.cos(), 299.5 + 120.0 * t.sin());
            (x.floor() as i32, y.floor() as i32)
        })
        .collect();
    let near = |c: Color, target: Color| {
        let d = |a: u8, b: u8| (i32::from(a) - i32::from(b)).abs();
        d(c.r, target.r) + d(c.g, target.g) + d(c.b, target.b) < 60
    };
    let count = |canvas: &Canvas, target: Color| {
        on_circle
            .iter()
            .filter(|&&(x, y)| canvas.pixel(x, y).is_some_and(|c| near(c, target)))
            .count()
    };
    scene.track = None;
    let searching = render(&scene);
    let (grey, green) = (SEARCHING, TRACKED);
    // Dashed: much of the circle, not all of it.
    let n = count(&searching, grey);
    assert!(n > 200 && n < 600, "searching: {n} grey pixels of 720");
    assert_eq!(count(&searching, green), 0);

    scene.track = Some(TrackView {
        estimate: MapPoint {
            x: 2.1,
            y: 0.9,
            h: 4.2,
        },
        zeta: 0.2,
        error: 0.17,
    });
    let tracked = render(&scene);
    let n = count(&tracked, green);
    assert!(n > 650, "tracked: {n} green pixels of 720");
}

#[test]
fn a_png_decodes_to_the_rendered_pixels() {
    let scene = scene_after(&d0(), 8, 60);
    let png = render_png(&scene);
    let decoder = ::png::Decoder::new(std::io::Cursor::new(&png));
    let mut reader = decoder.read_info().expect("a PNG header");
    let mut buf = vec![0; reader.output_buffer_size().expect("a size")];
    let info = reader.next_frame(&mut buf).expect("a frame");
    assert_eq!((info.width, info.height), (1050, 600));
    assert_eq!(info.color_type, ::png::ColorType::Rgba);
    assert_eq!(&buf[..info.buffer_size()], render(&scene).as_rgba());
}

#[test]
fn a_short_episode_gif_decodes_with_the_expected_frames() {
    let mut params = d0();
    params.step_limit = 31;
    let options = GifOptions {
        max_frames: 9,
        frame_delay: 4,
        final_delay: 100,
    };
    let (seed, index) = (11, 2);
    let (recording, bytes) = record_baseline(
        &params,
        PolicyKind::Random,
        seed,
        index,
        Vec::new(),
        options,
    )
    .expect("records");
    assert_eq!(recording.bytes, bytes.len() as u64);
    let length = recording.summary.length;
    // 32 states (the reset and 31 steps) into 9 frames, unless it ended in under 8 steps.
    let expected = (length + 1).min(9);
    if recording.summary.outcome == explorer_model::Outcome::Timeout {
        assert_eq!(expected, 9);
    }
    assert_eq!(recording.frames, expected);

    // The same episode played again gives every state, to compare frames with.
    let mut scenes = Vec::new();
    let mut history = TrajectoryRecorder::new();
    let summary = play_baseline_with(&params, PolicyKind::Random, seed, index, |e| {
        history.record(e);
        scenes.push(
            Scene::new(e, &history)
                .with_caption(format!("random policy · seed {seed} · episode {index}")),
        );
    })
    .expect("plays");
    assert_eq!(summary, recording.summary);
    let picks = options.frame_indices(scenes.len());
    assert_eq!(picks.len() as u32, expected);
    // The middle frame and the last are compared pixel by pixel (each render is slow in
    // debug builds); every frame is counted.
    let checked = [picks.len() / 2, picks.len() - 1];
    let mut palette = Palette::display();
    let mut want = Vec::new();

    let mut decoder = ::gif::DecodeOptions::new()
        .read_info(std::io::Cursor::new(&bytes))
        .expect("a GIF header");
    assert_eq!((decoder.width(), decoder.height()), (1050, 600));
    assert_eq!(
        decoder.global_palette().expect("a global palette"),
        palette.table()
    );
    let mut screen = vec![0u8; 1050 * 600];
    let mut delays = Vec::new();
    while let Some(frame) = decoder.read_next_frame().expect("a frame") {
        let n = delays.len();
        delays.push(frame.delay);
        for row in 0..usize::from(frame.height) {
            for col in 0..usize::from(frame.width) {
                let i = frame.buffer[row * usize::from(frame.width) + col];
                if Some(i) != frame.transparent {
                    let (x, y) = (usize::from(frame.left) + col, usize::from(frame.top) + row);
                    screen[y * 1050 + x] = i;
                }
            }
        }
        if checked.contains(&n) {
            // Composited so far, the frames show state `picks[n]`, through the palette.
            palette.index_pixels(render(&scenes[picks[n]]).as_rgba(), &mut want);
            let differ: Vec<usize> = (0..want.len()).filter(|&i| screen[i] != want[i]).collect();
            assert!(
                differ.is_empty(),
                "frame {n}: {} pixels differ, the first at ({}, {})",
                differ.len(),
                differ[0] % 1050,
                differ[0] / 1050
            );
        }
    }
    assert_eq!(delays.len() as u32, expected);
    assert_eq!(delays.last(), Some(&100));
    assert!(delays[..delays.len() - 1].iter().all(|&d| d == 4));
}

#[test]
fn a_scene_serializes_for_clients_that_draw_it_themselves() {
    let scene = scene_after(&d0(), 9, 5);
    let bytes = postcard::to_allocvec(&scene).expect("serializes");
    let back: Scene = postcard::from_bytes(&bytes).expect("deserializes");
    assert_eq!(back, scene);
    let json: serde_json::Value = serde_json::to_value(&scene).expect("serializes");
    assert_eq!(json["step"], 5);
    assert_eq!(json["rules"], "paper");
    assert_eq!(json["trail"].as_array().map(Vec::len), Some(6));
    assert!(json["ucav"]["position"]["h"].is_f64());
}
