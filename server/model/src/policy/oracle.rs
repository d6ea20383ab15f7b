//! Pursuit of the true station position from the first step: the physical upper bound of
//! the WR column, not a competitor.

use super::{steer_towards, Policy};
use crate::observation::{Observation, Truth};

/// Steers along the true line of sight.
#[derive(Debug, Clone, Copy, Default)]
pub struct Oracle;

impl Policy for Oracle {
    fn act(&mut self, o: &Observation, truth: Option<&Truth>) -> [f64; 2] {
        match truth {
            Some(t) => steer_towards(o.velocity, t.line_of_sight, o.v_max),
            None => [0.0, 0.0],
        }
    }

    fn reset(&mut self, _: u64) {}

    fn needs_truth(&self) -> bool {
        true
    }
}
