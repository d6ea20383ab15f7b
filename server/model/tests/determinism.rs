//! docs/model.md Sec. 11: bit-identical trajectories for the same seed and actions, Gymnasium seeding
//! semantics, and snapshot → restore → step equal to the straight run.

use explorer_model::policy::PolicyKind;
use explorer_model::{Episode, Level, Params, RuleSet, StepResult};

fn bits(r: &StepResult) -> Vec<u64> {
    let mut v: Vec<u64> = r
        .observation
        .to_vector()
        .iter()
        .map(|x| x.to_bits())
        .collect();
    v.push(r.reward.to_bits());
    if let Some(t) = r.observation.track {
        v.push(t.zeta.to_bits());
    }
    v
}

fn run(params: &Params, seed: u64, steps: usize) -> Vec<Vec<u64>> {
    let mut e = Episode::new(params.clone(), seed).unwrap();
    let mut policy = PolicyKind::Random.build(seed ^ 0xABCD);
    let mut o = e.observation();
    let mut out = vec![];
    for _ in 0..steps {
        let r = match e.step(policy.act(&o, None)) {
            Ok(r) => r,
            Err(_) => {
                o = e.reset(None);
                continue;
            }
        };
        o = r.observation;
        out.push(bits(&r));
    }
    out
}

#[test]
fn same_seed_same_trajectory_bit_for_bit() {
    for level in Level::ALL {
        for rules in RuleSet::ALL {
            let p = Params::for_level(level, rules);
            assert_eq!(run(&p, 77, 3000), run(&p, 77, 3000), "{level} {rules}");
        }
    }
    let p = Params::default();
    assert_ne!(run(&p, 77, 50), run(&p, 78, 50));
}

#[test]
fn reset_with_a_seed_reseeds_and_without_continues() {
    let mut e = Episode::new(Params::default(), 5).unwrap();
    let first = e.observation();
    let second = e.reset(None);
    assert_ne!(first, second, "reset without a seed continues the stream");
    assert_eq!(e.reset(Some(5)), first, "reset with the seed replays it");
    assert_eq!(e.seed(), 5);
    assert_eq!(e.reset(None), second);
}

#[test]
fn snapshot_restore_step_equals_the_straight_run() {
    let p = Params {
        privileged_info: true,
        ..Params::for_level(Level::D3, RuleSet::Physical)
    };
    let mut straight = Episode::new(p, 11).unwrap();
    let mut policy = PolicyKind::Random.build(3);
    let mut o = straight.observation();
    for _ in 0..500 {
        o = straight.step(policy.act(&o, None)).unwrap().observation;
    }
    let bytes = straight.snapshot();
    let mut fork = Episode::restore(&bytes).unwrap();
    assert_eq!(fork, straight, "restored state equals the original");
    let mut policy_fork = PolicyKind::Random.build(99);
    let mut policy_straight = PolicyKind::Random.build(99);
    let mut of = fork.observation();
    for _ in 0..1500 {
        let a = straight.step(policy_straight.act(&o, None)).unwrap();
        let b = fork.step(policy_fork.act(&of, None)).unwrap();
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a, b);
        if a.info.outcome.is_some() {
            break;
        }
        o = a.observation;
        of = b.observation;
    }
    // Snapshots of equal states are equal bytes.
    assert_eq!(straight.snapshot(), fork.snapshot());
}
