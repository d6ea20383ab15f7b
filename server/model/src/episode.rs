//! An Explorer episode (docs/model.md Sec. 9): reset, the step in its fixed order, outcomes,
//! per-step info, and snapshot/restore of the complete state.

use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;

use super::collision::{bodies_collide, closest_point_on_segment, out_of_reach};
use super::entity::{AxisMode, Entity, EntityKind, Kinematics, Mobility, Radar, Signature};
use super::geometry::{direction, MapPoint, Vec3, HALF_WIDTH, H_MAX, H_MIN};
use super::maneuver::{action_direction, maneuver};
use super::observation::{Observation, TrackObservation, Truth};
use super::params::{CollisionSampling, Cylinder, Params, RuleSet};
use super::pdps::{measure, update_track, PdpsParams};
use super::radar::sees;
use super::reward::{reward, RewardTerms, SACRIFICE_REWARD};
use super::seed::{generator_state, generator_state_is_valid, rng_from_seed, Budgeted, EpisodeRng};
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

/// Draws of the two spawn positions before a spawn gives up on `min_separation`
/// (docs/model.md Sec. 2). [`Params::validate`] keeps each draw's acceptance probability above
/// 0.0083, so all of them fail with probability below 1e-36.
pub const SPAWN_TRIES: u32 = 10_000;

/// How far outside the map a restored position may lie, km: clipping puts a state on a face
/// exactly in x and y, and h = |p| − R_e of the recomputed point rounds to about 1e-12 km.
/// The same tolerance as the model's invariant tests.
pub const REGION_TOLERANCE: f64 = 1e-9;

/// Relative tolerance of restored speeds against V_max and of unit vectors against 1: the
/// speed bound of Eq. 8 lands on V_max to about 1e-16.
const RELATIVE_TOLERANCE: f64 = 1e-9;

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
        episode.try_reset(Some(seed))?;
        Ok(episode)
    }

    /// docs/model.md Sec. 9: place both entities (Sec. 2), run both radars once and return the first
    /// observation. With a seed the generator is reseeded; without one it continues.
    ///
    /// If [`SPAWN_TRIES`] draws in a row all fall closer than `min_separation` (which validated
    /// parameters make less likely than 1e-36), the two entities are placed at opposite corners
    /// of the spawn box, a whole diagonal apart; [`Episode::try_reset`] fails in that case.
    pub fn reset(&mut self, seed: Option<u64>) -> Observation {
        self.try_reset(seed).unwrap_or_else(|_| {
            if let Some(seed) = seed {
                self.rng = rng_from_seed(seed);
                self.seed = seed;
            }
            self.start(corner_positions(&self.params))
        })
    }

    /// [`Episode::reset`] that fails, leaving the episode as it was, when the spawn's
    /// [`SPAWN_TRIES`] draws all fall closer than `min_separation`
    /// ([`SimError::InvalidParameter`] naming `min_separation`).
    pub fn try_reset(&mut self, seed: Option<u64>) -> Result<Observation, SimError> {
        let mut rng = match seed {
            Some(seed) => rng_from_seed(seed),
            None => self.rng.clone(),
        };
        let Some(positions) = spawn_positions(&self.params, &mut Budgeted::new(&mut rng)) else {
            return Err(SimError::InvalidParameter {
                field: "min_separation",
                value: self.params.min_separation.to_string(),
                allowed: format!(
                    "a separation that one of {SPAWN_TRIES} spawn draws meets (at most half \
                     the spawn box's diagonal, {:.3} km)",
                    0.5 * self.params.spawn_diagonal()
                ),
            });
        };
        self.rng = rng;
        if let Some(seed) = seed {
            self.seed = seed;
        }
        Ok(self.start(positions))
    }

    /// The rest of a reset once the spawn positions are drawn: the UCAV's direction, the
    /// counters, and the first radar passes.
    fn start(&mut self, positions: (Vec3, Vec3)) -> Observation {
        self.entities = spawn(&self.params, &mut Budgeted::new(&mut self.rng), positions);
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
        self.truth_without_angle().with_angle(self.last_decision)
    }

    /// The truth with its behaviour angle left NaN: the geometry the reward needs, without the
    /// angle's atan2, which a step computes only when its info reports the truth.
    fn truth_without_angle(&self) -> Truth {
        let u = &self.entities[ATTACKER].kinematics.position;
        let s = &self.entities[DEFENDER].kinematics.position;
        let los = s - u;
        Truth {
            displacement: MapPoint::from_world(u).displacement_to(MapPoint::from_world(s)),
            line_of_sight: [los.x, los.y, los.z],
            distance: los.norm(),
            behaviour_angle: f64::NAN,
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

        let truth = self.truth_without_angle();
        let ucav = MapPoint::from_world(&self.entities[ATTACKER].kinematics.position);
        self.reward_terms = reward(
            ucav,
            truth.displacement,
            truth.distance,
            self.collided,
            self.params.cycle_distance(),
            self.params.rho_max,
        );

        self.steps = self.steps.saturating_add(1);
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
            info: self.info_with(|| truth.with_angle(self.last_decision)),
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
        // The UCAV's point nearest the station in the cycle (its end, or the swept segment's
        // closest approach, no farther): beyond both bodies' reach there, neither test can hit,
        // and the axes need not be computed (the common case of a search).
        let nearest = match self.params.collision_sampling {
            CollisionSampling::Discrete => p_u,
            CollisionSampling::Swept => closest_point_on_segment(start, &p_u, &p_s),
        };
        if out_of_reach(&nearest, &u.body, &p_s, &s.body) {
            return false;
        }
        let axis_s = s.axis();
        if bodies_collide(&p_u, &u.body, &u.axis(), &p_s, &s.body, &axis_s) {
            return true;
        }
        match self.params.collision_sampling {
            CollisionSampling::Discrete => false,
            CollisionSampling::Swept => {
                // Closest approach of the straight segment flown in the cycle; the UCAV's axis
                // there is the segment's direction.
                let seg = p_u - start;
                let axis_u = if seg.norm() > 0.0 {
                    seg.normalize()
                } else {
                    u.axis()
                };
                bodies_collide(&nearest, &u.body, &axis_u, &p_s, &s.body, &axis_s)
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
            || target.kinematics.direction(),
            radar.rho_max,
        );
        let pdps = PdpsParams::from(&self.params);
        let radar = self.entities[observer]
            .radar
            .as_mut()
            .expect("checked above");
        radar.track = update_track(
            radar.track,
            detected,
            &pdps,
            &mut Budgeted::new(&mut self.rng),
        );
        radar.detected = detected;
        radar.detection_steps = radar.detection_steps.saturating_add(u32::from(detected));
    }

    /// docs/model.md Sec. 7: the attacker's observation, drawing the measurement noise of its track.
    fn observe(&mut self) -> Observation {
        let own = self.entities[ATTACKER].kinematics;
        let own_map = observed_position(&own.position);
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
                &mut Budgeted::new(&mut self.rng),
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
    ///
    /// The bytes are someone else's, so everything is checked before they are accepted: the
    /// parameters ([`Params::validate`]), then the state ([`SimError::BadSnapshot`] naming the
    /// field): the generator, the entities (roles, bodies and radars as a spawn makes them,
    /// finite kinematics inside the map, speeds within V_max), the counters against the step
    /// limit and the outcome, the radar tracks within the PDPS's bounds, the last decision, the
    /// reward terms and the observation.
    pub fn restore(bytes: &[u8]) -> Result<Episode, SimError> {
        let body = bytes
            .strip_prefix(SNAPSHOT_MAGIC)
            .ok_or_else(|| SimError::BadSnapshot("missing the EXP1 header".into()))?;
        let (episode, rest): (Episode, _) =
            postcard::take_from_bytes(body).map_err(|e| SimError::BadSnapshot(e.to_string()))?;
        if !rest.is_empty() {
            return Err(bad(
                "snapshot",
                format!("{} bytes after the episode's state", rest.len()),
                "none (the bytes of Episode::snapshot end with the state)",
            ));
        }
        episode.params.validate()?;
        episode.check_world()?;
        Ok(episode)
    }

    /// Checks that a restored state is one the model can reach: the parameters are checked by
    /// [`Params::validate`]; this covers everything else, which arrived as someone else's bytes.
    fn check_world(&self) -> Result<(), SimError> {
        let p = &self.params;
        match generator_state(&self.rng) {
            Some(state) if generator_state_is_valid(state) => {}
            Some(state) => {
                return Err(bad(
                    "rng.state",
                    format!("{state:#x} is even, a degenerate PCG state (0 draws only zeros)"),
                    "an odd state, as every seeded Pcg64Mcg has",
                ))
            }
            None => return Err(bad("rng.state", "unreadable", "a Pcg64Mcg state")),
        }
        if self.entities.len() != 2 {
            return Err(bad(
                "entities",
                format!("{} entities", self.entities.len()),
                "2 (the UCAV, then the station)",
            ));
        }
        let steps = self.steps;
        if steps > p.step_limit {
            return Err(bad(
                "steps",
                format!("{steps} is past the step limit {}", p.step_limit),
                "0..=params.step_limit",
            ));
        }
        for i in [ATTACKER, DEFENDER] {
            self.check_entity(i)?;
        }
        self.check_outcome()?;
        self.check_last_decision()?;
        self.check_reward_terms()?;
        self.check_observation()
    }

    /// Entity `i` as a spawn makes it, with kinematics and a radar a step can reach.
    fn check_entity(&self, i: usize) -> Result<(), SimError> {
        let p = &self.params;
        let e = &self.entities[i];
        let field = |leaf: &str| format!("entities[{i}].{leaf}");
        let (kind, mobility, axis_mode, signature, body, body_field) = if i == ATTACKER {
            (
                EntityKind::Ucav,
                Mobility::Maneuvering,
                AxisMode::Velocity,
                Signature::Stealth { xi_min: p.xi_min },
                p.ucav_body,
                "params.ucav_body",
            )
        } else {
            (
                EntityKind::Station,
                Mobility::Static,
                AxisMode::Vertical,
                Signature::Isotropic,
                p.station_body,
                "params.station_body",
            )
        };
        let role = |leaf: &str, got: String, want: String| {
            Err(bad(
                field(leaf),
                got,
                format!("{want}, as a spawn makes it"),
            ))
        };
        // The first of the role's fields that differs, as (leaf, got, want).
        let differs = [
            ("kind", debug_differs(&e.kind, &kind)),
            ("mobility", debug_differs(&e.mobility, &mobility)),
            ("axis_mode", debug_differs(&e.axis_mode, &axis_mode)),
            ("signature", debug_differs(&e.signature, &signature)),
        ]
        .into_iter()
        .find_map(|(leaf, d)| d.map(|(got, want)| (leaf, got, want)));
        if let Some((leaf, got, want)) = differs {
            return role(leaf, got, want);
        }
        if e.body != body {
            return role(
                "body",
                cylinder(&e.body),
                format!("{body_field} {}", cylinder(&body)),
            );
        }

        let k = &e.kinematics;
        let position = &k.position;
        if !finite(position) {
            return Err(bad(
                field("kinematics.position"),
                vec3(position),
                "finite km",
            ));
        }
        let m = MapPoint::from_world(position);
        let inside = m.x.abs() <= HALF_WIDTH
            && m.y.abs() <= HALF_WIDTH
            && m.h >= H_MIN - REGION_TOLERANCE
            && m.h <= H_MAX + REGION_TOLERANCE
            && position.z > 0.0;
        if !inside {
            return Err(bad(
                field("kinematics.position"),
                format!(
                    "outside the map (x = {}, y = {}, h = {} km, z = {} km)",
                    m.x, m.y, m.h, position.z
                ),
                format!(
                    "|x|, |y| <= {HALF_WIDTH} km, h in [{H_MIN}, {H_MAX}] km \
                     ({REGION_TOLERANCE:e} km of rounding) and z > 0"
                ),
            ));
        }
        let v = &k.velocity;
        if !finite(v) {
            return Err(bad(field("kinematics.velocity"), vec3(v), "finite km/s"));
        }
        let speed = v.norm();
        if mobility == Mobility::Static && speed != 0.0 {
            return Err(bad(
                field("kinematics.velocity"),
                format!("speed {speed} km/s"),
                "0 (the station is static)",
            ));
        }
        if speed > p.v_max * (1.0 + RELATIVE_TOLERANCE) {
            return Err(bad(
                field("kinematics.velocity"),
                format!("speed {speed} km/s is above V_max = {} km/s", p.v_max),
                "a speed <= params.v_max",
            ));
        }
        let heading = &k.heading;
        if !finite(heading) || (heading.norm() - 1.0).abs() > RELATIVE_TOLERANCE {
            return Err(bad(
                field("kinematics.heading"),
                format!("{} (norm {})", vec3(heading), heading.norm()),
                "a finite unit vector",
            ));
        }

        let Some(radar) = &e.radar else {
            return Err(bad(
                field("radar"),
                "none",
                "a search radar, as a spawn makes it",
            ));
        };
        let target = 1 - i;
        if radar.target != target {
            return Err(bad(
                field("radar.target"),
                radar.target.to_string(),
                format!("{target} (the other entity)"),
            ));
        }
        if radar.rho_max != p.rho_max {
            return Err(bad(
                field("radar.rho_max"),
                radar.rho_max.to_string(),
                format!("params.rho_max = {}", p.rho_max),
            ));
        }
        // One radar pass at the reset and one per step.
        let passes = u64::from(self.steps) + 1;
        if u64::from(radar.detection_steps) > passes {
            return Err(bad(
                field("radar.detection_steps"),
                format!("{} in {passes} radar passes", radar.detection_steps),
                "at most steps + 1 (one pass at the reset, one per step)",
            ));
        }
        if radar.detected && radar.detection_steps == 0 {
            return Err(bad(
                field("radar.detected"),
                "true with 0 detection steps",
                "false until a detection step is counted",
            ));
        }
        match (&radar.track, radar.detected) {
            (None, true) => {
                return Err(bad(
                    field("radar.track"),
                    "none after a detection",
                    "a track whenever the latest pass detected",
                ))
            }
            (None, false) => {}
            (Some(t), detected) => {
                let pdps = PdpsParams::from(p);
                let floor = pdps.zeta_floor();
                if !(t.zeta.is_finite() && t.zeta >= floor - 1e-12 && t.zeta <= 1.0 + 1e-12) {
                    return Err(bad(
                        field("radar.track.zeta"),
                        t.zeta.to_string(),
                        format!(
                            "[{floor}, 1] (min(zeta_min, zeta_max a / sqrt(1 + a^2)), \
                             a = (1 - pdps_f) / zeta_max, docs/model.md Sec. 5)"
                        ),
                    ));
                }
                if t.index == 0 || t.index > radar.detection_steps {
                    return Err(bad(
                        field("radar.track.index"),
                        t.index.to_string(),
                        format!(
                            "1..={} (a track counts detections: at most detection_steps)",
                            radar.detection_steps
                        ),
                    ));
                }
                let misses_allowed = p.track_max_misses.min(self.steps);
                if t.misses > misses_allowed || detected != (t.misses == 0) {
                    return Err(bad(
                        field("radar.track.misses"),
                        format!("{} with detected = {detected}", t.misses),
                        format!(
                            "0 after a detection, else 1..={misses_allowed} \
                             (at most track_max_misses and at most steps)"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The outcome and the collision flag as the step that set them would have.
    fn check_outcome(&self) -> Result<(), SimError> {
        let p = &self.params;
        let steps = self.steps;
        let detections = self.entities[ATTACKER]
            .radar
            .as_ref()
            .map_or(0, |r| r.detection_steps);
        let located = p.located_after > 0 && detections >= p.located_after;
        if self.collided != (self.outcome == Some(Outcome::Destroyed)) {
            return Err(bad(
                "collided",
                format!("{} with outcome {:?}", self.collided, self.outcome),
                "true exactly when the outcome is destroyed",
            ));
        }
        let consistent = match self.outcome {
            None => steps < p.step_limit && (steps == 0 || !located),
            Some(Outcome::Destroyed) => steps >= 1,
            Some(Outcome::Located) => steps >= 1 && located,
            Some(Outcome::Timeout) => steps == p.step_limit && !located,
        };
        if !consistent {
            return Err(bad(
                "outcome",
                format!(
                    "{:?} after {steps} of {} steps with {detections} detection steps \
                     (located_after {})",
                    self.outcome, p.step_limit, p.located_after
                ),
                "the outcome the last step set: none before the step limit (or the located \
                 count after a step), timeout exactly at it, destroyed or located after a step",
            ));
        }
        Ok(())
    }

    /// The last decision (d, line of sight): none after a reset, else a unit d and a line of
    /// sight between two points of the map.
    fn check_last_decision(&self) -> Result<(), SimError> {
        match (&self.last_decision, self.steps) {
            (None, 0) => Ok(()),
            (Some(_), 0) => Err(bad("last_decision", "set after a reset", "none at step 0")),
            (None, _) => Err(bad(
                "last_decision",
                "none after a step",
                "set by every step",
            )),
            (Some((d, los)), _) => {
                if !finite(d) || (d.norm() - 1.0).abs() > RELATIVE_TOLERANCE {
                    return Err(bad(
                        "last_decision.0",
                        vec3(d),
                        "a finite unit vector (an action's direction)",
                    ));
                }
                if !finite(los) || los.norm() > MAP_DIAMETER {
                    return Err(bad(
                        "last_decision.1",
                        vec3(los),
                        format!("a finite line of sight inside the map (<= {MAP_DIAMETER:.3} km)"),
                    ));
                }
                Ok(())
            }
        }
    }

    /// The reward terms within the bounds of Eq. 21–23.
    fn check_reward_terms(&self) -> Result<(), SimError> {
        let r = &self.reward_terms;
        if self.steps == 0 {
            return if *r == RewardTerms::default() {
                Ok(())
            } else {
                Err(bad("reward_terms", format!("{r:?}"), "all 0 at step 0"))
            };
        }
        let tol = 1e-6;
        if !(r.boundary.is_finite() && r.boundary >= -6.0 - tol && r.boundary <= 0.0) {
            return Err(bad(
                "reward_terms.boundary",
                r.boundary.to_string(),
                "[-6, 0] (Eq. 21)",
            ));
        }
        let floor = -(3f64.sqrt()) - tol;
        if !(r.tracking.is_finite() && r.tracking >= floor && r.tracking <= 1.0) {
            return Err(bad(
                "reward_terms.tracking",
                r.tracking.to_string(),
                "[-sqrt(3), 1] (Eq. 22)",
            ));
        }
        let sacrifice = if self.collided { SACRIFICE_REWARD } else { 0.0 };
        if r.sacrifice != sacrifice {
            return Err(bad(
                "reward_terms.sacrifice",
                r.sacrifice.to_string(),
                format!("{sacrifice} (100 exactly when collided, Eq. 23)"),
            ));
        }
        Ok(())
    }

    /// The latest observation as `observe` made it from the current state: the attacker's own
    /// state exactly, its track's presence and ζ, and a measurement within d·ζ ≤ d of the truth.
    fn check_observation(&self) -> Result<(), SimError> {
        let o = &self.observation;
        let own = &self.entities[ATTACKER].kinematics;
        let position = observed_position(&own.position);
        if o.position != position {
            return Err(bad(
                "observation.position",
                format!("{:?}", o.position),
                format!("the attacker's map position {position:?}"),
            ));
        }
        let velocity = [own.velocity.x, own.velocity.y, own.velocity.z];
        if o.velocity != velocity {
            return Err(bad(
                "observation.velocity",
                format!("{:?}", o.velocity),
                format!("the attacker's velocity {velocity:?}"),
            ));
        }
        if o.v_max != self.params.v_max {
            return Err(bad(
                "observation.v_max",
                o.v_max.to_string(),
                format!("params.v_max = {}", self.params.v_max),
            ));
        }
        let radar = self.entities[ATTACKER].radar.as_ref();
        let track = radar.and_then(|r| r.track.map(|t| (t, r.target)));
        match (&o.track, track) {
            (None, None) => Ok(()),
            (Some(_), None) => Err(bad(
                "observation.track",
                "set without a radar track",
                "none while the attacker's radar holds no track",
            )),
            (None, Some(_)) => Err(bad(
                "observation.track",
                "none with a radar track",
                "set while the attacker's radar holds a track",
            )),
            (Some(seen), Some((t, target))) => {
                if seen.zeta != t.zeta {
                    return Err(bad(
                        "observation.track.zeta",
                        seen.zeta.to_string(),
                        format!("the track's zeta {}", t.zeta),
                    ));
                }
                let tk = &self.entities[target].kinematics;
                let d = (tk.position - own.position).norm();
                let reach = 2.0 * d * (1.0 + RELATIVE_TOLERANCE) + REGION_TOLERANCE;
                if !seen
                    .displacement
                    .iter()
                    .all(|c| c.is_finite() && c.abs() <= reach)
                {
                    return Err(bad(
                        "observation.track.displacement",
                        format!("{:?} km", seen.displacement),
                        format!(
                            "finite components within 2 d = {reach:.6} km \
                             (a measurement errs by d zeta <= d, d = {d:.6} km)"
                        ),
                    ));
                }
                let own_speed = own.velocity.norm();
                let reach = (2.0 * tk.velocity.norm() + own_speed) * (1.0 + RELATIVE_TOLERANCE)
                    + REGION_TOLERANCE;
                if !seen
                    .relative_velocity
                    .iter()
                    .all(|c| c.is_finite() && c.abs() <= reach)
                {
                    return Err(bad(
                        "observation.track.relative_velocity",
                        format!("{:?} km/s", seen.relative_velocity),
                        format!(
                            "finite components within 2 |v_target| + |v_own| = {reach:.6} km/s"
                        ),
                    ));
                }
                Ok(())
            }
        }
    }
}

/// The longest line of sight between two points of the map, km: the region's diagonal
/// sqrt(2 · 15² + 7.5²) = 22.5 km, with 10 m for the curvature of the Earth (at most 9 m of
/// sagitta across 15 km) and a margin.
const MAP_DIAMETER: f64 = 22.6;

/// `Err` of a restored state: the field, what is wrong, and what is allowed.
fn bad(
    field: impl fmt::Display,
    problem: impl fmt::Display,
    allowed: impl fmt::Display,
) -> SimError {
    SimError::BadSnapshot(format!("{field}: {problem}: allowed {allowed}"))
}

fn finite(v: &Vec3) -> bool {
    v.iter().all(|c| c.is_finite())
}

/// `got` and `want` as `{:?}`, when they differ.
fn debug_differs<T: PartialEq + std::fmt::Debug>(got: &T, want: &T) -> Option<(String, String)> {
    (got != want).then(|| (format!("{got:?}"), format!("{want:?}")))
}

fn vec3(v: &Vec3) -> String {
    format!("({}, {}, {})", v.x, v.y, v.z)
}

fn cylinder(c: &Cylinder) -> String {
    format!("(radius {} km, height {} km)", c.radius, c.height)
}

/// The attacker's own position as it observes it: map coordinates of `p`, with h clamped to
/// the band (h = |p| − R_e of a state clipped to a face can round to 1e-12 outside it; the
/// observation reports the band the state was clipped to, so Eq. 20 stays in [0, 1]).
fn observed_position(p: &Vec3) -> MapPoint {
    let mut m = MapPoint::from_world(p);
    m.h = m.h.clamp(H_MIN, H_MAX);
    m
}

/// A point uniform in the spawn box (docs/model.md Sec. 2).
fn spawn_point<R: Rng + ?Sized>(params: &Params, rng: &mut R) -> Vec3 {
    let w = params.spawn_half_width;
    MapPoint {
        x: rng.random_range(-w..=w),
        y: rng.random_range(-w..=w),
        h: rng.random_range(params.spawn_h_min..=params.spawn_h_max),
    }
    .to_world()
}

/// docs/model.md Sec. 2: the UCAV's and the station's positions, uniform in the spawn box and
/// drawn again while closer than `min_separation`, at most [`SPAWN_TRIES`] times (`None`
/// then).
fn spawn_positions<R: Rng + ?Sized>(params: &Params, rng: &mut R) -> Option<(Vec3, Vec3)> {
    for _ in 0..SPAWN_TRIES {
        let p_u = spawn_point(params, rng);
        let p_s = spawn_point(params, rng);
        if (p_u - p_s).norm() >= params.min_separation {
            return Some((p_u, p_s));
        }
    }
    None
}

/// The last resort of [`Episode::reset`]: the UCAV at the spawn box's corner (−w, −w, h_min)
/// and the station at the opposite one (w, w, h_max), a whole diagonal apart (the vertical
/// difference at the same map distance from the pole is at least h_max − h_min), so at least
/// `min_separation` ≤ half the diagonal.
fn corner_positions(params: &Params) -> (Vec3, Vec3) {
    let w = params.spawn_half_width;
    let low = MapPoint {
        x: -w,
        y: -w,
        h: params.spawn_h_min,
    };
    let high = MapPoint {
        x: w,
        y: w,
        h: params.spawn_h_max,
    };
    (low.to_world(), high.to_world())
}

/// docs/model.md Sec. 2: the initial state from the spawn positions of the UCAV and the
/// station: the station static, the UCAV at V_max along a direction of azimuth U(−π, π) and
/// elevation U(−π/2, π/2).
fn spawn<R: Rng + ?Sized>(params: &Params, rng: &mut R, (p_u, p_s): (Vec3, Vec3)) -> Vec<Entity> {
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
    use std::time::{Duration, Instant};

    fn at(x: f64, y: f64, h: f64) -> Vec3 {
        MapPoint { x, y, h }.to_world()
    }

    /// An episode 5 steps in whose UCAV holds a track on the station and whose station's radar
    /// has seen the UCAV (both radars have tracks, counters and a last decision).
    fn tracked() -> Episode {
        let mut e = Episode::new(Params::default(), 5).unwrap();
        // Flying away from the station 0.5 km behind: both see the other's tail or side.
        let ucav = Kinematics::moving(at(0.5, 0.0, 4.0), Vec3::new(0.3, 0.0, 0.0));
        e.reset_to(ucav, at(0.0, 0.0, 4.0));
        for _ in 0..5 {
            e.step([0.5, 0.0]).unwrap();
        }
        for (i, ent) in e.entities.iter().enumerate() {
            let r = ent.radar.as_ref().unwrap();
            assert!(
                r.track.is_some() && r.detection_steps >= 2,
                "entity {i}: {r:?}"
            );
        }
        assert!(e.observation.track.is_some());
        Episode::restore(&e.snapshot()).expect("a real snapshot restores");
        e
    }

    /// The message of the BadSnapshot that `e`'s snapshot gets.
    fn refused(e: &Episode) -> String {
        match Episode::restore(&e.snapshot()) {
            Err(SimError::BadSnapshot(m)) => m,
            other => panic!("expected BadSnapshot, got {other:?}"),
        }
    }

    /// Each rule of restore, with the field its error names.
    #[test]
    fn restore_names_the_field_of_every_rule() {
        type Mutation = fn(&mut Episode);
        let cases: Vec<(&str, Mutation)> = vec![
            ("rng.state", |e| e.rng = zero_generator()),
            ("rng.state", |e| {
                e.rng =
                    postcard::from_bytes(&postcard::to_stdvec(&(1u128 << 127)).unwrap()).unwrap()
            }),
            ("entities: 1 entities", |e| e.entities.truncate(1)),
            ("entities: 3 entities", |e| {
                let extra = e.entities[1].clone();
                e.entities.push(extra)
            }),
            ("entities[0].kind", |e| {
                e.entities[0].kind = EntityKind::Station
            }),
            ("entities[1].mobility", |e| {
                e.entities[1].mobility = Mobility::Maneuvering
            }),
            ("entities[0].axis_mode", |e| {
                e.entities[0].axis_mode = AxisMode::Vertical
            }),
            ("entities[0].signature", |e| {
                e.entities[0].signature = Signature::Stealth { xi_min: f64::NAN }
            }),
            ("entities[1].signature", |e| {
                e.entities[1].signature = Signature::Stealth { xi_min: 0.5 }
            }),
            ("entities[1].body", |e| e.entities[1].body.radius = 1e9),
            ("entities[0].body", |e| e.entities[0].body.height = -1.0),
            ("entities[1].kinematics.position: (NaN", |e| {
                e.entities[1].kinematics.position.x = f64::NAN
            }),
            ("entities[1].kinematics.position: outside the map", |e| {
                e.entities[1].kinematics.position = at(9.0, 0.0, 4.0)
            }),
            ("entities[0].kinematics.position: outside the map", |e| {
                e.entities[0].kinematics.position = at(0.0, -7.6, 4.0)
            }),
            ("entities[0].kinematics.position: outside the map", |e| {
                e.entities[0].kinematics.position = at(0.0, 0.0, 8.01)
            }),
            ("entities[1].kinematics.position: outside the map", |e| {
                e.entities[1].kinematics.position = Vec3::new(1e7, 0.0, 0.0)
            }),
            ("entities[1].kinematics.position: outside the map", |e| {
                // The mirror image below the equator has the same x, y and h.
                e.entities[1].kinematics.position.z *= -1.0
            }),
            ("entities[0].kinematics.velocity: (", |e| {
                e.entities[0].kinematics.velocity.y = f64::INFINITY
            }),
            ("entities[0].kinematics.velocity: speed", |e| {
                let v = &mut e.entities[0].kinematics.velocity;
                *v *= 1.01 * 0.3 / v.norm()
            }),
            ("entities[1].kinematics.velocity: speed", |e| {
                e.entities[1].kinematics.velocity.x = 1e-3
            }),
            ("entities[0].kinematics.heading", |e| {
                e.entities[0].kinematics.heading = Vec3::zeros()
            }),
            ("entities[1].kinematics.heading", |e| {
                e.entities[1].kinematics.heading.x = f64::NAN
            }),
            ("entities[0].radar: none", |e| e.entities[0].radar = None),
            ("entities[0].radar.target", |e| radar(e, 0).target = 0),
            ("entities[1].radar.target", |e| radar(e, 1).target = 7),
            ("entities[1].radar.rho_max", |e| radar(e, 1).rho_max = 1e6),
            ("entities[0].radar.detection_steps", |e| {
                radar(e, 0).detection_steps = u32::MAX
            }),
            ("entities[1].radar.detected", |e| {
                let r = radar(e, 1);
                r.detected = true;
                r.detection_steps = 0;
            }),
            ("entities[0].radar.track: none after a detection", |e| {
                let r = radar(e, 0);
                r.detected = true;
                r.track = None;
            }),
            ("entities[0].radar.track.zeta", |e| track(e, 0).zeta = 1.5),
            ("entities[0].radar.track.zeta", |e| {
                track(e, 0).zeta = f64::NAN
            }),
            ("entities[1].radar.track.zeta", |e| track(e, 1).zeta = 0.01),
            ("entities[0].radar.track.index", |e| track(e, 0).index = 0),
            ("entities[1].radar.track.index", |e| {
                track(e, 1).index = u32::MAX
            }),
            ("entities[0].radar.track.misses", |e| track(e, 0).misses = 4),
            ("entities[0].radar.track.misses", |e| {
                let r = radar(e, 0);
                r.detected = false;
                r.track.as_mut().unwrap().misses = 0;
            }),
            ("steps: 401 is past the step limit 400", |e| e.steps = 401),
            ("outcome", |e| e.steps = 400),
            ("outcome", |e| e.outcome = Some(Outcome::Timeout)),
            ("outcome", |e| e.outcome = Some(Outcome::Located)),
            ("collided", |e| e.collided = true),
            ("collided", |e| e.outcome = Some(Outcome::Destroyed)),
            ("last_decision: none after a step", |e| {
                e.last_decision = None
            }),
            ("last_decision.0", |e| {
                e.last_decision.as_mut().unwrap().0 = Vec3::new(2.0, 0.0, 0.0)
            }),
            ("last_decision.1", |e| {
                e.last_decision.as_mut().unwrap().1 = Vec3::new(1e7, 0.0, 0.0)
            }),
            ("reward_terms.boundary", |e| {
                e.reward_terms.boundary = f64::NAN
            }),
            ("reward_terms.boundary", |e| e.reward_terms.boundary = -7.0),
            ("reward_terms.tracking", |e| e.reward_terms.tracking = 5.0),
            ("reward_terms.sacrifice", |e| {
                e.reward_terms.sacrifice = 100.0
            }),
            ("observation.position", |e| e.observation.position.x += 1e-6),
            ("observation.velocity", |e| {
                e.observation.velocity[2] = f64::NAN
            }),
            ("observation.v_max", |e| e.observation.v_max = 0.0),
            ("observation.track: none with a radar track", |e| {
                e.observation.track = None
            }),
            ("observation.track.zeta", |e| {
                e.observation.track.as_mut().unwrap().zeta = 0.9
            }),
            // Issue 14 item 3, from the model's side: a track displacement of 1e7 km.
            ("observation.track.displacement", |e| {
                e.observation.track.as_mut().unwrap().displacement[0] = 1e7
            }),
            ("observation.track.relative_velocity", |e| {
                e.observation.track.as_mut().unwrap().relative_velocity[1] = f64::NEG_INFINITY
            }),
        ];
        let base = tracked();
        for (want, mutate) in cases {
            let mut e = base.clone();
            mutate(&mut e);
            let m = refused(&e);
            assert!(m.starts_with(want), "{want}: {m}");
            assert!(m.contains("allowed"), "{m}");
        }

        // Bytes after the state.
        let mut bytes = base.snapshot();
        bytes.push(0);
        match Episode::restore(&bytes) {
            Err(SimError::BadSnapshot(m)) => {
                assert!(m.starts_with("snapshot: 1 bytes after"), "{m}")
            }
            other => panic!("{other:?}"),
        }

        // After a reset: counters and the last step's traces must be clear.
        let mut fresh = Episode::new(Params::default(), 3).unwrap();
        fresh.reward_terms.tracking = 0.5;
        assert!(refused(&fresh).starts_with("reward_terms: "));
        let mut fresh = Episode::new(Params::default(), 3).unwrap();
        fresh.last_decision = Some((Vec3::x(), Vec3::x()));
        assert!(refused(&fresh).starts_with("last_decision: set after a reset"));
        let mut fresh = Episode::new(Params::default(), 3).unwrap();
        fresh.observation.track = Some(TrackObservation {
            displacement: [0.0; 3],
            relative_velocity: [0.0; 3],
            zeta: 0.2,
        });
        assert!(refused(&fresh).starts_with("observation.track: set without"));

        // Parameters are checked first, by Params::validate.
        let mut e = base.clone();
        e.params.min_separation = 1e9;
        assert!(matches!(
            Episode::restore(&e.snapshot()),
            Err(SimError::InvalidParameter {
                field: "min_separation",
                ..
            })
        ));
    }

    fn radar(e: &mut Episode, i: usize) -> &mut Radar {
        e.entities[i].radar.as_mut().unwrap()
    }

    fn track(e: &mut Episode, i: usize) -> &mut crate::Track {
        radar(e, i).track.as_mut().unwrap()
    }

    /// A generator whose state is 0: it draws only zeros.
    fn zero_generator() -> EpisodeRng {
        postcard::from_bytes(&postcard::to_stdvec(&0u128).unwrap()).unwrap()
    }

    /// Issue 14 item 2: a snapshot whose generator state is 0 is refused; and should such a
    /// generator get into an episode anyway, step and reset still end (the draws are
    /// budgeted, the spawn bounded).
    #[test]
    fn zero_generator_is_refused_and_cannot_hang() {
        let mut e = tracked();
        e.rng = zero_generator();
        let m = refused(&e);
        assert!(m.starts_with("rng.state: 0x0 is even"), "{m}");

        let start = Instant::now();
        e.step([0.0, 0.0]).unwrap();
        e.reset(None);
        let mut separated = e.clone();
        separated.params.min_separation = 5.0;
        separated.rng = zero_generator();
        let before = separated.clone();
        let err = separated.try_reset(None).unwrap_err();
        assert!(
            matches!(
                err,
                SimError::InvalidParameter {
                    field: "min_separation",
                    ..
                }
            ),
            "{err}"
        );
        assert_eq!(separated, before, "a failed try_reset changes nothing");
        separated.reset(None);
        let (u, s) = (
            separated.entities[0].kinematics.position,
            separated.entities[1].kinematics.position,
        );
        assert!(
            (u - s).norm() >= 5.0,
            "the corner fallback keeps the separation"
        );
        assert_eq!((u, s), corner_positions(&separated.params));
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "{:?}",
            start.elapsed()
        );
    }

    /// Issue 14 item 8: steps = step_limit = u32::MAX with no outcome would wrap the step count
    /// (release) and never time out: refused. One step before that limit is a real state, and
    /// its last step ends it at u32::MAX without wrapping.
    #[test]
    fn counters_at_the_u32_limit() {
        let mut e = tracked();
        e.params.step_limit = u32::MAX;
        e.steps = u32::MAX;
        let m = refused(&e);
        assert!(
            m.starts_with("outcome: None after 4294967295 of 4294967295 steps"),
            "{m}"
        );
        e.outcome = Some(Outcome::Timeout);
        let mut ended = Episode::restore(&e.snapshot()).expect("an ended episode at the limit");
        assert!(matches!(
            ended.step([0.0, 0.0]),
            Err(SimError::EpisodeEnded { .. })
        ));

        e.outcome = None;
        e.steps = u32::MAX - 1;
        let mut last = Episode::restore(&e.snapshot()).unwrap();
        let r = last.step([0.0, 0.0]).unwrap();
        assert_eq!(r.info.step, u32::MAX);
        assert!(r.truncated || r.terminated, "{:?}", r.info.outcome);
        Episode::restore(&last.snapshot()).expect("the state it reached restores");
    }

    /// Issue 14 item 1: the request that wedged the server is refused by validation, naming
    /// min_separation; a spawn box just above the floor works.
    #[test]
    fn degenerate_spawn_box_is_refused() {
        let wedge = Params {
            spawn_half_width: 0.0,
            spawn_h_min: 2.0,
            spawn_h_max: 2.000_000_000_000_4,
            min_separation: 1e-13,
            ..Params::default()
        };
        let e = Episode::new(wedge.clone(), 1).unwrap_err();
        match &e {
            SimError::InvalidParameter { field, allowed, .. } => {
                assert_eq!(*field, "min_separation");
                assert!(allowed.contains("1e-6 km"), "{allowed}");
            }
            other => panic!("{other:?}"),
        }
        // Without a separation the same box is fine (no rejection loop).
        Episode::new(
            Params {
                min_separation: 0.0,
                ..wedge.clone()
            },
            1,
        )
        .unwrap();
        // Just above the floor of 1e-6 km, at the largest separation allowed.
        let tiny = Params {
            spawn_h_max: 2.0 + 3e-6,
            min_separation: 1e-6,
            ..wedge
        };
        let mut e = Episode::new(tiny, 1).unwrap();
        for _ in 0..200 {
            e.try_reset(None).unwrap();
            let d = (e.entities[0].kinematics.position - e.entities[1].kinematics.position).norm();
            assert!(d >= 1e-6, "{d}");
        }
    }

    /// The acceptance probability behind SPAWN_TRIES, measured: at the largest separation
    /// allowed, flat, thin, tall and default boxes all accept more than 0.0083 of the draws,
    /// and the corner fallback is at least the separation apart.
    #[test]
    fn spawn_acceptance_stays_above_the_bound() {
        let shapes = [
            (7.2, 2.125, 5.875),
            (7.5, 0.5, 0.5),
            (0.0, 0.5, 8.0),
            (1.0, 3.0, 5.0),
            (1e-6, 4.0, 4.0),
            (0.0, 4.0, 4.0 + 1e-6),
            (7.5, 0.5, 8.0),
        ];
        let mut rng = rng_from_seed(1);
        for (w, h_min, h_max) in shapes {
            let mut p = Params {
                spawn_half_width: w,
                spawn_h_min: h_min,
                spawn_h_max: h_max,
                ..Params::default()
            };
            p.min_separation = 0.5 * p.spawn_diagonal();
            p.validate().unwrap();
            let n = 20_000;
            let accepted = (0..n)
                .filter(|_| {
                    let a = spawn_point(&p, &mut rng);
                    let b = spawn_point(&p, &mut rng);
                    (a - b).norm() >= p.min_separation
                })
                .count();
            let rate = accepted as f64 / f64::from(n);
            assert!(rate > 0.0083 * 2.0, "{w} {h_min} {h_max}: {rate}");
            let (a, b) = corner_positions(&p);
            assert!((a - b).norm() >= p.min_separation, "{w} {h_min} {h_max}");
        }
    }

    /// Restore accepts what the model reaches: snapshots along whole episodes of every level
    /// and rule set, ended ones included.
    #[test]
    fn restore_accepts_every_reached_state() {
        for (i, level) in crate::Level::ALL.into_iter().enumerate() {
            for rules in RuleSet::ALL {
                let params = Params {
                    located_after: if i % 2 == 0 { 0 } else { 20 },
                    min_separation: if i == 3 { 4.0 } else { 0.0 },
                    rho_max: 4.0,
                    ..Params::for_level(level, rules)
                };
                let mut e = Episode::new(params, 40 + i as u64).unwrap();
                let mut rng = rng_from_seed(i as u64);
                for n in 0..6000 {
                    let action = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                    if e.step(action).is_err() {
                        Episode::restore(&e.snapshot()).expect("an ended episode");
                        e.reset(None);
                    }
                    if n % 7 == 0 {
                        let back = Episode::restore(&e.snapshot())
                            .unwrap_or_else(|err| panic!("{level} {rules} step {n}: {err}"));
                        assert_eq!(back, e);
                    }
                }
            }
        }
    }
}
