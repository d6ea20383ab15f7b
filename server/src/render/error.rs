//! The renderer's one error type: what can go wrong writing a recording.

use thiserror::Error;

use explorer_model::SimError;

/// Everything rendering and recording can fail with.
#[derive(Debug, Error)]
pub enum RenderError {
    /// GIF options outside their range.
    #[error("GIF option `{field}` = {value} is out of range: allowed {allowed}")]
    InvalidOption {
        /// The option's field name in [`crate::render::GifOptions`].
        field: &'static str,
        /// The rejected value, as text.
        value: String,
        /// The allowed range, as text.
        allowed: &'static str,
    },
    /// A canvas of another size than the GIF's frames.
    #[error("a {width} x {height} canvas cannot be a frame: allowed {want_width} x {want_height}")]
    CanvasSize {
        /// The canvas's width, px.
        width: u32,
        /// The canvas's height, px.
        height: u32,
        /// The frames' width, px.
        want_width: u32,
        /// The frames' height, px.
        want_height: u32,
    },
    /// Writing the output failed.
    #[error("cannot write the recording: {0}")]
    Io(#[from] std::io::Error),
    /// The GIF encoder refused a frame.
    #[error("cannot encode the GIF: {0}")]
    Gif(#[from] ::gif::EncodingError),
    /// The model refused the episode.
    #[error(transparent)]
    Sim(#[from] SimError),
}
