//! A run's `recording.mcap`: written tick by tick by [`Recorder`], read back
//! by [`read`] (for `swarm report`) and [`read_info`] (for
//! `swarm sim --from`); [`read_sensors`] reads the agents' inputs when the
//! run recorded them (`--record-sensors`).
//!
//! The file is plain MCAP with zstd-compressed chunks. Standard tools see the
//! Foxglove well-known schemas (protobuf) and JSON channels; the swarm tool
//! itself reads the `swarm` metadata record, the `/swarm/snapshot`
//! channel and, when asked, `/agent/ID/sensors`. The snapshot carries every
//! [`TickSnapshot`](swarm_common::snapshot::TickSnapshot) bit for bit,
//! except that its robot states (the truth, each agent's estimate and peer
//! estimates) are rounded to [`POSE_RESOLUTION`] ([`recorded_state`]; the
//! exact run is `swarm sim --from` away) and an agent's peer estimates are
//! kept only at its keyframes (every [`RecordOptions::keyframe_every`]
//! ticks). Every channel, schema and metadata key is listed in
//! `recording/README.md`.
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

pub use encode::{
    AGENT_TOPICS_PER_TICK, POSE_RESOLUTION, STATUS_ROWS_MAX_AGENTS, agent_topic_every, as_recorded,
    for_json, for_viewers, recorded_state, to_pose_resolution,
};
pub use error::RecordingError;
pub use reader::{Recording, SensorSample, read, read_info, read_sensors};
pub use writer::{Outputs, RecordOptions, Recorder};

/// Name of the MCAP metadata record that holds the
/// [`RunInfo`](swarm_common::snapshot::RunInfo).
pub const METADATA_NAME: &str = "swarm";

/// The recording's file name in a run directory.
pub const RECORDING_FILE: &str = "recording.mcap";

/// Version of the layout described in `recording/README.md`; bumped when a
/// reader of the old layout could no longer read a new file, or would take
/// its values for what they are not. Format 3
/// writes the snapshot's O(N) per-agent rows whole only at keyframes and
/// their changed entries in between (see `snapshot.rs`); format 4 writes
/// the predictability entries that took eq 180's decay by index only,
/// rounds the viewer channels' poses and writes a large swarm's per-agent
/// channels in turn (recording/README.md); format 5 rounds the
/// snapshot's robot states too, writes an agent's counters between its
/// keyframes as differences and drops `/truth` (the poses of `/tf`).
/// [`read`] still reads format 1 to 4 files.
pub const FORMAT_VERSION: &str = "5";

/// An older layout, still read: the snapshot's robot states exact, its
/// counters whole in every message.
const FORMAT_VERSION_4: &str = "4";

/// An older layout, still read: every decayed predictability entry written
/// with its value (a format-4 snapshot without decayed entries).
const FORMAT_VERSION_3: &str = "3";

/// An older layout, still read: every row whole in every snapshot, as
/// typed arrays.
const FORMAT_VERSION_2: &str = "2";

/// The first layout, still read: the snapshot as plain serde → CBOR.
const FORMAT_VERSION_1: &str = "1";

/// The shortest default of [`RecordOptions::keyframe_every`]: 5 s at
/// dt = 0.05 s.
pub const MIN_KEYFRAME_EVERY: u64 = 100;

/// The default of [`RecordOptions::keyframe_every`] for `n_agents` agents:
/// max(100, 2·n) ticks. A keyframe holds 7·n floats and every agent writes
/// one per interval, so keyframes cost about 28·n bytes a tick: they grow
/// with n, not n².
pub fn default_keyframe_every(n_agents: usize) -> u64 {
    MIN_KEYFRAME_EVERY.max(2 * n_agents as u64)
}

/// Topic of the per-tick snapshot (exact but for its rounded robot states).
pub const SNAPSHOT_TOPIC: &str = "/swarm/snapshot";

/// Message encoding of [`SNAPSHOT_TOPIC`]: the snapshot serialised with serde
/// into CBOR (self-describing, so no schema record), its large float rows as
/// CBOR typed arrays.
pub const SNAPSHOT_ENCODING: &str = "cbor";

/// Log time of a tick: tick · dt in nanoseconds.
pub fn log_time_ns(tick: u64, dt: f64) -> u64 {
    (tick as f64 * dt * 1e9).round() as u64
}
