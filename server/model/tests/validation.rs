//! Every validation error of the model names the field and the allowed range.

use explorer_model::{Episode, Level, Params, RuleSet, SimError};

fn invalid(p: Params) -> SimError {
    Episode::new(p, 0).expect_err("must be rejected")
}

fn field_of(e: &SimError) -> &'static str {
    match e {
        SimError::InvalidParameter { field, .. } => field,
        SimError::TauBelowBound { .. } => "tau",
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn every_parameter_is_checked() {
    let base = Params::default();
    let cases: Vec<(&str, Params)> = vec![
        (
            "tau",
            Params {
                tau: -1.0,
                ..base.clone()
            },
        ),
        (
            "tau",
            Params {
                tau: f64::NAN,
                ..base.clone()
            },
        ),
        (
            "tau",
            Params {
                tau: 2.5,
                ..base.clone()
            },
        ),
        (
            "step_limit",
            Params {
                step_limit: 0,
                ..base.clone()
            },
        ),
        (
            "v_max",
            Params {
                v_max: 0.0,
                ..base.clone()
            },
        ),
        (
            "n_f",
            Params {
                n_f: -8.0,
                ..base.clone()
            },
        ),
        (
            "n_f",
            Params {
                n_f: 0.5,
                ..base.clone()
            },
        ),
        (
            "n_q",
            Params {
                n_q: -1.0,
                ..base.clone()
            },
        ),
        (
            "g",
            Params {
                g: f64::INFINITY,
                ..base.clone()
            },
        ),
        (
            "xi_min",
            Params {
                xi_min: 0.0,
                ..base.clone()
            },
        ),
        (
            "xi_min",
            Params {
                xi_min: 1.5,
                ..base.clone()
            },
        ),
        (
            "rho_max",
            Params {
                rho_max: -3.0,
                ..base.clone()
            },
        ),
        (
            "tau_r",
            Params {
                tau_r: 0.0,
                ..base.clone()
            },
        ),
        (
            "zeta_max",
            Params {
                zeta_max: 1.2,
                ..base.clone()
            },
        ),
        (
            "zeta_min",
            Params {
                zeta_min: 0.3,
                ..base.clone()
            },
        ),
        (
            "pdps_f",
            Params {
                pdps_f: 1.1,
                ..base.clone()
            },
        ),
        (
            "pdps_k",
            Params {
                pdps_k: 0.0,
                ..base.clone()
            },
        ),
        (
            "pdps_psi_std",
            Params {
                pdps_psi_std: -0.1,
                ..base.clone()
            },
        ),
        (
            "ucav_body.radius",
            Params {
                ucav_body: explorer_model::Cylinder {
                    radius: 0.0,
                    height: 0.1,
                },
                ..base.clone()
            },
        ),
        (
            "station_body.height",
            Params {
                station_body: explorer_model::Cylinder {
                    radius: 0.1,
                    height: -1.0,
                },
                ..base.clone()
            },
        ),
        (
            "spawn_half_width",
            Params {
                spawn_half_width: 8.0,
                ..base.clone()
            },
        ),
        (
            "spawn_h_min",
            Params {
                spawn_h_min: 0.1,
                ..base.clone()
            },
        ),
        (
            "spawn_h_max",
            Params {
                spawn_h_max: 2.0,
                ..base.clone()
            },
        ),
        (
            "min_separation",
            Params {
                min_separation: 50.0,
                ..base.clone()
            },
        ),
        (
            "v_max",
            Params {
                v_max: 1.1e6,
                ..base.clone()
            },
        ),
        (
            "g",
            Params {
                g: f64::MAX,
                ..base.clone()
            },
        ),
        // Issue 14 item 1: a spawn box of 4e-13 km, below the resolution of positions.
        (
            "min_separation",
            Params {
                spawn_half_width: 0.0,
                spawn_h_min: 2.0,
                spawn_h_max: 2.000_000_000_000_4,
                min_separation: 1e-13,
                ..base.clone()
            },
        ),
    ];
    for (field, p) in cases {
        let e = invalid(p);
        assert_eq!(field_of(&e), field, "{e}");
        let msg = e.to_string();
        assert!(msg.contains(field) && msg.contains("allowed"), "{msg}");
    }
}

#[test]
fn tau_below_the_appendix_a_bound_names_the_bound() {
    // (4 · 9 · 1e-6 / 0.09)^(1/3) = (4e-4)^(1/3) = 0.0736806 s.
    let p = Params {
        tau: 0.07,
        ..Params::default()
    };
    assert!((p.tau_bound() - 0.073_680_6).abs() < 1e-6);
    match invalid(p) {
        SimError::TauBelowBound { tau, bound } => {
            assert_eq!(tau, 0.07);
            assert!((bound - 0.073_680_6).abs() < 1e-6);
        }
        other => panic!("{other:?}"),
    }
    let msg = invalid(Params {
        tau: 0.07,
        ..Params::default()
    })
    .to_string();
    assert!(
        msg.contains("Appendix A") && msg.contains("0.073681"),
        "{msg}"
    );
    assert!(Episode::new(
        Params {
            tau: 0.075,
            ..Params::default()
        },
        0
    )
    .is_ok());
}

#[test]
fn unknown_level_and_rule_set() {
    assert_eq!(Level::from_index(4), Err(SimError::UnknownLevel(4)));
    assert!(Level::from_index(-1)
        .unwrap_err()
        .to_string()
        .contains("allowed 0, 1, 2 or 3"));
    let e = "arcade".parse::<RuleSet>().unwrap_err();
    assert_eq!(e, SimError::UnknownRuleSet("arcade".into()));
    assert!(e.to_string().contains("`paper` or `physical`"));
}

#[test]
fn non_finite_actions_are_errors_and_out_of_range_ones_are_clipped() {
    let mut e = Episode::new(Params::default(), 0).unwrap();
    match e.step([f64::NAN, 0.0]) {
        Err(SimError::NonFiniteAction { index: 0, value }) => assert!(value.is_nan()),
        other => panic!("{other:?}"),
    }
    match e.step([0.0, f64::NEG_INFINITY]) {
        Err(SimError::NonFiniteAction { index: 1, value }) => assert_eq!(value, f64::NEG_INFINITY),
        other => panic!("{other:?}"),
    }
    assert_eq!(e.steps(), 0, "a rejected action does not step");
    let mut a = Episode::new(Params::default(), 5).unwrap();
    let mut b = Episode::new(Params::default(), 5).unwrap();
    assert_eq!(a.step([4.0, -9.0]).unwrap(), b.step([1.0, -1.0]).unwrap());
}

#[test]
fn levels_by_the_table() {
    let want = [(1.0, 400), (0.5, 800), (0.2, 2000), (0.1, 4000)];
    for (level, (tau, limit)) in Level::ALL.into_iter().zip(want) {
        let p = Params::for_level(level, RuleSet::Paper);
        assert_eq!((p.tau, p.step_limit), (tau, limit));
        assert!(
            (p.tau * f64::from(p.step_limit) - 400.0).abs() < 1e-9,
            "400 s of flight"
        );
        p.validate().unwrap();
    }
    let physical = Params::for_level(Level::D2, RuleSet::Physical);
    assert_eq!(
        (physical.ucav_body.radius, physical.station_body.height),
        (0.06, 0.12)
    );
}

#[test]
fn bad_snapshots_are_errors() {
    assert!(matches!(
        Episode::restore(b""),
        Err(SimError::BadSnapshot(_))
    ));
    assert!(matches!(
        Episode::restore(b"EXP1\xff\xff"),
        Err(SimError::BadSnapshot(_))
    ));
    let mut bytes = Episode::new(Params::default(), 1).unwrap().snapshot();
    bytes.truncate(bytes.len() / 2);
    assert!(matches!(
        Episode::restore(&bytes),
        Err(SimError::BadSnapshot(_))
    ));
}

/// The spawn's rules: a separation needs a box of at least 1e-6 km (the exact request of issue
/// 14 item 1 is refused, with the box's size in the message), at most half its diagonal; the
/// largest speeds and accelerations accepted still step to finite states.
#[test]
fn spawn_and_physics_bounds() {
    let wedge = Params {
        spawn_half_width: 0.0,
        spawn_h_min: 2.0,
        spawn_h_max: 2.000_000_000_000_4,
        min_separation: 1e-13,
        ..Params::default()
    };
    let msg = invalid(wedge.clone()).to_string();
    assert!(
        msg.contains("`min_separation` = 0.0000000000001")
            && msg.contains("spawn box's diagonal (4")
            && msg.contains("below 1e-6 km"),
        "{msg}"
    );
    // Half the diagonal of a 1e-7 km box is in range, but the box is below the floor.
    let small = Params {
        spawn_h_max: 2.0 + 1e-7,
        min_separation: 1e-8,
        ..wedge.clone()
    };
    assert_eq!(field_of(&invalid(small)), "min_separation");
    // The half-diagonal limit names the limit, small ones in exponent form.
    let over = Params {
        min_separation: 1e-12,
        ..wedge
    };
    let msg = invalid(over).to_string();
    assert!(
        msg.contains("[0, 2.0006") && msg.contains("e-13] km"),
        "{msg}"
    );

    let fast = Params {
        v_max: explorer_model::PHYSICS_MAX,
        g: explorer_model::PHYSICS_MAX,
        ..Params::default()
    };
    let mut e = Episode::new(fast, 2).unwrap();
    for _ in 0..50 {
        let r = e.step([0.3, 0.7]).unwrap();
        assert!(r.reward.is_finite());
        assert!(r.observation.to_vector().iter().all(|c| c.is_finite()));
    }
}
