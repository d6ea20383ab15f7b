//! The trajectories of fixed seeds, pinned: a hash of every bit a step returns (observation,
//! reward, flags and info, the privileged truth included) over 5 000 steps each of the random
//! and the lawnmower policy at each level and rule set, with privileged info on and off. A
//! speed-up of the model must leave these unchanged; a change of the model's behaviour changes
//! them, and then the constants below are updated in the same commit, saying why
//! (docs/model.md Sec. 11). The model calls the system's libm, whose last bit may differ between
//! C libraries, so the pins are those of Linux with glibc (computed with 2.36), and the test
//! runs there only.
#![cfg(all(target_os = "linux", target_env = "gnu"))]

use explorer_model::policy::PolicyKind;
use explorer_model::{Episode, Level, Params, RuleSet, StepResult};

/// FNV-1a over 64-bit words.
struct Fnv(u64);

impl Fnv {
    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }

    fn float(&mut self, x: f64) {
        self.word(x.to_bits());
    }
}

fn absorb(h: &mut Fnv, r: &StepResult) {
    let o = &r.observation;
    for x in [o.position.x, o.position.y, o.position.h, o.v_max] {
        h.float(x);
    }
    o.velocity.iter().for_each(|&x| h.float(x));
    if let Some(t) = o.track {
        t.displacement.iter().for_each(|&x| h.float(x));
        t.relative_velocity.iter().for_each(|&x| h.float(x));
        h.float(t.zeta);
    }
    h.float(r.reward);
    h.word(u64::from(r.terminated) | u64::from(r.truncated) << 1);
    let i = &r.info;
    h.word(u64::from(i.step));
    h.word(u64::from(i.detected) | u64::from(i.collided) << 1);
    h.word(u64::from(i.detection_steps));
    h.word(i.outcome.map_or(0, |o| o as u64 + 1));
    for x in [
        i.reward_terms.boundary,
        i.reward_terms.tracking,
        i.reward_terms.sacrifice,
    ] {
        h.float(x);
    }
    if let Some(t) = i.truth {
        t.displacement.iter().for_each(|&x| h.float(x));
        t.line_of_sight.iter().for_each(|&x| h.float(x));
        h.float(t.distance);
        h.float(t.behaviour_angle);
    }
}

fn fingerprint(level: Level, rules: RuleSet, privileged: bool) -> u64 {
    let params = Params {
        privileged_info: privileged,
        ..Params::for_level(level, rules)
    };
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    // The random policy wanders; the lawnmower finds, tracks and rams the station.
    for kind in [PolicyKind::Random, PolicyKind::Lawnmower] {
        let mut episode = Episode::new(params.clone(), 2026).unwrap();
        let mut policy = kind.build(1220);
        let mut observation = episode.observation();
        for _ in 0..5000 {
            let r = episode.step(policy.act(&observation, None)).unwrap();
            absorb(&mut h, &r);
            observation = if r.info.outcome.is_some() {
                policy.reset(1220 + u64::from(r.info.step));
                episode.reset(None)
            } else {
                r.observation
            };
        }
    }
    h.0
}

#[test]
fn fixed_seeds_give_the_pinned_trajectories() {
    let mut got = Vec::new();
    for level in Level::ALL {
        for rules in RuleSet::ALL {
            for privileged in [false, true] {
                got.push(format!(
                    "{level} {rules} privileged={privileged}: {:#018x}",
                    fingerprint(level, rules, privileged)
                ));
            }
        }
    }
    let got = got.join("\n");
    println!("{got}");
    assert_eq!(
        got,
        PINNED.trim(),
        "the model's trajectories changed (or this glibc's libm rounds differently)"
    );
}

/// Computed on 5f85530 (before the step skipped the behaviour angle's atan2 when no truth is
/// reported).
const PINNED: &str = "
D0 paper privileged=false: 0xc210e7c1003f18ef
D0 paper privileged=true: 0x8988e3dbeed08d11
D0 physical privileged=false: 0x62c3cf6da32f87dc
D0 physical privileged=true: 0x52fd816aff0afe02
D1 paper privileged=false: 0x9a14b1a9dd86f705
D1 paper privileged=true: 0xc036ab98e54c8bea
D1 physical privileged=false: 0x38c9b26263107d01
D1 physical privileged=true: 0xa651807b34cafb3b
D2 paper privileged=false: 0xd6fa57d141020d78
D2 paper privileged=true: 0x67200a812962ea89
D2 physical privileged=false: 0xf2cde1d8727e6082
D2 physical privileged=true: 0x9f396fb25e0cbf35
D3 paper privileged=false: 0x1f87f2c5cdf188fc
D3 paper privileged=true: 0xe94cb0a09bf2564f
D3 physical privileged=false: 0x480785397b1e0dff
D3 physical privileged=true: 0xe4f9e5e3492b7118
";
