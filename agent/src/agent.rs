//! The learnable agent as one value: configuration, belief model (unless `--belief off`) with
//! its AdaDelta, and DDPG; plus how it is saved and loaded.

use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::fs;
use std::path::Path;
use tch::{Device, Tensor};

use crate::belief::{BeliefModel, ElboTerms, SequenceBatch};
use crate::checkpoint::write_atomic;
use crate::config::AgentConfig;
use crate::ddpg::{Ddpg, Net};
use crate::optim::{named_parameters, AdaDelta, Optimizer};

/// Networks and optimizers.
#[derive(Debug)]
pub struct Agent {
    /// The hyper-parameters it was built with.
    pub cfg: AgentConfig,
    /// The belief model; `None` with `--belief off`.
    pub belief: Option<BeliefModel>,
    belief_opt: Option<AdaDelta>,
    /// Actor, critic and their targets.
    pub ddpg: Ddpg,
}

/// The belief model with its optimizer: what an ELBO update needs ([`Agent::split_mut`]).
#[derive(Debug)]
pub struct BeliefTrainer<'a> {
    // Exclusive, though only read: a tensor is `Send` but not `Sync`, so only a `&mut` of
    // one may go to another thread.
    model: &'a mut BeliefModel,
    opt: &'a mut AdaDelta,
    grad_clip: f64,
}

impl BeliefTrainer<'_> {
    /// One ELBO update (Eq. 19) on `batch`: AdaDelta ascends the ELBO, with the gradient
    /// clipped to the config's `belief_grad_clip`.
    pub fn update(&mut self, batch: &SequenceBatch) -> ElboTerms {
        let terms = self.model.elbo(batch);
        self.opt.minimize(&(-&terms.elbo), self.grad_clip);
        terms
    }

    /// The model it trains.
    pub fn model(&self) -> &BeliefModel {
        self.model
    }
}

/// File names inside a checkpoint directory.
const CONFIG: &str = "config.json";
const BELIEF: &str = "belief.safetensors";
const ACTOR: &str = "actor.safetensors";
const CRITIC: &str = "critic.safetensors";
const ACTOR_TARGET: &str = "actor_target.safetensors";
const CRITIC_TARGET: &str = "critic_target.safetensors";
const OPTIMIZERS: &str = "optimizers.safetensors";
/// DDPG's networks and their files.
const NET_FILES: [(Net, &str); 4] = [
    (Net::Actor, ACTOR),
    (Net::Critic, CRITIC),
    (Net::ActorTarget, ACTOR_TARGET),
    (Net::CriticTarget, CRITIC_TARGET),
];

impl Agent {
    /// Fresh networks for a validated `cfg` (torch's generator seeds the initialization).
    pub fn new(cfg: AgentConfig, device: Device) -> Result<Agent> {
        cfg.validate().map_err(anyhow::Error::msg)?;
        let belief = cfg.belief.then(|| BeliefModel::new(&cfg, device));
        let belief_opt = belief.as_ref().map(|b| {
            AdaDelta::new(
                named_parameters(&b.vs),
                cfg.belief_lr,
                cfg.adadelta_rho,
                cfg.adadelta_eps,
            )
        });
        let ddpg = Ddpg::new(&cfg, device)?;
        Ok(Agent {
            cfg,
            belief,
            belief_opt,
            ddpg,
        })
    }

    /// One ELBO update (Eq. 19) on `batch`; `None` with the belief off.
    pub fn belief_update(&mut self, batch: &SequenceBatch) -> Option<ElboTerms> {
        Some(self.split_mut().1?.update(batch))
    }

    /// DDPG and the belief model's learning half (none with the belief off), borrowed apart
    /// so that they can learn on two threads: neither reads what the other writes.
    pub fn split_mut(&mut self) -> (&mut Ddpg, Option<BeliefTrainer<'_>>) {
        let trainer = match (self.belief.as_mut(), self.belief_opt.as_mut()) {
            (Some(model), Some(opt)) => Some(BeliefTrainer {
                model,
                opt,
                grad_clip: self.cfg.belief_grad_clip,
            }),
            _ => None,
        };
        (&mut self.ddpg, trainer)
    }

    /// Writes every network and optimizer into the existing directory `dir`, each file
    /// atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let json = serde_json::to_vec_pretty(&self.cfg)?;
        write_atomic(&dir.join(CONFIG), |p| Ok(fs::write(p, &json)?))?;
        if let Some(b) = &self.belief {
            write_atomic(&dir.join(BELIEF), |p| Ok(b.vs.save(p)?))?;
        }
        let d = &self.ddpg;
        for (net, name) in NET_FILES {
            write_atomic(&dir.join(name), |p| Ok(d.var_store(net).save(p)?))?;
        }
        let mut opt = d.optimizer_state();
        if let Some(o) = &self.belief_opt {
            opt.extend(
                o.state()
                    .into_iter()
                    .map(|(k, v)| (format!("belief_opt.{k}"), v)),
            );
        }
        write_atomic(&dir.join(OPTIMIZERS), |p| {
            Ok(Tensor::write_safetensors(&opt, p)?)
        })?;
        Ok(())
    }

    /// Reads an agent written by [`Agent::save`].
    pub fn load(dir: &Path, device: Device) -> Result<Agent> {
        let cfg_path = dir.join(CONFIG);
        let cfg: AgentConfig = serde_json::from_slice(
            &fs::read(&cfg_path).with_context(|| format!("read {}", cfg_path.display()))?,
        )
        .with_context(|| format!("parse {}", cfg_path.display()))?;
        let mut agent = Agent::new(cfg, device)?;
        let load = |vs: &mut tch::nn::VarStore, name: &str| -> Result<()> {
            let p = dir.join(name);
            vs.load(&p).with_context(|| format!("load {}", p.display()))
        };
        if let Some(b) = agent.belief.as_mut() {
            load(&mut b.vs, BELIEF)?;
        }
        for (net, name) in NET_FILES {
            agent.ddpg.load_var_store(net, &dir.join(name))?;
        }
        let opt_path = dir.join(OPTIMIZERS);
        let named: HashMap<String, Tensor> = Tensor::read_safetensors(&opt_path)
            .with_context(|| format!("load {}", opt_path.display()))?
            .into_iter()
            .collect();
        agent.ddpg.load_optimizer_state(&named)?;
        if let Some(o) = agent.belief_opt.as_mut() {
            let sub: HashMap<String, Tensor> = named
                .iter()
                .filter_map(|(k, v)| {
                    k.strip_prefix("belief_opt.")
                        .map(|s| (s.to_owned(), v.shallow_clone()))
                })
                .collect();
            if sub.is_empty() {
                bail!("{} has no belief optimizer state", opt_path.display());
            }
            o.load_state(&sub)?;
        }
        Ok(agent)
    }
}

#[cfg(test)]
impl Agent {
    /// A `tuned` agent with an 8-unit LSTM, torch seeded with `seed` first: the small agent
    /// of the tests that need a whole one.
    pub(crate) fn small_tuned(seed: i64) -> Agent {
        tch::manual_seed(seed);
        let cfg = AgentConfig {
            lstm_hidden: 8,
            ..AgentConfig::tuned()
        };
        Agent::new(cfg, Device::Cpu).unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::{BeliefFilter, Percept};
    use crate::config::BeliefInputs;
    use crate::replay::Transitions;
    use tch::Kind;

    fn percepts(step: usize) -> Vec<Percept> {
        (0..3)
            .map(|i| Percept {
                obs: std::array::from_fn(|k| ((i * 9 + k + step) as f32 * 0.37).sin()),
                tracked: (i + step).is_multiple_of(2),
                reward: -0.1 * (i + step) as f32,
                first: step == 0,
            })
            .collect()
    }

    fn roll_out(agent: &Agent) -> Vec<f32> {
        let mut filter = BeliefFilter::new(&agent.cfg, agent.belief.as_ref(), 3);
        let mut actions = Vec::new();
        for step in 0..5 {
            let s = filter
                .observe(agent.belief.as_ref(), &[0, 1, 2], &percepts(step), None)
                .unwrap();
            let a = agent.ddpg.act(&s);
            for slot in 0..3 {
                let v = Vec::<f32>::try_from(a.get(slot as i64)).unwrap();
                filter.set_action(slot, [v[0], v[1]]);
                actions.extend(v);
            }
        }
        actions
    }

    #[test]
    fn checkpoint_save_then_load_gives_identical_actions_and_updates() {
        tch::manual_seed(5);
        let mut cfg = AgentConfig::paper();
        cfg.lstm_hidden = 32;
        cfg.belief_inputs = BeliefInputs::Oar;
        let mut agent = Agent::new(cfg, Device::Cpu).unwrap();
        // One update so the optimizer state is not all zeros.
        let batch = || Transitions {
            state: Tensor::ones([4, 9], (Kind::Float, Device::Cpu)) * 0.3,
            action: Tensor::zeros([4, 2], (Kind::Float, Device::Cpu)),
            reward: Tensor::ones([4, 1], (Kind::Float, Device::Cpu)),
            next_state: Tensor::ones([4, 9], (Kind::Float, Device::Cpu)) * 0.3,
            terminated: Tensor::zeros([4, 1], (Kind::Float, Device::Cpu)),
        };
        agent.ddpg.update(&batch());
        let dir = std::env::temp_dir().join(format!("explorer-agent-save-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        agent.save(&dir).unwrap();
        let mut loaded = Agent::load(&dir, Device::Cpu).unwrap();
        assert_eq!(
            roll_out(&agent),
            roll_out(&loaded),
            "actions differ after load"
        );
        // The optimizer state came back too: the next update is the same on both.
        agent.ddpg.update(&batch());
        loaded.ddpg.update(&batch());
        assert_eq!(
            roll_out(&agent),
            roll_out(&loaded),
            "updates differ after load"
        );
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn loading_a_truncated_checkpoint_is_an_error() {
        let agent = Agent::small_tuned(6);
        let dir = std::env::temp_dir().join(format!("explorer-agent-torn-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        agent.save(&dir).unwrap();
        let actor = dir.join(ACTOR);
        let bytes = fs::read(&actor).unwrap();
        fs::write(&actor, &bytes[..bytes.len() / 2]).unwrap();
        let err = Agent::load(&dir, Device::Cpu).unwrap_err();
        assert!(format!("{err:#}").contains("actor.safetensors"), "{err:#}");
        fs::remove_dir_all(&dir).unwrap();
    }
}
