//! Filming a baseline episode: play it exactly as the benchmark does (same seeds, so the same
//! trajectory) and write its GIF.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use super::error::RenderError;
use super::gif::{EpisodeGif, GifOptions};
use super::history::TrajectoryRecorder;
use explorer_model::policy::PolicyKind;
use explorer_model::{play_baseline_with, EpisodeSummary, Params};

/// What a recording produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recording {
    /// The episode's summary (identical to the benchmark's for the same seed and index).
    pub summary: EpisodeSummary,
    /// Frames in the GIF.
    pub frames: u32,
    /// Size of the GIF, bytes.
    pub bytes: u64,
}

/// Plays episode `index` of baseline `kind` with base seed `seed` and writes its GIF to
/// `writer`, with a caption naming the policy, the seed and the episode.
pub fn record_baseline<W: Write>(
    params: &Params,
    kind: PolicyKind,
    seed: u64,
    index: u64,
    writer: W,
    options: GifOptions,
) -> Result<(Recording, W), RenderError> {
    let mut gif = EpisodeGif::new(options)?
        .with_caption(format!("{kind} policy · seed {seed} · episode {index}"));
    let mut history = TrajectoryRecorder::with_capacity(params.step_limit);
    let summary = play_baseline_with(params, kind, seed, index, |episode| {
        history.record(episode);
        gif.offer(episode, &history);
    })?;
    let (counted, frames) = gif.write(CountingWriter::new(writer))?;
    let bytes = counted.written;
    let mut writer = counted.inner;
    writer.flush()?;
    Ok((
        Recording {
            summary,
            frames,
            bytes,
        },
        writer,
    ))
}

/// [`record_baseline`] into the file `path` (created or truncated).
pub fn record_baseline_to_file(
    params: &Params,
    kind: PolicyKind,
    seed: u64,
    index: u64,
    path: &Path,
    options: GifOptions,
) -> Result<Recording, RenderError> {
    let file = BufWriter::new(File::create(path)?);
    let (recording, file) = record_baseline(params, kind, seed, index, file, options)?;
    file.into_inner()
        .map_err(|e| RenderError::Io(e.into_error()))?;
    Ok(recording)
}

/// A writer that counts the bytes through it.
struct CountingWriter<W> {
    inner: W,
    written: u64,
}

impl<W> CountingWriter<W> {
    fn new(inner: W) -> Self {
        CountingWriter { inner, written: 0 }
    }
}

impl<W: Write> Write for CountingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.written += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}
