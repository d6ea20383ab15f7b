//! `explorer-agent eval`: a trained checkpoint (deterministic actor on the online belief) or
//! a client-side baseline (`random`, `lawnmower`, `oracle`) on the fixed evaluation seeds,
//! with WR, PMC, MAR, BHA, episode length and time.

use anyhow::{bail, Context, Result};
use explorer_model::policy::{Policy, PolicyKind};
use explorer_model::{derive_seed, Aggregate};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::fs;
use std::path::PathBuf;
use std::time::Instant;
use tch::Device;

use crate::agent::Agent;
use crate::belief::{BeliefFilter, Percept};
use crate::checkpoint::{resolve_checkpoint, write_text_atomic};
use crate::config::AgentConfig;
use crate::coverage::SearchReward;
use crate::env::{connect, eval_seed, BatchEnv, EpisodeSpec, Sensed};
use crate::interval::Intervals;
use crate::metrics::{EpisodeRecord, EpisodeTracker, JsonlWriter};
use crate::noise::perturb;
use crate::train::machine_description;
use explorer_proto::v1::explorer_client::ExplorerClient;
use tonic::transport::Channel;

/// What to evaluate.
#[derive(Debug, Clone)]
pub enum EvalPolicy {
    /// A checkpoint directory, or a run directory (its latest checkpoint).
    Checkpoint(PathBuf),
    /// A baseline of docs/model.md Sec. 12.
    Baseline(PolicyKind),
}

/// Validated settings of an evaluation.
#[derive(Debug, Clone)]
pub struct EvalSettings {
    /// Server address.
    pub server: String,
    /// Level and rule set.
    pub spec: EpisodeSpec,
    /// The policy.
    pub policy: EvalPolicy,
    /// Episodes (evaluation seeds 0..episodes).
    pub episodes: u64,
    /// Episodes stepped in parallel.
    pub parallel: usize,
    /// Name of the result files (`<out>/<name>.json`, `<out>/<name>.episodes.jsonl`).
    pub name: String,
    /// Output directory.
    pub out_dir: PathBuf,
    /// Exploration noise σ kept while evaluating a checkpoint; 0 = deterministic.
    pub noise: f64,
}

/// The result of an evaluation (the JSON file).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalSummary {
    /// "random", "lawnmower", "oracle" or the checkpoint path.
    pub policy: String,
    /// The preset of a checkpoint ("paper", "tuned"), the belief switch and inputs.
    pub agent: Option<String>,
    /// "D0".."D3".
    pub level: String,
    /// Rule set.
    pub rule_set: String,
    /// Episodes.
    pub episodes: u64,
    /// Win rate, %.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub wr: f64,
    /// Percentage of mission completion, %.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub pmc: f64,
    /// Mean episode MAR (Eq. 24).
    #[serde(with = "crate::metrics::nan_as_null")]
    pub mar: f64,
    /// Mean episode BHA (q/π).
    #[serde(with = "crate::metrics::nan_as_null")]
    pub bha: f64,
    /// Mean episode length, steps.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub mean_length: f64,
    /// Wall-clock time of the evaluation, s.
    pub seconds: f64,
    /// The seeds: evaluation episode i has seed 2⁶³ + i.
    pub seeds: String,
    /// The machine.
    pub machine: String,
    /// Step limit of the episodes (the level's unless overridden).
    pub step_limit: u32,
    /// The exploration noise σ a checkpoint was evaluated with (0 = deterministic).
    #[serde(default)]
    pub noise: f64,
    /// 95 % intervals of WR, PMC, MAR and BHA (absent in summaries written before them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intervals: Option<Intervals>,
}

/// Who chooses the actions of an evaluation.
pub enum Actor<'a> {
    /// A trained agent on its online belief: μ(S), plus N(0, σ²) per component where
    /// `sigma` > 0 (clipped to [−1, 1]).
    Trained {
        /// The agent.
        agent: &'a Agent,
        /// One belief (and search memory) per slot.
        filter: BeliefFilter,
        /// The exploration noise kept at evaluation; 0 = deterministic.
        sigma: f64,
        /// The noise's own generator, seeded alike for every actor: a noisy evaluation is
        /// repeatable, and one made during training draws nothing from torch's generator,
        /// which the ELBO updates use.
        rng: Pcg64Mcg,
    },
    /// A baseline, one instance per slot, rebuilt for every episode.
    Baseline(Vec<Box<dyn Policy>>, PolicyKind),
}

impl std::fmt::Debug for Actor<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Actor::Trained { sigma, .. } => write!(f, "Actor::Trained {{ sigma: {sigma} }}"),
            Actor::Baseline(p, kind) => write!(f, "Actor::Baseline({} × {kind:?})", p.len()),
        }
    }
}

impl<'a> Actor<'a> {
    /// `agent` on `slots` parallel episodes with noise `sigma`.
    pub fn trained(agent: &'a Agent, slots: usize, sigma: f64) -> Actor<'a> {
        Actor::Trained {
            agent,
            filter: BeliefFilter::new(&agent.cfg, agent.belief.as_ref(), slots),
            sigma,
            rng: Pcg64Mcg::seed_from_u64(0x5EED_E7A1),
        }
    }

    fn reset_slot(&mut self, slot: usize, index: u64) {
        if let Actor::Baseline(p, kind) = self {
            p[slot] = kind.build(derive_seed(0xBA5E_11E5, index));
        }
    }

    /// Takes the percepts of `slots` and returns their actions.
    fn act(&mut self, slots: &[usize], sensed: &[&Sensed]) -> Result<Vec<[f64; 2]>> {
        match self {
            Actor::Trained {
                agent,
                filter,
                sigma,
                rng,
            } => {
                let percepts: Vec<Percept> = sensed.iter().map(|s| s.percept).collect();
                let states = filter.observe(agent.belief.as_ref(), slots, &percepts, None)?;
                let mut a = agent.ddpg.act(&states);
                if *sigma > 0.0 {
                    a = perturb(&a, *sigma, rng);
                }
                let v = Vec::<f32>::try_from(a.contiguous().view([-1]))?;
                let out: Vec<[f64; 2]> = v
                    .chunks(2)
                    .map(|c| [f64::from(c[0]), f64::from(c[1])])
                    .collect();
                for (&slot, a) in slots.iter().zip(&out) {
                    filter.set_action(slot, [a[0] as f32, a[1] as f32]);
                }
                Ok(out)
            }
            Actor::Baseline(p, _) => slots
                .iter()
                .zip(sensed)
                .map(|(&slot, s)| {
                    let truth = p[slot].needs_truth().then_some(s.truth).flatten();
                    if p[slot].needs_truth() && truth.is_none() {
                        bail!("the oracle needs the privileged truth and the server sent none");
                    }
                    let o = s
                        .observation
                        .as_ref()
                        .context("the server sent no structured observation")?;
                    Ok(p[slot].act(o, truth.as_ref()))
                })
                .collect(),
        }
    }
}

/// What [`play`] returns: one record per episode, in seed order, and their aggregate.
#[derive(Debug)]
pub struct Played {
    /// The episodes.
    pub records: Vec<EpisodeRecord>,
    /// WR, PMC, MAR and BHA over them.
    pub aggregate: Aggregate,
    /// The episodes' step limit.
    pub step_limit: u32,
}

/// Plays `episodes` episodes with seeds `seed_of(i)`, i < episodes, `slots` at a time, on
/// new server episodes that are closed at the end.
pub fn play(
    rt: &tokio::runtime::Runtime,
    client: ExplorerClient<Channel>,
    spec: EpisodeSpec,
    actor: &mut Actor<'_>,
    episodes: u64,
    seed_of: fn(u64) -> u64,
) -> Result<Played> {
    let slots = match actor {
        Actor::Trained { filter, .. } => filter.slots(),
        Actor::Baseline(p, _) => p.len(),
    }
    .min(episodes as usize)
    .max(1);
    let first_seeds: Vec<u64> = (0..slots as u64).map(seed_of).collect();
    // Baselines steer on the structured observation; the trained agent needs vectors only.
    let structured = matches!(actor, Actor::Baseline(..));
    let (mut env, first) = rt.block_on(BatchEnv::create(client, spec, &first_seeds, structured))?;
    if let Actor::Trained { agent, .. } = actor {
        env.set_action_repeat(agent.cfg.action_repeat);
    }
    let mut index: Vec<u64> = (0..slots as u64).collect();
    let mut next_index = slots as u64;
    let mut trackers: Vec<EpisodeTracker> = first
        .iter()
        .zip(&first_seeds)
        .map(|(f, &seed)| EpisodeTracker::new(env.step_limit, seed, f))
        .collect();
    for (slot, &i) in index.iter().enumerate() {
        actor.reset_slot(slot, i);
    }
    let mut current: Vec<Sensed> = first;
    let mut active: Vec<usize> = (0..slots).collect();
    let mut records: Vec<EpisodeRecord> = Vec::with_capacity(episodes as usize);
    let mut aggregate = Aggregate::default();
    while !active.is_empty() {
        let sensed: Vec<&Sensed> = active.iter().map(|&a| &current[a]).collect();
        let actions = actor.act(&active, &sensed)?;
        let pending = {
            let _g = rt.enter();
            env.start_step(&active, &actions)
        };
        let results = rt.block_on(env.finish_step(pending))?;
        let mut ended = Vec::new();
        for (&slot, r) in active.iter().zip(results) {
            trackers[slot].record(&r);
            if let Some(outcome) = r.outcome {
                let summary = trackers[slot].finish(outcome);
                aggregate.add(&summary);
                records.push(EpisodeRecord::new(
                    index[slot],
                    trackers[slot].seed,
                    &summary,
                ));
                ended.push(slot);
            }
            current[slot] = r;
        }
        let mut restart = Vec::new();
        for &slot in &ended {
            if next_index < episodes {
                index[slot] = next_index;
                next_index += 1;
                restart.push(slot);
            }
        }
        if !restart.is_empty() {
            let seeds: Vec<u64> = restart.iter().map(|&slot| seed_of(index[slot])).collect();
            let fresh = rt.block_on(env.reset(&restart, &seeds))?;
            for ((&slot, f), &seed) in restart.iter().zip(fresh).zip(&seeds) {
                trackers[slot] = EpisodeTracker::new(env.step_limit, seed, &f);
                actor.reset_slot(slot, index[slot]);
                current[slot] = f;
            }
        }
        active.retain(|slot| !ended.contains(slot) || restart.contains(slot));
    }
    let step_limit = env.step_limit;
    rt.block_on(env.close());
    records.sort_by_key(|r| r.episode);
    Ok(Played {
        records,
        aggregate,
        step_limit,
    })
}

/// "tuned preset, belief on (oar), coverage map": what a checkpoint's config is, for reports.
pub fn agent_description(c: &AgentConfig) -> String {
    let mut d = format!(
        "{} preset, belief {}",
        c.preset,
        if c.belief { "on" } else { "off" }
    );
    if c.belief {
        d += &format!(" ({})", c.belief_inputs);
    }
    if c.coverage_cells > 0 {
        d += ", coverage map";
        if c.search_reward != SearchReward::Swept {
            d += &format!(" ({} search reward)", c.search_reward);
        }
    }
    if c.action_repeat > 1 {
        d += &format!(", each action held {} steps", c.action_repeat);
    }
    if let Some(h) = c.lr_half_life_steps {
        d += &format!(", learning rates halved every {h} transitions");
    }
    d
}

/// Runs the evaluation and writes `<name>.json` and `<name>.episodes.jsonl`.
pub fn evaluate(s: &EvalSettings) -> Result<EvalSummary> {
    fs::create_dir_all(&s.out_dir).with_context(|| format!("create {}", s.out_dir.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let slots = s.parallel.min(s.episodes as usize).max(1);
    let checkpoint = match &s.policy {
        EvalPolicy::Checkpoint(path) => Some(resolve_checkpoint(path)?),
        EvalPolicy::Baseline(_) => None,
    };
    let agent = checkpoint
        .as_ref()
        .map(|dir| Agent::load(dir, Device::Cpu))
        .transpose()?;
    let (mut actor, policy_name, agent_desc) = match (&agent, &checkpoint, &s.policy) {
        (Some(agent), Some(dir), _) => (
            Actor::trained(agent, slots, s.noise),
            dir.display().to_string(),
            Some(agent_description(&agent.cfg)),
        ),
        (_, _, EvalPolicy::Baseline(kind)) => (
            Actor::Baseline((0..slots).map(|_| kind.build(0)).collect(), *kind),
            kind.name().to_owned(),
            None,
        ),
        (_, _, EvalPolicy::Checkpoint(p)) => bail!("no agent was loaded from {}", p.display()),
    };
    let started = Instant::now();
    let client = rt.block_on(connect(&s.server))?;
    let Played {
        records,
        aggregate,
        step_limit: env_step_limit,
    } = play(&rt, client, s.spec, &mut actor, s.episodes, eval_seed)?;
    let episodes_path = s.out_dir.join(format!("{}.episodes.jsonl", s.name));
    let tmp = s.out_dir.join(format!(".tmp-{}.episodes.jsonl", s.name));
    let _ = fs::remove_file(&tmp);
    {
        let mut w = JsonlWriter::append(&tmp)?;
        for r in &records {
            w.write(r)?;
        }
    }
    fs::rename(&tmp, &episodes_path)?;
    let summary = EvalSummary {
        policy: policy_name,
        agent: agent_desc,
        level: s.spec.level.to_string(),
        rule_set: s.spec.rule_set.name().into(),
        episodes: aggregate.episodes,
        wr: aggregate.win_rate(),
        pmc: aggregate.mission_completion(),
        mar: aggregate.mean_mar(),
        bha: aggregate.mean_bha(),
        mean_length: aggregate.mean_length(),
        seconds: started.elapsed().as_secs_f64(),
        seeds: format!("2^63 + i, i = 0..{}", s.episodes),
        machine: machine_description(),
        step_limit: env_step_limit,
        noise: if agent.is_some() { s.noise } else { 0.0 },
        intervals: Some(Intervals::of(&records)),
    };
    write_text_atomic(
        &s.out_dir.join(format!("{}.json", s.name)),
        &serde_json::to_string_pretty(&summary)?,
    )?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;

    /// A noisy evaluation's actions repeat, whatever state torch's generator is in (tests
    /// beside this one may draw from it too, so that is all a test can ask of it).
    #[test]
    fn noisy_acting_repeats_whatever_torchs_generator_holds() {
        let agent = Agent::small_tuned(11);
        let sensed = |step: usize| Sensed {
            percept: Percept {
                obs: std::array::from_fn(|k| ((k + step) as f32 * 0.3).sin()),
                tracked: false,
                reward: 0.0,
                first: step == 0,
            },
            observation: None,
            truth: None,
            reward: 0.0,
            detected: false,
            outcome: None,
            terminated: false,
            steps: Vec::new(),
        };
        let roll = |sigma: f64| {
            let mut actor = Actor::trained(&agent, 2, sigma);
            let mut out = Vec::new();
            for step in 0..4 {
                let s = sensed(step);
                out.extend(actor.act(&[0, 1], &[&s, &s]).unwrap());
            }
            out
        };
        tch::manual_seed(12);
        let noisy = roll(0.3);
        tch::manual_seed(13);
        assert_eq!(noisy, roll(0.3), "torch's seed does not reach the noise");
        assert_ne!(noisy, roll(0.0), "the noise is there");
    }

    #[test]
    fn the_description_names_the_belief_the_map_and_a_hold() {
        let d0 = AgentConfig::preset_at(Preset::Tuned, 1.0).unwrap();
        assert_eq!(
            agent_description(&d0),
            "tuned preset, belief on (oar), coverage map (conditional search reward), \
             learning rates halved every 1000000 transitions"
        );
        let d3 = AgentConfig::preset_at(Preset::Tuned, 0.1).unwrap();
        assert_eq!(
            agent_description(&d3),
            "tuned preset, belief on (oar), coverage map (conditional search reward), each \
             action held 10 steps, learning rates halved every 1000000 transitions"
        );
        let swept = AgentConfig {
            search_reward: SearchReward::Swept,
            lr_half_life_steps: None,
            ..d0
        };
        assert_eq!(
            agent_description(&swept),
            "tuned preset, belief on (oar), coverage map"
        );
        let off = AgentConfig {
            belief: false,
            ..AgentConfig::paper()
        };
        assert_eq!(agent_description(&off), "paper preset, belief off");
    }
}
