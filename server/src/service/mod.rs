//! The gRPC layer: `explorer.v1` over tonic. It converts at its edge and calls the model in
//! [`crate::sim`], which knows nothing of it.
//!
//! - `explorer`: the service and its thin handlers.
//! - `convert`: requests into model inputs (`TryFrom`), model outputs into messages.
//! - `status`: the one mapping of every failure to its gRPC status.
//! - `registry`: the episode table (ids, cap, per-episode locks, idle eviction).
//! - `batch`, `columns` and `stream`: StepBatch across cores, its column-wise reply; the
//!   bidirectional stream.
//! - `spec`: observation and action specs and their hash.
//! - `auth`, `metrics`, `oversize`, `server`: bearer tokens, Prometheus, the status of
//!   oversized messages, and the assembled server.

mod auth;
mod batch;
mod columns;
mod convert;
mod explorer;
mod metrics;
mod oversize;
mod registry;
mod server;
mod spec;
mod status;
mod stream;

pub use auth::BearerAuth;
pub use batch::{AutoReset, PARALLEL_MIN};
pub use convert::{parse_action, EpisodeRequest, ACTION_LEN};
pub use explorer::{ExplorerService, Limits, Shared};
pub use metrics::{code_name, Metrics, METHODS};
pub use registry::{EpisodeGuard, Listed, Registry, Slot, TRAIL_CAP};
pub use server::{run, run_with_web, shutdown_signal, ServeError, ServerConfig, TlsPem};
pub use spec::{action_spec, observation_spec, spec_hash, Specs};
pub use status::ServiceError;
