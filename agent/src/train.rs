//! `explorer-agent train`: collect experience from many parallel server episodes (one
//! StepBatch per cycle, the DDPG updates overlapping the server's step, the ELBO updates on a
//! thread of their own), learn the belief model and DDPG, and write metrics and resumable
//! checkpoints.

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tch::{Device, Tensor};

use crate::agent::Agent;
use crate::belief::{BeliefFilter, BeliefModel, Percept, SequenceMemory, SequenceRecorder};
use crate::checkpoint::{
    checkpoint_name, commit_checkpoint, resolve_checkpoint, write_atomic, write_text_atomic,
};
use crate::config::{lr_scale, AgentConfig, ACTION_DIM};
use crate::ddpg::Ddpg;
use crate::env::{connect, train_seed, BatchEnv, EpisodeSpec, Sensed};
use crate::metrics::{read_jsonl, truncate_jsonl, EpisodeRecord, EpisodeTracker, JsonlWriter};
use crate::noise::{perturb, NoiseSchedule};
use crate::replay::{ReplayBuffer, Transitions};
use crate::selection::{Selector, Validation};
use explorer_model::{Outcome, SACRIFICE_REWARD};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Validated settings of a training run.
#[derive(Debug, Clone)]
pub struct TrainSettings {
    /// Server address.
    pub server: String,
    /// Level and rule set of the episodes.
    pub spec: EpisodeSpec,
    /// The hyper-parameters (ignored on resume: the checkpoint's win).
    pub cfg: AgentConfig,
    /// Where metrics and checkpoints go.
    pub run_dir: PathBuf,
    /// Seed of torch and of the episode seeds.
    pub seed: u64,
    /// Stop after this much training wall-clock time.
    pub max_time: Option<Duration>,
    /// Stop after this many finished episodes.
    pub max_episodes: Option<u64>,
    /// Stop after this many transitions (decisions of `action_repeat` env steps).
    pub max_steps: Option<u64>,
    /// Time between checkpoints.
    pub checkpoint_every: Duration,
    /// Time between progress lines.
    pub progress_every: Duration,
    /// Continue from the run directory's latest checkpoint.
    pub resume: bool,
    /// Whether to print progress lines on stderr.
    pub verbose: bool,
    /// Checkpoint selection on validation seeds; none = the last checkpoint is the result.
    pub validation: Option<Validation>,
}

/// Counters saved with each checkpoint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Transitions collected.
    pub env_steps: u64,
    /// Episodes started (the next episode's seed index).
    pub episodes_started: u64,
    /// Episodes finished (lines of episodes.jsonl).
    pub episodes_finished: u64,
    /// DDPG updates.
    pub updates: u64,
    /// ELBO updates.
    pub belief_updates: u64,
    /// Training wall-clock time, s.
    pub train_seconds: f64,
    /// Fractional DDPG updates owed.
    pub update_debt: f64,
    /// Fractional ELBO updates owed.
    pub belief_debt: f64,
    /// Lines of progress.jsonl.
    pub progress_lines: u64,
    /// Whether the belief model has been frozen (`belief_freeze_steps`).
    #[serde(default)]
    pub belief_frozen: bool,
}

/// One line of progress.jsonl.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProgressRecord {
    /// Counters.
    #[serde(flatten)]
    pub progress: Progress,
    /// Env steps per second over the run so far.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub env_steps_per_s: f64,
    /// DDPG updates per second over the run so far.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub updates_per_s: f64,
    /// ELBO updates per second over the run so far.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub belief_updates_per_s: f64,
    /// Win rate over the last 100 finished episodes, %.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub recent_wr: f64,
    /// Mean MAR over the last 100 finished episodes.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub recent_mar: f64,
    /// Exploration σ now.
    pub sigma: f64,
    /// Mean critic loss since the previous line.
    pub critic_loss: Option<f64>,
    /// Mean actor loss since the previous line.
    pub actor_loss: Option<f64>,
    /// Mean ELBO per step since the previous line.
    pub elbo: Option<f64>,
    /// Mean KL per step since the previous line.
    pub kl: Option<f64>,
}

/// What a finished run reports.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainSummary {
    /// Final counters.
    pub progress: Progress,
    /// Env steps per second (training wall-clock).
    #[serde(with = "crate::metrics::nan_as_null")]
    pub env_steps_per_s: f64,
    /// DDPG updates per second.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub updates_per_s: f64,
    /// ELBO updates per second.
    #[serde(with = "crate::metrics::nan_as_null")]
    pub belief_updates_per_s: f64,
    /// The final checkpoint.
    pub checkpoint: PathBuf,
    /// Why it stopped.
    pub stopped_by: String,
}

/// The run's description, written once at the start (run.json).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunInfo {
    /// The level's name, "D0".."D3".
    pub level: String,
    /// The rule set's name.
    pub rule_set: String,
    /// The seed.
    pub seed: u64,
    /// The hyper-parameters.
    pub config: AgentConfig,
    /// Torch threads.
    pub torch_threads: i32,
    /// What machine (CPU model and logical cores).
    pub machine: String,
    /// Step limit of the episodes (the level's unless overridden).
    pub step_limit: u32,
}

/// A short description of this machine: the CPU model and logical cores.
pub fn machine_description() -> String {
    let model = fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{model}, {cores} logical cores")
}

/// Everything the loop mutates.
struct Learner {
    agent: Agent,
    replay: ReplayBuffer,
    memory: Option<SequenceMemory>,
    noise: NoiseSchedule,
    progress: Progress,
    /// Each part's own generator, so that no two threads draw from one stream and a run is
    /// reproducible from its seed (torch's generator is left to the ELBO updates alone).
    rngs: LearnerRngs,
    /// The learner's second thread, kept for the whole run (a thread made per cycle cost more
    /// than it saved: MKL and the allocator set up each one anew). The ELBO updates run on it
    /// before the freeze.
    pool: rayon::ThreadPool,
}

/// The learner's second thread, with the caller's torch intra-op thread count.
fn learner_thread() -> Result<rayon::ThreadPool> {
    let torch_threads = tch::get_num_threads();
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .thread_name(|_| "learner".into())
        .start_handler(move |_| tch::set_num_threads(torch_threads))
        .build()
        .context("start the learner's second thread")
}

/// The acting thread's copy of the belief model: the learner's as it was at the start of the
/// cycle (docs/agent.md Sec. 3, "The ELBO on a thread of its own").
struct ActingBelief {
    model: Option<BeliefModel>,
    /// The learner's ELBO updates when the copy was made (`None` before the first copy).
    copied_at: Option<u64>,
}

impl ActingBelief {
    fn new(learner: &Learner) -> Result<ActingBelief> {
        let agent = &learner.agent;
        let mut a = ActingBelief {
            model: agent
                .belief
                .as_ref()
                .map(|_| BeliefModel::new(&agent.cfg, Device::Cpu)),
            copied_at: None,
        };
        a.refresh(learner)?;
        Ok(a)
    }

    fn model(&self) -> Option<&BeliefModel> {
        self.model.as_ref()
    }

    /// Copies the learner's belief model where it is new or an ELBO update changed it since.
    fn refresh(&mut self, learner: &Learner) -> Result<()> {
        let updates = learner.progress.belief_updates;
        if self.copied_at == Some(updates) {
            return Ok(());
        }
        if let (Some(copy), Some(model)) = (self.model.as_mut(), learner.agent.belief.as_ref()) {
            copy.vs
                .copy(&model.vs)
                .context("copy the belief model for acting")?;
        }
        self.copied_at = Some(updates);
        Ok(())
    }
}

/// The generators of a cycle's three parts.
#[derive(Debug)]
struct LearnerRngs {
    /// Acting's: warm-up actions and exploration noise.
    act: Pcg64Mcg,
    /// DDPG's: which transitions a batch replays.
    ddpg: Pcg64Mcg,
    /// The ELBO thread's: which windows a batch replays.
    belief: Pcg64Mcg,
}

impl LearnerRngs {
    fn new(seed: u64) -> LearnerRngs {
        let rng = |k: u64| Pcg64Mcg::seed_from_u64(seed ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        LearnerRngs {
            act: rng(1),
            ddpg: rng(2),
            belief: rng(3),
        }
    }
}

const MODEL_STATE: &str = "memory.safetensors";
const PROGRESS: &str = "progress.json";

impl Learner {
    /// A fresh learner for `agent`, its generators seeded from `seed`.
    fn new(agent: Agent, seed: u64) -> Result<Learner> {
        let cfg = &agent.cfg;
        let replay = ReplayBuffer::new(
            cfg.replay_capacity,
            cfg.ddpg_state_dim() as usize,
            ACTION_DIM as usize,
        );
        let memory = cfg.belief.then(|| {
            SequenceMemory::new(
                cfg.sequence_capacity,
                cfg.bptt_window,
                cfg.latent_dim,
                cfg.lstm_layers,
                cfg.lstm_hidden,
                Device::Cpu,
            )
        });
        let noise = NoiseSchedule {
            start: cfg.noise_start,
            end: cfg.noise_end,
            decay_steps: cfg.noise_decay_steps,
        };
        Ok(Learner {
            agent,
            replay,
            memory,
            noise,
            progress: Progress::default(),
            rngs: LearnerRngs::new(seed),
            pool: learner_thread()?,
        })
    }

    fn save(&self, run_dir: &Path) -> Result<PathBuf> {
        commit_checkpoint(run_dir, &checkpoint_name(self.progress.env_steps), |dir| {
            self.agent.save(dir)?;
            let mut named = self.replay.state();
            if let Some(m) = &self.memory {
                named.extend(m.state());
            }
            write_atomic(&dir.join(MODEL_STATE), |p| {
                Ok(Tensor::write_safetensors(&named, p)?)
            })?;
            write_text_atomic(
                &dir.join(PROGRESS),
                &serde_json::to_string_pretty(&self.progress)?,
            )
        })
    }

    /// The learner of checkpoint `dir`. Torch and the learner's generators are seeded from
    /// `seed` and the checkpoint's env steps, so that a resumed run continues its streams
    /// somewhere new rather than replaying the first run's noise.
    fn load(dir: &Path, seed: u64) -> Result<Learner> {
        let agent = Agent::load(dir, Device::Cpu)?;
        let p = dir.join(PROGRESS);
        let progress: Progress = serde_json::from_str(
            &fs::read_to_string(&p).with_context(|| format!("read {}", p.display()))?,
        )?;
        let seed = seed ^ progress.env_steps.wrapping_mul(0x9E37_79B9);
        tch::manual_seed(seed as i64);
        let mut l = Learner::new(agent, seed)?;
        l.progress = progress;
        l.schedule_learning_rates();
        if l.progress.belief_frozen {
            l.memory = None;
        }
        let p = dir.join(MODEL_STATE);
        let named: HashMap<String, Tensor> = Tensor::read_safetensors(&p)
            .with_context(|| format!("load {}", p.display()))?
            .into_iter()
            .collect();
        l.replay.load_state(&named)?;
        if let Some(m) = l.memory.as_mut() {
            m.load_state(&named)?;
        }
        Ok(l)
    }

    /// DDPG's learning rates for the transitions counted so far (the config's half-life).
    fn schedule_learning_rates(&mut self) {
        let k = lr_scale(self.progress.env_steps, self.agent.cfg.lr_half_life_steps);
        self.agent.ddpg.scale_learning_rates(k);
    }

    /// Counts `n` more transitions. When that reaches `belief_freeze_steps`, the belief model
    /// stops learning (its sequence memory is dropped) and the replay memory is emptied: what
    /// it held was encoded by earlier recognition nets, and what comes next is encoded by the
    /// final one (docs/agent.md Sec. 5).
    fn count_steps(&mut self, n: usize) {
        self.progress.env_steps += n as u64;
        self.schedule_learning_rates();
        let due = self
            .agent
            .cfg
            .belief_freeze_steps
            .is_some_and(|f| self.progress.env_steps >= f as u64);
        if due && !self.progress.belief_frozen && self.agent.belief.is_some() {
            self.progress.belief_frozen = true;
            self.memory = None;
            self.replay.clear();
        }
    }

    /// The actions for `states`: uniform during the warm-up, μ(S) + N(0, σ²) after, clipped.
    /// The randomness is drawn by acting's own generator.
    fn actions(&mut self, states: &Tensor) -> Tensor {
        let n = states.size()[0];
        let count = (n * ACTION_DIM) as usize;
        let rng = &mut self.rngs.act;
        if (self.progress.env_steps as usize) < self.agent.cfg.learning_starts {
            let u: Vec<f32> = (0..count).map(|_| rng.random_range(-1.0..1.0)).collect();
            return Tensor::from_slice(&u).view([n, ACTION_DIM]);
        }
        let sigma = self.noise.sigma(self.progress.env_steps);
        perturb(&self.agent.ddpg.act(states), sigma, rng)
    }

    /// Pays the updates owed for `new_steps` more transitions, then runs `meanwhile` (the
    /// rest of the cycle: the server's step and the filter's, which read neither DDPG nor the
    /// learner's belief model). The ELBO updates run on the learner's second thread meanwhile,
    /// and the DDPG updates on this one first. Where DDPG imagines transitions with the belief
    /// model (`imagined_fraction` > 0), its updates wait for the ELBO's.
    fn learn_while<T>(
        &mut self,
        new_steps: usize,
        losses: &mut LossMeans,
        meanwhile: impl FnOnce() -> T,
    ) -> T {
        let cfg = &self.agent.cfg;
        let (batch_size, belief_batch) = (cfg.batch_size, cfg.belief_batch);
        let imagined = (batch_size as f64 * cfg.imagined_fraction).round() as i64;
        let mut ddpg_n = 0;
        if self.replay.len() >= cfg.learning_starts.max(batch_size) {
            self.progress.update_debt += new_steps as f64 * cfg.updates_per_step;
            ddpg_n = self.progress.update_debt.floor() as u64;
            self.progress.update_debt -= ddpg_n as f64;
        }
        let mut belief_n = 0;
        if let Some(m) = &self.memory {
            if m.len() * m.window() >= cfg.belief_learning_starts {
                self.progress.belief_debt += new_steps as f64 / cfg.belief_update_every as f64;
                belief_n = self.progress.belief_debt.floor() as u64;
                self.progress.belief_debt -= belief_n as f64;
            }
        }
        let sigma = self.noise.sigma(self.progress.env_steps);
        let Learner {
            agent,
            replay,
            memory,
            rngs,
            progress,
            pool,
            ..
        } = self;
        let (ddpg, mut trainer) = agent.split_mut();
        let imagine = imagined > 0 && trainer.is_some();
        let (mut ddpg_losses, mut elbo_terms) = (Vec::new(), Vec::new());
        let out = pool.in_place_scope(|scope| {
            // The job gets `&mut`s: a tensor is `Send` but not `Sync`.
            if let (Some(t), Some(m)) = (trainer.as_mut(), memory.as_mut()) {
                if belief_n > 0 {
                    let (rng, terms) = (&mut rngs.belief, &mut elbo_terms);
                    scope.spawn(move |_| {
                        for _ in 0..belief_n {
                            let e = t.update(&m.sample(belief_batch, rng));
                            terms.push((e.elbo.double_value(&[]), e.kl));
                        }
                    });
                }
            }
            if !imagine {
                let mut rows = Vec::new();
                for _ in 0..ddpg_n {
                    replay.sample_rows(batch_size, &mut rngs.ddpg, &mut rows);
                    ddpg_losses.push(ddpg.update_rows(&rows));
                }
            }
            meanwhile()
        });
        if let Some(model) = trainer.as_ref().map(|t| t.model()).filter(|_| imagine) {
            for _ in 0..ddpg_n {
                let b = imagined_batch(
                    ddpg,
                    model,
                    replay,
                    &mut rngs.ddpg,
                    batch_size,
                    imagined,
                    sigma,
                );
                ddpg_losses.push(ddpg.update(&b));
            }
        }
        for l in &ddpg_losses {
            losses.critic.push(l.critic);
            losses.actor.push(l.actor);
        }
        for &(elbo, kl) in &elbo_terms {
            losses.elbo.push(elbo);
            losses.kl.push(kl);
        }
        progress.updates += ddpg_n;
        progress.belief_updates += belief_n;
        out
    }
}

/// A replay batch with its first `k` (> 0) rows replaced by one-step rollouts of the learned
/// generative `model` from the replayed latent states; `rng` draws the rows and the noise of
/// their actions.
fn imagined_batch(
    ddpg: &Ddpg,
    model: &BeliefModel,
    replay: &ReplayBuffer,
    rng: &mut Pcg64Mcg,
    batch_size: usize,
    k: i64,
    sigma: f64,
) -> Transitions {
    let b = replay.sample(batch_size, rng);
    tch::no_grad(|| {
        let s = b.state.narrow(0, 0, k);
        let a = perturb(&ddpg.act(&s), sigma, rng);
        let s2 = model.transition(&s, &a).mean;
        let r = model.reward(&s2).mean;
        let real = |t: &Tensor| t.narrow(0, k, batch_size as i64 - k);
        Transitions {
            state: Tensor::cat(&[&s, &real(&b.state)], 0),
            action: Tensor::cat(&[&a, &real(&b.action)], 0),
            reward: Tensor::cat(&[&r, &real(&b.reward)], 0),
            next_state: Tensor::cat(&[&s2, &real(&b.next_state)], 0),
            terminated: Tensor::cat(&[&r.zeros_like(), &real(&b.terminated)], 0),
        }
    })
}

#[derive(Debug, Default)]
struct LossMeans {
    critic: Vec<f64>,
    actor: Vec<f64>,
    elbo: Vec<f64>,
    kl: Vec<f64>,
}

impl LossMeans {
    fn take(v: &mut Vec<f64>) -> Option<f64> {
        let m = (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        v.clear();
        m
    }
}

fn percepts(s: &[Sensed]) -> Vec<Percept> {
    s.iter().map(|x| x.percept).collect()
}

fn actions_of(t: &Tensor) -> Result<Vec<[f64; 2]>> {
    let v = Vec::<f32>::try_from(t.contiguous().view([-1]))?;
    Ok(v.chunks(2)
        .map(|c| [f64::from(c[0]), f64::from(c[1])])
        .collect())
}

/// Runs training to its budget (or Ctrl-C) and returns the summary. `stop` may be set from
/// outside (the CLI's Ctrl-C handler) to end cleanly with a checkpoint.
pub fn train(s: &TrainSettings, stop: Arc<AtomicBool>) -> Result<TrainSummary> {
    fs::create_dir_all(&s.run_dir).with_context(|| format!("create {}", s.run_dir.display()))?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let mut learner = if s.resume {
        let dir = resolve_checkpoint(&s.run_dir)?;
        let l = Learner::load(&dir, s.seed)?;
        truncate_jsonl(
            &s.run_dir.join("episodes.jsonl"),
            l.progress.episodes_finished as usize,
        )?;
        truncate_jsonl(
            &s.run_dir.join("progress.jsonl"),
            l.progress.progress_lines as usize,
        )?;
        l
    } else {
        tch::manual_seed(s.seed as i64);
        Learner::new(Agent::new(s.cfg.clone(), Device::Cpu)?, s.seed)?
    };
    let cfg = learner.agent.cfg.clone();
    let mut episodes_out = JsonlWriter::append(&s.run_dir.join("episodes.jsonl"))?;
    let mut progress_out = JsonlWriter::append(&s.run_dir.join("progress.jsonl"))?;
    let recent: VecDeque<EpisodeRecord> =
        read_jsonl::<EpisodeRecord>(&s.run_dir.join("episodes.jsonl"))
            .unwrap_or_default()
            .into_iter()
            .rev()
            .take(100)
            .rev()
            .collect();
    let mut recent = recent;

    let n = cfg.parallel_episodes;
    let client = rt.block_on(connect(&s.server))?;
    let first_seeds: Vec<u64> = (0..n as u64)
        .map(|k| train_seed(s.seed, learner.progress.episodes_started + k))
        .collect();
    let (mut env, first) = rt.block_on(BatchEnv::create(
        client.clone(),
        s.spec,
        &first_seeds,
        false,
    ))?;
    env.set_action_repeat(cfg.action_repeat);
    let mut selector = s
        .validation
        .map(|v| Selector::open(&s.run_dir, v))
        .transpose()?;
    let mut last_validation = Instant::now();
    let info = RunInfo {
        level: s.spec.level.to_string(),
        rule_set: s.spec.rule_set.name().into(),
        seed: s.seed,
        config: cfg.clone(),
        torch_threads: tch::get_num_threads(),
        machine: machine_description(),
        step_limit: env.step_limit,
    };
    write_text_atomic(
        &s.run_dir.join("run.json"),
        &serde_json::to_string_pretty(&info)?,
    )?;
    learner.progress.episodes_started += n as u64;
    let mut trackers: Vec<EpisodeTracker> = first
        .iter()
        .zip(&first_seeds)
        .map(|(f, &seed)| EpisodeTracker::new(env.step_limit, seed, f))
        .collect();
    // The filter reads its own copy of the belief model, refreshed between cycles, since the
    // learner's may be in an ELBO update on another thread while the filter runs.
    let mut acting = ActingBelief::new(&learner)?;
    let mut filter = BeliefFilter::new(&cfg, acting.model(), n);
    let mut recorder = SequenceRecorder::new(n, cfg.bptt_window);
    let all: Vec<usize> = (0..n).collect();
    let mut states = {
        let rec = learner.memory.is_some().then_some(&mut recorder);
        filter.observe(acting.model(), &all, &percepts(&first), rec)?
    };

    let base = learner.progress.clone();
    let started = Instant::now();
    let mut last_checkpoint = Instant::now();
    let mut last_progress = Instant::now();
    let mut losses = LossMeans::default();
    let stopped_by;
    loop {
        let elapsed = base.train_seconds + started.elapsed().as_secs_f64();
        if stop.load(Ordering::SeqCst) {
            stopped_by = "interrupted".to_owned();
            break;
        }
        if s.max_time.is_some_and(|t| elapsed >= t.as_secs_f64()) {
            stopped_by = "time budget".to_owned();
            break;
        }
        if s.max_episodes
            .is_some_and(|e| learner.progress.episodes_finished >= e)
        {
            stopped_by = "episode budget".to_owned();
            break;
        }
        if s.max_steps.is_some_and(|e| learner.progress.env_steps >= e) {
            stopped_by = "step budget".to_owned();
            break;
        }

        acting.refresh(&learner)?;
        let actions = learner.actions(&states);
        let sent = actions_of(&actions)?;
        let pending = {
            let _guard = rt.enter();
            env.start_step(&all, &sent)
        };
        // The server steps while DDPG learns from what is already stored; then the filter
        // takes the results while the ELBO's thread may still be learning.
        let recording = learner.memory.is_some();
        let (results, mut next) = learner.learn_while(n, &mut losses, || -> Result<_> {
            let results = rt.block_on(env.finish_step(pending))?;
            for (slot, a) in sent.iter().enumerate() {
                filter.set_action(slot, [a[0] as f32, a[1] as f32]);
            }
            let rec = recording.then_some(&mut recorder);
            let next = filter.observe(acting.model(), &all, &percepts(&results), rec)?;
            Ok((results, next))
        })?;
        let rewards: Vec<f32> = results
            .iter()
            .enumerate()
            .map(|(slot, r)| training_reward(&cfg, r, filter.coverage_gain(slot)))
            .collect();
        let terminated: Vec<f32> = results
            .iter()
            .map(|r| f32::from(u8::from(r.terminated)))
            .collect();
        learner.replay.push(&Transitions {
            state: states.shallow_clone(),
            action: actions,
            reward: Tensor::from_slice(&rewards).view([n as i64, 1]),
            next_state: next.shallow_clone(),
            terminated: Tensor::from_slice(&terminated).view([n as i64, 1]),
        });
        learner.count_steps(n);

        let mut ended = Vec::new();
        for (slot, r) in results.iter().enumerate() {
            trackers[slot].record(r);
            if let Some(outcome) = r.outcome {
                let summary = trackers[slot].finish(outcome);
                let mut rec = EpisodeRecord::new(
                    learner.progress.episodes_finished,
                    trackers[slot].seed,
                    &summary,
                );
                rec.env_steps = Some(learner.progress.env_steps);
                rec.sigma = Some(learner.noise.sigma(learner.progress.env_steps));
                episodes_out.write(&rec)?;
                if recent.len() == 100 {
                    recent.pop_front();
                }
                recent.push_back(rec);
                learner.progress.episodes_finished += 1;
                recorder.flush(slot);
                ended.push(slot);
            }
        }
        if !ended.is_empty() {
            let seeds: Vec<u64> = (0..ended.len() as u64)
                .map(|k| train_seed(s.seed, learner.progress.episodes_started + k))
                .collect();
            learner.progress.episodes_started += ended.len() as u64;
            let fresh = rt.block_on(env.reset(&ended, &seeds))?;
            for ((&slot, f), &seed) in ended.iter().zip(&fresh).zip(&seeds) {
                trackers[slot] = EpisodeTracker::new(env.step_limit, seed, f);
            }
            let rec = learner.memory.is_some().then_some(&mut recorder);
            let rows = filter.observe(acting.model(), &ended, &percepts(&fresh), rec)?;
            let idx = Tensor::from_slice(&ended.iter().map(|&e| e as i64).collect::<Vec<_>>());
            let _ = next.index_copy_(0, &idx, &rows);
        }
        if let Some(m) = learner.memory.as_mut() {
            recorder.drain_into(m);
        }
        states = next;

        if last_progress.elapsed() >= s.progress_every {
            last_progress = Instant::now();
            let rec = progress_record(&learner, &base, started, &recent, &mut losses);
            learner.progress.progress_lines += 1;
            progress_out.write(&rec)?;
            if s.verbose {
                print_progress(s, &rec);
            }
        }
        if let Some(sel) = selector
            .as_mut()
            .filter(|v| last_validation.elapsed() >= v.every())
        {
            let secs = base.train_seconds + started.elapsed().as_secs_f64();
            validate(&rt, &client, s, sel, &learner, secs)?;
            last_validation = Instant::now();
        }
        if last_checkpoint.elapsed() >= s.checkpoint_every {
            last_checkpoint = Instant::now();
            learner.progress.train_seconds = base.train_seconds + started.elapsed().as_secs_f64();
            learner.save(&s.run_dir)?;
        }
    }
    if let Some(sel) = selector.as_mut() {
        let secs = base.train_seconds + started.elapsed().as_secs_f64();
        validate(&rt, &client, s, sel, &learner, secs)?;
        final_round(&rt, &client, s, sel)?;
    }
    learner.progress.train_seconds = base.train_seconds + started.elapsed().as_secs_f64();
    let rec = progress_record(&learner, &base, started, &recent, &mut losses);
    learner.progress.progress_lines += 1;
    progress_out.write(&rec)?;
    if s.verbose {
        print_progress(s, &rec);
    }
    let checkpoint = learner.save(&s.run_dir)?;
    rt.block_on(env.close());
    let summary = TrainSummary {
        progress: learner.progress.clone(),
        env_steps_per_s: rec.env_steps_per_s,
        updates_per_s: rec.updates_per_s,
        belief_updates_per_s: rec.belief_updates_per_s,
        checkpoint,
        stopped_by,
    };
    write_text_atomic(
        &s.run_dir.join("summary.json"),
        &serde_json::to_string_pretty(&summary)?,
    )?;
    Ok(summary)
}

/// The reward a transition carries in replay (docs/agent.md Sec. 4): the env's dense terms
/// weighted by `dense_reward_scale`, the kill's +100 as it is, and the intrinsic reward for
/// the newly swept share `gain`, as the config's `search_reward` values it
/// ([`BeliefFilter::coverage_gain`]). The belief model and the metrics see the env's reward
/// only.
fn training_reward(cfg: &AgentConfig, r: &Sensed, gain: f64) -> f32 {
    let w = cfg.dense_reward_scale;
    let env = if w == 1.0 {
        // Exactly the env's reward (no round trip through R − 100 + 100).
        r.reward
    } else {
        let kill = if r.outcome == Some(Outcome::Destroyed) {
            SACRIFICE_REWARD
        } else {
            0.0
        };
        w * (r.reward - kill) + kill
    };
    (env + cfg.coverage_bonus * gain) as f32
}

/// One validation of the current agent (its time counts as training time).
fn validate(
    rt: &tokio::runtime::Runtime,
    client: &explorer_proto::v1::explorer_client::ExplorerClient<tonic::transport::Channel>,
    s: &TrainSettings,
    sel: &mut Selector,
    learner: &Learner,
    train_seconds: f64,
) -> Result<()> {
    let env_steps = learner.progress.env_steps;
    let (rec, kept) = sel.validate(rt, client, s.spec, &learner.agent, env_steps, train_seconds)?;
    if s.verbose {
        let modes: Vec<String> = rec
            .modes
            .iter()
            .map(|m| format!("σ {}: WR {:.1} % PMC {:.1} %", m.noise, m.wr, m.pmc))
            .collect();
        eprintln!(
            "[{train_seconds:>7.1} s] validation ({} episodes) at {env_steps} steps: {}{}",
            rec.episodes,
            modes.join(", "),
            if kept { "  → best" } else { "" }
        );
    }
    Ok(())
}

/// Checkpoint selection's final round among the finalists (after the training budget).
fn final_round(
    rt: &tokio::runtime::Runtime,
    client: &explorer_proto::v1::explorer_client::ExplorerClient<tonic::transport::Channel>,
    s: &TrainSettings,
    sel: &mut Selector,
) -> Result<()> {
    let started = Instant::now();
    let Some(round) = sel.final_round(rt, client, s.spec)? else {
        return Ok(());
    };
    if s.verbose {
        eprintln!(
            "final round ({} episodes per mode, {:.1} s):",
            round.episodes,
            started.elapsed().as_secs_f64()
        );
        for (i, f) in round.finalists.iter().enumerate() {
            let modes: Vec<String> = f
                .validation
                .modes
                .iter()
                .zip(&f.final_modes)
                .map(|(v, m)| format!("σ {}: WR {:.1} → {:.1} %", m.noise, v.wr, m.wr))
                .collect();
            eprintln!(
                "  at {} steps: {}{}",
                f.validation.env_steps,
                modes.join(", "),
                if i == round.chosen { "  → best" } else { "" }
            );
        }
    }
    Ok(())
}

/// Throughput is measured over this session of the run (a resumed run starts its clock anew).
fn progress_record(
    l: &Learner,
    base: &Progress,
    started: Instant,
    recent: &VecDeque<EpisodeRecord>,
    losses: &mut LossMeans,
) -> ProgressRecord {
    let secs = started.elapsed().as_secs_f64().max(1e-9);
    let p = &l.progress;
    let mut progress = p.clone();
    progress.train_seconds = base.train_seconds + secs;
    let wins = recent.iter().filter(|r| r.won()).count();
    let nr = recent.len().max(1) as f64;
    ProgressRecord {
        env_steps_per_s: (p.env_steps - base.env_steps) as f64 / secs,
        updates_per_s: (p.updates - base.updates) as f64 / secs,
        belief_updates_per_s: (p.belief_updates - base.belief_updates) as f64 / secs,
        recent_wr: if recent.is_empty() {
            f64::NAN
        } else {
            100.0 * wins as f64 / nr
        },
        recent_mar: if recent.is_empty() {
            f64::NAN
        } else {
            recent.iter().map(|r| r.mar).sum::<f64>() / nr
        },
        sigma: l.noise.sigma(p.env_steps),
        critic_loss: LossMeans::take(&mut losses.critic),
        actor_loss: LossMeans::take(&mut losses.actor),
        elbo: LossMeans::take(&mut losses.elbo),
        kl: LossMeans::take(&mut losses.kl),
        progress,
    }
}

fn print_progress(s: &TrainSettings, r: &ProgressRecord) {
    let p = &r.progress;
    let eta = match (s.max_time, s.max_steps) {
        (Some(t), _) => format!("{:.0} s left", (t.as_secs_f64() - p.train_seconds).max(0.0)),
        (None, Some(m)) if r.env_steps_per_s > 0.0 => format!(
            "{:.0} s left",
            (m.saturating_sub(p.env_steps)) as f64 / r.env_steps_per_s
        ),
        _ => "no time budget".into(),
    };
    eprintln!(
        "[{:>7.1} s] episodes {:>6}  WR(last 100) {:>5.1} %  MAR {:>6.3}  steps {:>8} ({:.0}/s)  \
         updates {:>7} ({:.0}/s)  elbo {}  critic {}  σ {:.3}  {eta}",
        p.train_seconds,
        p.episodes_finished,
        r.recent_wr,
        r.recent_mar,
        p.env_steps,
        r.env_steps_per_s,
        p.updates,
        r.updates_per_s,
        r.elbo.map_or("-".into(), |v| format!("{v:.2}")),
        r.critic_loss.map_or("-".into(), |v| format!("{v:.4}")),
        r.sigma,
    );
}

/// Sets `stop` on the first Ctrl-C (SIGINT), so the loop ends with a checkpoint; a second
/// Ctrl-C gets the default behaviour (the process ends at once).
pub fn stop_on_ctrl_c(stop: Arc<AtomicBool>) {
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        else {
            return;
        };
        rt.block_on(async {
            if tokio::signal::ctrl_c().await.is_ok() {
                eprintln!(
                    "explorer-agent: interrupted, writing a checkpoint (Ctrl-C again to abort)"
                );
                stop.store(true, Ordering::SeqCst);
            }
        });
        // tokio keeps its SIGINT handler installed, so a second Ctrl-C exits here.
        rt.block_on(async {
            if tokio::signal::ctrl_c().await.is_ok() {
                std::process::exit(130);
            }
        });
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddpg::Net;
    use tch::Kind;

    fn transitions(cfg: &AgentConfig, n: i64) -> Transitions {
        let f = (Kind::Float, Device::Cpu);
        Transitions {
            state: Tensor::rand([n, cfg.ddpg_state_dim()], f),
            action: Tensor::rand([n, ACTION_DIM], f),
            reward: Tensor::rand([n, 1], f),
            next_state: Tensor::rand([n, cfg.ddpg_state_dim()], f),
            terminated: Tensor::zeros([n, 1], f),
        }
    }

    fn belief_parameters(l: &Learner) -> Vec<Tensor> {
        let b = l.agent.belief.as_ref().unwrap();
        b.vs.trainable_variables()
            .iter()
            .map(Tensor::copy)
            .collect()
    }

    fn small_config() -> AgentConfig {
        AgentConfig {
            time_scales: None,
            lstm_hidden: 8,
            generative_hidden: 16,
            actor_hidden: 16,
            critic_hidden: 16,
            replay_capacity: 256,
            batch_size: 4,
            learning_starts: 0,
            belief_learning_starts: 0,
            ..AgentConfig::tuned()
        }
    }

    /// `count` finished windows of synthetic steps in `l`'s sequence memory.
    fn record_windows(l: &mut Learner, count: usize) {
        let cfg = l.agent.cfg.clone();
        let mut rec = SequenceRecorder::new(1, cfg.bptt_window);
        let f = (Kind::Float, Device::Cpu);
        for t in 0..count * cfg.bptt_window {
            let obs: Vec<f32> = (0..9).map(|k| ((t * 9 + k) as f32 * 0.37).sin()).collect();
            rec.record(
                0,
                t,
                (&obs, (t % 2) as f32, [0.5, -0.5], -0.1),
                || {
                    let z = Tensor::zeros([cfg.lstm_layers, cfg.lstm_hidden], f);
                    (z.shallow_clone(), z.copy())
                },
                || {
                    let z = Tensor::zeros([cfg.latent_dim], f);
                    (z.shallow_clone(), z.copy())
                },
            );
        }
        rec.drain_into(l.memory.as_mut().unwrap());
    }

    fn named(vs: &tch::nn::VarStore) -> Vec<(String, Tensor)> {
        crate::optim::named_parameters(vs)
    }

    #[test]
    fn learning_beside_the_caller_pays_what_is_owed_and_ddpg_matches_a_sequential_run() {
        let cfg = AgentConfig {
            updates_per_step: 0.5,
            belief_update_every: 8,
            ..small_config()
        };
        let mut l = Learner::new(Agent::new(cfg.clone(), Device::Cpu).unwrap(), 5).unwrap();
        l.replay.push(&transitions(&cfg, 64));
        record_windows(&mut l, 4);
        // The reference: a copy of the same agent, updated by one thread in sequence with a
        // generator seeded like the learner's DDPG generator.
        let dir =
            std::env::temp_dir().join(format!("explorer-agent-threads-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        l.agent.save(&dir).unwrap();
        let mut reference = Agent::load(&dir, Device::Cpu).unwrap();
        fs::remove_dir_all(&dir).unwrap();
        let mut rng = LearnerRngs::new(5).ddpg;
        let before = belief_parameters(&l);

        let caller = std::thread::current().id();
        let mut losses = LossMeans::default();
        let ran_on = l.learn_while(32, &mut losses, || std::thread::current().id());
        assert_eq!(ran_on, caller, "`meanwhile` runs on the caller's thread");
        assert_eq!((l.progress.updates, l.progress.belief_updates), (16, 4));
        assert_eq!((losses.critic.len(), losses.elbo.len()), (16, 4));
        assert!(
            before
                .iter()
                .zip(belief_parameters(&l))
                .any(|(a, b)| !a.equal(&b)),
            "the ELBO updates moved the belief model"
        );
        // A cycle with no ELBO update due (6 steps owe 0.75 of one): its 3 DDPG updates alone.
        l.learn_while(6, &mut losses, || ());
        assert_eq!((l.progress.updates, l.progress.belief_updates), (19, 4));

        for _ in 0..19 {
            reference
                .ddpg
                .update(&l.replay.sample(cfg.batch_size, &mut rng));
        }
        for net in [Net::Actor, Net::Critic, Net::CriticTarget] {
            let (vs, reference_vs) = (l.agent.ddpg.var_store(net), reference.ddpg.var_store(net));
            for ((name, a), (_, b)) in named(vs).iter().zip(named(reference_vs)) {
                assert!(a.equal(&b), "{name} differs from the sequential updates");
            }
        }
    }

    #[test]
    fn the_acting_copy_of_the_belief_follows_the_learner_only_between_cycles() {
        let cfg = AgentConfig {
            belief_update_every: 8,
            ..small_config()
        };
        let mut l = Learner::new(Agent::new(cfg, Device::Cpu).unwrap(), 0).unwrap();
        record_windows(&mut l, 4);
        let mut acting = ActingBelief::new(&l).unwrap();
        let same = |acting: &ActingBelief, l: &Learner| {
            let learner = named(&l.agent.belief.as_ref().unwrap().vs);
            let copy = named(&acting.model().unwrap().vs);
            learner.iter().zip(&copy).all(|((_, a), (_, b))| a.equal(b))
        };
        assert!(same(&acting, &l), "a new copy is the learner's model");
        l.learn_while(16, &mut LossMeans::default(), || ());
        assert_eq!(l.progress.belief_updates, 2);
        assert!(
            !same(&acting, &l),
            "an ELBO update leaves the copy as it was"
        );
        acting.refresh(&l).unwrap();
        assert!(same(&acting, &l), "and the next cycle's refresh catches up");
        assert_eq!(acting.copied_at, Some(2));
    }

    #[test]
    fn the_training_reward_scales_dense_terms_keeps_the_kill_and_adds_coverage() {
        let cfg = AgentConfig::preset_at(crate::config::Preset::Tuned, 0.2).unwrap();
        assert_eq!((cfg.dense_reward_scale, cfg.coverage_bonus), (0.2, 20.0));
        let sensed = |reward: f64, outcome: Option<Outcome>| Sensed {
            percept: Percept {
                obs: [0.0; 9],
                tracked: false,
                reward: reward as f32,
                first: false,
            },
            observation: None,
            truth: None,
            reward,
            detected: false,
            outcome,
            terminated: outcome.is_some_and(|o| o != Outcome::Timeout),
            steps: Vec::new(),
        };
        // A plain step: 0.2 · (−0.5) + 20 · 0.01 = 0.1.
        let r = training_reward(&cfg, &sensed(-0.5, None), 0.01);
        assert!((r - 0.1).abs() < 1e-6, "{r}");
        // A kill: 0.2 · (100.7 − 100) + 100 = 100.14.
        let r = training_reward(&cfg, &sensed(100.7, Some(Outcome::Destroyed)), 0.0);
        assert!((r - 100.14).abs() < 1e-4, "{r}");
        // The paper preset trains on the env's reward as it is.
        let p = AgentConfig::paper();
        assert_eq!(
            training_reward(&p, &sensed(-0.5, Some(Outcome::Timeout)), 0.3),
            -0.5
        );
    }

    #[test]
    fn freezing_the_belief_empties_the_replay_and_ends_elbo_updates_for_good() {
        tch::manual_seed(11);
        let cfg = AgentConfig {
            belief_freeze_steps: Some(40),
            ..small_config()
        };
        let mut l = Learner::new(Agent::new(cfg.clone(), Device::Cpu).unwrap(), 0).unwrap();
        l.replay.push(&transitions(&cfg, 16));
        l.count_steps(16);
        assert_eq!((l.replay.len(), l.progress.belief_frozen), (16, false));
        assert!(l.memory.is_some());
        l.replay.push(&transitions(&cfg, 24));
        l.count_steps(24);
        assert!(l.progress.belief_frozen);
        assert!(l.memory.is_none(), "the sequence memory is dropped");
        assert_eq!(
            l.replay.len(),
            0,
            "transitions of earlier encoders are gone"
        );

        // From now on DDPG learns and the belief does not.
        l.replay.push(&transitions(&cfg, 16));
        l.count_steps(16);
        let before = belief_parameters(&l);
        let mut losses = LossMeans::default();
        l.learn_while(64, &mut losses, || ());
        assert!(l.progress.updates > 0);
        assert_eq!(l.progress.belief_updates, 0);
        for (a, b) in before.iter().zip(belief_parameters(&l)) {
            assert!(a.equal(&b));
        }

        // And it stays frozen across a checkpoint.
        let dir =
            std::env::temp_dir().join(format!("explorer-agent-freeze-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let ckpt = l.save(&dir).unwrap();
        let back = Learner::load(&ckpt, 0).unwrap();
        assert!(back.progress.belief_frozen && back.memory.is_none());
        assert_eq!(back.replay.len(), 16);
        fs::remove_dir_all(&dir).unwrap();
    }
}
