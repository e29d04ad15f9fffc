//! Liveness and cleanup of a run: which of its nodes are alive or dead,
//! removing what dead nodes left behind, and deleting a finished run's files.
//!
//! A SIGKILLed process cannot clean up: its node shows as dead at once (its
//! monitor lock is gone), but its ports keep counting against the services'
//! limits until someone removes them. The launcher calls
//! [`cleanup_dead_nodes`] after each kill it carries out (on a thread of
//! its own, not before the restart), the world before it creates its
//! ports, and a restarted process whose single-writer slot a dead node
//! still holds calls it between its attempts. (iceoryx2's own clean-up
//! at every node creation is off: see [`crate::iceoryx_config`].)
//!
//! Never delete some of a live service's files (iceoryx2 issue #601): the
//! only deletion here, [`remove_run_files`], removes *all* of a run's files,
//! which is safe because the run's prefix and root belong to it alone, and
//! meant for after all its processes have exited.

use std::fs;
use std::io;
use std::path::Path;

use iceoryx2::node::{NodeCleanupFailure, NodeDetails, NodeView};
use iceoryx2::prelude::*;

use crate::error::HealthError;
use crate::run::{RunId, SHM_DIR, iceoryx_config};
use crate::services::Ipc;

/// What iceoryx2 says about a node.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NodeStatus {
    Alive,
    /// Its process died without cleaning up.
    Dead,
    /// This process may not inspect it.
    Inaccessible,
    /// Its files are inconsistent (partially created or removed).
    Undefined,
}

/// One node of a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeInfo {
    /// `world`, `camera-localizer`, `agent-{id}`; empty if unknown.
    pub name: String,
    pub pid: Option<i32>,
    pub status: NodeStatus,
}

/// What [`cleanup_dead_nodes`] found and did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CleanupReport {
    pub alive: Vec<NodeInfo>,
    /// Dead nodes found (cleaned or not).
    pub dead: Vec<NodeInfo>,
    /// Dead nodes whose resources were removed now (or had just been removed
    /// by another process).
    pub cleaned: usize,
    /// Dead nodes that could not be cleaned, and why.
    pub failed: Vec<(NodeInfo, String)>,
}

fn info(details: &Option<NodeDetails>, status: NodeStatus) -> NodeInfo {
    NodeInfo {
        name: details
            .as_ref()
            .map(|d| d.name().as_str().to_string())
            .unwrap_or_default(),
        pid: details.as_ref().map(|d| d.process_id().value()),
        status,
    }
}

fn node_info(state: &NodeState<Ipc>) -> NodeInfo {
    match state {
        NodeState::Alive(v) => info(v.details(), NodeStatus::Alive),
        NodeState::Dead(v) => info(v.details(), NodeStatus::Dead),
        NodeState::Inaccessible(_) => info(&None, NodeStatus::Inaccessible),
        NodeState::Undefined(_) => info(&None, NodeStatus::Undefined),
    }
}

/// Every node of `run`, alive or not.
pub fn list_nodes(run: &RunId) -> Result<Vec<NodeInfo>, HealthError> {
    let mut out = Vec::new();
    Node::<Ipc>::list(&iceoryx_config(run), |state| {
        out.push(node_info(&state));
        CallbackProgression::Continue
    })
    .map_err(|kind| HealthError {
        run: run.to_string(),
        kind,
    })?;
    Ok(out)
}

/// Lists `run`'s nodes, and removes the stale resources of the dead ones
/// (their ports, connections, node files), so their slots in the services'
/// limits are free for a restarted process.
pub fn cleanup_dead_nodes(run: &RunId) -> Result<CleanupReport, HealthError> {
    cleanup_dead_nodes_unless(run, &std::sync::atomic::AtomicBool::new(false))
}

/// [`cleanup_dead_nodes`], stopping before the next dead node once `cancel`
/// is set (cleaning one node can take seconds on a loaded machine, all of
/// them minutes).
pub fn cleanup_dead_nodes_unless(
    run: &RunId,
    cancel: &std::sync::atomic::AtomicBool,
) -> Result<CleanupReport, HealthError> {
    let mut report = CleanupReport::default();
    let mut dead = Vec::new();
    Node::<Ipc>::list(&iceoryx_config(run), |state| {
        let i = node_info(&state);
        match state {
            NodeState::Dead(view) => dead.push((i, view)),
            NodeState::Alive(_) => report.alive.push(i),
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|kind| HealthError {
        run: run.to_string(),
        kind,
    })?;
    for (i, view) in dead {
        if cancel.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
        report.dead.push(i.clone());
        match view.try_remove_stale_resources() {
            Ok(()) | Err(NodeCleanupFailure::ResourcesAlreadyCleanedUp) => report.cleaned += 1,
            Err(e) => report.failed.push((i, e.to_string())),
        }
    }
    Ok(report)
}

fn count_tree(path: &Path) -> usize {
    let Ok(meta) = fs::symlink_metadata(path) else {
        return 0;
    };
    let mut n = 1;
    if meta.is_dir()
        && let Ok(entries) = fs::read_dir(path)
    {
        n += entries
            .flatten()
            .map(|e| count_tree(&e.path()))
            .sum::<usize>();
    }
    n
}

fn shm_files(run: &RunId) -> io::Result<Vec<std::path::PathBuf>> {
    let prefix = run.shm_prefix();
    let mut out = Vec::new();
    for entry in fs::read_dir(SHM_DIR)? {
        let entry = entry?;
        if entry.file_name().to_string_lossy().starts_with(&prefix) {
            out.push(entry.path());
        }
    }
    Ok(out)
}

/// Number of filesystem entries `run` owns: its objects in `/dev/shm` plus
/// everything under its root path (files, sockets, directories, the root
/// itself). 0 once the run's files are gone.
pub fn run_file_count(run: &RunId) -> usize {
    shm_files(run).map(|f| f.len()).unwrap_or(0) + count_tree(&run.root_path())
}

/// Deletes every file `run` left in `/dev/shm` and its whole root path, and
/// returns how many entries were removed. Call it once all of the run's
/// processes have exited: removing a live service's files breaks it. Other
/// runs are untouched (their prefix and root differ; see
/// [`crate::run::RunId::file_tag`]).
pub fn remove_run_files(run: &RunId) -> io::Result<usize> {
    let mut removed = 0;
    for path in shm_files(run)? {
        match fs::remove_file(&path) {
            Ok(()) => removed += 1,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
    }
    let root = run.root_path();
    let entries = count_tree(&root);
    match fs::remove_dir_all(&root) {
        Ok(()) => removed += entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    Ok(removed)
}
/// Notices that a process this one depends on (the world) is gone: after
/// `silence` without hearing from it, looks its node up. Slow ticks alone
/// never count: only a node that is dead or missing does. While the node is
/// there but silent, the lookups back off (doubling up to
/// [`PeerWatch::MAX_INTERVAL`]): a lookup reads every node of the run, and
/// 200 agents each looking 202 nodes up every second, while an overloaded
/// world was slow to tick, made the world slower still (ticks of 40 s).
///
/// Before the first tick the world is silent by design, waiting for every
/// process of the swarm to be ready: the first lookup comes only after
/// [`PeerWatch::START_SILENCE`]. Looking it up after the ordinary silence
/// made 200 agents starting on 2 cores read the run's nodes about 600 times
/// (each time every node's files, TOML included), about half the start-up.
#[derive(Debug)]
pub struct PeerWatch {
    silence: std::time::Duration,
    interval: std::time::Duration,
    last_heard: std::time::Instant,
}

impl PeerWatch {
    /// The longest wait between two lookups of a silent peer.
    pub const MAX_INTERVAL: std::time::Duration = std::time::Duration::from_secs(16);

    /// How long a peer not heard from yet may be silent before it is
    /// looked up.
    pub const START_SILENCE: std::time::Duration = std::time::Duration::from_secs(10);

    pub fn new(silence: std::time::Duration) -> Self {
        Self {
            silence,
            interval: silence.max(Self::START_SILENCE),
            last_heard: std::time::Instant::now(),
        }
    }

    pub fn heard(&mut self) {
        self.last_heard = std::time::Instant::now();
        self.interval = self.silence;
    }

    /// Whether `node` of `run` is gone (checked only after the silence).
    pub fn is_gone(&mut self, run: &RunId, node: &str) -> Result<bool, HealthError> {
        if self.last_heard.elapsed() < self.interval {
            return Ok(false);
        }
        // The next lookup after twice as long a silence.
        self.last_heard = std::time::Instant::now();
        self.interval = (self.interval * 2).min(Self::MAX_INTERVAL.max(self.silence));
        Ok(!list_nodes(run)?
            .iter()
            .any(|n| n.name == node && n.status == NodeStatus::Alive))
    }
}
