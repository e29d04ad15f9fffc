//! `swarm run --remote-agents`: some agents on "another host", behind a
//! pair of `swarm-bridge`s over Zenoh, each side with its own iceoryx2
//! domain. Lockstep stays bit for bit what `swarm sim` computes.
//!
//! The real-network test needs root: it makes two network namespaces joined
//! by a veth pair (names and a /30 unique to the test, removed by a guard
//! also on failure) and runs the world, the localizer and half the agents
//! in one, the other half in the other, talking only over that link.

use std::process::{Command, Output};
use swarm_tests::{Scratch, assert_nothing_left, binary, read_summary, swarm, unique_run_id};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const SCENARIO: [&str; 4] = ["--agents", "6", "--duration", "4"];

fn sim(test: &str) -> serde_json::Value {
    let dir = Scratch::new(&format!("{test}-sim"));
    let mut args = vec!["sim", "--quiet", "--out", dir.path().to_str().unwrap()];
    args.extend_from_slice(&SCENARIO);
    let o = swarm(&args);
    assert!(o.status.success(), "sim: {}", stderr(&o));
    read_summary(dir.path())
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
    let run = read_summary(dir.path());
    assert_eq!(run["ticks"], reference["ticks"]);
    assert_eq!(
        run["ground_truth_sha256"], reference["ground_truth_sha256"],
        "the bridge is transparent"
    );
    assert_eq!(run["messages"], reference["messages"]);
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
        let ns = Self {
            names: names.clone(),
            addrs: [format!("10.231.{n}.1"), format!("10.231.{n}.2")],
        };
        for name in &names {
            ip(&["netns", "add", name]);
        }
        // Interface names have at most 15 characters.
        let veth = [
            format!("vw{tag}{}", pid % 100_000),
            format!("va{tag}{}", pid % 100_000),
        ];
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
    let run = read_summary(dir.path());
    assert_eq!(run["ticks"], reference["ticks"]);
    assert_eq!(
        run["ground_truth_sha256"], reference["ground_truth_sha256"],
        "the bridge over a real link is transparent"
    );
    assert_eq!(run["messages"], reference["messages"]);
    // The bridges talked over the veth: the remote one connected to the
    // world side's address, the only one it could reach.
    let log = std::fs::read_to_string(dir.join("logs/bridge-agents.log")).unwrap();
    assert!(log.contains("nothing dropped"), "{log}");
    assert!(log.contains(&endpoint), "{log}");
    assert_nothing_left(&run_id);
    assert_remote_domain_clean(&run_id, "remote");
}
