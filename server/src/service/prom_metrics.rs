//! Prometheus metrics: environment steps, call latency, active episodes and errors by code,
//! and the HTTP endpoint (`GET /metrics`) that serves them when `--metrics-addr` is given.

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use prometheus_client::encoding::text::encode;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::Registry;
use tonic::Code;

/// Label set of one method.
type MethodLabel = [(&'static str, &'static str); 1];
/// Label set of one method and status code.
type ErrorLabel = [(&'static str, &'static str); 2];

/// The RPC methods of `explorer.v1.Explorer`, as labelled (in the proto's order; the
/// reflection test checks the list against the served descriptor).
pub const METHODS: [&str; 13] = [
    "GetServerInfo",
    "CreateEpisode",
    "Reset",
    "Step",
    "Observe",
    "StepBatch",
    "StreamSteps",
    "Snapshot",
    "Restore",
    "GetState",
    "CloseEpisode",
    "ListEpisodes",
    "Render",
];

fn latency_histogram() -> Histogram {
    // 5 µs … about 2.6 s.
    Histogram::new(exponential_buckets(5e-6, 2.0, 20))
}

/// Every metric of the server.
#[derive(Debug)]
pub struct PromMetrics {
    registry: Registry,
    steps: Family<MethodLabel, Counter>,
    latency: Family<MethodLabel, Histogram, fn() -> Histogram>,
    errors: Family<ErrorLabel, Counter>,
    active: Gauge,
    evicted: Counter,
}

impl Default for PromMetrics {
    fn default() -> Self {
        PromMetrics::new()
    }
}

impl PromMetrics {
    /// Registers every metric under the `explorer` prefix.
    pub fn new() -> PromMetrics {
        let mut registry = Registry::with_prefix("explorer");
        let steps = Family::<MethodLabel, Counter>::default();
        let latency = Family::<MethodLabel, Histogram, fn() -> Histogram>::new_with_constructor(
            latency_histogram,
        );
        let errors = Family::<ErrorLabel, Counter>::default();
        let active = Gauge::default();
        let evicted = Counter::default();
        registry.register(
            "env_steps",
            "Environment steps taken, by the method that took them",
            steps.clone(),
        );
        registry.register(
            "rpc_duration_seconds",
            "Server-side duration of each call (each request of a stream), by method",
            latency.clone(),
        );
        registry.register(
            "rpc_errors",
            "Calls that failed, by method and gRPC status code",
            errors.clone(),
        );
        registry.register("active_episodes", "Episodes held now", active.clone());
        registry.register(
            "evicted_episodes",
            "Episodes evicted after being idle",
            evicted.clone(),
        );
        // Create the per-method series up front so that they are exported (as 0) at once.
        for method in METHODS {
            let _ = latency.get_or_create(&[("method", method)]);
        }
        PromMetrics {
            registry,
            steps,
            latency,
            errors,
            active,
            evicted,
        }
    }

    /// Records one call of `method` that took `elapsed` and ended with `code`.
    pub fn record_call(&self, method: &'static str, elapsed: Duration, code: Code) {
        self.latency
            .get_or_create(&[("method", method)])
            .observe(elapsed.as_secs_f64());
        if code != Code::Ok {
            self.errors
                .get_or_create(&[("method", method), ("code", code_name(code))])
                .inc();
        }
    }

    /// Records `n` environment steps taken by `method`.
    pub fn record_steps(&self, method: &'static str, n: u64) {
        if n > 0 {
            self.steps.get_or_create(&[("method", method)]).inc_by(n);
        }
    }

    /// Sets the number of held episodes.
    pub fn set_active(&self, n: usize) {
        self.active.set(i64::try_from(n).unwrap_or(i64::MAX));
    }

    /// Counts evicted episodes.
    pub fn record_evicted(&self, n: usize) {
        self.evicted.inc_by(n as u64);
    }

    /// The metrics in Prometheus' text format.
    pub fn render(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = encode(&mut out, &self.registry);
        out
    }
}

/// The canonical upper-snake name of a status code, as gRPC writes it.
pub fn code_name(code: Code) -> &'static str {
    match code {
        Code::Ok => "OK",
        Code::Cancelled => "CANCELLED",
        Code::Unknown => "UNKNOWN",
        Code::InvalidArgument => "INVALID_ARGUMENT",
        Code::DeadlineExceeded => "DEADLINE_EXCEEDED",
        Code::NotFound => "NOT_FOUND",
        Code::AlreadyExists => "ALREADY_EXISTS",
        Code::PermissionDenied => "PERMISSION_DENIED",
        Code::ResourceExhausted => "RESOURCE_EXHAUSTED",
        Code::FailedPrecondition => "FAILED_PRECONDITION",
        Code::Aborted => "ABORTED",
        Code::OutOfRange => "OUT_OF_RANGE",
        Code::Unimplemented => "UNIMPLEMENTED",
        Code::Internal => "INTERNAL",
        Code::Unavailable => "UNAVAILABLE",
        Code::DataLoss => "DATA_LOSS",
        Code::Unauthenticated => "UNAUTHENTICATED",
    }
}

/// Serves `GET /metrics` on `listener` until `shutdown` completes.
pub async fn serve_metrics(
    listener: tokio::net::TcpListener,
    metrics: Arc<PromMetrics>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    use axum::http::header::CONTENT_TYPE;
    use axum::routing::get;
    let app = axum::Router::new().route(
        "/metrics",
        get(move || {
            let metrics = Arc::clone(&metrics);
            async move {
                (
                    [(
                        CONTENT_TYPE,
                        "application/openmetrics-text; version=1.0.0; charset=utf-8",
                    )],
                    metrics.render(),
                )
            }
        }),
    );
    axum::serve(listener, app)
        .with_graceful_shutdown(shutdown)
        .await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_counts() {
        let m = PromMetrics::new();
        m.record_steps("Step", 3);
        m.record_call("Step", Duration::from_micros(40), Code::Ok);
        m.record_call("Step", Duration::from_micros(40), Code::NotFound);
        m.set_active(2);
        let text = m.render();
        assert!(
            text.contains("explorer_env_steps_total{method=\"Step\"} 3"),
            "{text}"
        );
        assert!(
            text.contains("explorer_rpc_errors_total{method=\"Step\",code=\"NOT_FOUND\"} 1"),
            "{text}"
        );
        assert!(text.contains("explorer_active_episodes 2"), "{text}");
        assert!(
            text.contains("explorer_rpc_duration_seconds_count{method=\"Step\"} 2"),
            "{text}"
        );
    }
}
