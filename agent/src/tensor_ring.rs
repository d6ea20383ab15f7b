//! The agent's two memories' rings: [`RingIndex`], the index under both (DDPG's replay of
//! transitions, in Rust memory, and the belief's stored sequence windows), and [`TensorRing`],
//! a ring of preallocated tensors for the windows. A ring overwrites the oldest entry when
//! full, and a batch is drawn uniformly with replacement by the caller's generator (a Rust one,
//! not torch's: the acting thread and the ELBO's then never share a stream, docs/agent.md
//! Sec. 3).

use std::collections::HashMap;

use anyhow::{anyhow, Result};
use rand::Rng;
use tch::{Device, Tensor};

/// Which slots of a ring of `capacity` entries hold entries, and which the next entry takes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RingIndex {
    capacity: usize,
    len: usize,
    next: usize,
}

impl RingIndex {
    /// An empty ring of `capacity` (> 0) slots.
    pub fn new(capacity: usize) -> RingIndex {
        assert!(capacity > 0, "a ring of no entries");
        RingIndex {
            capacity,
            len: 0,
            next: 0,
        }
    }

    /// Slots in all.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Entries stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets every entry.
    pub fn clear(&mut self) {
        self.len = 0;
        self.next = 0;
    }

    /// Takes the slots of `k` new entries, in order, over the oldest when full.
    pub fn advance(&mut self, k: usize) -> impl Iterator<Item = usize> {
        let (start, capacity) = (self.next, self.capacity);
        self.next = (self.next + k) % capacity;
        self.len = (self.len + k).min(capacity);
        (0..k).map(move |j| (start + j) % capacity)
    }

    /// `batch` stored slots drawn uniformly with replacement by `rng` (as i64: the draws the
    /// rings made when they were indexed by tensors).
    pub fn draw<'a, R: Rng>(
        &self,
        batch: usize,
        rng: &'a mut R,
    ) -> impl Iterator<Item = usize> + 'a {
        assert!(self.len > 0, "sample from an empty memory");
        let len = self.len as i64;
        (0..batch).map(move |_| rng.random_range(0..len) as usize)
    }

    /// The counters for a checkpoint, `[len, next]`, named `prefix.counters`.
    pub fn state(&self, prefix: &str) -> (String, Tensor) {
        (
            format!("{prefix}.counters"),
            Tensor::from_slice(&[self.len as i64, self.next as i64]),
        )
    }

    /// Restores [`RingIndex::state`] from `named`.
    pub fn load_state(&mut self, prefix: &str, named: &HashMap<String, Tensor>) -> Result<()> {
        let key = format!("{prefix}.counters");
        let counters = named
            .get(&key)
            .ok_or_else(|| anyhow!("`{key}` is missing from the checkpoint"))?;
        let (len, next) = (counters.f_int64_value(&[0])?, counters.f_int64_value(&[1])?);
        self.len = len.clamp(0, self.capacity as i64) as usize;
        self.next = next.rem_euclid(self.capacity as i64) as usize;
        Ok(())
    }
}

/// One column: its name in a checkpoint, its tensor and the dimension that indexes entries.
#[derive(Debug)]
struct Column {
    name: &'static str,
    data: Tensor,
    dim: i64,
}

/// The ring.
#[derive(Debug)]
pub struct TensorRing {
    /// The checkpoint names' prefix (`seq`).
    prefix: &'static str,
    columns: Vec<Column>,
    index: RingIndex,
}

impl TensorRing {
    /// A ring of `capacity` entries; each column is `(name, tensor, ring dimension)`, its
    /// tensor of size `capacity` along that dimension.
    pub fn new(
        prefix: &'static str,
        capacity: usize,
        columns: Vec<(&'static str, Tensor, i64)>,
    ) -> TensorRing {
        let columns = columns
            .into_iter()
            .map(|(name, data, dim)| {
                assert_eq!(
                    data.size()[dim as usize],
                    capacity as i64,
                    "column `{name}`"
                );
                Column { name, data, dim }
            })
            .collect();
        TensorRing {
            prefix,
            columns,
            index: RingIndex::new(capacity),
        }
    }

    /// Entries stored.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Forgets every row (the tensors keep their size; new rows overwrite them).
    pub fn clear(&mut self) {
        self.index.clear();
    }

    /// The tensor of column `i` (in the order given to [`TensorRing::new`]).
    pub fn column(&self, i: usize) -> &Tensor {
        &self.columns[i].data
    }

    fn device(&self) -> Device {
        self.columns[0].data.device()
    }

    /// Writes `k` new entries, one slice of each of `values` (in column order, each with `k`
    /// entries along its ring dimension), over the oldest when full.
    pub fn push(&mut self, values: &[&Tensor]) {
        assert_eq!(values.len(), self.columns.len(), "one value per column");
        let k = values[0].size()[self.columns[0].dim as usize] as usize;
        if k == 0 {
            return;
        }
        let idx: Vec<i64> = self.index.advance(k).map(|i| i as i64).collect();
        let idx = Tensor::from_slice(&idx).to_device(self.device());
        tch::no_grad(|| {
            for (column, value) in self.columns.iter_mut().zip(values) {
                let _ = column.data.index_copy_(column.dim, &idx, value);
            }
        });
    }

    /// `batch` entries drawn uniformly with replacement by `rng`: one tensor per column.
    pub fn sample(&self, batch: usize, rng: &mut impl Rng) -> Vec<Tensor> {
        let idx: Vec<i64> = self.index.draw(batch, rng).map(|i| i as i64).collect();
        let idx = Tensor::from_slice(&idx).to_device(self.device());
        self.columns
            .iter()
            .map(|c| c.data.index_select(c.dim, &idx))
            .collect()
    }

    /// Every column and the counters, named `prefix.name`, for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.columns
            .iter()
            .map(|c| {
                (
                    format!("{}.{}", self.prefix, c.name),
                    c.data.shallow_clone(),
                )
            })
            .chain([self.index.state(self.prefix)])
            .collect()
    }

    /// Restores [`TensorRing::state`].
    pub fn load_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        for c in &mut self.columns {
            crate::optim::restore_into(named, &format!("{}.{}", self.prefix, c.name), &mut c.data)?;
        }
        self.index.load_state(self.prefix, named)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    fn ring(capacity: usize) -> TensorRing {
        let c = capacity as i64;
        TensorRing::new(
            "t",
            capacity,
            vec![
                ("a", Tensor::zeros([c, 2], (Kind::Float, Device::Cpu)), 0),
                ("h", Tensor::zeros([3, c, 4], (Kind::Float, Device::Cpu)), 1),
            ],
        )
    }

    #[test]
    fn the_ring_overwrites_the_oldest_and_samples_what_it_holds() {
        let mut r = ring(3);
        assert!(r.is_empty());
        for v in 1..=4 {
            let a = Tensor::full([1, 2], v as f64, (Kind::Float, Device::Cpu));
            let h = Tensor::full([3, 1, 4], v as f64, (Kind::Float, Device::Cpu));
            r.push(&[&a, &h]);
        }
        assert_eq!(r.len(), 3);
        // Entry 4 overwrote entry 1 in slot 0.
        let a = Vec::<f32>::try_from(r.column(0).select(1, 0)).unwrap();
        assert_eq!(a, [4.0, 2.0, 3.0]);
        let mut rng = rand_pcg::Pcg64Mcg::new(1);
        let batch = r.sample(16, &mut rng);
        assert_eq!(batch[0].size(), [16, 2]);
        assert_eq!(batch[1].size(), [3, 16, 4]);
        let drawn = Vec::<f32>::try_from(batch[0].select(1, 0)).unwrap();
        assert!(
            drawn.iter().all(|v| [2.0, 3.0, 4.0].contains(v)),
            "{drawn:?}"
        );
    }

    #[test]
    fn a_checkpoint_round_trip_keeps_entries_and_counters() {
        let mut r = ring(4);
        let a = Tensor::ones([2, 2], (Kind::Float, Device::Cpu));
        let h = Tensor::ones([3, 2, 4], (Kind::Float, Device::Cpu));
        r.push(&[&a, &h]);
        let named: HashMap<String, Tensor> = r.state().into_iter().collect();
        assert!(named.contains_key("t.a") && named.contains_key("t.counters"));
        let mut back = ring(4);
        back.load_state(&named).unwrap();
        assert_eq!(back.len(), 2);
        assert!(back.column(1).equal(r.column(1)));
        let mut missing = named;
        missing.remove("t.counters");
        assert!(ring(4).load_state(&missing).is_err());
    }
}
