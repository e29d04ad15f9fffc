//! Logging for the swarm's processes: `tracing` to stderr (which the
//! launcher sends to `DIR/logs/NAME.log`), filtered by `RUST_LOG` (default
//! `info`). iceoryx2's own log level is set separately
//! ([`crate::init_iceoryx_logging`], `IOX2_LOG_LEVEL`).

/// Installs the process-wide subscriber; later calls do nothing.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}
