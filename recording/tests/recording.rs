mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;
use swarm_common::scenario::Scenario;
use swarm_common::snapshot::{FrameView, RunInfo, TickSnapshot};
use swarm_recording::{POSE_RESOLUTION, RecordOptions, Recorder, RecordingError, read, read_info};

const TICKS: u64 = 12;
const W: u32 = 32;
const H: u32 = 24;

/// A scratch file, removed (with its directory, once empty) when dropped,
/// also when the test fails.
struct TmpFile(PathBuf);

impl std::ops::Deref for TmpFile {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TmpFile {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TmpFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
        if let Some(dir) = self.0.parent() {
            let _ = std::fs::remove_dir(dir); // only succeeds once empty
        }
    }
}

fn tmp(name: &str) -> TmpFile {
    let dir = std::env::temp_dir().join(format!("swarm-recording-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    TmpFile(dir.join(name))
}

/// Writes `ticks` ticks (with a frame offered on every tick) and returns
/// the recorder unfinished, with the snapshots as the file holds them
/// (robot states rounded).
fn write_ticks(
    path: &Path,
    info: &RunInfo,
    options: RecordOptions,
    ticks: std::ops::Range<u64>,
    recorder: Option<Recorder>,
) -> (Recorder, Vec<TickSnapshot>) {
    let mut rec = recorder.unwrap_or_else(|| Recorder::create(path, info, options).unwrap());
    let mut snaps = Vec::new();
    for tick in ticks {
        let pixels = common::frame_pixels(tick, W, H);
        rec.record_frame(&FrameView {
            tick,
            lit: 1,
            width: W,
            height: H,
            pixels: &pixels,
        })
        .unwrap();
        let snap = common::snapshot(info, tick);
        rec.record(&snap).unwrap();
        snaps.push(swarm_recording::as_recorded(&snap));
    }
    (rec, snaps)
}

/// Every tick a keyframe, so what is read back is what was written, peer
/// estimates included (`rows_are_rebuilt_exactly_between_keyframes` tests
/// the others).
fn options(frame_every: u64) -> RecordOptions {
    RecordOptions {
        frame_every,
        flush_interval: Duration::from_secs(3600),
        keyframe_every: Some(1),
        sensors: false,
    }
}

/// (topic, log time) of every message, in file order.
fn messages(path: &Path) -> Vec<(String, u64)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time)
        })
        .collect()
}

fn swarm_metadata(path: &Path) -> BTreeMap<String, String> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("summary");
    let index = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "swarm")
        .expect("swarm metadata index");
    mcap::read::metadata(&bytes, index).unwrap().metadata
}

#[test]
fn read_gives_back_exactly_what_was_written() {
    let info = common::info(3);
    let path = tmp("roundtrip.mcap");
    let (rec, snaps) = write_ticks(&path, &info, options(4), 0..TICKS, None);
    rec.finish().unwrap();

    let back = read(&path).unwrap();
    assert!(back.complete);
    assert_eq!(back.info, info);
    assert_eq!(back.ticks, snaps);
    // PartialEq cannot see the sign of zero; the bits must survive too.
    let bits = |s: &[TickSnapshot]| -> Vec<u64> {
        s.iter()
            .flat_map(|t| {
                t.truth
                    .iter()
                    .flat_map(|r| [r.v.to_bits(), r.omega.to_bits()])
            })
            .collect()
    };
    assert_eq!(bits(&back.ticks), bits(&snaps));
    assert!(back.ticks[0].truth[0].v.is_sign_negative());
    assert_eq!(read_info(&path).unwrap(), info);

    // The states were rounded to the resolution, no further.
    let exact: Vec<TickSnapshot> = (0..TICKS).map(|t| common::snapshot(&info, t)).collect();
    let states = |s: &TickSnapshot| {
        let mut all = s.truth.clone();
        for a in s.agents.iter().flatten() {
            all.push(a.estimate);
            all.extend(&a.peer_estimates);
        }
        all.into_iter()
            .flat_map(|r| [r.x, r.y, r.theta, r.v, r.omega])
            .collect::<Vec<f64>>()
    };
    let mut rounded = 0;
    for (b, w) in back.ticks.iter().zip(&exact) {
        for (b, w) in states(b).into_iter().zip(states(w)) {
            assert!((b - w).abs() <= POSE_RESOLUTION / 2.0, "{b} for {w}");
            assert_eq!(b / POSE_RESOLUTION, (b / POSE_RESOLUTION).round(), "{b}");
            rounded += usize::from(b != w);
        }
    }
    assert!(rounded > 0, "the test data has states off the resolution");

    // The TOML and JSON in the metadata each reproduce the scenario.
    let meta = swarm_metadata(&path);
    let from_toml: Scenario = toml::from_str(&meta["scenario_toml"]).unwrap();
    assert_eq!(from_toml, info.scenario);
    assert_eq!(meta["format"], "5");
    assert_eq!(meta["run_id"], "test-run");
    assert_eq!(meta["agent_ids"], "[1,2,3]");
}

/// Writes `snaps` as a file of an earlier `format`, each snapshot encoded
/// by `encode` on the one channel those formats had.
fn write_old_format(
    path: &Path,
    info: &RunInfo,
    format: &str,
    snaps: &[TickSnapshot],
    encode: impl Fn(&TickSnapshot) -> Vec<u8>,
) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: "swarm".into(),
        metadata: BTreeMap::from([
            ("format".into(), format.into()),
            ("run_info_json".into(), serde_json::to_string(info).unwrap()),
        ]),
    })
    .unwrap();
    let channel = w
        .add_channel(0, "/swarm/snapshot", "cbor", &BTreeMap::new())
        .unwrap();
    for snap in snaps {
        let time = swarm_recording::log_time_ns(snap.tick, info.scenario.dt);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: snap.tick as u32,
            log_time: time,
            publish_time: time,
        };
        w.write_to_known_channel(&header, &encode(snap)).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn format_1_files_still_read() {
    // Format 1 stored the snapshot as plain serde → CBOR of the shared type;
    // build such a file by hand, as the writer of then did.
    let info = common::info(3);
    let snaps: Vec<TickSnapshot> = (0..TICKS).map(|t| common::snapshot(&info, t)).collect();
    let path = tmp("format1.mcap");
    write_old_format(&path, &info, "1", &snaps, |snap| {
        let mut data = Vec::new();
        ciborium::into_writer(snap, &mut data).unwrap();
        data
    });

    let back = read(&path).unwrap();
    assert!(back.complete);
    assert_eq!(back.info, info);
    assert_eq!(back.ticks, snaps);
}

#[test]
fn frames_are_kept_on_decimated_ticks_only() {
    let info = common::info(3);
    let path = tmp("frames.mcap");
    let rec = Recorder::create(&path, &info, options(5)).unwrap();
    assert_eq!(
        (0..12).filter(|&t| rec.wants_frame(t)).collect::<Vec<_>>(),
        [0, 5, 10]
    );
    let (rec, _) = write_ticks(&path, &info, options(5), 0..TICKS, Some(rec));
    rec.finish().unwrap();
    let dt_ns = 50_000_000;
    let camera: Vec<u64> = messages(&path)
        .into_iter()
        .filter(|(topic, _)| topic == "/camera")
        .map(|(_, t)| t / dt_ns)
        .collect();
    assert_eq!(camera, [0, 5, 10]);

    let no_frames = tmp("no-frames.mcap");
    let none = Recorder::create(&no_frames, &info, options(0)).unwrap();
    assert!(!(0..100).any(|t| none.wants_frame(t)));
}

#[test]
fn bad_inputs_are_refused_with_a_reason() {
    let info = common::info(3);
    let path = tmp("bad-input.mcap");
    let mut rec = Recorder::create(&path, &info, options(1)).unwrap();
    let err = rec
        .record_frame(&FrameView {
            tick: 0,
            lit: 1,
            width: W,
            height: H,
            pixels: &[0; 10],
        })
        .unwrap_err();
    assert!(
        err.to_string()
            .contains("32x24 mono8 (768 bytes) but has 10 bytes"),
        "{err}"
    );
    let mut snap = common::snapshot(&info, 0);
    snap.truth.pop();
    let err = rec.record(&snap).unwrap_err();
    assert!(
        err.to_string().contains("has 2 truths and 3 agents"),
        "{err}"
    );
}

#[test]
fn a_crash_keeps_everything_up_to_the_last_flush() {
    let info = common::info(3);
    let path = tmp("crash.mcap");
    let (mut rec, snaps) = write_ticks(&path, &info, options(4), 0..6, None);
    rec.flush().unwrap();
    let (rec, _) = write_ticks(&path, &info, options(4), 6..TICKS, Some(rec));
    // A crash: no drop, no finish; the ticks after the flush are lost.
    std::mem::forget(rec);

    let back = read(&path).unwrap();
    assert!(!back.complete);
    assert_eq!(back.info, info);
    assert_eq!(back.ticks, snaps);
    assert_eq!(read_info(&path).unwrap(), info);
}

#[test]
fn the_flush_interval_bounds_what_a_crash_loses() {
    let info = common::info(2);
    let path = tmp("flush-every-tick.mcap");
    let every_tick = RecordOptions {
        frame_every: 3,
        flush_interval: Duration::ZERO,
        keyframe_every: Some(1),
        sensors: false,
    };
    let (rec, snaps) = write_ticks(&path, &info, every_tick, 0..TICKS, None);
    std::mem::forget(rec);
    let back = read(&path).unwrap();
    assert!(!back.complete);
    assert_eq!(back.ticks, snaps);
}

#[test]
fn a_recorder_dropped_without_finish_still_closes_the_file() {
    let info = common::info(3);
    let path = tmp("dropped.mcap");
    let (rec, snaps) = write_ticks(&path, &info, options(4), 0..TICKS, None);
    drop(rec);
    let back = read(&path).unwrap();
    assert!(back.complete);
    assert_eq!(back.ticks, snaps);
}

#[test]
fn a_file_cut_anywhere_reads_as_a_prefix_or_fails_clearly() {
    let info = common::info(2);
    let path = tmp("whole.mcap");
    let every_tick = RecordOptions {
        frame_every: 3,
        flush_interval: Duration::ZERO,
        keyframe_every: Some(1),
        sensors: false,
    };
    let (rec, snaps) = write_ticks(&path, &info, every_tick, 0..TICKS, None);
    rec.finish().unwrap();
    let whole = std::fs::read(&path).unwrap();
    let cut_path = tmp("cut.mcap");
    let mut prefixes_seen = std::collections::BTreeSet::new();
    for len in (0..whole.len()).step_by(97) {
        std::fs::write(&cut_path, &whole[..len]).unwrap();
        match read(&cut_path) {
            Ok(back) => {
                assert!(!back.complete, "cut at {len}");
                assert_eq!(back.info, info);
                assert_eq!(back.ticks[..], snaps[..back.ticks.len()], "cut at {len}");
                prefixes_seen.insert(back.ticks.len());
            }
            Err(RecordingError::NotMcap { .. } | RecordingError::NoMetadata { .. }) => {
                // Only before the metadata is on disk.
                assert!(len < 4096, "cut at {len} of {}", whole.len());
            }
            Err(e) => panic!("cut at {len}: {e}"),
        }
    }
    // The last bytes matter too: a file a byte or a few short (its footer
    // there, the closing magic not) is not complete.
    for short in 1..=16 {
        std::fs::write(&cut_path, &whole[..whole.len() - short]).unwrap();
        let back = read(&cut_path).unwrap();
        assert!(!back.complete, "{short} bytes short");
        assert_eq!(back.ticks, snaps, "{short} bytes short");
    }
    // Cuts land in many places: the prefix grows with the cut.
    assert!(prefixes_seen.len() > 5, "{prefixes_seen:?}");
    assert!(prefixes_seen.contains(&snaps.len()));
}

#[test]
fn wrong_files_are_named_and_explained() {
    let text = tmp("not-mcap.txt");
    std::fs::write(&text, "tick,x,y\n").unwrap();
    let err = read(&text).unwrap_err().to_string();
    assert!(err.contains("not-mcap.txt"), "{err}");
    assert!(err.contains("not an MCAP file"), "{err}");
    let err = read_info(&text).unwrap_err().to_string();
    assert!(err.contains("not an MCAP file"), "{err}");

    let missing = tmp("missing.mcap");
    let err = read(&missing).unwrap_err().to_string();
    assert!(err.contains("missing.mcap: cannot read"), "{err}");

    // A valid MCAP file from some other program.
    let other = tmp("other.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&other).unwrap(),
    ))
    .unwrap();
    w.finish().unwrap();
    drop(w);
    let err = read(&other).unwrap_err().to_string();
    assert!(err.contains("other.mcap"), "{err}");
    assert!(err.contains("no swarm metadata"), "{err}");
    let err = read_info(&other).unwrap_err().to_string();
    assert!(err.contains("no swarm metadata"), "{err}");
}

#[test]
fn damage_inside_a_complete_file_is_an_error() {
    let info = common::info(2);
    let path = tmp("damaged.mcap");
    let (rec, _) = write_ticks(&path, &info, options(3), 0..TICKS, None);
    rec.finish().unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunk = summary.chunk_indexes.last().unwrap();
    // Middle of the chunk's compressed records: its CRC no longer holds.
    let at = (chunk.chunk_start_offset + chunk.chunk_length / 2) as usize;
    bytes[at] ^= 0x55;
    std::fs::write(&path, &bytes).unwrap();
    let err = read(&path).unwrap_err();
    assert!(matches!(err, RecordingError::Corrupt { .. }), "{err}");
    assert!(
        err.to_string().contains("damaged.mcap: corrupt MCAP data"),
        "{err}"
    );
}

/// Whether `value` fits `schema`, in the subset of JSON Schema the JSON
/// channels' derived schemas use; an object may hold only the properties
/// its schema lists (so every field is described). The reason if not.
fn check_schema(
    value: &serde_json::Value,
    schema: &serde_json::Value,
    at: &str,
) -> Result<(), String> {
    use serde_json::Value;
    let types: Vec<&str> = match &schema["type"] {
        Value::String(t) => vec![t.as_str()],
        Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
        _ => return Err(format!("{at}: the schema gives no type")),
    };
    let fits = |t: &str| match t {
        "object" => value.is_object(),
        "array" => value.is_array(),
        "integer" => value.is_u64() || value.is_i64(),
        "number" => value.is_number(),
        "string" => value.is_string(),
        "null" => value.is_null(),
        _ => false,
    };
    if !types.iter().any(|t| fits(t)) {
        return Err(format!("{at}: {value} is not {types:?}"));
    }
    if let Some(min) = schema["minimum"].as_f64() {
        if value.as_f64().is_some_and(|v| v < min) {
            return Err(format!("{at}: {value} < {min}"));
        }
    }
    if let Value::Object(fields) = value {
        let properties = schema["properties"]
            .as_object()
            .cloned()
            .unwrap_or_default();
        for required in schema["required"].as_array().into_iter().flatten() {
            let name = required.as_str().unwrap();
            if !fields.contains_key(name) {
                return Err(format!("{at}: {name} is required but missing"));
            }
        }
        for (name, field) in fields {
            let Some(sub) = properties.get(name) else {
                return Err(format!("{at}: {name} is not in the schema"));
            };
            check_schema(field, sub, &format!("{at}.{name}"))?;
        }
    }
    if let Value::Array(items) = value {
        if let Some(n) = schema["minItems"].as_u64() {
            if (items.len() as u64) < n {
                return Err(format!("{at}: fewer than {n} items"));
            }
        }
        if let Some(n) = schema["maxItems"].as_u64() {
            if items.len() as u64 > n {
                return Err(format!("{at}: more than {n} items"));
            }
        }
        for (i, item) in items.iter().enumerate() {
            let sub = match schema["prefixItems"].get(i) {
                Some(sub) => sub,
                None => &schema["items"],
            };
            check_schema(item, sub, &format!("{at}[{i}]"))?;
        }
    }
    Ok(())
}

#[test]
fn every_json_message_fits_the_schema_its_channel_declares() {
    let info = common::info(4);
    let path = tmp("schemas.mcap");
    let (rec, _) = write_ticks(&path, &info, options(4), 0..TICKS, None);
    rec.finish().unwrap();
    let bytes = std::fs::read(&*path).unwrap();
    let mut checked = BTreeMap::<String, usize>::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        if message.channel.message_encoding != "json" {
            continue;
        }
        let schema = message
            .channel
            .schema
            .as_ref()
            .expect("a JSON channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        let schema: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        let value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        let topic = &message.channel.topic;
        if let Err(why) = check_schema(&value, &schema, topic) {
            panic!("tick {}: {why}", message.sequence);
        }
        *checked.entry(topic.clone()).or_default() += 1;
    }
    // Every JSON channel, the dead agent's status on fewer ticks.
    assert_eq!(checked["/links"], TICKS as usize);
    for id in info.scenario.agent_ids() {
        assert!(checked[&format!("/agent/{id}/status")] >= TICKS as usize - 3);
    }
}

/// The ticks at which agent index `i` of `ticks` wrote a keyframe: those
/// whose read-back snapshot has peer estimates.
fn keyframe_ticks(ticks: &[TickSnapshot], i: usize) -> Vec<u64> {
    ticks
        .iter()
        .filter(|t| {
            t.agents[i]
                .as_ref()
                .is_some_and(|a| !a.peer_estimates.is_empty())
        })
        .map(|t| t.tick)
        .collect()
}

#[test]
fn rows_are_rebuilt_exactly_between_keyframes() {
    let info = common::info(3);
    let path = tmp("keyframes.mcap");
    let options = RecordOptions {
        keyframe_every: Some(4),
        ..options(0)
    };
    let (rec, snaps) = write_ticks(&path, &info, options, 0..TICKS, None);
    rec.finish().unwrap();
    let back = read(&path).unwrap();
    assert_eq!(back.ticks.len(), snaps.len());
    let bits = |row: &[f64]| row.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for (b, w) in back.ticks.iter().zip(&snaps) {
        assert_eq!(
            (&b.truth, &b.events, &b.contacts),
            (&w.truth, &w.events, &w.contacts)
        );
        let tick = w.tick;
        for (i, (b, w)) in b.agents.iter().zip(&w.agents).enumerate() {
            let (Some(b), Some(w)) = (b, w) else {
                assert_eq!(b.is_none(), w.is_none());
                continue;
            };
            // The synthetic trust changes every entry every tick: all of it
            // travels as changes between keyframes, bit for bit.
            assert_eq!(bits(&b.trust), bits(&w.trust), "tick {tick} agent {i}");
            assert_eq!(bits(&b.predictability), bits(&w.predictability));
            assert_eq!(
                (&b.mode, &b.estimate, b.hops),
                (&w.mode, &w.estimate, w.hops)
            );
            assert_eq!(
                (&b.asked, &b.sent_to, &b.counters),
                (&w.asked, &w.sent_to, &w.counters)
            );
            if !b.peer_estimates.is_empty() {
                assert_eq!(b.peer_estimates, w.peer_estimates);
            }
        }
    }
    // Each agent's turn (tick mod 4 = index mod 4) and its first report;
    // agent 2 (index 1), dead on ticks 5..8, again at its return (8, also
    // its restart event).
    assert_eq!(keyframe_ticks(&back.ticks, 0), [0, 4, 8]);
    assert_eq!(keyframe_ticks(&back.ticks, 1), [0, 1, 8, 9]);
    assert_eq!(keyframe_ticks(&back.ticks, 2), [0, 2, 6, 10]);
    let topics = messages(&path);
    let trust_ticks = |id: u32| -> Vec<u64> {
        let topic = format!("/agent/{id}/trust");
        topics
            .iter()
            .filter(|(t, _)| *t == topic)
            .map(|(_, ns)| ns / 50_000_000)
            .collect()
    };
    assert_eq!(trust_ticks(1), [0, 4, 8], "/agent/ID/trust at keyframes");
    assert_eq!(trust_ticks(2), [0, 1, 8, 9]);
}

/// A run whose trust rows change in one entry a tick and whose
/// predictability rows do not change (as in a settled swarm).
fn sparse_snapshot(info: &RunInfo, tick: u64) -> TickSnapshot {
    let mut snap = common::snapshot(info, tick);
    let n = snap.agents.len();
    for agent in snap.agents.iter_mut().flatten() {
        for (j, t) in agent.trust.iter_mut().enumerate() {
            *t = if j == tick as usize % n {
                0.5 - tick as f64 * 1e-3
            } else {
                1.0
            };
        }
        agent.predictability.fill(-1.0);
    }
    snap
}

#[test]
fn the_snapshot_grows_with_the_changes_not_the_rows() {
    let n = 30;
    let info = common::info(n);
    let ticks: Vec<TickSnapshot> = (0..40).map(|t| sparse_snapshot(&info, t)).collect();
    let snapshot_bytes = |keyframe_every: u64| {
        let path = tmp(&format!("sparse-{keyframe_every}.mcap"));
        let mut rec = Recorder::create(
            &path,
            &info,
            RecordOptions {
                keyframe_every: Some(keyframe_every),
                ..options(0)
            },
        )
        .unwrap();
        for snap in &ticks {
            rec.record(snap).unwrap();
        }
        rec.finish().unwrap();
        let back = read(&path).unwrap();
        for (b, w) in back.ticks.iter().zip(&ticks) {
            for (b, w) in b.agents.iter().zip(&w.agents) {
                if let (Some(b), Some(w)) = (b, w) {
                    assert_eq!((&b.trust, &b.predictability), (&w.trust, &w.predictability));
                }
            }
        }
        let bytes = std::fs::read(&*path).unwrap();
        let mut per_topic = BTreeMap::<String, (usize, usize)>::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let entry = per_topic.entry(m.channel.topic.clone()).or_default();
            entry.0 += 1;
            // Every status leaves the rows out above 20 robots.
            if m.channel.topic.ends_with("/status") {
                let status: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert!(status.get("trust").is_none() && status.get("predictability").is_none());
            }
            // Ticks after the first, which is every agent's keyframe.
            if m.log_time > 0 {
                entry.1 += m.data.len();
            }
        }
        per_topic
    };
    let every_tick = snapshot_bytes(1);
    let changes = snapshot_bytes(1000);
    let snapshot = |t: &BTreeMap<String, (usize, usize)>| t["/swarm/snapshot"].1;
    // Whole rows are 7·N floats of 8 bytes per agent and tick; the changes
    // one entry and two empty arrays. Nearly all of the rows' bytes are
    // saved (the agent ticks after the first, agent 2's gap of 3 left out).
    let agent_ticks = (39 * n - 3) as f64;
    let saved = (snapshot(&every_tick) - snapshot(&changes)) as f64 / agent_ticks;
    assert!(
        saved > 0.9 * (7 * n * 8) as f64,
        "{saved} bytes saved per agent and tick ({} vs {})",
        snapshot(&changes),
        snapshot(&every_tick)
    );
    assert_eq!(every_tick["/agent/1/trust"].0, 40);
    assert_eq!(changes["/agent/1/trust"].0, 1, "the first tick only");
}

#[test]
fn format_2_files_still_read() {
    // Format 2 wrote every agent's rows whole in every snapshot, as typed
    // arrays, without a `keyframe` field; build such a file by hand.
    use ciborium::Value;
    let typed = |values: Vec<f64>| {
        Value::Tag(
            86,
            Box::new(Value::Bytes(
                values.iter().flat_map(|v| v.to_le_bytes()).collect(),
            )),
        )
    };
    let info = common::info(3);
    let snaps: Vec<TickSnapshot> = (0..TICKS).map(|t| common::snapshot(&info, t)).collect();
    let path = tmp("format2.mcap");
    write_old_format(&path, &info, "2", &snaps, |snap| {
        let mut value = Value::serialized(snap).unwrap();
        let Value::Map(fields) = &mut value else {
            panic!("a map")
        };
        let (_, Value::Array(agents)) = fields
            .iter_mut()
            .find(|(k, _)| k.as_text() == Some("agents"))
            .unwrap()
        else {
            panic!("agents")
        };
        for (agent, want) in agents.iter_mut().zip(&snap.agents) {
            let (Value::Map(agent), Some(want)) = (agent, want) else {
                continue;
            };
            for (key, v) in agent.iter_mut() {
                match key.as_text().unwrap() {
                    "trust" => *v = typed(want.trust.clone()),
                    "predictability" => *v = typed(want.predictability.clone()),
                    "peer_estimates" => {
                        *v = typed(
                            want.peer_estimates
                                .iter()
                                .flat_map(|s| [s.x, s.y, s.theta, s.v, s.omega])
                                .collect(),
                        )
                    }
                    _ => {}
                }
            }
        }
        let mut data = Vec::new();
        ciborium::into_writer(&value, &mut data).unwrap();
        data
    });

    let back = read(&path).unwrap();
    assert!(back.complete);
    assert_eq!(back.ticks, snaps);
}

#[test]
fn format_3_files_still_read() {
    // Format 3 wrote every changed entry with its value: what the writer
    // does when no entry took a decay step (λ3 = 0). Its snapshots, under a
    // format-3 metadata record, read back as written.
    let mut info = common::info(3);
    info.scenario.params.lambda3 = 0.0;
    let path = tmp("format3-source.mcap");
    let keyframes = RecordOptions {
        keyframe_every: Some(4),
        ..options(4)
    };
    let (rec, snaps) = write_ticks(&path, &info, keyframes, 0..TICKS, None);
    rec.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let messages: Vec<Vec<u8>> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic == "/swarm/snapshot")
        .map(|m| m.data.into_owned())
        .collect();
    assert_eq!(messages.len(), snaps.len());
    let old = tmp("format3.mcap");
    write_old_format(&old, &info, "3", &snaps, |snap| {
        messages[snap.tick as usize].clone()
    });
    let back = read(&old).unwrap();
    assert_eq!(back.ticks, read(&path).unwrap().ticks);
    assert_eq!(swarm_metadata(&old)["format"], "3");
    // Changes were written (not only keyframes), and rebuilt exactly.
    assert!(back.ticks.iter().any(|t| {
        t.agents[0]
            .as_ref()
            .is_some_and(|a| a.peer_estimates.is_empty())
    }));
    for (b, w) in back.ticks.iter().zip(&snaps) {
        for (b, w) in b.agents.iter().zip(&w.agents) {
            assert_eq!(b.as_ref().map(|a| &a.trust), w.as_ref().map(|a| &a.trust));
            assert_eq!(
                b.as_ref().map(|a| &a.predictability),
                w.as_ref().map(|a| &a.predictability)
            );
        }
    }
}
