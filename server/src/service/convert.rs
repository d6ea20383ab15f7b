//! Conversions at the service's edge: requests into validated model inputs
//! (`TryFrom<proto>` with [`ServiceError`] as the error) and model outputs into messages.

use explorer_proto::v1 as pb;

use super::status::ServiceError;
use crate::sim::{
    CollisionSampling, Cylinder, Entity, EntityKind, Episode, Level, MapPoint, Observation,
    Outcome, Params, RewardTerms, RuleSet, StepInfo, StepResult, Truth, Vec3,
};

/// Length of an action (azimuth, elevation).
pub const ACTION_LEN: usize = 2;

/// A validated action: exactly two finite values. `field` is the request path of the action
/// (`action`, `items[4].action`, …) for the error.
pub fn parse_action(values: &[f64], field: &str) -> Result<[f64; ACTION_LEN], ServiceError> {
    parse_action_at(values, || field.to_owned())
}

/// [`parse_action`] with the field's path built only on error (for batches, where building
/// it for every item would cost more than the check).
pub fn parse_action_at(
    values: &[f64],
    field: impl Fn() -> String,
) -> Result<[f64; ACTION_LEN], ServiceError> {
    let action: [f64; ACTION_LEN] = values.try_into().map_err(|_| {
        ServiceError::invalid(
            field(),
            format!(
                "has {} values: allowed exactly {ACTION_LEN} (azimuth, elevation), each a finite number in [-1, 1] (out-of-range values are clipped)",
                values.len()
            ),
        )
    })?;
    for (index, value) in action.iter().enumerate() {
        if !value.is_finite() {
            return Err(ServiceError::invalid(
                format!("{}[{index}]", field()),
                format!("is {value}: allowed a finite number (clipped to [-1, 1])"),
            ));
        }
    }
    Ok(action)
}

/// A validated CreateEpisode: the parameters and the seed (absent: the server draws one).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRequest {
    /// The resolved, validated parameters.
    pub params: Params,
    /// The seed asked for.
    pub seed: Option<u64>,
}

impl TryFrom<pb::CreateEpisodeRequest> for EpisodeRequest {
    type Error = ServiceError;

    fn try_from(r: pb::CreateEpisodeRequest) -> Result<Self, ServiceError> {
        let rules = rule_set_from_proto(r.rule_set, "rule_set")?;
        let mut params = match &r.timing {
            None => Params::for_level(Level::D0, rules),
            Some(pb::create_episode_request::Timing::Level(level)) => {
                Params::for_level(level_from_proto(*level)?, rules)
            }
            Some(pb::create_episode_request::Timing::Custom(custom)) => {
                let mut p = Params::for_level(Level::D0, rules);
                p.tau = custom.tau;
                p.step_limit = custom.step_limit;
                p
            }
        };
        params.privileged_info = r.privileged_info;
        let overrides = r.overrides.unwrap_or_default();
        apply_overrides(&mut params, &overrides)?;
        if let Err(error) = params.validate() {
            let field = validation_path(&error, &overrides, r.timing.as_ref());
            return Err(ServiceError::Sim { error, field });
        }
        Ok(EpisodeRequest {
            params,
            seed: r.seed,
        })
    }
}

/// The request path under which a parameter error is reported: `overrides` when the client
/// overrode the field, `custom` for a custom τ or step limit, otherwise the bare name (a
/// default that conflicts with another override, e.g. `zeta_min` above an overridden
/// `zeta_max`).
fn validation_path(
    error: &crate::sim::SimError,
    overrides: &pb::Parameters,
    timing: Option<&pb::create_episode_request::Timing>,
) -> Option<String> {
    use crate::sim::SimError;
    let leaf = match error {
        SimError::InvalidParameter { field, .. } => field.replace('.', "_"),
        SimError::TauBelowBound { .. } => "tau".to_owned(),
        _ => return None,
    };
    if overridden(overrides, &leaf) {
        Some("overrides".into())
    } else if matches!(timing, Some(pb::create_episode_request::Timing::Custom(_)))
        && (leaf == "tau" || leaf == "step_limit")
    {
        Some("custom".into())
    } else {
        None
    }
}

/// Whether `overrides` sets the protocol field `name`.
fn overridden(o: &pb::Parameters, name: &str) -> bool {
    match name {
        "tau" => o.tau.is_some(),
        "step_limit" => o.step_limit.is_some(),
        "v_max" => o.v_max.is_some(),
        "n_f" => o.n_f.is_some(),
        "n_q" => o.n_q.is_some(),
        "g" => o.g.is_some(),
        "xi_min" => o.xi_min.is_some(),
        "rho_max" => o.rho_max.is_some(),
        "tau_r" => o.tau_r.is_some(),
        "zeta_max" => o.zeta_max.is_some(),
        "zeta_min" => o.zeta_min.is_some(),
        "pdps_f" => o.pdps_f.is_some(),
        "pdps_k" => o.pdps_k.is_some(),
        "pdps_psi_std" => o.pdps_psi_std.is_some(),
        "track_max_misses" => o.track_max_misses.is_some(),
        "ucav_body_radius" => o.ucav_body_radius.is_some(),
        "ucav_body_height" => o.ucav_body_height.is_some(),
        "station_body_radius" => o.station_body_radius.is_some(),
        "station_body_height" => o.station_body_height.is_some(),
        "collision_sampling" => o.collision_sampling.is_some(),
        "located_after" => o.located_after.is_some(),
        "spawn_half_width" => o.spawn_half_width.is_some(),
        "spawn_h_min" => o.spawn_h_min.is_some(),
        "spawn_h_max" => o.spawn_h_max.is_some(),
        "min_separation" => o.min_separation.is_some(),
        _ => false,
    }
}

/// Writes every field present in `o` into `p`. Ranges are left to [`Params::validate`]; only
/// the enum, whose wire value may be anything, is checked here.
fn apply_overrides(p: &mut Params, o: &pb::Parameters) -> Result<(), ServiceError> {
    fn set<T: Copy>(target: &mut T, value: Option<T>) {
        if let Some(v) = value {
            *target = v;
        }
    }
    set(&mut p.tau, o.tau);
    set(&mut p.step_limit, o.step_limit);
    set(&mut p.v_max, o.v_max);
    set(&mut p.n_f, o.n_f);
    set(&mut p.n_q, o.n_q);
    set(&mut p.g, o.g);
    set(&mut p.xi_min, o.xi_min);
    set(&mut p.rho_max, o.rho_max);
    set(&mut p.tau_r, o.tau_r);
    set(&mut p.zeta_max, o.zeta_max);
    set(&mut p.zeta_min, o.zeta_min);
    set(&mut p.pdps_f, o.pdps_f);
    set(&mut p.pdps_k, o.pdps_k);
    set(&mut p.pdps_psi_std, o.pdps_psi_std);
    set(&mut p.track_max_misses, o.track_max_misses);
    set(&mut p.ucav_body.radius, o.ucav_body_radius);
    set(&mut p.ucav_body.height, o.ucav_body_height);
    set(&mut p.station_body.radius, o.station_body_radius);
    set(&mut p.station_body.height, o.station_body_height);
    set(&mut p.located_after, o.located_after);
    set(&mut p.spawn_half_width, o.spawn_half_width);
    set(&mut p.spawn_h_min, o.spawn_h_min);
    set(&mut p.spawn_h_max, o.spawn_h_max);
    set(&mut p.min_separation, o.min_separation);
    if let Some(value) = o.collision_sampling {
        p.collision_sampling = match pb::CollisionSampling::try_from(value) {
            Ok(pb::CollisionSampling::Discrete) => CollisionSampling::Discrete,
            Ok(pb::CollisionSampling::Swept) => CollisionSampling::Swept,
            _ => {
                return Err(ServiceError::invalid(
                    "overrides.collision_sampling",
                    format!("is {value}: allowed COLLISION_SAMPLING_DISCRETE (1) or COLLISION_SAMPLING_SWEPT (2)"),
                ))
            }
        };
    }
    Ok(())
}

/// A level from its wire value (UNSPECIFIED is D0).
pub fn level_from_proto(value: i32) -> Result<Level, ServiceError> {
    match pb::Level::try_from(value) {
        Ok(pb::Level::Unspecified | pb::Level::D0) => Ok(Level::D0),
        Ok(pb::Level::D1) => Ok(Level::D1),
        Ok(pb::Level::D2) => Ok(Level::D2),
        Ok(pb::Level::D3) => Ok(Level::D3),
        Err(_) => Err(ServiceError::invalid(
            "level",
            format!("is {value}: allowed LEVEL_UNSPECIFIED (0, = D0) or LEVEL_D0..LEVEL_D3 (1..4)"),
        )),
    }
}

/// A rule set from its wire value (UNSPECIFIED is `paper`).
pub fn rule_set_from_proto(value: i32, field: &str) -> Result<RuleSet, ServiceError> {
    match pb::RuleSet::try_from(value) {
        Ok(pb::RuleSet::Unspecified | pb::RuleSet::Paper) => Ok(RuleSet::Paper),
        Ok(pb::RuleSet::Physical) => Ok(RuleSet::Physical),
        Err(_) => Err(ServiceError::invalid(
            field,
            format!("is {value}: allowed RULE_SET_UNSPECIFIED (0, = paper), RULE_SET_PAPER (1) or RULE_SET_PHYSICAL (2)"),
        )),
    }
}

/// The wire value of a level.
pub fn level_to_proto(level: Level) -> pb::Level {
    match level {
        Level::D0 => pb::Level::D0,
        Level::D1 => pb::Level::D1,
        Level::D2 => pb::Level::D2,
        Level::D3 => pb::Level::D3,
    }
}

/// The wire value of a rule set.
pub fn rule_set_to_proto(rules: RuleSet) -> pb::RuleSet {
    match rules {
        RuleSet::Paper => pb::RuleSet::Paper,
        RuleSet::Physical => pb::RuleSet::Physical,
    }
}

/// The wire value of a collision sampling mode.
pub fn sampling_to_proto(mode: CollisionSampling) -> pb::CollisionSampling {
    match mode {
        CollisionSampling::Discrete => pb::CollisionSampling::Discrete,
        CollisionSampling::Swept => pb::CollisionSampling::Swept,
    }
}

/// The wire value of an outcome (`None`: UNSPECIFIED, not ended).
pub fn outcome_to_proto(outcome: Option<Outcome>) -> pb::Outcome {
    match outcome {
        None => pb::Outcome::Unspecified,
        Some(Outcome::Destroyed) => pb::Outcome::Destroyed,
        Some(Outcome::Located) => pb::Outcome::Located,
        Some(Outcome::Timeout) => pb::Outcome::Timeout,
    }
}

/// Every field of `p` (except the rule set and the privileged flag, which have their own
/// fields) as a full `Parameters`.
pub fn params_to_proto(p: &Params) -> pb::Parameters {
    let Cylinder {
        radius: ur,
        height: uh,
    } = p.ucav_body;
    let Cylinder {
        radius: sr,
        height: sh,
    } = p.station_body;
    pb::Parameters {
        tau: Some(p.tau),
        step_limit: Some(p.step_limit),
        v_max: Some(p.v_max),
        n_f: Some(p.n_f),
        n_q: Some(p.n_q),
        g: Some(p.g),
        xi_min: Some(p.xi_min),
        rho_max: Some(p.rho_max),
        tau_r: Some(p.tau_r),
        zeta_max: Some(p.zeta_max),
        zeta_min: Some(p.zeta_min),
        pdps_f: Some(p.pdps_f),
        pdps_k: Some(p.pdps_k),
        pdps_psi_std: Some(p.pdps_psi_std),
        track_max_misses: Some(p.track_max_misses),
        ucav_body_radius: Some(ur),
        ucav_body_height: Some(uh),
        station_body_radius: Some(sr),
        station_body_height: Some(sh),
        collision_sampling: Some(sampling_to_proto(p.collision_sampling) as i32),
        located_after: Some(p.located_after),
        spawn_half_width: Some(p.spawn_half_width),
        spawn_h_min: Some(p.spawn_h_min),
        spawn_h_max: Some(p.spawn_h_max),
        min_separation: Some(p.min_separation),
    }
}

fn vec3(v: &Vec3) -> pb::Vec3 {
    pb::Vec3 {
        x: v.x,
        y: v.y,
        z: v.z,
    }
}

fn array3(v: [f64; 3]) -> pb::Vec3 {
    pb::Vec3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

fn map_point(p: MapPoint) -> pb::MapPoint {
    pb::MapPoint {
        x: p.x,
        y: p.y,
        h: p.h,
    }
}

fn displacement(d: [f64; 3]) -> pb::MapDisplacement {
    pb::MapDisplacement {
        dx: d[0],
        dy: d[1],
        dh: d[2],
    }
}

/// An observation: the Eq. 20 vector and the structured fields.
pub fn observation_to_proto(o: &Observation) -> pb::Observation {
    pb::Observation {
        vector: o.to_vector().to_vec(),
        position: Some(map_point(o.position)),
        velocity: Some(array3(o.velocity)),
        target_tracked: o.target_tracked(),
        track: o.track.map(|t| pb::TrackObservation {
            displacement: Some(displacement(t.displacement)),
            relative_velocity: Some(array3(t.relative_velocity)),
            zeta: t.zeta,
        }),
    }
}

fn truth_to_proto(t: &Truth) -> pb::Truth {
    pb::Truth {
        displacement: Some(displacement(t.displacement)),
        line_of_sight: Some(array3(t.line_of_sight)),
        distance: t.distance,
        behaviour_angle: (!t.behaviour_angle.is_nan()).then_some(t.behaviour_angle),
    }
}

fn reward_terms_to_proto(r: &RewardTerms) -> pb::RewardTerms {
    pb::RewardTerms {
        boundary: r.boundary,
        tracking: r.tracking,
        sacrifice: r.sacrifice,
    }
}

/// Per-step info; `seed` is the episode's seed in force.
pub fn info_to_proto(i: &StepInfo, seed: u64) -> pb::StepInfo {
    pb::StepInfo {
        step: i.step,
        outcome: outcome_to_proto(i.outcome) as i32,
        detected: i.detected,
        detection_steps: i.detection_steps,
        collided: i.collided,
        reward_terms: Some(reward_terms_to_proto(&i.reward_terms)),
        rule_set: rule_set_to_proto(i.rules) as i32,
        collision_sampling: sampling_to_proto(i.collision_sampling) as i32,
        seed,
        truth: i.truth.as_ref().map(truth_to_proto),
    }
}

/// Strips an observation and info to what `RESULT_DETAIL_VECTOR` keeps.
fn lean(observation: &mut pb::Observation, info: &mut pb::StepInfo) {
    observation.position = None;
    observation.velocity = None;
    observation.track = None;
    info.reward_terms = None;
    info.rule_set = 0;
    info.collision_sampling = 0;
}

/// A transition in the detail asked for (`full`: every field; otherwise
/// `RESULT_DETAIL_VECTOR`).
pub fn step_result_with_detail(r: &StepResult, seed: u64, full: bool) -> pb::StepResult {
    if full {
        return step_result_to_proto(r, seed);
    }
    let observation = pb::Observation {
        vector: r.observation.to_vector().to_vec(),
        target_tracked: r.observation.target_tracked(),
        ..Default::default()
    };
    let info = pb::StepInfo {
        step: r.info.step,
        outcome: outcome_to_proto(r.info.outcome) as i32,
        detected: r.info.detected,
        detection_steps: r.info.detection_steps,
        collided: r.info.collided,
        seed,
        truth: r.info.truth.as_ref().map(truth_to_proto),
        ..Default::default()
    };
    pb::StepResult {
        observation: Some(observation),
        reward: r.reward,
        terminated: r.terminated,
        truncated: r.truncated,
        outcome: outcome_to_proto(r.info.outcome) as i32,
        info: Some(info),
    }
}

/// The current observation and info of an episode, in the detail asked for.
pub fn reset_result_with_detail(episode: &Episode, full: bool) -> pb::ResetResult {
    let mut reset = reset_result(episode);
    if !full {
        if let (Some(o), Some(i)) = (reset.observation.as_mut(), reset.info.as_mut()) {
            lean(o, i);
        }
    }
    reset
}

/// A transition.
pub fn step_result_to_proto(r: &StepResult, seed: u64) -> pb::StepResult {
    pb::StepResult {
        observation: Some(observation_to_proto(&r.observation)),
        reward: r.reward,
        terminated: r.terminated,
        truncated: r.truncated,
        outcome: outcome_to_proto(r.info.outcome) as i32,
        info: Some(info_to_proto(&r.info, seed)),
    }
}

/// The current observation and info of an episode, as after a reset.
pub fn reset_result(episode: &Episode) -> pb::ResetResult {
    pb::ResetResult {
        observation: Some(observation_to_proto(&episode.observation())),
        info: Some(info_to_proto(&episode.info(), episode.seed())),
    }
}

/// The current observation and info of an episode.
pub fn observe(episode: &Episode) -> pb::ObserveResponse {
    pb::ObserveResponse {
        observation: Some(observation_to_proto(&episode.observation())),
        info: Some(info_to_proto(&episode.info(), episode.seed())),
    }
}

fn entity_to_proto(e: &Entity) -> pb::EntityState {
    let k = &e.kinematics;
    pb::EntityState {
        kind: match e.kind {
            EntityKind::Ucav => pb::EntityKind::Ucav,
            EntityKind::Station => pb::EntityKind::Station,
        } as i32,
        position: Some(map_point(MapPoint::from_world(&k.position))),
        world_position: Some(vec3(&k.position)),
        velocity: Some(vec3(&k.velocity)),
        heading: Some(vec3(&k.heading)),
        body_radius: e.body.radius,
        body_height: e.body.height,
        body_axis: Some(vec3(&e.axis())),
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

/// The full truth of an episode's world.
pub fn state_to_proto(episode: &Episode) -> pb::GetStateResponse {
    pb::GetStateResponse {
        entities: episode.entities().iter().map(entity_to_proto).collect(),
        step: episode.steps(),
        outcome: outcome_to_proto(episode.outcome()) as i32,
        info: Some(info_to_proto(&episode.info(), episode.seed())),
    }
}

/// Checks that a restored episode is one the step can run on: the model's own check covers
/// the parameters; this covers the world, which arrived as client bytes.
pub fn check_restored_world(episode: &Episode) -> Result<(), ServiceError> {
    let bad = |what: String| {
        Err(ServiceError::invalid(
            "snapshot",
            format!("{what}: allowed only bytes from SnapshotResponse.snapshot"),
        ))
    };
    let entities = episode.entities();
    if entities.len() != 2 {
        return bad(format!("holds {} entities instead of 2", entities.len()));
    }
    for (i, e) in entities.iter().enumerate() {
        let k = &e.kinematics;
        let finite = [k.position, k.velocity, k.heading]
            .iter()
            .all(|v| v.iter().all(|c| c.is_finite()))
            && e.body.radius.is_finite()
            && e.body.height.is_finite();
        if !finite {
            return bad(format!("entity {i} has a non-finite state"));
        }
        if let Some(r) = &e.radar {
            if r.target >= entities.len() || r.target == i || !r.rho_max.is_finite() {
                return bad(format!("entity {i} has an invalid radar"));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::SimError;

    #[test]
    fn actions_need_two_finite_values() {
        assert_eq!(parse_action(&[0.5, -2.0], "action"), Ok([0.5, -2.0]));
        let e = parse_action(&[0.5], "items[2].action").unwrap_err();
        assert_eq!(e.violation().unwrap().0, "items[2].action");
        let e = parse_action(&[0.5, f64::INFINITY], "action").unwrap_err();
        assert_eq!(e.violation().unwrap().0, "action[1]");
    }

    #[test]
    fn defaults_are_d0_paper() {
        let r = EpisodeRequest::try_from(pb::CreateEpisodeRequest::default()).unwrap();
        assert_eq!(r.params, Params::default());
        assert_eq!(r.seed, None);
    }

    #[test]
    fn overrides_win_and_errors_name_their_origin() {
        let r = EpisodeRequest::try_from(pb::CreateEpisodeRequest {
            timing: Some(pb::create_episode_request::Timing::Level(
                pb::Level::D2 as i32,
            )),
            rule_set: pb::RuleSet::Physical as i32,
            overrides: Some(pb::Parameters {
                located_after: Some(50),
                ..Default::default()
            }),
            privileged_info: true,
            seed: Some(7),
        })
        .unwrap();
        let mut want = Params::for_level(Level::D2, RuleSet::Physical);
        want.located_after = 50;
        want.privileged_info = true;
        assert_eq!(r.params, want);

        let e = EpisodeRequest::try_from(pb::CreateEpisodeRequest {
            timing: Some(pb::create_episode_request::Timing::Custom(
                pb::CustomTiming {
                    tau: 0.05,
                    step_limit: 10,
                },
            )),
            ..Default::default()
        })
        .unwrap_err();
        assert!(matches!(
            e,
            ServiceError::Sim {
                error: SimError::TauBelowBound { .. },
                ..
            }
        ));
        assert_eq!(e.violation().unwrap().0, "custom.tau");

        let e = EpisodeRequest::try_from(pb::CreateEpisodeRequest {
            overrides: Some(pb::Parameters {
                station_body_height: Some(f64::NAN),
                ..Default::default()
            }),
            ..Default::default()
        })
        .unwrap_err();
        assert_eq!(e.violation().unwrap().0, "overrides.station_body_height");
    }

    #[test]
    fn parameters_round_trip() {
        let p = Params::for_level(Level::D3, RuleSet::Physical);
        let mut q = Params::for_level(Level::D0, RuleSet::Paper);
        apply_overrides(&mut q, &params_to_proto(&p)).unwrap();
        q.rules = p.rules;
        assert_eq!(p, q);
    }
}
