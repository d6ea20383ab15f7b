//! `explorer-server serve`: the gRPC server. Flags (each with an environment fallback) are
//! validated into [`ServeSettings`], then the server runs until SIGINT or SIGTERM and drains.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use super::CliError;
use crate::service::{
    self, Limits, ServerConfig, Service, TlsPem, TransportLimits, REPLY_ITEM_BYTES,
};
use crate::web::{self, WebState};

/// Raw flags of `serve`.
#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Address to listen on. The default is loopback only; bind 0.0.0.0 (in a container, say)
    /// together with --auth-token-file and TLS.
    #[arg(long, env = "EXPLORER_ADDR", default_value = "127.0.0.1:50051")]
    pub addr: String,
    /// Most episodes held at once; CreateEpisode and Restore beyond it fail with
    /// RESOURCE_EXHAUSTED. At least 1.
    #[arg(long, env = "EXPLORER_MAX_EPISODES", default_value_t = Limits::DEFAULT.max_episodes)]
    pub max_episodes: usize,
    /// Seconds after which an episode that no call has touched is evicted; 0 = never.
    #[arg(
        long,
        env = "EXPLORER_IDLE_TIMEOUT",
        default_value_t = Limits::DEFAULT_IDLE_TIMEOUT_SECONDS,
        value_name = "SECONDS"
    )]
    pub idle_timeout: f64,
    /// Most items in one StepBatch; more fail with RESOURCE_EXHAUSTED. At least 1.
    #[arg(long, env = "EXPLORER_MAX_BATCH", default_value_t = Limits::DEFAULT.max_batch)]
    pub max_batch: usize,
    /// Largest request or reply message, bytes, [65536, 1073741824].
    #[arg(long, env = "EXPLORER_MAX_MESSAGE_BYTES", default_value_t = Limits::DEFAULT.max_message_bytes)]
    pub max_message_bytes: usize,
    /// Serve Prometheus metrics at http://ADDR/metrics (off when absent).
    #[arg(long, env = "EXPLORER_METRICS_ADDR")]
    pub metrics_addr: Option<String>,
    /// Serve the live web view (episode list, live canvas, replay) at http://ADDR/ (off when
    /// absent), e.g. 127.0.0.1:8080. Plain HTTP without authentication: keep it on loopback.
    #[arg(long, env = "EXPLORER_WEB_ADDR")]
    pub web_addr: Option<String>,
    /// Serve the web view even though --auth-token-file is set. The web view has no
    /// authentication and shows every episode's true state, so without this flag a server
    /// with a token refuses to start with --web-addr.
    #[arg(long, env = "EXPLORER_WEB_WITHOUT_AUTH")]
    pub web_without_auth: bool,
    /// PEM certificate chain for TLS (rustls); needs --tls-key.
    #[arg(long, env = "EXPLORER_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key for TLS; needs --tls-cert.
    #[arg(long, env = "EXPLORER_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// File holding a bearer token; every call (health checks excepted) must then carry
    /// `authorization: Bearer <token>` or fails with UNAUTHENTICATED. Surrounding whitespace
    /// is ignored.
    #[arg(long, env = "EXPLORER_AUTH_TOKEN_FILE")]
    pub auth_token_file: Option<PathBuf>,
    /// Seconds the drain after SIGINT/SIGTERM waits for open calls and streams.
    #[arg(
        long,
        env = "EXPLORER_DRAIN_TIMEOUT",
        default_value_t = ServerConfig::DEFAULT_DRAIN_TIMEOUT_SECONDS,
        value_name = "SECONDS"
    )]
    pub drain_timeout: f64,
    /// HTTP/2 flow-control window of one stream, bytes: request data a client may send ahead
    /// of the server's reading ([65535, 2^31 - 1]).
    #[arg(long, env = "EXPLORER_STREAM_WINDOW_BYTES", default_value_t = TransportLimits::DEFAULT.stream_window_bytes)]
    pub stream_window_bytes: u32,
    /// HTTP/2 flow-control window of one connection, over all its streams, bytes (at least
    /// --stream-window-bytes).
    #[arg(long, env = "EXPLORER_CONNECTION_WINDOW_BYTES", default_value_t = TransportLimits::DEFAULT.connection_window_bytes)]
    pub connection_window_bytes: u32,
    /// Most calls (HTTP/2 streams) open at once on one connection ([1, 10000]).
    #[arg(long, env = "EXPLORER_MAX_CONCURRENT_STREAMS", default_value_t = TransportLimits::DEFAULT.max_concurrent_streams)]
    pub max_concurrent_streams: u32,
    /// Replies of one StreamSteps stream queued for a client that does not read them ([1, 1024]).
    #[arg(long, env = "EXPLORER_STREAM_QUEUE", default_value_t = TransportLimits::DEFAULT.stream_queue)]
    pub stream_queue: usize,
}

/// Validated settings of `serve`.
#[derive(Debug, Clone)]
pub struct ServeSettings {
    /// Where to listen.
    pub addr: SocketAddr,
    /// Where to serve metrics, if anywhere.
    pub metrics_addr: Option<SocketAddr>,
    /// Where to serve the web view, if anywhere.
    pub web_addr: Option<SocketAddr>,
    /// The server's configuration.
    pub config: ServerConfig,
}

fn seconds(flag: &str, value: f64, zero_means_never: bool) -> Result<Option<Duration>, CliError> {
    if !value.is_finite() || !(0.0..=1e9).contains(&value) {
        return Err(CliError::Flag(format!(
            "{flag}: {value} is out of range: allowed seconds in [0, 1e9]"
        )));
    }
    Ok(if zero_means_never && value == 0.0 {
        None
    } else {
        Some(Duration::from_secs_f64(value))
    })
}

fn address(flag: &str, value: &str) -> Result<SocketAddr, CliError> {
    value.parse().map_err(|e| {
        CliError::Flag(format!(
            "{flag}: `{value}` is not an address ({e}): allowed IP:PORT, e.g. 127.0.0.1:50051"
        ))
    })
}

/// The transport limits, each in its range.
fn transport_limits(a: &ServeArgs) -> Result<TransportLimits, CliError> {
    const MAX_WINDOW: u32 = (1 << 31) - 1;
    let out_of_range = |flag: &str, value: u64, allowed: String| {
        Err(CliError::Flag(format!(
            "{flag}: {value} is out of range: allowed {allowed}"
        )))
    };
    if !(65_535..=MAX_WINDOW).contains(&a.stream_window_bytes) {
        return out_of_range(
            "--stream-window-bytes",
            a.stream_window_bytes.into(),
            format!("[65535, {MAX_WINDOW}]"),
        );
    }
    if !(a.stream_window_bytes..=MAX_WINDOW).contains(&a.connection_window_bytes) {
        return out_of_range(
            "--connection-window-bytes",
            a.connection_window_bytes.into(),
            format!(
                "[--stream-window-bytes = {}, {MAX_WINDOW}]",
                a.stream_window_bytes
            ),
        );
    }
    if !(1..=10_000).contains(&a.max_concurrent_streams) {
        return out_of_range(
            "--max-concurrent-streams",
            a.max_concurrent_streams.into(),
            "[1, 10000]".into(),
        );
    }
    if !(1..=1024).contains(&a.stream_queue) {
        return out_of_range("--stream-queue", a.stream_queue as u64, "[1, 1024]".into());
    }
    Ok(TransportLimits {
        stream_window_bytes: a.stream_window_bytes,
        connection_window_bytes: a.connection_window_bytes,
        max_concurrent_streams: a.max_concurrent_streams,
        stream_queue: a.stream_queue,
    })
}

fn read(flag: &str, path: &PathBuf) -> Result<Vec<u8>, CliError> {
    std::fs::read(path)
        .map_err(|e| CliError::Flag(format!("{flag}: cannot read {}: {e}", path.display())))
}

impl TryFrom<ServeArgs> for ServeSettings {
    type Error = CliError;

    fn try_from(a: ServeArgs) -> Result<Self, CliError> {
        let addr = address("--addr", &a.addr)?;
        let metrics_addr = a
            .metrics_addr
            .as_deref()
            .map(|m| address("--metrics-addr", m))
            .transpose()?;
        let web_addr = a
            .web_addr
            .as_deref()
            .map(|w| address("--web-addr", w))
            .transpose()?;
        if a.max_episodes == 0 {
            return Err(CliError::Flag(
                "--max-episodes: 0 is out of range: allowed an integer >= 1".into(),
            ));
        }
        if a.max_batch == 0 || a.max_batch > 1 << 20 {
            return Err(CliError::Flag(format!(
                "--max-batch: {} is out of range: allowed [1, 1048576]",
                a.max_batch
            )));
        }
        if !(1 << 16..=1 << 30).contains(&a.max_message_bytes) {
            return Err(CliError::Flag(format!(
                "--max-message-bytes: {} is out of range: allowed [65536, 1073741824]",
                a.max_message_bytes
            )));
        }
        // A batch at the cap always fits the message limit.
        if a.max_batch.saturating_mul(REPLY_ITEM_BYTES) > a.max_message_bytes {
            return Err(CliError::Flag(format!(
                "--max-batch {} needs --max-message-bytes >= {} ({REPLY_ITEM_BYTES} bytes per reply item), got {}",
                a.max_batch,
                a.max_batch.saturating_mul(REPLY_ITEM_BYTES),
                a.max_message_bytes
            )));
        }
        let idle_timeout = seconds("--idle-timeout", a.idle_timeout, true)?;
        let drain_timeout = seconds("--drain-timeout", a.drain_timeout, false)?.unwrap_or_default();
        let transport = transport_limits(&a)?;
        let tls = match (&a.tls_cert, &a.tls_key) {
            (Some(cert), Some(key)) => Some(TlsPem {
                cert: read("--tls-cert", cert)?,
                key: read("--tls-key", key)?,
            }),
            (None, None) => None,
            _ => {
                return Err(CliError::Flag(
                    "--tls-cert and --tls-key: give both or neither".into(),
                ))
            }
        };
        let auth_token = match &a.auth_token_file {
            None => None,
            Some(path) => {
                let bytes = read("--auth-token-file", path)?;
                let token = String::from_utf8(bytes).map_err(|_| {
                    CliError::Flag("--auth-token-file: the token is not UTF-8".into())
                })?;
                let token = token.trim();
                if token.is_empty() || !token.bytes().all(|b| b.is_ascii_graphic()) {
                    return Err(CliError::Flag(format!(
                        "--auth-token-file: {}: allowed a non-empty token of visible ASCII characters",
                        path.display()
                    )));
                }
                Some(token.to_owned())
            }
        };
        if web_addr.is_some() && auth_token.is_some() && !a.web_without_auth {
            return Err(CliError::Flag(
                "--web-addr with --auth-token-file: the web view has no authentication and shows every episode's true state (the station included) to anyone who reaches it; add --web-without-auth to serve it anyway".into(),
            ));
        }
        Ok(ServeSettings {
            addr,
            metrics_addr,
            web_addr,
            config: ServerConfig {
                limits: Limits {
                    max_episodes: a.max_episodes,
                    max_batch: a.max_batch,
                    idle_timeout,
                    max_message_bytes: a.max_message_bytes,
                },
                tls,
                auth_token,
                drain_timeout,
                transport,
            },
        })
    }
}

/// Runs the server until SIGINT or SIGTERM, then drains.
pub fn run_serve(settings: ServeSettings) -> Result<(), CliError> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    // A subscriber may already be installed (tests); that one is kept.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        // Long batches, renders, creates and restores run on the blocking pool. Each of its
        // threads keeps an allocator heap of its own, so tokio's default of 512 threads lets
        // 32 streams of large batches hold a gigabyte; a pool of a few threads per core keeps
        // the cores as busy and the memory bounded.
        .max_blocking_threads(BLOCKING_THREADS_PER_CORE * service::cores())
        .build()
        .map_err(|e| CliError::Flag(format!("cannot start the async runtime: {e}")))?;
    let stop = watch_signals(settings.config.drain_timeout)?;
    let served = runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(settings.addr)
            .await
            .map_err(|e| CliError::Flag(format!("--addr {}: {e}", settings.addr)))?;
        let metrics = match settings.metrics_addr {
            Some(m) => Some(
                tokio::net::TcpListener::bind(m)
                    .await
                    .map_err(|e| CliError::Flag(format!("--metrics-addr {m}: {e}")))?,
            ),
            None => None,
        };
        let web = match settings.web_addr {
            Some(w) => Some(
                tokio::net::TcpListener::bind(w)
                    .await
                    .map_err(|e| CliError::Flag(format!("--web-addr {w}: {e}")))?,
            ),
            None => None,
        };
        if settings.web_addr.is_some_and(|w| !w.ip().is_loopback()) {
            tracing::warn!(web_addr = ?settings.web_addr, "the web view listens beyond loopback: it has no authentication, anyone who can reach it sees every episode");
        }
        if !settings.addr.ip().is_loopback() && settings.config.auth_token.is_none() {
            tracing::warn!(addr = %settings.addr, "listening beyond loopback without --auth-token-file: anyone who can reach it can use it");
        }
        // The gRPC service and the web view over the same episodes.
        let service = Service::new(settings.config);
        if let Some(listener) = web {
            let web_addr = listener
                .local_addr()
                .map_err(|e| CliError::Flag(format!("--web-addr: {e}")))?;
            let state = WebState {
                table: service.table(),
                draining: service.draining(),
            };
            tokio::spawn(async move {
                if let Err(e) = web::serve_web(listener, state).await {
                    tracing::error!(error = %e, "web view failed");
                }
            });
            tracing::info!(%web_addr, "web view on http://{web_addr}/");
        }
        service
            .run(listener, metrics, async {
                let _ = stop.await;
            })
            .await?;
        Ok(())
    });
    // Blocking work still running after the drain (a slow render) is not waited for.
    runtime.shutdown_timeout(EXIT_GRACE);
    served
}

/// Threads of the blocking pool per core.
const BLOCKING_THREADS_PER_CORE: usize = 4;

/// How long the process may take to exit after the drain timeout has passed.
const EXIT_GRACE: Duration = Duration::from_secs(2);

/// Watches for SIGINT and SIGTERM on a thread of its own, with a runtime of its own, so that a
/// signal is seen however busy the server's threads are. The receiver completes on the first
/// signal; the process then has the drain timeout and [`EXIT_GRACE`] to end, and is ended
/// (exit status 1) if it has not.
fn watch_signals(drain_timeout: Duration) -> Result<tokio::sync::oneshot::Receiver<()>, CliError> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    let signals = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| CliError::Flag(format!("cannot start the signal watcher: {e}")))?;
    std::thread::Builder::new()
        .name("explorer-signals".into())
        .spawn(move || {
            signals.block_on(service::shutdown_signal());
            let _ = tx.send(());
            std::thread::sleep(drain_timeout + EXIT_GRACE);
            eprintln!(
                "explorer-server: the drain did not end within --drain-timeout {:.1} s and {:.1} s of grace; exiting",
                drain_timeout.as_secs_f64(),
                EXIT_GRACE.as_secs_f64()
            );
            std::process::exit(1);
        })
        .map_err(|e| CliError::Flag(format!("cannot start the signal watcher: {e}")))?;
    Ok(rx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Wrapper {
        #[command(flatten)]
        serve: ServeArgs,
    }

    fn settings(args: &[&str]) -> Result<ServeSettings, CliError> {
        let mut argv = vec!["serve"];
        argv.extend_from_slice(args);
        ServeSettings::try_from(Wrapper::try_parse_from(argv).expect("parses").serve)
    }

    #[test]
    fn defaults_are_loopback_with_the_documented_limits() {
        let s = settings(&[]).unwrap();
        assert_eq!(s.addr, "127.0.0.1:50051".parse().unwrap());
        assert_eq!(s.metrics_addr, None);
        assert_eq!(s.web_addr, None, "the web view is off by default");
        assert_eq!(s.config.limits.max_episodes, 1024);
        assert_eq!(s.config.limits.max_batch, 1024);
        assert_eq!(s.config.limits.idle_timeout, Some(Duration::from_secs(600)));
        assert!(s.config.tls.is_none() && s.config.auth_token.is_none());
    }

    #[test]
    fn flags_out_of_range_name_themselves() {
        for (args, flag) in [
            (&["--addr", "localhost"][..], "--addr"),
            (&["--max-episodes", "0"][..], "--max-episodes"),
            (&["--web-addr", "localhost:8080"][..], "--web-addr"),
            (&["--idle-timeout=-1"][..], "--idle-timeout"),
            (&["--idle-timeout", "NaN"][..], "--idle-timeout"),
            (&["--max-batch", "100000"][..], "--max-batch"),
            (
                &["--stream-window-bytes", "1000"][..],
                "--stream-window-bytes",
            ),
            (
                &[
                    "--stream-window-bytes",
                    "1048576",
                    "--connection-window-bytes",
                    "65535",
                ][..],
                "--connection-window-bytes",
            ),
            (
                &["--max-concurrent-streams", "0"][..],
                "--max-concurrent-streams",
            ),
            (&["--stream-queue", "0"][..], "--stream-queue"),
            (
                &["--auth-token-file", "/nonexistent/token"][..],
                "--auth-token-file",
            ),
        ] {
            let e = settings(args).unwrap_err().to_string();
            assert!(e.starts_with(flag), "{args:?}: {e}");
        }
        assert_eq!(
            settings(&["--idle-timeout", "0"])
                .unwrap()
                .config
                .limits
                .idle_timeout,
            None
        );
    }

    #[test]
    fn the_token_file_is_trimmed() {
        let path = std::env::temp_dir().join(format!("explorer-token-{}", std::process::id()));
        std::fs::write(&path, "  s3cret\n").unwrap();
        let s = settings(&["--auth-token-file", path.to_str().unwrap()]).unwrap();
        assert_eq!(s.config.auth_token.as_deref(), Some("s3cret"));
        std::fs::write(&path, "\n").unwrap();
        assert!(settings(&["--auth-token-file", path.to_str().unwrap()]).is_err());
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn a_token_keeps_the_unauthenticated_web_view_off_unless_asked() {
        let path = std::env::temp_dir().join(format!("explorer-web-token-{}", std::process::id()));
        std::fs::write(&path, "s3cret").unwrap();
        let token = path.to_str().unwrap();
        let e = settings(&["--auth-token-file", token, "--web-addr", "127.0.0.1:8080"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--web-without-auth"), "{e}");
        let s = settings(&[
            "--auth-token-file",
            token,
            "--web-addr",
            "127.0.0.1:8080",
            "--web-without-auth",
        ])
        .unwrap();
        assert!(s.web_addr.is_some() && s.config.auth_token.is_some());
        assert!(
            settings(&["--web-addr", "127.0.0.1:8080"]).is_ok(),
            "no token, no flag needed"
        );
        let _ = std::fs::remove_file(path);
    }
}
