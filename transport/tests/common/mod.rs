//! Shared by the integration tests: an isolated run per test that deletes
//! its files when dropped (also when the test fails), and deadlines.

#![allow(dead_code)]

use std::time::{Duration, Instant};

use swarm_common::AgentId;
use transport::{RunId, remove_run_files};

/// Longest any single wait in a test may take.
pub const DEADLINE: Duration = Duration::from_secs(10);

/// A unique run whose files are removed on drop. Declare it before the
/// ports so it drops after them.
pub struct TestRun {
    pub run: RunId,
}

impl TestRun {
    pub fn new(label: &str) -> Self {
        Self {
            run: RunId::unique(label),
        }
    }
}

impl Drop for TestRun {
    fn drop(&mut self) {
        let _ = remove_run_files(&self.run);
    }
}

/// Calls `f` until it returns `Some` or `DEADLINE` passes.
pub fn eventually<T>(what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < DEADLINE, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

pub const IDS: [AgentId; 3] = [1, 2, 3];
