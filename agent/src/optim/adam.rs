//! Adam (Kingma & Ba 2015, Algorithm 1) with bias correction: DDPG's optimizer (Table 2).
//!
//!   m ← β₁ m + (1 − β₁) g,  v ← β₂ v + (1 − β₂) g²,
//!   x ← x − lr · (m / (1 − β₁ᵗ)) / (√(v / (1 − β₂ᵗ)) + ε)

use anyhow::{Context, Result};
use std::collections::HashMap;
use tch::Tensor;

use super::{restore_into, Optimizer};

/// Adam over a set of named parameters.
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Tensor)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: u64,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    /// Adam with learning rate `lr`, decays `beta1`, `beta2` and `eps`.
    pub fn new(params: Vec<(String, Tensor)>, lr: f64, beta1: f64, beta2: f64, eps: f64) -> Adam {
        let zeros = |ps: &[(String, Tensor)]| ps.iter().map(|(_, p)| p.zeros_like()).collect();
        Adam {
            m: zeros(&params),
            v: zeros(&params),
            params,
            t: 0,
            lr,
            beta1,
            beta2,
            eps,
        }
    }
}

impl Optimizer for Adam {
    fn parameters(&self) -> &[(String, Tensor)] {
        &self.params
    }

    fn step(&mut self) {
        self.t += 1;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        let t = self.t as i32;
        let c1 = 1.0 - b1.powi(t);
        let c2 = 1.0 - b2.powi(t);
        let lr = self.lr;
        tch::no_grad(|| {
            for (i, (_, p)) in self.params.iter().enumerate() {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let m = &mut self.m[i];
                let _ = m.g_mul_scalar_(b1);
                let _ = m.g_add_(&(&g * (1.0 - b1)));
                let v = &mut self.v[i];
                let _ = v.g_mul_scalar_(b2);
                let _ = v.g_add_(&(g.square() * (1.0 - b2)));
                let update = (&self.m[i] / c1) / ((&self.v[i] / c2).sqrt() + eps) * lr;
                let mut p = p.shallow_clone();
                let _ = p.g_sub_(&update);
            }
        });
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len() + 1);
        for (i, (name, _)) in self.params.iter().enumerate() {
            out.push((format!("{name}.m"), self.m[i].shallow_clone()));
            out.push((format!("{name}.v"), self.v[i].shallow_clone()));
        }
        out.push(("adam.t".into(), Tensor::from_slice(&[self.t as i64])));
        out
    }

    fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        for (i, (name, _)) in self.params.iter().enumerate() {
            restore_into(named, &format!("{name}.m"), &mut self.m[i])?;
            restore_into(named, &format!("{name}.v"), &mut self.v[i])?;
        }
        let t = named
            .get("adam.t")
            .context("optimizer state `adam.t` is missing from the checkpoint")?;
        self.t = u64::try_from(t.f_int64_value(&[0])?).context("negative adam.t")?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::nn::{self, OptimizerConfig};
    use tch::{Device, Kind};

    /// Ours and libtorch's Adam agree on a small regression, step by step.
    #[test]
    fn matches_libtorch_adam() {
        let make = || {
            let vs = nn::VarStore::new(Device::Cpu);
            let root = vs.root();
            let w = root.var_copy("w", &Tensor::from_slice(&[0.5f32, -1.0, 2.0]));
            (vs, w)
        };
        let (vs_ours, w_ours) = make();
        let (vs_ref, w_ref) = make();
        let mut ours = Adam::new(
            super::super::named_parameters(&vs_ours),
            1e-2,
            0.9,
            0.999,
            1e-8,
        );
        let mut reference = nn::Adam::default().build(&vs_ref, 1e-2).unwrap();
        let x = Tensor::from_slice(&[1.0f32, 2.0, 3.0]);
        for _ in 0..20 {
            let loss = |w: &Tensor| (w * &x - 1.0).square().sum(Kind::Float);
            ours.minimize(&loss(&w_ours), 0.0);
            reference.backward_step(&loss(&w_ref));
        }
        let diff = (&w_ours - &w_ref).abs().max().double_value(&[]);
        assert!(diff < 1e-6, "max difference {diff}");
        assert!(ours.t == 20);
    }
}
