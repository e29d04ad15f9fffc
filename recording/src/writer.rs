//! Writing `recording.mcap`.

use crate::error::RecordingError;
use crate::{FORMAT_VERSION, METADATA_NAME, SNAPSHOT_ENCODING, SNAPSHOT_TOPIC, log_time_ns};
use foxglove::Encode;
use foxglove::messages::{
    ArrowPrimitive, Color, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, Log,
    Point3, Pose, PoseInFrame, PosesInFrame, Quaternion, RawImage, SceneEntity, SceneUpdate,
    TextPrimitive, Timestamp, Vector3, line_primitive, log,
};
use mcap::records::{MessageHeader, Metadata};
use serde::Serialize;
use serde_json::json;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use swarm_common::results::{AgentCounters, EventKind};
use swarm_common::snapshot::{AgentSnapshot, FrameView, RunInfo, TickSnapshot};
use swarm_common::{AgentId, RobotState};

/// Frame id of the arena (x right, y up, z out of the floor, metres).
const WORLD_FRAME: &str = "world";
/// Frame id of the overhead camera's images.
const CAMERA_FRAME: &str = "camera";

/// How much to record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordOptions {
    /// Record every k-th camera frame (ticks divisible by k); 0 records none.
    /// The default 20 is 1 Hz at dt = 0.05 s.
    pub frame_every: u64,
    /// Wall-clock time after which a tick closes the current chunk and
    /// flushes it to the file, bounding what a crash can lose.
    pub flush_interval: Duration,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            frame_every: 20,
            flush_interval: Duration::from_secs(1),
        }
    }
}

/// Channel ids, one per topic (per agent for the agent topics, in
/// `agent_ids` order).
struct Channels {
    tf: u16,
    truth: u16,
    scene: u16,
    links: u16,
    events: u16,
    camera: u16,
    snapshot: u16,
    estimate: Vec<u16>,
    status: Vec<u16>,
}

/// Writes one run's recording tick by tick.
///
/// Dropped without [`finish`](Self::finish) (e.g. while unwinding from a
/// panic), the MCAP writer still closes the file with its summary, ignoring
/// errors. If the process dies without unwinding, the file holds everything
/// up to the last flush (at most `flush_interval` of wall time is lost) and
/// [`read`](crate::read) returns that prefix with `complete == false`.
pub struct Recorder {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    options: RecordOptions,
    ids: Vec<AgentId>,
    leader: AgentId,
    dt: f64,
    r_robot: f64,
    channels: Channels,
    last_flush: Instant,
    /// Reused encode buffer: a tick writes a dozen messages.
    buf: Vec<u8>,
}

impl Recorder {
    /// Creates (truncates) `path` and writes the run's metadata, flushed at
    /// once so that even a run that dies at its first tick leaves a file
    /// [`read_info`](crate::read_info) can reproduce it from.
    pub fn create(
        path: &Path,
        info: &RunInfo,
        options: RecordOptions,
    ) -> Result<Recorder, RecordingError> {
        let write_err = |source| RecordingError::Write {
            path: path.into(),
            source,
        };
        let mut writer = create_mcap(path)?;
        writer
            .write_metadata(&Metadata {
                name: METADATA_NAME.into(),
                metadata: metadata(path, info)?,
            })
            .map_err(write_err)?;
        let ids = info.scenario.agent_ids();
        let channels = add_channels(&mut writer, &ids).map_err(write_err)?;
        writer.flush().map_err(write_err)?;
        Ok(Recorder {
            path: path.into(),
            writer,
            options,
            leader: info.scenario.leader_id(),
            dt: info.scenario.dt,
            r_robot: info.scenario.params.r_robot,
            ids,
            channels,
            last_flush: Instant::now(),
            buf: Vec::with_capacity(4096),
        })
    }

    /// Whether [`record_frame`](Self::record_frame) would keep the frame of
    /// `tick`; callers skip rendering or copying frames on other ticks.
    pub fn wants_frame(&self, tick: u64) -> bool {
        self.options.frame_every != 0 && tick % self.options.frame_every == 0
    }

    /// Records a camera frame on /camera if [`wants_frame`](Self::wants_frame)
    /// says so, otherwise does nothing.
    pub fn record_frame(&mut self, frame: &FrameView) -> Result<(), RecordingError> {
        if !self.wants_frame(frame.tick) {
            return Ok(());
        }
        let expected = frame.width as usize * frame.height as usize;
        if frame.pixels.len() != expected {
            return Err(RecordingError::BadInput {
                path: self.path.clone(),
                what: format!(
                    "camera frame of tick {} is {}x{} mono8 ({expected} bytes) but has {} bytes",
                    frame.tick,
                    frame.width,
                    frame.height,
                    frame.pixels.len()
                ),
            });
        }
        let time = log_time_ns(frame.tick, self.dt);
        let image = RawImage {
            timestamp: Some(timestamp(time)),
            frame_id: CAMERA_FRAME.into(),
            width: frame.width,
            height: frame.height,
            encoding: "mono8".into(),
            step: frame.width,
            data: frame.pixels.to_vec().into(),
        };
        self.write_proto(self.channels.camera, frame.tick, time, &image)
    }

    /// Records one tick: the lossless snapshot and every viewer channel.
    pub fn record(&mut self, snap: &TickSnapshot) -> Result<(), RecordingError> {
        let n = self.ids.len();
        if snap.truth.len() != n || snap.agents.len() != n {
            return Err(RecordingError::BadInput {
                path: self.path.clone(),
                what: format!(
                    "snapshot of tick {} has {} truths and {} agents, the scenario has {n} robots",
                    snap.tick,
                    snap.truth.len(),
                    snap.agents.len()
                ),
            });
        }
        let tick = snap.tick;
        let time = log_time_ns(tick, self.dt);
        let stamp = Some(timestamp(time));

        let transforms = FrameTransforms {
            transforms: self
                .ids
                .iter()
                .zip(&snap.truth)
                .map(|(id, s)| FrameTransform {
                    timestamp: stamp,
                    parent_frame_id: WORLD_FRAME.into(),
                    child_frame_id: robot_frame(*id),
                    translation: Some(Vector3 {
                        x: s.x,
                        y: s.y,
                        z: 0.0,
                    }),
                    rotation: Some(yaw(s.theta)),
                })
                .collect(),
        };
        self.write_proto(self.channels.tf, tick, time, &transforms)?;

        let truth = PosesInFrame {
            timestamp: stamp,
            frame_id: WORLD_FRAME.into(),
            poses: snap.truth.iter().map(pose).collect(),
        };
        self.write_proto(self.channels.truth, tick, time, &truth)?;

        for i in 0..n {
            let Some(agent) = &snap.agents[i] else {
                continue;
            };
            let estimate = PoseInFrame {
                timestamp: stamp,
                frame_id: WORLD_FRAME.into(),
                pose: Some(pose(&agent.estimate)),
            };
            self.write_proto(self.channels.estimate[i], tick, time, &estimate)?;
            let status = Status::new(tick, agent, &snap.truth[i]);
            self.write_json(self.channels.status[i], tick, time, &status)?;
        }

        let scene = self.scene(snap, stamp);
        self.write_proto(self.channels.scene, tick, time, &scene)?;

        let links = links_json(&self.ids, snap);
        self.write_json(self.channels.links, tick, time, &links)?;

        for event in &snap.events {
            let level = match event.kind {
                EventKind::Failed | EventKind::Lost => log::Level::Error,
                EventKind::Kill | EventKind::Hung | EventKind::Misbehave => log::Level::Warning,
                _ => log::Level::Info,
            };
            let detail = match &event.detail {
                Some(d) => format!(" ({d})"),
                None => String::new(),
            };
            let entry = Log {
                timestamp: stamp,
                level: level as i32,
                message: format!("{} {}{detail}", event.kind, event.id),
                name: event.id.to_string(),
                file: String::new(),
                line: 0,
            };
            self.write_proto(self.channels.events, tick, time, &entry)?;
        }

        crate::snapshot::encode(snap, &mut self.buf).map_err(|reason| RecordingError::Encode {
            path: self.path.clone(),
            what: format!("snapshot of tick {tick}"),
            reason,
        })?;
        self.write_buf(self.channels.snapshot, tick, time)?;

        if self.last_flush.elapsed() >= self.options.flush_interval {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the current chunk and writes it to the file now.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.writer
            .flush()
            .map_err(|source| RecordingError::Write {
                path: self.path.clone(),
                source,
            })?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Writes the summary (schemas, channels, statistics, indexes) and
    /// closes the file.
    pub fn finish(self) -> Result<(), RecordingError> {
        finish_mcap(self.writer, &self.path)
    }

    /// Robots as cylinders with a heading arrow and their id, coloured by
    /// role (see README.md), plus a line per out-link (state sent).
    fn scene(&self, snap: &TickSnapshot, stamp: Option<Timestamp>) -> SceneUpdate {
        let r = self.r_robot;
        let mut entities: Vec<SceneEntity> = self
            .ids
            .iter()
            .enumerate()
            .map(|(i, &id)| {
                let s = &snap.truth[i];
                let color = match &snap.agents[i] {
                    None => GREY,
                    Some(a) if a.mode.is_some() => RED,
                    Some(_) if id == self.leader => GREEN,
                    Some(_) => BLUE,
                };
                let body = Pose {
                    position: Some(Vector3 {
                        x: s.x,
                        y: s.y,
                        z: r / 2.0,
                    }),
                    orientation: Some(yaw(s.theta)),
                };
                SceneEntity {
                    timestamp: stamp,
                    frame_id: WORLD_FRAME.into(),
                    id: robot_frame(id),
                    cylinders: vec![CylinderPrimitive {
                        pose: Some(body),
                        size: Some(Vector3 {
                            x: 2.0 * r,
                            y: 2.0 * r,
                            z: r,
                        }),
                        bottom_scale: 1.0,
                        top_scale: 1.0,
                        color: Some(color),
                    }],
                    arrows: vec![ArrowPrimitive {
                        pose: Some(Pose {
                            position: Some(Vector3 {
                                x: s.x,
                                y: s.y,
                                z: r * 1.1,
                            }),
                            orientation: Some(yaw(s.theta)),
                        }),
                        shaft_length: 1.2 * r,
                        shaft_diameter: 0.15 * r,
                        head_length: 0.5 * r,
                        head_diameter: 0.4 * r,
                        color: Some(WHITE),
                    }],
                    texts: vec![TextPrimitive {
                        pose: Some(Pose {
                            position: Some(Vector3 {
                                x: s.x,
                                y: s.y,
                                z: 2.5 * r,
                            }),
                            orientation: Some(yaw(0.0)),
                        }),
                        billboard: true,
                        font_size: 14.0,
                        scale_invariant: true,
                        color: Some(WHITE),
                        text: id.to_string(),
                    }],
                    ..Default::default()
                }
            })
            .collect();
        let mut points = Vec::new();
        for (i, agent) in snap.agents.iter().enumerate() {
            let Some(agent) = agent else { continue };
            for to in &agent.sent_to {
                if let Some(j) = self.ids.iter().position(|id| id == to) {
                    for s in [&snap.truth[i], &snap.truth[j]] {
                        points.push(Point3 {
                            x: s.x,
                            y: s.y,
                            z: r,
                        });
                    }
                }
            }
        }
        entities.push(SceneEntity {
            timestamp: stamp,
            frame_id: WORLD_FRAME.into(),
            id: "links".into(),
            lines: vec![LinePrimitive {
                r#type: line_primitive::Type::LineList as i32,
                pose: Some(Pose {
                    position: Some(Vector3::default()),
                    orientation: Some(yaw(0.0)),
                }),
                thickness: 2.0,
                scale_invariant: true,
                points,
                color: Some(YELLOW),
                ..Default::default()
            }],
            ..Default::default()
        });
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    fn write_proto<T: Encode>(
        &mut self,
        channel: u16,
        tick: u64,
        time: u64,
        message: &T,
    ) -> Result<(), RecordingError> {
        encode_message(&mut self.buf, message, &self.path, || {
            format!("message of tick {tick}")
        })?;
        self.write_buf(channel, tick, time)
    }

    fn write_json<T: Serialize>(
        &mut self,
        channel: u16,
        tick: u64,
        time: u64,
        value: &T,
    ) -> Result<(), RecordingError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, value).map_err(|e| RecordingError::Encode {
            path: self.path.clone(),
            what: format!("JSON message of tick {tick}"),
            reason: e.to_string(),
        })?;
        self.write_buf(channel, tick, time)
    }

    fn write_buf(&mut self, channel: u16, tick: u64, time: u64) -> Result<(), RecordingError> {
        // MCAP sequences are 32-bit; they only order messages of a
        // channel, which log times already do.
        let sequence = tick as u32;
        write_message(
            &mut self.writer,
            &self.path,
            channel,
            sequence,
            time,
            &self.buf,
        )
    }
}

pub(crate) type McapWriter = mcap::Writer<BufWriter<File>>;

/// Creates (truncates) `path` as an MCAP file the way every recording of
/// this crate is written.
pub(crate) fn create_mcap(path: &Path) -> Result<McapWriter, RecordingError> {
    let file = File::create(path).map_err(|source| RecordingError::Io {
        path: path.into(),
        action: "create",
        source,
    })?;
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(format!("swarm-recording {}", env!("CARGO_PKG_VERSION")))
        // Whole chunks are built in memory and written at once, so the
        // file never holds a chunk header whose lengths are still to be
        // patched: a crash leaves a clean prefix.
        .disable_seeking(true)
        // Compress on the calling thread: deterministic, and the machine
        // running the swarm has no cores to spare. The level stays zstd's
        // default (3): level 1 costs a third less on camera frames but
        // makes them half as large again.
        .compression_threads(0)
        .create(BufWriter::new(file))
        .map_err(|source| RecordingError::Write {
            path: path.into(),
            source,
        })
}

/// Encodes `message` into `buf` (cleared first); `what` names it in an error.
pub(crate) fn encode_message<T: Encode>(
    buf: &mut Vec<u8>,
    message: &T,
    path: &Path,
    what: impl FnOnce() -> String,
) -> Result<(), RecordingError> {
    buf.clear();
    message.encode(buf).map_err(|e| RecordingError::Encode {
        path: path.into(),
        what: what(),
        reason: e.to_string(),
    })
}

/// Writes `payload` as one message on `channel` at `time` (ns).
pub(crate) fn write_message(
    writer: &mut McapWriter,
    path: &Path,
    channel: u16,
    sequence: u32,
    time: u64,
    payload: &[u8],
) -> Result<(), RecordingError> {
    let header = MessageHeader {
        channel_id: channel,
        sequence,
        log_time: time,
        publish_time: time,
    };
    writer
        .write_to_known_channel(&header, payload)
        .map_err(|source| RecordingError::Write {
            path: path.into(),
            source,
        })
}

/// Writes the summary and flushes the file.
pub(crate) fn finish_mcap(mut writer: McapWriter, path: &Path) -> Result<(), RecordingError> {
    writer.finish().map_err(|source| RecordingError::Write {
        path: path.into(),
        source,
    })?;
    writer
        .into_inner()
        .flush()
        .map_err(|source| RecordingError::Io {
            path: path.into(),
            action: "write",
            source,
        })
}

const RED: Color = rgba(0.9, 0.15, 0.1, 1.0);
const GREEN: Color = rgba(0.1, 0.75, 0.25, 1.0);
const BLUE: Color = rgba(0.15, 0.4, 0.9, 1.0);
const GREY: Color = rgba(0.5, 0.5, 0.5, 0.6);
const WHITE: Color = rgba(1.0, 1.0, 1.0, 1.0);
const YELLOW: Color = rgba(1.0, 0.85, 0.1, 0.9);

pub(crate) const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

fn robot_frame(id: AgentId) -> String {
    format!("robot_{id}")
}

pub(crate) fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// Rotation by `theta` about +z.
fn yaw(theta: f64) -> Quaternion {
    let (s, c) = (theta / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

fn pose(s: &RobotState) -> Pose {
    Pose {
        position: Some(Vector3 {
            x: s.x,
            y: s.y,
            z: 0.0,
        }),
        orientation: Some(yaw(s.theta)),
    }
}

/// A `/agent/ID/status` message, serialised straight from the snapshot: at
/// 50 robots a `serde_json::Value` tree of its two N-long rows cost more than
/// writing the JSON. Fields are in the alphabetical order the `Value` maps
/// produced (`counters` in its declaration order; JSON readers ignore order).
#[derive(Serialize)]
struct Status<'a> {
    asked: &'a [AgentId],
    counters: &'a AgentCounters,
    estimate: StateJson,
    hops: u32,
    mode: &'a Option<String>,
    position_error_m: f64,
    predictability: &'a [f64],
    sent_to: &'a [AgentId],
    tick: u64,
    trust: &'a [f64],
}

impl<'a> Status<'a> {
    fn new(tick: u64, a: &'a AgentSnapshot, truth: &RobotState) -> Self {
        let s = &a.estimate;
        Status {
            asked: &a.asked,
            counters: &a.counters,
            estimate: StateJson {
                omega: s.omega,
                theta: s.theta,
                v: s.v,
                x: s.x,
                y: s.y,
            },
            hops: a.hops,
            mode: &a.mode,
            position_error_m: s.distance_to(truth),
            predictability: &a.predictability,
            sent_to: &a.sent_to,
            tick,
            trust: &a.trust,
        }
    }
}

/// A state in the status message (alphabetical, as above).
#[derive(Serialize)]
struct StateJson {
    omega: f64,
    theta: f64,
    v: f64,
    x: f64,
    y: f64,
}

fn links_json(ids: &[AgentId], snap: &TickSnapshot) -> serde_json::Value {
    let mut states = Vec::new();
    let mut requests = Vec::new();
    for (id, agent) in ids.iter().zip(&snap.agents) {
        let Some(agent) = agent else { continue };
        states.extend(agent.sent_to.iter().map(|to| [*id, *to]));
        requests.extend(agent.asked.iter().map(|to| [*id, *to]));
    }
    json!({
        "tick": snap.tick,
        "states": states,
        "requests": requests,
        "contacts": snap.contacts,
    })
}

fn metadata(path: &Path, info: &RunInfo) -> Result<BTreeMap<String, String>, RecordingError> {
    let encode = |what: &str, reason: String| RecordingError::Encode {
        path: path.into(),
        what: what.into(),
        reason,
    };
    let run_info_json =
        serde_json::to_string(info).map_err(|e| encode("run info as JSON", e.to_string()))?;
    let scenario_toml =
        toml::to_string(&info.scenario).map_err(|e| encode("scenario as TOML", e.to_string()))?;
    let ids = info.scenario.agent_ids();
    Ok(BTreeMap::from([
        ("format".into(), FORMAT_VERSION.into()),
        ("run_id".into(), info.run_id.clone()),
        ("mode".into(), info.mode.to_string()),
        ("version".into(), info.version.clone()),
        ("scenario_name".into(), info.scenario.name.clone()),
        ("seed".into(), info.scenario.seed.to_string()),
        ("dt".into(), info.scenario.dt.to_string()),
        (
            "agent_ids".into(),
            serde_json::to_string(&ids).map_err(|e| encode("agent ids", e.to_string()))?,
        ),
        ("scenario_toml".into(), scenario_toml),
        ("run_info_json".into(), run_info_json),
    ]))
}

fn add_channels(
    writer: &mut mcap::Writer<BufWriter<File>>,
    ids: &[AgentId],
) -> mcap::McapResult<Channels> {
    let no_metadata = BTreeMap::new();
    let proto = |writer: &mut mcap::Writer<_>, topic: &str, schema: foxglove::Schema| {
        let schema_id = writer.add_schema(&schema.name, &schema.encoding, &schema.data)?;
        writer.add_channel(schema_id, topic, "protobuf", &no_metadata)
    };
    fn schema<T: Encode>() -> foxglove::Schema {
        T::get_schema().expect("foxglove well-known types have schemas")
    }
    let tf = proto(writer, "/tf", schema::<FrameTransforms>())?;
    let truth = proto(writer, "/truth", schema::<PosesInFrame>())?;
    let scene = proto(writer, "/scene", schema::<SceneUpdate>())?;
    let events = proto(writer, "/events", schema::<Log>())?;
    let camera = proto(writer, "/camera", schema::<RawImage>())?;
    let estimate = ids
        .iter()
        .map(|id| {
            proto(
                writer,
                &format!("/agent/{id}/estimate"),
                schema::<PoseInFrame>(),
            )
        })
        .collect::<Result<_, _>>()?;

    let json_channel = |writer: &mut mcap::Writer<_>, topic: &str, name: &str, schema: &str| {
        let schema_id = writer.add_schema(name, "jsonschema", schema.as_bytes())?;
        writer.add_channel(schema_id, topic, "json", &BTreeMap::new())
    };
    let status_schema = status_schema().to_string();
    let status = ids
        .iter()
        .map(|id| {
            json_channel(
                writer,
                &format!("/agent/{id}/status"),
                "swarm.AgentStatus",
                &status_schema,
            )
        })
        .collect::<Result<_, _>>()?;
    let links = json_channel(writer, "/links", "swarm.Links", &links_schema().to_string())?;

    let snapshot = writer.add_channel(
        0,
        SNAPSHOT_TOPIC,
        SNAPSHOT_ENCODING,
        &BTreeMap::from([(
            "type".to_string(),
            "swarm_common::snapshot::TickSnapshot".to_string(),
        )]),
    )?;
    Ok(Channels {
        tf,
        truth,
        scene,
        links,
        events,
        camera,
        snapshot,
        estimate,
        status,
    })
}

fn state_schema() -> serde_json::Value {
    let number = json!({"type": "number"});
    json!({
        "type": "object",
        "properties": {"x": number, "y": number, "theta": number, "v": number, "omega": number},
    })
}

fn status_schema() -> serde_json::Value {
    let numbers = json!({"type": "array", "items": {"type": "number"}});
    let ids = json!({"type": "array", "items": {"type": "integer"}});
    let counter = json!({"type": "integer"});
    let counters: serde_json::Map<String, serde_json::Value> = AgentCounters::NAMES
        .iter()
        .map(|k| (k.to_string(), counter.clone()))
        .collect();
    json!({
        "title": "swarm.AgentStatus",
        "description": "One agent's state after its step; arrays indexed in agent_ids order (metadata \"swarm\")",
        "type": "object",
        "properties": {
            "tick": {"type": "integer"},
            "mode": {"type": ["string", "null"], "description": "misbehaviour mode, null when honest"},
            "hops": {"type": "integer", "description": "hop count to the leader"},
            "estimate": state_schema(),
            "position_error_m": {"type": "number", "description": "distance of the EKF estimate from the true position"},
            "trust": numbers.clone(),
            "predictability": numbers,
            "asked": ids.clone(),
            "sent_to": ids,
            "counters": {"type": "object", "properties": counters},
        },
    })
}

fn links_schema() -> serde_json::Value {
    let pairs = json!({
        "type": "array",
        "items": {"type": "array", "items": {"type": "integer"}, "minItems": 2, "maxItems": 2},
    });
    json!({
        "title": "swarm.Links",
        "description": "The link graph of a tick as [from, to] robot-id pairs",
        "type": "object",
        "properties": {
            "tick": {"type": "integer"},
            "states": pairs.clone(),
            "requests": pairs.clone(),
            "contacts": pairs,
        },
    })
}
