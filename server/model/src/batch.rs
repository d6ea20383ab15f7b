//! Stepping a set of episodes as one batch, and what happens to an episode that ends inside
//! one (docs/model.md Sec. 9). This is the model side of a vectorised environment, as
//! EnvPool's core is: a batch is checked as a whole before anything moves (all or nothing),
//! and an episode that ends is reset by one of the [`AutoReset`] rules, with the final
//! observation of the ended episode always reported before the reset. Which thread steps
//! which item, and how the results are encoded, is the caller's business.

use std::ops::DerefMut;

use super::episode::{Episode, StepResult};
use super::SimError;

/// What a batch does with an episode that has ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AutoReset {
    /// Nothing: an ended episode in a batch is an error until it is reset.
    Off,
    /// The episode is reset right after the step that ends it; the item reports both the
    /// final transition and the first state of the new episode.
    SameStep,
    /// The episode stays ended; its next item in a later batch resets it instead of stepping
    /// (its action is ignored), as Gymnasium's `NEXT_STEP` autoreset does.
    NextStep,
}

/// What one item of a batch did.
// A step's result is most items' answer and is read right away: boxing it would allocate on
// every step to save room in the rare reset.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum ItemStep {
    /// The episode stepped. `reset`: it ended and was reset right after ([`AutoReset::SameStep`]),
    /// so its current state is the first of a new episode.
    Stepped {
        /// The transition.
        result: StepResult,
        /// The episode's seed in force for the transition (a reset may change it).
        seed: u64,
        /// Whether the episode was reset after the step.
        reset: bool,
    },
    /// The episode had ended and was reset instead of stepping ([`AutoReset::NextStep`]).
    Reset,
}

impl ItemStep {
    /// Whether the item took an environment step (not only a reset).
    pub fn stepped(&self) -> bool {
        matches!(self, ItemStep::Stepped { .. })
    }

    /// Whether the episode's current state is that of a fresh reset.
    pub fn was_reset(&self) -> bool {
        matches!(
            self,
            ItemStep::Reset | ItemStep::Stepped { reset: true, .. }
        )
    }
}

impl AutoReset {
    /// Whether `episode` may join a batch under this rule: with [`AutoReset::Off`] and
    /// [`AutoReset::SameStep`] an ended episode may not (it would step past its end).
    pub fn admit(self, episode: &Episode) -> Result<(), SimError> {
        match episode.outcome() {
            Some(outcome) if self != AutoReset::NextStep => Err(SimError::EpisodeEnded { outcome }),
            _ => Ok(()),
        }
    }

    /// One item of a batch: a step (and the same-step reset after an end), or the next-step
    /// reset of an episode that had ended.
    pub fn step(self, episode: &mut Episode, action: [f64; 2]) -> Result<ItemStep, SimError> {
        if self == AutoReset::NextStep && episode.outcome().is_some() {
            episode.reset(None);
            return Ok(ItemStep::Reset);
        }
        let result = episode.step(action)?;
        let seed = episode.seed();
        let reset = self == AutoReset::SameStep && result.info.outcome.is_some();
        if reset {
            episode.reset(None);
        }
        Ok(ItemStep::Stepped {
            result,
            seed,
            reset,
        })
    }
}

/// A batch failed at item `index` (in the order given) before anything was stepped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("item {index}: {error}")]
pub struct BatchError {
    /// The item.
    pub index: usize,
    /// Why it was refused.
    pub error: SimError,
}

/// Steps every episode once with its action: first every episode is admitted (nothing moves
/// if one is refused), then each is stepped in order. The results come in the same order.
pub fn step_batch<E: DerefMut<Target = Episode>>(
    episodes: &mut [E],
    actions: &[[f64; 2]],
    mode: AutoReset,
) -> Result<Vec<ItemStep>, BatchError> {
    assert_eq!(episodes.len(), actions.len(), "one action per episode");
    for (index, episode) in episodes.iter().enumerate() {
        mode.admit(episode)
            .map_err(|error| BatchError { index, error })?;
    }
    episodes
        .iter_mut()
        .zip(actions)
        .enumerate()
        .map(|(index, (episode, &action))| {
            mode.step(episode, action)
                .map_err(|error| BatchError { index, error })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Outcome, Params};

    /// An episode one step from its time limit.
    fn ending(seed: u64) -> Episode {
        let params = Params {
            step_limit: 1,
            ..Params::default()
        };
        Episode::new(params, seed).unwrap()
    }

    #[test]
    fn off_refuses_an_ended_episode_and_moves_nothing() {
        let mut done = ending(1);
        done.step([0.0, 0.0]).unwrap();
        let fresh = Episode::new(Params::default(), 2).unwrap();
        let before = fresh.snapshot();
        let mut batch = vec![Box::new(fresh), Box::new(done)];
        let e = step_batch(&mut batch, &[[0.1, 0.0], [0.1, 0.0]], AutoReset::Off).unwrap_err();
        assert_eq!(e.index, 1);
        assert_eq!(
            e.error,
            SimError::EpisodeEnded {
                outcome: Outcome::Timeout
            }
        );
        assert_eq!(batch[0].snapshot(), before, "the first item did not step");
        assert!(
            AutoReset::SameStep.admit(&batch[1]).is_err(),
            "same-step refuses it too"
        );
    }

    #[test]
    fn same_step_reports_the_end_and_resets() {
        let mut episode = ending(3);
        let mut twin = ending(3);
        let item = AutoReset::SameStep.step(&mut episode, [0.2, 0.1]).unwrap();
        let want = twin.step([0.2, 0.1]).unwrap();
        twin.reset(None);
        let ItemStep::Stepped {
            result,
            seed,
            reset,
        } = &item
        else {
            panic!("expected a step, got {item:?}");
        };
        assert_eq!(result, &want, "the final transition is reported");
        assert_eq!((*seed, *reset), (3, true));
        assert!(item.stepped() && item.was_reset());
        assert_eq!(episode.steps(), 0);
        assert_eq!(
            episode.snapshot(),
            twin.snapshot(),
            "reset as a plain reset is"
        );
    }

    #[test]
    fn next_step_resets_on_the_item_after_the_end() {
        let mut episode = ending(4);
        let item = AutoReset::NextStep.step(&mut episode, [0.0, 0.0]).unwrap();
        assert!(item.stepped() && !item.was_reset());
        assert_eq!(episode.outcome(), Some(Outcome::Timeout), "it stays ended");
        let item = AutoReset::NextStep.step(&mut episode, [0.9, 0.9]).unwrap();
        assert_eq!(item, ItemStep::Reset);
        assert!(!item.stepped() && item.was_reset());
        assert_eq!((episode.steps(), episode.outcome()), (0, None));
    }
}
