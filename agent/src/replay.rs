//! DDPG's replay memory (Table 2: 3e5 transitions): preallocated tensors and a ring index
//! ([`TensorRing`]), the shape of tch-rs's DDPG example.

use anyhow::Result;
use std::collections::HashMap;
use tch::{Device, Kind, Tensor};

use crate::tensor_ring::TensorRing;

/// A batch of transitions (S, A, R, S', terminated).
#[derive(Debug)]
pub struct Transitions {
    /// States `[B, d]`.
    pub state: Tensor,
    /// Actions `[B, 2]`.
    pub action: Tensor,
    /// Rewards `[B, 1]`.
    pub reward: Tensor,
    /// Next states `[B, d]`.
    pub next_state: Tensor,
    /// 1 where the episode terminated (destroyed or located), else 0 (timeouts bootstrap),
    /// `[B, 1]`.
    pub terminated: Tensor,
}

/// The ring buffer.
#[derive(Debug)]
pub struct ReplayBuffer {
    ring: TensorRing,
}

impl ReplayBuffer {
    /// Room for `capacity` transitions of states of width `state_dim`.
    pub fn new(capacity: usize, state_dim: i64, action_dim: i64, device: Device) -> ReplayBuffer {
        let c = capacity as i64;
        let z = |w: i64| Tensor::zeros([c, w], (Kind::Float, device));
        ReplayBuffer {
            ring: TensorRing::new(
                "replay",
                c,
                vec![
                    ("state", z(state_dim), 0),
                    ("action", z(action_dim), 0),
                    ("reward", z(1), 0),
                    ("next_state", z(state_dim), 0),
                    ("terminated", z(1), 0),
                ],
            ),
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.ring.len()
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// Forgets every transition.
    pub fn clear(&mut self) {
        self.ring.clear();
    }

    /// Appends a batch of `k` transitions, overwriting the oldest when full.
    pub fn push(&mut self, t: &Transitions) {
        self.ring
            .push(&[&t.state, &t.action, &t.reward, &t.next_state, &t.terminated]);
    }

    /// `batch` transitions drawn uniformly with replacement by `rng`.
    pub fn sample(&self, batch: usize, rng: &mut impl rand::Rng) -> Transitions {
        let [state, action, reward, next_state, terminated]: [Tensor; 5] = self
            .ring
            .sample(batch, rng)
            .try_into()
            .expect("five columns");
        Transitions {
            state,
            action,
            reward,
            next_state,
            terminated,
        }
    }

    /// The buffer's tensors and counters, named, for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.ring.state()
    }

    /// Restores [`ReplayBuffer::state`].
    pub fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        self.ring.load_state(named)
    }
}
