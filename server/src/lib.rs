//! Explorer: the authoritative simulation of UCAV target search in cognitive electronic
//! warfare (the game Explorer on the vCEW framework), and the server that owns its episodes.
//!
//! - [`cli`]: the `explorer-server` command line.
//! - [`render`]: frames of the paper's Fig. 1 layout, as PNG and animated GIF.
//! - [`service`]: the `explorer.v1` gRPC service and server.
//! - [`web`]: the live web view of the episodes (`serve --web-addr`).

/// The allocator of the `explorer-server` binary (and of the gRPC bench, which measures it):
/// mimalloc. A StepBatch decodes, allocates and frees a few small objects per item on the
/// server and on a Rust client; with glibc's malloc that was ~17 % of the CPU of a
/// StepBatch(256), and mimalloc cut the CPU per env-step by about a fifth (README, benchmarks).
pub use mimalloc::MiMalloc as Allocator;

pub mod cli;
pub mod render;
pub mod service;
pub mod web;
