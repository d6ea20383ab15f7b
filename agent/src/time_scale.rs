//! Time scales in seconds of flight, converted to env steps with a level's decision period τ
//! (`explorer_model::Level::tau`: 1, 0.5, 0.2 and 0.1 s for D0–D3), so that one preset means
//! the same thing at every level.
//!
//! The conversion (docs/agent.md, presets):
//! - the action repeat: k(τ) = max(1, round(action_repeat_s / τ)) env steps per decision, so
//!   the agent decides every k·τ seconds; every step count below is in decisions (transitions),
//!   converted with the decision period k·τ. Without an action repeat k = 1.
//! - discount: γ(τ) = γ₁ₛ^τ, where γ₁ₛ is the discount per second of flight. This is the exact
//!   form: a reward t seconds ahead is weighted γ₁ₛ^t at every level (the effective horizon
//!   −1/ln γ₁ₛ is the same in seconds). At τ = 1 s it returns γ₁ₛ bit for bit.
//! - a step count: n(τ) = round(seconds / τ), at least 1 where the count is a window or a
//!   period. At τ = 1 s it returns the seconds as given.
//!
//! What stays per step on purpose: `updates_per_step` (DDPG updates per stored transition: a
//! replay ratio, not a time), the capacities of the memories (a memory budget, in transitions)
//! and everything per update (learning rates, `soft_update`, batch sizes).

use serde::{Deserialize, Serialize};

/// Every time-scale hyper-parameter of a preset, in seconds of flight (summed over the
/// episodes that run in parallel, like the step counts they replace).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeScales {
    /// Discount per second of flight γ₁ₛ; the per-step discount is γ₁ₛ^τ.
    pub discount_per_s: f64,
    /// Truncated-BPTT window, s (→ `bptt_window`).
    pub bptt_window_s: f64,
    /// Flight collected per ELBO update, s (→ `belief_update_every`). It scales with the
    /// window so that each stored step is replayed as often at every level.
    pub belief_update_every_s: f64,
    /// Flight stored before the first ELBO update, s (→ `belief_learning_starts`).
    pub belief_learning_starts_s: f64,
    /// Flight of uniform random actions before the first DDPG update, s (→ `learning_starts`).
    pub learning_starts_s: f64,
    /// Flight over which the exploration noise decays, s (→ `noise_decay_steps`).
    pub noise_decay_s: f64,
    /// Flight after which the belief model is frozen, s (→ `belief_freeze_steps`); none =
    /// it trains throughout.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belief_freeze_s: Option<f64>,
    /// Whether the env's dense reward terms (boundary and tracking, paid every step) are
    /// weighted by τ / 1 s in training (→ `dense_reward_scale`), so that a second of flight
    /// earns the same at every level; the kill's +100 is paid once and stays as it is.
    #[serde(default)]
    pub dense_reward_per_s: bool,
    /// Seconds of flight each action is held for (→ `action_repeat` env steps); none = a
    /// decision every env step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_repeat_s: Option<f64>,
    /// Flight over which DDPG's learning rates halve, s (→ `lr_half_life_steps`): the rates
    /// at t seconds of flight are the preset's times 0.5^(t / this); none = constant rates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr_half_life_s: Option<f64>,
}

/// The step values of [`TimeScales`] at one τ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepScales {
    /// Per-step discount γ.
    pub gamma: f64,
    /// `bptt_window`, steps.
    pub bptt_window: usize,
    /// `belief_update_every`, steps.
    pub belief_update_every: usize,
    /// `belief_learning_starts`, steps.
    pub belief_learning_starts: usize,
    /// `learning_starts`, steps.
    pub learning_starts: usize,
    /// `noise_decay_steps`, steps.
    pub noise_decay_steps: usize,
    /// `belief_freeze_steps`, steps.
    pub belief_freeze_steps: Option<usize>,
    /// `dense_reward_scale`: τ / 1 s (τ of the env step, since it weights each env step's
    /// reward), or 1.
    pub dense_reward_scale: f64,
    /// `action_repeat`, env steps per decision.
    pub action_repeat: usize,
    /// `lr_half_life_steps`, steps.
    pub lr_half_life_steps: Option<usize>,
}

/// The per-step discount for a discount per second of flight: γ₁ₛ^τ.
pub fn gamma_for(discount_per_s: f64, tau: f64) -> f64 {
    discount_per_s.powf(tau)
}

/// Steps in `seconds` of flight at τ: round(seconds / τ).
pub fn steps_for(seconds: f64, tau: f64) -> usize {
    (seconds / tau).round() as usize
}

impl TimeScales {
    /// The step values at env step `tau` (s, the level's τ). Counts are in decisions of
    /// k·τ seconds, k the action repeat.
    pub fn for_tau(&self, tau: f64) -> StepScales {
        let repeat = self.action_repeat_s.map_or(1, |s| steps_for(s, tau).max(1));
        let decision = repeat as f64 * tau;
        StepScales {
            gamma: gamma_for(self.discount_per_s, decision),
            bptt_window: steps_for(self.bptt_window_s, decision).max(1),
            belief_update_every: steps_for(self.belief_update_every_s, decision).max(1),
            belief_learning_starts: steps_for(self.belief_learning_starts_s, decision),
            learning_starts: steps_for(self.learning_starts_s, decision),
            noise_decay_steps: steps_for(self.noise_decay_s, decision),
            belief_freeze_steps: self.belief_freeze_s.map(|s| steps_for(s, decision)),
            dense_reward_scale: if self.dense_reward_per_s { tau } else { 1.0 },
            action_repeat: repeat,
            lr_half_life_steps: self.lr_half_life_s.map(|s| steps_for(s, decision).max(1)),
        }
    }

    /// The effective discount horizon −1/ln γ₁ₛ, s (∞ for γ₁ₛ = 1).
    pub fn horizon_s(&self) -> f64 {
        -1.0 / self.discount_per_s.ln()
    }

    /// Checks every value; the message names the field and what is allowed.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.discount_per_s > 0.0 && self.discount_per_s <= 1.0) {
            return Err(format!(
                "time_scales.discount_per_s = {}: must lie in (0, 1]",
                self.discount_per_s
            ));
        }
        for (name, v, min) in [
            ("bptt_window_s", self.bptt_window_s, f64::MIN_POSITIVE),
            (
                "belief_update_every_s",
                self.belief_update_every_s,
                f64::MIN_POSITIVE,
            ),
            (
                "belief_learning_starts_s",
                self.belief_learning_starts_s,
                0.0,
            ),
            ("learning_starts_s", self.learning_starts_s, 0.0),
            ("noise_decay_s", self.noise_decay_s, 0.0),
            ("belief_freeze_s", self.belief_freeze_s.unwrap_or(0.0), 0.0),
            ("action_repeat_s", self.action_repeat_s.unwrap_or(0.0), 0.0),
            (
                "lr_half_life_s",
                self.lr_half_life_s.unwrap_or(1.0),
                f64::MIN_POSITIVE,
            ),
        ] {
            if !(v.is_finite() && v >= min) {
                return Err(format!(
                    "time_scales.{name} = {v}: must be a finite number of seconds {}",
                    if min > 0.0 { "> 0" } else { "≥ 0" }
                ));
            }
        }
        Ok(())
    }
}

/// Checks a decision period τ, s.
pub fn validate_tau(tau: f64) -> Result<(), String> {
    if tau.is_finite() && tau > 0.0 {
        Ok(())
    } else {
        Err(format!(
            "tau = {tau}: must be a finite number of seconds > 0"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{AgentConfig, Preset};
    use explorer_model::Level;

    /// The `tuned` preset's step values before they were given in seconds (the D0 main job).
    fn tuned_d0_literal() -> AgentConfig {
        AgentConfig {
            time_scales: None,
            bptt_window: 16,
            belief_update_every: 32,
            belief_learning_starts: 2_000,
            learning_starts: 2_000,
            noise_decay_steps: 150_000,
            gamma: 0.95,
            ..AgentConfig::tuned()
        }
    }

    #[test]
    fn d0_reproduces_the_tuned_step_values_exactly() {
        assert_eq!(Level::D0.tau(), 1.0);
        let c = AgentConfig::preset_at(Preset::Tuned, Level::D0.tau()).unwrap();
        assert!(c.time_scales.is_some());
        assert_eq!(c.gamma.to_bits(), 0.95f64.to_bits());
        assert_eq!(
            AgentConfig {
                time_scales: None,
                ..c.clone()
            },
            tuned_d0_literal()
        );
        // `tuned()` itself is the D0 resolution.
        assert_eq!(c, AgentConfig::tuned());
    }

    /// The `tuned` preset with a decision every env step, at `tau`.
    fn tuned_without_repeat(tau: f64) -> AgentConfig {
        AgentConfig::tuned()
            .with_time_scales(tau, |ts| ts.action_repeat_s = None)
            .unwrap()
    }

    #[test]
    fn step_counts_scale_with_tau_and_the_horizon_in_seconds_stays() {
        let d0 = tuned_without_repeat(Level::D0.tau());
        assert_eq!(
            d0,
            AgentConfig {
                time_scales: d0.time_scales,
                ..AgentConfig::tuned()
            }
        );
        let scales = d0.time_scales.unwrap();
        for level in Level::ALL {
            let tau = level.tau();
            let c = tuned_without_repeat(tau);
            c.validate().unwrap();
            assert_eq!(c.action_repeat, 1);
            let k = Level::D0.tau() / tau;
            let scaled = |n: usize| (n as f64 * k).round() as usize;
            assert_eq!(c.bptt_window, scaled(d0.bptt_window), "{level}");
            assert_eq!(c.belief_update_every, scaled(d0.belief_update_every));
            assert_eq!(c.belief_learning_starts, scaled(d0.belief_learning_starts));
            assert_eq!(c.learning_starts, scaled(d0.learning_starts));
            assert_eq!(c.noise_decay_steps, scaled(d0.noise_decay_steps));
            assert_eq!(
                c.belief_freeze_steps.unwrap(),
                scaled(d0.belief_freeze_steps.unwrap())
            );
            // A second of flight earns the same dense reward at every level.
            assert_eq!(c.dense_reward_scale, tau);
            // The same discount over the same seconds of flight: γ^(1/τ) = γ₁ₛ.
            let per_s = c.gamma.powf(1.0 / tau);
            assert!(
                (per_s - scales.discount_per_s).abs() < 1e-12,
                "{level}: {per_s}"
            );
            // Per-step, not time, values are left alone.
            assert_eq!(c.updates_per_step, d0.updates_per_step);
            assert_eq!(c.replay_capacity, d0.replay_capacity);
            assert_eq!(c.sequence_capacity, d0.sequence_capacity);
        }
        let d3 = tuned_without_repeat(Level::D3.tau());
        assert_eq!(
            (
                d3.bptt_window,
                d3.belief_update_every,
                d3.belief_learning_starts,
                d3.learning_starts,
                d3.noise_decay_steps
            ),
            (160, 320, 20_000, 20_000, 1_500_000)
        );
        assert!((d3.gamma - 0.95f64.powf(0.1)).abs() < 1e-15);
        assert!((scales.horizon_s() - 19.4957).abs() < 1e-3);
    }

    #[test]
    fn holding_each_action_for_a_second_makes_every_level_decide_like_d0() {
        let d0 = AgentConfig::preset_at(Preset::Tuned, Level::D0.tau()).unwrap();
        assert_eq!(d0.action_repeat, 1);
        for (level, k) in Level::ALL.into_iter().zip([1, 2, 5, 10]) {
            let c = AgentConfig::preset_at(Preset::Tuned, level.tau()).unwrap();
            c.validate().unwrap();
            assert_eq!(c.action_repeat, k, "{level}");
            // Every count is in decisions of k·τ = 1 s: D0's, bit for bit.
            assert_eq!(c.gamma.to_bits(), d0.gamma.to_bits(), "{level}");
            assert_eq!(
                (
                    c.bptt_window,
                    c.belief_update_every,
                    c.belief_learning_starts,
                    c.learning_starts,
                    c.noise_decay_steps,
                    c.belief_freeze_steps
                ),
                (
                    d0.bptt_window,
                    d0.belief_update_every,
                    d0.belief_learning_starts,
                    d0.learning_starts,
                    d0.noise_decay_steps,
                    d0.belief_freeze_steps
                )
            );
            // The dense weight is per env step: the k steps of a decision earn k·τ = 1 s.
            assert_eq!(c.dense_reward_scale, level.tau());
        }
        // Holds round to whole env steps, at least one.
        let hold = |s: f64, tau: f64| {
            TimeScales {
                action_repeat_s: Some(s),
                ..AgentConfig::tuned_time_scales()
            }
            .for_tau(tau)
        };
        assert_eq!(hold(0.45, 0.2).action_repeat, 2);
        assert_eq!(hold(0.04, 0.1).action_repeat, 1);
        let st = hold(0.45, 0.2);
        assert_eq!(st.bptt_window, 40);
        assert!((st.gamma - 0.95f64.powf(0.4)).abs() < 1e-15);
        assert!(TimeScales {
            action_repeat_s: Some(f64::NAN),
            ..AgentConfig::tuned_time_scales()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn the_lr_half_life_converts_with_the_decision_period_and_must_be_positive() {
        // A half-life of 1 M s of flight: 1 M decisions at D0, 1 M decisions of 1 s at D3
        // with the 1 s hold, 10 M env steps at D3 without it.
        let half = |hold: Option<f64>, tau: f64| {
            TimeScales {
                lr_half_life_s: Some(1.0e6),
                action_repeat_s: hold,
                ..AgentConfig::tuned_time_scales()
            }
            .for_tau(tau)
            .lr_half_life_steps
        };
        assert_eq!(half(Some(1.0), 1.0), Some(1_000_000));
        assert_eq!(half(Some(1.0), 0.1), Some(1_000_000));
        assert_eq!(half(None, 0.1), Some(10_000_000));
        for bad in [0.0, -1.0, f64::INFINITY] {
            let e = TimeScales {
                lr_half_life_s: Some(bad),
                ..AgentConfig::tuned_time_scales()
            }
            .validate()
            .unwrap_err();
            assert!(e.contains("lr_half_life_s"), "{e}");
        }
    }

    #[test]
    fn the_paper_preset_keeps_table_2_per_step_at_every_level() {
        for level in Level::ALL {
            let c = AgentConfig::preset_at(Preset::Paper, level.tau()).unwrap();
            assert_eq!(c, AgentConfig::paper(), "{level}");
            assert_eq!(c.time_scales, None);
            assert_eq!(
                (c.gamma, c.bptt_window, c.learning_starts),
                (0.9, 32, 5_000)
            );
        }
    }

    #[test]
    fn conversion_rounds_and_keeps_windows_positive() {
        assert_eq!(steps_for(16.0, 0.1), 160);
        assert_eq!(steps_for(16.0, 0.2), 80);
        assert_eq!(steps_for(1.26, 0.5), 3);
        assert_eq!(gamma_for(0.95, 1.0), 0.95);
        let s = TimeScales {
            discount_per_s: 0.9,
            bptt_window_s: 0.01,
            belief_update_every_s: 0.01,
            belief_learning_starts_s: 0.0,
            learning_starts_s: 0.0,
            noise_decay_s: 0.0,
            belief_freeze_s: None,
            dense_reward_per_s: true,
            action_repeat_s: None,
            lr_half_life_s: None,
        };
        let st = s.for_tau(1.0);
        assert_eq!(st.dense_reward_scale, 1.0);
        assert_eq!(s.for_tau(0.2).dense_reward_scale, 0.2);
        assert_eq!(
            TimeScales {
                dense_reward_per_s: false,
                ..s
            }
            .for_tau(0.2)
            .dense_reward_scale,
            1.0
        );
        assert_eq!((st.bptt_window, st.belief_update_every), (1, 1));
        assert!(TimeScales {
            bptt_window_s: 0.0,
            ..s
        }
        .validate()
        .is_err());
        assert!(TimeScales {
            discount_per_s: 1.5,
            ..s
        }
        .validate()
        .is_err());
        assert!(validate_tau(0.0).is_err());
    }

    #[test]
    fn configs_saved_before_time_scales_still_load() {
        let mut v = serde_json::to_value(AgentConfig::tuned()).unwrap();
        v.as_object_mut().unwrap().remove("time_scales");
        let c: AgentConfig = serde_json::from_value(v).unwrap();
        assert_eq!(c, tuned_d0_literal());
        let p = serde_json::to_value(AgentConfig::paper()).unwrap();
        assert!(
            p.get("time_scales").is_none(),
            "paper configs are unchanged"
        );
    }
}
