//! An RGBA pixel buffer with source-over blending and a clip rectangle: the surface every
//! drawing routine of the renderer paints on.

use serde::{Deserialize, Serialize};

/// An sRGB colour with straight (non-premultiplied) alpha.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Color {
    /// Red, 0..=255.
    pub r: u8,
    /// Green, 0..=255.
    pub g: u8,
    /// Blue, 0..=255.
    pub b: u8,
    /// Opacity, 0 (transparent) ..= 255 (opaque).
    pub a: u8,
}

impl Color {
    /// An opaque colour from `0xRRGGBB`.
    pub const fn hex(rgb: u32) -> Color {
        Color {
            r: (rgb >> 16) as u8,
            g: (rgb >> 8) as u8,
            b: rgb as u8,
            a: 255,
        }
    }

    /// The same colour with opacity `a`.
    pub const fn with_alpha(self, a: u8) -> Color {
        Color { a, ..self }
    }

    /// `[r, g, b, a]`.
    pub const fn to_array(self) -> [u8; 4] {
        [self.r, self.g, self.b, self.a]
    }

    /// The opaque colour `t` of the way from `self` to `other` (t in [0, 1]).
    pub fn mix(self, other: Color, t: f32) -> Color {
        let t = t.clamp(0.0, 1.0);
        let lerp = |a: u8, b: u8| (f32::from(a) + (f32::from(b) - f32::from(a)) * t).round() as u8;
        Color {
            r: lerp(self.r, other.r),
            g: lerp(self.g, other.g),
            b: lerp(self.b, other.b),
            a: 255,
        }
    }
}

/// An axis-aligned rectangle of whole pixels: columns `x..x + width`, rows `y..y + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelRect {
    /// Left column.
    pub x: i32,
    /// Top row.
    pub y: i32,
    /// Width, px.
    pub width: i32,
    /// Height, px.
    pub height: i32,
}

impl PixelRect {
    /// The rectangle with top-left corner (`x`, `y`) and the given size.
    pub const fn new(x: i32, y: i32, width: i32, height: i32) -> PixelRect {
        PixelRect {
            x,
            y,
            width,
            height,
        }
    }

    /// The overlap of two rectangles (empty, width or height 0, when they do not meet).
    pub fn intersect(self, other: PixelRect) -> PixelRect {
        let x0 = self.x.max(other.x);
        let y0 = self.y.max(other.y);
        let x1 = (self.x + self.width).min(other.x + other.width);
        let y1 = (self.y + self.height).min(other.y + other.height);
        PixelRect::new(x0, y0, (x1 - x0).max(0), (y1 - y0).max(0))
    }

    /// Whether pixel (`x`, `y`) lies inside.
    pub fn contains(self, x: i32, y: i32) -> bool {
        x >= self.x && x < self.x + self.width && y >= self.y && y < self.y + self.height
    }
}

/// A `width × height` RGBA image, rows top to bottom, 4 bytes a pixel. Drawing blends with
/// source-over and touches only pixels inside the clip rectangle.
#[derive(Clone, PartialEq, Eq)]
pub struct Canvas {
    width: u32,
    height: u32,
    data: Vec<u8>,
    clip: PixelRect,
}

impl std::fmt::Debug for Canvas {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Canvas")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("clip", &self.clip)
            .finish_non_exhaustive()
    }
}

impl Canvas {
    /// A canvas filled with `background`.
    pub fn new(width: u32, height: u32, background: Color) -> Canvas {
        let data = background
            .to_array()
            .repeat(width as usize * height as usize);
        Canvas {
            width,
            height,
            data,
            clip: PixelRect::new(0, 0, width as i32, height as i32),
        }
    }

    /// Width, px.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height, px.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The RGBA bytes, rows top to bottom.
    pub fn as_rgba(&self) -> &[u8] {
        &self.data
    }

    /// The RGBA bytes, rows top to bottom.
    pub fn into_rgba(self) -> Vec<u8> {
        self.data
    }

    /// The colour of pixel (`x`, `y`); `None` outside the canvas.
    pub fn pixel(&self, x: i32, y: i32) -> Option<Color> {
        let i = self.index(x, y)?;
        let p = &self.data[i..i + 4];
        Some(Color {
            r: p[0],
            g: p[1],
            b: p[2],
            a: p[3],
        })
    }

    /// The bytes of a rectangle (clipped to the canvas), RGBA rows top to bottom.
    pub fn region(&self, rect: PixelRect) -> Vec<u8> {
        let r = rect.intersect(self.bounds());
        let mut out = Vec::with_capacity((r.width * r.height * 4) as usize);
        for y in r.y..r.y + r.height {
            let start = (y as usize * self.width as usize + r.x as usize) * 4;
            out.extend_from_slice(&self.data[start..start + r.width as usize * 4]);
        }
        out
    }

    /// The whole canvas as a rectangle.
    pub fn bounds(&self) -> PixelRect {
        PixelRect::new(0, 0, self.width as i32, self.height as i32)
    }

    /// Restricts drawing to `rect` (within the canvas) until the next call.
    pub fn set_clip(&mut self, rect: PixelRect) {
        self.clip = rect.intersect(self.bounds());
    }

    /// Lets drawing reach the whole canvas again.
    pub fn reset_clip(&mut self) {
        self.clip = self.bounds();
    }

    /// The clip rectangle in force.
    pub fn clip(&self) -> PixelRect {
        self.clip
    }

    /// Blends `color` over pixel (`x`, `y`) with extra opacity `coverage` in [0, 1] (the
    /// fraction of the pixel a shape covers); outside the clip nothing happens.
    pub fn blend(&mut self, x: i32, y: i32, color: Color, coverage: f32) {
        if !self.clip.contains(x, y) {
            return;
        }
        let alpha = f32::from(color.a) / 255.0 * coverage.clamp(0.0, 1.0);
        if alpha <= 0.0 {
            return;
        }
        let i = (y as usize * self.width as usize + x as usize) * 4;
        let p = &mut self.data[i..i + 4];
        if alpha >= 1.0 {
            p.copy_from_slice(&color.to_array());
            return;
        }
        let src = [color.r, color.g, color.b];
        for (dst, s) in p[..3].iter_mut().zip(src) {
            let d = f32::from(*dst);
            *dst = (d + (f32::from(s) - d) * alpha).round() as u8;
        }
        let da = f32::from(p[3]) / 255.0;
        p[3] = ((alpha + da * (1.0 - alpha)) * 255.0).round() as u8;
    }

    /// Paints `rect` (clipped) with `color`, blending when it is translucent.
    pub fn fill_rect(&mut self, rect: PixelRect, color: Color) {
        let r = rect.intersect(self.clip);
        if color.a == 255 {
            let px = color.to_array();
            for y in r.y..r.y + r.height {
                let start = (y as usize * self.width as usize + r.x as usize) * 4;
                for p in self.data[start..start + r.width as usize * 4].chunks_exact_mut(4) {
                    p.copy_from_slice(&px);
                }
            }
        } else {
            for y in r.y..r.y + r.height {
                for x in r.x..r.x + r.width {
                    self.blend(x, y, color, 1.0);
                }
            }
        }
    }

    fn index(&self, x: i32, y: i32) -> Option<usize> {
        (x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height)
            .then(|| (y as usize * self.width as usize + x as usize) * 4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BLACK: Color = Color::hex(0x000000);
    const WHITE: Color = Color::hex(0xffffff);

    #[test]
    fn a_new_canvas_is_filled_with_its_background() {
        let c = Canvas::new(3, 2, Color::hex(0x102030));
        assert_eq!(c.as_rgba().len(), 3 * 2 * 4);
        assert_eq!(c.pixel(2, 1), Some(Color::hex(0x102030)));
        assert_eq!(c.pixel(3, 0), None);
        assert_eq!(c.pixel(-1, 0), None);
    }

    #[test]
    fn blending_half_white_over_black_gives_mid_grey() {
        let mut c = Canvas::new(2, 1, BLACK);
        c.blend(0, 0, WHITE, 0.5);
        c.blend(1, 0, WHITE.with_alpha(128), 1.0);
        // 255 * 0.5 = 127.5 rounds to 128; 255 * 128/255 = 128.
        assert_eq!(c.pixel(0, 0), Some(Color::hex(0x808080)));
        assert_eq!(c.pixel(1, 0), Some(Color::hex(0x808080)));
    }

    #[test]
    fn drawing_outside_the_clip_changes_nothing() {
        let mut c = Canvas::new(4, 4, BLACK);
        c.set_clip(PixelRect::new(0, 0, 2, 4));
        c.fill_rect(PixelRect::new(0, 0, 4, 4), WHITE);
        assert_eq!(c.pixel(1, 3), Some(WHITE));
        assert_eq!(c.pixel(2, 0), Some(BLACK));
        c.reset_clip();
        c.blend(3, 3, WHITE, 1.0);
        assert_eq!(c.pixel(3, 3), Some(WHITE));
    }
}
