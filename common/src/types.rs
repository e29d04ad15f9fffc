//! The messages and states that flow between world, localizer and agents, as
//! domain types (the transport converts them to fixed-size wire types).

use nalgebra::Vector5;
use serde::{Deserialize, Serialize};

/// A robot's id as written in the scenario (1-based in the thesis).
pub type AgentId = u32;

/// Position of an agent in the scenario's `agent_ids` order; algorithms index
/// their per-peer tables with it.
pub type AgentIndex = usize;

/// State of a differential-drive robot, eq 81/94: `[x y θ V ω]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    pub x: f64,
    pub y: f64,
    /// Heading, counter-clockwise from +x (rad).
    pub theta: f64,
    /// Forward speed in the body frame (m/s).
    pub v: f64,
    /// Yaw rate (rad/s).
    pub omega: f64,
}

impl RobotState {
    pub fn at_rest(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta,
            v: 0.0,
            omega: 0.0,
        }
    }

    pub fn to_vector(self) -> Vector5<f64> {
        Vector5::new(self.x, self.y, self.theta, self.v, self.omega)
    }

    pub fn from_vector(v: &Vector5<f64>) -> Self {
        Self {
            x: v[0],
            y: v[1],
            theta: v[2],
            v: v[3],
            omega: v[4],
        }
    }

    /// Its velocity over the ground, `[ẋ, ẏ]` (m/s).
    pub fn ground_velocity(&self) -> [f64; 2] {
        [self.v * self.theta.cos(), self.v * self.theta.sin()]
    }

    pub fn distance_to(&self, other: &RobotState) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    pub fn is_finite(&self) -> bool {
        self.to_vector().iter().all(|c| c.is_finite())
    }
}

/// What an agent asks its robot to do over the next tick (zero-order hold).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Forward speed reference (m/s).
    pub v_ref: f64,
    /// Yaw-rate reference (rad/s).
    pub omega_ref: f64,
}

impl Command {
    pub const STOP: Command = Command {
        v_ref: 0.0,
        omega_ref: 0.0,
    };
}

/// One robot's on-board sensor readings at a tick (3.5: accelerometer, gyro,
/// quantised wheel encoders).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SensorPacket {
    pub tick: u64,
    pub robot: AgentId,
    /// Longitudinal acceleration in the body frame (m/s²).
    pub accel: f64,
    /// Yaw rate (rad/s).
    pub gyro: f64,
    /// Left wheel angular speed from the quantised encoder (rad/s).
    pub wheel_left: f64,
    /// Right wheel angular speed from the quantised encoder (rad/s).
    pub wheel_right: f64,
    /// The proximity board's detections, nearest first (issue 10; empty
    /// when sensing is off).
    pub proximity: Proximity,
    /// Who the radio reaches: the peers within r_vis by true distance,
    /// nearest first (issue 10; empty when sensing is off).
    pub in_reach: InReach,
}

/// Most detections a [`SensorPacket`] carries (a packed crowd has 6 nearest
/// neighbours; the transport's slot is this long).
pub const MAX_DETECTIONS: usize = 8;

/// Most peers a [`SensorPacket`] lists as within radio reach: the nearest
/// ones; far more than the game's d_max links can use.
pub const MAX_IN_REACH: usize = 32;

/// One robot seen by a proximity (infrared range-and-bearing) board, in the
/// sensing robot's frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// The neighbour's id (the board decodes it from the neighbour's emitter).
    pub id: AgentId,
    /// Centre-to-centre distance (m), noisy, never negative.
    pub range: f64,
    /// Direction of the neighbour's centre, counter-clockwise from the
    /// sensing robot's heading, in (−π, π] (rad), noisy.
    pub bearing: f64,
}

impl Detection {
    /// The neighbour's centre in the sensing robot's frame (x ahead, y left).
    pub fn offset(&self) -> [f64; 2] {
        [
            self.range * self.bearing.cos(),
            self.range * self.bearing.sin(),
        ]
    }
}

/// A robot's detections of one tick: a fixed-size slot, `count` used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Proximity {
    count: u8,
    slots: [Detection; MAX_DETECTIONS],
}

impl Proximity {
    /// The first [`MAX_DETECTIONS`] of `detections`.
    pub fn new(detections: &[Detection]) -> Self {
        let mut p = Self::default();
        let count = detections.len().min(MAX_DETECTIONS);
        p.slots[..count].copy_from_slice(&detections[..count]);
        p.count = count as u8;
        p
    }

    pub fn detections(&self) -> &[Detection] {
        &self.slots[..usize::from(self.count).min(MAX_DETECTIONS)]
    }
}

/// The ids the radio reaches in one tick: a fixed-size slot, `count` used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InReach {
    count: u8,
    ids: [AgentId; MAX_IN_REACH],
}

impl InReach {
    /// The first [`MAX_IN_REACH`] of `ids`.
    pub fn new(ids: impl IntoIterator<Item = AgentId>) -> Self {
        let mut r = Self::default();
        for id in ids.into_iter().take(MAX_IN_REACH) {
            r.ids[usize::from(r.count)] = id;
            r.count += 1;
        }
        r
    }

    pub fn ids(&self) -> &[AgentId] {
        &self.ids[..usize::from(self.count).min(MAX_IN_REACH)]
    }
}

/// Header of a camera frame: which robot's LED was lit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameHeader {
    pub tick: u64,
    pub lit_robot: AgentId,
    pub width: u32,
    pub height: u32,
}

/// Most candidate spots a [`Fix`] carries.
pub const FIX_CANDIDATES: usize = 4;

/// One bright spot of a camera frame, back-projected to the LED plane.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FixCandidate {
    pub x: f64,
    pub y: f64,
    /// Background-subtracted peak brightness of the spot (grey levels);
    /// higher is better.
    pub quality: f64,
}

/// An absolute position fix from the overhead camera: the bright spots of
/// the frame in which `robot`'s LED was lit, brightest first. The camera
/// cannot tell the LED from a reflection; the robot's agent, which has a
/// prediction of where it is, picks the candidate (data association).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Fix {
    /// Tick of the frame the fix was computed from.
    pub tick: u64,
    pub robot: AgentId,
    /// The first `len` entries are the candidates, by falling quality.
    pub candidates: [FixCandidate; FIX_CANDIDATES],
    pub len: u8,
}

impl Fix {
    /// A fix with the first [`FIX_CANDIDATES`] of `candidates` (given
    /// brightest first); `None` if there are none.
    pub fn new(tick: u64, robot: AgentId, candidates: &[FixCandidate]) -> Option<Self> {
        if candidates.is_empty() {
            return None;
        }
        let len = candidates.len().min(FIX_CANDIDATES);
        let mut fix = Self {
            tick,
            robot,
            len: len as u8,
            ..Self::default()
        };
        fix.candidates[..len].copy_from_slice(&candidates[..len]);
        Some(fix)
    }

    /// A fix with one candidate.
    pub fn single(tick: u64, robot: AgentId, x: f64, y: f64, quality: f64) -> Self {
        let mut fix = Self {
            tick,
            robot,
            len: 1,
            ..Self::default()
        };
        fix.candidates[0] = FixCandidate { x, y, quality };
        fix
    }

    /// The candidates, brightest first.
    pub fn candidates(&self) -> &[FixCandidate] {
        &self.candidates[..usize::from(self.len).min(FIX_CANDIDATES)]
    }

    /// The brightest candidate (what a brightest-spot localizer would report).
    pub fn best(&self) -> FixCandidate {
        self.candidates[0]
    }
}

/// The data an agent sends on an out-link (6.3, "the variables that are
/// transferred by node i"): its state, its trust row, its hops to the leader
/// and its in-degree.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PeerState {
    pub from: AgentId,
    pub to: AgentId,
    /// Tick at which it was sent.
    pub tick: u64,
    pub state: RobotState,
    /// Sender's trust in every agent, in `agent_ids` order.
    pub trust: Vec<f64>,
    pub hops: u32,
    pub in_degree: u32,
}

/// A request for data on the next tick, carrying the requester's in-degree
/// (eq 196 needs it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Request {
    pub from: AgentId,
    pub to: AgentId,
    pub tick: u64,
    pub in_degree: u32,
}
