//! Optimizers written on tensors, so that their state is ours to checkpoint: AdaDelta (the
//! belief model's, Table 2; tch has none) and Adam (DDPG's, Table 2).

mod adadelta;
mod adam;

pub use adadelta::AdaDelta;
pub use adam::Adam;

use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use tch::nn::VarStore;
use tch::Tensor;

/// The named parameters of a var store, sorted by name so that optimizer state lines up with
/// them whatever order the variables were created in.
pub fn named_parameters(vs: &VarStore) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Moves `params` into one new contiguous buffer, in their order, and returns the buffer:
/// each parameter keeps its name, shape and values, and becomes a view of its slice. An
/// elementwise update of the buffer is then one op for all of them instead of one per
/// parameter (tch's `VarStore::load` and `VarStore::copy` write into the views in place).
pub fn flatten(params: &[(String, Tensor)]) -> Tensor {
    tch::no_grad(|| {
        let parts: Vec<Tensor> = params.iter().map(|(_, p)| p.reshape([-1])).collect();
        let flat = Tensor::cat(&parts, 0);
        for ((_, p), slice) in params.iter().zip(views_of(&flat, params)) {
            p.shallow_clone().set_data(&slice);
        }
        flat
    })
}

/// Where each parameter's elements lie in the one buffer of [`flatten`], in order.
pub fn ranges_of(params: &[(String, Tensor)]) -> Vec<std::ops::Range<usize>> {
    let mut start = 0;
    params
        .iter()
        .map(|(_, p)| {
            let r = start..start + p.numel();
            start = r.end;
            r
        })
        .collect()
}

/// The slices of `flat` that the parameters' own shapes cut it into, in order: views that
/// share its storage.
pub fn views_of(flat: &Tensor, params: &[(String, Tensor)]) -> Vec<Tensor> {
    params
        .iter()
        .zip(ranges_of(params))
        .map(|((_, p), r)| {
            flat.narrow(0, r.start as i64, r.len() as i64)
                .view(p.size().as_slice())
        })
        .collect()
}

/// What every optimizer here offers.
pub trait Optimizer {
    /// The parameters it updates.
    fn parameters(&self) -> &[(String, Tensor)];
    /// One update from `grads`, one per parameter in order (an undefined one leaves its
    /// parameter alone).
    fn apply(&mut self, grads: &[Tensor]);
    /// Its state (moments, step count), named for a checkpoint.
    fn state(&self) -> Vec<(String, Tensor)>;
    /// Restores [`Optimizer::state`].
    fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()>;

    /// The gradients of `loss` with respect to the parameters (and nothing else: other
    /// tensors of the graph, such as the critic's weights under the actor's loss, get none, and
    /// nothing accumulates in `.grad()`), optionally rescaled to a global norm of at most
    /// `max_norm` (> 0), then one update. Returns the gradient norm before clipping where
    /// clipping is on, else NaN (it is not computed).
    fn minimize(&mut self, loss: &Tensor, max_norm: f64) -> f64 {
        let params: Vec<&Tensor> = self.parameters().iter().map(|(_, p)| p).collect();
        let mut grads = Tensor::run_backward(&[loss], &params, false, false);
        let mut norm = f64::NAN;
        if max_norm > 0.0 {
            norm = tch::no_grad(|| {
                let squares: Vec<Tensor> = grads
                    .iter()
                    .filter(|g| g.defined())
                    .map(|g| g.square().sum(tch::Kind::Double))
                    .collect();
                if squares.is_empty() {
                    return 0.0;
                }
                Tensor::stack(&squares, 0)
                    .sum(tch::Kind::Double)
                    .sqrt()
                    .double_value(&[])
            });
            if norm > max_norm {
                let scale = max_norm / (norm + 1e-6);
                tch::no_grad(|| {
                    for g in grads.iter_mut().filter(|g| g.defined()) {
                        let _ = g.g_mul_scalar_(scale);
                    }
                });
            }
        }
        self.apply(&grads);
        norm
    }
}

/// Copies a named state tensor into `dst`, checking that it exists and has the same shape.
pub(crate) fn restore_into(
    named: &HashMap<String, Tensor>,
    key: &str,
    dst: &mut Tensor,
) -> Result<()> {
    let src = named
        .get(key)
        .with_context(|| format!("optimizer state `{key}` is missing from the checkpoint"))?;
    if src.size() != dst.size() {
        bail!(
            "optimizer state `{key}` has shape {:?}, the model expects {:?}",
            src.size(),
            dst.size()
        );
    }
    tch::no_grad(|| dst.copy_(&src.to_kind(dst.kind())));
    Ok(())
}
