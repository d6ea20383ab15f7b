//! The two-fully-connected-layer network every part of the paper uses (Table 2: "2FC"):
//! input → hidden (ReLU) → output, with its backward pass written out (docs/agent.md Sec. 3,
//! "DDPG's gradients by hand") for DDPG, whose two nets are these and nothing more.
//!
//! With x the input (B × n), W₁, b₁, W₂, b₂ the layers (torch's layout: a weight is
//! out × in), z = x W₁ᵀ + b₁, h = relu(z) and y = h W₂ᵀ + b₂, and g = ∂L/∂y (B × m):
//!
//!   ∂L/∂W₂ = gᵀ h,   ∂L/∂b₂ = Σ_rows g,   ∂L/∂z = (g W₂) ⊙ [h > 0],
//!   ∂L/∂W₁ = (∂L/∂z)ᵀ x,   ∂L/∂b₁ = Σ_rows ∂L/∂z,   ∂L/∂x = (∂L/∂z) W₁.

use anyhow::{Context, Result};
use tch::nn::{self, Module};
use tch::{Kind, Tensor};

/// Linear → ReLU → Linear.
#[derive(Debug)]
pub struct Mlp2 {
    hidden: nn::Linear,
    output: nn::Linear,
}

/// What a forward pass keeps for the backward pass.
#[derive(Debug)]
pub struct Pass {
    /// h = relu(x W₁ᵀ + b₁).
    pub hidden: Tensor,
    /// y = h W₂ᵀ + b₂.
    pub output: Tensor,
}

/// Where [`Mlp2::backward`] writes the gradients of the four parameters: views of one flat
/// buffer laid out like an optimizer's parameter buffer, so that the optimizer takes the
/// gradient in one piece.
#[derive(Debug)]
pub struct Mlp2Grads {
    /// The whole gradient, element for element beside the parameters' buffer.
    pub flat: Tensor,
    w1: Tensor,
    b1: Tensor,
    w2: Tensor,
    b2: Tensor,
}

impl Mlp2Grads {
    /// A zeroed gradient buffer for the network under var-store path `prefix` (as in
    /// "actor"), laid out like `params` (an optimizer's named parameters, in its order).
    pub fn beside(prefix: &str, params: &[(String, Tensor)]) -> Result<Mlp2Grads> {
        let n = crate::optim::ranges_of(params).last().map_or(0, |r| r.end) as i64;
        let flat = params
            .first()
            .map(|(_, p)| Tensor::zeros([n], (p.kind(), p.device())))
            .context("an optimizer without parameters")?;
        let views = crate::optim::views_of(&flat, params);
        let find = |name: &str| -> Result<Tensor> {
            let full = format!("{prefix}.{name}");
            params
                .iter()
                .zip(&views)
                .find(|((n, _), _)| *n == full)
                .map(|(_, v)| v.shallow_clone())
                .with_context(|| format!("no parameter `{full}` for the hand-written gradient"))
        };
        Ok(Mlp2Grads {
            w1: find("fc1.weight")?,
            b1: find("fc1.bias")?,
            w2: find("fc2.weight")?,
            b2: find("fc2.bias")?,
            flat,
        })
    }
}

impl Mlp2 {
    /// A network `input → hidden → output` under the var-store path `p`.
    pub fn new(p: &nn::Path<'_>, input: i64, hidden: i64, output: i64) -> Mlp2 {
        Mlp2 {
            hidden: nn::linear(p / "fc1", input, hidden, Default::default()),
            output: nn::linear(p / "fc2", hidden, output, Default::default()),
        }
    }

    /// The forward pass, keeping what [`Mlp2::backward`] needs. Call it under
    /// `tch::no_grad`: the hand-written backward pass needs no autograd graph.
    pub fn forward_kept(&self, x: &Tensor) -> Pass {
        self.pass_from(x.linear(&self.hidden.ws, self.hidden.bs.as_ref()))
    }

    /// The first layer's pre-activation from the input's leading columns alone,
    /// `lead` W₁[:, ..k]ᵀ + b₁ (k = `lead`'s width): two passes whose inputs share their
    /// leading columns share this, and [`Mlp2::forward_kept_after`] finishes each.
    pub fn leading_part(&self, lead: &Tensor) -> Tensor {
        let k = lead.size()[1];
        lead.linear(&self.hidden.ws.narrow(1, 0, k), self.hidden.bs.as_ref())
    }

    /// [`Mlp2::forward_kept`] of the input [lead | rest], given `leading` =
    /// [`Mlp2::leading_part`] of lead.
    pub fn forward_kept_after(&self, leading: &Tensor, rest: &Tensor) -> Pass {
        let w = rest.size()[1];
        let k = self.hidden.ws.size()[1] - w;
        self.pass_from(leading.addmm(rest, &self.hidden.ws.narrow(1, k, w).tr()))
    }

    /// The pass from the first layer's pre-activation z: h = relu(z), y = h W₂ᵀ + b₂.
    fn pass_from(&self, z: Tensor) -> Pass {
        let hidden = z.relu();
        let output = hidden.linear(&self.output.ws, self.output.bs.as_ref());
        Pass { hidden, output }
    }

    /// The backward pass of `dy` = ∂L/∂y (B × out) through the pass on `x` that kept
    /// `hidden`: writes ∂L/∂θ into `grads`, overwriting what they held.
    pub fn backward(&self, x: &Tensor, hidden: &Tensor, dy: &Tensor, grads: &Mlp2Grads) {
        let _ = dy.tr().mm_out(&grads.w2, hidden);
        let _ = dy.sum_intlist_out(&grads.b2, [0i64].as_slice(), false, Kind::Float);
        let dz = self.hidden_gradient(hidden, dy);
        // ∂L/∂W₁ = dzᵀ x, computed as its transpose xᵀ dz and copied across: at these
        // shapes the fastest of the forms measured (docs/agent.md Sec. 3).
        grads.w1.shallow_clone().copy_(&x.tr().mm(&dz).tr());
        let _ = dz.sum_intlist_out(&grads.b1, [0i64].as_slice(), false, Kind::Float);
    }

    /// ∂L/∂x for the input columns `start..start + len` only, from `dy` = ∂L/∂y through the
    /// pass that kept `hidden`: (∂L/∂z) W₁[:, cols]. The parameters get no gradient. A `dy`
    /// of one row stands for the same gradient at every row.
    pub fn input_gradient(&self, hidden: &Tensor, dy: &Tensor, start: i64, len: i64) -> Tensor {
        // (W₁[:, cols])ᵀ (∂L/∂z)ᵀ, transposed: a product with the narrow columns as its right
        // factor is four times slower at these shapes.
        let w1 = self.hidden.ws.narrow(1, start, len).tr().contiguous();
        w1.mm(&self.hidden_gradient(hidden, dy).tr()).tr()
    }

    /// ∂L/∂z = (dy W₂) ⊙ [h > 0].
    fn hidden_gradient(&self, hidden: &Tensor, dy: &Tensor) -> Tensor {
        hidden.threshold_backward(&dy.mm(&self.output.ws), 0.0)
    }
}

impl Module for Mlp2 {
    fn forward(&self, x: &Tensor) -> Tensor {
        self.output.forward(&self.hidden.forward(x).relu())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// The split forward pass is the whole one, and the gradient of a loss with respect to
    /// the input's last columns is autograd's, for a `dy` given per row and for one row
    /// broadcast.
    #[test]
    fn the_split_pass_and_the_input_gradient_are_autograds() {
        let vs = nn::VarStore::new(Device::Cpu);
        let net = Mlp2::new(&(vs.root() / "n"), 5, 16, 3);
        let f = (Kind::Float, Device::Cpu);
        let x = Tensor::randn([8, 5], f);
        let whole = tch::no_grad(|| net.forward_kept(&x));
        let split = tch::no_grad(|| {
            net.forward_kept_after(&net.leading_part(&x.narrow(1, 0, 3)), &x.narrow(1, 3, 2))
        });
        let gap = |a: &Tensor, b: &Tensor| (a - b).abs().max().double_value(&[]);
        assert!(gap(&whole.output, &split.output) < 1e-5);
        assert!(gap(&whole.hidden, &split.hidden) < 1e-5);
        assert!(gap(&whole.output, &net.forward(&x)) < 1e-5);
        for dy in [Tensor::randn([8, 3], f), Tensor::randn([1, 3], f)] {
            let xg = x.copy().set_requires_grad(true);
            let loss = (net.forward(&xg) * &dy).sum(Kind::Float);
            let reference = Tensor::run_backward(&[loss], &[&xg], false, false)
                .pop()
                .unwrap()
                .narrow(1, 3, 2);
            let by_hand = tch::no_grad(|| net.input_gradient(&whole.hidden, &dy, 3, 2));
            assert_eq!(by_hand.size(), [8, 2]);
            assert!(
                gap(&by_hand, &reference) < 1e-5,
                "dy of {} rows",
                dy.size()[0]
            );
        }
    }
}
