//! Helpers for the end-to-end tests in `tests/`: find the workspace's
//! binaries and give each test its own scratch directory.

use launcher::ctl::{Reply, Status};
use launcher::quad::QuadSummary;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};
use swarm_common::results::{EventKind, EventRecord, Summary};
use swarm_common::scenario::Target;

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

/// Reads `DIR/summary.json` as a `T`, panicking with the path and the
/// error.
fn parse_summary<T: serde::de::DeserializeOwned>(dir: &Path) -> T {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} does not parse: {e}", path.display()))
}

/// `DIR/summary.json` of a `swarm sim` or `swarm run`, typed: a misspelt
/// field does not compile, where a misspelt JSON key reads null.
pub fn summary(dir: &Path) -> Summary {
    parse_summary(dir)
}

/// `DIR/summary.json` of a `swarm quad` flight, typed.
pub fn quad_summary(dir: &Path) -> QuadSummary {
    parse_summary(dir)
}

/// `DIR/summary.json` as untyped JSON: only for tests of the file itself
/// (which keys it holds, how they are written); figures go through
/// [`summary`].
pub fn read_summary_json(dir: &Path) -> Value {
    parse_summary(dir)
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

/// How long a swarm of debug builds may take to start on a shared machine.
pub const STARTUP: Duration = Duration::from_secs(40);
/// How long a live swarm may take to carry out one request.
pub const SHORT: Duration = Duration::from_secs(15);

/// Bytes as text, lossily.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A `swarm run` in the background, with a registry of its own. Dropping it
/// (also when a test fails) SIGKILLs the launcher by pid if it still runs;
/// its children die with it (they have PR_SET_PDEATHSIG).
pub struct Launcher {
    pub child: Child,
    pub run_id: String,
    pub runs: PathBuf,
    pub out: PathBuf,
    pub stderr: PathBuf,
}

impl Launcher {
    /// `swarm run --quiet --run-id ID --out DIR` plus `args`.
    pub fn start(scratch: &Scratch, run_id: &str, args: &[&str]) -> Self {
        Self::start_in(&[], scratch, run_id, args)
    }

    /// [`Self::start`] through a command `prefix` that execs what follows
    /// it (e.g. `ip netns exec NS`), so that the pid is still the launcher's.
    pub fn start_in(prefix: &[&str], scratch: &Scratch, run_id: &str, args: &[&str]) -> Self {
        // A short path: the control socket lives here (sun_path is 108 bytes).
        let runs = scratch.join("r");
        let out = scratch.join("out");
        let stderr = scratch.join("launcher.err");
        let swarm = binary("swarm");
        let mut cmd = match prefix.split_first() {
            Some((program, rest)) => {
                let mut c = Command::new(program);
                c.args(rest).arg(&swarm);
                c
            }
            None => Command::new(&swarm),
        };
        let child = cmd
            .args(["run", "--quiet", "--run-id", run_id, "--out"])
            .arg(&out)
            .args(args)
            .env("SWARM_RUNS_DIR", &runs)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .expect("start swarm run");
        Self {
            child,
            run_id: run_id.to_string(),
            runs,
            out,
            stderr,
        }
    }

    /// `swarm ctl` against this run's registry.
    pub fn ctl_raw(&self, run_id: &str, request: &[&str]) -> Output {
        Command::new(binary("swarm"))
            .arg("ctl")
            .arg(run_id)
            .args(request)
            .env("SWARM_RUNS_DIR", &self.runs)
            .output()
            .expect("start swarm ctl")
    }

    pub fn ctl(&self, request: &[&str]) -> Output {
        self.ctl_raw(&self.run_id, request)
    }

    /// A request that must succeed; its stdout.
    pub fn ctl_ok(&self, request: &[&str]) -> String {
        let o = self.ctl(request);
        assert!(
            o.status.success(),
            "swarm ctl {request:?} failed: {}{}",
            text(&o.stdout),
            text(&o.stderr)
        );
        text(&o.stdout)
    }

    /// `status --json`'s `status`, or None while the swarm cannot answer.
    pub fn try_status(&self) -> Option<Status> {
        let o = self.ctl(&["status", "--json"]);
        if !o.status.success() {
            return None;
        }
        let reply: Reply = serde_json::from_slice(&o.stdout)
            .unwrap_or_else(|e| panic!("status --json is not a ctl reply: {e}"));
        reply.status
    }

    pub fn status(&self) -> Status {
        self.try_status().expect("status answers")
    }

    /// Waits until the world ticks and every agent is alive, has a pid and
    /// has reported (mode honest); returns that status.
    pub fn wait_ticking(&self) -> Status {
        wait_for("the swarm to tick with every agent up", STARTUP, || {
            let s = self.try_status()?;
            s.tick?;
            let all_up = s
                .agents
                .iter()
                .all(|a| a.alive && a.pid.is_some() && a.mode.as_deref() == Some("honest"));
            all_up.then_some(s)
        })
    }

    /// The events the world has recorded so far (`status`'s, from the
    /// world's latest status).
    pub fn live_events(&self) -> Vec<EventRecord> {
        self.try_status().map(|s| s.events).unwrap_or_default()
    }

    /// Waits until the live events hold `count` events of `kind` for `id`.
    pub fn wait_event(&self, kind: EventKind, id: Target, count: usize, timeout: Duration) {
        wait_for(&format!("{count} × event {kind} {id}"), timeout, || {
            let n = self
                .live_events()
                .iter()
                .filter(|e| e.kind == kind && e.id == id)
                .count();
            (n >= count).then_some(())
        })
    }

    /// Waits for the launcher to exit; its status and stderr.
    pub fn wait_exit(&mut self, timeout: Duration) -> (ExitStatus, String) {
        let status = wait_for("the launcher to exit", timeout, || {
            self.child.try_wait().unwrap()
        });
        (
            status,
            std::fs::read_to_string(&self.stderr).unwrap_or_default(),
        )
    }

    /// `ctl stop`, then the launcher must exit 0; returns the summary.
    pub fn stop(&mut self) -> Summary {
        let answer = self.ctl_ok(&["stop"]);
        assert!(answer.contains("stopping at tick"), "{answer}");
        let (status, err) = self.wait_exit(SHORT);
        assert!(status.success(), "a stopped run is a success: {err}");
        summary(&self.out)
    }
}

impl Drop for Launcher {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            // SIGTERM first: the launcher then ends its children and removes
            // the run's shared-memory files; SIGKILL only if it cannot.
            // SAFETY: kill(2) on the pid of the launcher we started.
            unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(10);
            while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
