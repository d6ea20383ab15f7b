//! Train → checkpoint → resume → evaluate → report against a real explorer-server started
//! as its own process (`common::ServerProcess`), over gRPC only.

mod common;

use explorer_agent::agent::Agent;
use explorer_agent::checkpoint::checkpoint_name;
use explorer_agent::config::AgentConfig;
use explorer_agent::env::{connect, EpisodeSpec};
use explorer_agent::eval::{evaluate, EvalPolicy, EvalSettings};
use explorer_agent::metrics::{read_jsonl, EpisodeRecord};
use explorer_agent::report::{report, ReportSettings};
use explorer_agent::selection::{
    FinalRound, FinalistRecord, Selector, Validation, ValidationRecord, BEST, FINALISTS,
    FINAL_ROUND,
};
use explorer_agent::train::{train, ProgressRecord, TrainSettings};
use explorer_model::policy::PolicyKind;
use explorer_model::{Level, RuleSet};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;
use tch::Device;

use common::{quiet_settings, small_config, temp_dir, ServerProcess};

/// A server process (the agent's commands run their own runtime, blocking).
fn server() -> ServerProcess {
    ServerProcess::start()
}

#[test]
fn train_resume_evaluate_and_report_through_the_server() {
    tch::set_num_threads(1);
    let server = server();
    let addr = format!("http://{}", server.addr);
    let spec = EpisodeSpec {
        level: Level::D0,
        rule_set: RuleSet::Paper,
        step_limit: Some(60),
    };
    let run_dir = temp_dir("e2e-run");
    let mut settings = TrainSettings {
        max_steps: Some(1_200),
        progress_every: Duration::from_millis(200),
        validation: Some(Validation {
            every: Duration::from_secs(3600),
            episodes: 16,
            noise: 0.05,
            finalists: 1,
            final_episodes: 1,
        }),
        ..quiet_settings(&server, spec, small_config(), run_dir.clone(), 3)
    };
    let first = train(&settings, Arc::new(AtomicBool::new(false))).unwrap();
    assert_eq!(first.stopped_by, "step budget");
    assert!(first.progress.env_steps >= 1_200);
    // 8 episodes of at most 60 steps at a time: at least 1200 / 480 rounds of them ended.
    assert!(
        first.progress.episodes_finished >= 16,
        "{:?}",
        first.progress
    );
    assert!(
        first.progress.updates > 0 && first.progress.belief_updates > 0,
        "{:?}",
        first.progress
    );
    assert!(first.env_steps_per_s > 0.0 && first.updates_per_s > 0.0);
    let episodes: Vec<EpisodeRecord> = read_jsonl(&run_dir.join("episodes.jsonl")).unwrap();
    assert_eq!(episodes.len() as u64, first.progress.episodes_finished);
    assert!(episodes
        .iter()
        .all(|e| e.length >= 1 && e.length <= 60 && e.bha.is_some()));
    let lines: Vec<ProgressRecord> = read_jsonl(&run_dir.join("progress.jsonl")).unwrap();
    assert!(lines.last().unwrap().elbo.is_some() || lines.iter().any(|l| l.elbo.is_some()));
    assert!(first.progress.belief_frozen, "{:?}", first.progress);
    // The final validation ran in both modes and, the first, was kept as the best.
    let validations: Vec<ValidationRecord> = read_jsonl(&run_dir.join("validation.jsonl")).unwrap();
    assert_eq!(validations.len(), 1);
    let noises: Vec<f64> = validations[0].modes.iter().map(|m| m.noise).collect();
    assert_eq!(noises, [0.0, 0.05]);
    assert!(run_dir.join("best/config.json").is_file());
    assert!(run_dir.join("best/selection.json").is_file());

    // Resume: the counters carry on from the checkpoint, the files stay consistent.
    settings.resume = true;
    settings.max_steps = Some(1_800);
    let second = train(&settings, Arc::new(AtomicBool::new(false))).unwrap();
    assert!(second.progress.env_steps >= 1_800);
    assert!(second.progress.updates > first.progress.updates);
    assert_eq!(
        second.progress.belief_updates, first.progress.belief_updates,
        "frozen beliefs stay frozen across a resume"
    );
    let validations: Vec<ValidationRecord> = read_jsonl(&run_dir.join("validation.jsonl")).unwrap();
    assert_eq!(validations.len(), 2);
    assert!(second.progress.episodes_started > first.progress.episodes_started);
    let episodes: Vec<EpisodeRecord> = read_jsonl(&run_dir.join("episodes.jsonl")).unwrap();
    assert_eq!(episodes.len() as u64, second.progress.episodes_finished);
    let indices: Vec<u64> = episodes.iter().map(|e| e.episode).collect();
    assert_eq!(indices, (0..indices.len() as u64).collect::<Vec<_>>());

    // Evaluate the checkpoint and two baselines on the same fixed seeds.
    let out = temp_dir("e2e-eval");
    let eval = |policy: EvalPolicy, name: &str, noise: f64| {
        evaluate(&EvalSettings {
            server: addr.clone(),
            spec,
            policy,
            episodes: 24,
            parallel: 8,
            name: name.into(),
            out_dir: out.clone(),
            noise,
        })
        .unwrap()
    };
    let trained = eval(EvalPolicy::Checkpoint(run_dir.clone()), "trained", 0.0);
    let best = eval(EvalPolicy::Checkpoint(run_dir.join("best")), "best", 0.05);
    let random = eval(EvalPolicy::Baseline(PolicyKind::Random), "random", 0.0);
    let oracle = eval(EvalPolicy::Baseline(PolicyKind::Oracle), "oracle", 0.0);
    for e in [&trained, &best, &random, &oracle] {
        assert_eq!(e.episodes, 24);
        assert!((0.0..=100.0).contains(&e.wr) && e.pmc >= e.wr && e.bha.is_finite());
        let ci = e.intervals.unwrap();
        assert!(ci.wr[0] <= e.wr && e.wr <= ci.wr[1], "{ci:?}");
        assert!(ci.mar[0] <= e.mar && e.mar <= ci.mar[1], "{ci:?}");
    }
    assert_eq!((best.noise, trained.noise, random.noise), (0.05, 0.0, 0.0));
    // The oracle flies straight at the truth: it beats random on the same starts.
    assert!(
        oracle.wr > random.wr,
        "oracle {} vs random {}",
        oracle.wr,
        random.wr
    );
    // Random directions make q/π about 0.5 on average.
    assert!(
        (0.4..0.6).contains(&random.bha),
        "random BHA {}",
        random.bha
    );
    let seeds = |name: &str| -> Vec<u64> {
        read_jsonl::<EpisodeRecord>(&out.join(format!("{name}.episodes.jsonl")))
            .unwrap()
            .iter()
            .map(|e| e.seed)
            .collect()
    };
    assert_eq!(seeds("trained"), seeds("random"));
    assert!(seeds("random").iter().all(|s| s >> 63 == 1));

    let files = report(&ReportSettings {
        runs: vec![run_dir.clone()],
        evals: ["trained", "best", "random", "oracle"]
            .iter()
            .map(|n| out.join(format!("{n}.json")))
            .collect(),
        out_dir: out.join("report"),
    })
    .unwrap();
    assert!(files.iter().any(|f| f.ends_with("mar_d0.png")));
    assert!(files.iter().any(|f| f.ends_with("bha_d0.png")));
    let table = std::fs::read_to_string(out.join("report/table4.md")).unwrap();
    assert!(
        table.contains("| D0 | oracle | 24 | 100.00 (86.20–100.00) |")
            && table.contains("σ = 0.05")
            && table.contains("71.45"),
        "{table}"
    );

    let _ = std::fs::remove_dir_all(&run_dir);
    let _ = std::fs::remove_dir_all(&out);
}

/// The other configurations train end to end too: the paper preset (plain transition, DDPG on
/// the latent) with imagined transitions, the ablation without belief, and (O, A) inputs.
#[test]
fn paper_preset_ablation_and_belief_inputs_train_through_the_server() {
    tch::set_num_threads(1);
    let server = server();
    let mut paper = AgentConfig::paper();
    paper.imagined_fraction = 0.25;
    let mut off = small_config();
    off.belief = false;
    let mut oa = small_config();
    oa.belief_inputs = explorer_agent::config::BeliefInputs::Oa;
    let d1 = EpisodeSpec {
        level: Level::D1,
        rule_set: RuleSet::Physical,
        step_limit: Some(40),
    };
    for (name, mut cfg) in [("paper", paper), ("off", off), ("oa", oa)] {
        cfg.parallel_episodes = 8;
        cfg.lstm_hidden = cfg.lstm_hidden.min(32);
        cfg.learning_starts = 128;
        cfg.belief_learning_starts = 128;
        cfg.belief_batch = 8;
        cfg.belief_update_every = 32;
        cfg.replay_capacity = 10_000;
        cfg.sequence_capacity = 10_000;
        let run_dir = temp_dir(&format!("e2e-{name}"));
        let summary = train(
            &TrainSettings {
                max_episodes: Some(24),
                ..quiet_settings(&server, d1, cfg, run_dir.clone(), 4)
            },
            Arc::new(AtomicBool::new(false)),
        )
        .unwrap();
        assert_eq!(summary.stopped_by, "episode budget", "{name}");
        assert!(
            summary.progress.updates > 0,
            "{name}: {:?}",
            summary.progress
        );
        assert_eq!(summary.progress.belief_updates > 0, name != "off", "{name}");
        let _ = std::fs::remove_dir_all(&run_dir);
    }
}

/// Checkpoint selection keeps the best `finalists` agents by validation and, in the final
/// round, makes the one with the best score on the final seeds `best`.
#[test]
fn the_final_round_plays_the_finalists_again_and_keeps_its_winner() {
    tch::set_num_threads(1);
    let server = server();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let client = rt
        .block_on(connect(&format!("http://{}", server.addr)))
        .unwrap();
    let spec = EpisodeSpec {
        level: Level::D0,
        rule_set: RuleSet::Paper,
        step_limit: Some(400),
    };
    let run_dir = temp_dir("e2e-final-round");
    let settings = Validation {
        every: Duration::from_secs(3600),
        episodes: 8,
        noise: 0.05,
        finalists: 2,
        final_episodes: 8,
    };
    let mut selector = Selector::open(&run_dir, settings).unwrap();
    // Three untrained agents (torch draws each one's weights anew) as if met at steps 100-300.
    for env_steps in [100, 200, 300] {
        let agent = Agent::new(small_config(), Device::Cpu).unwrap();
        selector
            .validate(&rt, &client, spec, &agent, env_steps, 1.0)
            .unwrap();
    }
    let validations: Vec<ValidationRecord> = read_jsonl(&run_dir.join("validation.jsonl")).unwrap();
    assert_eq!(validations.len(), 3);
    // The two best by (WR, PMC), the earlier of equals first.
    let mut ranked = validations.clone();
    ranked.sort_by(|a, b| {
        let (x, y) = (a.top().unwrap(), b.top().unwrap());
        (y.wr, y.pmc)
            .partial_cmp(&(x.wr, x.pmc))
            .unwrap()
            .then(a.env_steps.cmp(&b.env_steps))
    });
    let mut kept: Vec<String> = std::fs::read_dir(run_dir.join(FINALISTS))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    kept.sort();
    let mut expected: Vec<String> = ranked[..2]
        .iter()
        .map(|r| checkpoint_name(r.env_steps))
        .collect();
    expected.sort();
    assert_eq!(kept, expected, "validations {validations:?}");

    let round = selector.final_round(&rt, &client, spec).unwrap().unwrap();
    let on_disk: FinalRound =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join(FINAL_ROUND)).unwrap()).unwrap();
    assert_eq!(on_disk, round);
    let order: Vec<u64> = round
        .finalists
        .iter()
        .map(|f| f.validation.env_steps)
        .collect();
    assert_eq!(order, [ranked[0].env_steps, ranked[1].env_steps]);
    // The winner has the best final score; of equal ones, the better by validation.
    let top = |f: &FinalistRecord| {
        f.final_modes.iter().fold((f64::MIN, f64::MIN), |b, m| {
            if (m.wr, m.pmc) > b {
                (m.wr, m.pmc)
            } else {
                b
            }
        })
    };
    let (a, b) = (top(&round.finalists[0]), top(&round.finalists[1]));
    assert_eq!(round.chosen, usize::from(b > a));
    let chosen = &round.finalists[round.chosen];
    for f in &round.finalists {
        assert_eq!(f.final_modes.len(), 2);
    }
    // `best` is the winner's agent, with its final-round scores.
    let best: ValidationRecord = serde_json::from_str(
        &std::fs::read_to_string(run_dir.join(BEST).join("selection.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(best.finalists, Some(2));
    assert_eq!(best.env_steps, chosen.validation.env_steps);
    assert_eq!(best.modes, chosen.final_modes);
    assert!(best.seeds.contains("2^61"), "{}", best.seeds);
    let actor = |dir: &std::path::Path| std::fs::read(dir.join("actor.safetensors")).unwrap();
    assert_eq!(
        actor(&run_dir.join(BEST)),
        actor(
            &run_dir
                .join(FINALISTS)
                .join(checkpoint_name(best.env_steps))
        )
    );
    Agent::load(&run_dir.join(BEST), Device::Cpu).unwrap();
    let _ = std::fs::remove_dir_all(&run_dir);
}
