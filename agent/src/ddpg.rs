//! DDPG (Sec. IV-A, Eq. 12–14, Fig. 7): a deterministic actor μ(S) with tanh output, a critic
//! Q(S, A), their target copies updated softly (Eq. 12), and Adam on both (Table 2).

use anyhow::{Context, Result};
use std::collections::HashMap;
use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::config::{AgentConfig, ACTION_DIM};
use crate::mlp::{Mlp2, Mlp2Grads};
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
    /// Where each step's hand-written backward pass writes its gradient.
    actor_grads: Mlp2Grads,
    critic_grads: Mlp2Grads,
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
            (
                buffer_like(&actor_target_vs, &actor_opt)?,
                actor_opt.flat().shallow_clone(),
            ),
            (
                buffer_like(&critic_target_vs, &critic_opt)?,
                critic_opt.flat().shallow_clone(),
            ),
        ];
        Ok(Ddpg {
            actor_grads: Mlp2Grads::beside("actor", actor_opt.parameters())?,
            critic_grads: Mlp2Grads::beside("critic", critic_opt.parameters())?,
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

    /// One update of actor (Eq. 13), critic (Eq. 14) and targets (Eq. 12). The actor step
    /// comes first and ascends the critic as it is before this update's critic step
    /// (docs/agent.md Sec. 3, "The actor step first"); the part of the critic's first layer
    /// from the batch's states is the same in both steps' passes and computed once.
    pub fn update(&mut self, b: &Transitions) -> DdpgLosses {
        let lead = tch::no_grad(|| self.critic.net.leading_part(&b.state));
        let actor = self.actor_step(&b.state, &lead);
        let critic = self.critic_step(b, &lead);
        self.soft_update_targets();
        DdpgLosses { critic, actor }
    }

    /// One Adam step of the actor up the gradient of mean Q(S, μ(S)) (the critic's weights
    /// get no gradient), back-propagated by hand (docs/agent.md Sec. 3); `lead` is the
    /// critic's first layer from `state` ([`Mlp2::leading_part`]). Returns the loss, −mean Q.
    fn actor_step(&mut self, state: &Tensor, lead: &Tensor) -> f64 {
        tch::no_grad(|| {
            let a = self.actor.net.forward_kept(state);
            let mu = a.output.tanh();
            let c = self.critic.net.forward_kept_after(lead, &mu);
            let (b, d) = (state.size()[0], state.size()[1]);
            // ∂L/∂Q = −1/B, the same for every row (one row, broadcast), through the critic
            // to its action columns, then through tanh.
            let dq = Tensor::full([1, 1], -1.0 / b as f64, (Kind::Float, state.device()));
            let dmu = self
                .critic
                .net
                .input_gradient(&c.hidden, &dq, d, ACTION_DIM);
            let dpre = Tensor::tanh_backward(&dmu, &mu);
            self.actor
                .net
                .backward(state, &a.hidden, &dpre, &self.actor_grads);
            self.actor_opt.apply_flat(&self.actor_grads.flat);
            -c.output.mean(Kind::Float).double_value(&[])
        })
    }

    /// One Adam step of the critic down the mean squared TD error, with the target
    /// y = scale·R + (1 − terminated)·γ·Q'(S', μ'(S')), back-propagated by hand; `lead` as
    /// for [`Ddpg::actor_step`]. Returns the loss.
    fn critic_step(&mut self, b: &Transitions, lead: &Tensor) -> f64 {
        tch::no_grad(|| {
            let next_q = self
                .critic_target
                .forward(&b.next_state, &self.actor_target.forward(&b.next_state));
            let target: Tensor =
                &b.reward * self.reward_scale + (1.0 - &b.terminated) * next_q * self.gamma;
            let c = self.critic.net.forward_kept_after(lead, &b.action);
            let err: Tensor = c.output - target;
            let loss = err.square().mean(Kind::Float).double_value(&[]);
            // ∂L/∂Q = 2 (Q − y) / B.
            let dq = err * (2.0 / b.state.size()[0] as f64);
            let x = Tensor::cat(&[&b.state, &b.action], 1);
            self.critic
                .net
                .backward(&x, &c.hidden, &dq, &self.critic_grads);
            self.critic_opt.apply_flat(&self.critic_grads.flat);
            loss
        })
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

/// The parameters of `target` (the target of `source`'s network) moved into one buffer
/// laid out like `source`'s: the two hold the same names in the same order, so element k of
/// one is element k of the other.
fn buffer_like(target: &nn::VarStore, source: &Adam) -> Result<Tensor> {
    let params = named_parameters(target);
    let names = |p: &[(String, Tensor)]| {
        p.iter()
            .map(|(n, t)| (n.clone(), t.size()))
            .collect::<Vec<_>>()
    };
    if names(&params) != names(source.parameters()) {
        anyhow::bail!("a target network's variables differ from its source's");
    }
    Ok(crate::optim::flatten(&params))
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

    /// A batch of transitions from `state` and `action` with the given reward.
    fn batch_from(state: &Tensor, action: &Tensor, reward: f64) -> Transitions {
        let b = state.size()[0];
        let f = (Kind::Float, Device::Cpu);
        Transitions {
            state: state.shallow_clone(),
            action: action.shallow_clone(),
            reward: Tensor::ones([b, 1], f) * reward,
            next_state: state.flip([0]),
            terminated: Tensor::zeros([b, 1], f),
        }
    }

    /// A second DDPG equal to `d`: its networks copied, its optimizers as fresh as `d`'s (so
    /// that tests beside this one, drawing from torch's generator, cannot tell them apart).
    fn twin(cfg: &AgentConfig, d: &Ddpg) -> Ddpg {
        let mut t = Ddpg::new(cfg, Device::Cpu).unwrap();
        t.actor_vs.copy(&d.actor_vs).unwrap();
        t.critic_vs.copy(&d.critic_vs).unwrap();
        t.actor_target_vs.copy(&d.actor_target_vs).unwrap();
        t.critic_target_vs.copy(&d.critic_target_vs).unwrap();
        t
    }

    fn random_actions(b: i64) -> Tensor {
        Tensor::rand([b, 2], (Kind::Float, Device::Cpu)) * 2.0 - 1.0
    }

    /// The actor step reads the critic as it was before the update: two updates whose
    /// batches share their states but not their rewards move the critics apart and the
    /// actors alike.
    #[test]
    fn the_actor_step_ascends_the_critic_before_this_updates_critic_step() {
        let (cfg, mut one) = tuned_without_belief(8);
        let mut two = twin(&cfg, &one);
        let state = Tensor::rand([64, cfg.ddpg_state_dim()], (Kind::Float, Device::Cpu));
        let action = random_actions(64);
        let low = batch_from(&state, &action, -5.0);
        let high = batch_from(&state, &action, 5.0);
        one.update(&low);
        two.update(&high);
        let critic = |d: &Ddpg| d.q_value(&state, &low.action);
        assert!(!critic(&one).equal(&critic(&two)), "the critics differ");
        assert!(one.act(&state).equal(&two.act(&state)), "the actors do not");
        // The next update's actor step reads the updated critics, and the actors part.
        let next = batch_from(&state, &action, 0.0);
        one.update(&next);
        two.update(&next);
        assert!(!one.act(&state).equal(&two.act(&state)));
    }

    /// The gradients of the critic's loss (Eq. 14) and the actor's (Eq. 13), by autograd,
    /// flattened in each optimizer's order.
    fn autograd_gradients(d: &Ddpg, b: &Transitions) -> (Tensor, Tensor) {
        let target: Tensor = tch::no_grad(|| {
            let next_q = d
                .critic_target
                .forward(&b.next_state, &d.actor_target.forward(&b.next_state));
            &b.reward * d.reward_scale + (1.0 - &b.terminated) * next_q * d.gamma
        });
        let grads = |loss: &Tensor, opt: &Adam| {
            let params: Vec<&Tensor> = opt.parameters().iter().map(|(_, p)| p).collect();
            let g = Tensor::run_backward(&[loss], &params, false, false);
            let parts: Vec<Tensor> = g.iter().map(|g| g.reshape([-1])).collect();
            Tensor::cat(&parts, 0)
        };
        let critic_loss = (d.critic.forward(&b.state, &b.action) - target)
            .square()
            .mean(Kind::Float);
        let actor_loss = -d
            .critic
            .forward(&b.state, &d.actor.forward(&b.state))
            .mean(Kind::Float);
        (
            grads(&critic_loss, &d.critic_opt),
            grads(&actor_loss, &d.actor_opt),
        )
    }

    /// The hand-written backward passes give autograd's gradients, to rounding, with the
    /// ReLUs active and inactive, at every level of the batch's rewards.
    #[test]
    fn the_hand_written_gradients_are_autograds() {
        let (cfg, mut ddpg) = tuned_without_belief(11);
        for k in 0..3 {
            let state = Tensor::randn([64, cfg.ddpg_state_dim()], (Kind::Float, Device::Cpu));
            let mut b = batch_from(&state, &random_actions(64), k as f64 - 1.0);
            b.terminated = Tensor::rand([64, 1], (Kind::Float, Device::Cpu)).round();
            let (critic, actor) = autograd_gradients(&ddpg, &b);
            ddpg.update(&b);
            for (name, by_hand, reference) in [
                ("critic", &ddpg.critic_grads.flat, &critic),
                ("actor", &ddpg.actor_grads.flat, &actor),
            ] {
                let scale = reference.abs().max().double_value(&[]);
                let err = (by_hand - reference).abs().max().double_value(&[]);
                assert!(scale > 1e-6, "{name}: a gradient to compare");
                assert!(
                    err <= 1e-5 * scale,
                    "{name} update {k}: {err} against {scale}"
                );
            }
        }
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
