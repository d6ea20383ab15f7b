//! Every hyper-parameter of the agent in one struct, with the paper's values (Table 2) as the
//! `paper` preset and a `tuned` preset beside it (docs/agent.md: better presets beside it, never in
//! place of it).

use serde::{Deserialize, Serialize};
use std::fmt;

use crate::coverage::SearchReward;
use crate::time_scale::{validate_tau, TimeScales};
use explorer_model::Level;
use std::str::FromStr;

/// The factor on DDPG's learning rates after `steps` transitions: 0.5^(steps / half_life),
/// or 1 without a half-life.
pub fn lr_scale(steps: u64, half_life: Option<usize>) -> f64 {
    half_life.map_or(1.0, |h| 0.5f64.powf(steps as f64 / h as f64))
}

/// The named presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Table 2 of the paper, everything it leaves open filled in as stated per field. Its
    /// values are Table 2's literal per-step values at every level (no τ conversion).
    Paper,
    /// Tuned for a bounded CPU budget (minutes, not hours): see [`AgentConfig::tuned`]. Its
    /// time scales are in seconds of flight, converted with the level's τ.
    Tuned,
}

impl FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Preset::Paper),
            "tuned" => Ok(Preset::Tuned),
            other => Err(format!("unknown preset `{other}`: allowed paper or tuned")),
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Preset::Paper => "paper",
            Preset::Tuned => "tuned",
        })
    }
}

/// What the recognition network conditions on (docs/agent.md Sec. 1: `--belief-inputs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BeliefInputs {
    /// [O_t, target_tracked, A_{t−1}, R_{t−1}]: the paper's recognition network. The reward is
    /// computed from the true distance, so this channel carries range information.
    Oar,
    /// [O_t, target_tracked, A_{t−1}]: no reward input, to show what the reward channel is worth.
    /// The ELBO still reconstructs R (the generative model is unchanged), so rewards shape the
    /// belief during training only, never at acting time.
    Oa,
}

impl FromStr for BeliefInputs {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "oar" | "o,a,r" => Ok(BeliefInputs::Oar),
            "oa" | "o,a" => Ok(BeliefInputs::Oa),
            other => Err(format!(
                "unknown belief inputs `{other}`: allowed oar (O, A, R) or oa (O, A)"
            )),
        }
    }
}

impl fmt::Display for BeliefInputs {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BeliefInputs::Oar => "oar",
            BeliefInputs::Oa => "oa",
        })
    }
}

/// What DDPG acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DdpgInput {
    /// The posterior mean of S_t (9 values): the paper's actor 9 → 300 → 2.
    Belief,
    /// The observation vector, the `target_tracked` flag and the posterior mean (19 values):
    /// the radar track reaches the actor undiluted while the belief adds what memory knows.
    ObservationAndBelief,
}

/// Every hyper-parameter of the agent. Sizes are in units, rates are per update, counts of
/// steps are env steps (transitions) summed over the episodes that run in parallel.
///
/// The step fields (`gamma`, `bptt_window`, `belief_update_every`, `belief_learning_starts`,
/// `learning_starts`, `noise_decay_steps`) are what the agent uses. Where `time_scales` is set
/// they were derived from it for one level's τ ([`AgentConfig::at_tau`]); a value set on a
/// step field afterwards wins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentConfig {
    /// The preset these values started from (for reports).
    pub preset: Preset,
    /// The time scales in seconds of flight that the step fields were derived from (`tuned`),
    /// or none where the step fields are literal (`paper`, and configs saved before seconds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_scales: Option<TimeScales>,

    // --- Belief model (Sec. IV-B, Eq. 16–19, Table 2) ---
    /// Whether the belief model runs at all; `false` is the ablation `--belief off`, where
    /// DDPG acts on the raw 9-vector of Eq. 20. Default true.
    pub belief: bool,
    /// What the recognition network conditions on. Default (O, A, R) as in the paper.
    pub belief_inputs: BeliefInputs,
    /// Dimension of the latent S_t (the state dimension of Eq. 15). Default 9.
    pub latent_dim: i64,
    /// Hidden units of the generative nets (transition, emission, reward). Default 300.
    pub generative_hidden: i64,
    /// Whether the transition mean is S_{t−1} + f(S_{t−1}, A) instead of f(S_{t−1}, A). The
    /// paper's Eq. 16 is the plain form (false); the residual form suits a latent that is mostly
    /// static (the station does not move).
    pub transition_residual: bool,
    /// Units of each recognition LSTM layer. Default 256.
    pub lstm_hidden: i64,
    /// Recognition LSTM layers. Default 2.
    pub lstm_layers: i64,
    /// AdaDelta learning rate of the belief model (Table 2: 5e-5).
    pub belief_lr: f64,
    /// AdaDelta decay ρ of the running averages. Default 0.95 (Zeiler 2012, TensorFlow).
    pub adadelta_rho: f64,
    /// AdaDelta ε. Paper preset 1e-8 (TensorFlow 1.7's default, the authors' framework).
    pub adadelta_eps: f64,
    /// Sequences (BPTT windows) per ELBO update (Table 2: batch 128).
    pub belief_batch: usize,
    /// Truncated back-propagation window, steps: episodes are cut into aligned chunks of this
    /// length, each replayed from the LSTM state it had at acting time.
    pub bptt_window: usize,
    /// Env steps collected per ELBO update (after `belief_learning_starts`).
    pub belief_update_every: usize,
    /// Env steps stored before the first ELBO update.
    pub belief_learning_starts: usize,
    /// Capacity of the sequence memory, steps (rounded down to whole windows).
    pub sequence_capacity: usize,
    /// Log-variances of every Gaussian are clamped to [−this, this] for numerical safety.
    pub logvar_bound: f64,
    /// Global gradient-norm clip of an ELBO update; 0 = none.
    pub belief_grad_clip: f64,
    /// Env steps after which the belief model stops learning (docs/agent.md Sec. 5, fresh
    /// beliefs): at that step the replay memory is emptied, so every transition DDPG learns
    /// from afterwards carries a belief of the final recognition net. None = it learns
    /// throughout (the paper), and replayed beliefs are those of acting time.
    #[serde(default)]
    pub belief_freeze_steps: Option<usize>,

    // --- Search memory (docs/agent.md Sec. 4) ---
    /// Cells per side of the coverage map over the spawn square; 0 = no coverage map. With a
    /// map, DDPG's state gains its 17 compass features ([`crate::coverage`]).
    #[serde(default)]
    pub coverage_cells: usize,
    /// Intrinsic reward for sweeping the whole spawn volume, added to the env reward in
    /// replay in proportion to the share each step newly covers (0 = none). Needs a map.
    #[serde(default)]
    pub coverage_bonus: f64,
    /// How the bonus values a step's newly swept share: `swept` (as it is) or `conditional`
    /// (the chance that it finds a station not found yet; docs/agent.md Sec. 4).
    #[serde(default)]
    pub search_reward: SearchReward,

    // --- DDPG (Sec. IV-A, Eq. 12–14, Table 2) ---
    /// What the actor and critic see (ignored with `belief = false`: then the raw 9-vector).
    pub ddpg_input: DdpgInput,
    /// Hidden units of the actor (9 → 300 → 2). Default 300.
    pub actor_hidden: i64,
    /// Hidden units of the critic (11 → 300 → 1). Default 300.
    pub critic_hidden: i64,
    /// Adam learning rate of the actor (Table 2: 3e-5).
    pub actor_lr: f64,
    /// Adam learning rate of the critic (Table 2: 3e-5).
    pub critic_lr: f64,
    /// Env steps (decisions) over which both learning rates halve: at step t they are the
    /// rates above times 0.5^(t / this) ([`lr_scale`]). None = constant (the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr_half_life_steps: Option<usize>,
    /// Adam β₁. Default 0.9.
    pub adam_beta1: f64,
    /// Adam β₂. Default 0.999.
    pub adam_beta2: f64,
    /// Adam ε. Default 1e-8.
    pub adam_eps: f64,
    /// Discount γ (Table 2: 0.9).
    pub gamma: f64,
    /// Soft-update factor σ of Eq. 12 (Table 2: 5e-3).
    pub soft_update: f64,
    /// Replay memory, transitions (Table 2: 3e5).
    pub replay_capacity: usize,
    /// Transitions per DDPG update (Table 2: 128).
    pub batch_size: usize,
    /// Transitions collected (uniform random actions) before the first DDPG update.
    pub learning_starts: usize,
    /// DDPG updates per collected transition (the replay ratio).
    pub updates_per_step: f64,
    /// Rewards are multiplied by this before they enter the critic's target (1 = Eq. 14 as is).
    pub reward_scale: f64,
    /// Weight of the env's dense reward terms (boundary and tracking, Eq. 21–22) in training:
    /// τ / 1 s where the time scales say so (a second of flight earns the same at every
    /// level), else 1. The sacrifice reward (Eq. 23) is never scaled; the metrics use the env's
    /// reward as it is.
    #[serde(default = "unit_weight")]
    pub dense_reward_scale: f64,
    /// Standard deviation of the Gaussian exploration noise at the start, per action component.
    pub noise_start: f64,
    /// Standard deviation after the decay.
    pub noise_end: f64,
    /// Env steps over which the noise decays linearly from `noise_start` to `noise_end`.
    pub noise_decay_steps: usize,
    /// Fraction of each DDPG batch replaced by transitions imagined with the learned
    /// generative model (Sec. VII); needs `ddpg_input = belief`. Paper preset 0 (off).
    pub imagined_fraction: f64,

    // --- Data collection ---
    /// Episodes stepped in parallel through StepBatch.
    pub parallel_episodes: usize,
    /// Env steps each action is held for (docs/agent.md, held actions): one transition, and every
    /// step count above, is then one decision of `action_repeat` env steps (fewer where the
    /// episode ends inside). Default 1: a decision every env step, as in the paper.
    #[serde(default = "one_step")]
    pub action_repeat: usize,
}

impl AgentConfig {
    /// The paper's configuration (Table 2). Where the paper is silent: ReLU hidden layers,
    /// a 32-step BPTT window, one ELBO update per 64 env steps, Gaussian noise 0.5 → 0.05 over
    /// 400 000 steps (1000 D0 episodes), 5000 random steps before learning, one DDPG update
    /// per env step.
    ///
    /// These are Table 2's literal per-step values (γ = 0.9 per step) and they stay the same
    /// at every level: the paper gives no τ conversion, so this preset has no `time_scales`
    /// and its γ and step counts mean different seconds of flight at D0 and D3.
    pub fn paper() -> AgentConfig {
        AgentConfig {
            preset: Preset::Paper,
            time_scales: None,
            belief: true,
            belief_inputs: BeliefInputs::Oar,
            latent_dim: 9,
            generative_hidden: 300,
            transition_residual: false,
            lstm_hidden: 256,
            lstm_layers: 2,
            belief_lr: 5e-5,
            adadelta_rho: 0.95,
            adadelta_eps: 1e-8,
            belief_batch: 128,
            bptt_window: 32,
            belief_update_every: 64,
            belief_learning_starts: 5_000,
            sequence_capacity: 300_000,
            logvar_bound: 10.0,
            belief_grad_clip: 0.0,
            belief_freeze_steps: None,
            coverage_cells: 0,
            coverage_bonus: 0.0,
            search_reward: SearchReward::Swept,
            ddpg_input: DdpgInput::Belief,
            actor_hidden: 300,
            critic_hidden: 300,
            actor_lr: 3e-5,
            critic_lr: 3e-5,
            lr_half_life_steps: None,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            gamma: 0.9,
            soft_update: 5e-3,
            replay_capacity: 300_000,
            batch_size: 128,
            learning_starts: 5_000,
            updates_per_step: 1.0,
            reward_scale: 1.0,
            dense_reward_scale: 1.0,
            noise_start: 0.5,
            noise_end: 0.05,
            noise_decay_steps: 400_000,
            imagined_fraction: 0.0,
            parallel_episodes: 32,
            action_repeat: 1,
        }
    }

    /// Tuned for minutes of CPU: the paper's learning rates (3e-5 with Adam; 5e-5 with
    /// AdaDelta, whose first steps are lr·√ε ≈ 5e-9, so the paper's belief barely moves)
    /// are raised to the usual DDPG values and AdaDelta's own lr = 1; the LSTM is narrower
    /// (64 units) so an ELBO update costs milliseconds; the actor sees the observation beside
    /// the belief; the transition is residual; rewards are scaled by 0.1 so the +100 of a
    /// collision does not swamp the critic; updates happen at a replay ratio of 0.5; the
    /// coverage bonus values a sweep by the chance that it finds the station (`conditional`).
    ///
    /// Its time scales are in seconds of flight ([`AgentConfig::tuned_time_scales`]); this
    /// returns them at D0's τ = 1 s. Use [`AgentConfig::preset_at`] for a level.
    pub fn tuned() -> AgentConfig {
        AgentConfig {
            preset: Preset::Tuned,
            time_scales: Some(AgentConfig::tuned_time_scales()),
            transition_residual: true,
            lstm_hidden: 64,
            belief_lr: 1.0,
            adadelta_eps: 1e-6,
            belief_batch: 32,
            belief_grad_clip: 10.0,
            ddpg_input: DdpgInput::ObservationAndBelief,
            actor_hidden: 256,
            critic_hidden: 256,
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            replay_capacity: 200_000,
            updates_per_step: 0.5,
            reward_scale: 0.1,
            noise_start: 0.4,
            noise_end: 0.05,
            coverage_cells: 24,
            coverage_bonus: 20.0,
            search_reward: SearchReward::Conditional,
            ..AgentConfig::paper()
        }
        .at_tau(Level::D0.tau())
    }

    /// The `tuned` preset's time scales: a discount of 0.95 per second of flight (horizon
    /// ≈ 19.5 s), a 16 s BPTT window, one ELBO update per 32 s of flight, 2000 s before the
    /// first ELBO and DDPG updates, the noise decaying over 150 000 s, each action held for
    /// 1 s (a decision every 1, 2, 5 and 10 env steps at D0–D3), and DDPG's learning rates
    /// halving every 1 000 000 s. At D0 (τ = 1 s) these are the step values the preset had
    /// before it was given in seconds (the half-life came later).
    pub fn tuned_time_scales() -> TimeScales {
        TimeScales {
            discount_per_s: 0.95,
            bptt_window_s: 16.0,
            belief_update_every_s: 32.0,
            belief_learning_starts_s: 2_000.0,
            learning_starts_s: 2_000.0,
            noise_decay_s: 150_000.0,
            belief_freeze_s: Some(100_000.0),
            dense_reward_per_s: true,
            action_repeat_s: Some(1.0),
            lr_half_life_s: Some(1.0e6),
        }
    }

    /// The configuration of a preset at D0's τ (1 s).
    pub fn preset(p: Preset) -> AgentConfig {
        match p {
            Preset::Paper => AgentConfig::paper(),
            Preset::Tuned => AgentConfig::tuned(),
        }
    }

    /// The configuration of a preset at decision period `tau` (s, the level's
    /// `explorer_model::Level::tau`): `tuned` converted from seconds, `paper` literal.
    pub fn preset_at(p: Preset, tau: f64) -> Result<AgentConfig, String> {
        validate_tau(tau)?;
        Ok(AgentConfig::preset(p).at_tau(tau))
    }

    /// The step fields derived from `time_scales` at decision period `tau` (s); a config
    /// without `time_scales` is returned unchanged.
    pub fn at_tau(mut self, tau: f64) -> AgentConfig {
        if let Some(ts) = self.time_scales {
            let s = ts.for_tau(tau);
            self.gamma = s.gamma;
            self.bptt_window = s.bptt_window;
            self.belief_update_every = s.belief_update_every;
            self.belief_learning_starts = s.belief_learning_starts;
            self.learning_starts = s.learning_starts;
            self.noise_decay_steps = s.noise_decay_steps;
            self.belief_freeze_steps = s.belief_freeze_steps;
            self.dense_reward_scale = s.dense_reward_scale;
            self.action_repeat = s.action_repeat;
            self.lr_half_life_steps = s.lr_half_life_steps;
        }
        self
    }

    /// This config with its time scales in seconds changed by `set` and its step fields
    /// converted anew at env step `tau` (s). Only a config with time scales in seconds has
    /// them to set.
    pub fn with_time_scales(
        self,
        tau: f64,
        set: impl FnOnce(&mut TimeScales),
    ) -> Result<AgentConfig, String> {
        let Some(mut ts) = self.time_scales else {
            return Err(format!(
                "the {} preset has no time scales in seconds to convert",
                self.preset
            ));
        };
        set(&mut ts);
        Ok(AgentConfig {
            time_scales: Some(ts),
            ..self
        }
        .at_tau(tau))
    }

    /// Width of the recognition input: O (9), the flag, A_{t−1} (2) and, with (O, A, R),
    /// R_{t−1}.
    pub fn recognition_input_dim(&self) -> i64 {
        match self.belief_inputs {
            BeliefInputs::Oar => 13,
            BeliefInputs::Oa => 12,
        }
    }

    /// Width of the state DDPG acts on.
    pub fn ddpg_state_dim(&self) -> i64 {
        let coverage = if self.coverage_cells > 0 {
            crate::coverage::FEATURES as i64
        } else {
            0
        };
        coverage
            + match (self.belief, self.ddpg_input) {
                (false, _) => OBS_DIM,
                (true, DdpgInput::Belief) => self.latent_dim,
                (true, DdpgInput::ObservationAndBelief) => OBS_DIM + 1 + self.latent_dim,
            }
    }

    /// Checks every value; the message names the field and what is allowed.
    pub fn validate(&self) -> Result<(), String> {
        fn positive(name: &str, v: f64) -> Result<(), String> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be a finite number > 0"))
            }
        }
        fn unit(name: &str, v: f64) -> Result<(), String> {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must lie in [0, 1]"))
            }
        }
        fn at_least(name: &str, v: i64, min: i64) -> Result<(), String> {
            if v >= min {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be at least {min}"))
            }
        }
        if let Some(ts) = &self.time_scales {
            ts.validate()?;
        }
        at_least("latent_dim", self.latent_dim, 1)?;
        at_least("generative_hidden", self.generative_hidden, 1)?;
        at_least("lstm_hidden", self.lstm_hidden, 1)?;
        at_least("lstm_layers", self.lstm_layers, 1)?;
        at_least("actor_hidden", self.actor_hidden, 1)?;
        at_least("critic_hidden", self.critic_hidden, 1)?;
        at_least("belief_batch", self.belief_batch as i64, 1)?;
        at_least("bptt_window", self.bptt_window as i64, 1)?;
        at_least("belief_update_every", self.belief_update_every as i64, 1)?;
        at_least("batch_size", self.batch_size as i64, 1)?;
        at_least("parallel_episodes", self.parallel_episodes as i64, 1)?;
        at_least("action_repeat", self.action_repeat as i64, 1)?;
        at_least(
            "replay_capacity",
            self.replay_capacity as i64,
            self.batch_size as i64,
        )?;
        at_least(
            "sequence_capacity",
            self.sequence_capacity as i64,
            self.bptt_window as i64,
        )?;
        positive("belief_lr", self.belief_lr)?;
        unit("adadelta_rho", self.adadelta_rho)?;
        positive("adadelta_eps", self.adadelta_eps)?;
        positive("logvar_bound", self.logvar_bound)?;
        if !(self.belief_grad_clip >= 0.0 && self.belief_grad_clip.is_finite()) {
            return Err(format!(
                "belief_grad_clip = {}: must be ≥ 0 (0 = no clipping)",
                self.belief_grad_clip
            ));
        }
        positive("actor_lr", self.actor_lr)?;
        positive("critic_lr", self.critic_lr)?;
        unit("adam_beta1", self.adam_beta1)?;
        unit("adam_beta2", self.adam_beta2)?;
        positive("adam_eps", self.adam_eps)?;
        unit("gamma", self.gamma)?;
        unit("soft_update", self.soft_update)?;
        positive("updates_per_step", self.updates_per_step)?;
        positive("reward_scale", self.reward_scale)?;
        positive("dense_reward_scale", self.dense_reward_scale)?;
        if !(self.noise_start >= 0.0 && self.noise_end >= 0.0) {
            return Err("noise_start and noise_end must be ≥ 0".into());
        }
        unit("imagined_fraction", self.imagined_fraction)?;
        if !(self.coverage_bonus >= 0.0 && self.coverage_bonus.is_finite()) {
            return Err(format!(
                "coverage_bonus = {}: must be a finite number ≥ 0",
                self.coverage_bonus
            ));
        }
        if self.coverage_bonus > 0.0 && self.coverage_cells == 0 {
            return Err(format!(
                "coverage_bonus = {}: needs a coverage map (coverage_cells ≥ 1)",
                self.coverage_bonus
            ));
        }
        if self.search_reward != SearchReward::Swept && self.coverage_cells == 0 {
            return Err(format!(
                "search_reward = {}: needs a coverage map (coverage_cells ≥ 1)",
                self.search_reward
            ));
        }
        if self.coverage_cells > 256 {
            return Err(format!(
                "coverage_cells = {}: must be at most 256",
                self.coverage_cells
            ));
        }
        if let Some(f) = self.belief_freeze_steps {
            if f < self.belief_learning_starts {
                return Err(format!(
                    "belief_freeze_steps = {f}: must be at least belief_learning_starts = {} \
                     (a belief frozen before it learns is its random initialization)",
                    self.belief_learning_starts
                ));
            }
        }
        if self.imagined_fraction > 0.0
            && (!self.belief || self.ddpg_input != DdpgInput::Belief || self.coverage_cells > 0)
        {
            return Err(format!(
                "imagined_fraction = {}: imagined transitions live in the latent space, so they \
                 need the belief on, ddpg_input = belief and no coverage map",
                self.imagined_fraction
            ));
        }
        Ok(())
    }
}

impl Default for AgentConfig {
    /// The `paper` preset.
    fn default() -> AgentConfig {
        AgentConfig::paper()
    }
}

/// Length of the observation vector of Eq. 20.
pub const OBS_DIM: i64 = 9;

/// serde's default for the action repeat, which configs saved before it did not have.
fn one_step() -> usize {
    1
}

/// serde's default for a weight that configs saved before it existed did not have.
fn unit_weight() -> f64 {
    1.0
}
/// Length of an action.
pub const ACTION_DIM: i64 = 2;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learning_rates_halve_every_half_life() {
        assert_eq!(lr_scale(123, None), 1.0);
        assert_eq!(lr_scale(0, Some(1000)), 1.0);
        assert_eq!(lr_scale(1000, Some(1000)), 0.5);
        assert_eq!(lr_scale(3000, Some(1000)), 0.125);
        assert!((lr_scale(500, Some(1000)) - 0.5f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn presets_are_valid_and_the_paper_preset_has_table_2() {
        let p = AgentConfig::paper();
        p.validate().unwrap();
        AgentConfig::tuned().validate().unwrap();
        assert_eq!((p.actor_lr, p.critic_lr, p.gamma), (3e-5, 3e-5, 0.9));
        assert_eq!(
            (p.soft_update, p.replay_capacity, p.batch_size),
            (5e-3, 300_000, 128)
        );
        assert_eq!((p.belief_lr, p.belief_batch), (5e-5, 128));
        assert_eq!(
            (p.lstm_hidden, p.lstm_layers, p.generative_hidden),
            (256, 2, 300)
        );
        assert_eq!((p.latent_dim, p.ddpg_state_dim()), (9, 9));
        assert_eq!(p.recognition_input_dim(), 13);
    }

    #[test]
    fn imagination_needs_the_latent_state() {
        let mut c = AgentConfig::tuned();
        c.imagined_fraction = 0.25;
        let e = c.validate().unwrap_err();
        assert!(e.contains("imagined_fraction"), "{e}");
        c.ddpg_input = DdpgInput::Belief;
        let e = c.validate().unwrap_err();
        assert!(e.contains("no coverage map"), "{e}");
        c.coverage_cells = 0;
        c.coverage_bonus = 0.0;
        let e = c.validate().unwrap_err();
        assert!(
            e.contains("search_reward = conditional: needs a coverage map"),
            "{e}"
        );
        c.search_reward = SearchReward::Swept;
        c.validate().unwrap();
        c.belief = false;
        assert!(c.validate().is_err());
    }
}
