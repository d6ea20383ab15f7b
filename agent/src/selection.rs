//! Checkpoint selection on validation seeds (docs/agent.md Sec. 6): during training the
//! current agent is played on a fixed set of validation episodes, deterministically and with
//! the evaluation noise σ, and the best agent so far is kept in `<run>/best`, with
//! `selection.json` saying when it was taken, with which mode and what it scored. The
//! validation seeds ([`validation_seed`]) are apart from the training and the evaluation seeds.
//!
//! The best of many noisy validations is most likely one that was lucky. So the best few are
//! kept as finalists (`<run>/finalists/`), and at the end of training a final round plays each
//! of them again on seeds of its own ([`final_seed`]); the winner of that round becomes `best`.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::agent::Agent;
use crate::checkpoint::{checkpoint_name, replace_dir, write_text_atomic};
use crate::env::{final_seed, validation_seed, EpisodeSpec};
use crate::eval::{play, Actor};
use crate::metrics::JsonlWriter;
use explorer_proto::v1::explorer_client::ExplorerClient;
use tonic::transport::Channel;

/// When and how training validates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Validation {
    /// Training wall-clock time between validations (one more runs at the end).
    pub every: Duration,
    /// Validation episodes per mode.
    pub episodes: u64,
    /// σ of the noisy mode; 0 = the deterministic mode only.
    pub noise: f64,
    /// Agents kept for the final round (the best by validation); below 2 = no final round.
    pub finalists: usize,
    /// Episodes per mode of the final round.
    pub final_episodes: u64,
}

impl Validation {
    /// How many of the best validations are kept: `finalists`, and at least the best.
    fn kept(&self) -> usize {
        self.finalists.max(1)
    }
}

/// Episodes stepped in parallel while validating.
const SLOTS: usize = 64;
/// The directory of the selected agent inside a run directory.
pub const BEST: &str = "best";
/// The directory of the finalists inside a run directory.
pub const FINALISTS: &str = "finalists";
const SELECTION: &str = "selection.json";
const HISTORY: &str = "validation.jsonl";
/// The final round's record inside a run directory.
pub const FINAL_ROUND: &str = "final-round.json";

/// How one mode did on the validation episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ModeScore {
    /// σ of the mode (0 = deterministic).
    pub noise: f64,
    /// WR, %.
    pub wr: f64,
    /// PMC, %.
    pub pmc: f64,
}

impl ModeScore {
    /// Whether `self` beats `other`: higher WR, then higher PMC (a tie keeps the earlier).
    pub fn beats(&self, other: &ModeScore) -> bool {
        self.order(other) == Ordering::Greater
    }

    /// By WR, then by PMC.
    fn order(&self, other: &ModeScore) -> Ordering {
        self.wr
            .total_cmp(&other.wr)
            .then(self.pmc.total_cmp(&other.pmc))
    }
}

/// One validation (a line of `validation.jsonl`), and for the selected one `selection.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationRecord {
    /// Env steps of training when it ran.
    pub env_steps: u64,
    /// Training wall-clock time when it ran, s.
    pub train_seconds: f64,
    /// Validation episodes per mode.
    pub episodes: u64,
    /// The seeds: validation episode i has seed 2⁶³ + 2⁶² + i (final round: + 2⁶¹).
    pub seeds: String,
    /// Each mode's score.
    pub modes: Vec<ModeScore>,
    /// For the winner of a final round: how many finalists it was chosen from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finalists: Option<usize>,
}

impl ValidationRecord {
    /// The better of its modes.
    pub fn top(&self) -> Option<ModeScore> {
        best_mode(&self.modes)
    }
}

/// One finalist of the final round: its validation and its score on the final seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalistRecord {
    /// The validation that made it a finalist.
    pub validation: ValidationRecord,
    /// Each mode's score on the final round's seeds.
    pub final_modes: Vec<ModeScore>,
}

/// The final round (`<run>/final-round.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalRound {
    /// Episodes per mode.
    pub episodes: u64,
    /// The seeds.
    pub seeds: String,
    /// The finalists, best by validation first.
    pub finalists: Vec<FinalistRecord>,
    /// The index in `finalists` of the winner, now `best`.
    pub chosen: usize,
}

/// A finalist on disk.
#[derive(Debug, Clone)]
struct Finalist {
    record: ValidationRecord,
    top: ModeScore,
}

impl Finalist {
    fn new(record: ValidationRecord) -> Option<Finalist> {
        let top = record.top()?;
        Some(Finalist { record, top })
    }

    /// Ranking order: the better top score first, and of equal ones the earlier.
    fn rank(&self, other: &Finalist) -> Ordering {
        other
            .top
            .order(&self.top)
            .then(self.record.env_steps.cmp(&other.record.env_steps))
    }

    fn dir_name(&self) -> String {
        checkpoint_name(self.record.env_steps)
    }
}

/// Admits `new` among `finalists` (kept ranked) if there are fewer than `k` or it ranks above
/// the last. Returns whether it was admitted and the finalist it pushed out, if any.
fn admit(finalists: &mut Vec<Finalist>, k: usize, new: Finalist) -> (bool, Option<Finalist>) {
    let steps = new.record.env_steps;
    if finalists.iter().any(|f| f.record.env_steps == steps) {
        return (false, None); // the same agent validated again (a resumed run's last step)
    }
    finalists.push(new);
    finalists.sort_by(Finalist::rank);
    match (finalists.len() > k).then(|| finalists.pop()).flatten() {
        Some(out) if out.record.env_steps == steps => (false, None),
        out => (true, out),
    }
}

/// The index of the round's winner: the best final score (a finalist's better mode), ties to
/// the earlier in `finals` (the better by validation).
fn winner(finals: &[Vec<ModeScore>]) -> Option<usize> {
    let tops: Vec<ModeScore> = finals.iter().map(|m| best_mode(m)).collect::<Option<_>>()?;
    let best = best_mode(&tops)?;
    tops.iter().position(|t| *t == best)
}

/// The better of `modes`, ties to the first.
fn best_mode(modes: &[ModeScore]) -> Option<ModeScore> {
    modes
        .iter()
        .copied()
        .reduce(|best, m| if m.beats(&best) { m } else { best })
}

/// The selection state of a run: the best validations so far, ranked (the first is `best`;
/// with `finalists` below 2 it is the only one).
#[derive(Debug)]
pub struct Selector {
    settings: Validation,
    run_dir: PathBuf,
    finalists: Vec<Finalist>,
    history: JsonlWriter,
}

/// The record in `dir/selection.json`.
fn read_selection(dir: &Path) -> Result<ValidationRecord> {
    let path = dir.join(SELECTION);
    let t = fs::read_to_string(&path).with_context(|| format!("read {}", path.display()))?;
    serde_json::from_str(&t).with_context(|| format!("parse {}", path.display()))
}

/// Saves `agent` into `dir` (replacing it whole) with `record` as its `selection.json`.
fn save_selected(dir: &Path, agent: &Agent, record: &ValidationRecord) -> Result<()> {
    let json = serde_json::to_string_pretty(record)?;
    replace_dir(dir, |d| {
        agent.save(d)?;
        write_text_atomic(&d.join(SELECTION), &json)
    })
}

impl Selector {
    /// The selector of `run_dir`, continuing from its finalists, or else from its
    /// `best/selection.json`, if there are any.
    pub fn open(run_dir: &Path, settings: Validation) -> Result<Selector> {
        let keep = settings.kept();
        let mut finalists = Vec::new();
        let root = run_dir.join(FINALISTS);
        if root.is_dir() {
            for entry in fs::read_dir(&root)? {
                let dir = entry?.path();
                if dir.join(SELECTION).is_file() {
                    finalists.extend(Finalist::new(read_selection(&dir)?));
                }
            }
        }
        let best = run_dir.join(BEST);
        if finalists.is_empty() && best.join(SELECTION).is_file() {
            finalists.extend(Finalist::new(read_selection(&best)?));
        }
        finalists.sort_by(Finalist::rank);
        finalists.truncate(keep);
        Ok(Selector {
            settings,
            run_dir: run_dir.to_path_buf(),
            finalists,
            history: JsonlWriter::append(&run_dir.join(HISTORY))?,
        })
    }

    /// The time between validations.
    pub fn every(&self) -> Duration {
        self.settings.every
    }

    /// Plays `agent` on `episodes` episodes with seeds `seed_of(i)` in each mode.
    fn score(
        &self,
        rt: &tokio::runtime::Runtime,
        client: &ExplorerClient<Channel>,
        spec: EpisodeSpec,
        agent: &Agent,
        episodes: u64,
        seed_of: fn(u64) -> u64,
    ) -> Result<Vec<ModeScore>> {
        let sigma = self.settings.noise;
        let noises: &[f64] = if sigma > 0.0 { &[0.0, sigma] } else { &[0.0] };
        let mut modes = Vec::new();
        for &noise in noises {
            let mut actor = Actor::trained(agent, SLOTS, noise);
            let played = play(rt, client.clone(), spec, &mut actor, episodes, seed_of)?;
            modes.push(ModeScore {
                noise,
                wr: played.aggregate.win_rate(),
                pmc: played.aggregate.mission_completion(),
            });
        }
        Ok(modes)
    }

    /// Plays `agent` on the validation episodes in each mode, records the result, keeps the
    /// agent in `<run>/best` when its better mode beats the best so far, and among the
    /// finalists when it ranks among the best `finalists`. Returns the record and whether it
    /// became the best.
    pub fn validate(
        &mut self,
        rt: &tokio::runtime::Runtime,
        client: &ExplorerClient<Channel>,
        spec: EpisodeSpec,
        agent: &Agent,
        env_steps: u64,
        train_seconds: f64,
    ) -> Result<(ValidationRecord, bool)> {
        let v = self.settings;
        let modes = self.score(rt, client, spec, agent, v.episodes, validation_seed)?;
        let record = ValidationRecord {
            env_steps,
            train_seconds,
            episodes: v.episodes,
            seeds: format!("2^63 + 2^62 + i, i = 0..{}", v.episodes),
            modes,
            finalists: None,
        };
        self.history.write(&record)?;
        let new = Finalist::new(record.clone()).context("a validation has at least one mode")?;
        let name = new.dir_name();
        let (admitted, out) = admit(&mut self.finalists, v.kept(), new);
        let best = admitted && self.finalists[0].record.env_steps == env_steps;
        if best {
            save_selected(&self.run_dir.join(BEST), agent, &record)?;
        }
        if v.finalists >= 2 {
            let root = self.run_dir.join(FINALISTS);
            if admitted {
                fs::create_dir_all(&root).with_context(|| format!("create {}", root.display()))?;
                save_selected(&root.join(name), agent, &record)?;
            }
            if let Some(out) = out {
                let dir = root.join(out.dir_name());
                fs::remove_dir_all(&dir).with_context(|| format!("remove {}", dir.display()))?;
            }
        }
        Ok((record, best))
    }

    /// The final round: plays every finalist again, in each mode, on the final seeds, makes
    /// the winner `<run>/best` (its `selection.json` then holds its final scores) and writes
    /// `<run>/final-round.json`. Nothing with fewer than two finalists.
    pub fn final_round(
        &mut self,
        rt: &tokio::runtime::Runtime,
        client: &ExplorerClient<Channel>,
        spec: EpisodeSpec,
    ) -> Result<Option<FinalRound>> {
        if self.finalists.len() < 2 {
            return Ok(None);
        }
        let episodes = self.settings.final_episodes;
        let root = self.run_dir.join(FINALISTS);
        let mut agents = Vec::new();
        let mut finals = Vec::new();
        for f in &self.finalists {
            let agent = Agent::load(&root.join(f.dir_name()), tch::Device::Cpu)?;
            finals.push(self.score(rt, client, spec, &agent, episodes, final_seed)?);
            agents.push(agent);
        }
        let chosen = winner(&finals).context("every finalist has a mode")?;
        let f = &self.finalists[chosen];
        let selection = ValidationRecord {
            episodes,
            seeds: format!("2^63 + 2^62 + 2^61 + i, i = 0..{episodes}"),
            modes: finals[chosen].clone(),
            finalists: Some(self.finalists.len()),
            ..f.record.clone()
        };
        save_selected(&self.run_dir.join(BEST), &agents[chosen], &selection)?;
        let round = FinalRound {
            episodes,
            seeds: selection.seeds.clone(),
            finalists: self
                .finalists
                .iter()
                .zip(finals)
                .map(|(f, final_modes)| FinalistRecord {
                    validation: f.record.clone(),
                    final_modes,
                })
                .collect(),
            chosen,
        };
        write_text_atomic(
            &self.run_dir.join(FINAL_ROUND),
            &serde_json::to_string_pretty(&round)?,
        )?;
        Ok(Some(round))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(noise: f64, wr: f64, pmc: f64) -> ModeScore {
        ModeScore { noise, wr, pmc }
    }

    #[test]
    fn the_better_mode_wins_by_wr_then_pmc_and_ties_keep_the_first() {
        let r = ValidationRecord {
            env_steps: 1,
            train_seconds: 1.0,
            episodes: 10,
            seeds: String::new(),
            modes: vec![score(0.0, 60.0, 80.0), score(0.05, 70.0, 75.0)],
            finalists: None,
        };
        assert_eq!(r.top().unwrap().noise, 0.05);
        assert!(score(0.0, 50.0, 90.0).beats(&score(0.0, 50.0, 80.0)));
        assert!(!score(0.0, 50.0, 80.0).beats(&score(0.05, 50.0, 80.0)));
        let tie = ValidationRecord {
            modes: vec![score(0.0, 60.0, 80.0), score(0.05, 60.0, 80.0)],
            ..r
        };
        assert_eq!(tie.top().unwrap().noise, 0.0);
    }

    fn finalist(env_steps: u64, wr: f64, pmc: f64) -> Finalist {
        Finalist::new(ValidationRecord {
            env_steps,
            train_seconds: 0.0,
            episodes: 200,
            seeds: String::new(),
            modes: vec![score(0.0, wr, pmc), score(0.05, wr - 1.0, pmc)],
            finalists: None,
        })
        .unwrap()
    }

    fn steps(f: &[Finalist]) -> Vec<u64> {
        f.iter().map(|f| f.record.env_steps).collect()
    }

    #[test]
    fn the_finalists_are_the_best_k_by_validation_and_ties_keep_the_earlier() {
        let mut kept = Vec::new();
        let mut pushed_out = Vec::new();
        let mut admitted = Vec::new();
        for (env_steps, wr, pmc) in [
            (100, 50.0, 80.0),
            (200, 70.0, 80.0),
            (300, 60.0, 90.0),
            (400, 45.0, 80.0), // below all three: not admitted
            (500, 60.0, 95.0), // ties 300 on WR, beats it on PMC: 100 goes
            (600, 70.0, 80.0), // ties 200 exactly: ranks below it, above 300
            (700, 60.0, 95.0), // ties 500 exactly, which is now last: not admitted
        ] {
            let (a, out) = admit(&mut kept, 3, finalist(env_steps, wr, pmc));
            admitted.push(a);
            pushed_out.extend(out.map(|o| o.record.env_steps));
        }
        assert_eq!(steps(&kept), [200, 600, 500]);
        assert_eq!(admitted, [true, true, true, false, true, true, false]);
        assert_eq!(pushed_out, [100, 300]);
        // The same env-step count again is the same agent: not a second finalist.
        let (a, out) = admit(&mut kept, 3, finalist(200, 99.0, 99.0));
        assert!(!a && out.is_none());
        assert_eq!(steps(&kept), [200, 600, 500]);
    }

    #[test]
    fn the_final_round_goes_to_the_best_final_score_in_either_mode() {
        let finals = [
            vec![score(0.0, 90.0, 95.0), score(0.05, 91.0, 95.0)],
            vec![score(0.0, 89.0, 99.0), score(0.05, 93.0, 94.0)],
            vec![score(0.0, 93.0, 96.0), score(0.05, 80.0, 90.0)],
        ];
        // 93 % twice: the PMC decides.
        assert_eq!(winner(&finals), Some(2));
        // An exact tie goes to the finalist that validated better (the earlier).
        let tie = [finals[1].clone(), finals[1].clone()];
        assert_eq!(winner(&tie), Some(0));
        assert_eq!(winner(&[]), None);
    }
}
