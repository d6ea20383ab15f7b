//! Stored episode sequences for the ELBO: a ring of aligned BPTT windows in preallocated
//! tensors. Episode steps [kW, (k+1)W) form window k; each window keeps the LSTM state and the
//! posterior the filter had just before its first step at acting time (R2D2's "stored state"),
//! so a window is replayed from where the episode really was, not from a zero state.

use tch::{Device, Kind, Tensor};

use crate::config::{ACTION_DIM, OBS_DIM};
use crate::tensor_ring::TensorRing;

/// A batch of windows, `[B, W, ·]` (`h0`, `c0`: `[layers, B, hidden]`).
#[derive(Debug)]
pub struct SequenceBatch {
    /// O_t.
    pub obs: Tensor,
    /// target_tracked_t as 0/1.
    pub flag: Tensor,
    /// A_{t−1} (0 at t = 1).
    pub prev_action: Tensor,
    /// R_{t−1}, the reward that came with O_t (0 at t = 1, where it is not emitted).
    pub prev_reward: Tensor,
    /// 1 on real steps, 0 on the padding after an episode's end, `[B, W]`.
    pub mask: Tensor,
    /// 1 where the window starts an episode (its first step is t = 1), `[B]`.
    pub start: Tensor,
    /// LSTM hidden state before the first step.
    pub h0: Tensor,
    /// LSTM cell state before the first step.
    pub c0: Tensor,
    /// Posterior mean of the step before the window, `[B, d]`.
    pub pre_mean: Tensor,
    /// Posterior log-variance of the step before the window, `[B, d]`.
    pub pre_logvar: Tensor,
}

/// The ring of windows.
#[derive(Debug)]
pub struct SequenceMemory {
    window: i64,
    ring: TensorRing,
}

impl SequenceMemory {
    /// Room for `capacity_steps / window` windows.
    pub fn new(
        capacity_steps: usize,
        window: usize,
        latent: i64,
        layers: i64,
        hidden: i64,
        device: Device,
    ) -> SequenceMemory {
        let w = window as i64;
        let c = (capacity_steps / window).max(1) as i64;
        let z = |shape: &[i64]| Tensor::zeros(shape, (Kind::Float, device));
        SequenceMemory {
            window: w,
            ring: TensorRing::new(
                "seq",
                c as usize,
                vec![
                    ("obs", z(&[c, w, OBS_DIM]), 0),
                    ("flag", z(&[c, w, 1]), 0),
                    ("prev_action", z(&[c, w, ACTION_DIM]), 0),
                    ("prev_reward", z(&[c, w, 1]), 0),
                    ("mask", z(&[c, w]), 0),
                    ("start", z(&[c]), 0),
                    ("h0", z(&[layers, c, hidden]), 1),
                    ("c0", z(&[layers, c, hidden]), 1),
                    ("pre_mean", z(&[c, latent]), 0),
                    ("pre_logvar", z(&[c, latent]), 0),
                ],
            ),
        }
    }

    /// Windows stored.
    pub fn len(&self) -> usize {
        self.ring.len()
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// The window length W.
    pub fn window(&self) -> usize {
        self.window as usize
    }

    /// Stores one window, padded with zeros (and mask 0) after its last step.
    fn push(&mut self, w: &WindowBuilder) {
        let full = self.window;
        let padded = |values: &[f32], width: i64| {
            let mut padded = vec![0f32; (full * width) as usize];
            padded[..values.len()].copy_from_slice(values);
            Tensor::from_slice(&padded).view([1, full, width])
        };
        let mut mask = vec![0f32; full as usize];
        mask[..w.steps].iter_mut().for_each(|m| *m = 1.0);
        let device = self.ring.column(0).device();
        let on = |t: Tensor| t.to_device(device);
        let values = [
            on(padded(&w.obs, OBS_DIM)),
            on(padded(&w.flag, 1)),
            on(padded(&w.prev_action, ACTION_DIM)),
            on(padded(&w.prev_reward, 1)),
            on(Tensor::from_slice(&mask).view([1, full])),
            on(Tensor::from_slice(&[if w.start { 1f32 } else { 0.0 }])),
            w.h0.unsqueeze(1),
            w.c0.unsqueeze(1),
            w.pre_mean.unsqueeze(0),
            w.pre_logvar.unsqueeze(0),
        ];
        self.ring.push(&values.each_ref());
    }

    /// `batch` windows drawn uniformly with replacement by `rng`.
    pub fn sample(&self, batch: usize, rng: &mut impl rand::Rng) -> SequenceBatch {
        let [obs, flag, prev_action, prev_reward, mask, start, h0, c0, pre_mean, pre_logvar]: [Tensor; 10] =
            self.ring.sample(batch, rng).try_into().expect("ten columns");
        SequenceBatch {
            obs,
            flag,
            prev_action,
            prev_reward,
            mask,
            start,
            h0,
            c0,
            pre_mean,
            pre_logvar,
        }
    }

    /// Every tensor of the memory with its counters, named, for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.ring.state()
    }

    /// Restores [`SequenceMemory::state`].
    pub fn load_state(
        &mut self,
        named: &std::collections::HashMap<String, Tensor>,
    ) -> anyhow::Result<()> {
        self.ring.load_state(named)
    }
}

/// One window under construction.
#[derive(Debug)]
struct WindowBuilder {
    obs: Vec<f32>,
    flag: Vec<f32>,
    prev_action: Vec<f32>,
    prev_reward: Vec<f32>,
    steps: usize,
    start: bool,
    h0: Tensor,
    c0: Tensor,
    pre_mean: Tensor,
    pre_logvar: Tensor,
}

/// Cuts the steps of many parallel episodes into windows, and holds each finished window
/// until [`SequenceRecorder::drain_into`] pushes it into the memory. So recording never
/// touches the memory, which an ELBO update may be sampling on another thread meanwhile.
#[derive(Debug)]
pub struct SequenceRecorder {
    window: usize,
    open: Vec<Option<WindowBuilder>>,
    finished: Vec<WindowBuilder>,
}

impl SequenceRecorder {
    /// A recorder for `slots` parallel episodes.
    pub fn new(slots: usize, window: usize) -> SequenceRecorder {
        SequenceRecorder {
            window,
            open: (0..slots).map(|_| None).collect(),
            finished: Vec::new(),
        }
    }

    /// Records step `t` (0 = the reset observation) of the episode in `slot`. `state` is the
    /// LSTM state `([layers, hidden], same)` and `pre` the posterior (mean, log-variance) the
    /// filter had before this step; they are kept only when the step opens a window.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        slot: usize,
        t: usize,
        step: (&[f32], f32, [f32; 2], f32),
        state: impl FnOnce() -> (Tensor, Tensor),
        pre: impl FnOnce() -> (Tensor, Tensor),
    ) {
        if t.is_multiple_of(self.window) || self.open[slot].is_none() {
            self.flush(slot);
            let (h0, c0) = state();
            let (pre_mean, pre_logvar) = pre();
            self.open[slot] = Some(WindowBuilder {
                obs: Vec::with_capacity(self.window * OBS_DIM as usize),
                flag: Vec::with_capacity(self.window),
                prev_action: Vec::with_capacity(2 * self.window),
                prev_reward: Vec::with_capacity(self.window),
                steps: 0,
                start: t == 0,
                h0,
                c0,
                pre_mean,
                pre_logvar,
            });
        }
        let w = self.open[slot].as_mut().expect("opened above");
        let (obs, flag, a, r) = step;
        w.obs.extend_from_slice(obs);
        w.flag.push(flag);
        w.prev_action.extend_from_slice(&a);
        w.prev_reward.push(r);
        w.steps += 1;
        if w.steps == self.window {
            self.flush(slot);
        }
    }

    /// Closes the open window of `slot`, if any (at an episode's end: it is padded and
    /// masked when pushed).
    pub fn flush(&mut self, slot: usize) {
        if let Some(w) = self.open[slot].take() {
            if w.steps > 0 {
                self.finished.push(w);
            }
        }
    }

    /// Pushes the finished windows into `memory`, in the order they finished.
    pub fn drain_into(&mut self, memory: &mut SequenceMemory) {
        for w in self.finished.drain(..) {
            memory.push(&w);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_are_cut_aligned_padded_and_ring_buffered() {
        let mut mem = SequenceMemory::new(3 * 4, 4, 2, 1, 3, Device::Cpu);
        let mut rec = SequenceRecorder::new(1, 4);
        let zeros = || {
            (
                Tensor::zeros([1, 3], (Kind::Float, Device::Cpu)),
                Tensor::zeros([1, 3], (Kind::Float, Device::Cpu)),
            )
        };
        let pre = || {
            (
                Tensor::zeros([2], (Kind::Float, Device::Cpu)),
                Tensor::zeros([2], (Kind::Float, Device::Cpu)),
            )
        };
        // A 6-step episode: one full window, one of 2 steps padded.
        for t in 0..6 {
            let o = [t as f32; 9];
            rec.record(0, t, (&o, 0.0, [0.0, 0.0], t as f32), zeros, pre);
        }
        assert_eq!(mem.len(), 0, "nothing reaches the memory before a drain");
        rec.flush(0);
        rec.drain_into(&mut mem);
        assert_eq!(mem.len(), 2);
        assert_eq!(mem.ring.column(5).double_value(&[0]), 1.0);
        assert_eq!(mem.ring.column(5).double_value(&[1]), 0.0);
        assert_eq!(mem.ring.column(0).double_value(&[1, 1, 0]), 5.0);
        assert_eq!(
            Vec::<f32>::try_from(mem.ring.column(4).get(1)).unwrap(),
            vec![1.0, 1.0, 0.0, 0.0]
        );
        // Two more windows wrap around the capacity of 3.
        for t in 0..8 {
            let o = [100.0 + t as f32; 9];
            rec.record(0, t, (&o, 1.0, [0.5, -0.5], 0.0), zeros, pre);
        }
        rec.drain_into(&mut mem);
        assert_eq!(mem.len(), 3);
        assert_eq!(
            mem.ring.column(0).double_value(&[0, 0, 0]),
            104.0,
            "oldest window overwritten"
        );
        let b = mem.sample(16, &mut rand_pcg::Pcg64Mcg::new(2));
        assert_eq!(b.obs.size(), vec![16, 4, 9]);
        assert_eq!(b.h0.size(), vec![1, 16, 3]);
    }
}
