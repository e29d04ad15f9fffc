//! A run's `recording.mcap`: written tick by tick by [`Recorder`], read back
//! losslessly by [`read`] (for `swarm report`) and [`read_info`] (for
//! `swarm sim --from`).
//!
//! The file is plain MCAP with zstd-compressed chunks. Standard tools see the
//! Foxglove well-known schemas (protobuf) and JSON channels; the swarm tool
//! itself reads only the `swarm` metadata record and the `/swarm/snapshot`
//! channel, which carries every
//! [`TickSnapshot`](swarm_common::snapshot::TickSnapshot) bit for bit. Every channel,
//! schema and metadata key is listed in `recording/README.md`.
//!
//! The same channels can be served live to Foxglove (its WebSocket
//! protocol) by the same [`Recorder`], from the same bytes.
//!
//! Message log and publish times are simulated time, tick · dt in
//! nanoseconds from 0, so viewers show the run on its own time line.

mod encode;
mod error;
mod live;
pub mod quad;
mod reader;
mod snapshot;
mod writer;

pub use error::RecordingError;
pub use reader::{Recording, read, read_info};
pub use writer::{Outputs, RecordOptions, Recorder};

/// Name of the MCAP metadata record that holds the
/// [`RunInfo`](swarm_common::snapshot::RunInfo).
pub const METADATA_NAME: &str = "swarm";

/// The recording's file name in a run directory.
pub const RECORDING_FILE: &str = "recording.mcap";

/// Version of the layout described in `recording/README.md`; bumped when a
/// reader of the old layout could no longer read a new file. Format 2 stores
/// the snapshot's O(N) per-agent rows as typed arrays (see `snapshot.rs`);
/// [`read`] still reads format 1 files.
pub const FORMAT_VERSION: &str = "2";

/// The previous layout, still read: the snapshot as plain serde → CBOR.
const FORMAT_VERSION_1: &str = "1";

/// Topic of the lossless per-tick snapshot.
pub const SNAPSHOT_TOPIC: &str = "/swarm/snapshot";

/// Message encoding of [`SNAPSHOT_TOPIC`]: the snapshot serialised with serde
/// into CBOR (self-describing, so no schema record), its large float rows as
/// CBOR typed arrays.
pub const SNAPSHOT_ENCODING: &str = "cbor";

/// Log time of a tick: tick · dt in nanoseconds.
pub fn log_time_ns(tick: u64, dt: f64) -> u64 {
    (tick as f64 * dt * 1e9).round() as u64
}
