//! Running swarms, for `swarm ps`: each `swarm run` registers itself in
//! `/tmp/swarm-runs/RUN_ID.json` (its pid, mode, agents, output directory)
//! and removes the entry when it ends; an entry whose launcher pid is gone
//! (a launcher that was SIGKILLed) is stale and pruned when listed.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where running swarms register. Overridable (tests) with SWARM_RUNS_DIR.
pub fn dir() -> PathBuf {
    std::env::var_os("SWARM_RUNS_DIR")
        .map_or_else(|| PathBuf::from("/tmp/swarm-runs"), PathBuf::from)
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub run_id: String,
    /// The launcher's pid.
    pub pid: u32,
    pub mode: String,
    pub agents: usize,
    pub out: PathBuf,
    /// Seconds since the Unix epoch.
    pub started: u64,
}

/// A registration that removes itself when dropped.
pub struct Registration(PathBuf);

impl Drop for Registration {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

pub fn register(entry: &Entry) -> std::io::Result<Registration> {
    let dir = dir();
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(format!("{}.json", entry.run_id));
    swarm_common::results::write_json(&path, entry)?;
    Ok(Registration(path))
}

fn pid_alive(pid: u32) -> bool {
    // Only looks: a process of that pid exists (it is never signalled).
    Path::new(&format!("/proc/{pid}")).exists()
}

/// The swarms running now, oldest first; stale entries are removed.
pub fn running() -> Vec<Entry> {
    let mut entries: Vec<Entry> = std::fs::read_dir(dir())
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| {
            let entry: Entry = swarm_common::results::read_json(&e.path()).ok()?;
            if pid_alive(entry.pid) {
                Some(entry)
            } else {
                let _ = std::fs::remove_file(e.path());
                let _ = std::fs::remove_file(e.path().with_extension("sock"));
                None
            }
        })
        .collect();
    entries.sort_by(|a, b| (a.started, &a.run_id).cmp(&(b.started, &b.run_id)));
    entries
}
