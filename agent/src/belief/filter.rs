//! Online filtering for acting: the recognition LSTM stepped once per observation for many
//! parallel episodes, each with its own recurrent state, producing the state DDPG acts on.

use anyhow::Result;
use tch::nn::LSTMState;
use tch::{Kind, Tensor};

use super::memory::SequenceRecorder;
use super::BeliefModel;
use crate::config::{AgentConfig, DdpgInput, OBS_DIM};
use crate::coverage::{position_of, CoverageMap, Geometry, SearchReward, FEATURES};

/// What the agent perceives at one step of one episode (never the privileged truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Percept {
    /// The observation vector of Eq. 20.
    pub obs: [f32; 9],
    /// Whether the radar holds a track.
    pub tracked: bool,
    /// The reward that came with this observation (R_{t−1}); 0 after a reset.
    pub reward: f32,
    /// Whether this is the first observation of an episode (after a reset).
    pub first: bool,
}

/// Per-slot filtering state for `slots` parallel episodes.
#[derive(Debug)]
pub struct BeliefFilter {
    /// `([layers, slots, hidden], same)`; `None` with the belief off.
    state: Option<LSTMState>,
    post_mean: Tensor,
    post_logvar: Tensor,
    prev_action: Vec<[f32; 2]>,
    step: Vec<usize>,
    input: Option<DdpgInput>,
    /// Each slot's search memory, where the config has a coverage map.
    coverage: Option<Vec<CoverageMap>>,
    /// How a newly swept share is valued, and whether each slot's episode has tracked the
    /// station yet (the `conditional` reward stops there).
    search_reward: SearchReward,
    found: Vec<bool>,
    /// Each slot's latest observation's newly swept share, valued by `search_reward`.
    gain: Vec<f64>,
}

impl BeliefFilter {
    /// A filter for `slots` episodes; `model` is `None` with the belief off.
    pub fn new(cfg: &AgentConfig, model: Option<&BeliefModel>, slots: usize) -> BeliefFilter {
        let n = slots as i64;
        let zeros = Tensor::zeros([n, cfg.latent_dim], (Kind::Float, tch::Device::Cpu));
        BeliefFilter {
            state: model.map(|m| m.zero_state(n)),
            post_mean: zeros.shallow_clone(),
            post_logvar: zeros.copy(),
            prev_action: vec![[0.0; 2]; slots],
            step: vec![0; slots],
            input: model.map(|_| cfg.ddpg_input),
            coverage: (cfg.coverage_cells > 0)
                .then(|| vec![CoverageMap::new(Geometry::default(), cfg.coverage_cells); slots]),
            search_reward: cfg.search_reward,
            found: vec![false; slots],
            gain: vec![0.0; slots],
        }
    }

    /// The share of the spawn volume that `slot`'s latest observation newly covered, valued by
    /// the config's [`SearchReward`]: 0 without a coverage map, and 0 after a reset (an
    /// episode's first position is no step's gain).
    pub fn coverage_gain(&self, slot: usize) -> f64 {
        self.gain[slot]
    }

    /// Updates the coverage maps of `slots` with their new positions and appends the maps'
    /// features to `state`; `state` as it is without a coverage map.
    fn with_coverage(
        &mut self,
        state: Tensor,
        slots: &[usize],
        percepts: &[Percept],
    ) -> Result<Tensor> {
        let Some(maps) = self.coverage.as_mut() else {
            return Ok(state);
        };
        let mut features = Vec::with_capacity(slots.len() * FEATURES);
        for (&s, p) in slots.iter().zip(percepts) {
            let map = &mut maps[s];
            if p.first {
                map.clear();
                self.found[s] = false;
            }
            let (x, y, h) = position_of(&p.obs);
            let before = map.covered();
            let gain = map.visit(x, y, h);
            self.gain[s] = if p.first {
                0.0
            } else {
                self.search_reward.value(gain, before, self.found[s])
            };
            self.found[s] |= p.tracked;
            features.extend(map.features(x, y));
        }
        let features =
            Tensor::f_from_slice(&features)?.f_view([slots.len() as i64, FEATURES as i64])?;
        Ok(Tensor::f_cat(&[&state, &features], 1)?)
    }

    /// The number of parallel episodes it filters.
    pub fn slots(&self) -> usize {
        self.step.len()
    }

    /// Remembers the action sent for `slot` (the A_{t−1} of its next recognition input).
    pub fn set_action(&mut self, slot: usize, action: [f32; 2]) {
        self.prev_action[slot] = action;
    }

    /// The posterior mean of every slot, `[slots, d]`.
    pub fn posterior_mean(&self) -> &Tensor {
        &self.post_mean
    }

    /// Takes the percepts of `slots` (one each), updates their beliefs and returns their DDPG
    /// states `[k, state_dim]`. With `record`, the steps are also cut into windows for the
    /// sequence memory.
    pub fn observe(
        &mut self,
        model: Option<&BeliefModel>,
        slots: &[usize],
        percepts: &[Percept],
        mut record: Option<&mut SequenceRecorder>,
    ) -> Result<Tensor> {
        assert_eq!(slots.len(), percepts.len());
        let k = slots.len() as i64;
        for (&s, p) in slots.iter().zip(percepts) {
            if p.first {
                self.step[s] = 0;
                self.prev_action[s] = [0.0; 2];
            }
        }
        let obs: Vec<f32> = percepts.iter().flat_map(|p| p.obs).collect();
        // The values came over the wire (checked finite by the env); the fallible ops turn a
        // shape mismatch into an error instead of a panic.
        let obs = Tensor::f_from_slice(&obs)?.f_view([k, OBS_DIM])?;
        let flag: Vec<f32> = percepts
            .iter()
            .map(|p| f32::from(u8::from(p.tracked)))
            .collect();
        let flag = Tensor::f_from_slice(&flag)?.f_view([k, 1])?;
        let (Some(model), Some(input), Some(state)) = (model, self.input, self.state.as_mut())
        else {
            for &s in slots {
                self.step[s] += 1;
            }
            return self.with_coverage(obs, slots, percepts);
        };
        let belief = tch::no_grad(|| {
            let idx = Tensor::from_slice(&slots.iter().map(|&s| s as i64).collect::<Vec<_>>());
            let keep: Vec<f32> = percepts
                .iter()
                .map(|p| if p.first { 0.0 } else { 1.0 })
                .collect();
            let keep = Tensor::from_slice(&keep);
            let LSTMState((h_all, c_all)) = state;
            let h = h_all.index_select(1, &idx) * keep.view([1, k, 1]);
            let c = c_all.index_select(1, &idx) * keep.view([1, k, 1]);
            let pre_mean = self.post_mean.index_select(0, &idx) * keep.view([k, 1]);
            let pre_logvar = self.post_logvar.index_select(0, &idx) * keep.view([k, 1]);
            let prev_a: Vec<f32> = slots.iter().flat_map(|&s| self.prev_action[s]).collect();
            let prev_a = Tensor::from_slice(&prev_a).view([k, 2]);
            let prev_r: Vec<f32> = percepts
                .iter()
                .map(|p| if p.first { 0.0 } else { p.reward })
                .collect();
            let prev_r = Tensor::f_from_slice(&prev_r)?.f_view([k, 1])?;
            if let Some(rec) = record.as_mut() {
                for (j, (&s, p)) in slots.iter().zip(percepts).enumerate() {
                    let j = j as i64;
                    rec.record(
                        s,
                        self.step[s],
                        (
                            &p.obs,
                            f32::from(u8::from(p.tracked)),
                            self.prev_action[s],
                            if p.first { 0.0 } else { p.reward },
                        ),
                        || (h.select(1, j).copy(), c.select(1, j).copy()),
                        || (pre_mean.get(j), pre_logvar.get(j)),
                    );
                }
            }
            let x = model
                .recognition_input(&obs, &flag, &prev_a, &prev_r)
                .unsqueeze(1);
            let (q, LSTMState((h2, c2))) = model.posterior(&x, &LSTMState((h, c)));
            let _ = h_all.index_copy_(1, &idx, &h2);
            let _ = c_all.index_copy_(1, &idx, &c2);
            let mean = q.mean.squeeze_dim(1);
            let _ = self.post_mean.index_copy_(0, &idx, &mean);
            let _ = self
                .post_logvar
                .index_copy_(0, &idx, &q.logvar.squeeze_dim(1));
            for &s in slots {
                self.step[s] += 1;
            }
            Ok::<_, anyhow::Error>(match input {
                DdpgInput::Belief => mean,
                DdpgInput::ObservationAndBelief => Tensor::f_cat(&[&obs, &flag, &mean], 1)?,
            })
        })?;
        self.with_coverage(belief, slots, percepts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A percept at map position (x, y, h) km (Eq. 20's scaling inverted).
    fn at(x: f64, y: f64, h: f64, tracked: bool, first: bool) -> Percept {
        let mut obs = [0.0f32; 9];
        obs[0] = ((x + 7.5) / 15.0) as f32;
        obs[1] = ((y + 7.5) / 15.0) as f32;
        obs[2] = ((h - 0.5) / 7.5) as f32;
        Percept {
            obs,
            tracked,
            reward: 0.0,
            first,
        }
    }

    #[test]
    fn the_conditional_search_reward_divides_by_what_is_left_and_stops_once_tracked() {
        let cfg = AgentConfig {
            belief: false,
            search_reward: SearchReward::Conditional,
            ..AgentConfig::tuned()
        };
        let mut filter = BeliefFilter::new(&cfg, None, 1);
        // The same path through a map of our own, for the shares.
        let mut map = CoverageMap::new(Geometry::default(), cfg.coverage_cells);
        let mut step = |p: Percept| {
            let _ = filter.observe(None, &[0], &[p], None).unwrap();
            filter.coverage_gain(0)
        };
        // The path, 4 km up: percept k, tracked or not, first of its episode or not.
        let path = [(-5.0, -5.0), (-2.0, -5.0), (1.0, -5.0), (4.0, -5.0)];
        let on =
            |k: usize, tracked: bool, first: bool| at(path[k].0, path[k].1, 4.0, tracked, first);
        // The positions as the filter decodes them from the f32 observation.
        let visit = |map: &mut CoverageMap, k: usize| {
            let (x, y, h) = position_of(&on(k, false, false).obs);
            map.visit(x, y, h)
        };
        assert_eq!(step(on(0, false, true)), 0.0, "a reset pays nothing");
        visit(&mut map, 0);
        let before = map.covered();
        let swept = visit(&mut map, 1);
        assert!(swept > 0.01, "{swept}");
        let paid = step(on(1, false, false));
        assert!((paid - swept / (1.0 - before)).abs() < 1e-12, "{paid}");
        assert!(paid > swept);
        // This step tracks the station: its own sweep still pays, the next one does not.
        let before = map.covered();
        let swept = visit(&mut map, 2);
        let paid = step(on(2, true, false));
        assert!((paid - swept / (1.0 - before)).abs() < 1e-12, "{paid}");
        assert!(visit(&mut map, 3) > 0.01);
        assert_eq!(
            step(on(3, false, false)),
            0.0,
            "found: no more search reward"
        );
        // A new episode forgets the station.
        step(on(0, false, true));
        assert!(step(on(1, false, false)) > 0.01);
    }
}
