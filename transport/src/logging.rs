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

/// Set while a progress line is on the terminal, so a log line first
/// clears it instead of being glued to it.
pub static PROGRESS_LINE_SHOWN: std::sync::atomic::AtomicBool =
    std::sync::atomic::AtomicBool::new(false);

/// stderr, clearing the progress line before each log line.
struct ClearingStderr;

impl std::io::Write for ClearingStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut err = std::io::stderr().lock();
        if PROGRESS_LINE_SHOWN.swap(false, std::sync::atomic::Ordering::Relaxed) {
            err.write_all(b"\r\x1b[2K")?;
        }
        err.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

/// The launcher's logging: on a terminal, at `default_level` unless
/// `RUST_LOG` says otherwise, and never garbling the progress line.
pub fn init_terminal_logging(default_level: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_level));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| ClearingStderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .without_time()
        .try_init();
}
