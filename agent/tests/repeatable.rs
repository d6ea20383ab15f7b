//! A training run repeats from its seed. Alone in its test binary: torch's generator is one
//! per process, and tests beside it in the same process would draw from it too.

mod common;

use explorer_agent::env::EpisodeSpec;
use explorer_agent::metrics::read_jsonl;
use explorer_agent::selection::{Validation, ValidationRecord};
use explorer_agent::train::{train, TrainSettings};
use explorer_model::{Level, RuleSet};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use common::{quiet_settings, small_config, temp_dir, ServerProcess};

/// A seed gives the same run whether it validates or not, and wherever the validations fall:
/// the same episodes and, bit for bit, the same networks, optimizers and memories. (Noisy
/// validation draws from a generator of its own, not from torch's, which the ELBO uses.)
#[test]
fn a_seed_repeats_its_run_whether_or_not_it_validates() {
    tch::set_num_threads(1);
    let server = ServerProcess::start();
    let run = |name: &str, validation: Option<Validation>| {
        let run_dir = temp_dir(name);
        let spec = EpisodeSpec {
            level: Level::D0,
            rule_set: RuleSet::Paper,
            step_limit: Some(60),
        };
        let settings = TrainSettings {
            max_steps: Some(1_200),
            validation,
            ..quiet_settings(&server, spec, small_config(), run_dir.clone(), 9)
        };
        let summary = train(&settings, Arc::new(AtomicBool::new(false))).unwrap();
        let validations = read_jsonl::<ValidationRecord>(&run_dir.join("validation.jsonl"))
            .map_or(0, |v| v.len());
        let mut files = vec![std::fs::read(run_dir.join("episodes.jsonl")).unwrap()];
        for f in [
            "actor.safetensors",
            "critic.safetensors",
            "critic_target.safetensors",
            "belief.safetensors",
            "optimizers.safetensors",
            "memory.safetensors",
        ] {
            files.push(std::fs::read(summary.checkpoint.join(f)).unwrap());
        }
        let _ = std::fs::remove_dir_all(&run_dir);
        (validations, files)
    };
    let (none, plain) = run("repeat-plain", None);
    let often = Validation {
        every: Duration::from_millis(150),
        episodes: 4,
        noise: 0.05,
        finalists: 1,
        final_episodes: 1,
    };
    let (some, validated) = run("repeat-validated", Some(often));
    assert_eq!(none, 0);
    assert!(some >= 2, "{some} validations");
    assert!(plain[0].len() > 100, "episodes were recorded");
    for (k, (a, b)) in plain.iter().zip(&validated).enumerate() {
        assert!(a == b, "file {k} differs between the runs");
    }
}
