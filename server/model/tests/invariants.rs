//! Property tests of the model's invariants: speed ≤ V_max, acceleration inside the overload
//! box, position inside the map, ζ in [ζ_min, 1], every reward term inside its analytic
//! bounds, no NaN from any finite action, exactly one outcome per ended episode.

use explorer_model::{
    direction, maneuver, Episode, Level, MapPoint, Params, RuleSet, Vec3, HALF_WIDTH, H_MAX, H_MIN,
};
use proptest::prelude::*;

const TOL: f64 = 1e-9;

fn level() -> impl Strategy<Value = Level> {
    prop::sample::select(Level::ALL.to_vec())
}

fn rules() -> impl Strategy<Value = RuleSet> {
    prop::sample::select(RuleSet::ALL.to_vec())
}

fn inside(m: &MapPoint) -> bool {
    m.x.abs() <= HALF_WIDTH + TOL
        && m.y.abs() <= HALF_WIDTH + TOL
        && m.h >= H_MIN - TOL
        && m.h <= H_MAX + TOL
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(5000))]

    /// One maneuver from any state in the region, any speed up to V_max (0 included), any
    /// heading, any direction and any admissible τ.
    #[test]
    fn maneuver_keeps_speed_acceleration_and_position_bounds(
        x in -7.5f64..=7.5, y in -7.5f64..=7.5, h in 0.5f64..=8.0,
        speed in prop_oneof![Just(0.0), Just(0.3), 0.0f64..=0.3],
        v_az in -3.2f64..3.2, v_el in -1.6f64..1.6,
        d_az in -3.2f64..3.2, d_el in -1.6f64..1.6,
        tau in prop_oneof![Just(1.0), Just(0.5), Just(0.2), Just(0.1), 0.074f64..=2.0],
    ) {
        let params = Params { tau, ..Params::default() };
        let p = MapPoint { x, y, h }.to_world();
        let heading = direction(v_az, v_el);
        let v = heading * speed;
        let d = direction(d_az, d_el);
        let m = maneuver(&p, &v, &heading, &d, &params);
        prop_assert!(m.velocity.norm() <= params.v_max * (1.0 + 1e-12), "speed {}", m.velocity.norm());
        let local = m.frame.to_local(&m.acceleration);
        for i in 0..3 {
            prop_assert!(local[i].abs() <= m.overload_box[i] * (1.0 + 1e-9),
                "axis {i}: |{}| > {}", local[i], m.overload_box[i]);
        }
        prop_assert!(inside(&MapPoint::from_world(&m.position)));
        prop_assert!(m.position.iter().chain(m.velocity.iter()).all(|c| c.is_finite()));
    }

}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Whole episodes under arbitrary finite actions (huge ones included: they are clipped).
    #[test]
    fn episodes_keep_every_invariant(
        level in level(), rules in rules(), seed in any::<u64>(),
        actions in prop::collection::vec((-1e6f64..1e6, -1e6f64..1e6), 1..64),
        privileged in any::<bool>(),
    ) {
        let params = Params { privileged_info: privileged, ..Params::for_level(level, rules) };
        let l = params.cycle_distance();
        let es_floor = if 2.0 * l < 7.5 { -3.0 } else { -6.0 };
        let mut e = Episode::new(params.clone(), seed).unwrap();
        let mut outcomes = 0;
        for i in 0..params.step_limit as usize {
            let (a0, a1) = actions[i % actions.len()];
            let r = e.step([a0, a1]).unwrap();
            let u = e.attacker();
            prop_assert!(u.kinematics.velocity.norm() <= params.v_max * (1.0 + 1e-12));
            prop_assert!(inside(&MapPoint::from_world(&u.kinematics.position)));
            if let Some(t) = r.observation.track {
                prop_assert!(t.zeta >= params.zeta_min - 1e-15 && t.zeta <= 1.0, "zeta {}", t.zeta);
            }
            let v = r.observation.to_vector();
            prop_assert!(v.iter().all(|c| c.is_finite()));
            prop_assert!(v[..3].iter().all(|c| (0.0..=1.0).contains(c)), "own position {:?}", &v[..3]);
            prop_assert!(r.reward.is_finite());
            let terms = r.info.reward_terms;
            prop_assert!(terms.boundary <= 0.0 && terms.boundary >= es_floor - 1e-12, "esR {}", terms.boundary);
            prop_assert!(terms.tracking <= 1.0 && terms.tracking >= -(3f64.sqrt()) - 1e-12, "trR {}", terms.tracking);
            prop_assert!(terms.sacrifice == 0.0 || terms.sacrifice == 100.0);
            prop_assert_eq!(r.info.truth.is_some(), privileged);
            if let Some(t) = r.info.truth {
                prop_assert!((0.0..=1.0).contains(&t.behaviour_angle));
            }
            // Exactly one of: still running, terminated, truncated.
            prop_assert!(!(r.terminated && r.truncated));
            prop_assert_eq!(r.terminated || r.truncated, r.info.outcome.is_some());
            if r.info.outcome.is_some() {
                outcomes += 1;
                prop_assert!(e.step([0.0, 0.0]).is_err());
                break;
            }
        }
        prop_assert_eq!(outcomes, 1, "an episode that reaches its step limit has ended");
    }
}

#[test]
fn zero_speed_keeps_the_last_heading() {
    // A UCAV at rest (after clipping, say) accelerates within the frame of its last heading.
    let params = Params::default();
    let p = MapPoint {
        x: 0.0,
        y: 0.0,
        h: 4.0,
    }
    .to_world();
    let heading = Vec3::new(0.0, 1.0, 0.0);
    let m = maneuver(
        &p,
        &Vec3::zeros(),
        &heading,
        &Vec3::new(0.0, 1.0, 0.0),
        &params,
    );
    // Along the nose the radial bound g (n_q − sin 0) = 0.0784 applies: v' = 0.0784 km/s.
    assert!((m.velocity - Vec3::new(0.0, 0.0784, 0.0)).norm() < 1e-12);
}
