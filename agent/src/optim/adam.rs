//! Adam (Kingma & Ba 2015, Algorithm 1) with bias correction: DDPG's optimizer (Table 2).
//!
//!   m ← β₁ m + (1 − β₁) g,  v ← β₂ v + (1 − β₂) g²,
//!   x ← x − lr · (m / (1 − β₁ᵗ)) / (√(v / (1 − β₂ᵗ)) + ε)

use anyhow::{Context, Result};
use std::collections::HashMap;
use tch::Tensor;

use super::{restore_into, Optimizer};

/// Adam over a set of named parameters, held in one flat buffer ([`super::flatten`]) so that
/// an update is eight tensor ops in all, not eight per parameter.
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Tensor)>,
    /// The parameters' storage.
    flat: Tensor,
    m: Tensor,
    v: Tensor,
    /// Per-parameter views of `m` and `v` (checkpoint names, and the per-parameter path).
    m_views: Vec<Tensor>,
    v_views: Vec<Tensor>,
    t: u64,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    /// Adam with learning rate `lr`, decays `beta1`, `beta2` and `eps`. The parameters are
    /// moved into one buffer (their values and names stay).
    pub fn new(params: Vec<(String, Tensor)>, lr: f64, beta1: f64, beta2: f64, eps: f64) -> Adam {
        let flat = super::flatten(&params);
        let (m, v) = (flat.zeros_like(), flat.zeros_like());
        Adam {
            m_views: super::views_of(&m, &params),
            v_views: super::views_of(&v, &params),
            m,
            v,
            flat,
            params,
            t: 0,
            lr,
            beta1,
            beta2,
            eps,
        }
    }

    /// The buffer that holds every parameter, in name order.
    pub fn flat(&self) -> &Tensor {
        &self.flat
    }
}

impl Optimizer for Adam {
    fn parameters(&self) -> &[(String, Tensor)] {
        &self.params
    }

    fn apply(&mut self, grads: &[Tensor]) {
        self.t += 1;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        let t = self.t as i32;
        let c1 = 1.0 - b1.powi(t);
        let c2 = 1.0 - b2.powi(t);
        // x ← x − (lr/c1) · m / (√v/√c2 + ε), which is the update above with the bias
        // corrections moved onto scalars: eight tensor ops on the whole buffer where every
        // gradient is defined, else eight per parameter that has one.
        let step = -self.lr / c1;
        let root_c2 = c2.sqrt();
        tch::no_grad(|| {
            if grads.iter().all(Tensor::defined) {
                let parts: Vec<Tensor> = grads.iter().map(|g| g.reshape([-1])).collect();
                let g = Tensor::cat(&parts, 0);
                step_in_place(
                    &self.flat,
                    &self.m,
                    &self.v,
                    &g,
                    (b1, b2, eps, step, root_c2),
                );
                return;
            }
            for (i, ((_, p), g)) in self.params.iter().zip(grads).enumerate() {
                if g.defined() {
                    let c = (b1, b2, eps, step, root_c2);
                    step_in_place(p, &self.m_views[i], &self.v_views[i], g, c);
                }
            }
        });
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len() + 1);
        for (i, (name, _)) in self.params.iter().enumerate() {
            out.push((format!("{name}.m"), self.m_views[i].copy()));
            out.push((format!("{name}.v"), self.v_views[i].copy()));
        }
        out.push(("adam.t".into(), Tensor::from_slice(&[self.t as i64])));
        out
    }

    fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        for (i, (name, _)) in self.params.iter().enumerate() {
            restore_into(named, &format!("{name}.m"), &mut self.m_views[i])?;
            restore_into(named, &format!("{name}.v"), &mut self.v_views[i])?;
        }
        let t = named
            .get("adam.t")
            .context("optimizer state `adam.t` is missing from the checkpoint")?;
        self.t = u64::try_from(t.f_int64_value(&[0])?).context("negative adam.t")?;
        Ok(())
    }
}

/// One Adam step of `x` with gradient `g` and moments `m`, `v`, in place; `c` is (β₁, β₂, ε,
/// −lr/(1 − β₁ᵗ), √(1 − β₂ᵗ)).
fn step_in_place(x: &Tensor, m: &Tensor, v: &Tensor, g: &Tensor, c: (f64, f64, f64, f64, f64)) {
    let (b1, b2, eps, step, root_c2) = c;
    let _ = m.shallow_clone().lerp_(g, 1.0 - b1);
    let _ = v.shallow_clone().lerp_(&g.square(), 1.0 - b2);
    let mut denom = v.sqrt();
    let _ = denom.g_div_scalar_(root_c2).g_add_scalar_(eps);
    let _ = x.shallow_clone().addcdiv_(&(m * step), &denom);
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
