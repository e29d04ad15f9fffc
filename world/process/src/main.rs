//! `world`: physics, sensors and camera frames of a swarm (see `world_process::run`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = world_process::Args::parse();
    match world_process::run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("world: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
