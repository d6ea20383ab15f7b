//! The trajectory of an episode as a picture needs it: where both entities were after the
//! reset and after every step, whether the UCAV's radar held a track, and the rewards.

use serde::{Deserialize, Serialize};

use explorer_model::{Episode, MapPoint};

/// One recorded state of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Steps taken when it was recorded (0 = just after the reset).
    pub step: u32,
    /// The UCAV's true position.
    pub ucav: MapPoint,
    /// The station's true position.
    pub station: MapPoint,
    /// Whether the UCAV's radar held a track on the station.
    pub tracked: bool,
    /// R_t of the step that led here (0 after the reset).
    pub reward: f64,
    /// The sum of the rewards of the episode up to here.
    pub total_return: f64,
}

/// Accumulates an episode's [`Sample`]s. Call [`TrajectoryRecorder::record`] after the reset
/// and after every step; it keeps itself consistent with the episode's step counter, so a
/// repeated call, a reset or a restore to an earlier snapshot never leaves stale samples.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryRecorder {
    samples: Vec<Sample>,
}

impl TrajectoryRecorder {
    /// An empty recorder.
    pub fn new() -> TrajectoryRecorder {
        TrajectoryRecorder::default()
    }

    /// An empty recorder with room for `steps` steps after the reset.
    pub fn with_capacity(steps: u32) -> TrajectoryRecorder {
        TrajectoryRecorder {
            samples: Vec::with_capacity(steps as usize + 1),
        }
    }

    /// Records the episode's current state as the sample of step `episode.steps()`,
    /// replacing any sample of that step or later (so that history follows a reset, a
    /// repeated call or a restore).
    pub fn record(&mut self, episode: &Episode) {
        let step = episode.steps();
        // The common case, a step after the last sample, touches only the end of the
        // trajectory: a binary search over a long one would miss the cache on every probe.
        if self.samples.last().is_some_and(|s| s.step >= step) {
            let keep = self.samples.partition_point(|s| s.step < step);
            self.samples.truncate(keep);
        }
        let reward = if step == 0 {
            0.0
        } else {
            episode.reward_terms().total()
        };
        let before = self.samples.last().map_or(0.0, |s| s.total_return);
        self.samples.push(Sample {
            step,
            ucav: MapPoint::from_world(&episode.attacker().kinematics.position),
            station: MapPoint::from_world(&episode.defender().kinematics.position),
            tracked: episode.observation().target_tracked(),
            reward,
            total_return: before + reward,
        });
    }

    /// The samples, in step order.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// The latest sample.
    pub fn latest(&self) -> Option<&Sample> {
        self.samples.last()
    }

    /// The sum of the recorded rewards.
    pub fn total_return(&self) -> f64 {
        self.latest().map_or(0.0, |s| s.total_return)
    }

    /// Forgets every sample.
    pub fn clear(&mut self) {
        self.samples.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use explorer_model::{Level, Params, RuleSet};

    fn episode() -> Episode {
        Episode::new(Params::for_level(Level::D0, RuleSet::Paper), 7).expect("valid params")
    }

    #[test]
    fn records_the_reset_and_every_step() {
        let mut e = episode();
        let mut h = TrajectoryRecorder::new();
        h.record(&e);
        let mut sum = 0.0;
        for _ in 0..5 {
            sum += e.step([0.3, 0.1]).expect("running").reward;
            h.record(&e);
        }
        let steps: Vec<u32> = h.samples().iter().map(|s| s.step).collect();
        assert_eq!(steps, [0, 1, 2, 3, 4, 5]);
        let last = h.latest().expect("recorded");
        assert_eq!(
            last.ucav,
            MapPoint::from_world(&e.attacker().kinematics.position)
        );
        assert_eq!(h.samples()[0].reward, 0.0);
        assert!((h.total_return() - sum).abs() < 1e-12);
    }

    #[test]
    fn a_repeated_call_or_a_reset_leaves_no_stale_sample() {
        let mut e = episode();
        let mut h = TrajectoryRecorder::new();
        h.record(&e);
        e.step([0.0, 0.0]).expect("running");
        h.record(&e);
        h.record(&e);
        assert_eq!(h.samples().len(), 2);
        e.reset(Some(8));
        h.record(&e);
        assert_eq!(h.samples().len(), 1);
        assert_eq!(h.samples()[0].step, 0);
        assert_eq!(h.total_return(), 0.0);
    }

    #[test]
    fn a_restore_to_an_earlier_step_truncates_the_history() {
        let mut e = episode();
        let mut h = TrajectoryRecorder::new();
        h.record(&e);
        e.step([0.5, 0.0]).expect("running");
        h.record(&e);
        let snapshot = e.clone();
        for _ in 0..3 {
            e.step([0.5, 0.0]).expect("running");
            h.record(&e);
        }
        let e = snapshot;
        h.record(&e);
        assert_eq!(h.samples().len(), 2);
        assert_eq!(h.latest().map(|s| s.step), Some(1));
    }
}
