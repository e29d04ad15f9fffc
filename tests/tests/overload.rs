//! Issue 12, item 8: every wait between processes has a deadline and a
//! defined outcome, so a run under overload degrades and ends with its
//! summary instead of wedging. Driven from outside with signals to the pids
//! of the test's own run, each wait bounded, nothing of the run left.

use launcher::ctl::{Reply, Status};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use swarm_common::results::EventKind;
use swarm_common::scenario::Target;
use swarm_tests::{Scratch, assert_nothing_left, binary, summary, unique_run_id, wait_for};

/// A `swarm run` in the background; dropping it (also when the test fails)
/// resumes it if stopped and ends it by pid (its children die with it).
struct Launcher {
    child: Child,
}

impl Drop for Launcher {
    fn drop(&mut self) {
        let pid = self.child.id() as libc::pid_t;
        // SAFETY: signals to the launcher this test started, by pid.
        unsafe {
            libc::kill(pid, libc::SIGCONT);
            libc::kill(pid, libc::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The pid of robot `id`'s agent process in run `run_id`.
fn agent_pid(run_id: &str, id: u32) -> u32 {
    let tail = format!("--id\0{id}\0");
    swarm_tests::processes_mentioning(run_id)
        .into_iter()
        .find(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).ends_with(&tail))
        })
        .unwrap_or_else(|| panic!("agent {id} of {run_id} is running"))
}

/// `swarm ctl RUN status --json`'s status against the registry in `runs`,
/// or None while the swarm cannot answer.
fn status(runs: &Path, run_id: &str) -> Option<Status> {
    let o = Command::new(binary("swarm"))
        .args(["ctl", run_id, "status", "--json"])
        .env("SWARM_RUNS_DIR", runs)
        .output()
        .expect("start swarm ctl");
    let reply: Reply = serde_json::from_slice(&o.stdout).ok()?;
    reply.status
}

fn signal(pid: u32, sig: libc::c_int) {
    // SAFETY: a signal to a process of the test's own run, by pid.
    assert_eq!(
        unsafe { libc::kill(pid as libc::pid_t, sig) },
        0,
        "kill {pid}"
    );
}

fn scenario(dir: &Path) -> PathBuf {
    let mut t = String::from(
        "name = \"overload\"\nseed = 8\ndt = 0.05\nduration = 40.0\n\n\
         [arena]\nwidth = 3.0\nheight = 2.25\n\n[leader]\nid = 3\n",
    );
    for (id, start) in [
        (1, "[1.05, 0.78, 1.2]"),
        (2, "[0.6, 1.2, 0.0]"),
        (3, "[1.55, 1.0, 2.0]"),
    ] {
        t += &format!("\n[[robots]]\nid = {id}\ntype = \"medium\"\nstart = {start}\n");
    }
    t += "\n[supervision]\nhang_timeout = 1.0\n";
    let path = dir.join("scenario.toml");
    std::fs::write(&path, t).unwrap();
    path
}

/// The launcher is stopped (as an overloaded machine may starve it) while
/// agent 2 hangs: the world asks for the kill and, before, waited for it
/// without end ("agent-13 not killed after 142 s; still waiting for the
/// launcher", repeated). Now it gives up after its deadline, says so, counts
/// the agent as hung and failed and goes on ticking; once the launcher runs
/// again it carries the kill out, and the run ends with its summary.
#[test]
fn a_kill_the_launcher_does_not_carry_out_is_given_up_and_the_run_ends_with_its_summary() {
    let dir = Scratch::new("overload-kill");
    let out = dir.join("out");
    let run_id = unique_run_id("ovkill");
    let scenario = scenario(dir.path());
    let stderr = dir.join("launcher.err");
    let mut launcher = Launcher {
        child: Command::new(binary("swarm"))
            .args([
                "run",
                "--quiet",
                "--no-record",
                "--mode",
                "realtime",
                "--run-id",
            ])
            .arg(&run_id)
            .arg("--scenario")
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .env("SWARM_RUNS_DIR", dir.join("r"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .expect("start swarm run"),
    };
    wait_for("the swarm to tick", Duration::from_secs(60), || {
        (status(&dir.join("r"), &run_id)?.tick? >= 20).then_some(())
    });
    let agent = agent_pid(&run_id, 2);
    signal(launcher.child.id(), libc::SIGSTOP);
    signal(agent, libc::SIGSTOP);
    let world_log = out.join("logs/world.log");
    let given_up = Instant::now();
    wait_for(
        "the world to give up the kill",
        Duration::from_secs(60),
        || {
            let log = std::fs::read_to_string(&world_log).ok()?;
            log.contains("no longer waited for").then_some(log)
        },
    );
    eprintln!("given up after {:?}", given_up.elapsed());
    signal(launcher.child.id(), libc::SIGCONT);
    let status = wait_for("the run to end", Duration::from_secs(120), || {
        launcher.child.try_wait().unwrap()
    });
    let err = std::fs::read_to_string(&stderr).unwrap_or_default();
    assert!(status.success(), "{err}");
    assert!(
        !Path::new(&format!("/proc/{agent}")).exists(),
        "killed at last"
    );

    let s = summary(&out);
    assert_eq!(s.ticks, 800, "the whole run: {s:?}");
    let events: Vec<_> = s
        .events
        .iter()
        .filter(|e| e.id == Target::Agent(2))
        .collect();
    assert_eq!(events.len(), 2, "{events:?}");
    assert_eq!(
        (events[0].kind, events[1].kind),
        (EventKind::Hung, EventKind::Failed)
    );
    let detail = events[1].detail.as_deref().unwrap();
    assert!(
        detail.contains("did not carry out the kill of hung agent 2"),
        "{detail}"
    );
    let failures = &s.agent_failures;
    assert!(
        failures.len() == 1 && failures[0].starts_with("agent-2 (hung"),
        "{failures:?}"
    );
    drop(launcher);
    assert_nothing_left(&run_id);
}
