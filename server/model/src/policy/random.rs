//! The paper's benchmark: uniform actions in [−1, 1]² every step.

use rand::Rng;

use super::Policy;
use crate::observation::{Observation, Truth};
use crate::seed::{rng_from_seed, EpisodeRng};

/// Uniform random actions, from a generator of its own.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    rng: EpisodeRng,
}

impl RandomPolicy {
    /// A random policy seeded with `seed`.
    pub fn new(seed: u64) -> RandomPolicy {
        RandomPolicy {
            rng: rng_from_seed(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn act(&mut self, _: &Observation, _: Option<&Truth>) -> [f64; 2] {
        [
            self.rng.random_range(-1.0..=1.0),
            self.rng.random_range(-1.0..=1.0),
        ]
    }

    fn reset(&mut self, seed: u64) {
        self.rng = rng_from_seed(seed);
    }
}
