//! DDPG's replay memory (Table 2: 3e5 transitions): preallocated tensors and a ring index,
//! the shape of tch-rs's DDPG example.

use anyhow::Result;
use std::collections::HashMap;
use tch::{Device, Kind, Tensor};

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
    data: Transitions,
    capacity: i64,
    len: i64,
    next: i64,
}

impl ReplayBuffer {
    /// Room for `capacity` transitions of states of width `state_dim`.
    pub fn new(capacity: usize, state_dim: i64, action_dim: i64, device: Device) -> ReplayBuffer {
        let c = capacity as i64;
        let z = |w: i64| Tensor::zeros([c, w], (Kind::Float, device));
        ReplayBuffer {
            data: Transitions {
                state: z(state_dim),
                action: z(action_dim),
                reward: z(1),
                next_state: z(state_dim),
                terminated: z(1),
            },
            capacity: c,
            len: 0,
            next: 0,
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends a batch of `k` transitions, overwriting the oldest when full.
    pub fn push(&mut self, t: &Transitions) {
        let k = t.state.size()[0];
        if k == 0 {
            return;
        }
        let idx: Vec<i64> = (0..k).map(|j| (self.next + j) % self.capacity).collect();
        let idx = Tensor::from_slice(&idx).to_device(self.data.state.device());
        tch::no_grad(|| {
            let _ = self.data.state.index_copy_(0, &idx, &t.state);
            let _ = self.data.action.index_copy_(0, &idx, &t.action);
            let _ = self.data.reward.index_copy_(0, &idx, &t.reward);
            let _ = self.data.next_state.index_copy_(0, &idx, &t.next_state);
            let _ = self.data.terminated.index_copy_(0, &idx, &t.terminated);
        });
        self.next = (self.next + k) % self.capacity;
        self.len = (self.len + k).min(self.capacity);
    }

    /// `batch` transitions drawn uniformly with replacement (torch's generator).
    pub fn sample(&self, batch: usize) -> Transitions {
        assert!(self.len > 0, "sample from an empty replay buffer");
        let idx = Tensor::randint(self.len, [batch as i64], (Kind::Int64, Device::Cpu))
            .to_device(self.data.state.device());
        let d = &self.data;
        Transitions {
            state: d.state.index_select(0, &idx),
            action: d.action.index_select(0, &idx),
            reward: d.reward.index_select(0, &idx),
            next_state: d.next_state.index_select(0, &idx),
            terminated: d.terminated.index_select(0, &idx),
        }
    }

    /// The buffer's tensors and counters, named, for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let d = &self.data;
        vec![
            ("replay.state".into(), d.state.shallow_clone()),
            ("replay.action".into(), d.action.shallow_clone()),
            ("replay.reward".into(), d.reward.shallow_clone()),
            ("replay.next_state".into(), d.next_state.shallow_clone()),
            ("replay.terminated".into(), d.terminated.shallow_clone()),
            (
                "replay.counters".into(),
                Tensor::from_slice(&[self.len, self.next]),
            ),
        ]
    }

    /// Restores [`ReplayBuffer::state`].
    pub fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        let d = &mut self.data;
        for (key, dst) in [
            ("replay.state", &mut d.state),
            ("replay.action", &mut d.action),
            ("replay.reward", &mut d.reward),
            ("replay.next_state", &mut d.next_state),
            ("replay.terminated", &mut d.terminated),
        ] {
            crate::optim::restore_into(named, key, dst)?;
        }
        let c = named
            .get("replay.counters")
            .ok_or_else(|| anyhow::anyhow!("`replay.counters` is missing from the checkpoint"))?;
        self.len = c.f_int64_value(&[0])?.clamp(0, self.capacity);
        self.next = c.f_int64_value(&[1])?.rem_euclid(self.capacity);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(values: &[f32]) -> Transitions {
        let k = values.len() as i64;
        let col = Tensor::from_slice(values).view([k, 1]);
        Transitions {
            state: col.repeat([1, 3]),
            action: col.repeat([1, 2]),
            reward: col.shallow_clone(),
            next_state: &col.repeat([1, 3]) + 1.0,
            terminated: col.zeros_like(),
        }
    }

    #[test]
    fn ring_overwrites_the_oldest_and_samples_only_what_it_holds() {
        let mut r = ReplayBuffer::new(5, 3, 2, Device::Cpu);
        assert!(r.is_empty());
        r.push(&batch(&[0.0, 1.0, 2.0]));
        assert_eq!(r.len(), 3);
        r.push(&batch(&[3.0, 4.0, 5.0, 6.0]));
        assert_eq!(r.len(), 5);
        // Slots 0 and 1 were overwritten by 5 and 6.
        let rewards = Vec::<f32>::try_from(r.data.reward.view([-1])).unwrap();
        assert_eq!(rewards, vec![5.0, 6.0, 2.0, 3.0, 4.0]);
        tch::manual_seed(1);
        let s = r.sample(1000);
        let sampled = Vec::<f32>::try_from(s.reward.view([-1])).unwrap();
        assert!(sampled.iter().all(|v| (2.0..=6.0).contains(v)));
        for v in 2..=6 {
            assert!(sampled.contains(&(v as f32)), "{v} never sampled");
        }
        // Rows stay together.
        let diff = (&s.next_state - &s.state - 1.0)
            .abs()
            .max()
            .double_value(&[]);
        assert_eq!(diff, 0.0);
        let a_vs_r = (s.action.select(1, 0) - s.reward.view([-1]))
            .abs()
            .max()
            .double_value(&[]);
        assert_eq!(a_vs_r, 0.0);
    }

    #[test]
    fn state_round_trips() {
        let mut r = ReplayBuffer::new(4, 3, 2, Device::Cpu);
        r.push(&batch(&[1.0, 2.0, 3.0, 4.0, 5.0]));
        let named: HashMap<String, Tensor> = r.state().into_iter().collect();
        let mut back = ReplayBuffer::new(4, 3, 2, Device::Cpu);
        back.load_state(&named).unwrap();
        assert_eq!((back.len, back.next), (4, 1));
        assert_eq!(
            Vec::<f32>::try_from(back.data.reward.view([-1])).unwrap(),
            vec![5.0, 2.0, 3.0, 4.0]
        );
    }
}
