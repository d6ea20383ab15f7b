//! The display of an episode, drawn without a window: frames laid out as the paper's Fig. 1
//! (a 600 × 600 top-view map at 1 px = 25 m beside a 450-wide status panel, 1050 × 600 in
//! all), PNG stills and animated GIFs of whole episodes. Pure Rust drawing with an embedded
//! DejaVu Sans Mono; like [`explorer_model`], it knows nothing of tokio, tonic or protobuf.
//!
//! - [`Scene`]: what one frame shows, taken from an [`explorer_model::Episode`] and its
//!   [`TrajectoryRecorder`].
//! - [`render`], [`render_rgba`], [`render_png`]: one frame.
//! - [`EpisodeGif`]: collects an episode's states as it runs and writes at most 200 of them,
//!   evenly spaced, as an animated GIF; [`record_baseline`] films a baseline episode.

mod canvas;
mod draw;
mod error;
mod font;
mod frame;
mod gif;
mod history;
mod map_view;
mod palette;
mod panel;
mod png;
mod recording;
mod scene;
mod theme;

pub use self::canvas::{Canvas, Color, PixelRect};
pub use self::error::RenderError;
pub use self::frame::{render, render_rgba};
pub use self::gif::{EpisodeGif, GifOptions};
pub use self::history::{Sample, TrajectoryRecorder};
pub use self::map_view::MAP_RECT;
pub use self::panel::PANEL_RECT;
pub use self::png::{encode_png, render_png};
pub use self::recording::{record_baseline, record_baseline_to_file, Recording};
pub use self::scene::{EntityView, Scene, TrackView};
pub use self::theme::{
    km_to_px, map_to_pixel, FRAME_HEIGHT, FRAME_WIDTH, MAP_SIZE, METRES_PER_PIXEL, PANEL_WIDTH,
};

/// The colours that tests and other drawers of the same scene (the web page) need to match.
pub mod colors {
    pub use super::theme::{
        DESTROYED, MAP_BG, PANEL_BG, SEARCHING, STATION, TIMEOUT, TRACKED, TRAIL_TRACKED, UCAV,
        UCAV_TRAIL,
    };
}

#[cfg(test)]
mod tests;
