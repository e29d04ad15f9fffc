use std::net::SocketAddr;
use std::path::PathBuf;

/// What went wrong with a recording; every message names the file (or the
/// live server's address).
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    // The source is not in the message: it is the error's source, which
    // reports (anyhow's `{:#}`) print after it.
    #[error("{}: cannot {action}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    #[error("{}: not an MCAP file (it does not start with the MCAP magic bytes)", path.display())]
    NotMcap { path: PathBuf },
    #[error(
        "{}: no swarm metadata (MCAP metadata record \"{}\"): not a swarm recording, or cut off before its first flush",
        path.display(),
        crate::METADATA_NAME
    )]
    NoMetadata { path: PathBuf },
    #[error("{}: bad swarm metadata: {what}", path.display())]
    BadMetadata { path: PathBuf, what: String },
    #[error(
        "{}: recording format {found} is not supported (this swarm reads formats 1 to {})",
        path.display(),
        crate::FORMAT_VERSION
    )]
    UnsupportedFormat { path: PathBuf, found: String },
    #[error("{}: corrupt MCAP data", path.display())]
    Corrupt {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{}: snapshot message {index} (log time {log_time_ns} ns) cannot be decoded: {what}", path.display())]
    BadSnapshot {
        path: PathBuf,
        index: usize,
        log_time_ns: u64,
        what: String,
    },
    #[error("{}: {topic} message (log time {log_time_ns} ns) cannot be decoded: {what}", path.display())]
    BadSensors {
        path: PathBuf,
        topic: String,
        log_time_ns: u64,
        what: String,
    },
    #[error("{}: writing MCAP", path.display())]
    Write {
        path: PathBuf,
        source: mcap::McapError,
    },
    #[error("{}: cannot encode {what}: {reason}", path.display())]
    Encode {
        path: PathBuf,
        what: String,
        reason: String,
    },
    #[error("{}: {what}", path.display())]
    BadInput { path: PathBuf, what: String },
    #[error("cannot serve the Foxglove WebSocket protocol on {addr}")]
    Serve {
        addr: SocketAddr,
        source: foxglove::FoxgloveError,
    },
    #[error(
        "cannot serve the Foxglove WebSocket protocol on {addr}: this swarm was built without its `foxglove` feature"
    )]
    LiveNotBuilt { addr: SocketAddr },
    #[error("Foxglove WebSocket server on {addr}: {what}")]
    Live { addr: SocketAddr, what: String },
}
