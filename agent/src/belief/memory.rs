//! Stored episode sequences for the ELBO: a ring of aligned BPTT windows in preallocated
//! tensors. Episode steps [kW, (k+1)W) form window k; each window keeps the LSTM state and the
//! posterior the filter had just before its first step at acting time (R2D2's "stored state"),
//! so a window is replayed from where the episode really was, not from a zero state.

use tch::{Device, Kind, Tensor};

use crate::config::{ACTION_DIM, OBS_DIM};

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
    capacity: i64,
    len: i64,
    next: i64,
    data: SequenceBatch,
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
            capacity: c,
            len: 0,
            next: 0,
            data: SequenceBatch {
                obs: z(&[c, w, OBS_DIM]),
                flag: z(&[c, w, 1]),
                prev_action: z(&[c, w, ACTION_DIM]),
                prev_reward: z(&[c, w, 1]),
                mask: z(&[c, w]),
                start: z(&[c]),
                h0: z(&[layers, c, hidden]),
                c0: z(&[layers, c, hidden]),
                pre_mean: z(&[c, latent]),
                pre_logvar: z(&[c, latent]),
            },
        }
    }

    /// Windows stored.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The window length W.
    pub fn window(&self) -> usize {
        self.window as usize
    }

    fn push(&mut self, w: &WindowBuilder) {
        let i = self.next;
        let n = w.steps as i64;
        let full = self.window;
        let put = |dst: &Tensor, values: &[f32], width: i64| {
            let mut padded = vec![0f32; (full * width) as usize];
            padded[..values.len()].copy_from_slice(values);
            let mut row = dst.get(i);
            row.copy_(&Tensor::from_slice(&padded).view([full, width]));
        };
        put(&self.data.obs, &w.obs, OBS_DIM);
        put(&self.data.flag, &w.flag, 1);
        put(&self.data.prev_action, &w.prev_action, ACTION_DIM);
        put(&self.data.prev_reward, &w.prev_reward, 1);
        let mut mask = vec![0f32; full as usize];
        mask[..n as usize].iter_mut().for_each(|m| *m = 1.0);
        self.data.mask.get(i).copy_(&Tensor::from_slice(&mask));
        let _ = self
            .data
            .start
            .get(i)
            .fill_(if w.start { 1.0 } else { 0.0 });
        self.data.h0.select(1, i).copy_(&w.h0);
        self.data.c0.select(1, i).copy_(&w.c0);
        self.data.pre_mean.get(i).copy_(&w.pre_mean);
        self.data.pre_logvar.get(i).copy_(&w.pre_logvar);
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// `batch` windows drawn uniformly with replacement (torch's generator: seed it with
    /// `tch::manual_seed`).
    pub fn sample(&self, batch: usize) -> SequenceBatch {
        assert!(self.len > 0, "sample from an empty sequence memory");
        let idx = Tensor::randint(self.len, [batch as i64], (Kind::Int64, Device::Cpu))
            .to_device(self.data.obs.device());
        let d = &self.data;
        SequenceBatch {
            obs: d.obs.index_select(0, &idx),
            flag: d.flag.index_select(0, &idx),
            prev_action: d.prev_action.index_select(0, &idx),
            prev_reward: d.prev_reward.index_select(0, &idx),
            mask: d.mask.index_select(0, &idx),
            start: d.start.index_select(0, &idx),
            h0: d.h0.index_select(1, &idx),
            c0: d.c0.index_select(1, &idx),
            pre_mean: d.pre_mean.index_select(0, &idx),
            pre_logvar: d.pre_logvar.index_select(0, &idx),
        }
    }

    /// Every tensor of the memory with its counters, named, for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let d = &self.data;
        vec![
            ("seq.obs".into(), d.obs.shallow_clone()),
            ("seq.flag".into(), d.flag.shallow_clone()),
            ("seq.prev_action".into(), d.prev_action.shallow_clone()),
            ("seq.prev_reward".into(), d.prev_reward.shallow_clone()),
            ("seq.mask".into(), d.mask.shallow_clone()),
            ("seq.start".into(), d.start.shallow_clone()),
            ("seq.h0".into(), d.h0.shallow_clone()),
            ("seq.c0".into(), d.c0.shallow_clone()),
            ("seq.pre_mean".into(), d.pre_mean.shallow_clone()),
            ("seq.pre_logvar".into(), d.pre_logvar.shallow_clone()),
            (
                "seq.counters".into(),
                Tensor::from_slice(&[self.len, self.next]),
            ),
        ]
    }

    /// Restores [`SequenceMemory::state`].
    pub fn load_state(
        &mut self,
        named: &std::collections::HashMap<String, Tensor>,
    ) -> anyhow::Result<()> {
        let d = &mut self.data;
        for (key, dst) in [
            ("seq.obs", &mut d.obs),
            ("seq.flag", &mut d.flag),
            ("seq.prev_action", &mut d.prev_action),
            ("seq.prev_reward", &mut d.prev_reward),
            ("seq.mask", &mut d.mask),
            ("seq.start", &mut d.start),
            ("seq.h0", &mut d.h0),
            ("seq.c0", &mut d.c0),
            ("seq.pre_mean", &mut d.pre_mean),
            ("seq.pre_logvar", &mut d.pre_logvar),
        ] {
            crate::optim::restore_into(named, key, dst)?;
        }
        let c = named
            .get("seq.counters")
            .ok_or_else(|| anyhow::anyhow!("`seq.counters` is missing from the checkpoint"))?;
        self.len = c.f_int64_value(&[0])?.clamp(0, self.capacity);
        self.next = c.f_int64_value(&[1])?.rem_euclid(self.capacity);
        Ok(())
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

/// Cuts the steps of many parallel episodes into windows and pushes them into the memory.
#[derive(Debug)]
pub struct SequenceRecorder {
    window: usize,
    open: Vec<Option<WindowBuilder>>,
}

impl SequenceRecorder {
    /// A recorder for `slots` parallel episodes.
    pub fn new(slots: usize, window: usize) -> SequenceRecorder {
        SequenceRecorder {
            window,
            open: (0..slots).map(|_| None).collect(),
        }
    }

    /// Records step `t` (0 = the reset observation) of the episode in `slot`. `state` is the
    /// LSTM state `([layers, hidden], same)` and `pre` the posterior (mean, log-variance) the
    /// filter had before this step; they are kept only when the step opens a window.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        memory: &mut SequenceMemory,
        slot: usize,
        t: usize,
        step: (&[f32], f32, [f32; 2], f32),
        state: impl FnOnce() -> (Tensor, Tensor),
        pre: impl FnOnce() -> (Tensor, Tensor),
    ) {
        if t % self.window == 0 || self.open[slot].is_none() {
            self.flush(memory, slot);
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
            self.flush(memory, slot);
        }
    }

    /// Pushes the open window of `slot`, if any (at an episode's end: padded and masked).
    pub fn flush(&mut self, memory: &mut SequenceMemory, slot: usize) {
        if let Some(w) = self.open[slot].take() {
            if w.steps > 0 {
                memory.push(&w);
            }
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
            rec.record(&mut mem, 0, t, (&o, 0.0, [0.0, 0.0], t as f32), zeros, pre);
        }
        rec.flush(&mut mem, 0);
        assert_eq!(mem.len(), 2);
        assert_eq!(mem.data.start.double_value(&[0]), 1.0);
        assert_eq!(mem.data.start.double_value(&[1]), 0.0);
        assert_eq!(mem.data.obs.double_value(&[1, 1, 0]), 5.0);
        assert_eq!(
            Vec::<f32>::try_from(mem.data.mask.get(1)).unwrap(),
            vec![1.0, 1.0, 0.0, 0.0]
        );
        // Two more windows wrap around the capacity of 3.
        for t in 0..8 {
            let o = [100.0 + t as f32; 9];
            rec.record(&mut mem, 0, t, (&o, 1.0, [0.5, -0.5], 0.0), zeros, pre);
        }
        assert_eq!(mem.len(), 3);
        assert_eq!(
            mem.data.obs.double_value(&[0, 0, 0]),
            104.0,
            "oldest window overwritten"
        );
        let b = mem.sample(16);
        assert_eq!(b.obs.size(), vec![16, 4, 9]);
        assert_eq!(b.h0.size(), vec![1, 16, 3]);
    }
}
