//! Single-thread throughput of the model: env-steps/s at D0 and D3 under the random policy
//! (the policy's own cost included, as a user would run it), and the cost of a reset.
//!
//! `cargo bench -p explorer-model --bench sim_step` prints one line per figure.
//! Target: ≥ 5 M steps/s on one core at D0 (docs/results/benchmarks.md has the figures).

use std::hint::black_box;
use std::time::{Duration, Instant};

use explorer_model::policy::PolicyKind;
use explorer_model::{Episode, Level, Params, RuleSet};

/// Steps per second of the random policy at `level`, over at least `budget` of wall time.
fn steps_per_second(level: Level, rules: RuleSet, budget: Duration) -> (f64, u64) {
    let mut episode = Episode::new(Params::for_level(level, rules), 1).expect("valid level");
    let mut policy = PolicyKind::Random.build(2);
    let mut observation = episode.observation();
    let mut steps = 0u64;
    let start = Instant::now();
    while start.elapsed() < budget {
        for _ in 0..10_000 {
            let action = policy.act(&observation, None);
            match episode.step(action) {
                Ok(r) if r.info.outcome.is_none() => observation = r.observation,
                Ok(_) => observation = episode.reset(None),
                Err(e) => panic!("{e}"),
            }
            steps += 1;
        }
    }
    (steps as f64 / start.elapsed().as_secs_f64(), steps)
}

/// Mean cost of a reset, ns.
fn reset_ns(n: u32) -> f64 {
    let mut episode = Episode::new(Params::default(), 1).expect("valid");
    let start = Instant::now();
    for _ in 0..n {
        black_box(episode.reset(None));
    }
    start.elapsed().as_nanos() as f64 / f64::from(n)
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing: run briefly then.
    let quick = !std::env::args().any(|a| a == "--bench");
    let budget = Duration::from_millis(if quick { 50 } else { 3000 });
    println!(
        "explorer sim bench (single thread{})",
        if quick { ", quick" } else { "" }
    );
    for rules in RuleSet::ALL {
        for level in [Level::D0, Level::D3] {
            let (rate, steps) = steps_per_second(level, rules, budget);
            println!(
                "step  {level} {rules:<8} random policy: {rate:>12.0} env-steps/s ({steps} steps)"
            );
        }
    }
    let n = if quick { 10_000 } else { 1_000_000 };
    println!(
        "reset D0 paper: {:>10.1} ns per reset ({n} resets)",
        reset_ns(n)
    );
}
