//! The `explorer-server` command line: raw flags are parsed by clap, validated into settings,
//! then run. Every error prints on one line and exits with status 2.

mod baseline;
mod serve;

pub use baseline::{
    format_report, measure_baseline, run_baseline, BaselineArgs, BaselineReport, BaselineSettings,
};

pub use serve::{run_serve, ServeArgs, ServeSettings};

use explorer_model::SimError;

/// The command line's one error type.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A flag with a value outside its range.
    #[error("{0}")]
    Flag(String),
    /// The model refused the settings.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The server could not run.
    #[error("server: {0}")]
    Serve(#[from] crate::service::ServeError),
}

use clap::{Parser, Subcommand};

/// Explorer simulation server and tools.
#[derive(Debug, Parser)]
#[command(name = "explorer-server", version, about)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a baseline policy in-process for N episodes and print WR, PMC, MAR, BHA.
    Baseline(BaselineArgs),
    /// Serve explorer.v1 over gRPC until SIGINT/SIGTERM (then drain).
    Serve(ServeArgs),
}
