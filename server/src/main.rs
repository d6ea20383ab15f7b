//! `explorer-server`: see `explorer-server --help`.

use std::process::ExitCode;

use clap::Parser;
use explorer_server::cli::{
    run_baseline, run_serve, BaselineSettings, Cli, Command, ServeSettings,
};

#[global_allocator]
static ALLOCATOR: explorer_server::Allocator = explorer_server::Allocator;

fn main() -> ExitCode {
    // The allocator setting for giving memory back (see `allocator`): may start this binary again.
    explorer_server::allocator::exec_with_settings();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            // One line, without clap's usage block: the first line of its message.
            let text = e.to_string();
            let first = text.lines().next().unwrap_or_default();
            eprintln!(
                "explorer-server: {} (see --help)",
                first.trim_start_matches("error: ")
            );
            return ExitCode::from(2);
        }
        Err(e) => {
            // --help and --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    let result = match cli.command {
        Command::Baseline(args) => BaselineSettings::try_from(args).and_then(|s| run_baseline(&s)),
        Command::Serve(args) => ServeSettings::try_from(args).and_then(run_serve),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("explorer-server: {e:#}");
            ExitCode::from(2)
        }
    }
}
