//! The one place where the wire meets the model: `From` and `TryFrom` between the
//! `explorer.v1` messages and the types of `explorer_model`. The server encodes its replies
//! and decodes its requests here, and the agent decodes the server's replies here, so both
//! sides of the protocol read it the same way.
//!
//! - `error`: [`WireError`], the one error of this layer (the field path and what is allowed).
//! - `enums`: every protocol enum against its model value ([`WireEnum`]).
//! - `params`: the 25 parameters (listed once) and CreateEpisode's request.
//! - `action`: an action from its wire form.
//! - `observation`: observations, truth, step info and transitions, both ways.
//! - `state`: an episode's current state, its full truth (GetState) and its specs.
//! - `columns`: a StepBatch's results as columns (`RESULT_DETAIL_COLUMNS`).

mod action;
mod columns;
mod enums;
mod error;
mod observation;
mod params;
mod state;

pub use action::{parse_action, parse_packed_actions};
pub use columns::{ColumnsBuilder, Row};
pub use enums::{from_wire, Detail, WireEnum};
pub use error::WireError;
pub use observation::{decode_observation, observation_vector, step_result, StepDetail};
pub use params::{EpisodeRequest, PARAMETER_NAMES};
pub use state::{current, reset_result, spec_hash, Specs};
