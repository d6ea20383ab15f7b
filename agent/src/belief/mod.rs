//! The variational belief model of Sec. IV-B: the generative model of Eq. 16 (prior,
//! transition, emission, reward), the causal recognition network (a 2-layer LSTM), and the
//! evidence lower bound of Eq. 19 with the reparameterization trick, trained on BPTT windows
//! from the [`SequenceMemory`].
//!
//! Time indexing. S_1 is the state of the first observation O_1 (after a reset). The action
//! A_{t−1} chosen on O_{t−1} moves the world to S_t, and the step returns O_t and the reward
//! R_{t−1}, which docs/model.md Sec. 8 computes from the positions after the move: so S_t emits O_t
//! and R_{t−1}, the transition is p(S_t | S_{t−1}, A_{t−1}), and the recognition input at t is
//! [O_t, target_tracked_t, A_{t−1}, R_{t−1}] (zeros for A_0 and R_0 at a reset, where no reward
//! is emitted).

mod filter;
mod memory;

pub use filter::{BeliefFilter, Percept};
pub use memory::{SequenceBatch, SequenceMemory, SequenceRecorder};

use tch::nn::{self, Module, RNN};
use tch::{Device, Kind, Tensor};

use crate::config::{AgentConfig, BeliefInputs, ACTION_DIM, OBS_DIM};
use crate::gaussian::DiagGaussian;
use crate::mlp::Mlp2;

/// The generative and recognition networks, in one var store (trained jointly, Eq. 19).
#[derive(Debug)]
pub struct BeliefModel {
    /// Every parameter of the model.
    pub vs: nn::VarStore,
    transition: Mlp2,
    emission: Mlp2,
    reward: Mlp2,
    lstm: nn::LSTM,
    head: nn::Linear,
    inputs: BeliefInputs,
    residual: bool,
    bound: f64,
    layers: i64,
    hidden: i64,
}

/// The terms of the ELBO on a batch, as means per valid step (the `elbo` tensor carries the
/// gradient).
#[derive(Debug)]
pub struct ElboTerms {
    /// Σ [log p(O|S) + log p(R|S) − KL] / steps.
    pub elbo: Tensor,
    /// Mean KL(q(S_t) ‖ p(S_t | S_{t−1}, A_{t−1})) (N(0, I) at t = 1).
    pub kl: f64,
    /// Mean log p(O_t | S_t).
    pub log_obs: f64,
    /// Mean log p(R_{t−1} | S_t) over the steps that emit a reward.
    pub log_reward: f64,
}

impl BeliefModel {
    /// A freshly initialized model for `cfg`.
    pub fn new(cfg: &AgentConfig, device: Device) -> BeliefModel {
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let d = cfg.latent_dim;
        let h = cfg.generative_hidden;
        let transition = Mlp2::new(&(&root / "transition"), d + ACTION_DIM, h, 2 * d);
        let emission = Mlp2::new(&(&root / "emission"), d, h, 2 * OBS_DIM);
        let reward = Mlp2::new(&(&root / "reward"), d, h, 2);
        let lstm = nn::lstm(
            &root / "recognition",
            cfg.recognition_input_dim(),
            cfg.lstm_hidden,
            nn::RNNConfig {
                num_layers: cfg.lstm_layers,
                batch_first: true,
                ..Default::default()
            },
        );
        let head = nn::linear(
            &root / "recognition_head",
            cfg.lstm_hidden,
            2 * d,
            Default::default(),
        );
        BeliefModel {
            vs,
            transition,
            emission,
            reward,
            lstm,
            head,
            inputs: cfg.belief_inputs,
            residual: cfg.transition_residual,
            bound: cfg.logvar_bound,
            layers: cfg.lstm_layers,
            hidden: cfg.lstm_hidden,
        }
    }

    /// The zero recurrent state for `n` sequences: ([layers, n, hidden], same).
    pub fn zero_state(&self, n: i64) -> nn::LSTMState {
        let z = Tensor::zeros(
            [self.layers, n, self.hidden],
            (Kind::Float, self.vs.device()),
        );
        nn::LSTMState((z.shallow_clone(), z.copy()))
    }

    /// The recognition input [O, flag, A_{t−1}] or [O, flag, A_{t−1}, R_{t−1}] from its parts
    /// (each `[..., k]`).
    pub fn recognition_input(
        &self,
        obs: &Tensor,
        flag: &Tensor,
        prev_action: &Tensor,
        prev_reward: &Tensor,
    ) -> Tensor {
        match self.inputs {
            BeliefInputs::Oar => Tensor::cat(&[obs, flag, prev_action, prev_reward], -1),
            BeliefInputs::Oa => Tensor::cat(&[obs, flag, prev_action], -1),
        }
    }

    /// q(S_t | O_{≤t}, A_{<t}, R_{<t}) over sequences `x` `[B, W, in]` from `state`; returns
    /// the posteriors `[B, W, d]` and the state after the last step.
    pub fn posterior(&self, x: &Tensor, state: &nn::LSTMState) -> (DiagGaussian, nn::LSTMState) {
        let (out, state) = self.lstm.seq_init(x, state);
        (
            DiagGaussian::from_output(&self.head.forward(&out), self.bound),
            state,
        )
    }

    /// Eq. 16: p(S_t | S_{t−1}, A_{t−1}).
    pub fn transition(&self, prev_state: &Tensor, prev_action: &Tensor) -> DiagGaussian {
        let p = DiagGaussian::from_output(
            &self
                .transition
                .forward(&Tensor::cat(&[prev_state, prev_action], -1)),
            self.bound,
        );
        // Out of place: the mean is a view of the network's output (chunk), which autograd
        // does not let us modify in place.
        if self.residual {
            DiagGaussian {
                mean: p.mean + prev_state,
                logvar: p.logvar,
            }
        } else {
            p
        }
    }

    /// Eq. 16: p(O_t | S_t).
    pub fn emission(&self, state: &Tensor) -> DiagGaussian {
        DiagGaussian::from_output(&self.emission.forward(state), self.bound)
    }

    /// Eq. 16: p(R | S), the reward that arrives with the observation of S.
    pub fn reward(&self, state: &Tensor) -> DiagGaussian {
        DiagGaussian::from_output(&self.reward.forward(state), self.bound)
    }

    /// Eq. 19 on a batch of windows, one reparameterized sample per step (N = 1).
    pub fn elbo(&self, b: &SequenceBatch) -> ElboTerms {
        let w = b.obs.size()[1];
        let x = self.recognition_input(&b.obs, &b.flag, &b.prev_action, &b.prev_reward);
        let (q, _) = self.posterior(
            &x,
            &nn::LSTMState((b.h0.shallow_clone(), b.c0.shallow_clone())),
        );
        let s = q.rsample();
        // S before the window, drawn from the posterior the filter had at acting time (its
        // value only matters where the window does not start an episode).
        let before = DiagGaussian {
            mean: b.pre_mean.shallow_clone(),
            logvar: b.pre_logvar.shallow_clone(),
        }
        .rsample()
        .unsqueeze(1);
        let s_prev = Tensor::cat(&[before, s.narrow(1, 0, w - 1)], 1);
        let transition = self.transition(&s_prev, &b.prev_action);
        // At t = 1 the prior is N(0, I): zero mean and zero log-variance.
        let not_first = first_step_mask(&b.start, w).g_mul_scalar(-1.0) + 1.0;
        let keep = not_first.unsqueeze(-1);
        let prior = DiagGaussian {
            mean: transition.mean * &keep,
            logvar: transition.logvar * &keep,
        };
        let kl = q.kl(&prior);
        let log_obs = self.emission(&s).log_prob(&b.obs);
        let log_reward = self.reward(&s).log_prob(&b.prev_reward);
        let reward_mask = &b.mask * &not_first;
        let steps = b.mask.sum(Kind::Float).clamp_min(1.0);
        let reward_steps = reward_mask.sum(Kind::Float).clamp_min(1.0);
        let kl_sum = (&kl * &b.mask).sum(Kind::Float);
        let obs_sum = (&log_obs * &b.mask).sum(Kind::Float);
        let reward_sum = (&log_reward * &reward_mask).sum(Kind::Float);
        let elbo = (&obs_sum + &reward_sum - &kl_sum) / &steps;
        ElboTerms {
            kl: (kl_sum / &steps).double_value(&[]),
            log_obs: (obs_sum / &steps).double_value(&[]),
            log_reward: (reward_sum / reward_steps).double_value(&[]),
            elbo,
        }
    }
}

/// `[B, W]`: 1 at step 0 of windows that start an episode, else 0.
fn first_step_mask(start: &Tensor, w: i64) -> Tensor {
    let b = start.size()[0];
    let first = Tensor::zeros([b, w], (Kind::Float, start.device()));
    first.narrow(1, 0, 1).copy_(&start.view([b, 1]));
    first
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optim::{named_parameters, AdaDelta, Optimizer};

    /// A small POMDP: a point moved by random actions towards nothing in particular, a hidden
    /// goal fixed per sequence, observations of the position and of the goal's offset, and the
    /// reward −|offset|. Returns windows that start episodes.
    fn synthetic_batch(b: i64, w: i64, layers: i64, hidden: i64, latent: i64) -> SequenceBatch {
        let f = (Kind::Float, Device::Cpu);
        let goal = Tensor::rand([b, 1, 2], f) * 2.0 - 1.0;
        let action = Tensor::rand([b, w, 2], f) * 2.0 - 1.0;
        // prev_action at t is the action that moved the point to p_t (0 at t = 1).
        let prev_action = Tensor::cat(
            &[Tensor::zeros([b, 1, 2], f), action.narrow(1, 0, w - 1)],
            1,
        );
        let pos = (&prev_action * 0.1).cumsum(1, Kind::Float);
        let offset = &goal - &pos;
        let noise = Tensor::randn([b, w, 4], f) * 0.01;
        let obs = Tensor::cat(&[&pos, &offset, &Tensor::zeros([b, w, 1], f), &noise], -1);
        let reward = -offset
            .square()
            .sum_dim_intlist(-1, true, Kind::Float)
            .sqrt();
        let prev_reward = Tensor::cat(
            &[Tensor::zeros([b, 1, 1], f), reward.narrow(1, 1, w - 1)],
            1,
        );
        SequenceBatch {
            obs,
            flag: Tensor::ones([b, w, 1], f),
            prev_action,
            prev_reward,
            mask: Tensor::ones([b, w], f),
            start: Tensor::ones([b], f),
            h0: Tensor::zeros([layers, b, hidden], f),
            c0: Tensor::zeros([layers, b, hidden], f),
            pre_mean: Tensor::zeros([b, latent], f),
            pre_logvar: Tensor::zeros([b, latent], f),
        }
    }

    #[test]
    fn the_elbo_improves_on_a_synthetic_sequence_task() {
        elbo_improves(true);
    }

    /// The paper's plain transition (Eq. 16) trains too.
    #[test]
    fn the_elbo_improves_with_the_plain_transition() {
        elbo_improves(false);
    }

    fn elbo_improves(residual: bool) {
        tch::manual_seed(11);
        let mut cfg = AgentConfig::tuned();
        cfg.transition_residual = residual;
        cfg.latent_dim = 4;
        cfg.generative_hidden = 32;
        cfg.lstm_hidden = 32;
        let model = BeliefModel::new(&cfg, Device::Cpu);
        let held_out = synthetic_batch(64, 12, cfg.lstm_layers, 32, 4);
        let eval = |m: &BeliefModel| {
            tch::manual_seed(99);
            tch::no_grad(|| m.elbo(&held_out).elbo.double_value(&[]))
        };
        let before = eval(&model);
        let mut opt = AdaDelta::new(named_parameters(&model.vs), 1.0, 0.95, 1e-6);
        for _ in 0..60 {
            let b = synthetic_batch(32, 12, cfg.lstm_layers, 32, 4);
            let terms = model.elbo(&b);
            opt.minimize(&(-&terms.elbo), 10.0);
        }
        let after = eval(&model);
        // Per step, in nats: about −49 untrained, about −4 after these 60 updates.
        assert!(after > before + 20.0, "ELBO {before:.3} → {after:.3}");
        let terms = tch::no_grad(|| model.elbo(&held_out));
        assert!(terms.kl >= 0.0 && terms.log_obs.is_finite() && terms.log_reward.is_finite());
    }

    #[test]
    fn the_first_step_prior_is_the_standard_normal() {
        let m = first_step_mask(&Tensor::from_slice(&[1.0f32, 0.0]), 3);
        assert_eq!(
            Vec::<f32>::try_from(m.view([-1])).unwrap(),
            vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        );
    }
}
