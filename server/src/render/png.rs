//! PNG encoding of a frame, for the `Render` RPC and `render_mode="rgb_array"` clients.

use super::canvas::Canvas;
use super::frame::render;
use super::scene::Scene;

/// `canvas` as an 8-bit RGBA PNG.
pub fn encode_png(canvas: &Canvas) -> Vec<u8> {
    let mut out = Vec::new();
    let mut encoder = ::png::Encoder::new(&mut out, canvas.width(), canvas.height());
    encoder.set_color(::png::ColorType::Rgba);
    encoder.set_depth(::png::BitDepth::Eight);
    encoder.set_compression(::png::Compression::Fast);
    // Writing a well-formed image into memory has no way to fail: the dimensions are
    // non-zero and the buffer matches them.
    let mut writer = encoder
        .write_header()
        .expect("a PNG header of a non-empty canvas encodes");
    writer
        .write_image_data(canvas.as_rgba())
        .expect("RGBA data of the canvas's own size encodes");
    writer.finish().expect("the PNG stream closes");
    out
}

/// Draws `scene` and encodes it as a PNG.
pub fn render_png(scene: &Scene) -> Vec<u8> {
    encode_png(&render(scene))
}
