//! `swarm-bridge`: one side of a run carried between two hosts (see the
//! library docs).

use clap::Parser;

fn main() -> std::process::ExitCode {
    transport::init_logging();
    let args = swarm_bridge::Args::parse();
    match swarm_bridge::run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
