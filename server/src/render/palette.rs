//! The fixed 256-colour palette of episode GIFs. A frame uses only the theme's colours and
//! their anti-aliased blends over the backgrounds, so one palette built from the theme serves
//! every frame of every episode: no per-frame quantization, and frames can be streamed.

use super::canvas::Color;
use super::theme::{FOREGROUNDS, GRID, GRID_MAJOR, INKS, MAP_BG, OVER_GRID, PANEL_BG, TRACKED};

/// The palette index that stands for "unchanged since the previous frame".
pub const TRANSPARENT: u8 = 255;

/// Opacity levels of the blends of each ink over each ground.
const BLEND_LEVELS: [f32; 6] = [0.15, 0.3, 0.45, 0.6, 0.75, 0.9];

/// Colours are looked up by their top 6 bits per channel.
const LUT_BITS: u32 = 6;
const UNKNOWN: u8 = TRANSPARENT;

/// 255 colours (index 255 is [`TRANSPARENT`]) and a lookup table from a colour's top bits to
/// its nearest palette entry, filled as colours are met.
#[derive(Clone)]
pub struct Palette {
    colors: Vec<[u8; 3]>,
    lut: Vec<u8>,
}

impl std::fmt::Debug for Palette {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Palette")
            .field("colors", &self.colors.len())
            .finish_non_exhaustive()
    }
}

fn bucket(c: [u8; 3]) -> usize {
    let s = 8 - LUT_BITS;
    ((usize::from(c[0]) >> s) << (2 * LUT_BITS))
        | ((usize::from(c[1]) >> s) << LUT_BITS)
        | (usize::from(c[2]) >> s)
}

/// Perceptually weighted squared distance (green counts most, blue least).
fn distance(a: [u8; 3], b: [u8; 3]) -> u32 {
    let d = |i: usize| (i32::from(a[i]) - i32::from(b[i])).unsigned_abs();
    2 * d(0) * d(0) + 4 * d(1) * d(1) + 3 * d(2) * d(2)
}

impl Palette {
    /// The palette of the display: every theme colour exactly, its blends over the
    /// backgrounds, the map tinted by a detection, and a coarse colour cube for the rest.
    pub fn display() -> Palette {
        let mut p = Palette {
            colors: Vec::with_capacity(255),
            lut: vec![UNKNOWN; 1 << (3 * LUT_BITS)],
        };
        let rgb = |c: Color| [c.r, c.g, c.b];
        for ink in INKS {
            p.add(rgb(ink));
        }
        for ground in [MAP_BG, GRID, GRID_MAJOR] {
            p.add(rgb(ground.mix(TRACKED, 18.0 / 255.0)));
        }
        for ground in [MAP_BG, PANEL_BG] {
            for ink in FOREGROUNDS {
                for t in BLEND_LEVELS {
                    p.add(rgb(ground.mix(ink, t)));
                }
            }
        }
        for ink in OVER_GRID {
            for t in BLEND_LEVELS {
                p.add(rgb(GRID.mix(ink, t)));
            }
        }
        for r in [0u8, 128, 255] {
            for g in [0u8, 128, 255] {
                for b in [0u8, 128, 255] {
                    p.add([r, g, b]);
                }
            }
        }
        p
    }

    /// Adds `c` unless the palette is full or already has an entry in its bucket; the entry
    /// owns its bucket, so the colour maps back to itself.
    fn add(&mut self, c: [u8; 3]) {
        let b = bucket(c);
        if self.colors.len() >= 255 || self.lut[b] != UNKNOWN {
            return;
        }
        self.lut[b] = self.colors.len() as u8;
        self.colors.push(c);
    }

    /// The GIF colour table: 256 RGB triples, the last one for [`TRANSPARENT`].
    pub fn table(&self) -> Vec<u8> {
        let mut t: Vec<u8> = self.colors.iter().flatten().copied().collect();
        t.resize(256 * 3, 0);
        t
    }

    /// The entry for `c`: the palette entry in its bucket if there is one, else the entry
    /// nearest to the bucket's centre. A pure function of `c`, whatever was looked up before.
    pub fn index_of(&mut self, c: [u8; 3]) -> u8 {
        let b = bucket(c);
        let known = self.lut[b];
        if known != UNKNOWN {
            return known;
        }
        let s = 8 - LUT_BITS;
        let centre = c.map(|v| (v >> s << s) | (1 << (s - 1)));
        let nearest = self
            .colors
            .iter()
            .enumerate()
            .min_by_key(|(_, &p)| distance(p, centre))
            .map_or(0, |(i, _)| i as u8);
        self.lut[b] = nearest;
        nearest
    }

    /// Maps RGBA pixels to palette indices into `out` (cleared first); alpha is ignored,
    /// frames being opaque.
    pub fn index_pixels(&mut self, rgba: &[u8], out: &mut Vec<u8>) {
        out.clear();
        out.extend(
            rgba.chunks_exact(4)
                .map(|p| self.index_of([p[0], p[1], p[2]])),
        );
    }
}

#[cfg(test)]
impl Palette {
    /// Number of colours (at most 255).
    fn len(&self) -> usize {
        self.colors.len()
    }

    /// The colour of entry `index`.
    fn color(&self, index: u8) -> Option<[u8; 3]> {
        self.colors.get(usize::from(index)).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_palette_fits_a_gif_and_keeps_its_last_slot_transparent() {
        let p = Palette::display();
        // Under 255: no colour was dropped for want of room.
        assert!(p.len() < 255 && p.len() > INKS.len(), "{} colours", p.len());
        assert_eq!(p.table().len(), 768);
        assert_eq!(p.color(TRANSPARENT), None);
    }

    #[test]
    fn every_theme_colour_maps_to_itself() {
        let mut p = Palette::display();
        for ink in INKS {
            let i = p.index_of([ink.r, ink.g, ink.b]);
            assert_eq!(p.color(i), Some([ink.r, ink.g, ink.b]), "{ink:?}");
        }
    }

    #[test]
    fn an_unlisted_colour_maps_to_a_near_entry() {
        let mut p = Palette::display();
        let c = [200, 30, 210];
        let i = p.index_of(c);
        let got = p.color(i).expect("an entry");
        assert!(
            distance(got, c) < 2 * 60 * 60 + 4 * 60 * 60 + 3 * 60 * 60,
            "{got:?}"
        );
        // Colours of one bucket share the answer, in whichever order they come.
        let mut q = Palette::display();
        assert_eq!(q.index_of([201, 31, 211]), p.index_of(c));
    }
}
