//! `camera-localizer`: position fixes from the overhead camera (see `camera_localizer_process::run`).

use clap::Parser;

fn main() -> std::process::ExitCode {
    transport::init_logging();
    let args = camera_localizer_process::Args::parse();
    match camera_localizer_process::run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
