//! `explorer-server baseline`: a baseline policy over N episodes on all cores, with the
//! metrics of docs/model.md Sec. 10 and the throughput.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::Serialize;

use super::CliError;
use crate::render::{record_baseline_to_file, GifOptions, RenderError};
use explorer_model::policy::PolicyKind;
use explorer_model::{play_baseline, Aggregate, EpisodeSummary, Level, Params, RuleSet};

/// Raw flags of `baseline`.
#[derive(Debug, Args)]
pub struct BaselineArgs {
    /// Policy: random, lawnmower or oracle.
    #[arg(long, default_value = "random")]
    pub policy: String,
    /// Level 0..3 (D0: τ = 1 s, D1: 0.5 s, D2: 0.2 s, D3: 0.1 s).
    #[arg(long, default_value_t = 0)]
    pub level: i64,
    /// Number of episodes (≥ 1).
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Base seed; episode i uses a seed derived from (seed, i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Rule set: paper or physical.
    #[arg(long, default_value = "paper")]
    pub rules: String,
    /// End an episode `located` after this many detection steps (0 = off, the default).
    #[arg(long)]
    pub located_after: Option<u32>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write an animated GIF of each of the first `--record-episodes` episodes to
    /// DIR/episode-<i>.gif (replayed after the timed run, so the throughput is unaffected).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// How many episodes `--record` films, from episode 0 (≥ 1).
    #[arg(long, default_value_t = 5, requires = "record")]
    pub record_episodes: u64,
}

/// Validated settings of `baseline`.
#[derive(Debug, Clone)]
pub struct BaselineSettings {
    /// The policy.
    pub policy: PolicyKind,
    /// The level.
    pub level: Level,
    /// The episode parameters.
    pub params: Params,
    /// Episodes to run.
    pub episodes: u64,
    /// Base seed.
    pub seed: u64,
    /// JSON output.
    pub json: bool,
    /// Where to write GIFs of the first episodes, and how many.
    pub record: Option<RecordSettings>,
}

/// Validated `--record` settings of `baseline`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordSettings {
    /// Directory of the GIFs (created if missing).
    pub dir: PathBuf,
    /// Episodes 0..episodes are filmed.
    pub episodes: u64,
}

impl TryFrom<BaselineArgs> for BaselineSettings {
    type Error = CliError;
    fn try_from(a: BaselineArgs) -> Result<Self, CliError> {
        let policy: PolicyKind = a
            .policy
            .parse()
            .map_err(|e| CliError::Flag(format!("--policy: {e}")))?;
        let level =
            Level::from_index(a.level).map_err(|e| CliError::Flag(format!("--level: {e}")))?;
        let rules: RuleSet = a
            .rules
            .parse()
            .map_err(|e| CliError::Flag(format!("--rules: {e}")))?;
        if a.episodes == 0 {
            return Err(CliError::Flag(
                "--episodes: 0 is out of range: allowed an integer >= 1".into(),
            ));
        }
        let mut params = Params::for_level(level, rules);
        if let Some(n) = a.located_after {
            params.located_after = n;
        }
        params.validate()?;
        if a.record_episodes == 0 {
            return Err(CliError::Flag(
                "--record-episodes: 0 is out of range: allowed an integer >= 1".into(),
            ));
        }
        let record = a.record.map(|dir| RecordSettings {
            dir,
            episodes: a.record_episodes.min(a.episodes),
        });
        Ok(BaselineSettings {
            policy,
            level,
            params,
            episodes: a.episodes,
            seed: a.seed,
            json: a.json,
            record,
        })
    }
}

/// What a baseline run measured.
#[derive(Debug, Clone, Serialize)]
pub struct BaselineReport {
    /// Policy name.
    pub policy: &'static str,
    /// Level, "D0".."D3".
    pub level: String,
    /// Rule set name.
    pub rules: &'static str,
    /// Collision sampling mode.
    pub collision_sampling: &'static str,
    /// `located_after` in force (0 = off).
    pub located_after: u32,
    /// Base seed.
    pub seed: u64,
    /// Episodes run.
    pub episodes: u64,
    /// WR, %.
    pub win_rate: f64,
    /// PMC, %.
    pub mission_completion: f64,
    /// Mean episode MAR.
    pub mean_mar: f64,
    /// Mean episode BHA (q/π).
    pub mean_bha: f64,
    /// Mean episode length, steps.
    pub mean_length: f64,
    /// Episodes that ended `destroyed`.
    pub destroyed: u64,
    /// Episodes that ended `located`.
    pub located: u64,
    /// Episodes that ended `timeout`.
    pub timeout: u64,
    /// Environment steps per second over all threads.
    pub steps_per_second: f64,
    /// Worker threads.
    pub threads: usize,
    /// Wall-clock time, s.
    pub seconds: f64,
}

/// Runs the episodes on all cores (in episode order for the sums, so the figures do not
/// depend on the thread count) and returns the report.
pub fn measure_baseline(
    s: &BaselineSettings,
    progress: &ProgressBar,
) -> Result<BaselineReport, CliError> {
    let start = Instant::now();
    let summaries: Vec<EpisodeSummary> = (0..s.episodes)
        .into_par_iter()
        .map(|i| {
            let r = play_baseline(&s.params, s.policy, s.seed, i);
            progress.inc(1);
            r
        })
        .collect::<Result<_, _>>()?;
    let seconds = start.elapsed().as_secs_f64();
    let mut agg = Aggregate::default();
    for summary in &summaries {
        agg.add(summary);
    }
    Ok(BaselineReport {
        policy: s.policy.name(),
        level: s.level.to_string(),
        rules: s.params.rules.name(),
        collision_sampling: s.params.collision_sampling.name(),
        located_after: s.params.located_after,
        seed: s.seed,
        episodes: agg.episodes,
        win_rate: agg.win_rate(),
        mission_completion: agg.mission_completion(),
        mean_mar: agg.mean_mar(),
        mean_bha: agg.mean_bha(),
        mean_length: agg.mean_length(),
        destroyed: agg.destroyed,
        located: agg.located_outcome,
        timeout: agg.timeout,
        steps_per_second: agg.steps as f64 / seconds,
        threads: rayon::current_num_threads(),
        seconds,
    })
}

/// `explorer-server baseline`: measure and print.
pub fn run_baseline(s: &BaselineSettings) -> Result<(), CliError> {
    let progress = if std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(s.episodes);
        bar.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} episodes  {per_sec}  ETA {eta}")
                .expect("static template"),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let report = measure_baseline(s, &progress)?;
    progress.finish_and_clear();
    if s.json {
        println!(
            "{}",
            serde_json::to_string(&report).expect("report serializes")
        );
    } else {
        print!("{}", format_report(&report));
    }
    if let Some(record) = &s.record {
        record_episodes(s, record)?;
    }
    Ok(())
}

/// `--record`: replays episodes 0..K of the run (same seeds, so the same trajectories) and
/// writes DIR/episode-<i>.gif for each, reporting each file on stderr.
pub fn record_episodes(s: &BaselineSettings, record: &RecordSettings) -> Result<(), CliError> {
    let failed = |what: String, e: RenderError| match e {
        RenderError::Sim(e) => CliError::Sim(e),
        e => CliError::Flag(format!("--record {}: {what}: {e}", record.dir.display())),
    };
    std::fs::create_dir_all(&record.dir)
        .map_err(|e| failed("cannot create the directory".into(), e.into()))?;
    let written: Vec<String> = (0..record.episodes)
        .into_par_iter()
        .map(|i| {
            let path = record.dir.join(format!("episode-{i}.gif"));
            let r = record_baseline_to_file(
                &s.params,
                s.policy,
                s.seed,
                i,
                &path,
                GifOptions::default(),
            )
            .map_err(|e| failed(format!("episode {i}"), e))?;
            Ok(format!(
                "recorded {}: {} after {} steps, {} frames, {} KiB",
                path.display(),
                r.summary.outcome,
                r.summary.length,
                r.frames,
                r.bytes.div_ceil(1024)
            ))
        })
        .collect::<Result<_, CliError>>()?;
    for line in written {
        eprintln!("{line}");
    }
    Ok(())
}

/// The human-readable table of a report.
pub fn format_report(r: &BaselineReport) -> String {
    format!(
        "policy {} | level {} | rules {} (collision {}, located_after {}) | seed {}\n\
         episodes        {}\n\
         WR              {:.2} %\n\
         PMC             {:.2} %\n\
         mean MAR        {:.4}\n\
         mean BHA        {:.4}\n\
         mean length     {:.1} steps\n\
         outcomes        destroyed {} | located {} | timeout {}\n\
         throughput      {:.0} env-steps/s on {} threads ({:.2} s)\n",
        r.policy,
        r.level,
        r.rules,
        r.collision_sampling,
        r.located_after,
        r.seed,
        r.episodes,
        r.win_rate,
        r.mission_completion,
        r.mean_mar,
        r.mean_bha,
        r.mean_length,
        r.destroyed,
        r.located,
        r.timeout,
        r.steps_per_second,
        r.threads,
        r.seconds,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

    fn settings(args: &[&str]) -> Result<BaselineSettings, String> {
        let cli = Cli::try_parse_from(["explorer-server", "baseline"].iter().chain(args))
            .map_err(|e| e.to_string())?;
        match cli.command {
            Command::Baseline(a) => BaselineSettings::try_from(a).map_err(|e| e.to_string()),
            #[allow(unreachable_patterns)]
            _ => Err("not baseline".into()),
        }
    }

    #[test]
    fn record_flags_validate() {
        let s = settings(&["--episodes", "3"]).expect("valid");
        assert_eq!(s.record, None);
        let s = settings(&["--episodes", "3", "--record", "out"]).expect("valid");
        assert_eq!(
            s.record,
            Some(RecordSettings {
                dir: "out".into(),
                episodes: 3
            })
        );
        let s = settings(&["--record", "out", "--record-episodes", "2"]).expect("valid");
        assert_eq!(s.record.map(|r| r.episodes), Some(2));
        let e = settings(&["--record", "out", "--record-episodes", "0"]).expect_err("0");
        assert!(e.contains("--record-episodes"), "{e}");
        assert!(settings(&["--record-episodes", "2"]).is_err());
    }

    #[test]
    fn record_writes_a_gif_per_episode() {
        let dir = std::env::temp_dir().join(format!("explorer-record-{}", std::process::id()));
        let mut s = settings(&["--episodes", "4", "--seed", "9"]).expect("valid");
        s.params.step_limit = 12;
        let record = RecordSettings {
            dir: dir.clone(),
            episodes: 2,
        };
        record_episodes(&s, &record).expect("records");
        for i in 0..2 {
            let bytes = std::fs::read(dir.join(format!("episode-{i}.gif"))).expect("written");
            let decoder = gif::DecodeOptions::new()
                .read_info(std::io::Cursor::new(bytes))
                .expect("a GIF");
            assert_eq!((decoder.width(), decoder.height()), (1050, 600));
        }
        assert!(!dir.join("episode-2.gif").exists());
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }
}
