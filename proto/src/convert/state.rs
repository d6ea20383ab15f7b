//! An episode on the wire: its current observation and info (as after a reset, and as
//! Observe returns them), its full truth (GetState), and the specs of its tensors.

use explorer_model::{Entity, Episode, MapPoint, TensorSpec};
use prost::Message;

use super::observation::{info, observation, StepDetail};
use crate::v1 as pb;

/// The current observation and info of an episode, in `detail`.
pub fn current(episode: &Episode, detail: StepDetail) -> (pb::Observation, pb::StepInfo) {
    (
        observation(&episode.observation(), detail),
        info(&episode.info(), episode.seed(), detail),
    )
}

/// The current state of an episode as a reset reports it, in `detail`.
pub fn reset_result(episode: &Episode, detail: StepDetail) -> pb::ResetResult {
    let (observation, info) = current(episode, detail);
    pb::ResetResult {
        observation: Some(observation),
        info: Some(info),
    }
}

impl From<&Entity> for pb::EntityState {
    fn from(e: &Entity) -> pb::EntityState {
        let k = &e.kinematics;
        pb::EntityState {
            kind: pb::EntityKind::from(e.kind) as i32,
            position: Some(MapPoint::from_world(&k.position).into()),
            world_position: Some((&k.position).into()),
            velocity: Some((&k.velocity).into()),
            heading: Some((&k.heading).into()),
            body_radius: e.body.radius,
            body_height: e.body.height,
            body_axis: Some((&e.axis()).into()),
            radar: e.radar.as_ref().map(|r| pb::RadarState {
                rho_max: r.rho_max,
                target: u32::try_from(r.target).unwrap_or(u32::MAX),
                detected: r.detected,
                track: r.track.map(|t| pb::RadarTrack {
                    zeta: t.zeta,
                    index: t.index,
                    misses: t.misses,
                }),
                detection_steps: r.detection_steps,
            }),
        }
    }
}

/// The full truth of an episode's world.
impl From<&Episode> for pb::GetStateResponse {
    fn from(episode: &Episode) -> pb::GetStateResponse {
        pb::GetStateResponse {
            entities: episode
                .entities()
                .iter()
                .map(pb::EntityState::from)
                .collect(),
            step: episode.steps(),
            outcome: pb::Outcome::from(episode.outcome()) as i32,
            info: Some(info(&episode.info(), episode.seed(), StepDetail::Full)),
        }
    }
}

impl From<TensorSpec> for pb::TensorSpec {
    fn from(s: TensorSpec) -> pb::TensorSpec {
        pb::TensorSpec {
            name: s.name.into(),
            shape: s.shape,
            dtype: pb::DType::DtypeFloat64 as i32,
            min: s.min,
            max: s.max,
            element_names: s.element_names.into_iter().map(String::from).collect(),
            description: s.description.into(),
        }
    }
}

/// 64-bit FNV-1a of the encoded observation and action specs, as 16 hex digits.
pub fn spec_hash(observation: &pb::TensorSpec, action: &pb::TensorSpec) -> String {
    let mut bytes = observation.encode_to_vec();
    bytes.extend(action.encode_to_vec());
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("{hash:016x}")
}

/// The model's two specs on the wire, and their hash, computed once.
#[derive(Debug, Clone)]
pub struct Specs {
    /// The observation spec.
    pub observation: pb::TensorSpec,
    /// The action spec.
    pub action: pb::TensorSpec,
    /// Their hash.
    pub hash: String,
}

impl Default for Specs {
    fn default() -> Self {
        let observation = explorer_model::observation_spec().into();
        let action = explorer_model::action_spec().into();
        let hash = spec_hash(&observation, &action);
        Specs {
            observation,
            action,
            hash,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use explorer_model::Params;

    #[test]
    fn hash_is_stable_and_sensitive() {
        let s = Specs::default();
        assert_eq!(s.hash, Specs::default().hash);
        assert_eq!(s.hash.len(), 16);
        let mut other: pb::TensorSpec = explorer_model::action_spec().into();
        other.max[0] = 2.0;
        assert_ne!(s.hash, spec_hash(&s.observation, &other));
    }

    #[test]
    fn a_reset_and_the_full_state_agree() {
        let episode = Episode::new(Params::default(), 3).unwrap();
        let reset = reset_result(&episode, StepDetail::Full);
        let state = pb::GetStateResponse::from(&episode);
        assert_eq!(state.entities.len(), 2);
        assert_eq!(reset.info, state.info);
        assert_eq!(
            reset.observation.unwrap().position,
            state.entities[0].position
        );
    }
}
