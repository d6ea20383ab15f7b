//! `explorer-server`: see `explorer-server --help`.

use std::process::ExitCode;

use clap::Parser;
use explorer_server::cli::{run_baseline, BaselineSettings, Cli, Command};

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let result = match cli.command {
        Command::Baseline(args) => BaselineSettings::try_from(args).and_then(|s| run_baseline(&s)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("explorer-server: {e:#}");
            ExitCode::from(2)
        }
    }
}
