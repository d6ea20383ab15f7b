//! What an agent sees, on the wire: the observation (Eq. 20 vector and structured fields),
//! the privileged truth, the per-step info and a whole transition. Model to wire is `From`;
//! wire to model is `TryFrom`, checking every value an agent will compute with (the agent
//! reads the server's replies through it).

use explorer_model::{
    MapPoint, Observation, RewardTerms, StepInfo, StepResult, TrackObservation, Truth, Vec3,
    OBSERVATION_LEN,
};

use super::error::finite;
use super::WireError;
use crate::v1 as pb;

/// How much of a transition a reply carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepDetail {
    /// Every field.
    Full,
    /// `RESULT_DETAIL_VECTOR`: the vector, the flag, the reward and the info's counters;
    /// no structured observation, reward terms, rule set or sampling mode.
    Lean,
}

impl From<&Vec3> for pb::Vec3 {
    fn from(v: &Vec3) -> pb::Vec3 {
        pb::Vec3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<[f64; 3]> for pb::Vec3 {
    fn from(v: [f64; 3]) -> pb::Vec3 {
        pb::Vec3 {
            x: v[0],
            y: v[1],
            z: v[2],
        }
    }
}

impl From<MapPoint> for pb::MapPoint {
    fn from(p: MapPoint) -> pb::MapPoint {
        pb::MapPoint {
            x: p.x,
            y: p.y,
            h: p.h,
        }
    }
}

fn displacement(d: [f64; 3]) -> pb::MapDisplacement {
    pb::MapDisplacement {
        dx: d[0],
        dy: d[1],
        dh: d[2],
    }
}

impl From<&Observation> for pb::Observation {
    fn from(o: &Observation) -> pb::Observation {
        pb::Observation {
            vector: o.to_vector().to_vec(),
            position: Some(o.position.into()),
            velocity: Some(o.velocity.into()),
            target_tracked: o.target_tracked(),
            track: o.track.map(|t| pb::TrackObservation {
                displacement: Some(displacement(t.displacement)),
                relative_velocity: Some(t.relative_velocity.into()),
                zeta: t.zeta,
            }),
        }
    }
}

impl From<&Truth> for pb::Truth {
    fn from(t: &Truth) -> pb::Truth {
        pb::Truth {
            displacement: Some(displacement(t.displacement)),
            line_of_sight: Some(t.line_of_sight.into()),
            distance: t.distance,
            behaviour_angle: (!t.behaviour_angle.is_nan()).then_some(t.behaviour_angle),
        }
    }
}

impl From<&RewardTerms> for pb::RewardTerms {
    fn from(r: &RewardTerms) -> pb::RewardTerms {
        pb::RewardTerms {
            boundary: r.boundary,
            tracking: r.tracking,
            sacrifice: r.sacrifice,
        }
    }
}

/// The observation in `detail`: the lean form keeps the vector and the flag only.
pub(crate) fn observation(o: &Observation, detail: StepDetail) -> pb::Observation {
    match detail {
        StepDetail::Full => o.into(),
        StepDetail::Lean => pb::Observation {
            vector: o.to_vector().to_vec(),
            target_tracked: o.target_tracked(),
            ..Default::default()
        },
    }
}

/// Per-step info in `detail`; `seed` is the episode's seed in force.
pub(crate) fn info(i: &StepInfo, seed: u64, detail: StepDetail) -> pb::StepInfo {
    let lean = pb::StepInfo {
        step: i.step,
        outcome: pb::Outcome::from(i.outcome) as i32,
        detected: i.detected,
        detection_steps: i.detection_steps,
        collided: i.collided,
        seed,
        truth: i.truth.as_ref().map(pb::Truth::from),
        ..Default::default()
    };
    match detail {
        StepDetail::Lean => lean,
        StepDetail::Full => pb::StepInfo {
            reward_terms: Some((&i.reward_terms).into()),
            rule_set: pb::RuleSet::from(i.rules) as i32,
            collision_sampling: pb::CollisionSampling::from(i.collision_sampling) as i32,
            ..lean
        },
    }
}

/// A transition in `detail`; `seed` is the episode's seed in force.
pub fn step_result(r: &StepResult, seed: u64, detail: StepDetail) -> pb::StepResult {
    pb::StepResult {
        observation: Some(observation(&r.observation, detail)),
        reward: r.reward,
        terminated: r.terminated,
        truncated: r.truncated,
        outcome: pb::Outcome::from(r.info.outcome) as i32,
        info: Some(info(&r.info, seed, detail)),
    }
}

fn vec3(v: Option<&pb::Vec3>, field: &str) -> Result<[f64; 3], WireError> {
    let v = v.ok_or_else(|| WireError::invalid(field, "is missing"))?;
    Ok([
        finite(v.x, &format!("{field}.x"))?,
        finite(v.y, &format!("{field}.y"))?,
        finite(v.z, &format!("{field}.z"))?,
    ])
}

fn map_displacement(d: Option<&pb::MapDisplacement>, field: &str) -> Result<[f64; 3], WireError> {
    let d = d.ok_or_else(|| WireError::invalid(field, "is missing"))?;
    Ok([
        finite(d.dx, &format!("{field}.dx"))?,
        finite(d.dy, &format!("{field}.dy"))?,
        finite(d.dh, &format!("{field}.dh"))?,
    ])
}

/// The Eq. 20 vector of an observation: exactly [`OBSERVATION_LEN`] finite values.
pub fn observation_vector(o: &pb::Observation) -> Result<[f64; OBSERVATION_LEN], WireError> {
    let vector: [f64; OBSERVATION_LEN] = o.vector.as_slice().try_into().map_err(|_| {
        WireError::invalid(
            "observation.vector",
            format!(
                "has {} values: allowed exactly {OBSERVATION_LEN}",
                o.vector.len()
            ),
        )
    })?;
    for (i, &v) in vector.iter().enumerate() {
        finite(v, &format!("observation.vector[{i}]"))?;
    }
    Ok(vector)
}

/// The structured observation of a full reply. `v_max` is the episode's V_max, which the wire
/// carries in the episode's parameters, not in each observation (so this is a function, not a
/// `TryFrom`).
pub fn decode_observation(o: &pb::Observation, v_max: f64) -> Result<Observation, WireError> {
    let p = o.position.as_ref().ok_or_else(|| {
        WireError::invalid(
            "observation.position",
            "is missing: allowed only in a full reply (RESULT_DETAIL_FULL)",
        )
    })?;
    let track = match (&o.track, o.target_tracked) {
        (Some(t), true) => Some(TrackObservation {
            displacement: map_displacement(
                t.displacement.as_ref(),
                "observation.track.displacement",
            )?,
            relative_velocity: vec3(
                t.relative_velocity.as_ref(),
                "observation.track.relative_velocity",
            )?,
            zeta: finite(t.zeta, "observation.track.zeta")?,
        }),
        (None, false) => None,
        _ => {
            return Err(WireError::invalid(
                "observation.track",
                format!(
                    "disagrees with target_tracked = {}: allowed a track exactly when the target is tracked",
                    o.target_tracked
                ),
            ))
        }
    };
    Ok(Observation {
        position: MapPoint {
            x: finite(p.x, "observation.position.x")?,
            y: finite(p.y, "observation.position.y")?,
            h: finite(p.h, "observation.position.h")?,
        },
        velocity: vec3(o.velocity.as_ref(), "observation.velocity")?,
        track,
        v_max,
    })
}

impl TryFrom<&pb::Truth> for Truth {
    type Error = WireError;

    fn try_from(t: &pb::Truth) -> Result<Truth, WireError> {
        Ok(Truth {
            displacement: map_displacement(t.displacement.as_ref(), "info.truth.displacement")?,
            line_of_sight: vec3(t.line_of_sight.as_ref(), "info.truth.line_of_sight")?,
            distance: finite(t.distance, "info.truth.distance")?,
            behaviour_angle: t.behaviour_angle.unwrap_or(f64::NAN),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use explorer_model::{Episode, Params};

    fn privileged(seed: u64) -> Episode {
        let params = Params {
            privileged_info: true,
            ..Params::default()
        };
        Episode::new(params, seed).unwrap()
    }

    #[test]
    fn observations_and_truth_come_back_as_they_went() {
        let mut episode = privileged(11);
        for _ in 0..40 {
            let r = episode.step([0.4, 0.1]).unwrap();
            let wire = step_result(&r, episode.seed(), StepDetail::Full);
            let o = wire.observation.as_ref().unwrap();
            let back = decode_observation(o, episode.params().v_max).unwrap();
            assert_eq!(back, r.observation);
            assert_eq!(observation_vector(o).unwrap(), r.observation.to_vector());
            let truth = Truth::try_from(wire.info.as_ref().unwrap().truth.as_ref().unwrap());
            let (got, want) = (truth.unwrap(), r.info.truth.unwrap());
            assert_eq!(got.displacement, want.displacement);
            assert_eq!(got.distance.to_bits(), want.distance.to_bits());
        }
    }

    #[test]
    fn the_lean_form_keeps_the_vector_and_the_counters() {
        let mut episode = privileged(12);
        let r = episode.step([0.0, 0.0]).unwrap();
        let lean = step_result(&r, 12, StepDetail::Lean);
        let full = step_result(&r, 12, StepDetail::Full);
        let (o, i) = (lean.observation.unwrap(), lean.info.unwrap());
        assert_eq!(o.vector, full.observation.unwrap().vector);
        assert!(o.position.is_none() && o.track.is_none() && i.reward_terms.is_none());
        assert_eq!((i.rule_set, i.collision_sampling), (0, 0));
        assert_eq!((i.step, i.seed), (1, 12));
        assert!(i.truth.is_some(), "truth is kept in the lean form");
    }

    #[test]
    fn malformed_observations_name_the_field() {
        let mut o = pb::Observation::from(&privileged(1).observation());
        o.vector.pop();
        let e = observation_vector(&o).unwrap_err();
        assert!(e.to_string().contains("observation.vector"), "{e}");
        let mut o = pb::Observation::from(&privileged(1).observation());
        o.target_tracked = !o.target_tracked;
        let e = decode_observation(&o, 0.3).unwrap_err();
        assert!(e.to_string().contains("observation.track"), "{e}");
        let mut o = pb::Observation::from(&privileged(1).observation());
        o.position.as_mut().unwrap().h = f64::NAN;
        let e = decode_observation(&o, 0.3).unwrap_err();
        assert!(e.to_string().contains("observation.position.h"), "{e}");
    }
}
