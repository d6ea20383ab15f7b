//! The metrics of Sec. VI-C and VI-D: win rate (WR), percentage of mission completion (PMC),
//! mean average reward (MAR, Eq. 24) and behaviour angle (BHA), per episode and aggregated.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

use super::episode::{Outcome, StepResult};

/// v_s of Eq. 24: the number of final rewards an episode's MAR averages, step_limit / 40.
pub fn mar_window(step_limit: u32) -> usize {
    (step_limit as usize / 40).max(1)
}

/// v_e of Eq. 24: the number of consecutive episodes a point of a curve averages,
/// episodes / 250 (at least 1).
pub fn curve_window(episodes: usize) -> usize {
    (episodes / 250).max(1)
}

/// Means of consecutive, non-overlapping windows of `window` values: the smoothed MAR and BHA
/// curves. A last, partial window counts where it holds at least half a window, or where it is
/// the only one; a shorter one is left out, as the mean of a handful of episodes (the last two
/// of a 22 090-episode run, both timeouts, drew a curve down to the random policy's MAR).
pub fn windowed_means(values: &[f64], window: usize) -> Vec<f64> {
    let window = window.max(1);
    let whole = values.len() / window * window;
    let kept = if whole > 0 && values.len() - whole < window.div_ceil(2) {
        whole
    } else {
        values.len()
    };
    values[..kept]
        .chunks(window)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect()
}

/// Follows one episode step by step and summarizes it at the end.
#[derive(Debug, Clone)]
pub struct EpisodeRecorder {
    v_s: usize,
    last_rewards: VecDeque<f64>,
    total_reward: f64,
    bha_sum: f64,
    bha_steps: u32,
    steps: u32,
    detected: bool,
}

/// The summary of one finished episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSummary {
    /// How it ended.
    pub outcome: Outcome,
    /// Steps it lasted.
    pub length: u32,
    /// The UCAV's radar detected the target at least once, or the episode ended `destroyed`
    /// (the event PMC counts).
    pub located: bool,
    /// Eq. 24: the mean of the last min(length, v_s) rewards.
    pub mar: f64,
    /// Mean of q/π over the steps that had privileged truth; NaN if none had.
    pub bha: f64,
    /// Sum of rewards.
    pub total_reward: f64,
}

impl EpisodeRecorder {
    /// A recorder for an episode with step limit `step_limit`; `detected_at_reset` says
    /// whether the first observation already came from a detection.
    pub fn new(step_limit: u32, detected_at_reset: bool) -> EpisodeRecorder {
        let v_s = mar_window(step_limit);
        EpisodeRecorder {
            v_s,
            last_rewards: VecDeque::with_capacity(v_s),
            total_reward: 0.0,
            bha_sum: 0.0,
            bha_steps: 0,
            steps: 0,
            detected: detected_at_reset,
        }
    }

    /// Takes one step's result.
    pub fn record(&mut self, r: &StepResult) {
        self.record_values(
            r.reward,
            r.info.detected,
            r.info.truth.map(|t| t.behaviour_angle),
        );
    }

    /// Takes one step from its parts (for callers that hold no [`StepResult`], such as a
    /// client reading replies off the wire): its reward, whether the target was detected, and
    /// the behaviour angle q/π when privileged truth came with it.
    pub fn record_values(&mut self, reward: f64, detected: bool, behaviour_angle: Option<f64>) {
        if self.last_rewards.len() == self.v_s {
            self.last_rewards.pop_front();
        }
        self.last_rewards.push_back(reward);
        self.total_reward += reward;
        self.steps += 1;
        self.detected |= detected;
        if let Some(q) = behaviour_angle.filter(|q| q.is_finite()) {
            self.bha_sum += q;
            self.bha_steps += 1;
        }
    }

    /// The summary, given the outcome the episode ended with.
    pub fn finish(&self, outcome: Outcome) -> EpisodeSummary {
        let n = self.last_rewards.len();
        EpisodeSummary {
            outcome,
            length: self.steps,
            located: self.detected || outcome == Outcome::Destroyed,
            mar: if n > 0 {
                self.last_rewards.iter().sum::<f64>() / n as f64
            } else {
                0.0
            },
            bha: if self.bha_steps > 0 {
                self.bha_sum / f64::from(self.bha_steps)
            } else {
                f64::NAN
            },
            total_reward: self.total_reward,
        }
    }
}

/// Aggregates over many episodes; mergeable, so episodes can run on all cores.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Aggregate {
    /// Episodes counted.
    pub episodes: u64,
    /// Episodes that ended `destroyed`.
    pub destroyed: u64,
    /// Episodes that ended `located`.
    pub located_outcome: u64,
    /// Episodes that ended `timeout`.
    pub timeout: u64,
    /// Episodes in which the target was located (PMC's event).
    pub located: u64,
    /// Sum of episode MARs.
    pub mar_sum: f64,
    /// Sum of episode BHAs over the episodes that had one.
    pub bha_sum: f64,
    /// Episodes that had a BHA.
    pub bha_episodes: u64,
    /// Sum of episode lengths, steps.
    pub steps: u64,
}

impl Aggregate {
    /// Counts one episode.
    pub fn add(&mut self, s: &EpisodeSummary) {
        self.episodes += 1;
        match s.outcome {
            Outcome::Destroyed => self.destroyed += 1,
            Outcome::Located => self.located_outcome += 1,
            Outcome::Timeout => self.timeout += 1,
        }
        self.located += u64::from(s.located);
        self.mar_sum += s.mar;
        if s.bha.is_finite() {
            self.bha_sum += s.bha;
            self.bha_episodes += 1;
        }
        self.steps += u64::from(s.length);
    }

    /// The union of two aggregates.
    pub fn merge(mut self, o: Aggregate) -> Aggregate {
        self.episodes += o.episodes;
        self.destroyed += o.destroyed;
        self.located_outcome += o.located_outcome;
        self.timeout += o.timeout;
        self.located += o.located;
        self.mar_sum += o.mar_sum;
        self.bha_sum += o.bha_sum;
        self.bha_episodes += o.bha_episodes;
        self.steps += o.steps;
        self
    }

    fn ratio(num: f64, den: u64) -> f64 {
        if den == 0 {
            f64::NAN
        } else {
            num / den as f64
        }
    }

    /// WR: % of episodes that ended `destroyed`.
    pub fn win_rate(&self) -> f64 {
        100.0 * Self::ratio(self.destroyed as f64, self.episodes)
    }

    /// PMC: % of episodes in which the target was located.
    pub fn mission_completion(&self) -> f64 {
        100.0 * Self::ratio(self.located as f64, self.episodes)
    }

    /// Mean episode MAR.
    pub fn mean_mar(&self) -> f64 {
        Self::ratio(self.mar_sum, self.episodes)
    }

    /// Mean episode BHA (NaN without privileged truth).
    pub fn mean_bha(&self) -> f64 {
        Self::ratio(self.bha_sum, self.bha_episodes)
    }

    /// Mean episode length, steps.
    pub fn mean_length(&self) -> f64 {
        Self::ratio(self.steps as f64, self.episodes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(outcome: Outcome, located: bool, mar: f64, bha: f64, length: u32) -> EpisodeSummary {
        EpisodeSummary {
            outcome,
            length,
            located,
            mar,
            bha,
            total_reward: 0.0,
        }
    }

    #[test]
    fn windows_by_hand() {
        assert_eq!(mar_window(400), 10);
        assert_eq!(mar_window(4000), 100);
        assert_eq!(curve_window(10_000), 40);
        assert_eq!(curve_window(100), 1);
        assert_eq!(
            windowed_means(&[1.0, 2.0, 3.0, 4.0, 5.0], 2),
            vec![1.5, 3.5, 5.0]
        );
    }

    #[test]
    fn a_last_window_under_half_a_window_is_left_out_unless_it_is_the_only_one() {
        // Windows of 4: a tail of 1 is left out, a tail of 2 (half) counts.
        assert_eq!(windowed_means(&[1.0, 1.0, 1.0, 1.0, 9.0], 4), vec![1.0]);
        assert_eq!(
            windowed_means(&[1.0, 1.0, 1.0, 1.0, 9.0, 7.0], 4),
            vec![1.0, 8.0]
        );
        // Fewer values than a window: their mean is the curve.
        assert_eq!(windowed_means(&[2.0, 4.0], 4), vec![3.0]);
    }

    fn step_result(reward: f64, detected: bool, bha: Option<f64>) -> StepResult {
        use crate::{
            CollisionSampling, MapPoint, Observation, RewardTerms, RuleSet, StepInfo, Truth,
        };
        StepResult {
            observation: Observation {
                position: MapPoint {
                    x: 0.0,
                    y: 0.0,
                    h: 4.0,
                },
                velocity: [0.3, 0.0, 0.0],
                track: None,
                v_max: 0.3,
            },
            reward,
            terminated: false,
            truncated: false,
            info: StepInfo {
                step: 0,
                outcome: None,
                detected,
                detection_steps: 0,
                collided: false,
                reward_terms: RewardTerms::default(),
                rules: RuleSet::Paper,
                collision_sampling: CollisionSampling::Discrete,
                truth: bha.map(|b| Truth {
                    displacement: [0.0; 3],
                    line_of_sight: [1.0, 0.0, 0.0],
                    distance: 1.0,
                    behaviour_angle: b,
                }),
            },
        }
    }

    #[test]
    fn eq24_episode_mar_is_the_mean_of_the_last_v_s_rewards() {
        // D0: v_s = 400 / 40 = 10. Rewards 1..=15: MAR = mean(6..=15) = 10.5.
        let mut r = EpisodeRecorder::new(400, false);
        for i in 1..=15 {
            r.record(&step_result(
                f64::from(i),
                i == 7,
                Some(0.25 * f64::from(i % 2)),
            ));
        }
        let s = r.finish(Outcome::Timeout);
        assert_eq!(s.mar, 10.5);
        assert_eq!(s.length, 15);
        assert_eq!(s.total_reward, 120.0);
        assert!(s.located, "detected on step 7");
        // BHA alternates 0.25, 0 from step 1: 8 × 0.25 / 15.
        assert!((s.bha - 2.0 / 15.0).abs() < 1e-15);
        // A short episode averages all of its rewards; no truth means no BHA.
        let mut r = EpisodeRecorder::new(400, false);
        for x in [2.0, 4.0] {
            r.record(&step_result(x, false, None));
        }
        let s = r.finish(Outcome::Destroyed);
        assert_eq!(s.mar, 3.0);
        assert!(s.bha.is_nan());
        assert!(s.located, "destroyed counts as located for PMC");
    }

    #[test]
    fn wr_pmc_mar_bha_by_hand() {
        let mut a = Aggregate::default();
        a.add(&summary(Outcome::Destroyed, true, 10.0, 0.2, 100));
        a.add(&summary(Outcome::Timeout, true, -1.0, 0.6, 400));
        a.add(&summary(Outcome::Timeout, false, -2.0, f64::NAN, 400));
        let mut b = Aggregate::default();
        b.add(&summary(Outcome::Timeout, false, -3.0, 0.4, 400));
        let a = a.merge(b);
        assert_eq!(a.win_rate(), 25.0);
        assert_eq!(a.mission_completion(), 50.0);
        assert_eq!(a.mean_mar(), 1.0);
        assert!((a.mean_bha() - 0.4).abs() < 1e-15);
        assert_eq!(a.mean_length(), 325.0);
        assert_eq!((a.destroyed, a.timeout, a.located_outcome), (1, 3, 0));
    }
}
