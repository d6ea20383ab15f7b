//! Learner throughput without the server (issue 12 item 7): DDPG updates per second for a
//! preset's networks on replayed batches, on one thread, and ELBO updates per second; torch
//! runs one intra-op thread (`--threads T` for T).
//!
//!   cargo bench -p explorer-agent --bench update -- [--seconds S] [--rounds N] [--threads T]
//!
//! Each round measures DDPG (with the belief model on, so the state width is the preset's, then
//! off) and then the ELBO update, for S seconds each; the figures are printed per round and as
//! min–max over the rounds, with the target of 2 500 tuned updates/s per core.

use explorer_agent::agent::Agent;
use explorer_agent::belief::{BeliefFilter, Percept, SequenceMemory, SequenceRecorder};
use explorer_agent::config::{AgentConfig, ACTION_DIM};
use explorer_agent::replay::{ReplayBuffer, Transitions};
use rand_pcg::Pcg64Mcg;
use std::time::{Duration, Instant};
use tch::{Device, Kind, Tensor};

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn filled_replay(cfg: &AgentConfig) -> ReplayBuffer {
    let d = cfg.ddpg_state_dim();
    let mut r = ReplayBuffer::new(20_000, d as usize, ACTION_DIM as usize);
    let f = (Kind::Float, Device::Cpu);
    for _ in 0..20 {
        r.push(&Transitions {
            state: Tensor::rand([1000, d], f),
            action: Tensor::rand([1000, ACTION_DIM], f) * 2.0 - 1.0,
            reward: Tensor::randn([1000, 1], f),
            next_state: Tensor::rand([1000, d], f),
            terminated: Tensor::zeros([1000, 1], f),
        });
    }
    r
}

/// DDPG updates per second on batches sampled from a full replay memory.
fn ddpg_rate(cfg: &AgentConfig, seconds: f64) -> f64 {
    let mut agent = Agent::new(cfg.clone(), Device::Cpu).expect("a valid preset");
    let replay = filled_replay(cfg);
    let mut rng = Pcg64Mcg::new(1);
    // Half a second untimed first: the allocator's and the kernels' first calls.
    let mut run = |seconds: f64| {
        let until = Duration::from_secs_f64(seconds);
        let started = Instant::now();
        let mut n = 0u64;
        let mut rows = Vec::new();
        while started.elapsed() < until {
            replay.sample_rows(cfg.batch_size, &mut rng, &mut rows);
            agent.ddpg.update_rows(&rows);
            n += 1;
        }
        n as f64 / started.elapsed().as_secs_f64()
    };
    run(0.5);
    run(seconds)
}

/// ELBO updates per second on windows recorded from synthetic percepts.
fn elbo_rate(cfg: &AgentConfig, seconds: f64) -> f64 {
    let mut agent = Agent::new(cfg.clone(), Device::Cpu).expect("a valid preset");
    let slots = 8;
    let mut memory = SequenceMemory::new(
        20_000,
        cfg.bptt_window,
        cfg.latent_dim,
        cfg.lstm_layers,
        cfg.lstm_hidden,
        Device::Cpu,
    );
    let mut recorder = SequenceRecorder::new(slots, cfg.bptt_window);
    let mut filter = BeliefFilter::new(cfg, agent.belief.as_ref(), slots);
    let all: Vec<usize> = (0..slots).collect();
    for step in 0..(40 * cfg.bptt_window) {
        let percepts: Vec<Percept> = (0..slots)
            .map(|i| Percept {
                obs: std::array::from_fn(|k| ((i * 9 + k + step) as f32 * 0.37).sin().abs()),
                tracked: (i + step) % 3 == 0,
                reward: -0.5,
                first: step == 0,
            })
            .collect();
        let _state = filter
            .observe(agent.belief.as_ref(), &all, &percepts, Some(&mut recorder))
            .expect("synthetic percepts");
        recorder.drain_into(&mut memory);
    }
    let mut rng = Pcg64Mcg::new(2);
    let until = Duration::from_secs_f64(seconds);
    let started = Instant::now();
    let mut n = 0u64;
    while started.elapsed() < until {
        let batch = memory.sample(cfg.belief_batch, &mut rng);
        agent.belief_update(&batch);
        n += 1;
    }
    n as f64 / started.elapsed().as_secs_f64()
}

fn range(v: &[f64]) -> String {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    format!("{lo:.0}–{hi:.0}")
}

fn main() {
    let threads = arg("--threads", 1.0);
    if !(1.0..=64.0).contains(&threads) {
        eprintln!("--threads {threads}: allowed 1 to 64");
        std::process::exit(2);
    }
    tch::set_num_threads(threads as i32);
    tch::manual_seed(1);
    let seconds = arg("--seconds", 3.0);
    let rounds = arg("--rounds", 3.0) as usize;
    let tuned = AgentConfig::tuned();
    let off = AgentConfig {
        belief: false,
        ..AgentConfig::tuned()
    };
    println!(
        "DDPG's own loops at {} ({threads} torch thread(s))",
        explorer_agent::simd::width()
    );
    let mut on_rates = Vec::new();
    let mut off_rates = Vec::new();
    let mut elbo_rates = Vec::new();
    for round in 1..=rounds {
        let on = ddpg_rate(&tuned, seconds);
        let off = ddpg_rate(&off, seconds);
        let elbo = elbo_rate(&tuned, seconds);
        println!(
            "round {round}: DDPG updates/s tuned {on:.0} (state {}), belief off {off:.0}; \
             ELBO updates/s {elbo:.1} (batch {} × {} steps)",
            tuned.ddpg_state_dim(),
            tuned.belief_batch,
            tuned.bptt_window
        );
        on_rates.push(on);
        off_rates.push(off);
        elbo_rates.push(elbo);
    }
    println!(
        "DDPG updates/s: tuned {}, belief off {}; ELBO updates/s {}",
        range(&on_rates),
        range(&off_rates),
        range(&elbo_rates)
    );
    let per_core = on_rates.iter().copied().fold(f64::INFINITY, f64::min) / threads;
    println!(
        "target tuned >= 2500 updates/s per core: {} (slowest round {per_core:.0} per core)",
        if per_core >= 2500.0 { "met" } else { "NOT met" }
    );
}
