//! The exploration noise N_t of Sec. IV-A: Gaussian, added to μ(S) per action component,
//! its standard deviation decaying linearly with the env steps taken.

use serde::{Deserialize, Serialize};

/// σ(n) = σ_end + (σ_start − σ_end)·max(0, 1 − n / decay_steps).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseSchedule {
    /// σ at step 0.
    pub start: f64,
    /// σ from `decay_steps` on.
    pub end: f64,
    /// Steps of the linear decay.
    pub decay_steps: usize,
}

impl NoiseSchedule {
    /// The standard deviation after `steps` env steps.
    pub fn sigma(&self, steps: u64) -> f64 {
        if self.decay_steps == 0 {
            return self.end;
        }
        let left = (1.0 - steps as f64 / self.decay_steps as f64).max(0.0);
        self.end + (self.start - self.end) * left
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decays_linearly_then_stays() {
        let n = NoiseSchedule {
            start: 0.5,
            end: 0.1,
            decay_steps: 100,
        };
        assert_eq!(n.sigma(0), 0.5);
        assert!((n.sigma(50) - 0.3).abs() < 1e-12);
        assert_eq!(n.sigma(100), 0.1);
        assert_eq!(n.sigma(10_000), 0.1);
    }
}
