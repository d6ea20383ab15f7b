//! Baseline policies of docs/model.md Sec. 12: `random` (the paper's benchmark), `lawnmower` (a
//! classical carpet search) and `oracle` (pursuit of the truth, the physical upper bound).

mod lawnmower;
mod oracle;
mod random;
mod steering;

pub use lawnmower::Lawnmower;
pub use oracle::Oracle;
pub use random::RandomPolicy;
pub use steering::steer_towards;

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

use super::observation::{Observation, Truth};

/// A policy that maps what it may see to an action in [−1, 1]².
pub trait Policy: Send {
    /// The action for this step. `truth` is given only to policies that ask for it.
    fn act(&mut self, observation: &Observation, truth: Option<&Truth>) -> [f64; 2];
    /// Forget the previous episode.
    fn reset(&mut self, seed: u64);
    /// Whether [`Policy::act`] needs the privileged truth.
    fn needs_truth(&self) -> bool {
        false
    }
}

/// The baseline policies by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyKind {
    /// Uniform actions in [−1, 1]².
    Random,
    /// Carpet search, then pursuit of the radar estimate.
    Lawnmower,
    /// Pursuit of the true station position.
    Oracle,
}

impl PolicyKind {
    /// All baselines.
    pub const ALL: [PolicyKind; 3] = [
        PolicyKind::Random,
        PolicyKind::Lawnmower,
        PolicyKind::Oracle,
    ];

    /// The lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            PolicyKind::Random => "random",
            PolicyKind::Lawnmower => "lawnmower",
            PolicyKind::Oracle => "oracle",
        }
    }

    /// A fresh policy of this kind seeded with `seed`.
    pub fn build(self, seed: u64) -> Box<dyn Policy> {
        let mut p: Box<dyn Policy> = match self {
            PolicyKind::Random => Box::new(RandomPolicy::new(seed)),
            PolicyKind::Lawnmower => Box::new(Lawnmower::default()),
            PolicyKind::Oracle => Box::new(Oracle),
        };
        p.reset(seed);
        p
    }
}

impl fmt::Display for PolicyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PolicyKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "random" => Ok(PolicyKind::Random),
            "lawnmower" => Ok(PolicyKind::Lawnmower),
            "oracle" => Ok(PolicyKind::Oracle),
            other => Err(format!(
                "unknown policy `{other}`: allowed random, lawnmower or oracle"
            )),
        }
    }
}
