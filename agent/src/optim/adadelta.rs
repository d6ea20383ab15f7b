//! AdaDelta (Zeiler 2012, "ADADELTA: an adaptive learning rate method", Algorithm 1), with
//! the learning-rate multiplier of TensorFlow and PyTorch:
//!
//! ```text
//! E[g²]_t  = ρ E[g²]_{t−1} + (1 − ρ) g_t²
//! Δx_t     = −√(E[Δx²]_{t−1} + ε) / √(E[g²]_t + ε) · g_t
//! E[Δx²]_t = ρ E[Δx²]_{t−1} + (1 − ρ) Δx_t²
//! x_{t+1}  = x_t + lr · Δx_t
//! ```
//!
//! `E[Δx²]` accumulates the unscaled Δx, as both frameworks do. The belief model of Table 2 uses
//! it with lr = 5e-5.

use anyhow::Result;
use std::collections::HashMap;
use tch::Tensor;

use super::{restore_into, Optimizer};

/// AdaDelta over a set of named parameters.
#[derive(Debug)]
pub struct AdaDelta {
    params: Vec<(String, Tensor)>,
    square_avg: Vec<Tensor>,
    delta_avg: Vec<Tensor>,
    lr: f64,
    rho: f64,
    eps: f64,
}

impl AdaDelta {
    /// AdaDelta with learning rate `lr`, decay `rho` and `eps`.
    pub fn new(params: Vec<(String, Tensor)>, lr: f64, rho: f64, eps: f64) -> AdaDelta {
        let zeros = |ps: &[(String, Tensor)]| ps.iter().map(|(_, p)| p.zeros_like()).collect();
        AdaDelta {
            square_avg: zeros(&params),
            delta_avg: zeros(&params),
            params,
            lr,
            rho,
            eps,
        }
    }
}

impl Optimizer for AdaDelta {
    fn parameters(&self) -> &[(String, Tensor)] {
        &self.params
    }

    fn apply(&mut self, grads: &[Tensor]) {
        let (rho, eps, lr) = (self.rho, self.eps, self.lr);
        tch::no_grad(|| {
            for (i, ((_, p), g)) in self.params.iter().zip(grads).enumerate() {
                if !g.defined() {
                    continue;
                }
                let sq = &mut self.square_avg[i];
                let _ = sq.g_mul_scalar_(rho);
                let _ = sq.g_add_(&(g.square() * (1.0 - rho)));
                let delta = (&self.delta_avg[i] + eps).sqrt() / (&*sq + eps).sqrt() * g;
                let da = &mut self.delta_avg[i];
                let _ = da.g_mul_scalar_(rho);
                let _ = da.g_add_(&(delta.square() * (1.0 - rho)));
                let mut p = p.shallow_clone();
                let _ = p.g_sub_(&(delta * lr));
            }
        });
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for (i, (name, _)) in self.params.iter().enumerate() {
            out.push((
                format!("{name}.square_avg"),
                self.square_avg[i].shallow_clone(),
            ));
            out.push((
                format!("{name}.delta_avg"),
                self.delta_avg[i].shallow_clone(),
            ));
        }
        out
    }

    fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        for (i, (name, _)) in self.params.iter().enumerate() {
            restore_into(
                named,
                &format!("{name}.square_avg"),
                &mut self.square_avg[i],
            )?;
            restore_into(named, &format!("{name}.delta_avg"), &mut self.delta_avg[i])?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    /// Two updates of x with ρ = 1/2, ε = 1/4, lr = 1/10, computed by hand from the rule:
    /// step 1 (g = 2 at x = 1): E[g²] = 2, Δ = −√(1/4)/√(9/4)·2 = −2/3, E[Δ²] = 2/9,
    ///   x = 1 − 1/15;
    /// step 2 (g = 1): E[g²] = 3/2, Δ = −√(2/9 + 1/4)/√(7/4) = −√17/(3√7),
    ///   x = 14/15 − √17/(30√7).
    #[test]
    fn two_updates_match_the_hand_computed_rule() {
        let x = Tensor::from_slice(&[1.0f64]).set_requires_grad(true);
        let mut opt = AdaDelta::new(vec![("x".into(), x.shallow_clone())], 0.1, 0.5, 0.25);
        // loss = x² at x = 1 gives g = 2.
        opt.minimize(&(&x * &x).sum(Kind::Double), 0.0);
        let after_one = x.double_value(&[0]);
        assert!(
            (after_one - (1.0 - 1.0 / 15.0)).abs() < 1e-15,
            "{after_one}"
        );
        let st: HashMap<String, Tensor> = opt.state().into_iter().collect();
        assert!((st["x.square_avg"].double_value(&[0]) - 2.0).abs() < 1e-15);
        assert!((st["x.delta_avg"].double_value(&[0]) - 2.0 / 9.0).abs() < 1e-15);
        // loss = x gives g = 1 wherever x is.
        opt.minimize(&x.sum(Kind::Double), 0.0);
        let expected = 14.0 / 15.0 - 17f64.sqrt() / (30.0 * 7f64.sqrt());
        let after_two = x.double_value(&[0]);
        assert!(
            (after_two - expected).abs() < 1e-15,
            "{after_two} vs {expected}"
        );
    }

    /// The paper's setting: lr = 5e-5 and TensorFlow's ε = 1e-8 move a parameter by about
    /// lr·√ε per step at first, whatever the gradient's size.
    #[test]
    fn first_steps_are_lr_times_sqrt_eps() {
        let x = Tensor::from_slice(&[0.0f64]).set_requires_grad(true);
        let mut opt = AdaDelta::new(vec![("x".into(), x.shallow_clone())], 5e-5, 0.95, 1e-8);
        opt.minimize(&(&x * 1000.0).sum(Kind::Double), 0.0);
        let moved = -x.double_value(&[0]);
        // √ε/√(0.05·g² + ε)·g·lr ≈ lr·√ε/√0.05.
        let expected = 5e-5 * 1e-4 / 0.05f64.sqrt();
        assert!(
            (moved - expected).abs() / expected < 1e-6,
            "{moved} vs {expected}"
        );
    }
}
