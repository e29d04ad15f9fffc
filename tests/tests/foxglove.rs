//! `swarm sim --foxglove` and `swarm run --foxglove`: a Foxglove client from outside the project
//! (Foxglove's `@foxglove/ws-protocol` on Node, with protobufjs decoding the
//! messages with the schemas the server advertises; `tests/foxglove-client`)
//! watches a real-time run live. It must see every channel of
//! `recording.mcap` with the same schemas, every robot at ≥ 10 Hz, and
//! messages equal to what the run's own file holds for the same ticks,
//! while another client subscribed to everything stops reading and then
//! vanishes (a slow or gone client must not slow the run).
//!
//! `cargo xtask test` installs the client and sets `SWARM_FOXGLOVE_CLIENT`;
//! without it this test fails and says so.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use swarm_common::results::AgentCounters;
use swarm_recording::{POSE_RESOLUTION, for_viewers};
use swarm_tests::{Scratch, assert_nothing_left, binary, unique_run_id, wait_for};

/// A process of the test, ended by pid if the test fails before it exits.
struct Run(Option<Child>);

impl Run {
    fn spawn(command: &mut Command) -> Self {
        Self(Some(command.spawn().expect("start the process")))
    }

    fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("not waited for yet")
    }

    fn wait_with_output(mut self) -> std::process::Output {
        self.0.take().unwrap().wait_with_output().unwrap()
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        let Some(child) = &mut self.0 else { return };
        if child.try_wait().ok().flatten().is_none() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn client_dir() -> PathBuf {
    let dir = std::env::var_os("SWARM_FOXGLOVE_CLIENT")
        .map(PathBuf::from)
        .expect(
            "SWARM_FOXGLOVE_CLIENT is not set: run the tests with `cargo xtask test`, which \
         installs the Foxglove client (npm ci in tests/foxglove-client) and sets it",
        );
    assert!(
        dir.join("node_modules/@foxglove/ws-protocol").is_dir(),
        "SWARM_FOXGLOVE_CLIENT is {}, which has no node_modules/@foxglove/ws-protocol \
         (run `cargo xtask setup`)",
        dir.display()
    );
    dir
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn log_time(m: &Value) -> u64 {
    m["logTime"].as_str().unwrap().parse().unwrap()
}

#[test]
fn a_foxglove_client_sees_the_recording_live_at_the_tick_rate() {
    let client = client_dir();
    let dir = Scratch::new("foxglove-sim");
    let out = dir.join("run");
    // A misbehaving agent from 7 s and a kill at 7.5 s: after the client
    // has connected, also on a loaded machine where Node takes seconds to
    // start.
    let mut run = Run::spawn(
        Command::new(binary("swarm"))
            .args(["sim", "--agents", "4", "--duration", "12"])
            .args(["--misbehave", "2=liar@7", "--kill", "4@7.5"])
            .args(["--foxglove", "127.0.0.1:0", "--quiet", "--out"])
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    );
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = run.child().stderr.take().unwrap();
    // Keeps reading (a full pipe would block the run) after the address.
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        for line in BufReader::new(stderr).lines() {
            let line = line.unwrap();
            if let Some(rest) = line.strip_prefix("foxglove: ") {
                let url = rest.split_whitespace().next().unwrap().to_string();
                let _ = tx.send(url);
            }
            text.push_str(&line);
            text.push('\n');
        }
        text
    });
    let url = rx
        .recv_timeout(Duration::from_secs(120))
        .expect("swarm sim prints the address it serves Foxglove on");
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    assert!(!url.ends_with(":0"), "the bound port is printed: {url}");

    // Subscribes to everything, stops reading, and is gone after 4 s.
    let mut stalled = Run::spawn(
        Command::new("node")
            .arg(client.join("client.js"))
            .args([url.as_str(), "4", "--stall"])
            .stdout(Stdio::null()),
    );
    let report = Command::new("node")
        .arg(client.join("client.js"))
        .args([url.as_str(), "60"])
        .output()
        .expect("run node (Node.js is needed; `cargo xtask setup` installs it)");
    let status = run.child().wait().unwrap();
    assert!(
        stalled.child().wait().unwrap().success(),
        "the stalled client"
    );
    let stderr = reader.join().unwrap();
    assert!(status.success(), "swarm sim failed:\n{stderr}");
    let live = check_live(&report, &out);
    assert!(
        live.modes.contains("liar"),
        "agent 2's status shows it misbehaving after 7 s"
    );
    assert!(live.dead_seen.contains(&4), "the client saw agent 4 dead");
    assert!(
        live.events.iter().any(|e| e.2 == "kill agent 4"),
        "{:?}",
        live.events
    );
}

#[test]
fn the_world_of_a_realtime_swarm_run_streams_to_a_foxglove_client() {
    let client = client_dir();
    let dir = Scratch::new("foxglove-run");
    let out = dir.join("run");
    let run_id = unique_run_id("foxglove");
    let run = Run::spawn(
        Command::new(binary("swarm"))
            .args(["run", "--mode", "realtime", "--agents", "3"])
            .args(["--duration", "12", "--foxglove", "127.0.0.1:0"])
            .args(["--quiet", "--run-id", &run_id, "--out"])
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    );
    // The world serves it and logs where.
    let log = out.join("logs/world.log");
    let url = wait_for(
        "the world's foxglove address",
        Duration::from_secs(120),
        || {
            let text = std::fs::read_to_string(&log).ok()?;
            let at = text.find("foxglove: ws://")? + "foxglove: ".len();
            let url = text[at..].split_whitespace().next()?.to_string();
            Some(url)
        },
    );
    assert!(!url.ends_with(":0"), "the bound port is logged: {url}");
    let report = Command::new("node")
        .arg(client.join("client.js"))
        .args([url.as_str(), "60"])
        .output()
        .expect("run node (Node.js is needed; `cargo xtask setup` installs it)");
    let output = run.wait_with_output();
    assert!(
        output.status.success(),
        "swarm run failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    check_live(&report, &out);
    assert_nothing_left(&run_id);
}

/// What a client saw beyond what [`check_live`] checks.
struct Live {
    /// The misbehaviour modes in the statuses.
    modes: BTreeSet<String>,
    /// Agents seen dead (not reporting) on some tick.
    dead_seen: BTreeSet<u32>,
    /// (tick, level, message, name) of the /events messages.
    events: Vec<(u64, String, String, String)>,
}

/// Checks the client's report of a run against the run's own file in
/// `out`: the channels and schemas, every robot at ≥ 10 Hz, no tick
/// missing, and every message of the ticks all channels were subscribed
/// for equal to the file's.
fn check_live(report: &std::process::Output, out: &std::path::Path) -> Live {
    assert!(
        report.status.success(),
        "the Foxglove client failed:\n{}{}",
        String::from_utf8_lossy(&report.stderr),
        String::from_utf8_lossy(&report.stdout)
    );
    let report: Value = serde_json::from_slice(&report.stdout).expect("the client's JSON report");
    assert_eq!(report["problems"], Value::Array(vec![]));
    assert!(
        report["serverInfo"]["capabilities"]
            .as_array()
            .unwrap()
            .contains(&Value::from("time")),
        "{}",
        report["serverInfo"]
    );

    let recording =
        swarm_recording::read(&out.join(swarm_recording::RECORDING_FILE)).expect("the file");
    let ids = recording.info.scenario.agent_ids();
    let dt = recording.info.scenario.dt;
    let tick_of = |m: &Value| {
        let t = log_time(m);
        let tick = (t as f64 / (dt * 1e9)).round() as u64;
        assert_eq!(swarm_recording::log_time_ns(tick, dt), t, "a tick's time");
        tick
    };

    // The channels and schemas of recording/README.md, nothing else.
    let mut expected: BTreeSet<(String, &str, &str)> = [
        ("/tf", "protobuf", "foxglove.FrameTransforms"),
        ("/scene", "protobuf", "foxglove.SceneUpdate"),
        ("/events", "protobuf", "foxglove.Log"),
        ("/camera", "protobuf", "foxglove.RawImage"),
        ("/links", "json", "swarm.Links"),
        ("/swarm/snapshot", "cbor", ""),
    ]
    .into_iter()
    .map(|(t, e, s)| (t.to_string(), e, s))
    .collect();
    for id in &ids {
        expected.insert((
            format!("/agent/{id}/estimate"),
            "protobuf",
            "foxglove.PoseInFrame",
        ));
        expected.insert((format!("/agent/{id}/status"), "json", "swarm.AgentStatus"));
        expected.insert((format!("/agent/{id}/trust"), "json", "swarm.AgentTrust"));
    }
    let advertised: BTreeSet<(String, &str, &str)> = report["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["topic"].as_str().unwrap().to_string(),
                c["encoding"].as_str().unwrap(),
                c["schemaName"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(advertised, expected);

    let messages = |topic: &str| -> &Vec<Value> {
        report["messages"][topic]
            .as_array()
            .unwrap_or_else(|| panic!("no messages array for {topic}"))
    };

    // Every robot's pose, on the wall clock, at ≥ 10 Hz (the run goes at
    // 20 Hz), and no tick missing between the first and the last seen.
    let tf = messages("/tf");
    assert!(tf.len() >= 40, "{} /tf messages", tf.len());
    for id in &ids {
        let frame = format!("robot_{id}");
        let seen: Vec<f64> = tf
            .iter()
            .filter(|m| {
                m["msg"]["transforms"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|t| t["childFrameId"] == frame.as_str())
            })
            .map(|m| num(&m["wallMs"]))
            .collect();
        assert_eq!(seen.len(), tf.len(), "{frame} in every /tf message");
        let span_s = (seen[seen.len() - 1] - seen[0]) / 1000.0;
        let rate = (seen.len() - 1) as f64 / span_s;
        assert!(rate >= 10.0, "{frame} at {rate:.1} Hz");
    }
    let tf_ticks: Vec<u64> = tf.iter().map(tick_of).collect();
    assert!(
        tf_ticks.windows(2).all(|w| w[1] == w[0] + 1),
        "every tick, in order: {tf_ticks:?}"
    );

    // The ticks every per-tick channel was subscribed for (subscriptions
    // start one by one, the agents' own channels among them, which a
    // loaded machine may reach a tick later; the server's stop may cut
    // the last tick short).
    let per_tick = ["/tf", "/scene", "/links", "/swarm/snapshot"];
    let agent_topics: Vec<String> = ids
        .iter()
        .flat_map(|id| {
            [
                format!("/agent/{id}/estimate"),
                format!("/agent/{id}/status"),
            ]
        })
        .collect();
    let first_of = |topics: &mut dyn Iterator<Item = &str>| {
        topics
            .filter_map(|t| messages(t).first().map(tick_of))
            .max()
            .unwrap()
    };
    let first = first_of(
        &mut per_tick
            .iter()
            .copied()
            .chain(agent_topics.iter().map(String::as_str)),
    );
    // Subscribed late by a tick or two, not missing for long.
    let per_tick_first = first_of(&mut per_tick.iter().copied());
    assert!(
        first <= per_tick_first + 3,
        "agents' channels from tick {first}, the rest from {per_tick_first}"
    );
    let last = per_tick
        .iter()
        .map(|t| tick_of(messages(t).last().unwrap()))
        .min()
        .unwrap();
    assert!(last >= first + 40, "ticks {first}..={last} seen");
    let window = |topic: &str| -> BTreeMap<u64, &Value> {
        messages(topic)
            .iter()
            .map(|m| (tick_of(m), m))
            .filter(|(tick, _)| (first..=last).contains(tick))
            .collect()
    };
    let file: BTreeMap<u64, _> = recording.ticks.iter().map(|s| (s.tick, s)).collect();

    // True poses equal to the file's (both rounded to the resolution; the
    // heading goes through a rounded quaternion of the exact one).
    for (tick, m) in window("/tf") {
        let transforms = m["msg"]["transforms"].as_array().unwrap();
        let truth = &file[&tick].truth;
        assert_eq!(transforms.len(), truth.len());
        for ((t, s), id) in transforms.iter().zip(truth).zip(&ids) {
            assert_eq!(t["childFrameId"], format!("robot_{id}"), "tick {tick}");
            let p = &t["translation"];
            assert_eq!(num(&p["x"]), for_viewers(s.x), "x at tick {tick}");
            assert_eq!(num(&p["y"]), for_viewers(s.y), "y at tick {tick}");
            let z = num(&t["rotation"]["z"]);
            assert!(
                (z - (s.theta / 2.0).sin()).abs() <= POSE_RESOLUTION,
                "heading at {tick}: {z} against θ {}",
                s.theta
            );
        }
    }

    // Each agent's estimate and status exactly on the ticks it reported
    // (agent 4 is dead from 3.5 s), with its trust rows and counters.
    let mut modes = BTreeSet::new();
    let mut dead_seen = BTreeSet::new();
    for (i, id) in ids.iter().enumerate() {
        let reported: BTreeSet<u64> = (first..=last)
            .filter(|t| file[t].agents[i].is_some())
            .collect();
        if reported.len() < (first..=last).count() {
            dead_seen.insert(*id);
        }
        let estimates = window(&format!("/agent/{id}/estimate"));
        assert_eq!(
            estimates.keys().copied().collect::<BTreeSet<_>>(),
            reported,
            "/agent/{id}/estimate"
        );
        let statuses = window(&format!("/agent/{id}/status"));
        assert_eq!(
            statuses.keys().copied().collect::<BTreeSet<_>>(),
            reported,
            "/agent/{id}/status"
        );
        for (tick, m) in statuses {
            let agent = file[&tick].agents[i].as_ref().unwrap();
            let status = &m["msg"];
            assert_eq!(status["tick"], tick);
            let row = |key: &str| -> Vec<f64> {
                status[key].as_array().unwrap().iter().map(num).collect()
            };
            assert_eq!(row("trust"), agent.trust, "trust of {id} at {tick}");
            assert_eq!(row("predictability"), agent.predictability);
            assert_eq!(row("trust").len(), ids.len());
            for name in AgentCounters::NAMES {
                assert!(status["counters"][name].is_u64(), "counter {name}");
            }
            assert_eq!(status["mode"].as_str(), agent.mode.as_deref());
            if let Some(mode) = status["mode"].as_str() {
                modes.insert(mode.to_string());
            }
        }
    }

    // The events of the file's ticks in the window, as Log messages.
    let events: Vec<(u64, String, String, String)> = messages("/events")
        .iter()
        .map(|m| {
            let log = &m["msg"];
            (
                tick_of(m),
                log["level"].as_str().unwrap().to_string(),
                log["message"].as_str().unwrap().to_string(),
                log["name"].as_str().unwrap().to_string(),
            )
        })
        .filter(|(tick, ..)| (first..=last).contains(tick))
        .collect();
    let expected_events: Vec<(u64, String, String, String)> = (first..=last)
        .flat_map(|t| file[&t].events.iter())
        .map(|e| {
            let detail = e
                .detail
                .as_ref()
                .map_or(String::new(), |d| format!(" ({d})"));
            // recording/README.md's levels.
            let level = match e.kind.as_str() {
                "failed" | "lost" => "ERROR",
                "kill" | "hung" | "misbehave" => "WARNING",
                _ => "INFO",
            };
            (
                e.tick,
                level.to_string(),
                format!("{} {}{detail}", e.kind, e.id),
                e.id.to_string(),
            )
        })
        .collect();
    assert_eq!(events, expected_events);

    // Camera frames at 1 Hz, whole.
    let cam = &recording.info.scenario.camera;
    let frames = window("/camera");
    assert!(frames.len() >= 2, "{} frames", frames.len());
    for (tick, m) in frames {
        assert_eq!(tick % 20, 0, "frame of tick {tick}");
        let image = &m["msg"];
        assert_eq!(image["width"], cam.width_px);
        assert_eq!(image["height"], cam.height_px);
        assert_eq!(image["encoding"], "mono8");
        assert_eq!(
            image["data"]["bytes"],
            cam.width_px as u64 * cam.height_px as u64
        );
    }

    // The server's clock follows the run's simulated time.
    let times: Vec<u64> = report["times"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap().parse().unwrap())
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "time goes forward");
    assert!(
        times.contains(&swarm_recording::log_time_ns(last, dt)),
        "a time broadcast for tick {last}"
    );
    Live {
        modes,
        dead_seen,
        events,
    }
}
