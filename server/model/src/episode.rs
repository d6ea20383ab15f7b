//! An Explorer episode (docs/model.md Sec. 9): reset, the step in its fixed order, outcomes,
//! per-step info, and snapshot/restore of the complete state.

use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;

use super::collision::{bodies_collide, closest_point_on_segment};
use super::entity::{AxisMode, Entity, EntityKind, Kinematics, Mobility, Radar, Signature};
use super::geometry::{angle_between, direction, MapPoint, Vec3, H_MAX, H_MIN};
use super::maneuver::{action_direction, maneuver};
use super::observation::{Observation, TrackObservation, Truth};
use super::params::{CollisionSampling, Params, RuleSet};
use super::pdps::{measure, update_track, PdpsParams};
use super::radar::sees;
use super::reward::{reward, RewardTerms};
use super::seed::{rng_from_seed, EpisodeRng};
use super::SimError;

/// Index of the attacker (UCAV) in [`Episode::entities`].
pub const ATTACKER: usize = 0;
/// Index of the defender (observation station) in [`Episode::entities`].
pub const DEFENDER: usize = 1;

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// The UCAV collided with the station (terminated; the win of WR).
    Destroyed,
    /// The UCAV's radar detected the station on `located_after` steps (terminated).
    Located,
    /// The step limit was reached (truncated).
    Timeout,
}

impl Outcome {
    /// All outcomes.
    pub const ALL: [Outcome; 3] = [Outcome::Destroyed, Outcome::Located, Outcome::Timeout];

    /// The lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Destroyed => "destroyed",
            Outcome::Located => "located",
            Outcome::Timeout => "timeout",
        }
    }

    /// Terminated (a state of the MDP ended it) rather than truncated (the step limit).
    pub fn is_terminal(self) -> bool {
        !matches!(self, Outcome::Timeout)
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a step (or a reset) reports beside the observation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Steps taken in this episode so far (0 after a reset).
    pub step: u32,
    /// The outcome, once the episode has ended.
    pub outcome: Option<Outcome>,
    /// Whether the UCAV's radar detected the station on this step.
    pub detected: bool,
    /// Steps of the episode on which the UCAV's radar detected the station.
    pub detection_steps: u32,
    /// Whether the bodies collided on this step.
    pub collided: bool,
    /// The three reward terms of this step (all 0 after a reset).
    pub reward_terms: RewardTerms,
    /// The rule set of the episode.
    pub rules: RuleSet,
    /// The collision sampling mode in force.
    pub collision_sampling: CollisionSampling,
    /// The privileged truth, when the episode was created with `privileged_info`.
    pub truth: Option<Truth>,
}

/// The result of [`Episode::step`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepResult {
    /// The observation after the step.
    pub observation: Observation,
    /// R_t = esR + trR + saR.
    pub reward: f64,
    /// The episode ended in a terminal state (`destroyed` or `located`).
    pub terminated: bool,
    /// The episode reached its step limit (`timeout`).
    pub truncated: bool,
    /// Per-step info.
    pub info: StepInfo,
}

/// One authoritative Explorer episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    params: Params,
    rng: EpisodeRng,
    seed: u64,
    entities: Vec<Entity>,
    steps: u32,
    outcome: Option<Outcome>,
    observation: Observation,
    collided: bool,
    reward_terms: RewardTerms,
    /// The last action's direction d and the true line of sight when it was chosen; the
    /// behaviour angle is derived from them only when asked for.
    last_decision: Option<(Vec3, Vec3)>,
}

/// Magic bytes and format version at the head of a snapshot.
const SNAPSHOT_MAGIC: &[u8; 4] = b"EXP1";

impl Episode {
    /// A new episode with validated `params`, reset with `seed`.
    pub fn new(params: Params, seed: u64) -> Result<Episode, SimError> {
        params.validate()?;
        let v_max = params.v_max;
        let placeholder = Observation {
            position: MapPoint {
                x: 0.0,
                y: 0.0,
                h: 0.0,
            },
            velocity: [0.0; 3],
            track: None,
            v_max,
        };
        let mut episode = Episode {
            params,
            rng: rng_from_seed(seed),
            seed,
            entities: Vec::with_capacity(2),
            steps: 0,
            outcome: None,
            observation: placeholder,
            collided: false,
            reward_terms: RewardTerms::default(),
            last_decision: None,
        };
        episode.reset(Some(seed));
        Ok(episode)
    }

    /// docs/model.md Sec. 9: place both entities (Sec. 2), run both radars once and return the first
    /// observation. With a seed the generator is reseeded; without one it continues.
    pub fn reset(&mut self, seed: Option<u64>) -> Observation {
        if let Some(seed) = seed {
            self.rng = rng_from_seed(seed);
            self.seed = seed;
        }
        self.entities = spawn(&self.params, &mut self.rng);
        self.steps = 0;
        self.outcome = None;
        self.collided = false;
        self.reward_terms = RewardTerms::default();
        self.last_decision = None;
        self.sense();
        self.observation
    }

    /// Like [`Episode::reset`] without reseeding, but from a chosen initial state instead of
    /// a random one: the UCAV with `attacker` kinematics and the station at
    /// `defender_position`. Scenarios (and tests of particular encounters) start this way.
    pub fn reset_to(&mut self, attacker: Kinematics, defender_position: Vec3) -> Observation {
        self.reset(None);
        self.entities[ATTACKER].kinematics = attacker;
        self.entities[DEFENDER].kinematics.position = defender_position;
        for e in &mut self.entities {
            if let Some(r) = e.radar.as_mut() {
                *r = Radar::new(r.rho_max, r.target);
            }
        }
        self.sense();
        self.observation
    }

    /// The parameters of the episode.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The seed of the latest reseed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Steps taken since the latest reset.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// The outcome, once ended.
    pub fn outcome(&self) -> Option<Outcome> {
        self.outcome
    }

    /// The latest observation (no new noise is drawn).
    pub fn observation(&self) -> Observation {
        self.observation
    }

    /// The full state of the world (truth), for display, `GetState` and defender tasks.
    pub fn entities(&self) -> &[Entity] {
        &self.entities
    }

    /// The UCAV.
    pub fn attacker(&self) -> &Entity {
        &self.entities[ATTACKER]
    }

    /// The observation station.
    pub fn defender(&self) -> &Entity {
        &self.entities[DEFENDER]
    }

    /// The privileged truth now (available in-process whatever `privileged_info` says).
    pub fn truth(&self) -> Truth {
        let u = &self.entities[ATTACKER].kinematics.position;
        let s = &self.entities[DEFENDER].kinematics.position;
        let los = s - u;
        Truth {
            displacement: MapPoint::from_world(u).displacement_to(MapPoint::from_world(s)),
            line_of_sight: [los.x, los.y, los.z],
            distance: los.norm(),
            behaviour_angle: self
                .last_decision
                .map_or(f64::NAN, |(d, los)| angle_between(&d, &los) / PI),
        }
    }

    /// The three reward terms of the latest step (all 0 after a reset).
    pub fn reward_terms(&self) -> RewardTerms {
        self.reward_terms
    }

    /// Per-step info of the current state.
    pub fn info(&self) -> StepInfo {
        self.info_with(|| self.truth())
    }

    /// [`Episode::info`] with the truth of the current state given lazily, so that a step
    /// that has already computed it (for the reward) does not compute it again.
    fn info_with(&self, truth: impl FnOnce() -> Truth) -> StepInfo {
        let radar = self.entities[ATTACKER].radar.as_ref();
        StepInfo {
            step: self.steps,
            outcome: self.outcome,
            detected: radar.is_some_and(|r| r.detected),
            detection_steps: radar.map_or(0, |r| r.detection_steps),
            collided: self.collided,
            reward_terms: self.reward_terms,
            rules: self.params.rules,
            collision_sampling: self.params.collision_sampling,
            truth: self.params.privileged_info.then(truth),
        }
    }

    /// One operating cycle, in the order of docs/model.md Sec. 9: move, collide, station radar,
    /// UCAV radar and noise, reward, observation.
    pub fn step(&mut self, action: [f64; 2]) -> Result<StepResult, SimError> {
        if let Some(outcome) = self.outcome {
            return Err(SimError::EpisodeEnded { outcome });
        }
        for (index, &value) in action.iter().enumerate() {
            if !value.is_finite() {
                return Err(SimError::NonFiniteAction { index, value });
            }
        }
        let d = action_direction(action);
        let start = self.entities[ATTACKER].kinematics.position;
        let station = self.entities[DEFENDER].kinematics.position;
        self.last_decision = Some((d, station - start));

        self.fly(&d);
        self.collided = self.collides(&start);
        self.sense();

        let truth = self.truth();
        let ucav = MapPoint::from_world(&self.entities[ATTACKER].kinematics.position);
        self.reward_terms = reward(
            ucav,
            truth.displacement,
            truth.distance,
            self.collided,
            self.params.cycle_distance(),
            self.params.rho_max,
        );

        self.steps += 1;
        let detections = self.entities[ATTACKER]
            .radar
            .as_ref()
            .map_or(0, |r| r.detection_steps);
        self.outcome = if self.collided {
            Some(Outcome::Destroyed)
        } else if self.params.located_after > 0 && detections >= self.params.located_after {
            Some(Outcome::Located)
        } else if self.steps >= self.params.step_limit {
            Some(Outcome::Timeout)
        } else {
            None
        };
        Ok(StepResult {
            observation: self.observation,
            reward: self.reward_terms.total(),
            terminated: self.outcome.is_some_and(Outcome::is_terminal),
            truncated: self.outcome == Some(Outcome::Timeout),
            info: self.info_with(|| truth),
        })
    }

    /// docs/model.md Sec. 3 for every maneuvering entity; the attacker flies along `d`.
    fn fly(&mut self, d: &Vec3) {
        let params = &self.params;
        let ucav = &mut self.entities[ATTACKER];
        if ucav.mobility != Mobility::Maneuvering {
            return;
        }
        let k = &ucav.kinematics;
        let m = maneuver(&k.position, &k.velocity, &k.direction(), d, params);
        let speed = m.velocity.norm();
        ucav.kinematics = Kinematics {
            position: m.position,
            velocity: m.velocity,
            heading: if speed > 0.0 {
                m.velocity / speed
            } else {
                k.heading
            },
        };
    }

    /// docs/model.md Sec. 6: the collision test of the cycle that started at `start`.
    fn collides(&self, start: &Vec3) -> bool {
        let (u, s) = (&self.entities[ATTACKER], &self.entities[DEFENDER]);
        let p_u = u.kinematics.position;
        let p_s = s.kinematics.position;
        let axis_s = s.axis();
        if bodies_collide(&p_u, &u.body, &u.axis(), &p_s, &s.body, &axis_s) {
            return true;
        }
        match self.params.collision_sampling {
            CollisionSampling::Discrete => false,
            CollisionSampling::Swept => {
                // Closest approach of the straight segment flown in the cycle; the UCAV's axis
                // there is the segment's direction.
                let closest = closest_point_on_segment(start, &p_u, &p_s);
                let seg = p_u - start;
                let axis_u = if seg.norm() > 0.0 {
                    seg.normalize()
                } else {
                    u.axis()
                };
                bodies_collide(&closest, &u.body, &axis_u, &p_s, &s.body, &axis_s)
            }
        }
    }

    /// docs/model.md Sec. 4–5 in the order of Sec. 9: the station's radar, then the UCAV's radar and its
    /// measurement noise, then the attacker's observation.
    fn sense(&mut self) {
        self.radar_pass(DEFENDER);
        self.radar_pass(ATTACKER);
        self.observation = self.observe();
    }

    /// One radar pass of entity `observer` on its target: detection (Eq. 9–10) and the PDPS
    /// track update (Eq. 26).
    fn radar_pass(&mut self, observer: usize) {
        let Some(radar) = self.entities[observer].radar.as_ref() else {
            return;
        };
        let target = &self.entities[radar.target];
        let detected = sees(
            &self.entities[observer].kinematics.position,
            &target.kinematics.position,
            &target.signature,
            &target.kinematics.direction(),
            radar.rho_max,
        );
        let pdps = PdpsParams::from(&self.params);
        let radar = self.entities[observer]
            .radar
            .as_mut()
            .expect("checked above");
        radar.track = update_track(radar.track, detected, &pdps, &mut self.rng);
        radar.detected = detected;
        radar.detection_steps += u32::from(detected);
    }

    /// docs/model.md Sec. 7: the attacker's observation, drawing the measurement noise of its track.
    fn observe(&mut self) -> Observation {
        let own = self.entities[ATTACKER].kinematics;
        let mut own_map = MapPoint::from_world(&own.position);
        // h = |p| − R_e of a state clipped to a face can round to 1e-12 outside the band;
        // the observation reports the band the state was clipped to (Eq. 20 stays in [0, 1]).
        own_map.h = own_map.h.clamp(H_MIN, H_MAX);
        let track = self.entities[ATTACKER].radar.as_ref().and_then(|r| {
            let t = r.track?;
            Some((t, r.target))
        });
        let track = track.map(|(t, target)| {
            let tk = self.entities[target].kinematics;
            let m = measure(
                &own.position,
                &tk.position,
                &tk.velocity,
                t.zeta,
                &mut self.rng,
            );
            let dv = m.velocity - own.velocity;
            TrackObservation {
                displacement: own_map.displacement_to(MapPoint::from_world(&m.position)),
                relative_velocity: [dv.x, dv.y, dv.z],
                zeta: t.zeta,
            }
        });
        Observation {
            position: own_map,
            velocity: [own.velocity.x, own.velocity.y, own.velocity.z],
            track,
            v_max: self.params.v_max,
        }
    }

    /// The complete state, random generator included, as bytes.
    pub fn snapshot(&self) -> Vec<u8> {
        let mut bytes = SNAPSHOT_MAGIC.to_vec();
        // Serializing plain data into a Vec cannot fail.
        bytes.extend(postcard::to_stdvec(self).expect("episode state serializes"));
        bytes
    }

    /// An episode restored from [`Episode::snapshot`] bytes; it continues bit-identically.
    pub fn restore(bytes: &[u8]) -> Result<Episode, SimError> {
        let body = bytes
            .strip_prefix(SNAPSHOT_MAGIC)
            .ok_or_else(|| SimError::BadSnapshot("missing the EXP1 header".into()))?;
        let episode: Episode =
            postcard::from_bytes(body).map_err(|e| SimError::BadSnapshot(e.to_string()))?;
        episode.params.validate()?;
        episode.check_world()?;
        Ok(episode)
    }

    /// Checks that a restored world is one a step can run on: the parameters are checked by
    /// [`Params::validate`]; this covers the entities, which arrived as someone else's bytes.
    fn check_world(&self) -> Result<(), SimError> {
        let bad = |what: String| {
            Err(SimError::BadSnapshot(format!(
                "{what}: allowed only bytes from Episode::snapshot (SnapshotResponse.snapshot)"
            )))
        };
        let entities = &self.entities;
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
}

/// docs/model.md Sec. 2: the initial state — x, y uniform in the spawn square, h uniform in the spawn band,
/// the station static, the UCAV at V_max along a direction of azimuth U(−π, π) and elevation
/// U(−π/2, π/2); resampled while closer than `min_separation`.
fn spawn(params: &Params, rng: &mut EpisodeRng) -> Vec<Entity> {
    let w = params.spawn_half_width;
    let place = |rng: &mut EpisodeRng| {
        MapPoint {
            x: rng.random_range(-w..=w),
            y: rng.random_range(-w..=w),
            h: rng.random_range(params.spawn_h_min..=params.spawn_h_max),
        }
        .to_world()
    };
    let (p_u, p_s) = loop {
        let p_u = place(rng);
        let p_s = place(rng);
        if (p_u - p_s).norm() >= params.min_separation {
            break (p_u, p_s);
        }
    };
    let azimuth = rng.random_range(-PI..PI);
    let elevation = rng.random_range(-FRAC_PI_2..FRAC_PI_2);
    let velocity = direction(azimuth, elevation) * params.v_max;
    vec![
        Entity {
            kind: EntityKind::Ucav,
            mobility: Mobility::Maneuvering,
            kinematics: Kinematics::moving(p_u, velocity),
            body: params.ucav_body,
            axis_mode: AxisMode::Velocity,
            signature: Signature::Stealth {
                xi_min: params.xi_min,
            },
            radar: Some(Radar::new(params.rho_max, DEFENDER)),
        },
        Entity {
            kind: EntityKind::Station,
            mobility: Mobility::Static,
            kinematics: Kinematics::at_rest(p_s, Vec3::new(1.0, 0.0, 0.0)),
            body: params.station_body,
            axis_mode: AxisMode::Vertical,
            signature: Signature::Isotropic,
            radar: Some(Radar::new(params.rho_max, ATTACKER)),
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Restore refuses a world a step cannot run on, naming what is wrong.
    #[test]
    fn restore_checks_the_world() {
        let episode = Episode::new(Params::default(), 5).unwrap();
        let back = Episode::restore(&episode.snapshot()).unwrap();
        assert_eq!(back.snapshot(), episode.snapshot());

        let mut nan = episode.clone();
        nan.entities[1].kinematics.position.x = f64::NAN;
        let e = Episode::restore(&nan.snapshot()).unwrap_err();
        assert!(
            matches!(&e, SimError::BadSnapshot(m) if m.contains("entity 1 has a non-finite state")),
            "{e}"
        );

        let mut lonely = episode.clone();
        lonely.entities.truncate(1);
        let e = Episode::restore(&lonely.snapshot()).unwrap_err();
        assert!(
            matches!(&e, SimError::BadSnapshot(m) if m.contains("holds 1 entities")),
            "{e}"
        );

        let mut blind = episode.clone();
        if let Some(r) = blind.entities[0].radar.as_mut() {
            r.target = 0;
        }
        let e = Episode::restore(&blind.snapshot()).unwrap_err();
        assert!(
            matches!(&e, SimError::BadSnapshot(m) if m.contains("invalid radar")),
            "{e}"
        );
    }
}
