//! DDPG's replay memory (Table 2: 3e5 transitions): a ring of rows in Rust memory, one row per
//! transition, S | A | R | S' | terminated, so that a batch is one gather of rows
//! (docs/agent.md Sec. 3, "Replay memory") that DDPG's update reads in place.

use anyhow::Result;
use std::collections::HashMap;
use tch::{Kind, Tensor};

use crate::tensor_ring::RingIndex;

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

impl Transitions {
    /// The batch as rows S | A | R | S' | terminated, `[B, 2d + 4]`.
    pub fn rows(&self) -> Tensor {
        Tensor::cat(
            &[
                &self.state,
                &self.action,
                &self.reward,
                &self.next_state,
                &self.terminated,
            ],
            1,
        )
    }
}

/// The rows of a tensor `[n, width]` as `f32`s, copied out, and n.
pub(crate) fn rows_of(t: &Tensor, width: usize) -> (Vec<f32>, usize) {
    let size = t.size();
    assert!(
        size.len() == 2 && size[1] as usize == width,
        "a batch of width {width}, not {size:?}"
    );
    let n = size[0] as usize;
    let mut v = vec![0.0; n * width];
    t.to_kind(Kind::Float)
        .contiguous()
        .copy_data(&mut v, n * width);
    (v, n)
}

/// The fields of a stored transition, in the order of a row, with their checkpoint names.
const FIELDS: [&str; 5] = ["state", "action", "reward", "next_state", "terminated"];

/// The ring buffer: `capacity` rows of `width` floats, the oldest overwritten when full.
#[derive(Debug)]
pub struct ReplayBuffer {
    rows: Vec<f32>,
    /// The width of each field in a row, in [`FIELDS`] order.
    widths: [usize; 5],
    width: usize,
    index: RingIndex,
}

impl ReplayBuffer {
    /// Room for `capacity` (> 0) transitions of states of width `state_dim`. The rows are
    /// zeroed memory that the system maps on first write.
    pub fn new(capacity: usize, state_dim: usize, action_dim: usize) -> ReplayBuffer {
        let widths = [state_dim, action_dim, 1, state_dim, 1];
        let width = widths.iter().sum();
        ReplayBuffer {
            rows: vec![0.0; capacity * width],
            widths,
            width,
            index: RingIndex::new(capacity),
        }
    }

    /// Floats per row: 2d + action width + 2.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Forgets every transition.
    pub fn clear(&mut self) {
        self.index.clear();
    }

    /// Appends a batch of `k` transitions, overwriting the oldest when full.
    pub fn push(&mut self, t: &Transitions) {
        let (new, k) = rows_of(&t.rows(), self.width);
        for (row, slot) in new.chunks_exact(self.width).zip(self.index.advance(k)) {
            let at = slot * self.width;
            self.rows[at..at + self.width].copy_from_slice(row);
        }
    }

    /// Writes `batch` transitions drawn uniformly with replacement by `rng` into `out`, one
    /// row after another (`batch` × [`ReplayBuffer::width`] floats).
    pub fn sample_rows(&self, batch: usize, rng: &mut impl rand::Rng, out: &mut Vec<f32>) {
        out.clear();
        out.reserve(batch * self.width);
        for slot in self.index.draw(batch, rng) {
            let at = slot * self.width;
            out.extend_from_slice(&self.rows[at..at + self.width]);
        }
    }

    /// `batch` transitions drawn as by [`ReplayBuffer::sample_rows`], as tensors whose
    /// fields are views of one `[batch, width]` tensor.
    pub fn sample(&self, batch: usize, rng: &mut impl rand::Rng) -> Transitions {
        let mut rows = Vec::new();
        self.sample_rows(batch, rng, &mut rows);
        let rows = Tensor::from_slice(&rows).view([batch as i64, self.width as i64]);
        let [state, action, reward, next_state, terminated] = self.fields(&rows);
        Transitions {
            state,
            action,
            reward,
            next_state,
            terminated,
        }
    }

    /// The fields of `rows`, views in [`FIELDS`] order.
    fn fields(&self, rows: &Tensor) -> [Tensor; 5] {
        let mut start = 0;
        self.widths.map(|w| {
            let v = rows.narrow(1, start, w as i64);
            start += w as i64;
            v
        })
    }

    /// Every row, `[capacity, width]`, a copy.
    fn all_rows(&self) -> Tensor {
        let capacity = self.index.capacity() as i64;
        Tensor::from_slice(&self.rows).view([capacity, self.width as i64])
    }

    /// The buffer's fields and counters, named, for a checkpoint: each field as a tensor of
    /// its own (`replay.state`, …, `[capacity, w]`), and `replay.counters` (length, next row).
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let rows = self.all_rows();
        FIELDS
            .iter()
            .zip(self.fields(&rows))
            .map(|(name, v)| (format!("replay.{name}"), v.contiguous()))
            .chain([self.index.state("replay")])
            .collect()
    }

    /// Restores [`ReplayBuffer::state`].
    pub fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        let rows = self.all_rows();
        for (name, mut view) in FIELDS.iter().zip(self.fields(&rows)) {
            crate::optim::restore_into(named, &format!("replay.{name}"), &mut view)?;
        }
        self.index.load_state("replay", named)?;
        let n = self.rows.len();
        rows.copy_data(&mut self.rows, n);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn transitions(k: i64, base: f64) -> Transitions {
        let f = (Kind::Float, Device::Cpu);
        let col = |w: i64, offset: f64| {
            (Tensor::arange(k * w, f).view([k, w]) + base + offset).to_kind(Kind::Float)
        };
        Transitions {
            state: col(3, 0.0),
            action: col(2, 100.0),
            reward: col(1, 200.0),
            next_state: col(3, 300.0),
            terminated: col(1, 400.0),
        }
    }

    /// Every sampled row is a stored transition, field for field, whatever rows are drawn.
    #[test]
    fn a_sampled_row_is_a_stored_transition_field_for_field() {
        let mut r = ReplayBuffer::new(8, 3, 2);
        r.push(&transitions(5, 0.0));
        assert_eq!(r.len(), 5);
        let b = r.sample(32, &mut rand_pcg::Pcg64Mcg::new(3));
        assert_eq!(b.state.size(), [32, 3]);
        assert_eq!(
            (b.action.size(), b.reward.size()),
            (vec![32, 2], vec![32, 1])
        );
        assert_eq!(
            (b.next_state.size(), b.terminated.size()),
            (vec![32, 3], vec![32, 1])
        );
        // Row i of `transitions` has state 3i, 3i+1, 3i+2; the other fields follow from it.
        let s = Vec::<f32>::try_from(b.state.contiguous().view([-1])).unwrap();
        let a = Vec::<f32>::try_from(b.action.contiguous().view([-1])).unwrap();
        let rw = Vec::<f32>::try_from(b.reward.contiguous().view([-1])).unwrap();
        let s2 = Vec::<f32>::try_from(b.next_state.contiguous().view([-1])).unwrap();
        let d = Vec::<f32>::try_from(b.terminated.contiguous().view([-1])).unwrap();
        let mut drawn = std::collections::BTreeSet::new();
        for j in 0..32 {
            let i = s[3 * j] / 3.0;
            assert!(i == i.floor() && (0.0..5.0).contains(&i), "{i}");
            drawn.insert(i as i64);
            assert_eq!(
                &s[3 * j..3 * j + 3],
                [3.0 * i, 3.0 * i + 1.0, 3.0 * i + 2.0]
            );
            assert_eq!(&a[2 * j..2 * j + 2], [2.0 * i + 100.0, 2.0 * i + 101.0]);
            assert_eq!(rw[j], i + 200.0);
            assert_eq!(s2[3 * j], 3.0 * i + 300.0);
            assert_eq!(d[j], i + 400.0);
        }
        assert!(drawn.len() > 1, "draws differ");
    }

    /// A checkpoint holds each field as its own tensor under the names it had before the
    /// rows were one tensor, and a round trip restores rows and counters.
    #[test]
    fn a_checkpoint_keeps_the_field_names_and_restores_rows_and_counters() {
        let mut r = ReplayBuffer::new(4, 3, 2);
        r.push(&transitions(6, 0.5));
        let named: HashMap<String, Tensor> = r.state().into_iter().collect();
        let mut keys: Vec<&str> = named.keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "replay.action",
                "replay.counters",
                "replay.next_state",
                "replay.reward",
                "replay.state",
                "replay.terminated"
            ]
        );
        assert_eq!(named["replay.state"].size(), [4, 3]);
        let mut back = ReplayBuffer::new(4, 3, 2);
        back.load_state(&named).unwrap();
        assert_eq!(back.len(), 4);
        assert_eq!(back.rows, r.rows);
        // The next push lands where the original's would.
        r.push(&transitions(1, 9.0));
        back.push(&transitions(1, 9.0));
        assert_eq!(back.rows, r.rows);
        // A field of the wrong width is named in the error.
        let mut bad = named;
        bad.insert(
            "replay.action".into(),
            Tensor::zeros([4, 3], (Kind::Float, Device::Cpu)),
        );
        let err = back.load_state(&bad).unwrap_err().to_string();
        assert!(err.contains("replay.action"), "{err}");
    }
}
