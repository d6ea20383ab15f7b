//! Issue 14 items 2 and 8: `Episode::restore` takes someone else's bytes. Snapshots of real
//! episodes, taken at random steps and then mutated (every field of the decoded state perturbed,
//! random bit flips, truncations and garbage), are either refused or step normally: to the
//! episode's end, through a reset and to the next end, or 10 000 steps, within a deadline and
//! without a panic. Every state reached from an accepted snapshot restores again.

use std::sync::mpsc;
use std::thread;
use std::time::Duration;

use explorer_model::policy::PolicyKind;
use explorer_model::{
    AxisMode, CollisionSampling, Entity, EntityKind, Episode, Kinematics, Level, MapPoint,
    Mobility, Observation, Outcome, Params, RewardTerms, RuleSet, Signature, SimError, Track,
    TrackObservation, Vec3,
};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// The time one case (restore, then up to 10 000 steps and a reset) may take. A debug build
/// steps at about 10 µs, so a normal case takes well under 0.2 s.
const DEADLINE: Duration = Duration::from_secs(2);

/// The snapshot's state as `Episode` serializes it, with its fields open for mutation. The
/// generator (`Pcg64Mcg`, a struct of one u128) serializes as its u128.
/// [`mirror_matches_the_snapshot_layout`] checks that this layout is the snapshot's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct State {
    params: Params,
    rng: u128,
    seed: u64,
    entities: Vec<Entity>,
    steps: u32,
    outcome: Option<Outcome>,
    observation: Observation,
    collided: bool,
    reward_terms: RewardTerms,
    last_decision: Option<(Vec3, Vec3)>,
}

const MAGIC: &[u8] = b"EXP1";

fn decode(bytes: &[u8]) -> State {
    postcard::from_bytes(&bytes[MAGIC.len()..]).expect("a real snapshot decodes")
}

fn encode(state: &State) -> Vec<u8> {
    let mut bytes = MAGIC.to_vec();
    bytes.extend(postcard::to_stdvec(state).unwrap());
    bytes
}

fn at(x: f64, y: f64, h: f64) -> Vec3 {
    MapPoint { x, y, h }.to_world()
}

/// One mutable leaf of the state.
enum Leaf<'a> {
    F64(&'a mut f64),
    U32(&'a mut u32),
    U64(&'a mut u64),
    U128(&'a mut u128),
    Usize(&'a mut usize),
    Bool(&'a mut bool),
}

/// Every scalar of the state, named.
fn leaves(s: &mut State) -> Vec<(String, Leaf<'_>)> {
    let mut out: Vec<(String, Leaf<'_>)> = vec![];
    let State {
        params: p,
        rng,
        seed,
        entities,
        steps,
        outcome: _,
        observation,
        collided,
        reward_terms,
        last_decision,
    } = s;
    macro_rules! push {
        ($kind:ident, $name:expr, $place:expr) => {
            out.push(($name.to_string(), Leaf::$kind($place)))
        };
    }
    push!(F64, "params.tau", &mut p.tau);
    push!(U32, "params.step_limit", &mut p.step_limit);
    push!(F64, "params.v_max", &mut p.v_max);
    push!(F64, "params.n_f", &mut p.n_f);
    push!(F64, "params.n_q", &mut p.n_q);
    push!(F64, "params.g", &mut p.g);
    push!(F64, "params.xi_min", &mut p.xi_min);
    push!(F64, "params.rho_max", &mut p.rho_max);
    push!(F64, "params.tau_r", &mut p.tau_r);
    push!(F64, "params.zeta_max", &mut p.zeta_max);
    push!(F64, "params.zeta_min", &mut p.zeta_min);
    push!(F64, "params.pdps_f", &mut p.pdps_f);
    push!(F64, "params.pdps_k", &mut p.pdps_k);
    push!(F64, "params.pdps_psi_std", &mut p.pdps_psi_std);
    push!(U32, "params.track_max_misses", &mut p.track_max_misses);
    push!(F64, "params.ucav_body.radius", &mut p.ucav_body.radius);
    push!(F64, "params.ucav_body.height", &mut p.ucav_body.height);
    push!(
        F64,
        "params.station_body.radius",
        &mut p.station_body.radius
    );
    push!(
        F64,
        "params.station_body.height",
        &mut p.station_body.height
    );
    push!(U32, "params.located_after", &mut p.located_after);
    push!(F64, "params.spawn_half_width", &mut p.spawn_half_width);
    push!(F64, "params.spawn_h_min", &mut p.spawn_h_min);
    push!(F64, "params.spawn_h_max", &mut p.spawn_h_max);
    push!(F64, "params.min_separation", &mut p.min_separation);
    push!(Bool, "params.privileged_info", &mut p.privileged_info);
    push!(U128, "rng", rng);
    push!(U64, "seed", seed);
    for (i, e) in entities.iter_mut().enumerate() {
        let Kinematics {
            position,
            velocity,
            heading,
        } = &mut e.kinematics;
        for (v, name) in [
            (position, "position"),
            (velocity, "velocity"),
            (heading, "heading"),
        ] {
            for (c, axis) in v.iter_mut().zip(["x", "y", "z"]) {
                push!(F64, format!("entities[{i}].kinematics.{name}.{axis}"), c);
            }
        }
        push!(
            F64,
            format!("entities[{i}].body.radius"),
            &mut e.body.radius
        );
        push!(
            F64,
            format!("entities[{i}].body.height"),
            &mut e.body.height
        );
        if let Signature::Stealth { xi_min } = &mut e.signature {
            push!(F64, format!("entities[{i}].signature.xi_min"), xi_min);
        }
        if let Some(r) = &mut e.radar {
            push!(F64, format!("entities[{i}].radar.rho_max"), &mut r.rho_max);
            push!(Usize, format!("entities[{i}].radar.target"), &mut r.target);
            push!(
                Bool,
                format!("entities[{i}].radar.detected"),
                &mut r.detected
            );
            push!(
                U32,
                format!("entities[{i}].radar.detection_steps"),
                &mut r.detection_steps
            );
            if let Some(t) = &mut r.track {
                push!(F64, format!("entities[{i}].radar.track.zeta"), &mut t.zeta);
                push!(
                    U32,
                    format!("entities[{i}].radar.track.index"),
                    &mut t.index
                );
                push!(
                    U32,
                    format!("entities[{i}].radar.track.misses"),
                    &mut t.misses
                );
            }
        }
    }
    push!(U32, "steps", steps);
    push!(Bool, "collided", collided);
    let o = observation;
    push!(F64, "observation.position.x", &mut o.position.x);
    push!(F64, "observation.position.y", &mut o.position.y);
    push!(F64, "observation.position.h", &mut o.position.h);
    for (k, c) in o.velocity.iter_mut().enumerate() {
        push!(F64, format!("observation.velocity[{k}]"), c);
    }
    push!(F64, "observation.v_max", &mut o.v_max);
    if let Some(t) = &mut o.track {
        for (k, c) in t.displacement.iter_mut().enumerate() {
            push!(F64, format!("observation.track.displacement[{k}]"), c);
        }
        for (k, c) in t.relative_velocity.iter_mut().enumerate() {
            push!(F64, format!("observation.track.relative_velocity[{k}]"), c);
        }
        push!(F64, "observation.track.zeta", &mut t.zeta);
    }
    push!(F64, "reward_terms.boundary", &mut reward_terms.boundary);
    push!(F64, "reward_terms.tracking", &mut reward_terms.tracking);
    push!(F64, "reward_terms.sacrifice", &mut reward_terms.sacrifice);
    if let Some((d, los)) = last_decision {
        for (v, name) in [(d, "0"), (los, "1")] {
            for (c, axis) in v.iter_mut().zip(["x", "y", "z"]) {
                push!(F64, format!("last_decision.{name}.{axis}"), c);
            }
        }
    }
    out
}

/// The perturbations of a float: specials, small and large relative changes, sign, and
/// arbitrary bits.
const FLOAT_KINDS: usize = 16;

fn perturb_f64(x: f64, kind: usize, bits: u64) -> f64 {
    match kind % FLOAT_KINDS {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => 0.0,
        4 => -0.0,
        5 => -x,
        6 => x * (1.0 + 1e-12),
        7 => x * (1.0 + 1e-6),
        8 => x * 2.0,
        9 => x * 1e7,
        10 => x + 1e-9,
        11 => x + 1.0,
        12 => x - 1.0,
        13 => f64::MAX,
        14 => f64::MIN_POSITIVE,
        _ => f64::from_bits(bits),
    }
}

/// The perturbations of an integer, as u128 arithmetic truncated to the type.
const INT_KINDS: usize = 9;

fn perturb_int(x: u128, max: u128, kind: usize, bits: u64) -> u128 {
    let v = match kind % INT_KINDS {
        0 => 0,
        1 => 1,
        2 => max,
        3 => max - 1,
        4 => x.wrapping_add(1),
        5 => x.wrapping_sub(1),
        6 => x.wrapping_mul(2),
        7 => x ^ (1 << (bits % 128)),
        _ => u128::from(bits) | (u128::from(bits.rotate_left(17)) << 64),
    };
    v & max
}

/// How many distinct perturbations leaf `index` of `s` has.
fn leaf_kinds(s: &mut State, index: usize) -> usize {
    let all = leaves(s);
    match all[index % all.len()].1 {
        Leaf::F64(_) => FLOAT_KINDS,
        Leaf::Bool(_) => 1,
        _ => INT_KINDS,
    }
}

/// Perturbs leaf `index` (modulo the number of leaves) with perturbation `kind`; returns its
/// name.
fn perturb_leaf(s: &mut State, index: usize, kind: usize, bits: u64) -> String {
    let mut all = leaves(s);
    let n = all.len();
    let (name, leaf) = &mut all[index % n];
    match leaf {
        Leaf::F64(v) => **v = perturb_f64(**v, kind, bits),
        Leaf::U32(v) => **v = perturb_int(u128::from(**v), u32::MAX.into(), kind, bits) as u32,
        Leaf::U64(v) => **v = perturb_int(u128::from(**v), u64::MAX.into(), kind, bits) as u64,
        Leaf::U128(v) => **v = perturb_int(**v, u128::MAX, kind, bits),
        Leaf::Usize(v) => **v = perturb_int(**v as u128, usize::MAX as u128, kind, bits) as usize,
        Leaf::Bool(v) => **v = !**v,
    }
    name.clone()
}

/// The structural mutations: every enum, option and the entity list.
const STRUCTURAL: usize = 22;

fn perturb_structure(s: &mut State, which: usize) -> String {
    let track = Track {
        zeta: 0.2,
        index: 1,
        misses: 0,
    };
    let which = which % STRUCTURAL;
    let e = which % 2;
    match which {
        0 | 1 => {
            s.outcome = [
                None,
                Some(Outcome::Destroyed),
                Some(Outcome::Located),
                Some(Outcome::Timeout),
            ][(which * 2 + usize::from(s.outcome.is_none())) % 4]
        }
        2 | 3 => {
            s.entities[e].kind = match s.entities[e].kind {
                EntityKind::Ucav => EntityKind::Station,
                EntityKind::Station => EntityKind::Ucav,
            }
        }
        4 | 5 => {
            s.entities[e].mobility = match s.entities[e].mobility {
                Mobility::Static => Mobility::Maneuvering,
                Mobility::Maneuvering => Mobility::Static,
            }
        }
        6 | 7 => {
            s.entities[e].axis_mode = match s.entities[e].axis_mode {
                AxisMode::Velocity => AxisMode::Vertical,
                AxisMode::Vertical => AxisMode::Velocity,
            }
        }
        8 | 9 => {
            s.entities[e].signature = match s.entities[e].signature {
                Signature::Isotropic => Signature::Stealth { xi_min: 0.004 },
                Signature::Stealth { .. } => Signature::Isotropic,
            }
        }
        10 | 11 => s.entities[e].radar = None,
        12 | 13 => {
            if let Some(r) = &mut s.entities[e].radar {
                r.track = match r.track {
                    Some(_) => None,
                    None => Some(track),
                }
            }
        }
        14 => {
            s.observation.track = match s.observation.track {
                Some(_) => None,
                None => Some(TrackObservation {
                    displacement: [1.0, 0.0, 0.0],
                    relative_velocity: [0.0; 3],
                    zeta: 0.2,
                }),
            }
        }
        15 => {
            s.last_decision = match s.last_decision {
                Some(_) => None,
                None => Some((Vec3::x(), Vec3::x())),
            }
        }
        16 => s.entities.truncate(1),
        17 => s.entities.clear(),
        18 => {
            let extra = s.entities[1].clone();
            s.entities.push(extra)
        }
        19 => s.entities.swap(0, 1),
        20 => {
            s.params.rules = match s.params.rules {
                RuleSet::Paper => RuleSet::Physical,
                RuleSet::Physical => RuleSet::Paper,
            }
        }
        _ => {
            s.params.collision_sampling = match s.params.collision_sampling {
                CollisionSampling::Discrete => CollisionSampling::Swept,
                CollisionSampling::Swept => CollisionSampling::Discrete,
            }
        }
    }
    format!("structure {which}")
}

/// What became of a mutated snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fate {
    Refused,
    Stepped,
}

/// Restores `bytes` and, if accepted, steps it (random actions) to its end, resets it, steps
/// it to the next end, all within `max_steps` steps; every 50 steps the state it reached must
/// restore again. Panics on anything else.
fn exercise(bytes: &[u8], max_steps: u32, seed: u64) -> Fate {
    let mut e = match Episode::restore(bytes) {
        Ok(e) => e,
        Err(
            SimError::BadSnapshot(_)
            | SimError::InvalidParameter { .. }
            | SimError::TauBelowBound { .. },
        ) => return Fate::Refused,
        Err(other) => panic!("restore failed with an unexpected error: {other}"),
    };
    Episode::restore(&e.snapshot()).expect("an accepted state snapshots and restores again");
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut resets = 0;
    for n in 0..max_steps {
        let before = e.steps();
        let action = [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)];
        match e.step(action) {
            Ok(r) => {
                assert_eq!(r.info.step, before + 1, "the step count advances by one");
                assert!(r.reward.is_finite(), "reward {}", r.reward);
                assert!(
                    r.observation.to_vector().iter().all(|c| c.is_finite()),
                    "{:?}",
                    r.observation
                );
                if r.info.outcome.is_some() {
                    if resets == 1 {
                        break;
                    }
                    e.reset(None);
                    resets += 1;
                }
            }
            Err(SimError::EpisodeEnded { .. }) => {
                if resets == 1 {
                    break;
                }
                e.reset(None);
                resets += 1;
            }
            Err(other) => panic!("step {n} failed: {other}"),
        }
        if n % 50 == 0 {
            Episode::restore(&e.snapshot())
                .unwrap_or_else(|err| panic!("step {n}: a reached state is refused: {err}"));
        }
    }
    Fate::Stepped
}

/// [`exercise`] on its own thread, failing if it does not finish within [`DEADLINE`] or
/// panics.
fn within_deadline(bytes: Vec<u8>, max_steps: u32, seed: u64, what: &str) -> Fate {
    let (tx, rx) = mpsc::channel();
    let worker = thread::spawn(move || {
        let fate = exercise(&bytes, max_steps, seed);
        let _ = tx.send(fate);
    });
    match rx.recv_timeout(DEADLINE) {
        Ok(fate) => {
            worker.join().expect("the worker finished");
            fate
        }
        Err(mpsc::RecvTimeoutError::Disconnected) => {
            let payload = worker.join().expect_err("the worker panicked");
            let message = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!("{what}: panicked: {message}");
        }
        Err(mpsc::RecvTimeoutError::Timeout) => {
            panic!("{what}: no result within {DEADLINE:?} (hang)")
        }
    }
}

/// The parameters of base configuration `config`: levels, both rule sets, a wide radar (more
/// tracks), `located_after`, a spawn separation and privileged info.
fn config_params(config: u8) -> Params {
    let level = [Level::D0, Level::D0, Level::D1, Level::D3][usize::from(config % 4)];
    let rules = RuleSet::ALL[usize::from(config / 4 % 2)];
    let mut p = Params::for_level(level, rules);
    if config & 8 != 0 && level != Level::D3 {
        p.rho_max = 8.0;
    }
    if config & 16 != 0 {
        p.located_after = 5;
    }
    if config & 32 != 0 {
        p.min_separation = 3.0;
    }
    p.privileged_info = config & 64 != 0;
    p
}

/// A real snapshot: `config`'s episode from `seed`, after `steps` random-policy steps (or
/// fewer, if it ends first: an ended episode is snapshotted as it is).
fn real_snapshot(config: u8, seed: u64, steps: u32) -> Vec<u8> {
    let mut e = Episode::new(config_params(config), seed).unwrap();
    let mut policy = PolicyKind::Random.build(seed);
    let mut o = e.observation();
    for _ in 0..steps {
        match e.step(policy.act(&o, None)) {
            Ok(r) => o = r.observation,
            Err(_) => break,
        }
    }
    e.snapshot()
}

/// Hand-made bases covering the states a random snapshot seldom reaches: a fresh episode,
/// both radars tracking, and each outcome.
fn bases() -> Vec<(&'static str, Vec<u8>)> {
    let mut out = vec![(
        "fresh",
        Episode::new(Params::default(), 1).unwrap().snapshot(),
    )];
    let ucav = Kinematics::moving(at(0.5, 0.0, 4.0), Vec3::new(0.3, 0.0, 0.0));
    let mut tracked = Episode::new(Params::default(), 5).unwrap();
    tracked.reset_to(ucav, at(0.0, 0.0, 4.0));
    for _ in 0..5 {
        tracked.step([0.5, 0.0]).unwrap();
    }
    assert!(tracked
        .entities()
        .iter()
        .all(|e| e.radar.as_ref().unwrap().track.is_some()));
    out.push(("tracked", tracked.snapshot()));

    let short = Params {
        step_limit: 20,
        ..Params::default()
    };
    let mut timeout = Episode::new(short, 2).unwrap();
    while timeout.outcome().is_none() {
        timeout.step([0.1, 0.0]).unwrap();
    }
    assert_eq!(timeout.outcome(), Some(Outcome::Timeout));
    out.push(("timeout", timeout.snapshot()));

    let mut destroyed = Episode::new(Params::default(), 3).unwrap();
    destroyed.reset_to(
        Kinematics::moving(at(0.0, 0.0, 4.0), Vec3::new(0.3, 0.0, 0.0)),
        at(0.5, 0.0, 4.0),
    );
    while destroyed.outcome().is_none() {
        destroyed.step([0.0, 0.0]).unwrap();
    }
    assert_eq!(destroyed.outcome(), Some(Outcome::Destroyed));
    out.push(("destroyed", destroyed.snapshot()));

    let mut located = Episode::new(
        Params {
            located_after: 3,
            ..Params::default()
        },
        4,
    )
    .unwrap();
    located.reset_to(ucav, at(0.0, 0.0, 4.0));
    while located.outcome().is_none() {
        located.step([0.5, 0.0]).unwrap();
    }
    assert_eq!(located.outcome(), Some(Outcome::Located));
    out.push(("located", located.snapshot()));
    out
}

/// The mirror decodes every base and re-encodes it to the same bytes, so mutating it mutates
/// the snapshot's own fields.
#[test]
fn mirror_matches_the_snapshot_layout() {
    let mut all = bases();
    for config in 0..128u8 {
        all.push(("random", real_snapshot(config, u64::from(config), 150)));
    }
    for (name, bytes) in all {
        let state = decode(&bytes);
        assert_eq!(encode(&state), bytes, "{name}");
        assert!(
            Episode::restore(&bytes).is_ok(),
            "{name}: a real snapshot restores"
        );
    }
    let mut tracked = decode(&bases()[1].1);
    let names: Vec<String> = leaves(&mut tracked).into_iter().map(|(n, _)| n).collect();
    for want in [
        "params.min_separation",
        "rng",
        "entities[1].kinematics.position.z",
        "entities[0].radar.track.misses",
        "observation.track.zeta",
        "last_decision.1.z",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} in {names:?}");
    }
    // Every scalar of the state: 25 of the parameters (the two bodies as four; the rule set
    // and the collision mode are structural), the generator and the seed, 18 scalars of each
    // entity (and the UCAV's ξ_min), steps and collided, 14 of the observation, 3 reward terms
    // and 6 of the last decision.
    assert_eq!(
        names.len(),
        25 + 2 + (19 + 18) + 2 + 14 + 3 + 6,
        "{names:?}"
    );
}

/// Every leaf of every base, with every perturbation of its type, and every structural
/// mutation: each is refused or steps normally.
#[test]
fn every_field_perturbed() {
    let mut refused = 0;
    let mut stepped = 0;
    for (name, bytes) in bases() {
        let base = decode(&bytes);
        let n = leaves(&mut base.clone()).len();
        for index in 0..n {
            for kind in 0..leaf_kinds(&mut base.clone(), index) {
                let mut s = base.clone();
                let leaf = perturb_leaf(&mut s, index, kind, 0x9E37_79B9_7F4A_7C15 ^ kind as u64);
                let what = format!("{name}: {leaf} kind {kind}");
                match within_deadline(encode(&s), 1000, kind as u64, &what) {
                    Fate::Refused => refused += 1,
                    Fate::Stepped => stepped += 1,
                }
            }
        }
        for which in 0..STRUCTURAL {
            let mut s = base.clone();
            let what = format!("{name}: {}", perturb_structure(&mut s, which));
            match within_deadline(encode(&s), 1000, which as u64, &what) {
                Fate::Refused => refused += 1,
                Fate::Stepped => stepped += 1,
            }
        }
    }
    // Both fates occur: the checks neither let everything through nor refuse everything.
    assert!(
        refused > 1000 && stepped > 100,
        "{refused} refused, {stepped} stepped"
    );
}

/// Issue 14 item 2 and 8 as bytes: the zero generator and the wrapped counter are refused.
#[test]
fn forged_generator_and_counters_are_refused() {
    let mut s = decode(&bases()[1].1);
    s.rng = 0;
    match Episode::restore(&encode(&s)) {
        Err(SimError::BadSnapshot(m)) => assert!(m.starts_with("rng.state: 0x0 is even"), "{m}"),
        other => panic!("{other:?}"),
    }
    let mut s = decode(&bases()[1].1);
    s.params.step_limit = u32::MAX;
    s.steps = u32::MAX;
    match Episode::restore(&encode(&s)) {
        Err(SimError::BadSnapshot(m)) => assert!(m.starts_with("outcome: "), "{m}"),
        other => panic!("{other:?}"),
    }
    s.steps = 401;
    s.params.step_limit = 400;
    match Episode::restore(&encode(&s)) {
        Err(SimError::BadSnapshot(m)) => assert!(m.starts_with("steps: "), "{m}"),
        other => panic!("{other:?}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(150))]

    /// A real snapshot at a random step, with one to four random fields perturbed.
    #[test]
    fn random_fields_perturbed(
        config in any::<u8>(), seed in any::<u64>(), steps in 0u32..500,
        mutations in prop::collection::vec((any::<usize>(), any::<usize>(), any::<u64>(), any::<bool>()), 1..5),
    ) {
        let bytes = real_snapshot(config % 128, seed, steps);
        let mut s = decode(&bytes);
        let mut what = vec![];
        for (index, kind, bits, structural) in mutations {
            what.push(if structural && !s.entities.is_empty() && s.entities.len() == 2 {
                perturb_structure(&mut s, index)
            } else {
                perturb_leaf(&mut s, index, kind, bits)
            });
        }
        within_deadline(encode(&s), 10_000, seed, &what.join(", "));
    }

    /// A real snapshot at a random step, with random bit flips, a truncation, or garbage
    /// written over or after it.
    #[test]
    fn random_bytes_mutated(
        config in any::<u8>(), seed in any::<u64>(), steps in 0u32..500,
        how in 0u8..4,
        flips in prop::collection::vec(any::<(usize, u8)>(), 1..16),
        garbage in prop::collection::vec(any::<u8>(), 0..64),
        cut in any::<usize>(),
    ) {
        let mut bytes = real_snapshot(config % 128, seed, steps);
        let len = bytes.len();
        match how {
            // Bit flips after the header (the header is checked exactly).
            0 => for (at, bit) in &flips {
                bytes[MAGIC.len() + at % (len - MAGIC.len())] ^= 1 << (bit % 8);
            },
            // Bit flips anywhere, the header included.
            1 => for (at, bit) in &flips {
                bytes[at % len] ^= 1 << (bit % 8);
            },
            2 => bytes.truncate(cut % len),
            _ => {
                let at = MAGIC.len() + cut % (len - MAGIC.len());
                let end = (at + garbage.len()).min(len);
                bytes[at..end].copy_from_slice(&garbage[..end - at]);
                bytes.extend_from_slice(&garbage);
            }
        }
        within_deadline(bytes, 10_000, seed, &format!("bytes mutated ({how})"));
    }
}
