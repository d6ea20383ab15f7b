//! The exploration noise N_t of Sec. IV-A: Gaussian, added to μ(S) per action component,
//! its standard deviation decaying linearly with the env steps taken.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use tch::Tensor;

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

/// clip(μ + N(0, σ²·I), −1, 1) for actions `mu` `[n, k]`, the noise drawn from `rng` (a Rust
/// generator, so that no two threads share torch's).
pub fn perturb(mu: &Tensor, sigma: f64, rng: &mut impl Rng) -> Tensor {
    let count = mu.numel();
    let e: Vec<f32> = (0..count).map(|_| StandardNormal.sample(rng)).collect();
    (mu + Tensor::from_slice(&e).view(mu.size().as_slice()) * sigma).clamp(-1.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn perturbing_adds_the_generators_normals_times_sigma_and_clips() {
        let mu = Tensor::from_slice(&[0.0f32, 0.5, -0.9, 0.9]).view([2, 2]);
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let a = Vec::<f32>::try_from(perturb(&mu, 0.25, &mut rng).view([-1])).unwrap();
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let e: Vec<f32> = (0..4).map(|_| StandardNormal.sample(&mut rng)).collect();
        for (k, m) in [0.0f32, 0.5, -0.9, 0.9].iter().enumerate() {
            let want = (m + 0.25 * e[k]).clamp(-1.0, 1.0);
            assert!(
                (a[k] - want).abs() < 1e-6,
                "component {k}: {} against {want}",
                a[k]
            );
        }
        let wide = perturb(&mu, 100.0, &mut rng);
        assert!(wide.abs().max().double_value(&[]) <= 1.0, "clipped");
    }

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
