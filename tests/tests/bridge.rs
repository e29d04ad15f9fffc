//! `swarm run --remote-agents`: some agents on "another host", behind a
//! pair of `swarm-bridge`s over Zenoh, each side with its own iceoryx2
//! domain. Lockstep stays bit for bit what `swarm sim` computes.
//!
//! The real-network test needs root: it makes two network namespaces joined
//! by a veth pair (names and a /30 unique to the test, removed by a guard
//! also on failure) and runs the world, the localizer and half the agents
//! in one, the other half in the other, talking only over that link.

use std::process::{Command, Output};
use swarm_common::AgentId;
use swarm_common::results::{EventKind, Summary};
use swarm_common::scenario::Target;
use swarm_tests::{
    Launcher, SHORT, STARTUP, Scratch, assert_nothing_left, binary, processes_mentioning, summary,
    swarm, unique_run_id,
};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const SCENARIO: [&str; 4] = ["--agents", "6", "--duration", "4"];

fn sim(test: &str) -> Summary {
    let dir = Scratch::new(&format!("{test}-sim"));
    let mut args = vec!["sim", "--quiet", "--out", dir.path().to_str().unwrap()];
    args.extend_from_slice(&SCENARIO);
    let o = swarm(&args);
    assert!(o.status.success(), "sim: {}", stderr(&o));
    summary(dir.path())
}

/// The files of the remote side's domain are gone too.
fn assert_remote_domain_clean(run_id: &str, domain: &str) {
    let run = transport::RunId::new(run_id)
        .unwrap()
        .in_domain(domain)
        .unwrap();
    assert_eq!(
        transport::run_file_count(&run),
        0,
        "files of {run_id} in domain {domain} left behind"
    );
}

#[test]
fn remote_agents_behind_a_loopback_bridge_reproduce_sim() {
    let reference = sim("bridge-lo");
    let dir = Scratch::new("bridge-lo-run");
    let run_id = unique_run_id("bridge-lo");
    let mut args = vec![
        "run",
        "--mode",
        "lockstep",
        "--quiet",
        "--run-id",
        &run_id,
        "--out",
        dir.path().to_str().unwrap(),
        // Two domains on this machine: `env` is the "remote" prefix.
        "--remote-agents",
        "4,5,6",
        "--remote-exec",
        "env",
    ];
    args.extend_from_slice(&SCENARIO);
    let o = swarm(&args);
    assert!(o.status.success(), "run: {}", stderr(&o));
    let run = summary(dir.path());
    assert_eq!(run.ticks, reference.ticks);
    assert_eq!(
        run.ground_truth_sha256, reference.ground_truth_sha256,
        "the bridge is transparent"
    );
    assert_eq!(run.messages, reference.messages);
    // The agents really ran in the other domain: their logs say where the
    // bridge carried them, and the bridges dropped nothing.
    for side in ["bridge-world", "bridge-agents"] {
        let log = std::fs::read_to_string(dir.join(&format!("logs/{side}.log"))).unwrap();
        assert!(log.contains("nothing dropped"), "{side}: {log}");
    }
    assert_nothing_left(&run_id);
    assert_remote_domain_clean(&run_id, "remote");
}

#[test]
fn bad_remote_agent_options_are_refused_clearly() {
    let dir = Scratch::new("bridge-bad");
    let out = dir.path().to_str().unwrap();
    let cases: [(&[&str], &str); 3] = [
        (
            &["--remote-agents", "9", "--remote-exec", "env"],
            "agent 9 is not in the scenario",
        ),
        (&["--remote-agents", "2"], "needs --remote-exec PREFIX"),
        (
            &[
                "--remote-agents",
                "2",
                "--remote-exec",
                "env",
                "--remote-domain",
                "a/b",
            ],
            "--remote-domain \"a/b\"",
        ),
    ];
    for (extra, want) in cases {
        let mut args = vec!["run", "--quiet", "--force", "--out", out, "--agents", "3"];
        args.extend_from_slice(extra);
        let o = swarm(&args);
        assert!(!o.status.success(), "{extra:?} was accepted");
        assert!(stderr(&o).contains(want), "{extra:?}: {}", stderr(&o));
    }
}

/// Two network namespaces joined by a veth pair; deleted on drop (the veth
/// goes with its namespace).
struct Namespaces {
    names: [String; 2],
    /// The world side's address and the remote side's.
    addrs: [String; 2],
    /// The two ends of the veth pair.
    veths: [String; 2],
}

fn ip(args: &[&str]) {
    let o = Command::new("ip")
        .args(args)
        .output()
        .expect("run `ip` (iproute2; `cargo xtask test` installs it on a fresh machine)");
    assert!(o.status.success(), "ip {args:?}: {}", stderr(&o));
}

impl Namespaces {
    fn new(tag: &str) -> Self {
        // SAFETY: geteuid(2) has no preconditions.
        let euid = unsafe { libc::geteuid() };
        assert_eq!(
            euid, 0,
            "this test must run as root: it creates network namespaces and a veth pair \
             (run it with sudo, or in a root container); it does not pass without them"
        );
        let pid = std::process::id();
        let n = pid % 250 + 1;
        let names = [format!("swb{tag}{pid}w"), format!("swb{tag}{pid}a")];
        // Interface names have at most 15 characters.
        let veths = [
            format!("vw{tag}{}", pid % 100_000),
            format!("va{tag}{}", pid % 100_000),
        ];
        let ns = Self {
            names: names.clone(),
            addrs: [format!("10.231.{n}.1"), format!("10.231.{n}.2")],
            veths: veths.clone(),
        };
        for name in &names {
            ip(&["netns", "add", name]);
        }
        let veth = veths;
        ip(&[
            "link", "add", &veth[0], "netns", &names[0], "type", "veth", "peer", "name", &veth[1],
            "netns", &names[1],
        ]);
        for k in 0..2 {
            let exec = |args: &[&str]| {
                let mut all = vec!["netns", "exec", &names[k], "ip"];
                all.extend_from_slice(args);
                ip(&all);
            };
            exec(&[
                "addr",
                "add",
                &format!("{}/30", ns.addrs[k]),
                "dev",
                &veth[k],
            ]);
            exec(&["link", "set", &veth[k], "up"]);
            exec(&["link", "set", "lo", "up"]);
        }
        ns
    }
}

impl Namespaces {
    /// Takes the world side's end of the link down or up.
    fn set_link(&self, up: bool) {
        let state = if up { "up" } else { "down" };
        ip(&[
            "netns",
            "exec",
            &self.names[0],
            "ip",
            "link",
            "set",
            &self.veths[0],
            state,
        ]);
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        for name in &self.names {
            let _ = Command::new("ip").args(["netns", "del", name]).output();
        }
    }
}

#[test]
fn remote_agents_across_two_network_namespaces_reproduce_sim() {
    let reference = sim("bridge-ns");
    let ns = Namespaces::new("l");
    let dir = Scratch::new("bridge-ns-run");
    let run_id = unique_run_id("bridge-ns");
    let endpoint = format!("tcp/{}:7447", ns.addrs[0]);
    let remote_exec = format!("ip netns exec {}", ns.names[1]);
    let swarm_bin = binary("swarm");
    let mut cmd = Command::new("ip");
    cmd.args(["netns", "exec", &ns.names[0]])
        .arg(&swarm_bin)
        .args([
            "run",
            "--mode",
            "lockstep",
            "--quiet",
            "--run-id",
            &run_id,
            "--out",
            dir.path().to_str().unwrap(),
            "--remote-agents",
            "4,5,6",
            "--remote-exec",
            &remote_exec,
            "--bridge-endpoint",
            &endpoint,
        ])
        .args(SCENARIO);
    let o = cmd.output().expect("start swarm in the world's namespace");
    assert!(o.status.success(), "run: {}", stderr(&o));
    let run = summary(dir.path());
    assert_eq!(run.ticks, reference.ticks);
    assert_eq!(
        run.ground_truth_sha256, reference.ground_truth_sha256,
        "the bridge over a real link is transparent"
    );
    assert_eq!(run.messages, reference.messages);
    // The bridges talked over the veth: the remote one connected to the
    // world side's address, the only one it could reach.
    let log = std::fs::read_to_string(dir.join("logs/bridge-agents.log")).unwrap();
    assert!(log.contains("nothing dropped"), "{log}");
    assert!(log.contains(&endpoint), "{log}");
    assert_nothing_left(&run_id);
    assert_remote_domain_clean(&run_id, "remote");
}

/// The events of `id` in a summary, by kind.
fn event_kinds(summary: &Summary, id: AgentId) -> Vec<String> {
    summary
        .events
        .iter()
        .filter(|e| e.id == Target::Agent(id))
        .map(|e| e.kind.to_string())
        .collect()
}

/// Waits until the world has recorded `kind` for each of `ids`; on a
/// timeout the panic shows what the run's logs end with.
fn wait_events(l: &Launcher, kind: EventKind, ids: &[AgentId]) {
    for &id in ids {
        let deadline = std::time::Instant::now() + SHORT;
        while !l
            .live_events()
            .iter()
            .any(|e| e.kind == kind && e.id == Target::Agent(id))
        {
            if std::time::Instant::now() > deadline {
                panic!(
                    "no event {kind} of agent {id} within {SHORT:?}; events {:?}\n{}",
                    l.live_events(),
                    log_tails(l, id)
                );
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
}

/// The last lines (not debug ones) of the logs that say why a remote agent
/// did not come back.
fn log_tails(l: &Launcher, id: AgentId) -> String {
    let mut out = String::new();
    for name in [
        "world",
        "bridge-world",
        "bridge-agents",
        &format!("agent-{id}"),
    ] {
        let text =
            std::fs::read_to_string(l.out.join(format!("logs/{name}.log"))).unwrap_or_default();
        let lines: Vec<&str> = text.lines().filter(|l| !l.contains("DEBUG")).collect();
        out += &format!(
            "--- {name}.log\n{}\n",
            lines[lines.len().saturating_sub(12)..].join("\n")
        );
    }
    out
}

/// A remote agent that went through a lost link lived on: it was lost,
/// reachable again and rejoined at a fix, never restarted, and no agent
/// failed.
fn assert_came_back_over_the_link(summary: &Summary, remote: &[AgentId]) {
    for &id in remote {
        let kinds = event_kinds(summary, id);
        assert_eq!(
            &kinds[..3],
            ["lost", "reconnect", "rejoin"],
            "agent {id}: {kinds:?}"
        );
        assert!(
            !kinds.contains(&"restart".to_string()),
            "agent {id}: {kinds:?}"
        );
    }
    assert_eq!(summary.agent_failures, Vec::<String>::new(), "{summary:#?}");
    // Only they were lost: the others went on.
    let lost: Vec<AgentId> = (summary.events.iter())
        .filter(|e| e.kind == EventKind::Lost)
        .map(|e| e.id.agent().unwrap())
        .collect();
    assert!(lost.iter().all(|id| remote.contains(id)), "lost: {lost:?}");
    assert_eq!(summary.collisions, 0, "honest contacts");
}

#[test]
fn remote_agents_are_lost_while_the_link_is_down_and_come_back_with_it() {
    let ns = Namespaces::new("c");
    let scratch = Scratch::new("bridge-cut");
    let run_id = unique_run_id("bridge-cut");
    let endpoint = format!("tcp/{}:7447", ns.addrs[0]);
    let remote_exec = format!("ip netns exec {}", ns.names[1]);
    let mut l = Launcher::start_in(
        &["ip", "netns", "exec", &ns.names[0]],
        &scratch,
        &run_id,
        &[
            "--mode",
            "realtime",
            "--agents",
            "6",
            "--duration",
            "120",
            "--remote-agents",
            "5,6",
            "--remote-exec",
            &remote_exec,
            "--bridge-endpoint",
            &endpoint,
        ],
    );
    l.wait_ticking();
    ns.set_link(false);
    // The world finds them gone and stops their robots; the others go on.
    wait_events(&l, EventKind::Lost, &[5, 6]);
    std::thread::sleep(std::time::Duration::from_secs(2));
    ns.set_link(true);
    wait_events(&l, EventKind::Reconnect, &[5, 6]);
    wait_events(&l, EventKind::Rejoin, &[5, 6]);
    let summary = l.stop();
    assert_came_back_over_the_link(&summary, &[5, 6]);
    assert_nothing_left(&run_id);
    assert_remote_domain_clean(&run_id, "remote");
}

/// Pids of run `run_id`'s bridge on `side`.
fn bridges(run_id: &str, side: &str) -> Vec<u32> {
    processes_mentioning(run_id)
        .into_iter()
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| {
                let args: Vec<&[u8]> = c.split(|&b| b == 0).collect();
                args.iter().any(|a| a.ends_with(b"swarm-bridge"))
                    && args
                        .windows(2)
                        .any(|w| w[0] == b"--side" && w[1] == side.as_bytes())
            })
        })
        .collect()
}

/// SIGKILLs run `run_id`'s bridge on `side` and waits for the launcher to
/// start another.
fn kill_bridge(run_id: &str, side: &str) {
    let pids = bridges(run_id, side);
    assert_eq!(pids.len(), 1, "one {side}-side bridge: {pids:?}");
    // SAFETY: SIGKILL to the bridge our launcher started, found by its run id.
    unsafe { libc::kill(pids[0] as libc::pid_t, libc::SIGKILL) };
    swarm_tests::wait_for(&format!("a new {side}-side bridge"), STARTUP, || {
        let now = bridges(run_id, side);
        (now.len() == 1 && now[0] != pids[0]).then_some(())
    });
}

/// The world's side of a bridge killed: the remote agents, which live on,
/// are lost and reachable again with the new bridge. The agents' side
/// killed: the remote agents lose their world and stop; they are started
/// again with the new bridge, although agents are not restarted by default.
#[test]
fn a_killed_bridge_is_started_again_and_its_agents_come_back() {
    let scratch = Scratch::new("bridge-kill");
    let run_id = unique_run_id("bridge-kill");
    let mut l = Launcher::start(
        &scratch,
        &run_id,
        &[
            "--mode",
            "realtime",
            "--agents",
            "5",
            "--duration",
            "120",
            "--remote-agents",
            "4,5",
            "--remote-exec",
            "env",
        ],
    );
    l.wait_ticking();
    kill_bridge(&run_id, "world");
    wait_events(&l, EventKind::Lost, &[4, 5]);
    wait_events(&l, EventKind::Reconnect, &[4, 5]);
    wait_events(&l, EventKind::Rejoin, &[4, 5]);

    kill_bridge(&run_id, "agents");
    for id in [4, 5] {
        l.wait_event(EventKind::Lost, Target::Agent(id), 2, SHORT);
        l.wait_event(EventKind::Restart, Target::Agent(id), 1, SHORT);
        l.wait_event(EventKind::Rejoin, Target::Agent(id), 2, SHORT);
    }
    let summary = l.stop();
    for id in [4, 5] {
        let kinds = event_kinds(&summary, id);
        assert_eq!(
            kinds,
            ["lost", "reconnect", "rejoin", "lost", "restart", "rejoin"],
            "agent {id}"
        );
    }
    assert_eq!(summary.agent_failures, Vec::<String>::new(), "{summary:#?}");
    assert_eq!(summary.collisions, 0, "honest contacts");
    for log in ["bridge-world.restart-1", "bridge-agents.restart-1"] {
        assert!(l.out.join(format!("logs/{log}.log")).exists(), "{log}");
    }
    assert_nothing_left(&run_id);
    assert_remote_domain_clean(&run_id, "remote");
}
