//! Assembles and runs the gRPC server: the Explorer service (behind the bearer-token
//! interceptor), grpc.health.v1, server reflection (v1 and v1alpha), optional TLS, the idle
//! eviction task, the metrics endpoint, and the graceful drain on shutdown.

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use explorer_proto::v1 as pb;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::server::TcpIncoming;
use tonic::transport::{Identity, Server, ServerTlsConfig};

use super::auth::BearerAuth;
use super::episode_table::EpisodeTable;
use super::explorer::ExplorerService;
use super::oversize::resource_exhausted_when_too_large;
use super::prom_metrics::{serve_metrics, PromMetrics};
use super::state::{Limits, ServiceState};
use super::stream::drained;

/// PEM-encoded certificate chain and private key for TLS.
#[derive(Clone)]
pub struct TlsPem {
    /// The certificate chain, PEM.
    pub cert: Vec<u8>,
    /// The private key, PEM.
    pub key: Vec<u8>,
}

impl std::fmt::Debug for TlsPem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TlsPem").finish_non_exhaustive()
    }
}

/// Everything the server needs, validated.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// The limits.
    pub limits: Limits,
    /// TLS; `None`: plaintext.
    pub tls: Option<TlsPem>,
    /// The bearer token every call must carry; `None`: no authentication.
    pub auth_token: Option<String>,
    /// How long the drain waits for open calls and streams before closing them.
    pub drain_timeout: Duration,
    /// What one connection and one stream may hold.
    pub transport: TransportLimits,
}

/// What one connection and one stream may hold, so that a client that sends without reading
/// (or sends large messages) costs the server a bounded amount of memory: about
/// `max_concurrent_streams × (stream_window_bytes + stream_queue × reply size)` per
/// connection, and at most `connection_window_bytes` of unread request data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TransportLimits {
    /// HTTP/2 flow-control window of one stream: request bytes a client may send ahead of
    /// the server's reading.
    pub stream_window_bytes: u32,
    /// HTTP/2 flow-control window of one connection, over all its streams.
    pub connection_window_bytes: u32,
    /// Most streams (calls) open at once on one connection.
    pub max_concurrent_streams: u32,
    /// Replies of one StreamSteps stream queued for a client that does not read them before
    /// the server stops reading its requests.
    pub stream_queue: usize,
}

impl TransportLimits {
    /// The defaults of `explorer-server serve`.
    pub const DEFAULT: TransportLimits = TransportLimits {
        stream_window_bytes: 1 << 20,
        connection_window_bytes: 4 << 20,
        max_concurrent_streams: 64,
        stream_queue: 32,
    };
}

impl Default for TransportLimits {
    fn default() -> Self {
        TransportLimits::DEFAULT
    }
}

impl ServerConfig {
    /// The default drain timeout, seconds.
    pub const DEFAULT_DRAIN_TIMEOUT_SECONDS: f64 = 10.0;
}

impl Default for ServerConfig {
    /// The configuration of `explorer-server serve` without flags (its flags take their
    /// defaults from here).
    fn default() -> Self {
        ServerConfig {
            limits: Limits::DEFAULT,
            tls: None,
            auth_token: None,
            drain_timeout: Duration::from_secs_f64(ServerConfig::DEFAULT_DRAIN_TIMEOUT_SECONDS),
            transport: TransportLimits::DEFAULT,
        }
    }
}

/// Why the server could not run.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// TLS or the transport refused to start.
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// Reflection could not load a descriptor set.
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// Socket trouble.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// A configured server that has not started serving: its state exists, so that other
/// front ends (the web view) can be composed beside it before it runs.
#[derive(Debug)]
pub struct Service {
    config: ServerConfig,
    state: Arc<ServiceState>,
    drain: watch::Sender<bool>,
}

impl Service {
    /// The service of `config`, with no episode yet.
    pub fn new(config: ServerConfig) -> Service {
        let (drain, draining) = watch::channel(false);
        let mut extra = Vec::new();
        if config.auth_token.is_some() {
            extra.push("auth");
        }
        if config.tls.is_some() {
            extra.push("tls");
        }
        let state = Arc::new(ServiceState::new(
            config.limits,
            config.transport.stream_queue,
            Arc::new(PromMetrics::new()),
            draining,
            extra,
        ));
        Service {
            config,
            state,
            drain,
        }
    }

    /// The episodes it will serve.
    pub fn table(&self) -> Arc<EpisodeTable> {
        Arc::clone(&self.state.table)
    }

    /// Becomes true when the server starts to drain.
    pub fn draining(&self) -> watch::Receiver<bool> {
        self.drain.subscribe()
    }

    /// Serves on `listener` (and metrics on `metrics_listener`) until `shutdown` completes,
    /// then drains: health turns NOT_SERVING, streams end with UNAVAILABLE, no new connection
    /// is accepted, and open calls get up to the drain timeout to finish.
    pub async fn run(
        self,
        listener: TcpListener,
        metrics_listener: Option<TcpListener>,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServeError> {
        let Service {
            config,
            state: shared,
            drain: drain_tx,
        } = self;
        let addr: SocketAddr = listener.local_addr()?;
        let drain_rx = drain_tx.subscribe();
        let auth = BearerAuth::new(config.auth_token.clone());
        let (health, health_service) = tonic_health::server::health_reporter();
        health
            .set_serving::<pb::explorer_server::ExplorerServer<ExplorerService>>()
            .await;

        let reflection_v1 = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1()?;
        let reflection_v1alpha = tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .build_v1alpha()?;

        let max = config.limits.max_message_bytes;
        let explorer =
            pb::explorer_server::ExplorerServer::new(ExplorerService::new(Arc::clone(&shared)))
                .max_decoding_message_size(max)
                .max_encoding_message_size(max);

        // Windows above HTTP/2's 64 KiB default, so that a large batch travels without waiting
        // for WINDOW_UPDATE round trips, and bounded, so that unread requests cost bounded memory.
        let transport = config.transport;
        let mut builder = Server::builder()
            .tcp_nodelay(true)
            .initial_stream_window_size(transport.stream_window_bytes)
            .initial_connection_window_size(transport.connection_window_bytes)
            .max_concurrent_streams(transport.max_concurrent_streams)
            .max_frame_size(1 << 20);
        if let Some(tls) = &config.tls {
            builder = builder.tls_config(
                ServerTlsConfig::new().identity(Identity::from_pem(&tls.cert, &tls.key)),
            )?;
        }
        let router = builder
            .layer(tower::util::MapResponseLayer::new(
                resource_exhausted_when_too_large,
            ))
            .add_service(health_service)
            .add_service(InterceptedService::new(reflection_v1, auth.clone()))
            .add_service(InterceptedService::new(reflection_v1alpha, auth.clone()))
            .add_service(InterceptedService::new(explorer, auth));

        if let Some(timeout) = config.limits.idle_timeout {
            tokio::spawn(evict_idle(Arc::clone(&shared), timeout, drain_rx.clone()));
        }
        if let Some(listener) = metrics_listener {
            let metrics_addr = listener.local_addr()?;
            let metrics = Arc::clone(&shared.metrics);
            let mut done = drain_rx.clone();
            tokio::spawn(async move {
                let stop = async move { drained(&mut done).await };
                if let Err(e) = serve_metrics(listener, metrics, stop).await {
                    tracing::error!(error = %e, "metrics endpoint failed");
                }
            });
            tracing::info!(%metrics_addr, "metrics on http://{metrics_addr}/metrics");
        }

        let signal = {
            let health = health.clone();
            async move {
                shutdown.await;
                tracing::info!("shutdown requested: draining");
                drain_tx.send_replace(true);
                health
                    .set_not_serving::<pb::explorer_server::ExplorerServer<ExplorerService>>()
                    .await;
                health
                    .set_service_status("", tonic_health::ServingStatus::NotServing)
                    .await;
            }
        };
        tracing::info!(%addr, tls = config.tls.is_some(), "explorer.v1 serving");
        let incoming = TcpIncoming::from(listener).with_nodelay(Some(true));
        let server = router.serve_with_incoming_shutdown(incoming, signal);
        tokio::pin!(server);
        let mut draining = drain_rx.clone();
        let deadline = async {
            drained(&mut draining).await;
            tokio::time::sleep(config.drain_timeout).await;
        };
        tokio::select! {
            result = &mut server => result?,
            () = deadline => {
                tracing::warn!(timeout = ?config.drain_timeout, "drain timed out; closing the remaining connections");
            }
        }
        tracing::info!(episodes = shared.table.len(), "server stopped");
        Ok(())
    }
}

/// Serves `config` on `listener` (and metrics on `metrics_listener`) until `shutdown`
/// completes, then drains: [`Service::run`] of a new [`Service`].
pub async fn run(
    config: ServerConfig,
    listener: TcpListener,
    metrics_listener: Option<TcpListener>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    Service::new(config)
        .run(listener, metrics_listener, shutdown)
        .await
}

/// Evicts episodes idle for `timeout`, checking a few times per timeout, until the drain.
async fn evict_idle(
    shared: Arc<ServiceState>,
    timeout: Duration,
    mut draining: watch::Receiver<bool>,
) {
    let period = (timeout / 4).clamp(Duration::from_millis(10), Duration::from_secs(1));
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = drained(&mut draining) => return,
        }
        let evicted = shared.table.evict_idle(timeout);
        if !evicted.is_empty() {
            shared.metrics.record_evicted(evicted.len());
            shared.metrics.set_active(shared.table.len());
            for id in &evicted {
                tracing::info!(episode_id = %id, ?timeout, "episode evicted after being idle");
            }
        }
    }
}

/// Completes on SIGINT or SIGTERM (Ctrl-C only where there is no SIGTERM).
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}
