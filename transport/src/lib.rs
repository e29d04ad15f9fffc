//! The one crate of the swarm that owns iceoryx2 (0.10).
//!
//! The `world`, `camera-localizer` and every `agent` process talk through
//! zero-copy shared memory. This crate hides iceoryx2 behind three port
//! structs, one per role, whose methods speak the domain types of
//! `swarm-common`:
//!
//! - [`WorldPorts`]: sensors, frames, tick/stop out; done, commands and
//!   (for the recording) fixes in;
//! - [`AgentPorts`]: tick, sensors, fixes, inbox in; states, requests,
//!   command, done out;
//! - [`LocalizerPorts`]: tick and frames in; fixes and done out.
//!
//! What else lives here, and why in one crate: the service names
//! ([`names`], all prefixed with the run id), the per-run iceoryx2 config
//! ([`iceoryx_config`]), the service limits ([`services`], identical in every
//! process, so processes can start in any order), the `#[repr(C)]` wire
//! types ([`wire`]), dead-node cleanup and file removal ([`health`]), and
//! errors that name the node and service ([`error`]).
//!
//! # Protocol of a tick
//!
//! 1. world: `publish_sensors`, then `notify_tick_awaiting(k, localizer,
//!    agents)` (or `notify_tick(k)`), then `publish_frame`, which renders
//!    the frame while the agents step and notifies `frame-ready`;
//! 2. agents and localizer: `wait_tick` wakes them (one wake per tick), they
//!    read with `sensors`, `fixes`, `inbox` or `with_frame` (the localizer
//!    waits for frame k with `wait_frame`), send with `send_state`,
//!    `send_request`, `send_command` or `publish_fix`, then `notify_done`,
//!    which is counted in one shared word: only the answer that completes
//!    the tick notifies (with `notify_tick`, every one does);
//! 3. world: `wait_done` (woken once per tick), `receive_commands`, until
//!    everyone alive answered.
//!
//! Pub/sub wakes nobody; only the events (`tick`, `frame-ready`, `done`)
//! do. Everything a process reads in step 2 was published before the
//! notification that woke it (for the frame, `frame-ready`), so nothing is
//! missed and nothing depends on process scheduling.
//!
//! # Start-up
//!
//! A sample sent before its subscriber exists is lost (history is 0), so
//! every process creates its ports and then calls `notify_done` as "ready";
//! the world waits for all of them before the first tick. Processes may start
//! in any order: a "ready" sent before the world's listener existed is
//! repeated automatically inside `wait_tick` when the world says hello
//! ([`HELLO_EVENT`]), so agents and the localizer just enter their
//! `wait_tick` loop after their first `notify_done`.
//!
//! # Connections (iceoryx2 issue #1641)
//!
//! A publisher connects to subscribers that appeared after it only when its
//! connections are updated. Every send here calls `update_connections()`
//! first (cheap when nothing changed), so a restarted process's new
//! subscriber is connected on the next send, never "silently invisible".
//!
//! # Threads
//!
//! Ports use `ipc_threadsafe` and are `Send`: build them on one thread and
//! use them on another if you like. Each port struct takes the service
//! variant as a type parameter ([`PortService`], [`Ipc`] by default):
//! `create_with_service` over [`Local`] runs a whole run's ports as threads
//! of one process, in its memory alone (`tests/local.rs`). Every method takes `&self` except the
//! agent's sends, which may create and cache a publisher.

pub mod agent;
mod answers;
pub mod control;
pub mod error;
pub mod health;
pub mod intruder;
pub mod localizer;
pub mod logging;
pub mod messages;
pub mod names;
pub mod relay;
pub mod run;
pub mod services;
pub mod signals;
mod tick;
pub mod wire;
pub mod world;

pub use agent::AgentPorts;
pub use error::{
    CreateError, CreateErrorKind, HealthError, ReceiveError, ReceiveErrorKind, SendError,
    SendErrorKind,
};
pub use health::{
    CleanupReport, NodeInfo, NodeStatus, PeerWatch, cleanup_dead_nodes, list_nodes,
    remove_run_files, run_file_count,
};
pub use localizer::LocalizerPorts;
pub use logging::{init_logging, init_terminal_logging};
pub use messages::{
    CommandReport, Done, HELLO_EVENT, ModeControl, STOP_EVENT, SensorSample, TICK_EVENT, Telemetry,
    Wake,
};
pub use run::{RunId, RunIdError, iceoryx_config, init_iceoryx_logging};
pub use services::{Ipc, Local, PortService};
pub use signals::stop_on_signals;
pub use wire::WIRE_VERSION;
pub use world::WorldPorts;
