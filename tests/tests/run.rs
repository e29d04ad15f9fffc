//! `swarm run`: the swarm as real processes over real shared memory. Each
//! test has its own run id (so parallel tests never hear each other), a
//! deadline on every wait, and checks that nothing of its run is left.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use swarm_common::results::{EventKind, EventRecord, Summary};
use swarm_common::scenario::Target;
use swarm_tests::{
    Scratch, assert_nothing_left, binary, processes_mentioning, read_summary_json, summary, swarm,
    unique_run_id,
};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `swarm sim` and a lockstep `swarm run` of the same scenario; their out
/// directories.
fn sim_and_run_dirs(test: &str, extra: &[&str]) -> [Scratch; 2] {
    let dirs = [
        Scratch::new(&format!("{test}-sim")),
        Scratch::new(&format!("{test}-run")),
    ];
    let run_id = unique_run_id(test);
    let mut sim_args = vec!["sim", "--quiet", "--out", dirs[0].path().to_str().unwrap()];
    sim_args.extend_from_slice(extra);
    let o = swarm(&sim_args);
    assert!(o.status.success(), "sim: {}", stderr(&o));
    let mut run_args = vec![
        "run",
        "--mode",
        "lockstep",
        "--quiet",
        "--run-id",
        &run_id,
        "--out",
        dirs[1].path().to_str().unwrap(),
    ];
    run_args.extend_from_slice(extra);
    let o = swarm(&run_args);
    assert!(o.status.success(), "run: {}", stderr(&o));
    assert_nothing_left(&run_id);
    dirs
}

fn sim_and_run(test: &str, extra: &[&str]) -> (Summary, Summary) {
    let dirs = sim_and_run_dirs(test, extra);
    (summary(dirs[0].path()), summary(dirs[1].path()))
}

#[test]
fn lockstep_run_reproduces_sim_on_the_default_scenario() {
    let (sim, run) = sim_and_run("default", &[]);
    assert_eq!(run.mode, "lockstep");
    assert_eq!(run.ticks, sim.ticks);
    assert_eq!(
        run.ground_truth_sha256, sim.ground_truth_sha256,
        "the transport is transparent"
    );
    assert_eq!(
        run.messages, sim.messages,
        "messages counted in the processes match the reference"
    );
    assert_eq!(run.trust_final, sim.trust_final);
    assert_eq!(run.collisions, sim.collisions);
}

#[test]
fn lockstep_run_reproduces_sim_with_20_agents() {
    let dirs = sim_and_run_dirs("grid20", &["--agents", "20", "--duration", "8"]);
    let (sim, run) = (summary(dirs[0].path()), summary(dirs[1].path()));
    assert_eq!(run.agent_ids.len(), 20);
    assert_eq!(
        run.ground_truth_sha256, sim.ground_truth_sha256,
        "the transport is transparent"
    );
    assert_eq!(run.messages, sim.messages);
    // The run's wall time splits into the start-up, the ticks and the end.
    let secs = |key: &str, value: Option<f64>| value.unwrap_or_else(|| panic!("{key}: {run:#?}"));
    let (startup, ticking) = (
        secs("startup_wall_time_s", run.startup_wall_time_s),
        secs("ticking_wall_time_s", run.ticking_wall_time_s),
    );
    assert!(
        startup > 0.0 && ticking > 0.0 && startup + ticking <= run.wall_time_s,
        "start-up {startup} s, ticking {ticking} s, all {} s",
        run.wall_time_s
    );
    // The key itself is left out of a sim's file (not written as null).
    assert!(
        read_summary_json(dirs[0].path())
            .get("startup_wall_time_s")
            .is_none(),
        "sim starts no process"
    );
}

#[test]
fn peers_send_no_more_than_their_chosen_links() {
    let (_, run) = sim_and_run("links", &["--duration", "4"]);
    let m = &run.messages;
    let ticks = run.ticks;
    let n = run.agent_ids.len() as u64;
    // Each state goes on a chosen out-link, each request to a node asked.
    assert!(m.states_sent <= u64::from(run.max_out_degree) * n * ticks);
    assert!(m.requests_sent <= u64::from(run.max_in_degree) * n * ticks);
    assert_eq!(
        run.link_violations, 0,
        "no agent sent more than it chose, in any tick"
    );
    assert!(m.peer_received > 0, "and they do talk");
}

#[test]
fn a_failing_child_is_named_and_everything_is_cleaned_up() {
    let dir = Scratch::new("failing-child");
    let bins = dir.join("bin");
    std::fs::create_dir_all(&bins).unwrap();
    for name in ["world", "camera-localizer"] {
        std::os::unix::fs::symlink(binary(name), bins.join(name)).unwrap();
    }
    std::fs::write(
        bins.join("agent"),
        "#!/bin/sh\necho 'agent refuses to start' >&2\nexit 3\n",
    )
    .unwrap();
    std::fs::set_permissions(
        bins.join("agent"),
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    let run_id = unique_run_id("failing");
    let o = swarm(&[
        "run",
        "--quiet",
        "--duration",
        "2",
        "--run-id",
        &run_id,
        "--bin-dir",
        bins.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("agent-") && e.contains("failed"),
        "names the failed child: {e}"
    );
    assert!(e.contains("agent refuses to start"), "shows its log: {e}");
    assert_nothing_left(&run_id);
}

#[test]
fn ctrl_c_stops_every_process_of_the_run_and_ps_lists_it_while_it_runs() {
    let dir = Scratch::new("ctrl-c");
    let run_id = unique_run_id("ctrlc");
    let mut child = Command::new(binary("swarm"))
        .args([
            "run",
            "--mode",
            "realtime",
            "--duration",
            "60",
            "--run-id",
            &run_id,
            "--out",
            dir.path().to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the swarm is up (the agents exist), then interrupt.
    let deadline = Instant::now() + Duration::from_secs(30);
    while processes_mentioning(&run_id).len() < 7 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    let listed = |run_id: &str| {
        let o = swarm(&["ps", "-q"]);
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .any(|l| l == run_id)
    };
    assert!(listed(&run_id), "`swarm ps -q` lists the running swarm");
    // SAFETY: SIGINT to the launcher we started, by its pid.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "swarm did not stop after SIGINT");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert!(!status.success(), "an interrupted run is not a success");
    assert!(err.contains("interrupted"), "{err}");
    assert_nothing_left(&run_id);
    assert!(!listed(&run_id), "a stopped swarm is no longer listed");
}

/// Fixture: an `agent` wrapper that runs the real agent, except that agent 3
/// is SIGKILLed 0.3 s after the world starts ticking (the world logs
/// "swarm ready, ticking" then). Used by `a_killed_agent_does_not_stall_lockstep`.
fn agent_killed_once_ticking(bins: &std::path::Path, out: &std::path::Path) {
    let real = binary("agent");
    let world_log = out.join("logs/world.log");
    let script = format!(
        "#!/bin/sh\ncase \"$*\" in\n  *'--id 3'*) (until grep -qs 'swarm ready, ticking' '{log}'; do sleep 0.02; done; sleep 0.3; kill -9 $$) &\nesac\nexec '{real}' \"$@\"\n",
        log = world_log.display(),
        real = real.display()
    );
    std::fs::write(bins.join("agent"), script).unwrap();
    std::fs::set_permissions(
        bins.join("agent"),
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
    for name in ["world", "camera-localizer"] {
        std::os::unix::fs::symlink(binary(name), bins.join(name)).unwrap();
    }
}

#[test]
fn a_killed_agent_does_not_stall_lockstep() {
    let dir = Scratch::new("killed-agent");
    let bins = dir.join("bin");
    let out = dir.join("out");
    std::fs::create_dir_all(&bins).unwrap();
    agent_killed_once_ticking(&bins, &out);
    let run_id = unique_run_id("killed");
    // 200 s of scenario time: the kill lands mid-run however fast the machine is.
    let o = swarm(&[
        "run",
        "--mode",
        "lockstep",
        "--quiet",
        "--duration",
        "200",
        "--run-id",
        &run_id,
        "--bin-dir",
        bins.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "the swarm survives a dead agent: {}",
        stderr(&o)
    );
    let s = summary(&out);
    assert_eq!(s.ticks, 4000, "the world ran to the end");
    let failures = &s.agent_failures;
    assert_eq!(failures.len(), 1, "{failures:?}");
    assert!(failures[0].starts_with("agent-3"), "{failures:?}");
    assert_nothing_left(&run_id);
}

#[test]
fn a_scheduled_kill_lands_on_its_tick_so_lockstep_stays_deterministic() {
    let dirs: Vec<Scratch> = (0..4)
        .map(|i| Scratch::new(&format!("kill-determinism-{i}")))
        .collect();
    let out = |i: usize| dirs[i].path().to_str().unwrap().to_string();
    let ids = [unique_run_id("kill-a"), unique_run_id("kill-b")];
    for (i, run_id) in ids.iter().enumerate() {
        let o = swarm(&[
            "run",
            "--quiet",
            "--kill",
            "4@10",
            "--run-id",
            run_id,
            "--out",
            &out(i),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_nothing_left(run_id);
    }
    let o = swarm(&["sim", "--quiet", "--kill", "4@10", "--out", &out(2)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = swarm(&["sim", "--quiet", "--out", &out(3)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s: Vec<Summary> = (0..4).map(|i| summary(dirs[i].path())).collect();
    assert_eq!(
        s[0].ground_truth_sha256, s[1].ground_truth_sha256,
        "same kill, same bits, twice"
    );
    assert_eq!(
        s[0].ground_truth_sha256, s[2].ground_truth_sha256,
        "and the same as the reference"
    );
    assert_ne!(
        s[0].ground_truth_sha256, s[3].ground_truth_sha256,
        "the kill changed the run"
    );
    assert_eq!(
        s[0].events,
        [EventRecord::new(200, EventKind::Kill, Target::Agent(4))]
    );
    assert_eq!(
        s[0].agent_failures,
        Vec::<String>::new(),
        "a scheduled kill is not a failure"
    );
}

#[test]
fn a_restarted_agent_recovers_its_checkpoint_and_rejoins_deterministically() {
    let dirs: Vec<Scratch> = (0..3)
        .map(|i| Scratch::new(&format!("restart-{i}")))
        .collect();
    let out = |i: usize| dirs[i].path().to_str().unwrap().to_string();
    let events = ["--kill", "4@10", "--restart", "4@15"];
    for (i, run_id) in [unique_run_id("restart-a"), unique_run_id("restart-b")]
        .iter()
        .enumerate()
    {
        let mut args = vec!["run", "--quiet", "--run-id", run_id, "--out"];
        let o_dir = out(i);
        args.push(&o_dir);
        args.extend_from_slice(&events);
        let o = swarm(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_nothing_left(run_id);
        let log = std::fs::read_to_string(dirs[i].join("logs/agent-4.restart-1.log")).unwrap();
        assert!(log.contains("restarting from checkpoint"), "{log}");
    }
    let sim_dir = out(2);
    let mut args = vec!["sim", "--quiet", "--out", &sim_dir];
    args.extend_from_slice(&events);
    assert!(swarm(&args).status.success());
    let s: Vec<Summary> = (0..3).map(|i| summary(dirs[i].path())).collect();
    assert_eq!(
        s[0].ground_truth_sha256, s[1].ground_truth_sha256,
        "same faults, same bits, twice"
    );
    assert_eq!(
        s[0].ground_truth_sha256, s[2].ground_truth_sha256,
        "and the same as the reference"
    );
    assert_eq!(s[0].messages, s[2].messages);
    let kinds: Vec<(u64, &str)> = s[0]
        .events
        .iter()
        .map(|e| (e.tick, e.kind.as_str()))
        .collect();
    assert_eq!(kinds[..2], [(200, "kill"), (300, "restart")]);
    // It rejoins on its first fix: within one camera round robin (5 robots).
    assert_eq!(kinds[2].1, "rejoin");
    let rejoin = s[0].rejoin_ticks[0];
    assert!(
        (1..=5).contains(&rejoin),
        "rejoined {rejoin} ticks after the restart"
    );
    assert_eq!(s[0].agent_failures, Vec::<String>::new());
}

/// The default scenario, 65 s long, with `cycles` kill/restart cycles of
/// agents 2–5 in turn (a kill every 0.6 s, its restart 0.3 s later).
fn soak_scenario(dir: &std::path::Path, cycles: usize) -> std::path::PathBuf {
    let base =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/thesis-fig56.toml");
    let mut text = std::fs::read_to_string(base)
        .unwrap()
        .replace("duration = 40.0", "duration = 65.0");
    for c in 0..cycles {
        let (id, at) = (2 + c % 4, 1.0 + c as f64 * 0.6);
        text += &format!("\n[[events]]\nkind = \"kill\"\nid = {id}\nat = {at:.2}\n");
        text += &format!(
            "\n[[events]]\nkind = \"restart\"\nid = {id}\nat = {:.2}\n",
            at + 0.3
        );
    }
    let path = dir.join(format!("soak-{cycles}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_hundred_kill_restart_cycles_leak_nothing_and_all_rejoin() {
    let dir = Scratch::new("soak");
    let mut files_at_end = Vec::new();
    for cycles in [0, 100] {
        let scenario = soak_scenario(dir.path(), cycles);
        let out = dir.join(&format!("out-{cycles}"));
        let run_id = unique_run_id(&format!("soak{cycles}"));
        let o = swarm(&[
            "run",
            "--quiet",
            "--scenario",
            scenario.to_str().unwrap(),
            "--run-id",
            &run_id,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert_nothing_left(&run_id);
        let s = summary(&out);
        let restarts = s
            .events
            .iter()
            .filter(|e| e.kind == EventKind::Restart)
            .count();
        assert_eq!(restarts, cycles);
        let rejoins = &s.rejoin_ticks;
        assert_eq!(rejoins.len(), cycles, "every restart rejoined");
        assert!(
            rejoins.iter().all(|&t| t <= 5),
            "each within a camera round robin: {rejoins:?}"
        );
        assert_eq!(s.agent_failures, Vec::<String>::new());
        files_at_end.push(s.shm_files[1].unwrap());
    }
    // Links formed during the run add files either way (measured: 276 at the
    // start, 300 at the end, with or without restarts); a leak of one file
    // per cycle would add 100.
    assert!(
        files_at_end[1] <= files_at_end[0] + 8,
        "shared-memory files after the run: {} with 100 restarts, {} without",
        files_at_end[1],
        files_at_end[0]
    );
}

#[test]
fn restarting_a_live_agent_replaces_its_process_at_that_tick() {
    let (sim, run) = sim_and_run("restart-live", &["--restart", "3@5", "--duration", "10"]);
    assert_eq!(run.ground_truth_sha256, sim.ground_truth_sha256);
    assert_eq!(
        run.events[0],
        EventRecord::new(100, EventKind::Restart, Target::Agent(3))
    );
    assert_eq!(run.events[1].kind, EventKind::Rejoin);
    assert_eq!(run.agent_failures, Vec::<String>::new());
}
