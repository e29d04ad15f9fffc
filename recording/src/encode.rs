//! A run's ticks as the messages of its channels: the one conversion that
//! both outputs of a [`Recorder`](crate::Recorder) consume, the MCAP file
//! and the live Foxglove WebSocket server. The channels, schemas and
//! encodings are listed in `recording/README.md`.

use foxglove::Encode;
use foxglove::messages::{
    ArrowPrimitive, Color, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, Log,
    Point3, Pose, PoseInFrame, Quaternion, RawImage, SceneEntity, SceneUpdate, TextPrimitive,
    Timestamp, Vector3, line_primitive, log,
};
use schemars::{JsonSchema, Schema, SchemaGenerator, json_schema};
use serde::Serialize;
use std::collections::BTreeMap;
use std::ops::Range;
use swarm_common::results::{AgentCounters, EventKind};
use swarm_common::snapshot::{AgentSnapshot, FrameView, RunInfo, TickSnapshot};
use swarm_common::{AgentId, Fix, RobotState, SensorPacket};

use crate::snapshot::RowMemory;
use crate::{SNAPSHOT_ENCODING, SNAPSHOT_TOPIC, log_time_ns};

/// Up to this many robots, every `/agent/ID/status` carries the agent's
/// whole trust and predictability rows (O(N²) per tick); above it they are
/// left out and `/agent/ID/trust` carries them at the agent's keyframes.
pub const STATUS_ROWS_MAX_AGENTS: usize = 20;

/// At most about this many agents' `/agent/ID/estimate` and `/agent/ID/status`
/// are written a tick: with N agents each writes every ⌈N / 20⌉-th tick
/// (agent index i at the ticks with tick mod R = i mod R, and at its
/// keyframes: a first report, a restart, a rejoin), so those
/// channels cost O(1) a tick. A message costs some 50 bytes of MCAP record
/// and index besides its data: at 200 robots, every agent every tick was
/// a fifth of the file. The snapshot has every agent every tick.
pub const AGENT_TOPICS_PER_TICK: usize = 20;

/// The ticks between two messages of one agent's estimate and status
/// channels in a swarm of `n_agents` (see [`AGENT_TOPICS_PER_TICK`]).
pub fn agent_topic_every(n_agents: usize) -> u64 {
    n_agents.div_ceil(AGENT_TOPICS_PER_TICK).max(1) as u64
}

/// Frame id of the arena (x right, y up, z out of the floor, metres).
const WORLD_FRAME: &str = "world";
/// Frame id of the overhead camera's images.
const CAMERA_FRAME: &str = "camera";

/// One channel as both outputs declare it.
pub(crate) struct ChannelSpec {
    pub topic: String,
    pub message_encoding: &'static str,
    /// None for the self-describing snapshot channel.
    pub schema: Option<foxglove::Schema>,
    pub metadata: BTreeMap<String, String>,
}

/// Why a tick or frame could not be turned into messages; the output adds
/// where it was going.
#[derive(Debug)]
pub(crate) enum EncodeError {
    BadInput(String),
    Encode { what: String, reason: String },
}

/// The messages of one tick (or one camera frame), all at the same time,
/// each as (index into [`TickEncoder::channels`], payload).
#[derive(Default)]
pub(crate) struct Messages {
    /// Log time: simulated time in ns.
    pub time: u64,
    /// The tick, which is every message's sequence number (MCAP sequences
    /// are 32-bit; they only order messages of a channel, which log times
    /// already do).
    pub sequence: u32,
    tick: u64,
    spans: Vec<(usize, Range<usize>)>,
    bytes: Vec<u8>,
}

impl Messages {
    pub fn iter(&self) -> impl Iterator<Item = (usize, &[u8])> {
        self.spans
            .iter()
            .map(|(channel, span)| (*channel, &self.bytes[span.clone()]))
    }

    fn start(&mut self, tick: u64, dt: f64) {
        self.time = log_time_ns(tick, dt);
        self.sequence = tick as u32;
        self.tick = tick;
        self.spans.clear();
        self.bytes.clear();
    }

    fn push_proto<T: Encode>(&mut self, channel: usize, message: &T) -> Result<(), EncodeError> {
        let start = self.bytes.len();
        message
            .encode(&mut self.bytes)
            .map_err(|e| EncodeError::Encode {
                what: format!("message of tick {}", self.tick),
                reason: e.to_string(),
            })?;
        self.spans.push((channel, start..self.bytes.len()));
        Ok(())
    }

    fn push_json<T: Serialize>(&mut self, channel: usize, value: &T) -> Result<(), EncodeError> {
        let start = self.bytes.len();
        serde_json::to_writer(&mut self.bytes, value).map_err(|e| EncodeError::Encode {
            what: format!("JSON message of tick {}", self.tick),
            reason: e.to_string(),
        })?;
        self.spans.push((channel, start..self.bytes.len()));
        Ok(())
    }
}

/// Turns snapshots and frames into [`Messages`]; holds the channel list in
/// the order the file declares it, the rows the snapshot's changes are
/// taken against, and reuses its buffers.
pub(crate) struct TickEncoder {
    ids: Vec<AgentId>,
    leader: AgentId,
    dt: f64,
    r_robot: f64,
    channels: Vec<ChannelSpec>,
    rows: RowMemory,
    messages: Messages,
    /// Whether the per-agent sensor channels are declared (after the
    /// others, so those keep their ids).
    sensors: bool,
}

// Channel indices; the per-agent channels follow CAMERA in `agent_ids`
// order, estimates first, then statuses, then LINKS and SNAPSHOT, then the
// per-agent trust channels, then, when recorded, the per-agent sensor
// channels.
const TF: usize = 0;
const SCENE: usize = 1;
const EVENTS: usize = 2;
const CAMERA: usize = 3;
const ESTIMATES: usize = 4;

impl TickEncoder {
    /// `keyframe_every` and `sensors`: see [`RecordOptions`](crate::RecordOptions).
    pub fn new(info: &RunInfo, keyframe_every: Option<u64>, sensors: bool) -> Self {
        let ids = info.scenario.agent_ids();
        let keyframe_every =
            keyframe_every.unwrap_or_else(|| crate::default_keyframe_every(ids.len()));
        Self {
            channels: channel_specs(&ids, sensors),
            sensors,
            rows: RowMemory::new(&ids, keyframe_every, info.scenario.params.lambda3),
            leader: info.scenario.leader_id(),
            dt: info.scenario.dt,
            r_robot: info.scenario.params.r_robot,
            ids,
            messages: Messages {
                bytes: Vec::with_capacity(4096),
                ..Default::default()
            },
        }
    }

    pub fn channels(&self) -> &[ChannelSpec] {
        &self.channels
    }

    fn estimate(&self, i: usize) -> usize {
        ESTIMATES + i
    }

    fn status(&self, i: usize) -> usize {
        ESTIMATES + self.ids.len() + i
    }

    fn links(&self) -> usize {
        ESTIMATES + 2 * self.ids.len()
    }

    fn snapshot(&self) -> usize {
        self.links() + 1
    }

    fn trust(&self, i: usize) -> usize {
        self.snapshot() + 1 + i
    }

    fn sensor_channel(&self, i: usize) -> usize {
        self.trust(self.ids.len()) + i
    }

    /// The `/agent/ID/sensors` messages of `tick`: each live agent's
    /// (`alive`, in `agent_ids` order) sensor packet and the camera fix it
    /// is given at this tick, if `fixes` holds one for its robot (the fixes
    /// of the frame before). Nothing when the channels are not declared.
    pub fn sensors(
        &mut self,
        tick: u64,
        packets: &[SensorPacket],
        fixes: &[Fix],
        alive: &[bool],
    ) -> Result<&Messages, EncodeError> {
        self.messages.start(tick, self.dt);
        if !self.sensors {
            return Ok(&self.messages);
        }
        if packets.len() != self.ids.len() || alive.len() != self.ids.len() {
            return Err(EncodeError::BadInput(format!(
                "tick {tick} has {} sensor packets and {} liveness flags for {} robots",
                packets.len(),
                alive.len(),
                self.ids.len()
            )));
        }
        let time_s = tick as f64 * self.dt;
        for (i, packet) in packets.iter().enumerate() {
            if !alive[i] {
                continue;
            }
            // A restarted localizer may publish a frame's fix twice: the
            // newest counts, as for the agent.
            let fix = fixes.iter().rev().find(|f| f.robot == self.ids[i]);
            let record = SensorRecord::new(time_s, packet, fix);
            let channel = self.sensor_channel(i);
            self.messages.push_json(channel, &record)?;
        }
        Ok(&self.messages)
    }

    /// The /camera message of `frame`.
    pub fn frame(&mut self, frame: &FrameView) -> Result<&Messages, EncodeError> {
        let expected = frame.width as usize * frame.height as usize;
        if frame.pixels.len() != expected {
            return Err(EncodeError::BadInput(format!(
                "camera frame of tick {} is {}x{} mono8 ({expected} bytes) but has {} bytes",
                frame.tick,
                frame.width,
                frame.height,
                frame.pixels.len()
            )));
        }
        self.messages.start(frame.tick, self.dt);
        let image = RawImage {
            timestamp: Some(timestamp(self.messages.time)),
            frame_id: CAMERA_FRAME.into(),
            width: frame.width,
            height: frame.height,
            encoding: "mono8".into(),
            step: frame.width,
            data: frame.pixels.to_vec().into(),
        };
        self.messages.push_proto(CAMERA, &image)?;
        Ok(&self.messages)
    }

    /// Every channel's message of one tick, the snapshot last.
    pub fn tick(&mut self, snap: &TickSnapshot) -> Result<&Messages, EncodeError> {
        let n = self.ids.len();
        if snap.truth.len() != n || snap.agents.len() != n {
            return Err(EncodeError::BadInput(format!(
                "snapshot of tick {} has {} truths and {} agents, the scenario has {n} robots",
                snap.tick,
                snap.truth.len(),
                snap.agents.len()
            )));
        }
        self.messages.start(snap.tick, self.dt);
        let stamp = Some(timestamp(self.messages.time));
        self.rows.plan(snap);
        let status_rows = n <= STATUS_ROWS_MAX_AGENTS;
        let agent_topic_every = agent_topic_every(n);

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
                        x: for_viewers(s.x),
                        y: for_viewers(s.y),
                        z: 0.0,
                    }),
                    rotation: Some(yaw(s.theta)),
                })
                .collect(),
        };
        self.messages.push_proto(TF, &transforms)?;

        for i in 0..n {
            let Some(agent) = &snap.agents[i] else {
                continue;
            };
            // At its keyframes too: a first report, a restart or a rejoin
            // reaches viewers at once.
            if snap.tick % agent_topic_every == i as u64 % agent_topic_every
                || self.rows.is_keyframe(i)
            {
                let estimate = PoseInFrame {
                    timestamp: stamp,
                    frame_id: WORLD_FRAME.into(),
                    pose: Some(pose(&agent.estimate)),
                };
                let (estimate_channel, status_channel) = (self.estimate(i), self.status(i));
                self.messages.push_proto(estimate_channel, &estimate)?;
                let status = Status::new(snap.tick, agent, &snap.truth[i], status_rows);
                self.messages.push_json(status_channel, &status)?;
            }
            if self.rows.is_keyframe(i) {
                let rows = TrustRows {
                    predictability: &agent.predictability,
                    tick: snap.tick,
                    trust: &agent.trust,
                };
                let trust_channel = self.trust(i);
                self.messages.push_json(trust_channel, &rows)?;
            }
        }

        let scene = self.scene(snap, stamp);
        self.messages.push_proto(SCENE, &scene)?;

        let links = links_json(&self.ids, snap);
        let links_channel = self.links();
        self.messages.push_json(links_channel, &links)?;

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
            self.messages.push_proto(EVENTS, &entry)?;
        }

        let snapshot_channel = self.snapshot();
        let start = self.messages.bytes.len();
        crate::snapshot::encode(snap, &mut self.rows, &mut self.messages.bytes).map_err(
            |reason| EncodeError::Encode {
                what: format!("snapshot of tick {}", snap.tick),
                reason,
            },
        )?;
        let end = self.messages.bytes.len();
        self.messages.spans.push((snapshot_channel, start..end));
        Ok(&self.messages)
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
                let color = match &snap.agents[i] {
                    None => GREY,
                    Some(a) if a.mode.is_some() => RED,
                    Some(_) if id == self.leader => GREEN,
                    Some(_) => BLUE,
                };
                // In the robot's own frame, placed by /tf: the same bytes
                // every tick (at 200 robots, poses here would be a third of
                // the file).
                let at = |z: f64| Pose {
                    position: Some(Vector3 { x: 0.0, y: 0.0, z }),
                    orientation: Some(yaw(0.0)),
                };
                SceneEntity {
                    timestamp: stamp,
                    frame_id: robot_frame(id),
                    id: robot_frame(id),
                    cylinders: vec![CylinderPrimitive {
                        pose: Some(at(r / 2.0)),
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
                        pose: Some(at(r * 1.1)),
                        shaft_length: 1.2 * r,
                        shaft_diameter: 0.15 * r,
                        head_length: 0.5 * r,
                        head_diameter: 0.4 * r,
                        color: Some(WHITE),
                    }],
                    texts: vec![TextPrimitive {
                        pose: Some(at(2.5 * r)),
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
                            x: for_viewers(s.x),
                            y: for_viewers(s.y),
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
}

/// Every channel in the order of the indices above, which is the order the
/// file has always declared them in (so its bytes are unchanged); the
/// sensor channels last, when `sensors`.
fn channel_specs(ids: &[AgentId], sensors: bool) -> Vec<ChannelSpec> {
    fn proto<T: Encode>(topic: impl Into<String>) -> ChannelSpec {
        ChannelSpec {
            topic: topic.into(),
            message_encoding: "protobuf",
            schema: Some(T::get_schema().expect("foxglove well-known types have schemas")),
            metadata: BTreeMap::new(),
        }
    }
    let json = |topic: String, name: &str, schema: &str| ChannelSpec {
        topic,
        message_encoding: "json",
        schema: Some(foxglove::Schema::new(
            name,
            "jsonschema",
            schema.as_bytes().to_vec(),
        )),
        metadata: BTreeMap::new(),
    };
    let mut specs = vec![
        proto::<FrameTransforms>("/tf"),
        proto::<SceneUpdate>("/scene"),
        proto::<Log>("/events"),
        proto::<RawImage>("/camera"),
    ];
    specs.extend(
        ids.iter()
            .map(|id| proto::<PoseInFrame>(format!("/agent/{id}/estimate"))),
    );
    let status_schema = json_schema_of::<Status>();
    specs.extend(ids.iter().map(|id| {
        json(
            format!("/agent/{id}/status"),
            "swarm.AgentStatus",
            &status_schema,
        )
    }));
    specs.push(json(
        "/links".into(),
        "swarm.Links",
        &json_schema_of::<Links>(),
    ));
    specs.push(ChannelSpec {
        topic: SNAPSHOT_TOPIC.into(),
        message_encoding: SNAPSHOT_ENCODING,
        schema: None,
        metadata: BTreeMap::from([(
            "type".to_string(),
            "swarm_common::snapshot::TickSnapshot".to_string(),
        )]),
    });
    let trust_schema = json_schema_of::<TrustRows>();
    specs.extend(ids.iter().map(|id| {
        json(
            format!("/agent/{id}/trust"),
            "swarm.AgentTrust",
            &trust_schema,
        )
    }));
    if sensors {
        let sensors_schema = json_schema_of::<SensorRecord>();
        specs.extend(ids.iter().map(|id| {
            json(
                format!("/agent/{id}/sensors"),
                "swarm.AgentSensors",
                &sensors_schema,
            )
        }));
    }
    specs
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

/// What poses are rounded to in the recording, the snapshot's and the
/// viewer channels': 2⁻²⁰ (about 1 µm and 1 µrad; recording/README.md,
/// "Precision").
pub const POSE_RESOLUTION: f64 = 1.0 / (1u64 << 20) as f64;

/// `x` rounded to a multiple of [`POSE_RESOLUTION`], as the snapshot holds
/// a pose's components (format 5). Below 32 in magnitude (every position,
/// heading and speed in an arena) such an f64 has its low 28 mantissa bits
/// zero, which zstd stores in about half the bytes of an exact one.
/// Values of 2³² or more (a diverged estimate), infinities and NaN pass
/// unchanged; a zero keeps its sign.
pub fn to_pose_resolution(x: f64) -> f64 {
    if x.is_nan() || x.abs() >= 4294967296.0 {
        return x;
    }
    // Exact operations (a power of two) but for the rounding.
    (x / POSE_RESOLUTION).round() * POSE_RESOLUTION
}

/// A robot state as the snapshot records it: every component through
/// [`to_pose_resolution`].
pub fn recorded_state(s: &RobotState) -> RobotState {
    let RobotState {
        x,
        y,
        theta,
        v,
        omega,
    } = *s;
    RobotState {
        x: to_pose_resolution(x),
        y: to_pose_resolution(y),
        theta: to_pose_resolution(theta),
        v: to_pose_resolution(v),
        omega: to_pose_resolution(omega),
    }
}

/// `snap` as a recording holds it (and [`read`](crate::read) gives it
/// back, peer estimates at keyframes): every robot state through
/// [`recorded_state`], the rest as it is.
pub fn as_recorded(snap: &TickSnapshot) -> TickSnapshot {
    let states = |s: &[RobotState]| -> Vec<RobotState> { s.iter().map(recorded_state).collect() };
    let mut out = snap.clone();
    out.truth = states(&snap.truth);
    for a in out.agents.iter_mut().flatten() {
        a.estimate = recorded_state(&a.estimate);
        a.peer_estimates = states(&a.peer_estimates);
    }
    out
}

/// `x` for the protobuf viewer channels: [`to_pose_resolution`], and −0
/// comes out as 0.
pub fn for_viewers(x: f64) -> f64 {
    to_pose_resolution(x) + 0.0
}

/// `x` rounded to 6 decimals, for the JSON status: a short number in the
/// text, where a multiple of 2⁻²⁰ would print with up to 20 digits.
/// Values of 10⁹ or more in magnitude pass unchanged (x·10⁶ could
/// overflow into a JSON `null`).
pub fn for_json(x: f64) -> f64 {
    if x.is_nan() || x.abs() >= 1e9 {
        return x;
    }
    (x * 1e6).round() / 1e6 + 0.0
}

/// Rotation by `theta` about +z, its components rounded for viewers.
fn yaw(theta: f64) -> Quaternion {
    let (s, c) = (theta / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: for_viewers(s),
        w: for_viewers(c),
    }
}

fn pose(s: &RobotState) -> Pose {
    Pose {
        position: Some(Vector3 {
            x: for_viewers(s.x),
            y: for_viewers(s.y),
            z: 0.0,
        }),
        orientation: Some(yaw(s.theta)),
    }
}

/// The JSON Schema of a JSON channel's message type, derived from the type
/// (its doc comments are the descriptions).
fn json_schema_of<T: JsonSchema>() -> String {
    schemars::schema_for!(T).to_value().to_string()
}

// Serialised straight from the snapshot: at 50 robots a `serde_json::Value`
// tree of its two N-long rows cost more than writing the JSON. Fields are in
// alphabetical order, as the first files' `Value` maps wrote them (`counters`
// in its declaration order; JSON readers ignore order). The doc comments are
// the schema's descriptions.
/// One agent's state after its step; arrays indexed in agent_ids order
/// (metadata "swarm").
#[derive(Serialize, JsonSchema)]
#[schemars(title = "swarm.AgentStatus")]
struct Status<'a> {
    /// Robots this agent asked for their state (its in-links).
    asked: &'a [AgentId],
    /// Cumulative since the agent (re)started.
    #[schemars(schema_with = "counters_schema")]
    counters: &'a AgentCounters,
    estimate: StateJson,
    /// Hop count to the leader.
    hops: u32,
    /// Misbehaviour mode, null when honest.
    mode: &'a Option<String>,
    /// Distance of the EKF estimate from the true position.
    position_error_m: f64,
    /// Its predictability of every robot; only while the swarm has at most
    /// 20 robots (then /agent/ID/trust has it at keyframes).
    #[serde(skip_serializing_if = "Option::is_none")]
    predictability: Option<&'a [f64]>,
    /// Robots this agent sent its state to (its out-links).
    sent_to: &'a [AgentId],
    tick: u64,
    /// Its trust in every robot; only while the swarm has at most 20 robots
    /// (then /agent/ID/trust has it at keyframes).
    #[serde(skip_serializing_if = "Option::is_none")]
    trust: Option<&'a [f64]>,
}

/// An agent's whole rows, written at its keyframes (see recording/README.md).
#[derive(Serialize, JsonSchema)]
#[schemars(title = "swarm.AgentTrust")]
struct TrustRows<'a> {
    /// Its predictability of every robot, in [-1, 1].
    predictability: &'a [f64],
    tick: u64,
    /// Its trust in every robot, in [-1, 1].
    trust: &'a [f64],
}

/// The counters are declared by a macro in swarm-common, which knows their
/// names but does not derive schemas: an object of those integers.
fn counters_schema(_: &mut SchemaGenerator) -> Schema {
    let properties: serde_json::Map<String, serde_json::Value> = AgentCounters::NAMES
        .iter()
        .map(|name| {
            (
                name.to_string(),
                json_schema!({"type": "integer", "minimum": 0}).into(),
            )
        })
        .collect();
    json_schema!({
        "type": "object",
        "properties": properties,
        "required": AgentCounters::NAMES,
    })
}

impl<'a> Status<'a> {
    fn new(tick: u64, a: &'a AgentSnapshot, truth: &RobotState, rows: bool) -> Self {
        let s = &a.estimate;
        Status {
            asked: &a.asked,
            counters: &a.counters,
            estimate: StateJson {
                omega: for_json(s.omega),
                theta: for_json(s.theta),
                v: for_json(s.v),
                x: for_json(s.x),
                y: for_json(s.y),
            },
            hops: a.hops,
            mode: &a.mode,
            position_error_m: for_json(s.distance_to(truth)),
            predictability: rows.then_some(&a.predictability[..]),
            sent_to: &a.sent_to,
            tick,
            trust: rows.then_some(&a.trust[..]),
        }
    }
}

/// What one robot's agent was given at one tick: the world's sensor packet
/// and the camera fix (recording/README.md, "Sensors"). Exact: serde_json
/// writes the shortest decimal that reads back as the same f64.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "swarm.AgentSensors")]
struct SensorRecord<'a> {
    /// Longitudinal acceleration in the body frame (m/s²).
    accel: f64,
    /// The camera fix taken at this tick (of the frame of the tick before),
    /// or null.
    fix: Option<FixJson>,
    /// Yaw rate (rad/s).
    gyro: f64,
    /// Robots the radio reaches (true distance within r_vis), nearest first.
    in_reach: &'a [AgentId],
    /// The proximity board's detections, nearest first.
    proximity: Vec<DetectionJson>,
    /// The robot.
    robot: AgentId,
    /// The tick the packet is of.
    tick: u64,
    /// Simulated time of the tick (s).
    time_s: f64,
    /// Left wheel angular speed from the quantised encoder (rad/s).
    wheel_left: f64,
    /// Right wheel angular speed from the quantised encoder (rad/s).
    wheel_right: f64,
}

impl<'a> SensorRecord<'a> {
    fn new(time_s: f64, p: &'a SensorPacket, fix: Option<&'a Fix>) -> Self {
        Self {
            accel: p.accel,
            fix: fix.map(|f| FixJson {
                candidates: f
                    .candidates()
                    .iter()
                    .map(|c| SpotJson {
                        quality: c.quality,
                        x: c.x,
                        y: c.y,
                    })
                    .collect(),
                frame_tick: f.tick,
            }),
            gyro: p.gyro,
            in_reach: p.in_reach.ids(),
            proximity: (p.proximity.detections().iter())
                .map(|d| DetectionJson {
                    bearing: d.bearing,
                    id: d.id,
                    range: d.range,
                })
                .collect(),
            robot: p.robot,
            tick: p.tick,
            time_s,
            wheel_left: p.wheel_left,
            wheel_right: p.wheel_right,
        }
    }
}

/// A camera fix: the frame's bright spots, brightest first (the agent picks
/// the one that is its LED).
#[derive(Serialize, JsonSchema)]
#[schemars(inline)]
struct FixJson {
    candidates: Vec<SpotJson>,
    /// The tick of the frame it was found in.
    frame_tick: u64,
}

/// One bright spot, back-projected to the LED plane (m); quality is its
/// background-subtracted peak brightness.
#[derive(Serialize, JsonSchema)]
#[schemars(inline)]
struct SpotJson {
    quality: f64,
    x: f64,
    y: f64,
}

/// One robot the proximity board sees: its id, centre-to-centre range (m)
/// and bearing from the heading, counter-clockwise (rad).
#[derive(Serialize, JsonSchema)]
#[schemars(inline)]
struct DetectionJson {
    bearing: f64,
    id: AgentId,
    range: f64,
}

// Alphabetical, as above; inlined, as the hand-written schemas had it.
/// The agent's EKF estimate.
#[derive(Serialize, JsonSchema)]
#[schemars(inline)]
struct StateJson {
    omega: f64,
    theta: f64,
    v: f64,
    x: f64,
    y: f64,
}

// Fields in alphabetical order, as the first files' `Value` maps wrote them.
/// The link graph of a tick as [from, to] robot-id pairs.
#[derive(Serialize, JsonSchema)]
#[schemars(title = "swarm.Links")]
struct Links<'a> {
    /// Pairs that touched in this tick's world step.
    contacts: &'a [(AgentId, AgentId)],
    /// Requests for a state sent.
    requests: Vec<[AgentId; 2]>,
    /// States sent.
    states: Vec<[AgentId; 2]>,
    tick: u64,
}

fn links_json<'a>(ids: &[AgentId], snap: &'a TickSnapshot) -> Links<'a> {
    let mut states = Vec::new();
    let mut requests = Vec::new();
    for (id, agent) in ids.iter().zip(&snap.agents) {
        let Some(agent) = agent else { continue };
        states.extend(agent.sent_to.iter().map(|to| [*id, *to]));
        requests.extend(agent.asked.iter().map(|to| [*id, *to]));
    }
    Links {
        contacts: &snap.contacts,
        requests,
        states,
        tick: snap.tick,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::scenario::Scenario;
    use swarm_common::snapshot::RunMode;

    #[test]
    fn viewer_rounding_is_to_the_resolution_and_leaves_what_cannot_be_rounded() {
        let low_bits = (1u64 << 28) - 1;
        for x in [
            0.0,
            1e-7,
            -3.3e-7,
            0.123456789,
            -2.5,
            7.777777777,
            31.9999999,
            -1234.5678,
        ] {
            let r = for_viewers(x);
            let steps = r / POSE_RESOLUTION;
            assert_eq!(steps, steps.round(), "{x}");
            assert!((r - x).abs() <= POSE_RESOLUTION / 2.0, "{x}");
            if x.abs() < 32.0 {
                assert_eq!(r.to_bits() & low_bits, 0, "{x}");
            }
        }
        assert_eq!(for_viewers(-1e-9).to_bits(), 0.0f64.to_bits(), "no −0");
        for x in [1e303, -5e9, f64::INFINITY] {
            assert_eq!(for_viewers(x), x);
            assert_eq!(for_json(x), x);
        }
        assert!(for_viewers(f64::NAN).is_nan() && for_json(f64::NAN).is_nan());
        assert_eq!(for_json(0.1234567), 0.123457);
        assert_eq!(for_json(-2.0000004).to_string(), "-2");
        assert_eq!(for_json(-1e-9).to_bits(), 0.0f64.to_bits(), "no −0");
    }

    /// 41 agents: each writes its estimate and status every third tick, in
    /// turn, and at its keyframes (all at the first report, index t at
    /// tick t with keyframes every 1000 ticks).
    #[test]
    fn above_20_agents_each_writes_its_estimate_and_status_in_turn() {
        let n = 41;
        let scenario = Scenario::grid(n, 1).unwrap();
        let info = RunInfo::new("agent-topics", RunMode::Sim, &scenario);
        let mut encoder = TickEncoder::new(&info, Some(1000), false);
        assert_eq!(agent_topic_every(n), 3);
        for tick in 0..7u64 {
            let agent = AgentSnapshot {
                trust: vec![1.0; n],
                predictability: vec![0.0; n],
                peer_estimates: vec![RobotState::default(); n],
                ..Default::default()
            };
            let snap = TickSnapshot {
                tick,
                time_s: tick as f64 * 0.05,
                truth: vec![RobotState::default(); n],
                agents: vec![Some(agent); n],
                events: Vec::new(),
                contacts: Vec::new(),
            };
            let messages = encoder.tick(&snap).unwrap();
            let of = |first: usize| -> Vec<usize> {
                let mut agents: Vec<usize> = messages
                    .iter()
                    .map(|(channel, _)| channel)
                    .filter(|c| (first..first + n).contains(c))
                    .map(|c| c - first)
                    .collect();
                agents.sort_unstable();
                agents
            };
            let want: Vec<usize> = (0..n)
                .filter(|&i| tick == 0 || i as u64 % 3 == tick % 3 || i as u64 == tick)
                .collect();
            assert_eq!(of(ESTIMATES), want, "estimates at tick {tick}");
            assert_eq!(of(ESTIMATES + n), want, "statuses at tick {tick}");
        }
    }
}
