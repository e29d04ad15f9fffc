//! Bad input and a hostile local setup against the real `swarm` binary:
//! each is refused before a process starts or a file is touched.

use std::os::unix::fs::PermissionsExt;
use std::process::Command;
use swarm_tests::{Scratch, assert_nothing_left, binary, unique_run_id};

fn run_swarm(runs: &std::path::Path, args: &[&str]) -> (bool, String) {
    let o = Command::new(binary("swarm"))
        .args(args)
        .env("SWARM_RUNS_DIR", runs)
        .output()
        .expect("start swarm");
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn a_registry_directory_others_can_write_is_refused() {
    let scratch = Scratch::new("hd-reg");
    let runs = scratch.join("runs");
    std::fs::create_dir(&runs).unwrap();
    std::fs::set_permissions(&runs, std::fs::Permissions::from_mode(0o777)).unwrap();
    let run_id = unique_run_id("hdreg");
    let out = scratch.join("out");
    let (ok, err) = run_swarm(
        &runs,
        &[
            "run",
            "--quiet",
            "--agents",
            "2",
            "--duration",
            "1",
            "--run-id",
            &run_id,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(!ok);
    assert!(err.contains("not safe to use as the run registry"), "{err}");
    assert!(!out.exists(), "nothing was written");
    let (ok, err) = run_swarm(&runs, &["ps"]);
    assert!(!ok && err.contains("0777"), "{err}");
    let (ok, err) = run_swarm(&runs, &["ctl", &run_id, "stop"]);
    assert!(!ok && err.contains("not safe"), "{err}");
    assert_nothing_left(&run_id);
}

#[test]
fn an_out_directory_holding_another_runs_results_is_refused_and_kept() {
    let scratch = Scratch::new("hd-out");
    let runs = scratch.join("runs");
    let out = scratch.join("out");
    std::fs::create_dir_all(out.join("checkpoints")).unwrap();
    std::fs::write(out.join("summary.json"), "{\"precious\": true}").unwrap();
    std::fs::write(out.join("checkpoints/notes.txt"), "mine").unwrap();
    let run_id = unique_run_id("hdout");
    for force in [false, true] {
        let mut args = vec![
            "run",
            "--quiet",
            "--agents",
            "2",
            "--duration",
            "1",
            "--run-id",
            &run_id,
            "--out",
            out.to_str().unwrap(),
        ];
        if force {
            args.push("--force");
        }
        let (ok, err) = run_swarm(&runs, &args);
        assert!(!ok, "force {force}");
        assert!(
            err.contains("--out") || err.contains("which no run writes"),
            "{err}"
        );
        assert_eq!(
            std::fs::read_to_string(out.join("summary.json")).unwrap(),
            "{\"precious\": true}"
        );
        assert_eq!(
            std::fs::read_to_string(out.join("checkpoints/notes.txt")).unwrap(),
            "mine"
        );
    }
    let (ok, err) = run_swarm(
        &runs,
        &[
            "sim",
            "--quiet",
            "--agents",
            "2",
            "--duration",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(!ok && err.contains("--force"), "{err}");
    assert_nothing_left(&run_id);
}

#[test]
fn nonsense_flags_are_refused_with_the_reason() {
    let scratch = Scratch::new("hd-flags");
    let runs = scratch.join("runs");
    let cases: [(&[&str], &str); 4] = [
        (&["sim", "--duration", "0.01"], "0 ticks"),
        (&["sim", "--duration", "1e9"], "at most"),
        (
            &["sim", "--duration", "2", "--kill", "1@1.99"],
            "never happen",
        ),
        (
            &["run", "--run-id=-x", "--duration", "1"],
            "read it as a flag",
        ),
    ];
    for (args, needle) in cases {
        let (ok, err) = run_swarm(&runs, args);
        assert!(!ok, "{args:?}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let fifo = scratch.join("scenario.toml");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo in our scratch directory.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let (ok, err) = run_swarm(&runs, &["sim", "--scenario", fifo.to_str().unwrap()]);
    assert!(!ok && err.contains("not a regular file"), "{err}");
}

/// Waits for `child` at most `timeout`; SIGKILLs it by pid (its children
/// die with it: PR_SET_PDEATHSIG) and panics if it is still running.
fn wait_bounded(child: &mut std::process::Child, timeout: std::time::Duration, what: &str) {
    let deadline = std::time::Instant::now() + timeout;
    while child.try_wait().expect("try_wait").is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what} still running after {timeout:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// Issue 12, item 6: a rogue process of the same user takes every free
/// publisher slot of agent 2's inbox before the swarm starts. The agents
/// that talk to 2 cannot reach it; before, the first of them to try ended
/// on that error and the run failed. Now each failed send is counted and
/// the agent goes on with its other peers.
#[test]
fn an_inbox_whose_publisher_slots_are_taken_costs_counted_sends_not_the_run() {
    use std::io::BufRead;
    let scratch = Scratch::new("hd-squat");
    let runs = scratch.join("runs");
    let out = scratch.join("out");
    let run_id = unique_run_id("hdsquat");
    let mut squatter = Command::new(env!("CARGO_BIN_EXE_inbox-squatter"))
        .args([&run_id, "2", "1,2,3,4"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("start the squatter");
    let mut line = String::new();
    std::io::BufReader::new(squatter.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    // Every slot: 4 agents plus the spare ones for restarts.
    assert_eq!(
        line.trim(),
        format!("taken {}", 4 + transport::services::SPARE)
    );

    let mut run = Command::new(binary("swarm"))
        .args(["run", "--quiet", "--no-record", "--agents", "4"])
        .args(["--duration", "3", "--run-id", &run_id, "--out"])
        .arg(&out)
        .env("SWARM_RUNS_DIR", &runs)
        .stderr(std::fs::File::create(scratch.join("run.err")).unwrap())
        .spawn()
        .expect("start swarm run");
    wait_bounded(&mut run, std::time::Duration::from_secs(120), "swarm run");
    let status = run.wait().unwrap();
    let err = std::fs::read_to_string(scratch.join("run.err")).unwrap();
    drop(squatter.stdin.take()); // it lets go and exits
    wait_bounded(
        &mut squatter,
        std::time::Duration::from_secs(10),
        "squatter",
    );
    assert!(status.success(), "{err}");

    let s = swarm_tests::summary(&out);
    assert_eq!(s.ticks, 60, "the whole run");
    assert_eq!(s.agent_failures, Vec::<String>::new(), "{s:?}");
    let m = &s.messages;
    eprintln!("messages: {m:?}");
    let failures = m.send_failures;
    let sent = m.peer_sent;
    assert!(
        failures > 0,
        "sends to agent 2 failed and were counted: {m:?}"
    );
    assert!(failures < sent, "the other peers were still sent to: {m:?}");
    assert!(m.peer_received > 0, "{m:?}");
    for (i, n) in s.peer_sent_by_agent.iter().enumerate() {
        assert!(*n > 0, "agent #{i} kept sending: {s:?}");
    }
    // Logged once per peer that became unreachable, not once per tick.
    let log = std::fs::read_to_string(out.join("logs/agent-1.log")).unwrap();
    assert_eq!(log.matches("send failed").count(), 1, "{log}");
    assert!(log.contains("peer=2"), "{log}");
    assert_nothing_left(&run_id);
}
