//! Helpers for the end-to-end tests in `tests/`: find the workspace's
//! binaries and give each test its own scratch directory.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The packages and binaries a swarm is made of.
const BINARIES: [(&str, &str); 5] = [
    ("launcher", "swarm"),
    ("swarm-bridge", "swarm-bridge"),
    ("world-process", "world"),
    ("camera-localizer-process", "camera-localizer"),
    ("agent-process", "agent"),
];

/// A workspace binary (`swarm`, `world`, `camera-localizer` or `agent`),
/// found next to the test executable's target dir. Binaries of other
/// packages are not in `CARGO_BIN_EXE_*` and `cargo nextest run` does not
/// build them, so the first call in a test process runs one `cargo build` for
/// all four (a no-op when they are up to date; cargo serialises concurrent
/// builds).
pub fn binary(name: &str) -> PathBuf {
    static BUILT: std::sync::Once = std::sync::Once::new();
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> → target/<profile>
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile> dir");
    BUILT.call_once(|| {
        let target_dir = profile_dir.parent().expect("target dir");
        let profile = profile_dir
            .file_name()
            .and_then(|p| p.to_str())
            .unwrap_or("debug");
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "--quiet", "--target-dir"])
            .arg(target_dir);
        if profile != "debug" {
            cmd.args(["--profile", profile]);
        }
        for (package, bin) in BINARIES {
            cmd.args(["-p", package, "--bin", bin]);
        }
        let status = cmd.status().expect("run cargo build");
        assert!(status.success(), "cargo build of the swarm binaries failed");
    });
    let path = profile_dir.join(name);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// Runs `swarm` with `args`; the output, whatever the exit status.
pub fn swarm(args: &[&str]) -> Output {
    Command::new(binary("swarm"))
        .args(args)
        .output()
        .expect("start swarm")
}

/// A scratch directory unique to one test, removed when dropped (also when
/// the test fails and unwinds).
pub struct Scratch(PathBuf);

impl Scratch {
    pub fn new(test: &str) -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let dir =
            std::env::temp_dir().join(format!("swarm-test-{test}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("create scratch dir");
        Self(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    pub fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A run id unique to one test invocation.
pub fn unique_run_id(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    format!("t-{test}-{}-{nanos}", std::process::id())
}

/// Reads `DIR/summary.json`.
pub fn read_summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// Pids of live processes (other than this one) whose command line mentions
/// `needle`, e.g. a run id.
pub fn processes_mentioning(needle: &str) -> Vec<u32> {
    let me = std::process::id();
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&pid| pid != me)
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| String::from_utf8_lossy(&c).contains(needle))
                .unwrap_or(false)
        })
        .collect()
}

/// Asserts that run `run_id` left no shared-memory files and no processes.
pub fn assert_nothing_left(run_id: &str) {
    let run = transport::RunId::new(run_id).unwrap();
    assert_eq!(
        transport::run_file_count(&run),
        0,
        "shared-memory files of {run_id} left behind"
    );
    assert!(
        processes_mentioning(run_id).is_empty(),
        "processes of {run_id} left behind"
    );
}

/// Polls `probe` every 50 ms until it gives a value; panics naming `what`
/// after `timeout`.
pub fn wait_for<T>(
    what: &str,
    timeout: std::time::Duration,
    mut probe: impl FnMut() -> Option<T>,
) -> T {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        if let Some(v) = probe() {
            return v;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}
