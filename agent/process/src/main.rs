//! `agent`: one robot's mind as its own process (see `agent_process::run`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    let args = agent_process::Args::parse();
    match agent_process::run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("agent {}: error: {e:#}", args.id);
            std::process::ExitCode::FAILURE
        }
    }
}
