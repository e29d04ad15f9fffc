//! Domain-side types of the port API that `swarm-common` does not have:
//! what an agent reports with its command, what the world receives, and what
//! a wait returns.

use swarm_common::scenario::MisbehaviourMode;
use swarm_common::{AgentId, Command};

/// What an agent reports to the world with each command: everything the
/// run's statistics, recording, live view and `swarm ctl status` show of it.
pub type Telemetry = swarm_common::snapshot::AgentSnapshot;

/// What the world tells an agent about its misbehaviour with each sensor
/// packet (`swarm ctl misbehave` / `honest` on a running swarm).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ModeControl {
    /// As the scenario says.
    #[default]
    Scenario,
    Honest,
    Misbehave(MisbehaviourMode),
}

impl ModeControl {
    pub fn to_wire(self) -> u32 {
        match self {
            ModeControl::Scenario => 0,
            ModeControl::Honest => 1,
            ModeControl::Misbehave(m) => 2 + mode_index(m),
        }
    }

    /// None for a value no build of this version writes.
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(ModeControl::Scenario),
            1 => Some(ModeControl::Honest),
            v => MisbehaviourMode::ALL
                .get(v as usize - 2)
                .map(|&m| ModeControl::Misbehave(m)),
        }
    }
}

pub(crate) fn mode_index(m: MisbehaviourMode) -> u32 {
    MisbehaviourMode::ALL
        .iter()
        .position(|&x| x == m)
        .expect("every mode is in ALL") as u32
}

/// What an agent reads from one sensors sample.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorSample {
    pub tick: u64,
    pub packet: swarm_common::SensorPacket,
    /// What the world says about its misbehaviour.
    pub mode: ModeControl,
    /// `swarm ctl RUN links`' overrides in force.
    pub links: swarm_common::linkfault::LiveLinks,
}

/// One command sample as the world sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct CommandReport {
    /// The agent whose command service the sample came in on.
    pub agent: AgentId,
    pub tick: u64,
    pub command: Command,
    pub telemetry: Telemetry,
    /// True only if the sample was sent by a publisher port of a node named
    /// `agent-{agent}` (iceoryx2 tells the receiver which port sent a sample)
    /// and the header names the same agent. Each command service allows one
    /// publisher, so while the real agent runs nobody else can publish there.
    pub authentic: bool,
}

/// What `wait_tick` woke up for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// The newest tick announced since the last wait.
    Tick(u64),
    /// The world stopped the run (wins over any pending tick).
    Stop,
    /// Nothing arrived before the timeout, or a signal interrupted the wait
    /// (so the caller can check its own SIGTERM/SIGINT flag).
    Timeout,
}

/// Event id of the `tick` event that announces a tick (the number is in the
/// `clock` sample, see [`crate::wire::WireClock`]).
pub const TICK_EVENT: usize = 0;
/// Event id of the `tick` event that stops the run.
pub const STOP_EVENT: usize = 1;
/// Event id of the `tick` event the world sends once its `done` listener
/// exists: every process waiting for ticks answers with its `done` again, so
/// "ready" is never lost whatever the start order.
pub const HELLO_EVENT: usize = 2;
/// Who sent a `done` notification (its ready, or the answer that completed
/// a tick).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Done {
    Localizer,
    /// The agent at this index of the scenario's agent list.
    Agent(usize),
}

impl Done {
    /// Its iceoryx2 event id: 0 for the localizer, index + 1 for an agent.
    pub fn event_id(self) -> usize {
        match self {
            Done::Localizer => 0,
            Done::Agent(index) => index + 1,
        }
    }

    pub fn from_event_id(id: usize) -> Self {
        match id {
            0 => Done::Localizer,
            i => Done::Agent(i - 1),
        }
    }
}
