//! The recording as an independent reader sees it: tests/read_mcap.py, on the
//! PyPI `mcap` and `mcap-protobuf-support` packages (tests/requirements.txt).
//! Python comes from `SWARM_PYTHON` (default `python3`). Missing packages
//! fail the test, with the command that installs them.

mod common;

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;
use swarm_common::snapshot::FrameView;
use swarm_recording::{POSE_RESOLUTION, RecordOptions, Recorder, for_viewers};

const TICKS: u64 = 20;
const FRAME_EVERY: u64 = 4;
const W: u32 = 40;
const H: u32 = 30;

fn run_reader(mcap: &Path) -> Value {
    let python = std::env::var("SWARM_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/read_mcap.py");
    let install = "`cargo xtask test` runs the tests with a prepared environment; \
                   or: python3 -m pip install -r recording/tests/requirements.txt";
    let out = Command::new(&python)
        .arg(&script)
        .arg(mcap)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run `{python}` (set SWARM_PYTHON to a Python 3 interpreter): {e}")
        });
    let stderr = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) => {}
        Some(3) => panic!(
            "the independent MCAP reader needs Python packages that `{python}` lacks\n\
             ({install}):\n{stderr}"
        ),
        _ => panic!("{} failed ({}):\n{stderr}", script.display(), out.status),
    }
    serde_json::from_slice(&out.stdout).expect("read_mcap.py prints JSON")
}

#[test]
fn an_independent_reader_sees_the_channels_poses_and_metadata() {
    let info = common::info(3);
    let ids = info.scenario.agent_ids();
    let dir = std::env::temp_dir().join(format!("swarm-recording-py-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Removes the scratch directory also when an assertion fails.
    struct Cleanup<'a>(&'a Path);
    impl Drop for Cleanup<'_> {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(self.0);
        }
    }
    let _cleanup = Cleanup(&dir);
    let path = dir.join("recording.mcap");
    let mut rec = Recorder::create(
        &path,
        &info,
        RecordOptions {
            frame_every: FRAME_EVERY,
            // Several chunks, so the reader has to join them.
            flush_interval: Duration::ZERO,
            keyframe_every: Some(5),
            sensors: false,
        },
    )
    .unwrap();
    let mut snaps = Vec::new();
    for tick in 0..TICKS {
        let pixels = common::frame_pixels(tick, W, H);
        if rec.wants_frame(tick) {
            rec.record_frame(&FrameView {
                tick,
                lit: ids[tick as usize % ids.len()],
                width: W,
                height: H,
                pixels: &pixels,
            })
            .unwrap();
        }
        let snap = common::snapshot(&info, tick);
        rec.record(&snap).unwrap();
        snaps.push(snap);
    }
    rec.finish().unwrap();

    let report = run_reader(&path);
    let dt_ns = 50_000_000u64;
    let tick_of = |t: &Value| {
        let t = t.as_u64().unwrap();
        assert_eq!(t % dt_ns, 0, "log time {t} is not on a tick");
        t / dt_ns
    };

    // Channels, schemas and encodings.
    let channels: BTreeMap<String, &Value> = report["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["topic"].as_str().unwrap().to_string(), c))
        .collect();
    let mut expected = vec![
        ("/tf", Some("foxglove.FrameTransforms"), "protobuf"),
        ("/scene", Some("foxglove.SceneUpdate"), "protobuf"),
        ("/events", Some("foxglove.Log"), "protobuf"),
        ("/camera", Some("foxglove.RawImage"), "protobuf"),
        ("/links", Some("swarm.Links"), "json"),
        ("/swarm/snapshot", None, "cbor"),
    ];
    let agent_topics: Vec<(String, String)> = ids
        .iter()
        .map(|id| {
            (
                format!("/agent/{id}/estimate"),
                format!("/agent/{id}/status"),
            )
        })
        .collect();
    let trust_topics: Vec<String> = ids.iter().map(|id| format!("/agent/{id}/trust")).collect();
    for (estimate, status) in &agent_topics {
        expected.push((estimate, Some("foxglove.PoseInFrame"), "protobuf"));
        expected.push((status, Some("swarm.AgentStatus"), "json"));
    }
    for trust in &trust_topics {
        expected.push((trust, Some("swarm.AgentTrust"), "json"));
    }
    assert_eq!(channels.len(), expected.len(), "{:?}", channels.keys());
    for (topic, schema, encoding) in &expected {
        let c = channels
            .get(*topic)
            .unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(c["schema_name"].as_str(), *schema, "{topic}");
        assert_eq!(c["message_encoding"], *encoding, "{topic}");
        let schema_encoding = match *encoding {
            "protobuf" => Some("protobuf"),
            "json" => Some("jsonschema"),
            _ => None,
        };
        assert_eq!(c["schema_encoding"].as_str(), schema_encoding, "{topic}");
        // The summary's statistics agree with what is in the chunks.
        assert_eq!(c["summary_message_count"], c["message_count"], "{topic}");
    }

    // Messages per tick: one per tick on the per-tick channels, estimates and
    // status only while the agent is alive, frames on decimated ticks only.
    let ticks_of = |topic: &str| -> Vec<u64> {
        let mut t: Vec<u64> = channels[topic]["log_times"]
            .as_array()
            .unwrap()
            .iter()
            .map(tick_of)
            .collect();
        t.sort();
        t
    };
    let all: Vec<u64> = (0..TICKS).collect();
    for topic in ["/tf", "/scene", "/links", "/swarm/snapshot"] {
        assert_eq!(ticks_of(topic), all, "{topic}");
    }
    let alive = |i: usize| -> Vec<u64> {
        all.iter()
            .copied()
            .filter(|&t| snaps[t as usize].agents[i].is_some())
            .collect()
    };
    for (i, (estimate, status)) in agent_topics.iter().enumerate() {
        assert_eq!(ticks_of(estimate), alive(i), "{estimate}");
        assert_eq!(ticks_of(status), alive(i), "{status}");
    }
    assert!(alive(1).len() < all.len(), "the test data has a dead agent");
    // Whole rows at each agent's keyframes: its turn every 5 ticks (tick
    // mod 5 = its index mod 5) and its first report after a gap.
    for (i, trust) in trust_topics.iter().enumerate() {
        let keyframes: Vec<u64> = alive(i)
            .into_iter()
            .filter(|&t| {
                t % 5 == i as u64 % 5 || t == 0 || snaps[t as usize - 1].agents[i].is_none()
            })
            .collect();
        assert_eq!(ticks_of(trust), keyframes, "{trust}");
    }
    let frame_ticks: Vec<u64> = all
        .iter()
        .copied()
        .filter(|t| t % FRAME_EVERY == 0)
        .collect();
    assert_eq!(ticks_of("/camera"), frame_ticks);
    let event_ticks: Vec<u64> = snaps
        .iter()
        .flat_map(|s| s.events.iter().map(|_| s.tick))
        .collect();
    assert_eq!(ticks_of("/events"), event_ticks);

    // Decoded /tf transforms are the ground truth written, world → robot.
    let truth = report["truth"].as_array().unwrap();
    assert_eq!(truth.len(), TICKS as usize);
    for msg in truth {
        let tick = tick_of(&msg["log_time"]);
        assert_eq!(msg["publish_time"], msg["log_time"]);
        let poses = msg["transforms"].as_array().unwrap();
        let want = &snaps[tick as usize].truth;
        assert_eq!(poses.len(), want.len());
        for ((p, s), id) in poses.iter().zip(want).zip(&ids) {
            assert_eq!(p["timestamp"], msg["log_time"]);
            assert_eq!(p["parent_frame_id"], "world");
            assert_eq!(p["child_frame_id"], format!("robot_{id}"));
            // Positions are rounded to the viewer resolution, exactly.
            assert_eq!(
                p["x"].as_f64().unwrap().to_bits(),
                for_viewers(s.x).to_bits(),
                "tick {tick}"
            );
            assert_eq!(
                p["y"].as_f64().unwrap().to_bits(),
                for_viewers(s.y).to_bits(),
                "tick {tick}"
            );
            assert!((p["x"].as_f64().unwrap() - s.x).abs() <= POSE_RESOLUTION / 2.0);
            assert_eq!(p["z"].as_f64().unwrap(), 0.0);
            // Heading goes through a quaternion whose components are
            // rounded: within a few times the resolution.
            let yaw = p["yaw"].as_f64().unwrap();
            let d = (yaw - s.theta + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            assert!(
                d.abs() < 4.0 * POSE_RESOLUTION,
                "tick {tick}: yaw {yaw} vs θ {}",
                s.theta
            );
        }
    }

    // Estimates decode to each agent's own EKF estimate.
    for (i, (estimate, _)) in agent_topics.iter().enumerate() {
        for msg in report["estimates"][estimate].as_array().unwrap() {
            let tick = tick_of(&msg["log_time"]) as usize;
            let want = snaps[tick].agents[i].as_ref().unwrap().estimate;
            assert_eq!(msg["pose"]["x"].as_f64().unwrap(), for_viewers(want.x));
            assert_eq!(msg["pose"]["y"].as_f64().unwrap(), for_viewers(want.y));
        }
    }

    // Status rows carry trust, hops and counters.
    let status = &report["status"][&agent_topics[2].1].as_array().unwrap()[7]["status"];
    let want = snaps[7].agents[2].as_ref().unwrap();
    let trust: Vec<f64> = serde_json::from_value(status["trust"].clone()).unwrap();
    assert_eq!(trust, want.trust);
    assert_eq!(status["hops"], want.hops);
    assert_eq!(status["counters"]["ekf_errors"], want.counters.ekf_errors);

    // Links: [from, to] pairs of the states sent.
    let links = &report["links"].as_array().unwrap()[3]["links"];
    assert_eq!(tick_of(&report["links"][3]["log_time"]), 3);
    let states: Vec<[u32; 2]> = serde_json::from_value(links["states"].clone()).unwrap();
    let want: Vec<[u32; 2]> = ids
        .iter()
        .zip(&snaps[3].agents)
        .flat_map(|(id, a)| a.as_ref().unwrap().sent_to.iter().map(move |to| [*id, *to]))
        .collect();
    assert_eq!(states, want);
    assert!(!want.is_empty());

    // Events as log lines, faults as warnings.
    let events = report["events"].as_array().unwrap();
    let lines: Vec<(&str, i64)> = events
        .iter()
        .map(|e| (e["message"].as_str().unwrap(), e["level"].as_i64().unwrap()))
        .collect();
    assert_eq!(
        lines,
        [
            ("misbehave agent 1 (forced-path)", 3),
            ("kill agent 2", 3),
            ("kill camera-localizer", 3),
            ("restart agent 2", 2),
        ]
    );

    // Frames: mono8 images with the pixels given.
    for img in report["camera"].as_array().unwrap() {
        let tick = tick_of(&img["log_time"]);
        assert_eq!(img["encoding"], "mono8");
        assert_eq!(
            (img["width"].as_u64(), img["height"].as_u64()),
            (Some(40), Some(30))
        );
        assert_eq!(img["step"], W);
        let pixels = common::frame_pixels(tick, W, H);
        assert_eq!(img["data_len"], pixels.len());
        let sum: u64 = pixels.iter().map(|&p| p as u64).sum();
        assert_eq!(img["data_sum"], sum);
    }

    // Metadata: the run and the scenario, reproducible from the file alone.
    let meta = &report["metadata"]["swarm"];
    assert_eq!(meta["run_id"], "test-run");
    assert_eq!(meta["mode"], "sim");
    assert_eq!(meta["format"], "5");
    assert_eq!(meta["agent_ids"], "[1,2,3]");
    let scenario: swarm_common::scenario::Scenario =
        toml::from_str(meta["scenario_toml"].as_str().unwrap()).unwrap();
    assert_eq!(scenario, info.scenario);
    let run_info: swarm_common::snapshot::RunInfo =
        serde_json::from_str(meta["run_info_json"].as_str().unwrap()).unwrap();
    assert_eq!(run_info, info);

    // Zstd chunks, CRCs checked by the linear pass.
    assert!(report["statistics"]["chunk_count"].as_u64().unwrap() > 1);
    assert!(report["records"]["DataEnd"].as_u64() == Some(1));
    assert!(
        report["header"]["library"]
            .as_str()
            .unwrap()
            .starts_with("swarm-recording")
    );
}
