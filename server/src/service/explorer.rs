//! The `explorer.v1.Explorer` service: thin handlers that validate and convert the request
//! (`convert`), call the model through the episode table (`registry`), and convert back.
//! Every call runs through [`ExplorerService::call`], which tags a tracing span with the
//! episode id, times the call and counts its status.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use explorer_proto::v1 as pb;
use tokio::sync::watch;
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};
use tracing::Instrument;

use super::batch::step_batch;
use super::convert::{
    check_restored_world, level_to_proto, observe, params_to_proto, parse_action, reset_result,
    rule_set_to_proto, state_to_proto, step_result_to_proto, EpisodeRequest,
};
use super::metrics::Metrics;
use super::registry::Registry;
use super::spec::Specs;
use super::status::ServiceError;
use super::stream;
use crate::render::{render_png, Scene, FRAME_HEIGHT, FRAME_WIDTH};
use crate::sim::{derive_seed, Episode, Level, Params, RuleSet};

/// The limits a service enforces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Most episodes held at once.
    pub max_episodes: usize,
    /// Most items in one StepBatch.
    pub max_batch: usize,
    /// Idle time after which an episode is evicted; `None`: never.
    pub idle_timeout: Option<Duration>,
    /// Largest message, bytes.
    pub max_message_bytes: usize,
}

/// State shared by every call.
#[derive(Debug)]
pub struct Shared {
    /// The episodes.
    pub registry: Arc<Registry>,
    /// The metrics.
    pub metrics: Arc<Metrics>,
    /// The limits.
    pub limits: Limits,
    /// The specs and their hash.
    pub specs: Specs,
    /// Becomes true when the server starts to drain.
    pub draining: watch::Receiver<bool>,
    /// Capabilities beyond the fixed ones ("auth", "tls").
    pub extra_capabilities: Vec<&'static str>,
    seed_base: u64,
    seeds_drawn: AtomicU64,
}

impl Shared {
    /// Shared state for a server with these limits.
    pub fn new(
        limits: Limits,
        metrics: Arc<Metrics>,
        draining: watch::Receiver<bool>,
        extra_capabilities: Vec<&'static str>,
    ) -> Shared {
        let seed_base = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        Shared {
            registry: Arc::new(Registry::new(limits.max_episodes)),
            metrics,
            limits,
            specs: Specs::default(),
            draining,
            extra_capabilities,
            seed_base,
            seeds_drawn: AtomicU64::new(0),
        }
    }

    /// A seed for an episode created without one.
    fn draw_seed(&self) -> u64 {
        derive_seed(
            self.seed_base,
            self.seeds_drawn.fetch_add(1, Ordering::Relaxed),
        )
    }

    /// The description of a held episode.
    fn describe(&self, id: String, params: &Params) -> pb::EpisodeDescription {
        pb::EpisodeDescription {
            episode_id: id,
            observation_spec: Some(self.specs.observation.clone()),
            action_spec: Some(self.specs.action.clone()),
            spec_hash: self.specs.hash.clone(),
            parameters: Some(params_to_proto(params)),
            rule_set: rule_set_to_proto(params.rules) as i32,
            privileged_info: params.privileged_info,
        }
    }

    /// Inserts an episode and updates the gauge.
    fn insert(&self, episode: Episode) -> Result<String, ServiceError> {
        let id = self.registry.insert(episode)?;
        self.metrics.set_active(self.registry.len());
        tracing::info!(episode_id = %id, "episode created");
        Ok(id)
    }

    /// Step: one transition.
    pub fn step(&self, r: pb::StepRequest, prefix: &str) -> Result<pb::StepResponse, ServiceError> {
        let action = parse_action(&r.action, &format!("{prefix}action"))?;
        let slot = self
            .registry
            .get(&r.episode_id, &format!("{prefix}episode_id"))?;
        let (result, seed) = self.registry.run_locked(&slot, |ep| {
            let result = ep
                .step(action)
                .map_err(|error| ServiceError::Sim { error, field: None })?;
            Ok((result, ep.seed()))
        })?;
        slot.add_steps(1);
        Ok(pb::StepResponse {
            result: Some(step_result_to_proto(&result, seed)),
        })
    }

    /// Reset: with or without a new seed.
    pub fn reset(
        &self,
        r: pb::ResetRequest,
        prefix: &str,
    ) -> Result<pb::ResetResponse, ServiceError> {
        let reset = self
            .registry
            .with(&r.episode_id, &format!("{prefix}episode_id"), |ep| {
                ep.reset(r.seed);
                Ok(reset_result(ep))
            })?;
        Ok(pb::ResetResponse {
            reset: Some(reset),
            reseeded: r.seed.is_some(),
        })
    }

    /// Observe: the latest observation and info.
    pub fn observe(
        &self,
        r: pb::ObserveRequest,
        prefix: &str,
    ) -> Result<pb::ObserveResponse, ServiceError> {
        self.registry
            .with(&r.episode_id, &format!("{prefix}episode_id"), |ep| {
                Ok(observe(ep))
            })
    }

    /// The scene of episode `id` now, with its recorded trajectory and its id as the caption.
    /// Only copies are made under the episode's lock; drawing happens outside it.
    pub fn scene(&self, id: &str, field: &str) -> Result<Scene, ServiceError> {
        let slot = self.registry.get(id, field)?;
        let guard = slot.lock();
        Ok(Scene::new(&guard, guard.trail()).with_caption(id))
    }

    /// Render: the episode drawn now, as a PNG. Drawing runs on the blocking pool, away from
    /// the threads that serve steps.
    pub async fn render(&self, r: pb::RenderRequest) -> Result<pb::RenderResponse, ServiceError> {
        let scene = self.scene(&r.episode_id, "episode_id")?;
        let step = scene.step;
        let png = tokio::task::spawn_blocking(move || render_png(&scene))
            .await
            .map_err(|_| ServiceError::Internal("the renderer stopped without a frame".into()))?;
        Ok(pb::RenderResponse {
            png,
            width: FRAME_WIDTH,
            height: FRAME_HEIGHT,
            step,
        })
    }

    fn server_info(&self) -> pb::GetServerInfoResponse {
        let mut capabilities = vec![
            "step_batch",
            "batch_columns_v2",
            "batch_packed",
            "stream_steps",
            "auto_reset_same_step",
            "auto_reset_next_step",
            "snapshot",
            "restore",
            "privileged_info",
            "get_state",
            "health",
            "reflection",
            "render",
        ];
        capabilities.extend(self.extra_capabilities.iter().copied());
        let limits = &self.limits;
        pb::GetServerInfoResponse {
            protocol_version: explorer_proto::PROTOCOL_VERSION.into(),
            build_version: env!("CARGO_PKG_VERSION").into(),
            capabilities: capabilities.into_iter().map(String::from).collect(),
            rule_sets: RuleSet::ALL
                .iter()
                .map(|&rules| pb::RuleSetInfo {
                    rule_set: rule_set_to_proto(rules) as i32,
                    name: rules.name().into(),
                    description: match rules {
                        RuleSet::Paper => "reproduces the published experiments: code-derived bodies, discrete collision sampling",
                        RuleSet::Physical => "the paper's physics at its word: Table 1 bodies, swept collision sampling",
                    }
                    .into(),
                    parameters: Some(params_to_proto(&Params::for_level(Level::D0, rules))),
                })
                .collect(),
            levels: Level::ALL
                .iter()
                .map(|&level| pb::LevelInfo {
                    level: level_to_proto(level) as i32,
                    name: level.to_string(),
                    tau: level.tau(),
                    step_limit: level.step_limit(),
                })
                .collect(),
            default_parameters: Some(params_to_proto(&Params::default())),
            limits: Some(pb::Limits {
                max_episodes: u32::try_from(limits.max_episodes).unwrap_or(u32::MAX),
                max_batch: u32::try_from(limits.max_batch).unwrap_or(u32::MAX),
                idle_timeout_seconds: limits.idle_timeout.map_or(0.0, |d| d.as_secs_f64()),
                max_message_bytes: u32::try_from(limits.max_message_bytes).unwrap_or(u32::MAX),
            }),
            observation_spec: Some(self.specs.observation.clone()),
            action_spec: Some(self.specs.action.clone()),
            spec_hash: self.specs.hash.clone(),
        }
    }
}

/// The tonic service.
#[derive(Debug, Clone)]
pub struct ExplorerService {
    shared: Arc<Shared>,
}

impl ExplorerService {
    /// A service over `shared`.
    pub fn new(shared: Arc<Shared>) -> ExplorerService {
        ExplorerService { shared }
    }

    /// Runs one call: a span tagged with the episode id, the latency histogram, the error
    /// counter, and the conversion of the error into its status.
    async fn call<T>(
        &self,
        method: &'static str,
        episode_id: &str,
        body: impl Future<Output = Result<T, ServiceError>>,
    ) -> Result<Response<T>, Status> {
        let span = tracing::debug_span!("rpc", method, episode_id = %episode_id);
        let start = Instant::now();
        let result = body.instrument(span.clone()).await;
        let code = match &result {
            Ok(_) => tonic::Code::Ok,
            Err(e) => e.code(),
        };
        self.shared
            .metrics
            .record_call(method, start.elapsed(), code);
        match result {
            Ok(value) => Ok(Response::new(value)),
            Err(e) => {
                span.in_scope(|| tracing::debug!(error = %e, "call failed"));
                Err(e.into())
            }
        }
    }
}

/// The reply stream of StreamSteps.
pub type StepStream = Pin<Box<dyn Stream<Item = Result<pb::StreamStepsResponse, Status>> + Send>>;

#[tonic::async_trait]
impl pb::explorer_server::Explorer for ExplorerService {
    async fn get_server_info(
        &self,
        _request: Request<pb::GetServerInfoRequest>,
    ) -> Result<Response<pb::GetServerInfoResponse>, Status> {
        self.call("GetServerInfo", "", async { Ok(self.shared.server_info()) })
            .await
    }

    async fn create_episode(
        &self,
        request: Request<pb::CreateEpisodeRequest>,
    ) -> Result<Response<pb::CreateEpisodeResponse>, Status> {
        let s = &self.shared;
        self.call("CreateEpisode", "", async {
            let EpisodeRequest { params, seed } = request.into_inner().try_into()?;
            let seed = seed.unwrap_or_else(|| s.draw_seed());
            let episode = Episode::new(params.clone(), seed)
                .map_err(|error| ServiceError::Sim { error, field: None })?;
            let reset = reset_result(&episode);
            let id = s.insert(episode)?;
            Ok(pb::CreateEpisodeResponse {
                episode: Some(s.describe(id, &params)),
                reset: Some(reset),
            })
        })
        .await
    }

    async fn reset(
        &self,
        request: Request<pb::ResetRequest>,
    ) -> Result<Response<pb::ResetResponse>, Status> {
        let r = request.into_inner();
        let id = r.episode_id.clone();
        self.call("Reset", &id, async { self.shared.reset(r, "") })
            .await
    }

    async fn step(
        &self,
        request: Request<pb::StepRequest>,
    ) -> Result<Response<pb::StepResponse>, Status> {
        let r = request.into_inner();
        let id = r.episode_id.clone();
        let response = self
            .call("Step", &id, async { self.shared.step(r, "") })
            .await;
        if response.is_ok() {
            self.shared.metrics.record_steps("Step", 1);
        }
        response
    }

    async fn observe(
        &self,
        request: Request<pb::ObserveRequest>,
    ) -> Result<Response<pb::ObserveResponse>, Status> {
        let r = request.into_inner();
        let id = r.episode_id.clone();
        self.call("Observe", &id, async { self.shared.observe(r, "") })
            .await
    }

    async fn step_batch(
        &self,
        request: Request<pb::StepBatchRequest>,
    ) -> Result<Response<pb::StepBatchResponse>, Status> {
        let s = &self.shared;
        self.call("StepBatch", "", async {
            let (response, steps) = step_batch(
                Arc::clone(&s.registry),
                request.into_inner(),
                s.limits.max_batch,
                "",
            )
            .await?;
            s.metrics.record_steps("StepBatch", steps);
            Ok(response)
        })
        .await
    }

    type StreamStepsStream = StepStream;

    async fn stream_steps(
        &self,
        request: Request<Streaming<pb::StreamStepsRequest>>,
    ) -> Result<Response<StepStream>, Status> {
        let s = &self.shared;
        if *s.draining.borrow() {
            return Err(ServiceError::Draining.into());
        }
        Ok(Response::new(stream::serve(
            Arc::clone(&self.shared),
            request.into_inner(),
        )))
    }

    async fn snapshot(
        &self,
        request: Request<pb::SnapshotRequest>,
    ) -> Result<Response<pb::SnapshotResponse>, Status> {
        let r = request.into_inner();
        self.call("Snapshot", &r.episode_id.clone(), async {
            self.shared
                .registry
                .with(&r.episode_id, "episode_id", |ep| {
                    Ok(pb::SnapshotResponse {
                        snapshot: ep.snapshot(),
                        step: ep.steps(),
                    })
                })
        })
        .await
    }

    async fn restore(
        &self,
        request: Request<pb::RestoreRequest>,
    ) -> Result<Response<pb::RestoreResponse>, Status> {
        let s = &self.shared;
        self.call("Restore", "", async {
            let r = request.into_inner();
            let episode =
                Episode::restore(&r.snapshot).map_err(|e| ServiceError::sim(e, "snapshot"))?;
            check_restored_world(&episode)?;
            let params = episode.params().clone();
            let current = observe(&episode);
            let id = s.insert(episode)?;
            Ok(pb::RestoreResponse {
                episode: Some(s.describe(id, &params)),
                current: Some(current),
            })
        })
        .await
    }

    async fn get_state(
        &self,
        request: Request<pb::GetStateRequest>,
    ) -> Result<Response<pb::GetStateResponse>, Status> {
        let r = request.into_inner();
        self.call("GetState", &r.episode_id.clone(), async {
            self.shared
                .registry
                .with(&r.episode_id, "episode_id", |ep| {
                    if !ep.params().privileged_info {
                        return Err(ServiceError::NotPrivileged {
                            id: r.episode_id.clone(),
                        });
                    }
                    Ok(state_to_proto(ep))
                })
        })
        .await
    }

    async fn close_episode(
        &self,
        request: Request<pb::CloseEpisodeRequest>,
    ) -> Result<Response<pb::CloseEpisodeResponse>, Status> {
        let r = request.into_inner();
        let s = &self.shared;
        self.call("CloseEpisode", &r.episode_id.clone(), async {
            s.registry.remove(&r.episode_id, "episode_id")?;
            s.metrics.set_active(s.registry.len());
            tracing::info!(episode_id = %r.episode_id, "episode closed");
            Ok(pb::CloseEpisodeResponse {})
        })
        .await
    }

    async fn render(
        &self,
        request: Request<pb::RenderRequest>,
    ) -> Result<Response<pb::RenderResponse>, Status> {
        let r = request.into_inner();
        self.call("Render", &r.episode_id.clone(), self.shared.render(r))
            .await
    }

    async fn list_episodes(
        &self,
        _request: Request<pb::ListEpisodesRequest>,
    ) -> Result<Response<pb::ListEpisodesResponse>, Status> {
        self.call("ListEpisodes", "", async {
            let episodes = self
                .shared
                .registry
                .list()
                .into_iter()
                .map(|listed| {
                    let ep = listed.slot.lock();
                    let p = ep.params();
                    pb::EpisodeSummary {
                        episode_id: listed.id,
                        step: ep.steps(),
                        outcome: super::convert::outcome_to_proto(ep.outcome()) as i32,
                        rule_set: rule_set_to_proto(p.rules) as i32,
                        tau: p.tau,
                        step_limit: p.step_limit,
                        privileged_info: p.privileged_info,
                        idle_seconds: listed.idle.as_secs_f64(),
                        total_steps: listed.total_steps,
                    }
                })
                .collect();
            Ok(pb::ListEpisodesResponse { episodes })
        })
        .await
    }
}
