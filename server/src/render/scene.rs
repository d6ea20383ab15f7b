//! What one picture shows, as plain data: the state of an episode now (step, τ, outcome,
//! both entities, the radar track and its ζ, the last reward and its terms, the rule set) and
//! its trajectory so far. Built from an [`Episode`] and its [`TrajectoryRecorder`]; drawing
//! needs nothing else, and the struct serializes for clients that draw it themselves.

use serde::{Deserialize, Serialize};

use super::history::{Sample, TrajectoryRecorder};
use explorer_model::{
    CollisionSampling, Entity, Episode, Level, MapPoint, Outcome, RewardTerms, RuleSet,
};

/// One entity as the picture shows it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EntityView {
    /// True position in map coordinates, km.
    pub position: MapPoint,
    /// Velocity in OXYZ, km/s (at the pole X and Y are the map's x and y).
    pub velocity: [f64; 3],
    /// Speed |v|, km/s.
    pub speed: f64,
    /// Rate of climb, the velocity along the local vertical, km/s.
    pub climb_rate: f64,
    /// Radius of the collision cylinder, km.
    pub body_radius: f64,
}

impl EntityView {
    fn of(entity: &Entity) -> EntityView {
        let k = &entity.kinematics;
        let up = k.position.normalize();
        EntityView {
            position: MapPoint::from_world(&k.position),
            velocity: [k.velocity.x, k.velocity.y, k.velocity.z],
            speed: k.velocity.norm(),
            climb_rate: k.velocity.dot(&up),
            body_radius: entity.body.radius,
        }
    }
}

/// The UCAV radar's track on the station, as the attacker measures it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackView {
    /// Estimated station position (own position + estimated displacement), km.
    pub estimate: MapPoint,
    /// The track's quality factor ζ.
    pub zeta: f64,
    /// Distance between the estimate and the true station position, km.
    pub error: f64,
}

/// Everything one frame of the display shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// A line for the panel's header (e.g. the episode's id or the policy), if any.
    pub caption: Option<String>,
    /// Steps taken since the reset.
    pub step: u32,
    /// The episode's step limit.
    pub step_limit: u32,
    /// Operating cycle τ, s.
    pub tau: f64,
    /// The level whose τ and step limit these are, if any.
    pub level: Option<Level>,
    /// The rule set.
    pub rules: RuleSet,
    /// Collision sampling in force.
    pub collision_sampling: CollisionSampling,
    /// Detection steps after which the episode ends `located` (0 = off).
    pub located_after: u32,
    /// The outcome, once the episode has ended.
    pub outcome: Option<Outcome>,
    /// Maximum radar range ρ_max, km.
    pub rho_max: f64,
    /// V_max, km/s.
    pub v_max: f64,
    /// l = V_max τ, the width of the boundary-penalty band of Eq. 21, km.
    pub boundary_band: f64,
    /// The UCAV.
    pub ucav: EntityView,
    /// The observation station.
    pub station: EntityView,
    /// The UCAV radar's track, while one exists.
    pub track: Option<TrackView>,
    /// Whether the UCAV's radar detected the station on the latest pass.
    pub detected: bool,
    /// Steps of the episode on which the UCAV's radar detected the station.
    pub detection_steps: u32,
    /// Whether the station's radar detected the UCAV on the latest pass.
    pub station_detects: bool,
    /// True UCAV–station distance, km.
    pub distance: f64,
    /// The terms of the last step's reward (all 0 after the reset).
    pub reward: RewardTerms,
    /// The sum of the episode's rewards so far (from the trajectory).
    pub total_return: f64,
    /// The trajectory so far, in step order.
    pub trail: Vec<Sample>,
}

impl Scene {
    /// The scene of `episode` now, with the trajectory `history` has recorded.
    pub fn new(episode: &Episode, history: &TrajectoryRecorder) -> Scene {
        Scene {
            trail: history.samples().to_vec(),
            ..Scene::state(episode, history.total_return())
        }
    }

    /// The scene of `episode` now without its trajectory (an empty trail), given the return
    /// so far.
    pub fn state(episode: &Episode, total_return: f64) -> Scene {
        let params = episode.params();
        let info = episode.info();
        let ucav = EntityView::of(episode.attacker());
        let station = EntityView::of(episode.defender());
        let truth = episode.truth();
        let track = episode.observation().track.map(|t| {
            let own = ucav.position;
            let estimate = MapPoint {
                x: own.x + t.displacement[0],
                y: own.y + t.displacement[1],
                h: own.h + t.displacement[2],
            };
            let d = estimate.displacement_to(station.position);
            TrackView {
                estimate,
                zeta: t.zeta,
                error: (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
            }
        });
        let level = Level::ALL
            .into_iter()
            .find(|l| l.tau() == params.tau && l.step_limit() == params.step_limit);
        Scene {
            caption: None,
            step: info.step,
            step_limit: params.step_limit,
            tau: params.tau,
            level,
            rules: info.rules,
            collision_sampling: info.collision_sampling,
            located_after: params.located_after,
            outcome: info.outcome,
            rho_max: params.rho_max,
            v_max: params.v_max,
            boundary_band: params.cycle_distance(),
            ucav,
            station,
            track,
            detected: info.detected,
            detection_steps: info.detection_steps,
            station_detects: episode
                .defender()
                .radar
                .as_ref()
                .is_some_and(|r| r.detected),
            distance: truth.distance,
            reward: info.reward_terms,
            total_return,
            trail: Vec::new(),
        }
    }

    /// The same scene with `caption` in the panel's header.
    pub fn with_caption(mut self, caption: impl Into<String>) -> Scene {
        self.caption = Some(caption.into());
        self
    }

    /// Whether the UCAV's radar holds a track on the station.
    pub fn tracked(&self) -> bool {
        self.track.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use explorer_model::Params;

    #[test]
    fn a_scene_reports_the_episode_it_was_taken_from() {
        let mut params = Params::for_level(Level::D1, RuleSet::Physical);
        params.located_after = 50;
        let mut e = Episode::new(params, 3).expect("valid params");
        let mut h = TrajectoryRecorder::new();
        h.record(&e);
        for _ in 0..4 {
            e.step([0.25, -0.5]).expect("running");
            h.record(&e);
        }
        let s = Scene::new(&e, &h).with_caption("test");
        assert_eq!(s.caption.as_deref(), Some("test"));
        assert_eq!((s.step, s.step_limit, s.tau), (4, 800, 0.5));
        assert_eq!(s.level, Some(Level::D1));
        assert_eq!(s.rules, RuleSet::Physical);
        assert_eq!(s.collision_sampling, CollisionSampling::Swept);
        assert_eq!(s.located_after, 50);
        assert_eq!(s.trail.len(), 5);
        assert_eq!(s.trail[4].ucav, s.ucav.position);
        assert_eq!(s.reward, e.info().reward_terms);
        assert_eq!(s.tracked(), e.observation().target_tracked());
        assert!((s.ucav.speed - e.attacker().kinematics.velocity.norm()).abs() < 1e-15);
        assert_eq!(s.station.speed, 0.0);
        assert!((s.distance - e.truth().distance).abs() < 1e-12);
        assert!((s.boundary_band - 0.15).abs() < 1e-12);
    }

    #[test]
    fn a_custom_cycle_has_no_level() {
        let mut params = Params::for_level(Level::D0, RuleSet::Paper);
        params.step_limit = 123;
        let e = Episode::new(params, 1).expect("valid params");
        let s = Scene::new(&e, &TrajectoryRecorder::new());
        assert_eq!(s.level, None);
        assert!(s.trail.is_empty());
    }

    #[test]
    fn the_track_estimate_is_own_position_plus_the_measured_displacement() {
        // Search seeds for an episode that spawns inside radar range, so it starts tracked.
        let (e, obs) = (0..200)
            .find_map(|seed| {
                let e = Episode::new(Params::default(), seed).expect("valid params");
                let obs = e.observation();
                obs.track.map(|t| (e, t))
            })
            .expect("some seed spawns in range");
        let s = Scene::new(&e, &TrajectoryRecorder::new());
        let t = s.track.expect("tracked");
        assert_eq!(t.zeta, obs.zeta);
        assert!((t.estimate.x - (s.ucav.position.x + obs.displacement[0])).abs() < 1e-12);
        assert!((t.estimate.h - (s.ucav.position.h + obs.displacement[2])).abs() < 1e-12);
        assert!(t.error > 0.0 && t.error < s.distance);
    }
}
