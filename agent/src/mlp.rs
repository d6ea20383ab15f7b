//! The two-fully-connected-layer network every part of the paper uses (Table 2: "2FC"):
//! input → hidden (ReLU) → output, on tch. The belief model's nets are these; DDPG's are
//! computed in Rust memory by [`crate::dense`], which reads this net's variables.

use tch::nn::{self, Module};
use tch::Tensor;

/// Linear → ReLU → Linear.
#[derive(Debug)]
pub struct Mlp2 {
    hidden: nn::Linear,
    output: nn::Linear,
}

impl Mlp2 {
    /// A network `input → hidden → output` under the var-store path `p` (variables
    /// `fc1.weight`, `fc1.bias`, `fc2.weight`, `fc2.bias`).
    pub fn new(p: &nn::Path<'_>, input: i64, hidden: i64, output: i64) -> Mlp2 {
        Mlp2 {
            hidden: nn::linear(p / "fc1", input, hidden, Default::default()),
            output: nn::linear(p / "fc2", hidden, output, Default::default()),
        }
    }
}

impl Module for Mlp2 {
    fn forward(&self, x: &Tensor) -> Tensor {
        self.output.forward(&self.hidden.forward(x).relu())
    }
}
