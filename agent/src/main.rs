//! `explorer-agent`: train, evaluate and report (see `explorer-agent --help`).

fn main() -> std::process::ExitCode {
    explorer_agent::cli::main()
}
