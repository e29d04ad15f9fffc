//! What a run looks like tick by tick, for the recording, the report and the
//! live view. `swarm sim` and the world process both produce these, from the
//! same quantities, so a recording does not depend on how the run was made.

use crate::results::{AgentCounters, EventRecord};
use crate::scenario::Scenario;
use crate::{AgentId, RobotState};
use serde::{Deserialize, Serialize};

/// Facts about a run that do not change tick by tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub run_id: String,
    /// "sim", "lockstep" or "realtime".
    pub mode: String,
    /// The resolved scenario (every command-line override folded in): enough
    /// to reproduce the run.
    pub scenario: Scenario,
    /// Version of the swarm tool that made the run.
    pub version: String,
}

impl RunInfo {
    pub fn new(run_id: &str, mode: &str, scenario: &Scenario) -> Self {
        Self {
            run_id: run_id.into(),
            mode: mode.into(),
            scenario: scenario.clone(),
            version: env!("CARGO_PKG_VERSION").into(),
        }
    }
}

/// One tick of a run. Robots and agents are in `scenario.agent_ids()` order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TickSnapshot {
    pub tick: u64,
    /// tick · dt (s).
    pub time_s: f64,
    /// Every robot's true state at the start of the tick (time_s), the state
    /// its agent's sensors of this tick were taken from.
    pub truth: Vec<RobotState>,
    /// What each agent reported after its step at this tick; None when its
    /// process is dead or its report did not arrive this tick.
    pub agents: Vec<Option<AgentSnapshot>>,
    /// Kills, restarts, rejoins and misbehaviour changes at this tick.
    pub events: Vec<EventRecord>,
    /// Pairs of robots that came into contact during this tick's world step.
    pub contacts: Vec<(AgentId, AgentId)>,
}

/// One agent's state after its step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentSnapshot {
    /// Its misbehaviour mode in force at this tick (DESIGN.md names), or None
    /// when honest.
    pub mode: Option<String>,
    /// Its own EKF estimate.
    pub estimate: RobotState,
    /// Hop count to the leader.
    pub hops: u32,
    /// Its trust in every agent, in [-1, 1] (its own entry is 1).
    pub trust: Vec<f64>,
    /// Its predictability of every agent, in [0, 1].
    pub predictability: Vec<f64>,
    /// Its estimate of every robot's pose (its own entry is its EKF estimate).
    pub peer_estimates: Vec<RobotState>,
    /// The agents it asked for data at this tick (in-links).
    pub asked: Vec<AgentId>,
    /// The agents it sent its state to at this tick (out-links).
    pub sent_to: Vec<AgentId>,
    /// Cumulative counters of this process (reset by a restart).
    pub counters: AgentCounters,
}

/// A camera frame as rendered (mono8, row-major).
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    pub tick: u64,
    /// The robot whose LED is lit.
    pub lit: AgentId,
    pub width: u32,
    pub height: u32,
    pub pixels: &'a [u8],
}

/// Where the world of a `swarm run` writes its [`LiveStatus`] (a few times
/// a second), in the run directory.
pub const LIVE_STATUS_FILE: &str = "live.json";

/// The world's view of a running swarm, for `swarm ctl status`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiveStatus {
    pub tick: u64,
    pub ticks: u64,
    pub localizer_alive: bool,
    pub alive: Vec<bool>,
    /// What each live agent last reported.
    pub agents: Vec<Option<AgentSnapshot>>,
    pub events: Vec<EventRecord>,
}
