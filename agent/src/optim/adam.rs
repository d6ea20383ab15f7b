//! Adam (Kingma & Ba 2015, Algorithm 1) with bias correction: DDPG's optimizer (Table 2).
//!
//!   m ← β₁ m + (1 − β₁) g,  v ← β₂ v + (1 − β₂) g²,
//!   x ← x − lr · (m / (1 − β₁ᵗ)) / (√(v / (1 − β₂ᵗ)) + ε)

use anyhow::{Context, Result};
use std::collections::HashMap;
use std::ops::Range;
use tch::Tensor;

use super::{restore_into, Optimizer};

/// Adam over a set of named parameters, held in one flat buffer ([`super::flatten`]). The
/// moments live in Rust memory and a step is one pass over them: for a DDPG net's 10 000
/// parameters, eight elementwise tensor ops cost more than their arithmetic
/// (docs/agent.md Sec. 3, "One buffer per network").
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Tensor)>,
    /// Each parameter's elements in the buffer.
    ranges: Vec<Range<usize>>,
    /// The parameters' storage.
    flat: Tensor,
    m: Vec<f32>,
    v: Vec<f32>,
    /// The parameters and the gradient as read for a step (kept to spare the allocation).
    x: Vec<f32>,
    g: Vec<f32>,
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
        let ranges = super::ranges_of(&params);
        let n = flat.numel();
        Adam {
            m: vec![0.0; n],
            v: vec![0.0; n],
            x: vec![0.0; n],
            g: vec![0.0; n],
            ranges,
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

    /// One step of every element of parameters held by the caller, `x`, from the gradient
    /// `g`, both laid out like [`Adam::flat`] (DDPG keeps its parameters in Rust memory,
    /// docs/agent.md Sec. 3); [`Adam::flat`] is left as it was.
    pub fn step_slice(&mut self, x: &mut [f32], g: &[f32]) {
        assert!(
            x.len() == self.m.len() && g.len() == x.len(),
            "Adam: a buffer of another size"
        );
        let whole = 0..x.len();
        self.pass(x, g, std::slice::from_ref(&whole));
    }

    /// One step of the elements in `ranges`, whose gradient is in `self.g`, on the buffer.
    fn step(&mut self, ranges: &[Range<usize>]) {
        let n = self.x.len();
        let (mut x, g) = (std::mem::take(&mut self.x), std::mem::take(&mut self.g));
        self.flat.copy_data(&mut x, n);
        self.pass(&mut x, &g, ranges);
        let t = Tensor::from_slice(&x).to_device(self.flat.device());
        tch::no_grad(|| self.flat.shallow_clone().copy_(&t));
        (self.x, self.g) = (x, g);
    }

    /// Sets the learning rate of the steps to come (its moments stay as they are).
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// The step of the elements of `x` in `ranges` from the gradient `g`:
    ///
    ///   m ← m + (1 − β₁)(g − m),  v ← v + (1 − β₂)(g² − v),
    ///   x ← x + (−lr/(1 − β₁ᵗ)) · m / (√v / √(1 − β₂ᵗ) + ε),
    ///
    /// the update above with the bias corrections moved onto scalars.
    fn pass(&mut self, x: &mut [f32], g: &[f32], ranges: &[Range<usize>]) {
        self.t += 1;
        let t = self.t as i32;
        let c1 = 1.0 - self.beta1.powi(t);
        let c2 = 1.0 - self.beta2.powi(t);
        let (w1, w2) = ((1.0 - self.beta1) as f32, (1.0 - self.beta2) as f32);
        let (step, root_c2, eps) = ((-self.lr / c1) as f32, c2.sqrt() as f32, self.eps as f32);
        crate::simd::widest(
            #[inline(always)]
            || {
                for r in ranges {
                    let (x, g) = (&mut x[r.clone()], &g[r.clone()]);
                    let (m, v) = (&mut self.m[r.clone()], &mut self.v[r.clone()]);
                    for (((x, &g), m), v) in x.iter_mut().zip(g).zip(m).zip(v) {
                        *m += w1 * (g - *m);
                        *v += w2 * (g * g - *v);
                        *x += (*m * step) / (v.sqrt() / root_c2 + eps);
                    }
                }
            },
        );
    }
}

impl Optimizer for Adam {
    fn parameters(&self) -> &[(String, Tensor)] {
        &self.params
    }

    fn apply(&mut self, grads: &[Tensor]) {
        let mut defined = Vec::with_capacity(grads.len());
        for (r, g) in self.ranges.iter().zip(grads) {
            if g.defined() {
                g.copy_data(&mut self.g[r.clone()], r.len());
                defined.push(r.clone());
            }
        }
        self.step(&defined);
    }

    fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len() + 1);
        for ((name, p), r) in self.params.iter().zip(&self.ranges) {
            let as_param = |x: &[f32]| Tensor::from_slice(x).view(p.size().as_slice());
            out.push((format!("{name}.m"), as_param(&self.m[r.clone()])));
            out.push((format!("{name}.v"), as_param(&self.v[r.clone()])));
        }
        out.push(("adam.t".into(), Tensor::from_slice(&[self.t as i64])));
        out
    }

    fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        for ((name, p), r) in self.params.iter().zip(&self.ranges) {
            for (suffix, dst) in [("m", &mut self.m), ("v", &mut self.v)] {
                let mut t =
                    Tensor::zeros(p.size().as_slice(), (tch::Kind::Float, tch::Device::Cpu));
                restore_into(named, &format!("{name}.{suffix}"), &mut t)?;
                t.copy_data(&mut dst[r.clone()], r.len());
            }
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

    /// A checkpoint of the moments and step count, restored into a fresh optimizer over
    /// the same values, continues the same updates; a parameter without a gradient is left
    /// alone, its moments too.
    #[test]
    fn a_restored_state_continues_the_updates_and_undefined_gradients_skip() {
        let make = || {
            let vs = nn::VarStore::new(Device::Cpu);
            let root = vs.root();
            let a = root.var_copy("a", &Tensor::from_slice(&[0.5f32, -1.0]));
            let b = root.var_copy("b", &Tensor::from_slice(&[2.0f32]));
            let adam = Adam::new(super::super::named_parameters(&vs), 1e-2, 0.9, 0.999, 1e-8);
            (vs, a, b, adam)
        };
        let grads = |k: f32| {
            [
                Tensor::from_slice(&[k, -2.0 * k]),
                Tensor::from_slice(&[3.0 * k]),
            ]
        };
        let (_vs, a, b, mut one) = make();
        for k in 1..=3 {
            one.apply(&grads(k as f32));
        }
        let named: HashMap<String, Tensor> = one.state().into_iter().collect();
        let (_vs2, a2, b2, mut two) = make();
        tch::no_grad(|| {
            a2.shallow_clone().copy_(&a);
            b2.shallow_clone().copy_(&b);
        });
        two.load_state(&named).unwrap();
        one.apply(&grads(4.0));
        two.apply(&grads(4.0));
        assert!(a.equal(&a2) && b.equal(&b2), "the same fourth step");
        let b_before = b.copy();
        one.apply(&[Tensor::from_slice(&[1.0f32, 1.0]), Tensor::new()]);
        assert!(b.equal(&b_before), "no gradient, no step");
        let after: HashMap<String, Tensor> = one.state().into_iter().collect();
        assert!(after["b.m"].equal(&named_after(&two, "b.m")));
        assert!(!after["a.m"].equal(&named_after(&two, "a.m")));
    }

    fn named_after(adam: &Adam, key: &str) -> Tensor {
        adam.state()
            .into_iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v)
            .unwrap()
    }
}
