//! What a run leaves for people to look at: `recording.mcap` (checked with an
//! independent reader, recording/tests/read_mcap.py on the PyPI `mcap`
//! packages), the report's plots, and reproduction from a recording.

use launcher::sim::{self, SimOptions};
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use swarm_common::RobotState;
use swarm_common::scenario::{Event, EventKind, Scenario};
use swarm_recording::{POSE_RESOLUTION, for_viewers};
use swarm_tests::{Scratch, summary, swarm, unique_run_id};

fn ok(o: std::process::Output) {
    assert!(
        o.status.success(),
        "swarm failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// recording/tests/read_mcap.py's JSON report of `mcap`.
fn python_report(mcap: &Path) -> Value {
    let python = std::env::var("SWARM_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../recording/tests/read_mcap.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(mcap)
        .output()
        .unwrap_or_else(|e| panic!("cannot run `{python}` (set SWARM_PYTHON): {e}"));
    assert!(
        out.status.success(),
        "{} failed ({}); `cargo xtask test` runs the tests with its packages \
         installed (or: `python3 -m pip install -r recording/tests/requirements.txt`):\n{}",
        script.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read_mcap.py prints JSON")
}

fn channel<'a>(report: &'a Value, topic: &str) -> &'a Value {
    report["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["topic"] == topic)
        .unwrap_or_else(|| panic!("no channel {topic}"))
}

#[test]
fn an_independent_reader_sees_the_true_poses_of_a_sim_run() {
    let dir = Scratch::new("rec-python");
    ok(swarm(&[
        "sim",
        "--quiet",
        "--duration",
        "5",
        "--kill",
        "3@2",
        "--restart",
        "3@3",
        "--out",
        dir.path().to_str().unwrap(),
    ]));
    let report = python_report(&dir.join("recording.mcap"));

    let mut scenario = Scenario::thesis_fig56();
    scenario.duration = 5.0;
    scenario.events = vec![
        Event::parse_flag(EventKind::Kill, "3@2").unwrap(),
        Event::parse_flag(EventKind::Restart, "3@3").unwrap(),
    ];
    let ticks = scenario.ticks() as usize;
    let ids = scenario.agent_ids();
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/scene", "foxglove.SceneUpdate"),
        ("/events", "foxglove.Log"),
        ("/camera", "foxglove.RawImage"),
    ] {
        assert_eq!(channel(&report, topic)["schema_name"], schema, "{topic}");
        assert_eq!(channel(&report, topic)["message_encoding"], "protobuf");
    }
    for id in &ids {
        // Agent 3 is dead for the second between its kill and its restart.
        let alive_ticks = if *id == 3 { ticks - 20 } else { ticks };
        let estimate = channel(&report, &format!("/agent/{id}/estimate"));
        assert_eq!(estimate["schema_name"], "foxglove.PoseInFrame");
        assert_eq!(estimate["message_count"], alive_ticks, "agent {id}");
        let status = channel(&report, &format!("/agent/{id}/status"));
        assert_eq!(status["message_count"], alive_ticks, "agent {id}");
    }
    let events: Vec<(&str, u64)> = report["events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["message"].as_str().unwrap(),
                e["log_time"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(events.len(), 3, "kill, restart, rejoin: {events:?}");
    assert!(
        events[0].0.contains("kill") && events[0].1 == 2_000_000_000,
        "{events:?}"
    );
    assert!(
        events[1].0.contains("restart") && events[1].1 == 3_000_000_000,
        "{events:?}"
    );
    assert!(events[2].0.contains("rejoin"), "{events:?}");
    assert_eq!(channel(&report, "/tf")["message_count"], ticks);
    assert_eq!(
        channel(&report, "/camera")["message_count"],
        ticks / 20,
        "one camera frame a second"
    );
    let camera = &report["camera"][0];
    assert_eq!(
        (camera["width"].as_u64(), camera["height"].as_u64()),
        (Some(640), Some(480))
    );
    assert_eq!(camera["encoding"], "mono8");

    // The truth at the start of tick k is the state after step k − 1.
    let trace = sim::run(
        &scenario,
        SimOptions {
            trace: true,
            ..Default::default()
        },
        |_, _| {},
    )
    .trace
    .unwrap();
    let starts: Vec<RobotState> = scenario
        .robots
        .iter()
        .map(|r| RobotState::at_rest(r.start[0], r.start[1], r.start[2]))
        .collect();
    let truth = report["truth"].as_array().unwrap();
    assert_eq!(truth.len(), ticks);
    for (k, msg) in truth.iter().enumerate() {
        let expected = if k == 0 { &starts } else { &trace.truth[k - 1] };
        for (i, pose) in msg["transforms"].as_array().unwrap().iter().enumerate() {
            assert_eq!(
                pose["timestamp"],
                (k as u64) * 50_000_000,
                "sim time stamps"
            );
            assert_eq!(
                pose["x"].as_f64(),
                Some(for_viewers(expected[i].x)),
                "tick {k} robot {i}"
            );
            assert_eq!(
                pose["y"].as_f64(),
                Some(for_viewers(expected[i].y)),
                "tick {k} robot {i}"
            );
            let yaw_error =
                swarm_common::angle::wrap(pose["yaw"].as_f64().unwrap() - expected[i].theta);
            // The quaternion's components are rounded for viewers.
            assert!(
                yaw_error.abs() < 4.0 * POSE_RESOLUTION,
                "tick {k} robot {i} yaw off by {yaw_error}"
            );
        }
    }
    let scenario_toml = report["metadata"]["swarm"]["scenario_toml"]
        .as_str()
        .expect("the scenario is in the metadata");
    let recorded = Scenario::from_toml_str(scenario_toml, Path::new("metadata")).unwrap();
    assert_eq!(recorded, scenario);
}

/// Checks a PNG's signature and size and that it is more than a blank.
fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((width, height), (1200, 800), "{}", path.display());
    assert!(
        bytes.len() > 20_000,
        "{} is {} bytes",
        path.display(),
        bytes.len()
    );
}

const FIGURES: [&str; 6] = [
    "trajectories",
    "trust-in-misbehaving",
    "trust-honest",
    "min-distance",
    "links",
    "ekf-error",
];

#[test]
fn the_report_is_written_and_regenerated_from_the_recording() {
    let dir = Scratch::new("rec-report");
    ok(swarm(&[
        "sim",
        "--quiet",
        "--duration",
        "6",
        "--out",
        dir.path().to_str().unwrap(),
    ]));
    let report = dir.join("report");
    for name in FIGURES {
        assert_png(&report.join(format!("{name}.png")));
        let svg = std::fs::read_to_string(report.join(format!("{name}.svg"))).unwrap();
        assert!(svg.trim_start().starts_with("<svg"), "{name}.svg");
        assert!(svg.contains("<text"), "{name}.svg has text");
        let x_label = if name == "trajectories" {
            "x (m)"
        } else {
            "time (s)"
        };
        assert!(svg.contains(x_label), "{name}.svg is labelled {x_label}");
        assert!(svg.trim_end().ends_with("</svg>"), "{name}.svg is complete");
    }
    std::fs::remove_dir_all(&report).unwrap();
    let o = swarm(&["report", dir.path().to_str().unwrap()]);
    ok(o.clone());
    assert!(String::from_utf8_lossy(&o.stdout).contains("12 files"));
    for name in FIGURES {
        assert_png(&report.join(format!("{name}.png")));
    }

    let o = swarm(&["report", dir.join("missing").to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing"));
}

#[test]
fn a_recording_reproduces_its_run() {
    let [first, again, from_toml, lockstep] =
        ["rec-a", "rec-b", "rec-c", "rec-d"].map(Scratch::new);
    ok(swarm(&[
        "sim",
        "--quiet",
        "--seed",
        "3",
        "--duration",
        "5",
        "--misbehave",
        "2=liar@1",
        "--kill",
        "4@2",
        "--restart",
        "4@3",
        "--no-trust",
        "--out",
        first.path().to_str().unwrap(),
    ]));
    let recording = first.join("recording.mcap");
    ok(swarm(&[
        "sim",
        "--quiet",
        "--from",
        recording.to_str().unwrap(),
        "--out",
        again.path().to_str().unwrap(),
    ]));
    ok(swarm(&[
        "sim",
        "--quiet",
        "--scenario",
        first.join("scenario.toml").to_str().unwrap(),
        "--out",
        from_toml.path().to_str().unwrap(),
    ]));
    let run_id = unique_run_id("rec-from");
    ok(swarm(&[
        "run",
        "--quiet",
        "--run-id",
        &run_id,
        "--from",
        recording.to_str().unwrap(),
        "--out",
        lockstep.path().to_str().unwrap(),
    ]));
    let sha = |d: &Scratch| summary(d.path()).ground_truth_sha256;
    assert_eq!(sha(&again), sha(&first), "--from the recording");
    assert_eq!(sha(&from_toml), sha(&first), "--scenario DIR/scenario.toml");
    assert_eq!(
        sha(&lockstep),
        sha(&first),
        "swarm run --from the recording"
    );
    assert!(!summary(again.path()).trust_enabled);

    let o = swarm(&[
        "sim",
        "--from",
        first.join("summary.json").to_str().unwrap(),
    ]);
    assert!(!o.status.success(), "a JSON file is not a recording");
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an MCAP file"));
}

/// `flags` (with `--quiet` and `--out`) as a `swarm sim` and as a
/// lockstep `swarm run`; their run directories.
fn sim_and_lockstep(name: &str, flags: &[&str]) -> [Scratch; 2] {
    let dirs = [format!("{name}-sim"), format!("{name}-run")].map(|d| Scratch::new(&d));
    let [sim_dir, run_dir] = &dirs;
    let mut args = vec!["sim", "--quiet", "--out", sim_dir.path().to_str().unwrap()];
    args.extend(flags);
    ok(swarm(&args));
    let run_id = unique_run_id(name);
    let mut args = vec![
        "run",
        "--quiet",
        "--run-id",
        &run_id,
        "--out",
        run_dir.path().to_str().unwrap(),
    ];
    args.extend(flags);
    ok(swarm(&args));
    dirs
}

#[test]
fn a_lockstep_recording_equals_the_sim_recording_tick_for_tick() {
    let flags = ["--duration", "4", "--kill", "3@1", "--restart", "3@2"];
    let [sim_dir, run_dir] = sim_and_lockstep("rec-eq", &flags);
    let sim = swarm_recording::read(&sim_dir.join("recording.mcap")).unwrap();
    let run = swarm_recording::read(&run_dir.join("recording.mcap")).unwrap();
    assert!(sim.complete && run.complete);
    assert_eq!(run.info.mode, swarm_common::snapshot::RunMode::Lockstep);
    assert_eq!(run.info.scenario, sim.info.scenario);
    assert_eq!(run.ticks.len(), sim.ticks.len());
    for (r, s) in run.ticks.iter().zip(&sim.ticks) {
        // Every agent's whole view (trust, predictability, peer estimates,
        // links, counters) crosses the wire bit for bit.
        assert_eq!(r, s, "tick {}", s.tick);
    }
    let dead = &sim.ticks[25];
    assert!(
        dead.agents[2].is_none(),
        "agent 3 is dead between 1 s and 2 s"
    );
}

/// `--record-sensors`: what every agent was given (sensor packet, camera
/// fix) is on `/agent/ID/sensors`, the same in `swarm sim` and lockstep
/// `swarm run` (with a kill and a restart), and it is exactly what the EKF
/// saw: an agent fed only those packets and fixes, tick by tick, ends every
/// tick on the recorded estimate, bit for bit.
#[test]
fn the_recorded_sensors_are_what_each_ekf_saw() {
    // Back at tick 43: robot 3 was lit in frame 42, whose fix its new
    // process cannot have.
    let flags = [
        "--record-sensors",
        "--duration",
        "4",
        "--kill",
        "3@1",
        "--restart",
        "3@2.15",
    ];
    let [sim_dir, run_dir] = sim_and_lockstep("sensors", &flags);
    let sim_sensors = swarm_recording::read_sensors(&sim_dir.join("recording.mcap")).unwrap();
    let run_sensors = swarm_recording::read_sensors(&run_dir.join("recording.mcap")).unwrap();
    // Five robots for 80 ticks, robot 3 dead for 23 of them.
    assert_eq!(sim_sensors.len(), 5 * 80 - 23);
    assert_eq!(run_sensors, sim_sensors);
    let robot_3 = |tick: u64| {
        sim_sensors
            .iter()
            .find(|s| s.packet.robot == 3 && s.packet.tick == tick)
    };
    // Lit in every fifth frame (2, 7, ...): its fixes come a tick later ...
    assert_eq!(robot_3(13).and_then(|s| s.fix).map(|f| f.tick), Some(12));
    // ... but not the one of the frame before it came back.
    assert!(robot_3(42).is_none());
    assert_eq!(robot_3(43).map(|s| s.fix), Some(None));

    // Replay every robot but the restarted one (which resumed from its
    // checkpoint).
    let file = sim_dir.join("recording.mcap");
    let recording = swarm_recording::read(&file).unwrap();
    let sensors = sim_sensors;
    let scenario = &recording.info.scenario;
    let ids = scenario.agent_ids();
    let mut detections = 0;
    for (i, &id) in ids.iter().enumerate().filter(|&(_, &id)| id != 3) {
        let (mut fixes, mut steps) = (0, 0);
        let config = agent::node::AgentConfig::from_scenario(scenario, id).unwrap();
        let mut replayed = agent::node::Agent::new(config);
        let mine = sensors.iter().filter(|s| s.packet.robot == id);
        for (sample, tick) in mine.zip(&recording.ticks) {
            assert_eq!(sample.packet.tick, tick.tick);
            steps += 1;
            fixes += usize::from(sample.fix.is_some());
            detections += sample.packet.proximity.detections().len();
            replayed.step(&agent::node::AgentInput {
                tick: sample.packet.tick,
                sensors: sample.packet,
                fix: sample.fix,
                states: &[],
                requests: &[],
            });
            // The replayed estimate, rounded as the snapshot rounds it.
            let recorded = tick.agents[i].as_ref().unwrap().estimate;
            let bits = |s: RobotState| [s.x, s.y, s.theta, s.v, s.omega].map(f64::to_bits);
            assert_eq!(
                bits(swarm_recording::recorded_state(&replayed.estimate())),
                bits(recorded),
                "robot {id}, tick {}",
                sample.packet.tick
            );
        }
        assert_eq!(steps, recording.ticks.len(), "robot {id}");
        // Lit in every fifth frame: fixes were among what it replayed.
        assert!(fixes >= 10, "robot {id}: {fixes} fixes");
    }
    // Robots near each other sensed each other.
    assert!(detections > 0);
}
