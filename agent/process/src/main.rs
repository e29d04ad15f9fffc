//! `agent`: one robot's mind as its own process (see `agent_process::run`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    transport::init_logging();
    let args = agent_process::Args::parse();
    match agent_process::run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
