//! Animated GIFs of episodes. The states of an episode are collected as it runs (small: the
//! trajectory is kept once, not per state); when the GIF is written, at most `max_frames`
//! of them, evenly spaced from the reset to the end, become frames. So a 4000-step D3
//! episode and a 250-step win both play in about ten seconds, the win in more detail. The
//! frames share the theme's fixed palette and, after the first, carry only the rectangle
//! that changed, with unchanged pixels transparent.

use std::io::Write;

use ::gif::{DisposalMethod, Encoder, Frame, Repeat};

use super::error::RenderError;
use super::frame::render;
use super::history::{Sample, TrajectoryRecorder};
use super::palette::{Palette, TRANSPARENT};
use super::scene::Scene;
use super::theme::{FRAME_HEIGHT, FRAME_WIDTH};
use explorer_model::Episode;

/// How an episode GIF is sampled and timed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GifOptions {
    /// Most frames one GIF holds, including the first and the last state (≥ 2).
    /// Default 200.
    pub max_frames: u32,
    /// How long each frame shows, centiseconds (≥ 2: browsers slow shorter delays down).
    /// Default 5.
    pub frame_delay: u16,
    /// How long the last frame shows, centiseconds. Default 300.
    pub final_delay: u16,
}

impl Default for GifOptions {
    fn default() -> Self {
        GifOptions {
            max_frames: 200,
            frame_delay: 5,
            final_delay: 300,
        }
    }
}

impl GifOptions {
    /// Checks the options.
    pub fn validate(&self) -> Result<(), RenderError> {
        if self.max_frames < 2 {
            return Err(RenderError::InvalidOption {
                field: "max_frames",
                value: self.max_frames.to_string(),
                allowed: "an integer >= 2",
            });
        }
        if self.frame_delay < 2 {
            return Err(RenderError::InvalidOption {
                field: "frame_delay",
                value: self.frame_delay.to_string(),
                allowed: "an integer >= 2 (centiseconds)",
            });
        }
        Ok(())
    }

    /// Which of `states` collected states become frames: all of them if they fit, else
    /// `max_frames` evenly spaced ones, always the first and the last; increasing.
    pub fn frame_indices(&self, states: usize) -> Vec<usize> {
        let k = states.min(self.max_frames as usize);
        match k {
            0 => Vec::new(),
            1 => vec![0],
            _ => (0..k)
                .map(|j| (j * (states - 1) + (k - 1) / 2) / (k - 1))
                .collect(),
        }
    }
}

/// The states of one episode, collected for an animated GIF of 1050 × 600 frames.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeGif {
    options: GifOptions,
    caption: Option<String>,
    /// The collected states, in step order, each with an empty trail.
    states: Vec<Scene>,
    /// The trajectory up to the latest state.
    trail: Vec<Sample>,
}

impl EpisodeGif {
    /// An empty collection with `options`.
    pub fn new(options: GifOptions) -> Result<EpisodeGif, RenderError> {
        options.validate()?;
        Ok(EpisodeGif {
            options,
            caption: None,
            states: Vec::new(),
            trail: Vec::new(),
        })
    }

    /// Puts `caption` in the panel's header of every frame.
    pub fn with_caption(mut self, caption: impl Into<String>) -> EpisodeGif {
        self.caption = Some(caption.into());
        self
    }

    /// Collects the episode's current state. Call it after the reset and after every step,
    /// after `history` has recorded the state; like [`TrajectoryRecorder::record`] it
    /// replaces the states of this step and later, so a reset or a restore starts over.
    pub fn offer(&mut self, episode: &Episode, history: &TrajectoryRecorder) {
        let step = episode.steps();
        let keep = self.states.partition_point(|s| s.step < step);
        self.states.truncate(keep);
        let mut scene = Scene::state(episode, history.total_return());
        scene.caption = self.caption.clone();
        self.states.push(scene);
        // Bring the trail in line with the history: drop what the history no longer has
        // (after a reset or a restore), append what is new.
        let samples = history.samples();
        let n = self.trail.len();
        let common = if n > 0 && samples.get(n - 1) == self.trail.last() {
            n
        } else {
            self.trail
                .iter()
                .zip(samples)
                .take_while(|(a, b)| a == b)
                .count()
        };
        self.trail.truncate(common);
        self.trail.extend_from_slice(&samples[common..]);
    }

    /// States collected so far.
    pub fn states(&self) -> usize {
        self.states.len()
    }

    /// The steps of the states that will become frames.
    pub fn frame_steps(&self) -> Vec<u32> {
        self.options
            .frame_indices(self.states.len())
            .into_iter()
            .map(|i| self.states[i].step)
            .collect()
    }

    /// Draws the frames and writes the GIF (looping forever) to `writer`; returns the
    /// writer and the number of frames.
    pub fn write<W: Write>(&self, writer: W) -> Result<(W, u32), RenderError> {
        let mut palette = Palette::display();
        let mut encoder = Encoder::new(
            writer,
            FRAME_WIDTH as u16,
            FRAME_HEIGHT as u16,
            &palette.table(),
        )?;
        encoder.set_repeat(Repeat::Infinite)?;
        let indices = self.options.frame_indices(self.states.len());
        let (mut previous, mut current) = (Vec::new(), Vec::new());
        for (n, &i) in indices.iter().enumerate() {
            let state = &self.states[i];
            let mut scene = state.clone();
            let upto = self.trail.partition_point(|s| s.step <= state.step);
            scene.trail = self.trail[..upto].to_vec();
            palette.index_pixels(render(&scene).as_rgba(), &mut current);
            let frame = if n == 0 {
                full_frame(&current)
            } else {
                delta_frame(&previous, &current, FRAME_WIDTH as usize)
            };
            let delay = if n + 1 == indices.len() {
                self.options.final_delay
            } else {
                self.options.frame_delay
            };
            encoder.write_frame(&Frame { delay, ..frame })?;
            std::mem::swap(&mut previous, &mut current);
        }
        Ok((encoder.into_inner()?, indices.len() as u32))
    }
}

fn full_frame(indices: &[u8]) -> Frame<'static> {
    Frame {
        width: FRAME_WIDTH as u16,
        height: FRAME_HEIGHT as u16,
        buffer: indices.to_vec().into(),
        dispose: DisposalMethod::Keep,
        ..Frame::default()
    }
}

/// The bounding box of the pixels that changed, with the unchanged ones inside it
/// transparent; a single transparent pixel when nothing changed.
fn delta_frame(previous: &[u8], current: &[u8], width: usize) -> Frame<'static> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (y, (prev, cur)) in previous
        .chunks_exact(width)
        .zip(current.chunks_exact(width))
        .enumerate()
    {
        if prev == cur {
            continue;
        }
        let first = prev.iter().zip(cur).position(|(a, b)| a != b).unwrap_or(0);
        let last = width
            - 1
            - prev
                .iter()
                .rev()
                .zip(cur.iter().rev())
                .position(|(a, b)| a != b)
                .unwrap_or(0);
        x0 = x0.min(first);
        x1 = x1.max(last);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 == usize::MAX {
        return Frame {
            width: 1,
            height: 1,
            buffer: vec![TRANSPARENT].into(),
            transparent: Some(TRANSPARENT),
            dispose: DisposalMethod::Keep,
            ..Frame::default()
        };
    }
    let (w, h) = (x1 - x0 + 1, y1 - y0 + 1);
    let mut buffer = Vec::with_capacity(w * h);
    for y in y0..=y1 {
        let row = y * width;
        buffer.extend(
            previous[row + x0..=row + x1]
                .iter()
                .zip(&current[row + x0..=row + x1])
                .map(|(&p, &c)| if p == c { TRANSPARENT } else { c }),
        );
    }
    Frame {
        left: x0 as u16,
        top: y0 as u16,
        width: w as u16,
        height: h as u16,
        buffer: buffer.into(),
        transparent: Some(TRANSPARENT),
        dispose: DisposalMethod::Keep,
        ..Frame::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use explorer_model::{Level, Params, RuleSet};

    #[test]
    fn frames_are_evenly_spaced_within_the_budget() {
        let options = GifOptions::default();
        assert_eq!(options.frame_indices(0), Vec::<usize>::new());
        assert_eq!(options.frame_indices(1), [0]);
        assert_eq!(options.frame_indices(5), [0, 1, 2, 3, 4]);
        let small = GifOptions {
            max_frames: 5,
            ..options
        };
        // 401 states (a D0 timeout) into 5 frames: every 100 steps.
        assert_eq!(small.frame_indices(401), [0, 100, 200, 300, 400]);
        for states in [2usize, 3, 199, 200, 201, 401, 2001, 4001] {
            let f = options.frame_indices(states);
            assert_eq!(f.len(), states.min(200), "{states}");
            assert_eq!((f[0], *f.last().expect("frames")), (0, states - 1));
            assert!(f.windows(2).all(|w| w[0] < w[1]), "{states}: {f:?}");
            // Evenly spaced: gaps differ by at most one state.
            let gaps: Vec<usize> = f.windows(2).map(|w| w[1] - w[0]).collect();
            let (lo, hi) = (gaps.iter().min(), gaps.iter().max());
            assert!(hi.zip(lo).is_some_and(|(h, l)| h - l <= 1), "{states}");
        }
        assert!(GifOptions {
            max_frames: 1,
            ..options
        }
        .validate()
        .is_err());
        assert!(GifOptions {
            frame_delay: 1,
            ..options
        }
        .validate()
        .is_err());
    }

    #[test]
    fn offering_follows_resets_and_repeats() {
        let mut e = Episode::new(Params::for_level(Level::D0, RuleSet::Paper), 4).expect("ok");
        let mut h = TrajectoryRecorder::new();
        let mut gif = EpisodeGif::new(GifOptions::default()).expect("valid");
        h.record(&e);
        gif.offer(&e, &h);
        for _ in 0..3 {
            e.step([0.1, 0.0]).expect("running");
            h.record(&e);
            gif.offer(&e, &h);
        }
        gif.offer(&e, &h);
        assert_eq!(gif.frame_steps(), [0, 1, 2, 3]);
        assert_eq!(gif.trail, h.samples());
        e.reset(Some(5));
        h.record(&e);
        gif.offer(&e, &h);
        assert_eq!(gif.frame_steps(), [0]);
        assert_eq!(gif.trail, h.samples());
    }
}
