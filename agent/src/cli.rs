//! The `explorer-agent` command line: raw flags (clap) → validated settings → run.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use explorer_model::policy::PolicyKind;
use explorer_model::{Level, RuleSet};
use std::path::PathBuf;
use std::process::ExitCode;
use std::str::FromStr;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use crate::config::{AgentConfig, Preset};
use crate::env::{EpisodeSpec, DEFAULT_SERVER, MAX_EPISODES};
use crate::eval::{evaluate, EvalPolicy, EvalSettings};
use crate::report::{report, ReportSettings};
use crate::selection::Validation;
use crate::time_scale::TimeScales;
use crate::train::{train, TrainSettings};

/// The paper's DDPG with a variational belief model, trained and evaluated through
/// explorer-server over gRPC.
#[derive(Debug, Parser)]
#[command(name = "explorer-agent", version)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Train at a level; writes metrics and resumable checkpoints into --run-dir.
    Train(TrainArgs),
    /// Evaluate a checkpoint or a baseline on the fixed evaluation seeds.
    Eval(EvalArgs),
    /// Draw MAR and BHA curves (PNG) and write the Table-4-style summary (Markdown).
    Report(ReportArgs),
}

#[derive(Debug, Args)]
struct ServerArgs {
    /// The server's address.
    #[arg(long, env = "EXPLORER_SERVER", default_value = DEFAULT_SERVER)]
    server: String,
    /// Level: d0, d1, d2 or d3.
    #[arg(long, default_value = "d0")]
    level: String,
    /// Rule set: paper or physical.
    #[arg(long, default_value = "paper")]
    rule_set: String,
    /// Step limit instead of the level's (for smoke runs; reports name it).
    #[arg(long)]
    step_limit: Option<u32>,
    /// Torch intra-op threads.
    #[arg(long, default_value_t = 1)]
    threads: i32,
}

#[derive(Debug, Args)]
struct TrainArgs {
    #[command(flatten)]
    server: ServerArgs,
    /// Hyper-parameter preset: paper (Table 2's literal per-step values at every level) or
    /// tuned (time scales in seconds of flight, converted to steps with the level's τ).
    #[arg(long, default_value = "paper")]
    preset: String,
    /// The belief model: on, or off (DDPG acts on the raw observation vector).
    #[arg(long, default_value = "on")]
    belief: String,
    /// What the recognition network conditions on: oar (O, A, R) or oa (O, A).
    #[arg(long)]
    belief_inputs: Option<String>,
    /// Fraction of each DDPG batch imagined with the generative model (needs ddpg_input =
    /// belief, i.e. the paper preset).
    #[arg(long)]
    imagined_fraction: Option<f64>,
    /// Episodes stepped in parallel.
    #[arg(long)]
    parallel: Option<usize>,
    /// Seconds of flight each action is held for (tuned preset; 0 = a decision every env
    /// step). Default: the preset's.
    #[arg(long, value_name = "SECONDS")]
    action_repeat: Option<f64>,
    /// Intrinsic reward for sweeping the whole spawn volume (≥ 0; needs the coverage map of
    /// the tuned preset). Default: the preset's.
    #[arg(long)]
    coverage_bonus: Option<f64>,
    /// Seconds of flight over which DDPG's learning rates halve (tuned preset; 0 = constant
    /// rates). Default: the preset's.
    #[arg(long, value_name = "SECONDS")]
    lr_half_life: Option<f64>,
    /// How the coverage bonus values a step's newly swept share: swept or conditional.
    /// Default: the preset's.
    #[arg(long)]
    search_reward: Option<String>,
    /// Run directory (metrics, checkpoints).
    #[arg(long)]
    run_dir: PathBuf,
    /// Seed of torch and of the training episodes.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop after this many minutes of training.
    #[arg(long)]
    minutes: Option<f64>,
    /// Stop after this many finished episodes.
    #[arg(long)]
    episodes: Option<u64>,
    /// Stop after this many transitions (decisions: env steps where each action is held one
    /// step, as at D0; see --action-repeat).
    #[arg(long)]
    steps: Option<u64>,
    /// Minutes between checkpoints.
    #[arg(long, default_value_t = 5.0)]
    checkpoint_minutes: f64,
    /// Seconds between progress lines.
    #[arg(long, default_value_t = 10.0)]
    progress_seconds: f64,
    /// Continue from the run directory's latest checkpoint.
    #[arg(long)]
    resume: bool,
    /// No progress lines on stderr.
    #[arg(long)]
    quiet: bool,
    /// Minutes of training between validations on the validation seeds, which keep the best
    /// agent in RUN_DIR/best (0 = no validation; the last checkpoint is the result).
    #[arg(long, default_value_t = 0.0)]
    validate_minutes: f64,
    /// Validation episodes per mode.
    #[arg(long, default_value_t = 200)]
    validation_episodes: u64,
    /// σ of the noisy validation mode (0 = deterministic only).
    #[arg(long, default_value_t = 0.05)]
    validation_noise: f64,
    /// Agents kept as finalists (the best by validation) and played again at the end on
    /// seeds of their own, the winner becoming RUN_DIR/best (1 = no final round: the best
    /// validation is the result).
    #[arg(long, default_value_t = 1)]
    finalists: usize,
    /// Episodes per mode of the final round.
    #[arg(long, default_value_t = 500)]
    final_episodes: u64,
}

#[derive(Debug, Args)]
struct EvalArgs {
    #[command(flatten)]
    server: ServerArgs,
    /// A checkpoint directory, or a run directory (its latest checkpoint).
    #[arg(long, conflicts_with = "policy")]
    checkpoint: Option<PathBuf>,
    /// A baseline: random, lawnmower or oracle.
    #[arg(long)]
    policy: Option<String>,
    /// Evaluation episodes (seeds 2^63 + i, i < episodes).
    #[arg(long, default_value_t = 1000)]
    episodes: u64,
    /// Episodes stepped in parallel.
    #[arg(long, default_value_t = 64)]
    parallel: usize,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// Base name of the output files (default: the policy or run name and the level).
    #[arg(long)]
    name: Option<String>,
    /// Exploration noise σ kept while evaluating a checkpoint (0 = deterministic).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
}

#[derive(Debug, Args)]
struct ReportArgs {
    /// A training run directory (repeatable).
    #[arg(long = "run")]
    runs: Vec<PathBuf>,
    /// An evaluation summary JSON (repeatable).
    #[arg(long = "eval")]
    evals: Vec<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "results")]
    out: PathBuf,
}

fn spec(a: &ServerArgs) -> Result<EpisodeSpec> {
    let level = match a.level.to_ascii_lowercase().as_str() {
        "d0" => Level::D0,
        "d1" => Level::D1,
        "d2" => Level::D2,
        "d3" => Level::D3,
        other => bail!("--level `{other}`: allowed d0, d1, d2 or d3"),
    };
    let rule_set: RuleSet = a
        .rule_set
        .parse()
        .with_context(|| format!("--rule-set `{}`", a.rule_set))?;
    if !(1..=64).contains(&a.threads) {
        bail!("--threads {}: allowed 1 to 64", a.threads);
    }
    if a.step_limit == Some(0) {
        bail!("--step-limit 0: must be at least 1");
    }
    tch::set_num_threads(a.threads);
    Ok(EpisodeSpec {
        level,
        rule_set,
        step_limit: a.step_limit,
    })
}

fn minutes(flag: &str, m: f64) -> Result<Duration> {
    if !(m.is_finite() && m > 0.0) {
        bail!("{flag} {m}: must be a number of minutes > 0");
    }
    Ok(Duration::from_secs_f64(m * 60.0))
}

/// `cfg` with the time scale that `set` writes at `seconds` of flight (0 = none) for the flag
/// `flag`, its step fields converted anew at env step `tau`.
fn with_seconds(
    cfg: AgentConfig,
    flag: &str,
    seconds: f64,
    tau: f64,
    set: impl FnOnce(&mut TimeScales, Option<f64>),
) -> Result<AgentConfig> {
    if !(seconds.is_finite() && seconds >= 0.0) {
        bail!("{flag} {seconds}: must be a finite number of seconds ≥ 0");
    }
    let value = (seconds > 0.0).then_some(seconds);
    cfg.with_time_scales(tau, |ts| set(ts, value))
        .map_err(|e| anyhow::anyhow!("{flag}: {e}; use --preset tuned"))
}

/// `cfg` with each action held for `seconds` of flight (0 = none).
fn with_action_repeat(cfg: AgentConfig, seconds: f64, tau: f64) -> Result<AgentConfig> {
    with_seconds(cfg, "--action-repeat", seconds, tau, |ts, v| {
        ts.action_repeat_s = v
    })
}

/// `cfg` with DDPG's learning rates halving every `seconds` of flight (0 = constant).
fn with_lr_half_life(cfg: AgentConfig, seconds: f64, tau: f64) -> Result<AgentConfig> {
    with_seconds(cfg, "--lr-half-life", seconds, tau, |ts, v| {
        ts.lr_half_life_s = v
    })
}

/// The value of flag `flag`, parsed.
fn parse_flag<T: FromStr<Err = String>>(value: &str, flag: &str) -> Result<T> {
    value
        .parse()
        .map_err(anyhow::Error::msg)
        .context(flag.to_string())
}

fn train_settings(a: TrainArgs) -> Result<TrainSettings> {
    let spec = spec(&a.server)?;
    let preset: Preset = parse_flag(&a.preset, "--preset")?;
    // `tuned` converts its seconds with the level's τ; `paper` keeps Table 2 per step.
    let mut cfg = AgentConfig::preset_at(preset, spec.level.tau())
        .map_err(anyhow::Error::msg)
        .context("--level")?;
    cfg.belief = match a.belief.as_str() {
        "on" => true,
        "off" => false,
        other => bail!("--belief `{other}`: allowed on or off"),
    };
    if let Some(b) = &a.belief_inputs {
        cfg.belief_inputs = parse_flag(b, "--belief-inputs")?;
    }
    if let Some(f) = a.imagined_fraction {
        cfg.imagined_fraction = f;
    }
    if let Some(p) = a.parallel {
        cfg.parallel_episodes = p;
    }
    if let Some(seconds) = a.action_repeat {
        cfg = with_action_repeat(cfg, seconds, spec.level.tau())?;
    }
    if let Some(seconds) = a.lr_half_life {
        cfg = with_lr_half_life(cfg, seconds, spec.level.tau())?;
    }
    if let Some(b) = a.coverage_bonus {
        cfg.coverage_bonus = b;
    }
    if let Some(r) = &a.search_reward {
        cfg.search_reward = parse_flag(r, "--search-reward")?;
    }
    cfg.validate()
        .map_err(anyhow::Error::msg)
        .context("configuration")?;
    let validation = validation(&a)?;
    Ok(TrainSettings {
        server: a.server.server,
        spec,
        cfg,
        run_dir: a.run_dir,
        seed: a.seed,
        max_time: a.minutes.map(|m| minutes("--minutes", m)).transpose()?,
        max_episodes: a.episodes,
        max_steps: a.steps,
        checkpoint_every: minutes("--checkpoint-minutes", a.checkpoint_minutes)?,
        progress_every: Duration::from_secs_f64(a.progress_seconds.max(0.0)),
        resume: a.resume,
        verbose: !a.quiet,
        validation,
    })
}

/// An exploration noise σ from the command line: in [0, 1].
fn noise(flag: &str, v: f64) -> Result<f64> {
    if !(0.0..=1.0).contains(&v) {
        bail!("{flag} {v}: must lie in [0, 1]");
    }
    Ok(v)
}

fn validation(a: &TrainArgs) -> Result<Option<Validation>> {
    if a.validate_minutes == 0.0 {
        return Ok(None);
    }
    if !(1..=MAX_FINALISTS).contains(&a.finalists) {
        bail!(
            "--finalists {}: must lie in 1..={MAX_FINALISTS} (1 = no final round)",
            a.finalists
        );
    }
    Ok(Some(Validation {
        every: minutes("--validate-minutes", a.validate_minutes)?,
        episodes: episode_count("--validation-episodes", a.validation_episodes)?,
        noise: noise("--validation-noise", a.validation_noise)?,
        finalists: a.finalists,
        final_episodes: episode_count("--final-episodes", a.final_episodes)?,
    }))
}

/// Finalists a run may keep (each is a copy of the agent on disk).
const MAX_FINALISTS: usize = 20;

/// A count of evaluation or selection episodes: at least 1, and few enough that its seeds stay
/// apart from the other sets ([`MAX_EPISODES`]).
fn episode_count(flag: &str, n: u64) -> Result<u64> {
    if !(1..=MAX_EPISODES).contains(&n) {
        bail!("{flag} {n}: must lie in 1..={MAX_EPISODES}");
    }
    Ok(n)
}

fn eval_settings(a: EvalArgs) -> Result<EvalSettings> {
    let spec = spec(&a.server)?;
    let policy = match (&a.checkpoint, &a.policy) {
        (Some(c), None) => EvalPolicy::Checkpoint(c.clone()),
        (None, Some(p)) => {
            EvalPolicy::Baseline(p.parse::<PolicyKind>().map_err(anyhow::Error::msg)?)
        }
        _ => bail!("give exactly one of --checkpoint PATH or --policy random|lawnmower|oracle"),
    };
    if a.parallel == 0 {
        bail!("--parallel 0: must be at least 1");
    }
    let episodes = episode_count("--episodes", a.episodes)?;
    let level = spec.level.to_string().to_lowercase();
    let name = a.name.unwrap_or_else(|| match &policy {
        EvalPolicy::Baseline(k) => format!("{k}-{level}"),
        EvalPolicy::Checkpoint(p) => format!(
            "{}-{level}",
            p.file_name()
                .map_or_else(|| "checkpoint".into(), |n| n.to_string_lossy().into_owned())
        ),
    });
    Ok(EvalSettings {
        server: a.server.server,
        spec,
        policy,
        episodes,
        parallel: a.parallel,
        name,
        out_dir: a.out,
        noise: noise("--noise", a.noise)?,
    })
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(a) => {
            let s = train_settings(a)?;
            let stop = Arc::new(AtomicBool::new(false));
            crate::train::stop_on_ctrl_c(stop.clone());
            let summary = train(&s, stop)?;
            println!(
                "trained {} episodes, {} transitions in {:.1} min ({}): {:.0} transitions/s, \
                 {:.1} DDPG updates/s, {:.2} ELBO updates/s; checkpoint {}",
                summary.progress.episodes_finished,
                summary.progress.env_steps,
                summary.progress.train_seconds / 60.0,
                summary.stopped_by,
                summary.env_steps_per_s,
                summary.updates_per_s,
                summary.belief_updates_per_s,
                summary.checkpoint.display()
            );
        }
        Command::Eval(a) => {
            let s = eval_settings(a)?;
            let e = evaluate(&s)?;
            println!(
                "{} at {} ({} episodes): WR {:.2} %  PMC {:.2} %  MAR {:.3}  BHA {:.3}  \
                 length {:.1}  {:.1} s → {}/{}.json",
                s.name,
                e.level,
                e.episodes,
                e.wr,
                e.pmc,
                e.mar,
                e.bha,
                e.mean_length,
                e.seconds,
                s.out_dir.display(),
                s.name
            );
        }
        Command::Report(a) => {
            if a.runs.is_empty() && a.evals.is_empty() {
                bail!("nothing to report: give --run DIR and/or --eval FILE");
            }
            let files = report(&ReportSettings {
                runs: a.runs,
                evals: a.evals,
                out_dir: a.out,
            })?;
            for f in files {
                println!("{}", f.display());
            }
        }
    }
    Ok(())
}

/// Parses the command line and runs it; errors print with their causes and exit 2.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("explorer-agent: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lr_half_life_flag_converts_seconds_and_refuses_what_it_cannot() {
        let tau = Level::D3.tau();
        let tuned = AgentConfig::preset_at(Preset::Tuned, tau).unwrap();
        let c = with_lr_half_life(tuned.clone(), 1.0e6, tau).unwrap();
        // 1 M s of flight in decisions of 1 s (the 1 s hold at D3).
        assert_eq!(c.lr_half_life_steps, Some(1_000_000));
        assert_eq!(
            with_lr_half_life(c, 0.0, tau).unwrap().lr_half_life_steps,
            None
        );
        for bad in [-1.0, f64::NAN] {
            let e = with_lr_half_life(tuned.clone(), bad, tau).unwrap_err();
            assert!(e.to_string().contains("--lr-half-life"), "{e}");
        }
        let e = with_lr_half_life(AgentConfig::paper(), 1.0, tau).unwrap_err();
        assert!(e.to_string().contains("--preset tuned"), "{e}");
    }

    #[test]
    fn the_action_repeat_flag_converts_seconds_and_refuses_what_it_cannot() {
        let tau = Level::D3.tau();
        let tuned = AgentConfig::preset_at(Preset::Tuned, tau).unwrap();
        assert_eq!(tuned.action_repeat, 10);
        // 0 = a decision every env step: the counts are then in 0.1 s steps.
        let every = with_action_repeat(tuned.clone(), 0.0, tau).unwrap();
        assert_eq!((every.action_repeat, every.bptt_window), (1, 160));
        let two = with_action_repeat(tuned.clone(), 2.0, tau).unwrap();
        assert_eq!((two.action_repeat, two.bptt_window), (20, 8));
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let e = with_action_repeat(tuned.clone(), bad, tau).unwrap_err();
            assert!(e.to_string().contains("--action-repeat"), "{e}");
        }
        let e = with_action_repeat(AgentConfig::paper(), 1.0, tau).unwrap_err();
        assert!(e.to_string().contains("paper"), "{e}");
    }

    /// The `train` settings of a command line (after `explorer-agent train`).
    fn train_line(args: &[&str]) -> Result<TrainSettings> {
        let line = ["explorer-agent", "train", "--run-dir", "/tmp/unused"];
        let cli = Cli::try_parse_from(line.iter().chain(args)).unwrap();
        match cli.command {
            Command::Train(a) => train_settings(a),
            _ => unreachable!("a train command line"),
        }
    }

    #[test]
    fn selection_flags_are_checked_and_off_by_default() {
        assert!(train_line(&[]).unwrap().validation.is_none());
        let v = train_line(&["--validate-minutes", "2"])
            .unwrap()
            .validation
            .unwrap();
        assert_eq!((v.episodes, v.finalists, v.final_episodes), (200, 1, 500));
        let v = train_line(&["--validate-minutes", "2", "--finalists", "3"])
            .unwrap()
            .validation
            .unwrap();
        assert_eq!(v.finalists, 3);
        let too_many = (MAX_EPISODES + 1).to_string();
        for (flag, bad) in [
            ("--finalists", "0"),
            ("--finalists", "21"),
            ("--final-episodes", "0"),
            ("--validation-episodes", "0"),
            ("--validation-episodes", too_many.as_str()),
        ] {
            let e = train_line(&["--validate-minutes", "2", flag, bad]).unwrap_err();
            assert!(
                e.to_string()
                    .starts_with(&format!("{flag} {bad}: must lie in")),
                "{e}"
            );
        }
    }
}
