//! The agent's side of the wire: many explorer-server episodes stepped together with one
//! StepBatch per cycle, and the conversion of what comes back into what the agent may see
//! ([`Percept`]) and what only the metrics may see (the privileged truth).

use anyhow::{ensure, Context, Result};
use explorer_model::{Level, Observation, Outcome, RuleSet, Truth};
use explorer_proto::convert::{decode_observation, from_wire, observation_vector};
use explorer_proto::v1 as pb;
use pb::explorer_client::ExplorerClient;
use std::time::Duration;
use tonic::transport::{Channel, Endpoint};

use crate::belief::Percept;

/// The default server address (explorer-server's default listen address).
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:50051";

/// Connects to the server at `addr` ("http://host:port" or "host:port").
pub async fn connect(addr: &str) -> Result<ExplorerClient<Channel>> {
    let uri = if addr.contains("://") {
        addr.to_owned()
    } else {
        format!("http://{addr}")
    };
    let channel = Endpoint::from_shared(uri.clone())
        .with_context(|| format!("`{addr}` is not a server address"))?
        .tcp_nodelay(true)
        .connect_timeout(Duration::from_secs(10))
        .connect()
        .await
        .with_context(|| format!("connect to {uri}"))?;
    Ok(ExplorerClient::new(channel)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20))
}

/// Which episodes to create.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeSpec {
    /// The level (D0..D3).
    pub level: Level,
    /// The rule set.
    pub rule_set: RuleSet,
    /// A step limit other than the level's (short episodes for tests and smoke runs).
    pub step_limit: Option<u32>,
}

/// One step (or reset) of one episode, split into the agent's view and the metrics' view.
#[derive(Debug, Clone)]
pub struct Sensed {
    /// What the learning agent sees.
    pub percept: Percept,
    /// The structured observation, for the client-side baselines (`None` when the env asks
    /// the server for vectors only).
    pub observation: Option<Observation>,
    /// The privileged truth (training episodes and evaluation episodes are created with it
    /// for BHA and the oracle; the learning agent never reads it).
    pub truth: Option<Truth>,
    /// The reward of the step (0 after a reset).
    pub reward: f64,
    /// The radar detected the target on this step.
    pub detected: bool,
    /// Set when the episode ended on this step.
    pub outcome: Option<Outcome>,
    /// Terminated (destroyed or located), as opposed to truncated.
    pub terminated: bool,
    /// The env steps this covers, for the metrics: one per step, several where an action was
    /// held ([`BatchEnv::set_action_repeat`]), none after a reset.
    pub steps: Vec<StepMetrics>,
}

/// One env step as the metrics see it (MAR, PMC and BHA are per env step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMetrics {
    /// The env's reward.
    pub reward: f64,
    /// The radar detected the target.
    pub detected: bool,
    /// q/π of the step, where the truth was sent.
    pub behaviour_angle: Option<f64>,
}

impl Sensed {
    /// This decision continued by `next`, one more env step of the same held action: the
    /// last step's observation, truth and outcome; the summed reward (what the decision
    /// earned); detected if any step detected; every step kept for the metrics. The percept's
    /// reward, which the recognition net reads, is the mean per step, so that its scale does
    /// not depend on how long an action is held (docs/agent.md, held actions).
    fn then(mut self, mut next: Sensed) -> Sensed {
        self.steps.append(&mut next.steps);
        next.steps = self.steps;
        next.reward += self.reward;
        next.detected |= self.detected;
        next.percept.reward = (next.reward / next.steps.len() as f64) as f32;
        next
    }
}

fn finite(v: f64, what: &str) -> Result<f64> {
    ensure!(v.is_finite(), "the server sent a non-finite {what}: {v}");
    Ok(v)
}

/// Reads an observation through the protocol's conversions, checking everything the agent
/// will compute with. The structured part is read when the server sent it (ResultDetail FULL,
/// and every reset).
fn observation(
    o: Option<&pb::Observation>,
    v_max: f64,
) -> Result<(Option<Observation>, [f32; 9], bool)> {
    let o = o.context("the server sent no observation")?;
    let vector = observation_vector(o).context("the server sent a malformed observation")?;
    let structured = match o.position {
        None => None,
        Some(_) => {
            Some(decode_observation(o, v_max).context("the server sent a malformed observation")?)
        }
    };
    Ok((structured, vector.map(|v| v as f32), o.target_tracked))
}

fn truth(info: &pb::StepInfo) -> Result<Option<Truth>> {
    info.truth
        .as_ref()
        .map(Truth::try_from)
        .transpose()
        .context("the server sent a malformed truth")
}

fn sensed_reset(r: Option<&pb::ResetResult>, v_max: f64) -> Result<Sensed> {
    let r = r.context("the server sent no reset result")?;
    let info = r.info.as_ref().context("the server sent no info")?;
    let (structured, obs, tracked) = observation(r.observation.as_ref(), v_max)?;
    Ok(Sensed {
        percept: Percept {
            obs,
            tracked,
            reward: 0.0,
            first: true,
        },
        observation: structured,
        truth: truth(info)?,
        reward: 0.0,
        detected: info.detected,
        outcome: None,
        terminated: false,
        steps: Vec::new(),
    })
}

fn sensed_step(r: Option<&pb::StepResult>, v_max: f64) -> Result<Sensed> {
    let r = r.context("the server sent no step result")?;
    let info = r.info.as_ref().context("the server sent no info")?;
    let (structured, obs, tracked) = observation(r.observation.as_ref(), v_max)?;
    let reward = finite(r.reward, "reward")?;
    let outcome = from_wire::<pb::Outcome>(r.outcome, "outcome")
        .context("the server sent an unknown outcome")?;
    ensure!(
        outcome.is_some() == (r.terminated || r.truncated),
        "the server's outcome disagrees with terminated/truncated"
    );
    let truth = truth(info)?;
    Ok(Sensed {
        percept: Percept {
            obs,
            tracked,
            reward: reward as f32,
            first: false,
        },
        observation: structured,
        truth,
        reward,
        detected: info.detected,
        outcome,
        terminated: r.terminated,
        steps: vec![StepMetrics {
            reward,
            detected: info.detected,
            behaviour_angle: truth.map(|t| t.behaviour_angle),
        }],
    })
}

/// `n` episodes on the server, stepped together.
#[derive(Debug)]
pub struct BatchEnv {
    client: ExplorerClient<Channel>,
    ids: Vec<String>,
    /// Whether steps return the structured observation (baselines need it) or only the
    /// vector, the flag and the truth (the learning agent needs no more).
    structured: bool,
    /// Step limit of the episodes (for MAR's v_s).
    pub step_limit: u32,
    /// V_max of the episodes, km/s.
    pub v_max: f64,
    /// Env steps each action is held for (1 = every step is a decision).
    repeat: usize,
}

/// The StepBatches of one decision in flight.
pub type PendingStep = tokio::task::JoinHandle<Result<Vec<Sensed>>>;

impl BatchEnv {
    /// Creates one privileged episode per seed and returns the env with the first percepts.
    /// With `structured` false, steps ask the server for vectors only (ResultDetail VECTOR).
    pub async fn create(
        client: ExplorerClient<Channel>,
        spec: EpisodeSpec,
        seeds: &[u64],
        structured: bool,
    ) -> Result<(BatchEnv, Vec<Sensed>)> {
        ensure!(!seeds.is_empty(), "no episodes to create");
        let mut calls = Vec::with_capacity(seeds.len());
        for &seed in seeds {
            let mut c = client.clone();
            calls.push(tokio::spawn(async move {
                c.create_episode(pb::CreateEpisodeRequest {
                    timing: Some(pb::create_episode_request::Timing::Level(pb::Level::from(
                        spec.level,
                    )
                        as i32)),
                    rule_set: pb::RuleSet::from(spec.rule_set) as i32,
                    overrides: spec.step_limit.map(|n| pb::Parameters {
                        step_limit: Some(n),
                        ..Default::default()
                    }),
                    seed: Some(seed),
                    privileged_info: true,
                })
                .await
            }));
        }
        let mut ids = Vec::new();
        let mut first = Vec::new();
        let (mut step_limit, mut v_max) = (0, 0.0);
        for call in calls {
            let reply = call.await?.context("CreateEpisode")?.into_inner();
            let ep = reply
                .episode
                .context("the server sent no episode description")?;
            let params = ep.parameters.context("the server sent no parameters")?;
            step_limit = params
                .step_limit
                .context("no step_limit in the parameters")?;
            v_max = params.v_max.context("no v_max in the parameters")?;
            ids.push(ep.episode_id);
            first.push(sensed_reset(reply.reset.as_ref(), v_max)?);
        }
        Ok((
            BatchEnv {
                client,
                ids,
                structured,
                step_limit,
                v_max,
                repeat: 1,
            },
            first,
        ))
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Holds every action for `k` env steps (at least 1): one decision is then up to `k`
    /// StepBatches, each with the episodes that have not ended (docs/agent.md, held actions).
    pub fn set_action_repeat(&mut self, k: usize) {
        self.repeat = k.max(1);
    }

    /// Sends the StepBatches of one decision for the episodes in `slots` with their `actions`
    /// (no autoreset: ended episodes are reset with [`BatchEnv::reset`]); the result is
    /// collected with [`BatchEnv::finish_step`], so the caller can compute while the server
    /// steps. Each action is held for the env's action repeat, or until its episode ends.
    pub fn start_step(&self, slots: &[usize], actions: &[[f64; 2]]) -> PendingStep {
        let ids: Vec<String> = slots.iter().map(|&s| self.ids[s].clone()).collect();
        let actions = actions.to_vec();
        let mut client = self.client.clone();
        let detail = if self.structured {
            pb::ResultDetail::Full
        } else {
            pb::ResultDetail::Vector
        };
        let (repeat, v_max) = (self.repeat, self.v_max);
        tokio::spawn(async move {
            let mut held: Vec<Option<Sensed>> = vec![None; ids.len()];
            let mut live: Vec<usize> = (0..ids.len()).collect();
            for _ in 0..repeat {
                let items = live
                    .iter()
                    .map(|&i| pb::StepBatchItem {
                        episode_id: ids[i].clone(),
                        action: actions[i].to_vec(),
                    })
                    .collect();
                let reply = client
                    .step_batch(pb::StepBatchRequest {
                        items,
                        auto_reset: pb::AutoReset::Off as i32,
                        detail: detail as i32,
                        ..Default::default()
                    })
                    .await
                    .context("StepBatch")?
                    .into_inner();
                ensure!(
                    reply.results.len() == live.len(),
                    "StepBatch returned {} results for {} items",
                    reply.results.len(),
                    live.len()
                );
                for (&i, r) in live.iter().zip(&reply.results) {
                    let step = sensed_step(r.result.as_ref(), v_max)?;
                    held[i] = Some(match held[i].take() {
                        None => step,
                        Some(before) => before.then(step),
                    });
                }
                live.retain(|&i| held[i].as_ref().is_some_and(|s| s.outcome.is_none()));
                if live.is_empty() {
                    break;
                }
            }
            // Every episode takes the first step (repeat ≥ 1), so every slot has a result.
            held.into_iter()
                .map(|s| s.context("a decision took no step"))
                .collect()
        })
    }

    /// The results of one decision, one per slot of [`BatchEnv::start_step`], in its order.
    pub async fn finish_step(&self, pending: PendingStep) -> Result<Vec<Sensed>> {
        pending.await?
    }

    /// Resets the episodes in `slots` with the given seeds, concurrently.
    pub async fn reset(&self, slots: &[usize], seeds: &[u64]) -> Result<Vec<Sensed>> {
        let mut calls = Vec::with_capacity(slots.len());
        for (&s, &seed) in slots.iter().zip(seeds) {
            let mut c = self.client.clone();
            let id = self.ids[s].clone();
            calls.push(tokio::spawn(async move {
                c.reset(pb::ResetRequest {
                    episode_id: id,
                    seed: Some(seed),
                })
                .await
            }));
        }
        let mut out = Vec::with_capacity(calls.len());
        for call in calls {
            let reply = call.await?.context("Reset")?.into_inner();
            out.push(sensed_reset(reply.reset.as_ref(), self.v_max)?);
        }
        Ok(out)
    }

    /// Closes every episode (best effort: the server also evicts idle episodes).
    pub async fn close(self) {
        for id in self.ids {
            let mut c = self.client.clone();
            let _ = c
                .close_episode(pb::CloseEpisodeRequest { episode_id: id })
                .await;
        }
    }
}

/// Seeds. Training episode `i` of a run with seed `s` gets `derive(s, i)` with the top bit
/// cleared; evaluation episode `i` gets `2⁶³ + i`: the two sets are disjoint by construction,
/// and evaluation uses the same list for every policy.
pub fn train_seed(run_seed: u64, index: u64) -> u64 {
    explorer_model::derive_seed(run_seed, index) & (u64::MAX >> 1)
}

/// The seed of evaluation episode `index` (see [`train_seed`]), for `index` < 2⁶².
pub fn eval_seed(index: u64) -> u64 {
    (1u64 << 63) | index
}

/// The seed of validation episode `index`, 2⁶³ + 2⁶² + i for i < 2⁶¹: apart from the training
/// seeds (below 2⁶³) and the evaluation seeds (2⁶³ + i, i < 2⁶²), so checkpoint selection never
/// sees either.
pub fn validation_seed(index: u64) -> u64 {
    (3u64 << 62) | index
}

/// The seed of episode `index` of checkpoint selection's final round, 2⁶³ + 2⁶² + 2⁶¹ + i:
/// apart from the validation seeds too, so the finalists are scored on episodes that did not
/// choose them.
pub fn final_seed(index: u64) -> u64 {
    (7u64 << 61) | index
}

/// The most episodes an evaluation, a validation or a final round may play: so their seed
/// ranges stay apart.
pub const MAX_EPISODES: u64 = 1 << 61;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_validation_and_evaluation_seeds_never_meet() {
        for i in 0..10_000 {
            assert_eq!(train_seed(7, i) >> 63, 0);
            assert_eq!(eval_seed(i) >> 62, 0b10);
            assert_eq!(validation_seed(i) >> 61, 0b110);
            assert_eq!(final_seed(i) >> 61, 0b111);
        }
        assert_eq!(validation_seed(5), (1 << 63) + (1 << 62) + 5);
        assert_eq!(final_seed(5), (1 << 63) + (1 << 62) + (1 << 61) + 5);
        let last = MAX_EPISODES - 1;
        assert_eq!(validation_seed(last) >> 61, 0b110);
        assert_eq!(eval_seed(last) >> 62, 0b10);
        assert_ne!(train_seed(7, 1), train_seed(7, 2));
    }

    #[test]
    fn malformed_observations_are_errors_not_panics() {
        let mut o = pb::Observation {
            vector: vec![0.0; 8],
            position: Some(pb::MapPoint {
                x: 0.0,
                y: 0.0,
                h: 4.0,
            }),
            velocity: Some(pb::Vec3 {
                x: 0.3,
                y: 0.0,
                z: 0.0,
            }),
            target_tracked: false,
            track: None,
        };
        assert!(format!("{:#}", observation(Some(&o), 0.3).unwrap_err()).contains("9"));
        o.vector = vec![0.0; 9];
        o.vector[4] = f64::NAN;
        assert!(observation(Some(&o), 0.3).is_err());
        o.vector[4] = 0.0;
        o.target_tracked = true;
        assert!(format!("{:#}", observation(Some(&o), 0.3).unwrap_err()).contains("target_tracked"));
        o.target_tracked = false;
        let (s, v, tracked) = observation(Some(&o), 0.3).unwrap();
        assert!(!tracked && s.unwrap().track.is_none() && v == [0.0; 9]);
        // A vector-only reply (ResultDetail VECTOR) has no structured part.
        o.position = None;
        let (s, _, _) = observation(Some(&o), 0.3).unwrap();
        assert!(s.is_none());
    }
}
