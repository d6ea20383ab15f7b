//! Episode lifecycle, outcomes, spawn ranges, observation and info rules of docs/model.md Sec. 2,
//! 7 and 9, on hand-placed encounters.

use explorer_model::{
    CollisionSampling, Episode, Kinematics, Level, MapPoint, Outcome, Params, RuleSet, SimError,
    Vec3, ATTACKER, DEFENDER, EARTH_RADIUS,
};

fn at(x: f64, y: f64, h: f64) -> Vec3 {
    MapPoint { x, y, h }.to_world()
}

fn east(speed: f64, position: Vec3) -> Kinematics {
    Kinematics::moving(position, Vec3::new(speed, 0.0, 0.0))
}

/// The action that accelerates along +X (azimuth 0, elevation 0).
const EAST: [f64; 2] = [0.0, 0.0];

#[test]
fn spawn_ranges_and_initial_speed() {
    let mut e = Episode::new(Params::default(), 3).unwrap();
    for _ in 0..2000 {
        e.reset(None);
        for ent in e.entities() {
            let m = MapPoint::from_world(&ent.kinematics.position);
            assert!(m.x.abs() <= 7.2 && m.y.abs() <= 7.2, "{m:?}");
            assert!(
                (2.125..=5.875).contains(&m.h)
                    || (m.h - 2.125).abs() < 1e-9
                    || (m.h - 5.875).abs() < 1e-9,
                "{m:?}"
            );
        }
        let u = e.attacker().kinematics.velocity.norm();
        assert!((u - 0.3).abs() < 1e-12);
        assert_eq!(e.defender().kinematics.velocity, Vec3::zeros());
        assert_eq!(e.steps(), 0);
        assert_eq!(e.outcome(), None);
    }
}

#[test]
fn spawn_inside_radar_range_starts_with_a_track() {
    let mut e = Episode::new(Params::default(), 1).unwrap();
    let o = e.reset_to(east(0.3, at(0.0, 0.0, 4.0)), at(2.0, 0.0, 4.0));
    assert!(o.target_tracked());
    assert_eq!(o.track.unwrap().zeta, 0.2, "a new track opens at zeta_max");
    assert!(e.info().detected);
    let o = e.reset_to(east(0.3, at(0.0, 0.0, 4.0)), at(3.5, 0.0, 4.0));
    assert!(!o.target_tracked());
    assert_eq!(o.to_vector()[3..6], [0.0, 0.0, 0.0]);
}

#[test]
fn head_on_collision_ends_destroyed_with_the_sacrifice_reward() {
    let mut e = Episode::new(Params::default(), 1).unwrap();
    // 0.5 km apart, flying at the station at 0.3 km/s: after one cycle 0.2 km apart, inside
    // the code-derived threshold L_u + L_s = 0.15 + 0.225 = 0.375 km (both on their sides).
    e.reset_to(east(0.3, at(0.0, 0.0, 4.0)), at(0.5, 0.0, 4.0));
    let r = e.step(EAST).unwrap();
    assert_eq!(r.info.outcome, Some(Outcome::Destroyed));
    assert!(r.terminated && !r.truncated);
    assert!(r.info.collided);
    assert_eq!(r.info.reward_terms.sacrifice, 100.0);
    assert!(
        (r.reward - (100.0 + r.info.reward_terms.tracking + r.info.reward_terms.boundary)).abs()
            < 1e-12
    );
    // Stepping an ended episode is an error until reset.
    assert_eq!(
        e.step(EAST),
        Err(SimError::EpisodeEnded {
            outcome: Outcome::Destroyed
        })
    );
    e.reset(None);
    assert!(e.step(EAST).is_ok());
}

#[test]
fn swept_sampling_catches_a_fly_through_that_discrete_misses() {
    // Table 1 bodies (threshold 0.12 km side on). The UCAV starts 0.15 km west of the station
    // at 0.3 km/s and, after one 1 s cycle, is ~0.15 km east of it: discrete sampling sees
    // two misses, the swept segment passes through the station.
    for (sampling, want) in [
        (CollisionSampling::Discrete, None),
        (CollisionSampling::Swept, Some(Outcome::Destroyed)),
    ] {
        let mut p = Params::for_level(Level::D0, RuleSet::Physical);
        p.collision_sampling = sampling;
        let mut e = Episode::new(p, 1).unwrap();
        e.reset_to(east(0.3, at(-0.15, 0.0, 4.0)), at(0.0, 0.0, 4.0));
        let r = e.step(EAST).unwrap();
        let past = MapPoint::from_world(&e.attacker().kinematics.position);
        assert!(past.x > 0.12, "flew past: {past:?}");
        assert_eq!(r.info.outcome, want, "{sampling:?}");
        assert_eq!(r.info.collision_sampling, sampling);
    }
}

#[test]
fn timeout_is_truncation_at_the_step_limit() {
    let p = Params {
        step_limit: 5,
        ..Params::default()
    };
    let mut e = Episode::new(p, 1).unwrap();
    // Far apart, flying away: no collision.
    e.reset_to(east(0.3, at(0.0, 0.0, 4.0)), at(-7.0, -7.0, 3.0));
    for i in 1..=5 {
        let r = e.step(EAST).unwrap();
        assert_eq!(r.info.step, i);
        assert_eq!(r.truncated, i == 5);
        assert!(!r.terminated);
    }
    assert_eq!(e.outcome(), Some(Outcome::Timeout));
}

#[test]
fn located_after_n_detection_steps_when_enabled() {
    let p = Params {
        located_after: 3,
        ..Params::default()
    };
    let mut e = Episode::new(p, 1).unwrap();
    // Hover near the station without hitting it: 2 km north, flying east slowly along y = 2.
    e.reset_to(east(0.05, at(-0.5, 2.0, 4.0)), at(0.0, 0.0, 4.0));
    assert_eq!(e.info().detection_steps, 1, "the reset's radar pass counts");
    let r = e.step(EAST).unwrap();
    assert_eq!((r.info.detection_steps, r.info.outcome), (2, None));
    let r = e.step(EAST).unwrap();
    assert_eq!(
        (r.info.detection_steps, r.info.outcome),
        (3, Some(Outcome::Located))
    );
    assert!(r.terminated);
}

#[test]
fn located_rule_is_off_by_default() {
    let mut e = Episode::new(Params::default(), 1).unwrap();
    e.reset_to(east(0.05, at(-0.5, 2.0, 4.0)), at(0.0, 0.0, 4.0));
    for _ in 0..60 {
        let r = e.step([0.0, 1.0]).unwrap();
        assert_ne!(r.info.outcome, Some(Outcome::Located));
        if r.info.outcome.is_some() {
            break;
        }
    }
}

#[test]
fn privileged_truth_only_when_enabled() {
    let mut e = Episode::new(Params::default(), 9).unwrap();
    assert!(e.step(EAST).unwrap().info.truth.is_none());
    let p = Params {
        privileged_info: true,
        ..Params::default()
    };
    let mut e = Episode::new(p, 9).unwrap();
    e.reset_to(east(0.3, at(0.0, 0.0, 4.0)), at(0.0, 5.0, 4.0));
    let t = e.step(EAST).unwrap().info.truth.unwrap();
    // The action points east, the station lies north: q = π/2 → BHA 0.5.
    assert!((t.behaviour_angle - 0.5).abs() < 1e-12);
    let u = MapPoint::from_world(&e.entities()[ATTACKER].kinematics.position);
    let s = MapPoint::from_world(&e.entities()[DEFENDER].kinematics.position);
    assert!((t.displacement[0] - (s.x - u.x)).abs() < 1e-12);
    assert!(
        (t.distance
            - (e.entities()[DEFENDER].kinematics.position
                - e.entities()[ATTACKER].kinematics.position)
                .norm())
        .abs()
            < 1e-12
    );
}

#[test]
fn without_a_track_the_observation_assumes_a_static_target() {
    let mut e = Episode::new(Params::default(), 4).unwrap();
    let o = e.reset_to(east(0.3, at(0.0, 0.0, 4.0)), at(-7.0, -7.0, 3.0));
    let v = o.to_vector();
    assert_eq!(v[0..3], [0.5, 0.5, 3.5 / 7.5]);
    assert_eq!(v[3..6], [0.0, 0.0, 0.0]);
    assert!((v[6] + 1.0).abs() < 1e-12 && v[7] == 0.0 && v[8] == 0.0);
}

#[test]
fn boundary_is_clipped_not_reset() {
    let mut e = Episode::new(Params::default(), 4).unwrap();
    e.reset_to(east(0.3, at(7.4, 0.0, 4.0)), at(-7.0, -7.0, 3.0));
    let r = e.step(EAST).unwrap();
    let m = MapPoint::from_world(&e.attacker().kinematics.position);
    assert!((m.x - 7.5).abs() < 1e-9, "clipped to the face: {m:?}");
    assert!(
        e.attacker().kinematics.velocity.x.abs() < 1e-12,
        "outward component removed"
    );
    assert!(
        (r.info.reward_terms.boundary + 1.0).abs() < 1e-9,
        "on the face esR = −1"
    );
    assert_eq!(r.info.outcome, None);
    assert!(e.attacker().kinematics.position.norm() > EARTH_RADIUS);
}
