//! Episode metrics on the client side (docs/model.md Sec. 10: WR, PMC, MAR of Eq. 24, BHA) and the
//! append-only JSONL files they are written to.

use anyhow::{Context, Result};
use explorer_model::{EpisodeRecorder, EpisodeSummary, Outcome};
use serde::{Deserialize, Serialize};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::checkpoint::write_text_atomic;
use crate::env::Sensed;

/// Follows one episode from its reset to its end: the model's own [`EpisodeRecorder`] fed
/// from the wire, with the episode's seed.
#[derive(Debug, Clone)]
pub struct EpisodeTracker {
    recorder: EpisodeRecorder,
    /// The episode's seed.
    pub seed: u64,
}

impl EpisodeTracker {
    /// A tracker for an episode with `step_limit` that started with `reset`.
    pub fn new(step_limit: u32, seed: u64, reset: &Sensed) -> EpisodeTracker {
        EpisodeTracker {
            recorder: EpisodeRecorder::new(step_limit, reset.detected),
            seed,
        }
    }

    /// Takes one decision: each env step it covers.
    pub fn record(&mut self, s: &Sensed) {
        for m in &s.steps {
            self.recorder
                .record_values(m.reward, m.detected, m.behaviour_angle);
        }
    }

    /// The summary, once the episode ended with `outcome`.
    pub fn finish(&self, outcome: Outcome) -> EpisodeSummary {
        self.recorder.finish(outcome)
    }
}

/// One line of `episodes.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Index in finishing order (training) or in the seed list (evaluation).
    pub episode: u64,
    /// The episode's seed.
    pub seed: u64,
    /// "destroyed", "located" or "timeout".
    pub outcome: String,
    /// Steps.
    pub length: u32,
    /// PMC's event.
    pub located: bool,
    /// Eq. 24's per-episode MAR.
    pub mar: f64,
    /// Mean q/π over the episode (null without truth).
    pub bha: Option<f64>,
    /// Sum of rewards.
    pub total_reward: f64,
    /// Env steps of the run when the episode ended (training only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_steps: Option<u64>,
    /// Exploration σ when the episode ended (training only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
}

impl EpisodeRecord {
    /// The record of a summary.
    pub fn new(episode: u64, seed: u64, s: &EpisodeSummary) -> EpisodeRecord {
        EpisodeRecord {
            episode,
            seed,
            outcome: s.outcome.to_string(),
            length: s.length,
            located: s.located,
            mar: s.mar,
            bha: s.bha.is_finite().then_some(s.bha),
            total_reward: s.total_reward,
            env_steps: None,
            sigma: None,
        }
    }

    /// Whether it ended `destroyed` (a win).
    pub fn won(&self) -> bool {
        self.outcome == Outcome::Destroyed.to_string()
    }
}

/// An append-only JSONL file: each record is serialized first and written with one
/// `write_all` of the whole line to a file opened with O_APPEND, so lines never interleave and
/// a crash can at worst leave one unterminated last line, which [`read_jsonl`] skips.
#[derive(Debug)]
pub struct JsonlWriter {
    file: File,
    path: PathBuf,
}

impl JsonlWriter {
    /// Opens (creating) `path` for appending.
    pub fn append(path: &Path) -> Result<JsonlWriter> {
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .with_context(|| format!("open {}", path.display()))?;
        Ok(JsonlWriter {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Appends one record.
    pub fn write<T: Serialize>(&mut self, record: &T) -> Result<()> {
        let mut line = serde_json::to_vec(record)?;
        line.push(b'\n');
        self.file
            .write_all(&line)
            .with_context(|| format!("append to {}", self.path.display()))
    }
}

/// Reads every complete line of a JSONL file (a torn last line is skipped).
pub fn read_jsonl<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<Vec<T>> {
    let text = fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    complete
        .lines()
        .filter(|l| !l.trim().is_empty())
        .enumerate()
        .map(|(i, l)| {
            serde_json::from_str(l).with_context(|| format!("{}: line {}", path.display(), i + 1))
        })
        .collect()
}

/// Keeps the first `keep` complete lines of a JSONL file (atomically): a resumed run drops
/// what was written after the checkpoint it resumes from.
pub fn truncate_jsonl(path: &Path, keep: usize) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text = fs::read_to_string(path)?;
    let mut out = String::new();
    for line in text
        .split_inclusive('\n')
        .filter(|l| l.ends_with('\n'))
        .take(keep)
    {
        out.push_str(line);
    }
    write_text_atomic(path, &out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torn_last_lines_are_skipped_and_truncation_keeps_a_prefix() {
        let dir = std::env::temp_dir().join(format!("explorer-agent-jsonl-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.jsonl");
        let mut w = JsonlWriter::append(&p).unwrap();
        for i in 0..3u32 {
            w.write(&i).unwrap();
        }
        // A crash in the middle of a line.
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"12").unwrap();
        assert_eq!(read_jsonl::<u32>(&p).unwrap(), vec![0, 1, 2]);
        truncate_jsonl(&p, 2).unwrap();
        assert_eq!(read_jsonl::<u32>(&p).unwrap(), vec![0, 1]);
        let mut w = JsonlWriter::append(&p).unwrap();
        w.write(&9u32).unwrap();
        assert_eq!(read_jsonl::<u32>(&p).unwrap(), vec![0, 1, 9]);
        fs::remove_dir_all(&dir).unwrap();
    }
}

/// serde for an f64 that may be NaN: JSON has no NaN, so it travels as `null` and comes back
/// as NaN (serde_json writes NaN as `null` but refuses to read `null` as an f64).
pub mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes NaN (and ±∞) as `null`.
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            s.serialize_f64(*v)
        } else {
            s.serialize_none()
        }
    }

    /// Reads `null` as NaN.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}
