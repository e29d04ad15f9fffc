//! Faults a running swarm must survive, driven from outside as an operator
//! would: `swarm ctl`, signals to the pids `swarm ctl status` reports, and
//! scheduled events. Each test has its own run id, its own registry
//! (`SWARM_RUNS_DIR`, so `swarm ctl` and `swarm ps` see only its swarm), a
//! deadline on every wait, and checks that nothing of its run is left.

use launcher::ctl::{AgentStatus, ProcessStatus, Status};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use swarm_common::AgentId;
use swarm_common::results::{EventKind, EventRecord, ProcessRecord, Summary};
use swarm_common::scenario::{ProcessKind, Target};
use swarm_tests::{
    Launcher, SHORT, Scratch, assert_nothing_left, binary, summary, swarm, text, unique_run_id,
    wait_for,
};

const LOCALIZER: Target = Target::Process(ProcessKind::Localizer);

fn pid_exists(pid: u32) -> bool {
    Path::new(&format!("/proc/{pid}")).exists()
}

/// SIGSTOPs a process and, whatever happens to the test, SIGKILLs it when
/// dropped if it still runs (a stopped process ignores the launcher's
/// SIGTERM and must never be left behind).
struct Stopped {
    pid: u32,
    run_id: String,
}

impl Stopped {
    fn new(pid: u32, run_id: &str) -> Self {
        // SAFETY: SIGSTOP to a child of our launcher, by the pid it reports.
        unsafe { libc::kill(pid as libc::pid_t, libc::SIGSTOP) };
        Self {
            pid,
            run_id: run_id.into(),
        }
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        // Only if the pid is still one of this run's processes (not reused).
        let ours = std::fs::read(format!("/proc/{}/cmdline", self.pid))
            .is_ok_and(|c| text(&c).contains(&self.run_id));
        if ours {
            // SAFETY: SIGKILL to the process we stopped, by pid.
            unsafe { libc::kill(self.pid as libc::pid_t, libc::SIGKILL) };
        }
    }
}

fn sigkill(pid: u32) {
    // SAFETY: SIGKILL to a process of the test's own swarm, by pid.
    let r = unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    assert_eq!(r, 0, "kill {pid}");
}

fn agent(status: &Status, id: AgentId) -> AgentStatus {
    status
        .agents
        .iter()
        .find(|a| a.id == id)
        .unwrap_or_else(|| panic!("agent {id} in {status:?}"))
        .clone()
}

fn process(status: &Status, name: &str) -> ProcessStatus {
    status
        .processes
        .iter()
        .find(|p| p.name == name)
        .unwrap_or_else(|| panic!("process {name} in {status:?}"))
        .clone()
}

fn wait_gone(pid: u32) {
    wait_for(&format!("pid {pid} to be gone"), SHORT, || {
        (!pid_exists(pid)).then_some(())
    });
}

/// Events as (kind, id, detail), the ticks left out.
fn event_list(events: &[EventRecord]) -> Vec<(String, Target, Option<String>)> {
    events
        .iter()
        .map(|e| (e.kind.to_string(), e.id, e.detail.clone()))
        .collect()
}

fn ev(kind: &str, id: Target, detail: Option<&str>) -> (String, Target, Option<String>) {
    (kind.to_string(), id, detail.map(str::to_string))
}

/// A supervision record of the summary.
fn record(id: Target, failures: u32, restarts: u32, failed: bool) -> ProcessRecord {
    ProcessRecord {
        id,
        failures,
        restarts,
        failed,
    }
}

/// Fixture: four honest robots (ids 1–4, robot 3 the leader) 60 s long,
/// with `supervision` as the scenario's `[supervision]` section. Four
/// agents keep a realtime swarm light on a small machine.
fn scenario_file(dir: &Scratch, supervision: &str) -> PathBuf {
    let mut t = String::from(
        "name = \"resilience\"\nseed = 8\ndt = 0.05\nduration = 60.0\n\n\
         [arena]\nwidth = 3.0\nheight = 2.25\n\n[leader]\nid = 3\n",
    );
    let robots = [
        (1, "medium", "[1.05, 0.78, 1.2]"),
        (2, "small", "[0.6, 1.2, 0.0]"),
        (3, "large", "[1.55, 1.0, 2.0]"),
        (4, "medium", "[1.95, 1.45, 3.0]"),
    ];
    for (id, kind, start) in robots {
        t += &format!("\n[[robots]]\nid = {id}\ntype = \"{kind}\"\nstart = {start}\n");
    }
    t += &format!("\n[supervision]\n{supervision}\n");
    let path = dir.join("scenario.toml");
    std::fs::write(&path, t).unwrap();
    path
}

/// `swarm ctl RUN links`: an override cuts robot 2's outgoing links on a
/// live swarm, `links reset` restores them; both are events, the losses are
/// counted, and bad overrides are refused with what is wrong.
#[test]
fn ctl_links_change_the_radio_of_a_live_swarm() {
    let dir = Scratch::new("ctl-links");
    let run_id = unique_run_id("ctl-links");
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &["--mode", "realtime", "--agents", "4", "--duration", "60"],
    );
    l.wait_ticking();
    for (request, says) in [
        (&["links", "9->*", "loss=1"][..], "robot 9"),
        (&["links", "loss=2"], "probability"),
        (&["links", "speed=3"], "expected loss"),
        (&["links"], "no link parameter"),
    ] {
        let o = l.ctl(request);
        assert!(!o.status.success(), "{request:?} is refused");
        assert!(
            text(&o.stderr).contains(says),
            "{request:?}: {}",
            text(&o.stderr)
        );
    }
    let answer = l.ctl_ok(&["links", "2->*", "loss=1"]);
    assert!(
        answer.contains("links 2->* loss=1: done at tick"),
        "{answer}"
    );
    l.wait_event(EventKind::Links, Target::Agent(2), 1, SHORT);
    std::thread::sleep(Duration::from_secs(2));
    l.ctl_ok(&["links", "reset"]);
    l.wait_event(EventKind::LinksReset, Target::Agent(1), 1, SHORT);
    std::thread::sleep(Duration::from_secs(1));
    // Each within the delay bound alone, past it on top of each other.
    l.ctl_ok(&["links", "delay=99"]);
    let o = l.ctl(&["links", "2->*", "jitter=5"]);
    assert!(!o.status.success(), "stacked past the bound");
    assert!(text(&o.stderr).contains("together"), "{}", text(&o.stderr));
    let s = l.stop();
    assert_nothing_left(&run_id);

    assert_eq!(
        event_list(&s.events),
        [
            ev("links", Target::Agent(2), Some("2->* loss=1")),
            ev("links-reset", Target::Agent(1), None),
            ev("links", Target::Agent(1), Some("delay=99")),
        ],
        "{:?}",
        s.events
    );
    let tick_of = |kind: EventKind| {
        s.events
            .iter()
            .find(|e| e.kind == kind)
            .map(|e| e.tick)
            .unwrap()
    };
    let window = tick_of(EventKind::LinksReset) - tick_of(EventKind::Links);
    let lost = s.messages.lost;
    eprintln!("lost {lost} over a window of {window} ticks");
    // Robot 2 sends at most a state and a request to each of its 3 peers a
    // tick; every one of them sent inside the window (± the tick the agents
    // learn of each change) is lost, and none other.
    assert!(window >= 30, "two seconds at 20 Hz: {window}");
    assert!(lost <= (window + 2) * 6, "lost {lost} > 6 per tick");
    assert!(
        lost >= window / 2,
        "robot 2 talks to someone most ticks: lost {lost}"
    );
}

/// Every `swarm ctl` request on a live realtime swarm, and its errors.
#[test]
fn ctl_controls_a_live_swarm_and_the_summary_lists_what_it_did() {
    let dir = Scratch::new("ctl");
    let run_id = unique_run_id("ctl");
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &["--mode", "realtime", "--agents", "4", "--duration", "60"],
    );
    let s = l.wait_ticking();
    assert_eq!(s.run_id, run_id);
    assert_eq!(s.mode, "realtime");
    assert_eq!(s.ticks, 1200);
    assert_eq!(s.agents.len(), 4);
    for name in ["world", "camera-localizer"] {
        let p = process(&s, name);
        assert!(p.alive, "{p:?}");
        assert!(pid_exists(p.pid.unwrap()), "{p:?}");
    }

    // Its own registry: `swarm ps` sees this swarm and no other.
    let ps = Command::new(binary("swarm"))
        .args(["ps", "-q"])
        .env("SWARM_RUNS_DIR", &l.runs)
        .output()
        .unwrap();
    assert_eq!(text(&ps.stdout), format!("{run_id}\n"));

    // Errors name what is wrong and change nothing.
    let o = l.ctl_raw("nonexistent", &["status"]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(e.contains("no swarm `nonexistent` is running"), "{e}");
    assert!(e.contains(&run_id), "and lists the running one: {e}");
    let o = l.ctl(&["kill", "99"]);
    assert!(!o.status.success());
    assert!(text(&o.stderr).contains("robot 99"), "{}", text(&o.stderr));
    let o = l.ctl(&["dance"]);
    assert!(!o.status.success(), "a bad request fails");
    assert!(
        text(&o.stderr).contains("`dance`: expected kill|restart"),
        "{}",
        text(&o.stderr)
    );

    // Modes: the agent's own report shows the change (the world's status ~5 Hz).
    l.ctl_ok(&["misbehave", "2", "liar"]);
    wait_for("agent 2 to report liar", SHORT, || {
        (agent(&l.status(), 2).mode.as_deref() == Some("liar")).then_some(())
    });
    l.ctl_ok(&["honest", "2"]);
    wait_for("agent 2 to report honest", SHORT, || {
        (agent(&l.status(), 2).mode.as_deref() == Some("honest")).then_some(())
    });

    // Kill and restart an agent: the answer comes once it is done.
    let old = agent(&l.status(), 3).pid.unwrap();
    l.ctl_ok(&["kill", "3"]);
    let a = agent(&l.status(), 3);
    assert_eq!((a.alive, a.pid), (false, None), "{a:?}");
    wait_gone(old);
    l.ctl_ok(&["restart", "3"]);
    let a = agent(&l.status(), 3);
    assert!(a.alive, "{a:?}");
    assert_eq!(a.restarts, 1, "{a:?}");
    let new = a.pid.unwrap();
    assert_ne!(new, old);
    assert!(pid_exists(new));
    // It rejoins on its first fix; wait, so that the order of events is fixed.
    l.wait_event(EventKind::Rejoin, Target::Agent(3), 1, SHORT);

    // The same for the localizer.
    let old = process(&l.status(), "camera-localizer").pid.unwrap();
    l.ctl_ok(&["kill", "localizer"]);
    let p = process(&l.status(), "camera-localizer");
    assert!(!p.alive, "{p:?}");
    wait_gone(old);
    l.ctl_ok(&["restart", "localizer"]);
    let p = process(&l.status(), "camera-localizer");
    assert_eq!((p.alive, p.restarts), (true, 1), "{p:?}");
    assert_ne!(p.pid.unwrap(), old);

    let s = l.stop();
    let ticks = s.ticks;
    assert!(ticks > 0 && ticks < 1200, "stopped early, at tick {ticks}");
    assert_eq!(
        event_list(&s.events),
        [
            ev("misbehave", Target::Agent(2), Some("liar")),
            ev("honest", Target::Agent(2), None),
            ev("kill", Target::Agent(3), None),
            ev("restart", Target::Agent(3), None),
            ev("rejoin", Target::Agent(3), None),
            ev("kill", LOCALIZER, None),
            ev("restart", LOCALIZER, None),
        ],
        "{:?}",
        s.events
    );
    let ticks_of: Vec<u64> = s.events.iter().map(|e| e.tick).collect();
    assert!(ticks_of.is_sorted(), "{ticks_of:?}");
    let rejoin = &s.rejoin_ticks;
    eprintln!("rejoin ticks: {rejoin:?}");
    // Its first fix comes within a camera round robin (4 robots) or two.
    assert!(rejoin.len() == 1 && rejoin[0] <= 8, "{rejoin:?}");
    assert_eq!(
        s.agent_failures,
        Vec::<String>::new(),
        "asked kills are not failures"
    );

    let o = l.ctl(&["status"]);
    assert!(!o.status.success(), "a finished swarm does not answer");
    let e = text(&o.stderr);
    assert!(
        e.contains(&format!("no swarm `{run_id}` is running")),
        "{e}"
    );
    assert_nothing_left(&run_id);
}

/// Fixture: `scenario_file` with agents restarted on failure at most twice
/// in 60 s (so the third failure is past the limit), 0.2 s backoff.
#[test]
fn past_its_restart_intensity_an_agent_is_left_down_and_the_swarm_goes_on() {
    let dir = Scratch::new("limit");
    let scenario = scenario_file(
        &dir,
        "agents = \"on-failure\"\nmax_restarts = 2\nwindow = 60.0\nbackoff = 0.2",
    );
    let run_id = unique_run_id("limit");
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &[
            "--mode",
            "realtime",
            "--scenario",
            scenario.to_str().unwrap(),
        ],
    );
    l.wait_ticking();
    let mut pid = agent(&l.status(), 2).pid.unwrap();
    for restart in 1..=2u32 {
        sigkill(pid);
        // Back in the swarm: the world has joined it (its restart event).
        l.wait_event(
            EventKind::Restart,
            Target::Agent(2),
            restart as usize,
            SHORT,
        );
        let a = agent(&l.status(), 2);
        assert!(a.alive, "{a:?}");
        assert_eq!(a.restarts, restart, "{a:?}");
        let new = a.pid.unwrap();
        assert_ne!(new, pid);
        pid = new;
    }
    sigkill(pid);
    let a = wait_for("agent 2 to be marked failed", SHORT, || {
        let a = agent(&l.status(), 2);
        a.failed.then_some(a)
    });
    assert!(!a.alive, "{a:?}");
    // It stays down: well past the 0.8 s a third backoff would have been.
    let tick_then = l.status().tick.unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let s = l.status();
    let a = agent(&s, 2);
    assert_eq!((a.alive, a.restarts), (false, 2), "{a:?}");
    let tick_now = s.tick.unwrap();
    assert!(
        tick_now >= tick_then + 10,
        "the others go on ticking: {tick_then} → {tick_now} in 2 s"
    );
    for id in [1, 3, 4] {
        assert!(agent(&s, id).alive, "agent {id}");
    }

    let s = l.stop();
    let records = &s.supervision;
    let rec = records
        .iter()
        .find(|r| r.id == Target::Agent(2))
        .unwrap_or_else(|| panic!("agent 2 in {records:?}"));
    assert_eq!(rec, &record(Target::Agent(2), 3, 2, true));
    assert_eq!(records.len(), 1, "only agent 2 failed: {records:?}");
    let failures = &s.agent_failures;
    assert_eq!(failures.len(), 3, "{failures:?}");
    assert!(
        failures
            .iter()
            .all(|f| f.starts_with("agent-2 (signal: 9 (SIGKILL))")),
        "{failures:?}"
    );
    assert_nothing_left(&run_id);
}

/// Fixture: a `--bin-dir` whose `agent` runs the real agent when first
/// started but exits 1 at once when started again (`--restart-tick`): a
/// crash loop on restart, as a corrupt install or a poisoned checkpoint
/// would give.
fn agent_crashing_on_restart(bins: &Path) {
    std::fs::create_dir_all(bins).unwrap();
    for name in ["world", "camera-localizer"] {
        std::os::unix::fs::symlink(binary(name), bins.join(name)).unwrap();
    }
    let script = format!(
        "#!/bin/sh\ncase \"$*\" in\n  *--restart-tick*) echo 'crash on restart' >&2; exit 1;;\nesac\nexec '{}' \"$@\"\n",
        binary("agent").display()
    );
    std::fs::write(bins.join("agent"), script).unwrap();
    std::fs::set_permissions(
        bins.join("agent"),
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )
    .unwrap();
}

/// A restart that never comes up is a failure like any other: with the
/// default intensity (3 restarts in 10 s, 0.1 s backoff) agent 2 is given
/// up in well under a second of retries, and the swarm goes on.
#[test]
fn an_agent_crashing_on_every_restart_is_given_up_and_the_swarm_goes_on() {
    let dir = Scratch::new("loop");
    let bins = dir.join("bin");
    agent_crashing_on_restart(&bins);
    let scenario = scenario_file(&dir, "agents = \"on-failure\"");
    let run_id = unique_run_id("loop");
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &[
            "--mode",
            "realtime",
            "--scenario",
            scenario.to_str().unwrap(),
            "--bin-dir",
            bins.to_str().unwrap(),
        ],
    );
    let s = l.wait_ticking();
    let others: Vec<Option<u32>> = [1, 3, 4].map(|id| agent(&s, id).pid).into();
    sigkill(agent(&s, 2).pid.unwrap());
    let tick_at_kill = l.status().tick.unwrap();
    // 2 s of realtime ticks, given 10 s: the world is not held up by the
    // restarts.
    wait_for(
        "the world to keep ticking while agent 2 crash-loops",
        Duration::from_secs(10),
        || (l.status().tick? >= tick_at_kill + 40).then_some(()),
    );
    let a = wait_for("agent 2 to be given up", SHORT, || {
        let a = agent(&l.status(), 2);
        a.failed.then_some(a)
    });
    assert_eq!((a.alive, a.restarts), (false, 3), "{a:?}");
    let s = l.status();
    let now: Vec<Option<u32>> = [1, 3, 4].map(|id| agent(&s, id).pid).into();
    assert_eq!(now, others, "the healthy agents were never touched");

    let s = l.stop();
    assert_eq!(s.supervision, [record(Target::Agent(2), 4, 3, true)]);
    let failures = &s.agent_failures;
    assert_eq!(failures.len(), 4, "{failures:?}");
    assert!(
        failures.iter().all(|f| f.starts_with("agent-2 ")),
        "{failures:?}"
    );
    assert_nothing_left(&run_id);
}

/// The default policy for agents is `never`: a crashed agent stays down.
#[test]
fn by_default_a_crashed_agent_stays_down_and_the_run_finishes() {
    let dir = Scratch::new("never");
    let run_id = unique_run_id("never");
    // 5 s of realtime: long enough to kill an agent mid-run.
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &["--mode", "realtime", "--agents", "4", "--duration", "5"],
    );
    l.wait_ticking();
    let pid = agent(&l.status(), 2).pid.unwrap();
    sigkill(pid);
    l.wait_event(EventKind::Lost, Target::Agent(2), 1, SHORT);
    let a = agent(&l.status(), 2);
    assert_eq!((a.alive, a.restarts), (false, 0), "{a:?}");
    let (status, err) = l.wait_exit(Duration::from_secs(30));
    assert!(status.success(), "the swarm survives a dead agent: {err}");
    let s = summary(&l.out);
    assert_eq!(s.ticks, 100, "ran to the end");
    assert_eq!(event_list(&s.events), [ev("lost", Target::Agent(2), None)]);
    assert_eq!(s.supervision, [record(Target::Agent(2), 1, 0, false)]);
    // Its process ended, as the launcher says: the world does not list the
    // nodes every half second to see it back (it did, 8 times here; at
    // 200 agents each listing held a realtime tick up 25 ms). One may come
    // before the launcher's word does.
    let listings = s.lost_only_node_listings;
    assert!(listings.is_some_and(|n| n <= 1), "{listings:?}");
    let failures = &s.agent_failures;
    assert_eq!(failures.len(), 1, "{failures:?}");
    assert!(
        failures[0].starts_with("agent-2 (signal: 9 (SIGKILL))"),
        "{failures:?}"
    );
    assert_nothing_left(&run_id);
}

/// Fixture: agent 2 SIGSTOPped (alive, silent) in a realtime swarm whose
/// scenario restarts failed agents and calls 1 s of silence a hang.
#[test]
fn a_hung_agent_is_killed_and_restarted() {
    let dir = Scratch::new("hung");
    let scenario = scenario_file(&dir, "agents = \"on-failure\"\nhang_timeout = 1.0");
    let run_id = unique_run_id("hung");
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &[
            "--mode",
            "realtime",
            "--scenario",
            scenario.to_str().unwrap(),
        ],
    );
    l.wait_ticking();
    let pid = agent(&l.status(), 2).pid.unwrap();
    let stopped_at = Instant::now();
    let _stopped = Stopped::new(pid, &run_id);
    l.wait_event(EventKind::Hung, Target::Agent(2), 1, SHORT);
    let noticed = stopped_at.elapsed();
    eprintln!("hung noticed after {noticed:?}");
    wait_gone(pid);
    l.wait_event(EventKind::Restart, Target::Agent(2), 1, SHORT);
    let a = agent(&l.status(), 2);
    assert_eq!((a.alive, a.restarts), (true, 1), "{a:?}");
    let new = a.pid.unwrap();
    assert_ne!(new, pid);
    assert!(pid_exists(new));
    // 1 s of silence, judged every 0.5 s, and the world's status every 0.2 s.
    assert!(
        noticed >= Duration::from_millis(900) && noticed < Duration::from_secs(5),
        "hung noticed after {noticed:?}"
    );

    let s = l.stop();
    let kinds: Vec<_> = event_list(&s.events)
        .into_iter()
        .filter(|(_, id, _)| *id == Target::Agent(2))
        .map(|(k, _, _)| k)
        .collect();
    assert_eq!(kinds[..2], ["hung", "restart"], "{:?}", s.events);
    assert_eq!(s.supervision, [record(Target::Agent(2), 1, 1, false)]);
    let failures = &s.agent_failures;
    assert_eq!(failures.len(), 1, "{failures:?}");
    assert!(
        failures[0].starts_with("agent-2 (hung: killed for silence)"),
        "{failures:?}"
    );
    assert_nothing_left(&run_id);
}

/// Scheduled localizer faults keep lockstep deterministic and cost fixes.
#[test]
fn a_scheduled_localizer_outage_is_deterministic_and_costs_fixes() {
    let dirs: Vec<Scratch> = ["run", "sim", "base"]
        .iter()
        .map(|d| Scratch::new(&format!("loc-{d}")))
        .collect();
    let out = |i: usize| dirs[i].path().to_str().unwrap().to_string();
    let events = [
        "--duration",
        "8",
        "--kill",
        "localizer@2",
        "--restart",
        "localizer@4",
    ];
    let run_id = unique_run_id("loc");
    let o0 = out(0);
    let mut args = vec!["run", "--quiet", "--run-id", &run_id, "--out", &o0];
    args.extend_from_slice(&events);
    let o = swarm(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_nothing_left(&run_id);
    let o1 = out(1);
    let mut args = vec!["sim", "--quiet", "--out", &o1];
    args.extend_from_slice(&events);
    let o = swarm(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    // The baseline without the outage (sim equals lockstep: run.rs).
    let o = swarm(&["sim", "--quiet", "--duration", "8", "--out", &out(2)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let [run, sim, base] = [0, 1, 2].map(|i| summary(dirs[i].path()));

    assert_eq!(run.ground_truth_sha256, sim.ground_truth_sha256);
    assert_eq!(run.events, sim.events);
    assert_eq!(
        run.events,
        [
            EventRecord::new(40, EventKind::Kill, LOCALIZER),
            EventRecord::new(80, EventKind::Restart, LOCALIZER),
        ]
    );
    assert_eq!(run.messages, sim.messages);
    assert_eq!(run.ticks, 160, "the robots kept going");
    assert_eq!(run.agent_failures, Vec::<String>::new());
    assert_ne!(run.ground_truth_sha256, base.ground_truth_sha256);
    // One fix per frame (the camera's round robin), and frames 40–79 have
    // no localizer: 40 fewer fixes reach the agents. Which of them the
    // gate rejects depends on the trajectory, which the outage changes.
    let delivered = |s: &Summary| s.messages.fixes_fused + s.messages.fixes_rejected;
    let (with, without) = (run.messages.fixes_fused, base.messages.fixes_fused);
    eprintln!("fixes fused: {with} with the outage, {without} without");
    assert_eq!(
        delivered(&base) - delivered(&run),
        40,
        "fixes delivered: {} with the outage, {} without",
        delivered(&run),
        delivered(&base)
    );
    assert!(
        without - with >= 36,
        "fixes fused: {with} with the outage, {without} without"
    );
}

/// Sum of the fixes the live agents have fused (from `status`).
fn fixes_fused(l: &Launcher) -> Option<u64> {
    let status = l.try_status()?;
    Some(
        status
            .agents
            .iter()
            .filter_map(|a| a.counters.map(|c| c.fixes_fused))
            .sum(),
    )
}

/// The localizer's default policy (on-failure) brings it back after a crash.
#[test]
fn a_crashed_localizer_is_restarted_and_fixes_resume() {
    let dir = Scratch::new("locrt");
    let run_id = unique_run_id("locrt");
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &["--mode", "realtime", "--agents", "4", "--duration", "60"],
    );
    let s = l.wait_ticking();
    let pid = process(&s, "camera-localizer").pid.unwrap();
    sigkill(pid);
    l.wait_event(EventKind::Restart, LOCALIZER, 1, SHORT);
    let p = process(&l.status(), "camera-localizer");
    assert_eq!((p.alive, p.restarts), (true, 1), "{p:?}");
    assert_ne!(p.pid.unwrap(), pid);
    let before = fixes_fused(&l).unwrap();
    wait_for("fixes to resume after the restart", SHORT, || {
        (fixes_fused(&l)? >= before + 10).then_some(())
    });

    let s = l.stop();
    let loc: Vec<String> = event_list(&s.events)
        .into_iter()
        .filter(|(_, id, _)| *id == LOCALIZER)
        .map(|(k, _, _)| k)
        .collect();
    assert_eq!(loc, ["lost", "restart"], "{:?}", s.events);
    assert_eq!(s.supervision, [record(LOCALIZER, 1, 1, false)]);
    assert_nothing_left(&run_id);
}

/// Starts a realtime swarm of 3 agents, has `kill_world` end the world, and
/// checks that everything else stops on its own; the launcher's error.
fn world_dies(test: &str, kill_world: impl FnOnce(&Launcher, u32)) -> String {
    let dir = Scratch::new(test);
    let run_id = unique_run_id(test);
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &["--mode", "realtime", "--agents", "3", "--duration", "60"],
    );
    let s = l.wait_ticking();
    let world = process(&s, "world").pid.unwrap();
    let killed_at = Instant::now();
    kill_world(&l, world);
    let (status, err) = l.wait_exit(Duration::from_secs(15));
    let took = killed_at.elapsed();
    eprintln!("launcher exited {took:?} after the world's end");
    assert!(!status.success(), "a run without its world fails: {err}");
    assert!(took < Duration::from_secs(10), "the launcher took {took:?}");
    assert!(
        err.contains("4 of 4 other processes stopped on their own"),
        "{err}"
    );
    assert!(err.contains("no summary was written"), "{err}");
    assert!(!l.out.join("summary.json").exists());
    let logs = l.out.join("logs");
    for name in ["agent-1", "agent-2", "agent-3", "camera-localizer"] {
        let log = std::fs::read_to_string(logs.join(format!("{name}.log"))).unwrap();
        assert!(log.contains("the world is gone; stopping"), "{name}: {log}");
    }
    assert_nothing_left(&run_id);
    err
}

#[test]
fn when_the_world_is_killed_everything_stops_on_its_own() {
    let err = world_dies("wkill", |_, pid| sigkill(pid));
    assert!(
        err.contains("the world died (signal: 9 (SIGKILL))"),
        "{err}"
    );
}

#[test]
fn ctl_kill_world_ends_the_run_as_killed_on_request() {
    let err = world_dies("wctl", |l, _| {
        let answer = l.ctl_ok(&["kill", "world"]);
        assert!(answer.contains("world killed"), "{answer}");
    });
    assert!(err.contains("the world was killed on request"), "{err}");
}

/// The launcher learns of the world's death from its exit and the end of
/// their channel, not from a timeout: a world stopped (so it answers
/// nothing and sends no status) and then killed is reported long before
/// the stall watch (31 s) or the `swarm ctl` deadline (45 s) would, and a
/// request waiting for the world's answer is answered with why.
#[test]
fn a_world_dying_while_the_launcher_waits_on_it_is_reported_at_once() {
    let dir = Scratch::new("wdies");
    let run_id = unique_run_id("wdies");
    let mut l = Launcher::start(
        &dir,
        &run_id,
        &["--mode", "lockstep", "--agents", "3", "--duration", "36000"],
    );
    let s = l.wait_ticking();
    let world = process(&s, "world").pid.unwrap();
    let stopped = Stopped::new(world, &run_id);
    let (runs, id) = (l.runs.clone(), run_id.clone());
    let asked = std::thread::spawn(move || {
        let o = Command::new(binary("swarm"))
            .args(["ctl", &id, "misbehave", "2", "liar"])
            .env("SWARM_RUNS_DIR", &runs)
            .output()
            .expect("start swarm ctl");
        (o, Instant::now())
    });
    // The request reaches the launcher and waits for the stopped world.
    std::thread::sleep(Duration::from_secs(1));
    assert!(!asked.is_finished(), "the stopped world cannot answer");
    let killed_at = Instant::now();
    sigkill(world);
    drop(stopped);
    let (status, err) = l.wait_exit(Duration::from_secs(60));
    let took = killed_at.elapsed();
    let (o, answered_at) = asked.join().unwrap();
    eprintln!("launcher exited {took:?} after the world's death");
    assert!(!status.success(), "a run without its world fails: {err}");
    assert!(
        err.contains("the world died (signal: 9 (SIGKILL))"),
        "{err}"
    );
    assert!(took < Duration::from_secs(20), "reported after {took:?}");
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("the world ended before it answered"),
        "{}",
        text(&o.stderr)
    );
    assert!(answered_at.duration_since(killed_at) < Duration::from_secs(20));
    assert_nothing_left(&run_id);
}

#[test]
fn live_restarts_of_a_live_agent_never_stall_lockstep() {
    // Regression: the replaced process's last `done` was taken for the new
    // one's ready, and the world ticked before the new process listened.
    let scratch = Scratch::new("rs-loop");
    let run_id = unique_run_id("rsloop");
    let mut l = Launcher::start(
        &scratch,
        &run_id,
        &["--mode", "lockstep", "--agents", "3", "--duration", "36000"],
    );
    l.wait_ticking();
    const RESTARTS: usize = 15;
    for k in 0..RESTARTS {
        let answer = l.ctl_ok(&["restart", "2"]);
        assert!(
            answer.contains("restart 2: done at tick"),
            "restart {k}: {answer}"
        );
    }
    let before = l.status().tick.unwrap();
    wait_for("lockstep to keep ticking", SHORT, || {
        (l.status().tick? > before + 20).then_some(())
    });
    let summary = l.stop();
    let restarts = summary
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Restart && e.id == Target::Agent(2))
        .count();
    assert_eq!(restarts, RESTARTS);
    assert_eq!(summary.agent_failures, Vec::<String>::new());
    assert_nothing_left(&run_id);
}

#[test]
fn a_run_id_that_is_already_running_is_refused_and_the_run_is_untouched() {
    let scratch = Scratch::new("rs-dup");
    let run_id = unique_run_id("rsdup");
    let mut l = Launcher::start(
        &scratch,
        &run_id,
        &["--mode", "realtime", "--agents", "3", "--duration", "60"],
    );
    l.wait_ticking();
    let second = scratch.join("second");
    let o = Command::new(binary("swarm"))
        .args([
            "run", "--quiet", "--agents", "3", "--run-id", &run_id, "--out",
        ])
        .arg(&second)
        .env("SWARM_RUNS_DIR", &l.runs)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains(&format!("run id `{run_id}` is already running")),
        "{}",
        text(&o.stderr)
    );
    let status = l.status();
    assert!(status.agents.iter().all(|a| a.alive), "{status:?}");
    let summary = l.stop();
    assert_eq!(summary.events, [], "nothing was lost");
    assert_nothing_left(&run_id);
}

/// Realtime with an agent that falls behind: SIGSTOPped ten times for
/// 0.1 s (2 ticks, shorter than the command watchdog, so its robot drives
/// on), it skips those ticks when it resumes. Its filter and its peer
/// estimates cover the skipped ticks (eqs 183–184 over the elapsed ticks),
/// it reads the states sent while it was stopped, and older messages are
/// judged stale and dropped: its peer-estimate error stays near that of a
/// lockstep run of the same scenario (measured 3.6 mm against 3.2 mm;
/// propagating the peers by one tick whatever the elapsed time gave 4.6 mm).
#[test]
fn an_agent_that_falls_behind_in_realtime_keeps_its_peer_estimates() {
    let scratch = Scratch::new("realtime-behind");
    let lockstep_out = scratch.join("lockstep");
    let run_id = unique_run_id("behind-lockstep");
    let o = swarm(&[
        "run",
        "--mode",
        "lockstep",
        "--quiet",
        "--agents",
        "6",
        "--duration",
        "12",
        "--run-id",
        &run_id,
        "--out",
        lockstep_out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_nothing_left(&run_id);
    let lockstep = summary(&lockstep_out);

    let run_id = unique_run_id("behind-realtime");
    let mut launcher = Launcher::start(
        &scratch,
        &run_id,
        &["--mode", "realtime", "--agents", "6", "--duration", "12"],
    );
    let status = launcher.wait_ticking();
    let pid = agent(&status, 3).pid.unwrap();
    for _ in 0..10 {
        std::thread::sleep(Duration::from_millis(600));
        let stopped = Stopped::new(pid, &run_id);
        std::thread::sleep(Duration::from_millis(100));
        // SAFETY: SIGCONT to the agent we stopped, by its pid.
        unsafe { libc::kill(pid as libc::pid_t, libc::SIGCONT) };
        std::mem::forget(stopped);
    }
    let (exit, err) = launcher.wait_exit(Duration::from_secs(60));
    assert!(exit.success(), "{err}");
    assert_nothing_left(&run_id);
    let realtime = summary(&launcher.out);

    let stale = realtime.messages.dropped_stale;
    assert!(
        stale > 0,
        "the stalled agent's late messages are judged stale"
    );
    // Agent 3's own estimates of its peers (index 2): the others' estimates
    // of robot 3 cannot be compared, as its robot stops while its agent is
    // stopped (the command watchdog).
    let of_agent_3 = |s: &Summary| s.peer_estimate_rmse_by_agent_m[2];
    let (rt, ls) = (of_agent_3(&realtime), of_agent_3(&lockstep));
    eprintln!(
        "agent 3's peer-estimate RMSE: realtime {:.1} mm, lockstep {:.1} mm; stale {stale}",
        rt * 1e3,
        ls * 1e3
    );
    assert!(
        rt <= ls * 1.3,
        "agent 3's peer-estimate RMSE: realtime {rt:.4} m, lockstep {ls:.4} m"
    );
    assert!(realtime.agent_failures.is_empty(), "nobody judged hung");
}

/// A world that stops making progress (SIGSTOPped here) is not waited for
/// forever: after its own longest wait (2 × hang_timeout for an answer and
/// the kill, plus 30 s) the launcher stops it and every other process and
/// says so, and nothing of the run is left.
#[test]
fn a_world_that_stops_ticking_ends_the_run_with_a_clear_error() {
    let scratch = Scratch::new("world-stalled");
    let scenario = scenario_file(&scratch, "hang_timeout = 0.5");
    let run_id = unique_run_id("world-stalled");
    let mut launcher = Launcher::start(
        &scratch,
        &run_id,
        &[
            "--scenario",
            scenario.to_str().unwrap(),
            "--mode",
            "lockstep",
        ],
    );
    let status = launcher.wait_ticking();
    let world = process(&status, "world").pid.unwrap();
    let stopped_at = Instant::now();
    let _stopped = Stopped::new(world, &run_id);
    let (exit, err) = launcher.wait_exit(Duration::from_secs(90));
    let waited = stopped_at.elapsed();
    assert!(!exit.success(), "a run whose world stalled is a failure");
    assert!(
        err.contains("the world made no progress for 31 s"),
        "the error says what happened: {err}"
    );
    assert!(
        waited >= Duration::from_secs(31) && waited < Duration::from_secs(60),
        "ended {waited:?} after the world stopped"
    );
    assert!(!pid_exists(world), "the stopped world was killed");
    assert_nothing_left(&run_id);
}
