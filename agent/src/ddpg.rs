//! DDPG (Sec. IV-A, Eq. 12–14, Fig. 7): a deterministic actor μ(S) with tanh output, a critic
//! Q(S, A), their target copies updated softly (Eq. 12), and Adam on both (Table 2).

use anyhow::{Context, Result};
use std::collections::HashMap;
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::config::{AgentConfig, ACTION_DIM};
use crate::mlp::Mlp2;
use crate::optim::{named_parameters, Adam, Optimizer};
use crate::replay::Transitions;

/// μ(S): state → 300 → 2, tanh (actions in [−1, 1]²).
#[derive(Debug)]
pub struct Actor {
    net: Mlp2,
}

impl Actor {
    fn new(vs: &nn::VarStore, state_dim: i64, hidden: i64) -> Actor {
        Actor {
            net: Mlp2::new(&(vs.root() / "actor"), state_dim, hidden, ACTION_DIM),
        }
    }

    /// μ(S).
    pub fn forward(&self, state: &Tensor) -> Tensor {
        self.net.forward(state).tanh()
    }
}

/// Q(S, A): [state, action] → 300 → 1.
#[derive(Debug)]
pub struct Critic {
    net: Mlp2,
}

impl Critic {
    fn new(vs: &nn::VarStore, state_dim: i64, hidden: i64) -> Critic {
        Critic {
            net: Mlp2::new(&(vs.root() / "critic"), state_dim + ACTION_DIM, hidden, 1),
        }
    }

    /// Q(S, A).
    pub fn forward(&self, state: &Tensor, action: &Tensor) -> Tensor {
        self.net.forward(&Tensor::cat(&[state, action], 1))
    }
}

/// Losses of one DDPG update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DdpgLosses {
    /// Eq. 14: mean squared TD error.
    pub critic: f64,
    /// −mean Q(S, μ(S)) (the objective whose gradient is Eq. 13).
    pub actor: f64,
}

/// Actor, critic, their targets and optimizers.
#[derive(Debug)]
pub struct Ddpg {
    /// The actor's parameters.
    pub actor_vs: nn::VarStore,
    /// The critic's parameters.
    pub critic_vs: nn::VarStore,
    /// μ' (Eq. 12).
    pub actor_target_vs: nn::VarStore,
    /// Q' (Eq. 12).
    pub critic_target_vs: nn::VarStore,
    actor: Actor,
    critic: Critic,
    actor_target: Actor,
    critic_target: Critic,
    actor_opt: Adam,
    critic_opt: Adam,
    /// (target variable, its source) of both nets, for Eq. 12.
    target_pairs: Vec<(Tensor, Tensor)>,
    gamma: f64,
    soft_update: f64,
    reward_scale: f64,
}

impl Ddpg {
    /// Fresh networks for `cfg`; the targets start as copies.
    pub fn new(cfg: &AgentConfig, device: Device) -> Result<Ddpg> {
        let d = cfg.ddpg_state_dim();
        let actor_vs = nn::VarStore::new(device);
        let critic_vs = nn::VarStore::new(device);
        let mut actor_target_vs = nn::VarStore::new(device);
        let mut critic_target_vs = nn::VarStore::new(device);
        let actor = Actor::new(&actor_vs, d, cfg.actor_hidden);
        let critic = Critic::new(&critic_vs, d, cfg.critic_hidden);
        let actor_target = Actor::new(&actor_target_vs, d, cfg.actor_hidden);
        let critic_target = Critic::new(&critic_target_vs, d, cfg.critic_hidden);
        actor_target_vs
            .copy(&actor_vs)
            .context("copy the actor into its target")?;
        critic_target_vs
            .copy(&critic_vs)
            .context("copy the critic into its target")?;
        let adam = |vs: &nn::VarStore, lr: f64| {
            Adam::new(
                named_parameters(vs),
                lr,
                cfg.adam_beta1,
                cfg.adam_beta2,
                cfg.adam_eps,
            )
        };
        let (actor_opt, critic_opt) = (
            adam(&actor_vs, cfg.actor_lr),
            adam(&critic_vs, cfg.critic_lr),
        );
        // Each target in one buffer too, in the same name order as its source's, so that
        // Eq. 12 is one op per network.
        let target_pairs = vec![
            target_pair(&actor_target_vs, &actor_opt)?,
            target_pair(&critic_target_vs, &critic_opt)?,
        ];
        Ok(Ddpg {
            target_pairs,
            actor_opt,
            critic_opt,
            actor_vs,
            critic_vs,
            actor_target_vs,
            critic_target_vs,
            actor,
            critic,
            actor_target,
            critic_target,
            gamma: cfg.gamma,
            soft_update: cfg.soft_update,
            reward_scale: cfg.reward_scale,
        })
    }

    /// μ(S) without gradient.
    pub fn act(&self, state: &Tensor) -> Tensor {
        tch::no_grad(|| self.actor.forward(state))
    }

    /// Q(S, A) without gradient.
    pub fn q_value(&self, state: &Tensor, action: &Tensor) -> Tensor {
        tch::no_grad(|| self.critic.forward(state, action))
    }

    /// One update of critic (Eq. 14), actor (Eq. 13) and targets (Eq. 12).
    pub fn update(&mut self, b: &Transitions) -> DdpgLosses {
        let target: Tensor = tch::no_grad(|| {
            let next_q = self
                .critic_target
                .forward(&b.next_state, &self.actor_target.forward(&b.next_state));
            &b.reward * self.reward_scale + (1.0 - &b.terminated) * next_q * self.gamma
        });
        let q = self.critic.forward(&b.state, &b.action);
        let critic_loss = (q - target).square().mean(Kind::Float);
        self.critic_opt.minimize(&critic_loss, 0.0);
        let actor_loss = -self
            .critic
            .forward(&b.state, &self.actor.forward(&b.state))
            .mean(Kind::Float);
        self.actor_opt.minimize(&actor_loss, 0.0);
        self.soft_update_targets();
        DdpgLosses {
            critic: critic_loss.double_value(&[]),
            actor: actor_loss.double_value(&[]),
        }
    }

    /// Eq. 12: θ' ← σ θ + (1 − σ) θ' for both targets.
    pub fn soft_update_targets(&mut self) {
        soft_update(&self.target_pairs, self.soft_update);
    }

    /// Both optimizers' state, named, for a checkpoint.
    pub fn optimizer_state(&self) -> Vec<(String, Tensor)> {
        let mut out: Vec<(String, Tensor)> = Vec::new();
        for (prefix, opt) in [
            ("actor_opt", &self.actor_opt),
            ("critic_opt", &self.critic_opt),
        ] {
            out.extend(
                opt.state()
                    .into_iter()
                    .map(|(k, v)| (format!("{prefix}.{k}"), v)),
            );
        }
        out
    }

    /// Restores [`Ddpg::optimizer_state`].
    pub fn load_optimizer_state(&mut self, named: &HashMap<String, Tensor>) -> Result<()> {
        for (prefix, opt) in [
            ("actor_opt", &mut self.actor_opt),
            ("critic_opt", &mut self.critic_opt),
        ] {
            let p = format!("{prefix}.");
            let sub: HashMap<String, Tensor> = named
                .iter()
                .filter_map(|(k, v)| {
                    k.strip_prefix(&p)
                        .map(|s| (s.to_owned(), v.shallow_clone()))
                })
                .collect();
            opt.load_state(&sub)?;
        }
        Ok(())
    }
}

/// θ' ← σ θ + (1 − σ) θ' for each (target, source) pair, outside the autograd graph.
pub fn soft_update(pairs: &[(Tensor, Tensor)], sigma: f64) {
    tch::no_grad(|| {
        for (target, source) in pairs {
            let _ = target.shallow_clone().lerp_(source, sigma);
        }
    });
}

/// The target's parameters moved into one buffer, beside its source's buffer: the two hold
/// the same names in the same order, so element k of one is element k of the other.
fn target_pair(target: &nn::VarStore, source: &Adam) -> Result<(Tensor, Tensor)> {
    let params = named_parameters(target);
    let names = |p: &[(String, Tensor)]| {
        p.iter()
            .map(|(n, t)| (n.clone(), t.size()))
            .collect::<Vec<_>>()
    };
    if names(&params) != names(source.parameters()) {
        anyhow::bail!("a target network's variables differ from its source's");
    }
    Ok((
        crate::optim::flatten(&params),
        source.flat().shallow_clone(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `tuned` preset's DDPG with the belief off, torch seeded with `seed`.
    fn tuned_without_belief(seed: i64) -> (AgentConfig, Ddpg) {
        tch::manual_seed(seed);
        let mut cfg = AgentConfig::tuned();
        cfg.belief = false;
        let ddpg = Ddpg::new(&cfg, Device::Cpu).unwrap();
        (cfg, ddpg)
    }

    #[test]
    fn soft_update_is_eq_12() {
        let target = Tensor::from_slice(&[1.0f32, 2.0]);
        let source = Tensor::from_slice(&[3.0f32, 6.0]);
        let pairs = [(target.shallow_clone(), source.shallow_clone())];
        soft_update(&pairs, 0.25);
        // 0.25·3 + 0.75·1 = 1.5; 0.25·6 + 0.75·2 = 3.
        assert_eq!(Vec::<f32>::try_from(&target).unwrap(), vec![1.5, 3.0]);
        soft_update(&pairs, 1.0);
        assert_eq!(Vec::<f32>::try_from(&target).unwrap(), vec![3.0, 6.0]);
        // The source is untouched.
        assert_eq!(Vec::<f32>::try_from(&source).unwrap(), vec![3.0, 6.0]);
    }

    /// The networks' variables live in their buffers: an update through the buffers moves
    /// what the networks compute, a target starts equal to its source and follows it by
    /// Eq. 12, and a checkpoint round trip keeps the link.
    #[test]
    fn the_networks_live_in_their_buffers_across_updates_and_checkpoints() {
        let (cfg, mut ddpg) = tuned_without_belief(4);
        let in_buffer = |vs: &nn::VarStore, flat: &Tensor| {
            let parts: Vec<Tensor> = named_parameters(vs)
                .iter()
                .map(|(_, p)| p.reshape([-1]))
                .collect();
            Tensor::cat(&parts, 0).equal(flat)
        };
        let check = |d: &Ddpg| {
            assert!(in_buffer(&d.actor_vs, d.actor_opt.flat()));
            assert!(in_buffer(&d.critic_vs, d.critic_opt.flat()));
            assert!(in_buffer(&d.actor_target_vs, &d.target_pairs[0].0));
            assert!(in_buffer(&d.critic_target_vs, &d.target_pairs[1].0));
        };
        check(&ddpg);
        assert!(
            ddpg.target_pairs[0].0.equal(ddpg.actor_opt.flat()),
            "targets start as copies"
        );
        let b = 32;
        let state = Tensor::rand([b, cfg.ddpg_state_dim()], (Kind::Float, Device::Cpu));
        let batch = Transitions {
            state: state.shallow_clone(),
            action: Tensor::rand([b, 2], (Kind::Float, Device::Cpu)) * 2.0 - 1.0,
            reward: Tensor::ones([b, 1], (Kind::Float, Device::Cpu)),
            next_state: state.shallow_clone(),
            terminated: Tensor::zeros([b, 1], (Kind::Float, Device::Cpu)),
        };
        let mu = ddpg.act(&state);
        let target_before = ddpg.target_pairs[0].0.copy();
        ddpg.update(&batch);
        check(&ddpg);
        assert!(!ddpg.act(&state).equal(&mu), "the update moved the actor");
        let expected = &target_before + (ddpg.actor_opt.flat() - &target_before) * cfg.soft_update;
        let err = (&ddpg.target_pairs[0].0 - expected)
            .abs()
            .max()
            .double_value(&[]);
        assert!(err < 1e-6, "Eq. 12 on the buffers: {err}");

        let dir = std::env::temp_dir().join(format!("explorer-ddpg-flat-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("actor.safetensors");
        ddpg.actor_vs.save(&path).unwrap();
        let mut back = Ddpg::new(&cfg, Device::Cpu).unwrap();
        back.actor_vs.load(&path).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        check(&back);
        assert!(
            back.act(&state).equal(&ddpg.act(&state)),
            "the loaded actor acts the same"
        );
        back.update(&batch);
        check(&back);
    }

    #[test]
    fn an_update_moves_q_towards_the_td_target_and_targets_lag() {
        let (cfg, mut ddpg) = tuned_without_belief(3);
        let b = 64;
        let state = Tensor::rand([b, cfg.ddpg_state_dim()], (Kind::Float, Device::Cpu));
        let batch = Transitions {
            state: state.shallow_clone(),
            action: Tensor::rand([b, 2], (Kind::Float, Device::Cpu)) * 2.0 - 1.0,
            reward: Tensor::ones([b, 1], (Kind::Float, Device::Cpu)) * 10.0,
            next_state: state.shallow_clone(),
            terminated: Tensor::ones([b, 1], (Kind::Float, Device::Cpu)),
        };
        // Terminal transitions: the target is reward_scale·R = 1 exactly.
        let before = ddpg.update(&batch).critic;
        let mut last = before;
        for _ in 0..200 {
            last = ddpg.update(&batch).critic;
        }
        assert!(last < 0.1 * before, "critic loss {before} → {last}");
        let online = ddpg.actor_vs.variables();
        let target = ddpg.actor_target_vs.variables();
        let gap: f64 = online
            .iter()
            .map(|(k, v)| (v - &target[k]).abs().max().double_value(&[]))
            .fold(0.0, f64::max);
        assert!(gap > 0.0, "the target must lag behind the online actor");
    }
}
