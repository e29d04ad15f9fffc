//! Fixed-size `#[repr(C)]` wire types and their conversions to the domain
//! types of `swarm-common`.
//!
//! Why this shape:
//! - iceoryx2 sends these types zero-copy: the publisher writes them straight
//!   into shared memory and the subscriber reads them there, so they must be
//!   plain data (`ZeroCopySend`, no pointers, no `Vec`).
//! - Every padding byte is an explicit `reserved` field set to 0, so no
//!   uninitialised byte ever reaches shared memory and the layout is the same
//!   on every build; `const _: () = assert!(size_of::<T>() == N)` pins it.
//! - `version` (always [`WIRE_VERSION`]) lets a receiver drop a sample written
//!   by an incompatible build instead of misreading it. The `type_name`s carry
//!   the version too, so mixing builds usually fails earlier, at service open,
//!   with `IncompatibleTypes`.
//! - Variable-length data (trust rows, pixels, the per-robot sensor packets)
//!   is the sample's slice payload, with one of these types as its user
//!   header.
//!
//! Numbers are carried bit for bit: f64 fields are stored as f64 and copied,
//! never formatted or rounded, so −0.0, subnormals, infinities and NaNs
//! (including their payload bits) arrive unchanged. NaN is *carried, not
//! rejected*: the transport is transparent, and judging a peer's numbers
//! (finite, in range) is the receiving agent's validation, which counts what it
//! drops (DESIGN.md, "Agent").

use iceoryx2::prelude::*;
use swarm_common::{
    AgentId, Command, Detection, FIX_CANDIDATES, Fix, FixCandidate, FrameHeader, InReach,
    MAX_DETECTIONS, MAX_IN_REACH, PeerState, Proximity, Request, RobotState, SensorPacket,
};

use crate::messages::{ModeControl, SensorSample, Telemetry, mode_index};
use swarm_common::linkfault::{Burst, LinkOverride, LinkSettings, LiveLinks, MAX_LIVE_LINKS};
use swarm_common::results::AgentCounters;
use swarm_common::scenario::MisbehaviourMode;

/// The version every wire type carries. Bump it (and the `type_name`s) when
/// a layout or meaning changes.
pub const WIRE_VERSION: u32 = 3;

/// Inbox message kinds ([`InboxHeader::kind`]).
pub const KIND_STATE: u32 = 0;
pub const KIND_REQUEST: u32 = 1;

/// Number of telemetry counters in a command.
pub const COUNTERS: usize = AgentCounters::COUNT;

/// `[x y θ V ω]` (eq 81) on the wire.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v1.WireState")]
pub struct WireState {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub omega: f64,
}
const _: () = assert!(size_of::<WireState>() == 40);

impl From<RobotState> for WireState {
    fn from(s: RobotState) -> Self {
        Self {
            x: s.x,
            y: s.y,
            theta: s.theta,
            v: s.v,
            omega: s.omega,
        }
    }
}

impl From<WireState> for RobotState {
    fn from(s: WireState) -> Self {
        Self {
            x: s.x,
            y: s.y,
            theta: s.theta,
            v: s.v,
            omega: s.omega,
        }
    }
}

/// User header of a `sensors` sample; the payload is `n` [`WireSensor`]s,
/// one per robot in scenario order.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v2.SensorsHeader")]
pub struct SensorsHeader {
    pub version: u32,
    pub n: u32,
    pub tick: u64,
    /// How many of `live_links` are used.
    pub live_count: u32,
    pub reserved: u32,
    /// `swarm ctl RUN links`' overrides, the same for every agent.
    pub live_links: [WireLinkOverride; MAX_LIVE_LINKS],
}
const _: () = assert!(size_of::<SensorsHeader>() == 24 + 80 * MAX_LIVE_LINKS);

/// A [`LinkOverride`] on the wire: `given` says which parameters (and ends)
/// it sets, as `LINK_*` bits.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v1.WireLinkOverride")]
pub struct WireLinkOverride {
    pub given: u32,
    pub from: u32,
    pub to: u32,
    pub delay: u32,
    pub jitter: u32,
    pub reserved: u32,
    pub loss: f64,
    pub duplicate: f64,
    pub reorder: f64,
    /// enter_bad, leave_bad, loss_good, loss_bad.
    pub burst: [f64; 4],
}
const _: () = assert!(size_of::<WireLinkOverride>() == 80);

pub const LINK_FROM: u32 = 1;
pub const LINK_TO: u32 = 1 << 1;
pub const LINK_LOSS: u32 = 1 << 2;
pub const LINK_BURST: u32 = 1 << 3;
pub const LINK_DELAY: u32 = 1 << 4;
pub const LINK_JITTER: u32 = 1 << 5;
pub const LINK_DUPLICATE: u32 = 1 << 6;
pub const LINK_REORDER: u32 = 1 << 7;

impl SensorsHeader {
    /// The header of `tick`'s sample for `n` robots with the live overrides
    /// (at most [`MAX_LIVE_LINKS`], each one robot or any on a side, as
    /// [`LiveLinks::add`] makes them; more are cut off).
    pub fn new(n: usize, tick: u64, live: &LiveLinks) -> Self {
        let mut h = Self {
            version: WIRE_VERSION,
            n: n as u32,
            tick,
            live_count: live.overrides.len().min(MAX_LIVE_LINKS) as u32,
            reserved: 0,
            live_links: [WireLinkOverride::default(); MAX_LIVE_LINKS],
        };
        for (w, o) in h.live_links.iter_mut().zip(&live.overrides) {
            *w = WireLinkOverride::from(o);
        }
        h
    }

    /// The live overrides, checked as `swarm ctl` checks them.
    pub fn live_links(&self) -> Result<LiveLinks, Malformed> {
        let count = self.live_count as usize;
        if count > MAX_LIVE_LINKS {
            return Err(Malformed::Links(format!(
                "{count} live overrides, at most {MAX_LIVE_LINKS}"
            )));
        }
        let overrides = self.live_links[..count]
            .iter()
            .map(|w| {
                let o = LinkOverride::from(w);
                match o.problems(&LinkSettings::default()).first() {
                    Some((key, message)) => Err(Malformed::Links(format!("{key} {message}"))),
                    None => Ok(o),
                }
            })
            .collect::<Result<_, _>>()?;
        Ok(LiveLinks { overrides })
    }
}

impl From<&LinkOverride> for WireLinkOverride {
    fn from(o: &LinkOverride) -> Self {
        let mut w = Self::default();
        let mut give = |bit: u32, set: bool| {
            if set {
                w.given |= bit;
            }
        };
        give(LINK_FROM, !o.from.is_empty());
        give(LINK_TO, !o.to.is_empty());
        give(LINK_LOSS, o.loss.is_some());
        give(LINK_BURST, o.burst.is_some());
        give(LINK_DELAY, o.delay.is_some());
        give(LINK_JITTER, o.jitter.is_some());
        give(LINK_DUPLICATE, o.duplicate.is_some());
        give(LINK_REORDER, o.reorder.is_some());
        w.from = o.from.first().copied().unwrap_or(0);
        w.to = o.to.first().copied().unwrap_or(0);
        w.loss = o.loss.unwrap_or(0.0);
        w.delay = o.delay.unwrap_or(0);
        w.jitter = o.jitter.unwrap_or(0);
        w.duplicate = o.duplicate.unwrap_or(0.0);
        w.reorder = o.reorder.unwrap_or(0.0);
        if let Some(b) = o.burst {
            w.burst = [b.enter_bad, b.leave_bad, b.loss_good, b.loss_bad];
        }
        w
    }
}

impl From<&WireLinkOverride> for LinkOverride {
    fn from(w: &WireLinkOverride) -> Self {
        let given = |bit: u32| w.given & bit != 0;
        let [enter_bad, leave_bad, loss_good, loss_bad] = w.burst;
        Self {
            from: given(LINK_FROM).then_some(w.from).into_iter().collect(),
            to: given(LINK_TO).then_some(w.to).into_iter().collect(),
            start: 0.0,
            end: None,
            loss: given(LINK_LOSS).then_some(w.loss),
            burst: given(LINK_BURST).then_some(Burst {
                enter_bad,
                leave_bad,
                loss_good,
                loss_bad,
            }),
            delay: given(LINK_DELAY).then_some(w.delay),
            jitter: given(LINK_JITTER).then_some(w.jitter),
            duplicate: given(LINK_DUPLICATE).then_some(w.duplicate),
            reorder: given(LINK_REORDER).then_some(w.reorder),
        }
    }
}

/// One proximity detection on the wire.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v1.WireDetection")]
pub struct WireDetection {
    pub id: u32,
    pub reserved: u32,
    pub range: f64,
    pub bearing: f64,
}
const _: () = assert!(size_of::<WireDetection>() == 24);

/// One robot's [`SensorPacket`] on the wire: the proximity detections and the
/// ids in radio reach in fixed-size slots, `*_count` of them used (a count
/// beyond the slot is read as the slot's length).
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v3.WireSensor")]
pub struct WireSensor {
    pub tick: u64,
    pub robot: u32,
    /// [`crate::ModeControl`] on the wire: what the world tells this robot's
    /// agent about its misbehaviour.
    pub mode_control: u32,
    pub accel: f64,
    pub gyro: f64,
    pub wheel_left: f64,
    pub wheel_right: f64,
    pub detection_count: u32,
    pub in_reach_count: u32,
    pub detections: [WireDetection; MAX_DETECTIONS],
    pub in_reach: [u32; MAX_IN_REACH],
}
const _: () = assert!(size_of::<WireSensor>() == 56 + 24 * MAX_DETECTIONS + 4 * MAX_IN_REACH);

impl From<&SensorPacket> for WireSensor {
    fn from(p: &SensorPacket) -> Self {
        let mut w = Self {
            tick: p.tick,
            robot: p.robot,
            mode_control: 0,
            accel: p.accel,
            gyro: p.gyro,
            wheel_left: p.wheel_left,
            wheel_right: p.wheel_right,
            ..Self::default()
        };
        let detections = p.proximity.detections();
        w.detection_count = detections.len() as u32;
        for (slot, d) in w.detections.iter_mut().zip(detections) {
            *slot = WireDetection {
                id: d.id,
                reserved: 0,
                range: d.range,
                bearing: d.bearing,
            };
        }
        let reach = p.in_reach.ids();
        w.in_reach_count = reach.len() as u32;
        w.in_reach[..reach.len()].copy_from_slice(reach);
        w
    }
}

impl From<&WireSensor> for SensorPacket {
    fn from(w: &WireSensor) -> Self {
        let mut detections = [Detection::default(); MAX_DETECTIONS];
        let n = (w.detection_count as usize).min(MAX_DETECTIONS);
        for (slot, d) in detections.iter_mut().zip(&w.detections[..n]) {
            *slot = Detection {
                id: d.id,
                range: d.range,
                bearing: d.bearing,
            };
        }
        let reach = (w.in_reach_count as usize).min(MAX_IN_REACH);
        Self {
            tick: w.tick,
            robot: w.robot,
            accel: w.accel,
            gyro: w.gyro,
            wheel_left: w.wheel_left,
            wheel_right: w.wheel_right,
            proximity: Proximity::new(&detections[..n]),
            in_reach: InReach::new(w.in_reach[..reach].iter().copied()),
        }
    }
}

/// User header of a `frame` sample; the payload is `width * height` bytes of
/// 8-bit grey, row-major.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("swarm.v1.FrameWireHeader")]
pub struct FrameWireHeader {
    pub version: u32,
    pub lit_robot: u32,
    pub tick: u64,
    pub width: u32,
    pub height: u32,
}
const _: () = assert!(size_of::<FrameWireHeader>() == 24);

impl From<&FrameHeader> for FrameWireHeader {
    fn from(h: &FrameHeader) -> Self {
        Self {
            version: WIRE_VERSION,
            lit_robot: h.lit_robot,
            tick: h.tick,
            width: h.width,
            height: h.height,
        }
    }
}

impl From<&FrameWireHeader> for FrameHeader {
    fn from(h: &FrameWireHeader) -> Self {
        Self {
            tick: h.tick,
            lit_robot: h.lit_robot,
            width: h.width,
            height: h.height,
        }
    }
}

/// One candidate spot of a [`WireFix`].
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v2.WireFixCandidate")]
pub struct WireFixCandidate {
    pub x: f64,
    pub y: f64,
    pub quality: f64,
}

/// A `fix` sample: the localizer's answer for one frame, up to
/// [`FIX_CANDIDATES`] spots brightest first. `count = 0` means "no fix"
/// (robot out of view, every spot too dim); unused candidates are 0.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v2.WireFix")]
pub struct WireFix {
    pub version: u32,
    pub robot: u32,
    /// Tick of the frame the fix was computed from.
    pub tick: u64,
    pub count: u32,
    pub reserved: u32,
    pub candidates: [WireFixCandidate; FIX_CANDIDATES],
}
const _: () = assert!(size_of::<WireFix>() == 24 + 24 * FIX_CANDIDATES);

impl WireFix {
    /// The answer for frame `tick` of `robot`: its candidates, or "no fix".
    /// `tick` and `robot` name the frame; `fix.tick` and `fix.robot` are not
    /// read.
    pub fn new(tick: u64, robot: AgentId, fix: Option<&Fix>) -> Self {
        let mut w = Self {
            version: WIRE_VERSION,
            robot,
            tick,
            ..Self::default()
        };
        if let Some(f) = fix {
            let candidates = f.candidates();
            w.count = candidates.len() as u32;
            for (slot, c) in w.candidates.iter_mut().zip(candidates) {
                *slot = WireFixCandidate {
                    x: c.x,
                    y: c.y,
                    quality: c.quality,
                };
            }
        }
        w
    }

    /// The fix, `None` for "no fix"; a count beyond [`FIX_CANDIDATES`] is
    /// read as [`FIX_CANDIDATES`].
    pub fn to_fix(&self) -> Option<Fix> {
        let n = (self.count as usize).min(FIX_CANDIDATES);
        let mut candidates = [FixCandidate::default(); FIX_CANDIDATES];
        for (slot, c) in candidates.iter_mut().zip(&self.candidates[..n]) {
            *slot = FixCandidate {
                x: c.x,
                y: c.y,
                quality: c.quality,
            };
        }
        Fix::new(self.tick, self.robot, &candidates[..n])
    }
}

/// User header of an `agent/{id}/inbox` sample. The payload is the sender's
/// trust row (`n` f64, scenario order) for [`KIND_STATE`] and empty for
/// [`KIND_REQUEST`]; `hops` and `state` are 0 in a request.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v1.InboxHeader")]
pub struct InboxHeader {
    pub version: u32,
    pub kind: u32,
    pub from: u32,
    pub to: u32,
    pub tick: u64,
    pub hops: u32,
    pub in_degree: u32,
    pub state: WireState,
}
const _: () = assert!(size_of::<InboxHeader>() == 72);

impl InboxHeader {
    pub fn for_state(m: &PeerState) -> Self {
        Self {
            version: WIRE_VERSION,
            kind: KIND_STATE,
            from: m.from,
            to: m.to,
            tick: m.tick,
            hops: m.hops,
            in_degree: m.in_degree,
            state: m.state.into(),
        }
    }

    pub fn for_request(m: &Request) -> Self {
        Self {
            version: WIRE_VERSION,
            kind: KIND_REQUEST,
            from: m.from,
            to: m.to,
            tick: m.tick,
            hops: 0,
            in_degree: m.in_degree,
            state: WireState::default(),
        }
    }
}

/// What an inbox sample decodes to.
#[derive(Clone, Debug, PartialEq)]
pub enum InboxMessage {
    State(PeerState),
    Request(Request),
}

/// Why a received sample was dropped instead of handed to the caller.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Malformed {
    #[error("wire version {0}, expected {WIRE_VERSION}")]
    Version(u32),
    #[error("payload has {got} elements, expected {expected}")]
    Length { expected: usize, got: usize },
    #[error("unknown inbox message kind {0}")]
    Kind(u32),
    #[error("addressed to agent {got}, this inbox belongs to agent {expected}")]
    Recipient { expected: AgentId, got: AgentId },
    #[error("sent by robot {got} where robot {expected} was expected")]
    Robot { expected: AgentId, got: AgentId },
    #[error("unknown misbehaviour mode {0}")]
    Mode(u32),
    #[error("live link override: {0}")]
    Links(String),
}

fn check_version(version: u32) -> Result<(), Malformed> {
    if version == WIRE_VERSION {
        Ok(())
    } else {
        Err(Malformed::Version(version))
    }
}

fn check_len(expected: usize, got: usize) -> Result<(), Malformed> {
    if expected == got {
        Ok(())
    } else {
        Err(Malformed::Length { expected, got })
    }
}

impl InboxMessage {
    /// Decodes an inbox sample for agent `me` in a swarm of `n` agents.
    pub fn decode(
        h: &InboxHeader,
        trust: &[f64],
        me: AgentId,
        n: usize,
    ) -> Result<Self, Malformed> {
        check_version(h.version)?;
        if h.to != me {
            return Err(Malformed::Recipient {
                expected: me,
                got: h.to,
            });
        }
        match h.kind {
            KIND_STATE => {
                check_len(n, trust.len())?;
                Ok(Self::State(PeerState {
                    from: h.from,
                    to: h.to,
                    tick: h.tick,
                    state: h.state.into(),
                    trust: trust.to_vec(),
                    hops: h.hops,
                    in_degree: h.in_degree,
                }))
            }
            KIND_REQUEST => {
                check_len(0, trust.len())?;
                Ok(Self::Request(Request {
                    from: h.from,
                    to: h.to,
                    tick: h.tick,
                    in_degree: h.in_degree,
                }))
            }
            k => Err(Malformed::Kind(k)),
        }
    }

    pub fn from(&self) -> AgentId {
        match self {
            Self::State(m) => m.from,
            Self::Request(m) => m.from,
        }
    }
}

/// User header of an `agent/{id}/command` sample; the payload is one
/// [`WirePeerRow`] per agent (scenario order): the agent's view of each peer,
/// which the world records with the run's statistics.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v4.CommandHeader")]
pub struct CommandHeader {
    pub version: u32,
    pub agent: u32,
    pub tick: u64,
    pub v_ref: f64,
    pub omega_ref: f64,
    pub estimate: WireState,
    pub hops: u32,
    /// 0 honest, 1 + index in `MisbehaviourMode::ALL` otherwise.
    pub mode: u32,
    pub counters: [u64; COUNTERS],
}
const _: () = assert!(size_of::<CommandHeader>() == 80 + 8 * COUNTERS);

/// [`WirePeerRow::links`] bit: the agent asked this peer for data this tick.
pub const LINK_ASKED: u32 = 1;
/// [`WirePeerRow::links`] bit: the agent sent this peer its state this tick.
pub const LINK_SENT: u32 = 2;

/// An agent's view of one peer, in its command's payload.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("swarm.v2.WirePeerRow")]
pub struct WirePeerRow {
    pub trust: f64,
    pub predictability: f64,
    pub estimate: WireState,
    pub links: u32,
    pub reserved: u32,
}
const _: () = assert!(size_of::<WirePeerRow>() == 64);

impl CommandHeader {
    pub fn new(agent: AgentId, tick: u64, command: Command, t: &Telemetry) -> Self {
        Self {
            version: WIRE_VERSION,
            agent,
            tick,
            v_ref: command.v_ref,
            omega_ref: command.omega_ref,
            estimate: t.estimate.into(),
            hops: t.hops,
            mode: t
                .mode
                .as_deref()
                .and_then(|m| m.parse::<MisbehaviourMode>().ok())
                .map_or(0, |m| 1 + mode_index(m)),
            counters: t.counters.to_array(),
        }
    }

    /// The command and telemetry, for the swarm `ids`.
    pub fn decode(
        &self,
        rows: &[WirePeerRow],
        ids: &[AgentId],
    ) -> Result<(Command, Telemetry), Malformed> {
        check_version(self.version)?;
        check_len(ids.len(), rows.len())?;
        let mode = match self.mode {
            0 => None,
            m => Some(
                MisbehaviourMode::ALL
                    .get(m as usize - 1)
                    .ok_or(Malformed::Mode(m))?
                    .name()
                    .to_string(),
            ),
        };
        let linked = |bit: u32| -> Vec<AgentId> {
            rows.iter()
                .zip(ids)
                .filter(|(r, _)| r.links & bit != 0)
                .map(|(_, &id)| id)
                .collect()
        };
        Ok((
            Command {
                v_ref: self.v_ref,
                omega_ref: self.omega_ref,
            },
            Telemetry {
                mode,
                estimate: self.estimate.into(),
                hops: self.hops,
                trust: rows.iter().map(|r| r.trust).collect(),
                predictability: rows.iter().map(|r| r.predictability).collect(),
                peer_estimates: rows.iter().map(|r| r.estimate.into()).collect(),
                asked: linked(LINK_ASKED),
                sent_to: linked(LINK_SENT),
                counters: AgentCounters::from_array(self.counters),
            },
        ))
    }
}

/// The payload rows of a command with telemetry `t`, for the swarm `ids`.
/// `t.trust` must have one entry per agent; a missing predictability or
/// estimate entry is sent as 0.
pub fn peer_rows<'a>(
    t: &'a Telemetry,
    ids: &'a [AgentId],
) -> impl Iterator<Item = WirePeerRow> + 'a {
    ids.iter().enumerate().map(move |(j, id)| WirePeerRow {
        trust: t.trust[j],
        predictability: t.predictability.get(j).copied().unwrap_or(0.0),
        estimate: t.peer_estimates.get(j).copied().unwrap_or_default().into(),
        links: if t.asked.contains(id) { LINK_ASKED } else { 0 }
            | if t.sent_to.contains(id) { LINK_SENT } else { 0 },
        reserved: 0,
    })
}

/// A `clock` sample: the tick the `tick` event announces, or the stop.
///
/// Why the tick number is not the event id: iceoryx2 0.10's event state is a
/// counting bit set with one `AtomicU64` per event id in every listener's
/// shared memory, and each wait scans all of them. Ids up to 2^31 would be
/// 16 GiB per listener. So the event only wakes (id [`crate::TICK_EVENT`] or
/// [`crate::STOP_EVENT`]) and this sample, published just before the
/// notification, says which tick it is.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("swarm.v1.WireClock")]
pub struct WireClock {
    pub version: u32,
    /// 1 when the world stops the run; `tick` is then the last tick.
    pub stop: u32,
    pub tick: u64,
}
const _: () = assert!(size_of::<WireClock>() == 16);

/// Checks a sensors sample and picks robot `me` (at `index` in scenario order).
pub fn decode_sensors(
    h: &SensorsHeader,
    packets: &[WireSensor],
    index: usize,
    me: AgentId,
    n: usize,
) -> Result<SensorSample, Malformed> {
    check_version(h.version)?;
    check_len(n, packets.len())?;
    check_len(n, h.n as usize)?;
    let p = &packets[index];
    if p.robot != me {
        return Err(Malformed::Robot {
            expected: me,
            got: p.robot,
        });
    }
    let mode = ModeControl::from_wire(p.mode_control).ok_or(Malformed::Mode(p.mode_control))?;
    Ok(SensorSample {
        tick: h.tick,
        packet: p.into(),
        mode,
        links: h.live_links()?,
    })
}

/// Checks a frame sample's header against its payload.
pub fn decode_frame(h: &FrameWireHeader, pixels: &[u8]) -> Result<FrameHeader, Malformed> {
    check_version(h.version)?;
    check_len(h.width as usize * h.height as usize, pixels.len())?;
    Ok(h.into())
}

/// Wire types whose every byte belongs to a field and for which every bit
/// pattern is a valid value: `#[repr(C)]` structs of integers, floats and
/// arrays of them, without implicit padding (the size asserts above pin
/// each layout). Their bytes can be copied out of a sample and back into
/// another one unchanged, which is how `swarm-bridge` carries samples to
/// another host bit for bit (see [`crate::relay`]).
///
/// # Safety
///
/// Implement only for types as described: no padding byte, no pointer, no
/// field with invalid bit patterns (`bool`, enums, references).
pub unsafe trait Plain: Copy + 'static {}

// SAFETY: every type below is `#[repr(C)]`, made of u32/u64/f64 fields and
// arrays of such types, and its size assert proves there is no padding.
unsafe impl Plain for WireState {}
// SAFETY: as above.
unsafe impl Plain for WireLinkOverride {}
// SAFETY: as above.
unsafe impl Plain for SensorsHeader {}
// SAFETY: as above.
unsafe impl Plain for WireDetection {}
// SAFETY: as above.
unsafe impl Plain for WireSensor {}
// SAFETY: as above.
unsafe impl Plain for WireFixCandidate {}
// SAFETY: as above.
unsafe impl Plain for WireFix {}
// SAFETY: as above.
unsafe impl Plain for InboxHeader {}
// SAFETY: as above.
unsafe impl Plain for CommandHeader {}
// SAFETY: as above.
unsafe impl Plain for WirePeerRow {}
// SAFETY: as above.
unsafe impl Plain for WireClock {}
// SAFETY: a float, every bit pattern valid.
unsafe impl Plain for f64 {}

/// The bytes of `values`.
pub fn plain_bytes<T: Plain>(values: &[T]) -> &[u8] {
    // SAFETY: `T: Plain` has no padding, so all `size_of_val` bytes are
    // initialised; the slice borrows `values`.
    unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), size_of_val(values)) }
}

/// The values in `bytes` (any alignment); `None` unless `bytes` holds a
/// whole number of `T`.
pub fn plain_from_bytes<T: Plain + Default>(bytes: &[u8]) -> Option<Vec<T>> {
    let size = size_of::<T>();
    if size == 0 || !bytes.len().is_multiple_of(size) {
        return None;
    }
    let mut out = vec![T::default(); bytes.len() / size];
    // SAFETY: `out` has room for exactly `bytes.len()` bytes, the regions do
    // not overlap, and every bit pattern is a valid `T` (`Plain`).
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), out.as_mut_ptr().cast::<u8>(), bytes.len());
    }
    Some(out)
}

/// One `T` from exactly `size_of::<T>()` bytes.
pub fn plain_one<T: Plain + Default>(bytes: &[u8]) -> Option<T> {
    match plain_from_bytes::<T>(bytes)?.as_slice() {
        [one] => Some(*one),
        _ => None,
    }
}
