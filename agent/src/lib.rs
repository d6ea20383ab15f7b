//! The learning agent of docs/agent.md: the paper's DDPG (Sec. IV-A) acting on the belief of a
//! variational model (Sec. IV-B), on tch (libtorch), trained and evaluated through
//! explorer-server over gRPC only.
//!
//! - [`config`]: every hyper-parameter, the `paper` and `tuned` presets.
//! - [`time_scale`]: time scales in seconds of flight, converted with a level's τ.
//! - [`optim`], [`gaussian`], [`mlp`]: the building blocks (AdaDelta and Adam on tensors).
//! - [`belief`]: generative model, recognition LSTM, ELBO, sequence memory, online filter.
//! - [`ddpg`], [`dense`], [`replay`], [`noise`]: the actor-critic (its networks computed in
//!   Rust memory; [`simd`] runs their loops at the CPU's widest vector width).
//! - [`coverage`]: the search memory (what the own radar has swept) and its intrinsic reward.
//! - [`agent`], [`checkpoint`]: the agent as one value, atomic files and checkpoints.
//! - [`selection`]: checkpoint selection on validation seeds.
//! - [`env`](mod@env): the gRPC side (StepBatch over many episodes, wire → percept conversion, seeds).
//! - [`train`], [`eval`], [`report`], [`metrics`], [`interval`], [`cli`]: the commands.

pub mod agent;
pub mod belief;
pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod coverage;
pub mod ddpg;
pub mod dense;
pub mod env;
pub mod eval;
pub mod gaussian;
pub mod interval;
pub mod metrics;
pub mod mlp;
pub mod noise;
pub mod optim;
pub mod png_file;
pub mod replay;
pub mod report;
pub mod selection;
pub mod simd;
pub mod tensor_ring;
pub mod time_scale;
pub mod train;
