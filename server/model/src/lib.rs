//! The authoritative Explorer model (docs/model.md), equation by equation. It knows nothing of
//! tokio, tonic or protobuf: the service converts at its edge.

mod batch;
mod collision;
mod entity;
mod episode;
mod error;
mod geometry;
mod maneuver;
mod observation;
mod paper_metrics;
mod params;
mod pdps;
pub mod policy;
mod radar;
mod reward;
mod rollout;
mod seed;
mod spec;

pub use batch::{step_batch, AutoReset, BatchError, ItemStep};
pub use collision::{bodies_collide, centre_to_surface, closest_point_on_segment};
pub use entity::{AxisMode, Entity, EntityKind, Kinematics, Mobility, Radar, Signature};
pub use episode::{
    Episode, Outcome, StepInfo, StepResult, ATTACKER, DEFENDER, REGION_TOLERANCE, SPAWN_TRIES,
};
pub use error::SimError;
pub use geometry::{
    altitude, angle_between, direction, segment_hits_earth, MapPoint, Vec3, DEPTH, EARTH_RADIUS,
    HALF_WIDTH, H_MAX, H_MIN, WIDTH,
};
pub use maneuver::{
    action_direction, clip_to_region, direction_to_action, integrate_position, maneuver,
    max_acceleration_along, speed_bound, AirborneFrame, ClippedFaces, Maneuver,
};
pub use observation::{Observation, TrackObservation, Truth, OBSERVATION_LEN};
pub use paper_metrics::{
    curve_window, mar_window, windowed_means, Aggregate, EpisodeRecorder, EpisodeSummary,
};
pub use params::{
    CollisionSampling, Cylinder, Level, Params, RuleSet, CODE_STATION_BODY, CODE_UCAV_BODY,
    MIN_SPAWN_DIAGONAL, PHYSICS_MAX, TABLE1_BODY, TAU_MAX,
};
pub use pdps::{
    measure, unit_vector, update_track, Measurement, PdpsParams, Track, UNIT_VECTOR_TRIES,
};
pub use radar::{detection_range, detects, radar_cross_section, sees};
pub use reward::{boundary_penalty, reward, tracking_reward, RewardTerms, SACRIFICE_REWARD};
pub use rollout::{
    episode_seed, play_baseline, play_baseline_with, play_episode, play_episode_with, policy_seed,
};
pub use seed::{
    derive_seed, generator_state_is_valid, rng_from_seed, splitmix64, EpisodeRng, DRAW_BUDGET,
};
pub use spec::{action_spec, observation_spec, TensorSpec, ACTION_LEN};
