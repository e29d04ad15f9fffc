//! `world`: physics, sensors and camera frames of a swarm (see `world_process::run`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    transport::init_logging();
    let args = world_process::Args::parse();
    match world_process::run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
