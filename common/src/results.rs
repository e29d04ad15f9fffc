//! `summary.json`: the machine-readable result of a run, and the collector
//! that builds it tick by tick (shared by `swarm sim` and the multi-process
//! run so both report the same figures the same way).
//!
//! `ground_truth_sha256` is SHA-256 over every robot's true state at every
//! tick 0..=ticks (the start poses, then the state after each world step):
//! tick-major, robots in `agent_ids` order, each state as x, y, θ, V, ω, each
//! an f64 as its 8 little-endian IEEE-754 bytes.

use crate::scenario::{Scenario, Target, TrustConfig};
use crate::{AgentId, RobotState};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, BTreeSet, HashMap};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub run_id: String,
    /// "sim", "lockstep" or "realtime".
    pub mode: String,
    pub scenario: String,
    pub seed: u64,
    pub dt: f64,
    pub ticks: u64,
    pub agent_ids: Vec<AgentId>,
    pub misbehaving: Vec<AgentId>,
    /// Whether trust was in force (`--no-trust` holds every t at 1).
    pub trust_enabled: bool,
    /// Contact events (a pair coming within 2·r_robot) between two honest robots.
    pub collisions: u64,
    /// Contact events between any two robots.
    pub collisions_any: u64,
    /// Smallest centre distance between two honest robots over the run (m);
    /// null with fewer than two honest robots.
    pub min_distance_m: Option<f64>,
    /// Smallest centre distance between an honest and a misbehaving robot (m);
    /// null without misbehaving robots.
    pub min_distance_to_misbehaving_m: Option<f64>,
    /// Near misses: (tick, honest robot, misbehaving robot) triples closer
    /// than 3·r_robot (1.5× the contact distance).
    pub near_miss_ticks: u64,
    /// Per agent (`agent_ids` order): its closest approach to any
    /// misbehaving robot (m); null for misbehaving agents or without any.
    pub closest_approach_to_misbehaving_m: Vec<Option<f64>>,
    /// Smallest trust each agent had in each other over the run: row =
    /// observer, column = target, in `agent_ids` order.
    pub trust_min: Vec<Vec<f64>>,
    pub trust_final: Vec<Vec<f64>>,
    pub messages: Messages,
    /// Peer messages (states + requests) each agent sent, in `agent_ids` order.
    pub peer_sent_by_agent: Vec<u64>,
    /// Per misbehaving agent: when and how well the honest agents caught it.
    pub detection: Vec<Detection>,
    /// Ordered honest–honest pairs (observer, target) whose final trust is negative.
    pub false_positive_pairs: u64,
    /// Ordered honest–honest pairs whose trust went below 0 at some time:
    /// honest robots caught, even if forgiven later (as `caught` counts a
    /// misbehaving one). Absent from summaries written before it existed.
    #[serde(default)]
    pub false_positive_pairs_any_time: u64,
    /// Ordered honest–honest pairs (asker, asked) in which the asker asked
    /// at least [`TrustConfig::UNRESPONSIVE_ASKS`] times over
    /// `trust.unresponsive_s` without an answer in between while the asked
    /// robot's agent was alive: a live robot that looked unresponsive to
    /// another (should be 0).
    #[serde(default)]
    pub unanswered_honest_pairs: u64,
    pub max_in_degree: u32,
    pub max_out_degree: u32,
    /// (agent, tick) pairs in which an agent sent more states than its chosen
    /// out-degree or more requests than its chosen in-degree (should be 0).
    pub link_violations: u64,
    /// Position RMSE of the honest agents' own EKF estimate against truth (m).
    pub ekf_position_rmse_m: f64,
    /// Position RMSE of the honest agents' estimates of every other robot
    /// (eqs 183–184) against truth (m).
    #[serde(default)]
    pub peer_estimate_rmse_m: f64,
    /// The same per agent, in `agent_ids` order (0 for a misbehaving agent
    /// or one that never answered).
    #[serde(default)]
    pub peer_estimate_rmse_by_agent_m: Vec<f64>,
    pub ground_truth_sha256: String,
    /// Realtime mode: agent commands that missed their tick (0 otherwise).
    pub deadline_misses: u64,
    /// Commands that did not come from their agent's own publisher (dropped).
    pub forged_commands: u64,
    /// Agent reports the world dropped because their telemetry failed
    /// [`crate::snapshot::AgentSnapshot::validate`].
    #[serde(default)]
    pub invalid_telemetry: u64,
    /// Scheduled faults (and rejoins) as they happened.
    #[serde(default)]
    pub events: Vec<EventRecord>,
    /// Per restart: ticks from the restart to the rejoin (its first fix).
    #[serde(default)]
    pub rejoin_ticks: Vec<u64>,
    /// Ticks, summed over the agents, in which the safety layer changed a
    /// command to keep a barrier or to escape a robot coming at it (0 with
    /// the safety layer off).
    #[serde(default)]
    pub safety_interventions: u64,
    /// The leader's distance to its last waypoint at the end (m); null
    /// when it has none (it holds formation).
    #[serde(default)]
    pub leader_goal_distance_m: Option<f64>,
    /// The groups the robots form at the end, two robots in one group when a
    /// chain of robots closer than r_vis (eq 177, true distances) joins
    /// them: 1 is a connected formation.
    #[serde(default)]
    pub groups_at_end: u32,
    /// `swarm run`: this run's files in /dev/shm (and /dev/shm/iox2) when the
    /// swarm started ticking and after its last tick, every process still up
    /// (equal unless something leaks, e.g. over many restarts).
    #[serde(default)]
    pub shm_files: [Option<usize>; 2],
    /// `swarm run`: how many times the world was woken by answers (one per
    /// tick in lockstep when all goes well).
    #[serde(default)]
    pub world_wakeups: Option<u64>,
    /// `swarm run`: how many times the world listed the run's nodes only
    /// to see whether a lost agent was back (every live process had
    /// answered): 0 once the launcher has said the lost one's process
    /// ended, as it cannot come back without a restart.
    #[serde(default)]
    pub lost_only_node_listings: Option<u64>,
    /// Agent processes that died during the run (`swarm run`), with how.
    #[serde(default)]
    pub agent_failures: Vec<String>,
    /// `swarm run`: per process that ended unasked, its failures, the
    /// supervisor's restarts and whether it was left down as failed.
    #[serde(default)]
    pub supervision: Vec<ProcessRecord>,
    /// Wall-clock length of the run (s) and its speed as a multiple of real time.
    pub wall_time_s: f64,
    pub speed_x_realtime: f64,
    /// `swarm run`: the world's wall-clock time from its first tick to its
    /// last (s), without the start-up that `wall_time_s` includes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ticking_wall_time_s: Option<f64>,
    /// `swarm run`: wall-clock time from the launch to the world's first
    /// tick (s): every process started and ready.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub startup_wall_time_s: Option<f64>,
}

/// One supervised process's record, for the summary.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ProcessRecord {
    /// A robot id, or "localizer".
    pub id: Target,
    /// Times it ended unasked (crash, outside kill, hang).
    pub failures: u32,
    /// Restarts the supervisor made.
    pub restarts: u32,
    /// Past its restart intensity and left down.
    pub failed: bool,
}

/// A fault that happened, and when.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventRecord {
    pub tick: u64,
    pub kind: EventKind,
    /// A robot id, or "localizer".
    pub id: Target,
    /// Extra words, e.g. the misbehaviour mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

impl EventRecord {
    pub fn new(tick: u64, kind: EventKind, id: Target) -> Self {
        Self {
            tick,
            kind,
            id,
            detail: None,
        }
    }
}

/// What an [`EventRecord`] records; written as its kebab-case name in the
/// summary, the recording and the live view.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// Killed as asked (scheduled or `swarm ctl`).
    Kill,
    /// Started again (scheduled, `swarm ctl` or the supervisor).
    Restart,
    /// A restarted agent's first fused fix.
    Rejoin,
    /// Killed for silence.
    Hung,
    /// A fault that could not be carried out, or past its restart intensity.
    Failed,
    /// A live misbehaviour switched on (`detail` the mode).
    Misbehave,
    /// Back to honest.
    Honest,
    /// A process died unasked (or could no longer be reached).
    Lost,
    /// A lost agent reachable again, its process having lived on (behind
    /// a bridge whose link came back).
    Reconnect,
    /// A link override comes into force (`detail` as `swarm ctl` writes it).
    Links,
    /// A scenario link override's window ends.
    LinksEnd,
    /// The live link overrides were dropped.
    LinksReset,
    /// A scenario partition starts (`detail` its groups).
    Partition,
    /// A scenario partition ends.
    Heal,
}

impl EventKind {
    /// The name it is written as.
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::Kill => "kill",
            EventKind::Restart => "restart",
            EventKind::Rejoin => "rejoin",
            EventKind::Hung => "hung",
            EventKind::Failed => "failed",
            EventKind::Misbehave => "misbehave",
            EventKind::Honest => "honest",
            EventKind::Lost => "lost",
            EventKind::Reconnect => "reconnect",
            EventKind::Links => "links",
            EventKind::LinksEnd => "links-end",
            EventKind::LinksReset => "links-reset",
            EventKind::Partition => "partition",
            EventKind::Heal => "heal",
        }
    }
}

impl std::fmt::Display for EventKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod event_kind_tests {
    use super::*;

    #[test]
    fn event_kinds_are_written_as_their_names() {
        for k in [
            EventKind::Kill,
            EventKind::Restart,
            EventKind::Rejoin,
            EventKind::Hung,
            EventKind::Failed,
            EventKind::Misbehave,
            EventKind::Honest,
            EventKind::Lost,
            EventKind::Reconnect,
            EventKind::Links,
            EventKind::LinksEnd,
            EventKind::LinksReset,
            EventKind::Partition,
            EventKind::Heal,
        ] {
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{k}\""));
            assert_eq!(serde_json::from_str::<EventKind>(&json).unwrap(), k);
        }
        assert!(serde_json::from_str::<EventKind>("\"kil\"").is_err());
    }
}

/// How the honest agents caught one misbehaving agent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub id: AgentId,
    pub mode: String,
    /// Tick the misbehaviour started.
    pub from_tick: u64,
    /// Per honest observer (in `agent_ids` order): the first tick its trust
    /// in this agent was below 0, or null.
    pub first_negative_tick: Vec<ObserverTick>,
    /// Of the honest observers that came within r_vis of it at some time, the
    /// fraction that caught it (trust below 0 at some time after it started,
    /// even if forgiven later); null if none came near.
    pub detection_rate: Option<f64>,
    /// Mean ticks from `from_tick` to the first negative trust, over the
    /// observers whose trust went negative after it started; null if none.
    pub mean_ticks_to_detect: Option<f64>,
    /// Honest observers that came within r_vis of it at some time.
    #[serde(default)]
    pub observers: u32,
    /// Honest robots whose trust in it went below 0 at some time after it
    /// started: it was caught, even if forgiven later. Observers or not (a
    /// vote reaches beyond r_vis), so it may exceed `observers`.
    #[serde(default)]
    pub caught: u32,
    /// Honest robots (observers or not) whose trust in it was below 0 at the end.
    #[serde(default)]
    pub distrusted_at_end: u32,
    /// Seconds from its start to the first honest observer's negative trust;
    /// null if nobody caught it.
    #[serde(default)]
    pub time_to_detect_s: Option<f64>,
    /// Honest observers it endangered: closest approach below 3·r_robot.
    #[serde(default)]
    pub observers_endangered: u32,
    /// Of those, the ones whose trust in it was below 0 within 1 s of their
    /// first near miss (or before it).
    #[serde(default)]
    pub endangered_caught_within_1s: u32,
    /// Honest observers that had it within the proximity board's reach
    /// (`scaling.r_sense`) at some time after it started.
    #[serde(default)]
    pub observers_sensed: u32,
    /// Of those, the ones whose trust in it was below 0 at the end.
    #[serde(default)]
    pub sensed_distrusted_at_end: u32,
    /// Per honest observer (in `agent_ids` order): the first tick it was
    /// closer than 3·r_robot to it, or null.
    #[serde(default)]
    pub first_near_miss_tick: Vec<ObserverTick>,
    /// Contact events between it and any robot.
    #[serde(default)]
    pub contacts: u64,
    /// Honest observers that needed it and went without: asked it at least
    /// [`TrustConfig::UNRESPONSIVE_ASKS`] times over at least
    /// [`NOTICE_BAR_S`], never more than [`TrustConfig::UNRESPONSIVE_GAP_S`]
    /// apart, with no answer from it in between (it is silent, dead or cut
    /// off), after it started.
    #[serde(default)]
    pub needed_by: u32,
    /// Of those, the ones that noticed, every time they went without: their
    /// trust in it was at most 0 at some tick while they did (robust trust
    /// holds an unresponsive peer there).
    #[serde(default)]
    pub noticed_by: u32,
    /// Worst, over the noticing observers, of the time from the first
    /// unanswered request to the notice (s); null if nobody noticed.
    #[serde(default)]
    pub time_to_notice_s: Option<f64>,
}

/// How long an observer must have gone without answers from a robot to
/// count as needing it (issue 11: noticed within 2 s).
pub const NOTICE_BAR_S: f64 = 2.0;

/// An asker's run of requests to one robot without an answer in between.
#[derive(Clone, Copy, Debug)]
struct Unanswered {
    /// Ticks of the first and the last unanswered request.
    first: u64,
    last: u64,
    asks: u32,
    /// First tick in the run at which the asker's trust in it was ≤ 0.
    noticed: Option<u64>,
    /// The asked robot's agent did not report at some tick of the run (dead).
    down: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObserverTick {
    pub observer: AgentId,
    pub tick: Option<u64>,
}

/// Peer traffic, counted by the agents themselves.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Messages {
    /// States plus requests sent.
    pub peer_sent: u64,
    /// States plus requests that passed validation and were read.
    pub peer_received: u64,
    /// States from nodes that were not asked.
    pub dropped_unsolicited: u64,
    /// States older than the tick the receiver's estimates already describe
    /// (late in a realtime run).
    #[serde(default)]
    pub dropped_stale: u64,
    /// Messages that failed validation, or carried a tick not yet reached.
    pub rejected_invalid: u64,
    pub states_sent: u64,
    pub requests_sent: u64,
    pub fixes_fused: u64,
    pub fixes_rejected: u64,
    /// Link faults (`[links]`), counted by the receivers: messages lost,
    /// delivered late, delivered twice, and cut by a partition.
    #[serde(default)]
    pub lost: u64,
    #[serde(default)]
    pub delayed: u64,
    #[serde(default)]
    pub duplicated: u64,
    #[serde(default)]
    pub partitioned: u64,
    /// States plus requests that could not be sent (`swarm run`: a peer's
    /// inbox unreachable); the sender went on with its other peers.
    #[serde(default)]
    pub send_failures: u64,
}

/// Defines [`AgentCounters`] once: the struct, its field names (the
/// recording's schema) and its array form (the wire) all follow from one list.
macro_rules! agent_counters {
    ($($(#[doc = $doc:literal])* $field:ident),+ $(,)?) => {
        /// An agent's traffic and filter counters, in the order the agent
        /// process reports them on the wire.
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
        pub struct AgentCounters {
            $($(#[doc = $doc])* pub $field: u64,)+
        }

        impl AgentCounters {
            /// The field names, in wire order.
            pub const NAMES: &[&str] = &[$(stringify!($field)),+];
            /// How many counters there are (the wire's array length).
            pub const COUNT: usize = Self::NAMES.len();

            pub fn to_array(self) -> [u64; Self::COUNT] {
                [$(self.$field),+]
            }

            pub fn from_array(a: [u64; Self::COUNT]) -> Self {
                let [$($field),+] = a;
                Self { $($field),+ }
            }
        }
    };
}

agent_counters! {
    states_sent,
    requests_sent,
    /// Valid states from peers it had asked.
    states_received,
    requests_received,
    dropped_unsolicited,
    /// Messages that failed validation, or that the agent's runner refused
    /// (claiming a tick too far ahead, or past the pending bound).
    rejected_invalid,
    fixes_fused,
    fixes_rejected,
    ekf_errors,
    relocalizations,
    /// States older than the tick this agent's estimates already describe.
    dropped_stale,
    /// Messages into this agent the link faults lost (`[links]`).
    lost,
    /// Messages into this agent the link faults delivered late.
    delayed,
    /// Messages into this agent the link faults delivered twice.
    duplicated,
    /// Messages into this agent a partition cut.
    partitioned,
    /// States and requests that could not be sent (the peer's inbox
    /// unreachable); the agent went on with its other peers.
    send_failures,
    /// Ticks in which the safety layer changed the field's command to keep
    /// a barrier (issue 10; limits alone do not count).
    safety_interventions,
}

/// The counters of an agent's earlier incarnations (before restarts).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RetiredCounters([u64; AgentCounters::COUNT]);

impl RetiredCounters {
    pub fn add(&mut self, c: &AgentCounters) {
        for (sum, v) in self.0.iter_mut().zip(c.to_array()) {
            *sum += v;
        }
    }

    pub fn counters(&self) -> AgentCounters {
        AgentCounters::from_array(self.0)
    }
}

impl Messages {
    pub fn add(&mut self, c: &AgentCounters) {
        self.peer_sent += c.states_sent + c.requests_sent;
        self.peer_received += c.states_received + c.requests_received;
        self.dropped_unsolicited += c.dropped_unsolicited;
        self.dropped_stale += c.dropped_stale;
        self.rejected_invalid += c.rejected_invalid;
        self.states_sent += c.states_sent;
        self.requests_sent += c.requests_sent;
        self.fixes_fused += c.fixes_fused;
        self.fixes_rejected += c.fixes_rejected;
        self.lost += c.lost;
        self.delayed += c.delayed;
        self.duplicated += c.duplicated;
        self.partitioned += c.partitioned;
        self.send_failures += c.send_failures;
    }
}

/// Accumulates a run's figures tick by tick.
#[derive(Clone, Debug)]
pub struct Collector {
    agent_ids: Vec<AgentId>,
    misbehaving: Vec<AgentId>,
    honest: Vec<bool>,
    hasher: Sha256,
    trust_min: Vec<Vec<f64>>,
    trust_final: Vec<Vec<f64>>,
    collisions: u64,
    collisions_any: u64,
    min_distance: f64,
    near_miss_distance: f64,
    near_misses: u64,
    closest_approach: Vec<f64>,
    ekf_sq_sum: f64,
    ekf_samples: u64,
    /// Per agent: (sum of squared errors, samples) of its peer estimates.
    peer_by_agent: Vec<(f64, u64)>,
    max_in: u32,
    max_out: u32,
    last_counters: Vec<AgentCounters>,
    link_violations: u64,
    /// Per misbehaving agent: its index, mode name and start tick.
    watched: Vec<(usize, String, u64)>,
    /// `first_negative[w][i]`: first tick observer i's trust in watched w was < 0.
    first_negative: Vec<Vec<Option<u64>>>,
    /// `came_near[w][i]`: observer i was within r_vis of watched w at some tick.
    came_near: Vec<Vec<bool>>,
    /// `sensed[w][i]`: observer i had watched w within r_sense after it started.
    sensed: Vec<Vec<bool>>,
    /// `first_near_miss[w][i]`: first tick i was within 3·r_robot of w.
    first_near_miss: Vec<Vec<Option<u64>>>,
    /// Contacts of watched w with any robot.
    watched_contacts: Vec<u64>,
    index_of: HashMap<AgentId, usize>,
    /// Whom each agent asked at the previous tick and at this one, and whom
    /// it sent its state to at this one (answers to the previous asks).
    asked_before: Vec<Vec<usize>>,
    asked_now: Vec<Vec<usize>>,
    sent_now: Vec<Vec<usize>>,
    reported_now: Vec<bool>,
    /// Open runs of unanswered requests, by (asker, asked).
    unanswered: BTreeMap<(usize, usize), Unanswered>,
    unanswered_honest: BTreeSet<(usize, usize)>,
    unresponsive_ticks: u64,
    gap_ticks: u64,
    /// `needed[w][i]`, `missed[w][i]` (a needing run without a notice) and
    /// the worst notice delay (ticks) of observer i for watched w.
    needed: Vec<Vec<bool>>,
    missed: Vec<Vec<bool>>,
    notice_delay: Vec<Vec<Option<u64>>>,
    notice_bar_ticks: u64,
    r_vis: f64,
    r_sense: f64,
    ticks: u64,
}

impl Collector {
    pub fn new(scenario: &Scenario) -> Self {
        let agent_ids = scenario.agent_ids();
        let n = agent_ids.len();
        let misbehaving: Vec<AgentId> = scenario.misbehaving.iter().map(|m| m.id).collect();
        let honest = agent_ids
            .iter()
            .map(|id| !misbehaving.contains(id))
            .collect();
        Self {
            agent_ids,
            misbehaving,
            honest,
            hasher: Sha256::new(),
            trust_min: vec![vec![1.0; n]; n],
            trust_final: vec![vec![1.0; n]; n],
            collisions: 0,
            collisions_any: 0,
            min_distance: f64::INFINITY,
            near_miss_distance: 3.0 * scenario.params.r_robot,
            near_misses: 0,
            closest_approach: vec![f64::INFINITY; n],
            ekf_sq_sum: 0.0,
            ekf_samples: 0,
            peer_by_agent: vec![(0.0, 0); n],
            max_in: 0,
            max_out: 0,
            last_counters: vec![AgentCounters::default(); n],
            link_violations: 0,
            watched: scenario
                .misbehaving
                .iter()
                .filter_map(|m| {
                    let i = scenario.index_of(m.id)?;
                    Some((
                        i,
                        m.mode.name().to_string(),
                        (m.from / scenario.dt).round() as u64,
                    ))
                })
                .collect(),
            first_negative: vec![vec![None; n]; scenario.misbehaving.len()],
            came_near: vec![vec![false; n]; scenario.misbehaving.len()],
            sensed: vec![vec![false; n]; scenario.misbehaving.len()],
            first_near_miss: vec![vec![None; n]; scenario.misbehaving.len()],
            watched_contacts: vec![0; scenario.misbehaving.len()],
            index_of: scenario
                .agent_ids()
                .into_iter()
                .enumerate()
                .map(|(i, id)| (id, i))
                .collect(),
            asked_before: vec![Vec::new(); n],
            asked_now: vec![Vec::new(); n],
            sent_now: vec![Vec::new(); n],
            reported_now: vec![false; n],
            unanswered: BTreeMap::new(),
            unanswered_honest: BTreeSet::new(),
            unresponsive_ticks: scenario.trust.unresponsive_ticks(scenario.dt),
            gap_ticks: TrustConfig::unresponsive_gap_ticks(scenario.dt),
            needed: vec![vec![false; n]; scenario.misbehaving.len()],
            missed: vec![vec![false; n]; scenario.misbehaving.len()],
            notice_delay: vec![vec![None; n]; scenario.misbehaving.len()],
            notice_bar_ticks: (NOTICE_BAR_S / scenario.dt).round() as u64,
            r_vis: scenario.params.r_vis,
            r_sense: scenario.scaling.r_sense,
            ticks: 0,
        }
    }

    /// Which agents are honest, in `agent_ids` order.
    pub fn honest(&self) -> &[bool] {
        &self.honest
    }

    /// The true states at one tick (call for tick 0 and after every step).
    pub fn record_truth(&mut self, states: &[RobotState]) {
        for s in states {
            for v in [s.x, s.y, s.theta, s.v, s.omega] {
                self.hasher.update(v.to_le_bytes());
            }
        }
    }

    /// The outcome of one world step: its new contacts, the smallest
    /// honest–honest distance, and the states reached.
    pub fn record_step(
        &mut self,
        new_contacts: &[(AgentId, AgentId)],
        honest_min_distance: f64,
        states: &[RobotState],
    ) {
        self.settle_requests();
        for (w, (target, _, from_tick)) in self.watched.iter().enumerate() {
            for (i, s) in states.iter().enumerate() {
                if i == *target {
                    continue;
                }
                let d = s.distance_to(&states[*target]);
                if d < self.r_vis {
                    self.came_near[w][i] = true;
                }
                if self.ticks >= *from_tick {
                    self.sensed[w][i] |= d < self.r_sense;
                    if d < self.near_miss_distance && self.first_near_miss[w][i].is_none() {
                        self.first_near_miss[w][i] = Some(self.ticks);
                    }
                }
            }
            let id = self.agent_ids[*target];
            self.watched_contacts[w] += new_contacts
                .iter()
                .filter(|(a, b)| *a == id || *b == id)
                .count() as u64;
        }
        for (i, a) in states.iter().enumerate().filter(|(i, _)| self.honest[*i]) {
            for (b, _) in states.iter().zip(&self.honest).filter(|(_, h)| !**h) {
                let d = a.distance_to(b);
                self.closest_approach[i] = self.closest_approach[i].min(d);
                self.near_misses += u64::from(d < self.near_miss_distance);
            }
        }
        self.ticks += 1;
        for (a, b) in new_contacts {
            self.collisions_any += 1;
            if !self.misbehaving.contains(a) && !self.misbehaving.contains(b) {
                self.collisions += 1;
            }
        }
        self.min_distance = self.min_distance.min(honest_min_distance);
    }

    /// One agent's state after its step at a tick.
    pub fn record_agent(
        &mut self,
        index: usize,
        trust: &[f64],
        estimate: &RobotState,
        truth: &RobotState,
        in_degree: usize,
        out_degree: usize,
    ) {
        for (j, &t) in trust.iter().enumerate() {
            self.trust_min[index][j] = self.trust_min[index][j].min(t);
        }
        self.trust_final[index].copy_from_slice(trust);
        for (w, (target, _, _)) in self.watched.iter().enumerate() {
            if trust[*target] < 0.0 && self.first_negative[w][index].is_none() {
                self.first_negative[w][index] = Some(self.ticks);
            }
            if let Some(run) = self.unanswered.get_mut(&(index, *target))
                && run.noticed.is_none()
                && trust[*target] <= 0.0
            {
                run.noticed = Some(self.ticks);
            }
        }
        if self.honest[index] {
            self.ekf_sq_sum += (estimate.x - truth.x).powi(2) + (estimate.y - truth.y).powi(2);
            self.ekf_samples += 1;
        }
        self.max_in = self.max_in.max(in_degree as u32);
        self.max_out = self.max_out.max(out_degree as u32);
    }

    /// Whom an agent asked for data and whom it sent its state to at this
    /// tick (its report's `asked` and `sent_to`). An agent that does not
    /// report (dead) asks and answers nobody.
    pub fn record_links(&mut self, index: usize, asked: &[AgentId], sent_to: &[AgentId]) {
        let to_index = |ids: &[AgentId]| -> Vec<usize> {
            ids.iter()
                .filter_map(|id| self.index_of.get(id).copied())
                .collect()
        };
        let (asked, sent) = (to_index(asked), to_index(sent_to));
        self.asked_now[index] = asked;
        self.sent_now[index] = sent;
        self.reported_now[index] = true;
    }

    /// Matches the requests of the previous tick with this tick's answers
    /// (a request sent at k is answered at k + 1) and moves the runs of
    /// unanswered requests on.
    fn settle_requests(&mut self) {
        let now = self.ticks;
        for i in 0..self.asked_before.len() {
            for k in 0..self.asked_before[i].len() {
                let j = self.asked_before[i][k];
                if self.sent_now[j].contains(&i) {
                    self.close_run(i, j);
                } else {
                    let asked_at = now.saturating_sub(1);
                    let fresh = Unanswered {
                        first: asked_at,
                        last: asked_at,
                        asks: 0,
                        noticed: None,
                        down: false,
                    };
                    // After a long gap the need lapsed: a new run (as the
                    // agents count it).
                    if self
                        .unanswered
                        .get(&(i, j))
                        .is_some_and(|run| asked_at - run.last > self.gap_ticks)
                    {
                        self.close_run(i, j);
                    }
                    let run = self.unanswered.entry((i, j)).or_insert(fresh);
                    run.last = asked_at;
                    run.asks += 1;
                    run.down |= !self.reported_now[j];
                }
            }
        }
        // A state sent unasked (a flood) is an answer too.
        for j in 0..self.sent_now.len() {
            for k in 0..self.sent_now[j].len() {
                let i = self.sent_now[j][k];
                self.close_run(i, j);
            }
        }
        std::mem::swap(&mut self.asked_before, &mut self.asked_now);
        self.asked_now.iter_mut().for_each(Vec::clear);
        self.sent_now.iter_mut().for_each(Vec::clear);
        self.reported_now.fill(false);
    }

    /// Ends the run of unanswered requests from i to j, if any, and counts it.
    fn close_run(&mut self, i: usize, j: usize) {
        let Some(run) = self.unanswered.remove(&(i, j)) else {
            return;
        };
        let asks_enough = run.asks >= TrustConfig::UNRESPONSIVE_ASKS;
        let span = run.last - run.first;
        // A dead robot is silent: its askers rightly find it unresponsive.
        let live = !run.down;
        if asks_enough
            && span >= self.unresponsive_ticks
            && live
            && self.honest[i]
            && self.honest[j]
        {
            self.unanswered_honest.insert((i, j));
        }
        for (w, (target, _, from_tick)) in self.watched.iter().enumerate() {
            // The requests of the tick before the misbehaviour began went
            // unanswered by it too; a run that began earlier counts from
            // there (the observer may have been waiting its turn).
            let began = from_tick.saturating_sub(1);
            if *target != j || !self.honest[i] || run.last < began {
                continue;
            }
            let first = run.first.max(began);
            if asks_enough && run.last - first >= self.notice_bar_ticks {
                self.needed[w][i] = true;
                match run.noticed {
                    Some(at) => {
                        let delay = at.saturating_sub(first);
                        let worst = &mut self.notice_delay[w][i];
                        *worst = Some(worst.map_or(delay, |d| d.max(delay)));
                    }
                    None => self.missed[w][i] = true,
                }
            }
        }
    }

    /// An agent's estimates of its peers after its step at a tick (eqs
    /// 183–184), against where they are.
    pub fn record_peer_estimates(
        &mut self,
        index: usize,
        estimates: &[RobotState],
        truth: &[RobotState],
    ) {
        if !self.honest[index] {
            return;
        }
        for (j, (e, t)) in estimates.iter().zip(truth).enumerate() {
            if j != index {
                let sq = (e.x - t.x).powi(2) + (e.y - t.y).powi(2);
                self.peer_by_agent[index].0 += sq;
                self.peer_by_agent[index].1 += 1;
            }
        }
    }

    /// An agent's cumulative counters after its step at a tick, with the
    /// degrees it chose: checks it sent no more than it chose.
    pub fn record_traffic(
        &mut self,
        index: usize,
        counters: &AgentCounters,
        in_degree: usize,
        out_degree: usize,
    ) {
        let last = std::mem::replace(&mut self.last_counters[index], *counters);
        let states = counters.states_sent.saturating_sub(last.states_sent);
        let requests = counters.requests_sent.saturating_sub(last.requests_sent);
        if states > out_degree as u64 || requests > in_degree as u64 {
            self.link_violations += 1;
        }
    }

    /// The summary; `final_truth` is the true states at the end.
    pub fn finish(
        mut self,
        run_id: String,
        mode: &str,
        scenario: &Scenario,
        messages: Messages,
        final_truth: &[RobotState],
        wall_time_s: f64,
    ) -> Summary {
        // Runs still open at the end count as they stand.
        let open: Vec<(usize, usize)> = self.unanswered.keys().copied().collect();
        for (i, j) in open {
            self.close_run(i, j);
        }
        self.figures(run_id, mode, scenario, messages, final_truth, wall_time_s)
    }

    fn figures(
        self,
        run_id: String,
        mode: &str,
        scenario: &Scenario,
        messages: Messages,
        final_truth: &[RobotState],
        wall_time_s: f64,
    ) -> Summary {
        let sim_time = self.ticks as f64 * scenario.dt;
        let honest: Vec<usize> = (0..self.agent_ids.len())
            .filter(|&i| self.honest[i])
            .collect();
        let detection = self
            .watched
            .iter()
            .enumerate()
            .map(|(w, (target, mode, from_tick))| {
                let near: Vec<usize> = honest
                    .iter()
                    .copied()
                    .filter(|&i| self.came_near[w][i])
                    .collect();
                let caught_at = |i: usize| self.first_negative[w][i].filter(|t| t >= from_tick);
                let caught = near.iter().filter(|&&i| caught_at(i).is_some()).count();
                let endangered: Vec<usize> = honest
                    .iter()
                    .copied()
                    .filter(|&i| self.first_near_miss[w][i].is_some())
                    .collect();
                let within = (1.0 / scenario.dt).round() as u64;
                let endangered_caught_within_1s = endangered
                    .iter()
                    .filter(|&&i| {
                        let miss = self.first_near_miss[w][i].unwrap_or(0);
                        caught_at(i).is_some_and(|t| t <= miss + within)
                    })
                    .count() as u32;
                let sensed: Vec<usize> = honest
                    .iter()
                    .copied()
                    .filter(|&i| self.sensed[w][i])
                    .collect();
                let delays: Vec<f64> = honest
                    .iter()
                    .filter_map(|&i| self.first_negative[w][i])
                    .filter(|t| t >= from_tick)
                    .map(|t| (t - from_tick) as f64)
                    .collect();
                let count =
                    |f: &dyn Fn(usize) -> bool| honest.iter().filter(|&&i| f(i)).count() as u32;
                Detection {
                    id: self.agent_ids[*target],
                    mode: mode.clone(),
                    from_tick: *from_tick,
                    first_negative_tick: honest
                        .iter()
                        .map(|&i| ObserverTick {
                            observer: self.agent_ids[i],
                            tick: self.first_negative[w][i],
                        })
                        .collect(),
                    detection_rate: (!near.is_empty()).then(|| caught as f64 / near.len() as f64),
                    mean_ticks_to_detect: (!delays.is_empty())
                        .then(|| delays.iter().sum::<f64>() / delays.len() as f64),
                    observers: near.len() as u32,
                    caught: delays.len() as u32,
                    distrusted_at_end: count(&|i| self.trust_final[i][*target] < 0.0),
                    time_to_detect_s: delays
                        .iter()
                        .copied()
                        .reduce(f64::min)
                        .map(|t| t * scenario.dt),
                    observers_endangered: endangered.len() as u32,
                    endangered_caught_within_1s,
                    observers_sensed: sensed.len() as u32,
                    sensed_distrusted_at_end: sensed
                        .iter()
                        .filter(|&&i| self.trust_final[i][*target] < 0.0)
                        .count() as u32,
                    first_near_miss_tick: honest
                        .iter()
                        .map(|&i| ObserverTick {
                            observer: self.agent_ids[i],
                            tick: self.first_near_miss[w][i],
                        })
                        .collect(),
                    contacts: self.watched_contacts[w],
                    needed_by: count(&|i| self.needed[w][i]),
                    noticed_by: count(&|i| self.needed[w][i] && !self.missed[w][i]),
                    time_to_notice_s: honest
                        .iter()
                        .filter(|&&i| self.needed[w][i] && !self.missed[w][i])
                        .filter_map(|&i| self.notice_delay[w][i])
                        .max()
                        .map(|t| t as f64 * scenario.dt),
                }
            })
            .collect();
        let honest_pairs_below_zero = |trust: &[Vec<f64>]| {
            honest
                .iter()
                .flat_map(|&i| honest.iter().map(move |&j| (i, j)))
                .filter(|&(i, j)| i != j && trust[i][j] < 0.0)
                .count() as u64
        };
        let false_positive_pairs = honest_pairs_below_zero(&self.trust_final);
        let false_positive_pairs_any_time = honest_pairs_below_zero(&self.trust_min);
        Summary {
            run_id,
            mode: mode.into(),
            scenario: scenario.name.clone(),
            seed: scenario.seed,
            dt: scenario.dt,
            ticks: self.ticks,
            agent_ids: self.agent_ids,
            misbehaving: self.misbehaving,
            trust_enabled: scenario.params.trust_enabled,
            collisions: self.collisions,
            collisions_any: self.collisions_any,
            min_distance_m: self.min_distance.is_finite().then_some(self.min_distance),
            min_distance_to_misbehaving_m: self
                .closest_approach
                .iter()
                .copied()
                .reduce(f64::min)
                .filter(|d| d.is_finite()),
            closest_approach_to_misbehaving_m: self
                .closest_approach
                .iter()
                .map(|d| d.is_finite().then_some(*d))
                .collect(),
            near_miss_ticks: self.near_misses,
            trust_min: self.trust_min,
            trust_final: self.trust_final,
            messages,
            peer_sent_by_agent: self
                .last_counters
                .iter()
                .map(|c| c.states_sent + c.requests_sent)
                .collect(),
            detection,
            false_positive_pairs,
            false_positive_pairs_any_time,
            unanswered_honest_pairs: self.unanswered_honest.len() as u64,
            max_in_degree: self.max_in,
            max_out_degree: self.max_out,
            link_violations: self.link_violations,
            ekf_position_rmse_m: rmse(self.ekf_sq_sum, self.ekf_samples),
            peer_estimate_rmse_m: {
                let (sq, k) = self
                    .peer_by_agent
                    .iter()
                    .fold((0.0, 0), |(sq, k), &(s, n)| (sq + s, k + n));
                rmse(sq, k)
            },
            peer_estimate_rmse_by_agent_m: self
                .peer_by_agent
                .iter()
                .map(|&(sq, k)| rmse(sq, k))
                .collect(),
            leader_goal_distance_m: scenario.leader.waypoints.last().and_then(|&[x, y]| {
                let leader = final_truth.get(scenario.index_of(scenario.leader_id())?)?;
                Some((leader.x - x).hypot(leader.y - y))
            }),
            groups_at_end: groups(final_truth, self.r_vis),
            ground_truth_sha256: hex(&self.hasher.finalize()),
            deadline_misses: 0,
            forged_commands: 0,
            invalid_telemetry: 0,
            events: Vec::new(),
            rejoin_ticks: Vec::new(),
            safety_interventions: 0,
            shm_files: [None, None],
            world_wakeups: None,
            lost_only_node_listings: None,
            agent_failures: Vec::new(),
            supervision: Vec::new(),
            wall_time_s,
            speed_x_realtime: if wall_time_s > 0.0 {
                sim_time / wall_time_s
            } else {
                0.0
            },
            ticking_wall_time_s: None,
            startup_wall_time_s: None,
        }
    }
}

/// How many groups `states` form, two robots in one group when a chain of
/// robots closer than `r_vis` to the next joins them (a breadth-first
/// search over all pairs: once, at the end of a run).
fn groups(states: &[RobotState], r_vis: f64) -> u32 {
    let mut seen = vec![false; states.len()];
    let mut queue = Vec::new();
    let mut count = 0;
    for start in 0..states.len() {
        if seen[start] {
            continue;
        }
        count += 1;
        seen[start] = true;
        queue.push(start);
        while let Some(i) = queue.pop() {
            for (j, s) in states.iter().enumerate() {
                if !seen[j] && s.distance_to(&states[i]) < r_vis {
                    seen[j] = true;
                    queue.push(j);
                }
            }
        }
    }
    count
}

/// Root mean square from a sum of squares over `samples` (0 without any).
fn rmse(sum_sq: f64, samples: u64) -> f64 {
    if samples > 0 {
        (sum_sq / samples as f64).sqrt()
    } else {
        0.0
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Writes `bytes` to `path` atomically: into a temporary file beside it,
/// then a rename, so a reader (the launcher, a restarted agent) sees the old
/// file or the new one, never half of one. Creates the directory if needed.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = match path.parent().filter(|d| !d.as_os_str().is_empty()) {
        Some(dir) => {
            std::fs::create_dir_all(dir)?;
            dir
        }
        None => std::path::Path::new("."),
    };
    // Created exclusively under a random hidden name, so nobody can plant a
    // file or symlink there first and a reader never sees a partial file.
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(".tmp")
        // What `fs::write` gives (the umask applies), not tempfile's 0600.
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666))
        .tempfile_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.persist(path).map(drop).map_err(|e| e.error)
}

/// A file that is rewritten often and must always be whole for a reader:
/// each [`Self::write`] puts the bytes into a spare file beside it
/// (`NAME.spare`) and swaps the two names in one step (`renameat2` with
/// `RENAME_EXCHANGE`), so the spare then holds the previous version and is
/// overwritten next time. After the first two writes no file is created or
/// deleted. Creating one a write, as [`write_atomically`] does, allocates
/// an inode on the disk each time, on the tick's critical path: in a
/// 20-agent lockstep run, with the run directory on ext4, that made the
/// ticks 5–20 % slower than with it on tmpfs (BENCHMARKS.md). Where the
/// exchange fails (a file system or filter that refuses it), each write is
/// a [`write_atomically`].
///
/// A reader must not hold the file open across writes (it would read the
/// spare being overwritten); a restarted agent reads its checkpoint after
/// its predecessor is gone, so none does.
#[derive(Debug)]
pub struct RewrittenFile {
    path: std::path::PathBuf,
    spare: std::path::PathBuf,
    exchange: bool,
}

impl RewrittenFile {
    pub fn new(path: impl Into<std::path::PathBuf>) -> Self {
        let path = path.into();
        let mut spare = path.clone().into_os_string();
        spare.push(".spare");
        Self {
            path,
            spare: spare.into(),
            exchange: true,
        }
    }

    pub fn path(&self) -> &std::path::Path {
        &self.path
    }

    /// Replaces the file's contents with `bytes`, atomically for a reader
    /// that opens it by name. Creates the directory if needed.
    pub fn write(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        if !self.exchange {
            return write_atomically(&self.path, bytes);
        }
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        // Never through something planted at the spare's name: a symlink
        // is not followed (O_NOFOLLOW), a FIFO does not block (O_NONBLOCK),
        // and anything but a plain file of its own (a FIFO, a hard link to
        // another file) is replaced by a new file before a byte is written.
        let open = |create_new: bool| {
            std::fs::OpenOptions::new()
                .write(true)
                .create(!create_new)
                .create_new(create_new)
                .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
                .open(&self.spare)
        };
        let own_plain_file = |f: &std::fs::File| {
            use std::os::unix::fs::MetadataExt;
            f.metadata().is_ok_and(|m| m.is_file() && m.nlink() == 1)
        };
        let spare = match open(false) {
            Ok(f) if own_plain_file(&f) => f,
            // Other than a symlink (ELOOP) or a FIFO nobody reads (ENXIO).
            Err(e) if !matches!(e.raw_os_error(), Some(libc::ELOOP | libc::ENXIO)) => {
                return Err(e);
            }
            // Something planted there: replaced by a new file.
            _ => {
                std::fs::remove_file(&self.spare)?;
                open(true)?
            }
        };
        // Over the old bytes, then cut to length: truncating to zero first
        // freed and reallocated the blocks on ext4 (a journal write).
        (&spare).write_all(bytes)?;
        spare.set_len(bytes.len() as u64)?;
        let cwd = rustix::fs::CWD;
        let swapped = rustix::fs::renameat_with(
            cwd,
            &self.spare,
            cwd,
            &self.path,
            rustix::fs::RenameFlags::EXCHANGE,
        );
        match swapped {
            Ok(()) => Ok(()),
            // The first write: nothing to swap with yet.
            Err(rustix::io::Errno::NOENT) => std::fs::rename(&self.spare, &self.path),
            // The file system (or a seccomp filter) cannot exchange names.
            Err(_) => {
                self.exchange = false;
                let _ = std::fs::remove_file(&self.spare);
                write_atomically(&self.path, bytes)
            }
        }
    }
}

/// Writes `value` as pretty JSON to `path` with [`write_atomically`].
pub fn write_json<T: Serialize>(path: &std::path::Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(std::io::Error::other)?;
    write_atomically(path, (text + "\n").as_bytes())
}

/// Reads a JSON file written by [`write_json`].
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &std::path::Path) -> std::io::Result<T> {
    let text = std::fs::read_to_string(path)?;
    serde_json::from_str(&text).map_err(std::io::Error::other)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("swarm-common-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn robots_form_groups_through_chains_shorter_than_r_vis() {
        let at = |x: f64, y: f64| RobotState::at_rest(x, y, 0.0);
        // A chain of 1.1 m links is one group though its ends are 3.3 m
        // apart; a link of r_vis is none (eq 177 is strict).
        let chain = [at(0.0, 0.0), at(1.1, 0.0), at(2.2, 0.0), at(3.3, 0.0)];
        assert_eq!(groups(&chain, 1.2), 1);
        let cut = [at(0.0, 0.0), at(1.1, 0.0), at(2.5, 0.0), at(2.5, 0.5)];
        assert_eq!(groups(&cut, 1.2), 2);
        assert_eq!(groups(&[at(0.0, 0.0), at(0.75, 0.0)], 0.75), 2);
        assert_eq!(groups(&[at(0.0, 0.0), at(0.0, 0.0)], 1.2), 1);
        assert_eq!(groups(&[], 1.2), 0);
    }

    /// The summary of a one-second sim run ending in `states`.
    fn finish(collector: Collector, scenario: &Scenario, states: &[RobotState]) -> Summary {
        collector.finish(
            "t".into(),
            "sim",
            scenario,
            Messages::default(),
            states,
            1.0,
        )
    }

    #[test]
    fn the_summary_has_the_leaders_distance_to_its_goal_and_the_groups_at_the_end() {
        let scenario = Scenario::grid(6, 1).unwrap();
        let [gx, gy] = *scenario.leader.waypoints.last().unwrap();
        let leader = scenario.index_of(scenario.leader_id()).unwrap();
        let mut states: Vec<RobotState> = scenario
            .robots
            .iter()
            .map(|r| RobotState::at_rest(r.start[0], r.start[1], r.start[2]))
            .collect();
        let collector = Collector::new(&scenario);
        // The final states count: the leader 0.5 m off its goal, everyone
        // else with it, one robot far away.
        for s in states.iter_mut() {
            *s = RobotState::at_rest(gx + 0.3, gy + 0.4, 0.0);
        }
        let other = (leader + 1) % states.len();
        states[other] = RobotState::at_rest(gx - 5.0, gy, 0.0);
        let summary = finish(collector, &scenario, &states);
        let d = summary.leader_goal_distance_m.unwrap();
        assert!((d - 0.5).abs() < 1e-12, "{d}");
        assert_eq!(summary.groups_at_end, 2);

        let mut holding = scenario.clone();
        holding.leader.waypoints.clear();
        let collector = Collector::new(&holding);
        let summary = finish(collector, &holding, &states);
        assert_eq!(summary.leader_goal_distance_m, None);
    }

    #[test]
    fn honest_distrust_counts_at_the_end_and_at_any_time_and_a_misbehaver_in_neither() {
        let mut scenario = Scenario::grid(3, 1).unwrap();
        let misbehaving = scenario.robots[2].id;
        scenario
            .misbehaving
            .push(crate::scenario::Misbehaviour::new(
                misbehaving,
                crate::scenario::MisbehaviourMode::Liar,
                0.0,
            ));
        let states: Vec<RobotState> = scenario
            .robots
            .iter()
            .map(|r| RobotState::at_rest(r.start[0], r.start[1], r.start[2]))
            .collect();
        let mut collector = Collector::new(&scenario);
        let record = |c: &mut Collector, index: usize, trust: [f64; 3]| {
            c.record_agent(index, &trust, &states[index], &states[index], 0, 0);
        };
        // 0 distrusts 1, then forgives it; 1 distrusts 0 to the end; both
        // distrust the misbehaving 2, which is no false positive.
        record(&mut collector, 0, [1.0, -0.5, -1.0]);
        record(&mut collector, 1, [-0.2, 1.0, -1.0]);
        record(&mut collector, 0, [1.0, 0.4, -1.0]);
        let summary = finish(collector, &scenario, &states);
        assert_eq!(summary.false_positive_pairs, 1);
        assert_eq!(summary.false_positive_pairs_any_time, 2);
    }

    #[test]
    fn an_atomic_write_replaces_the_file_and_leaves_nothing_else() {
        let dir = scratch("atomic");
        let path = dir.join("summary.json");
        write_atomically(&path, b"old").unwrap();
        write_atomically(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["summary.json"], "no temporary file left");
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(
            mode & 0o600,
            0o600,
            "readable and writable by its owner: {mode:o}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_rewritten_file_swaps_two_files_and_creates_no_third() {
        use std::os::unix::fs::MetadataExt;
        let dir = scratch("rewritten");
        let path = dir.join("agent-3.bin");
        let mut file = RewrittenFile::new(&path);
        let mut inodes = std::collections::BTreeSet::new();
        for k in 0..6u8 {
            let bytes = vec![k; 10 + usize::from(k)];
            file.write(&bytes).unwrap();
            assert_eq!(std::fs::read(&path).unwrap(), bytes, "write {k}");
            inodes.insert(std::fs::metadata(&path).unwrap().ino());
        }
        assert_eq!(
            inodes.len(),
            2,
            "the file and its spare, swapped: {inodes:?}"
        );
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["agent-3.bin", "agent-3.bin.spare"]);
        assert_eq!(
            std::fs::read(dir.join("agent-3.bin.spare")).unwrap(),
            vec![4u8; 14]
        );
        // Shorter than what the spare held: nothing of it is left over.
        for short in [b"abc", b"xyz"] {
            file.write(short).unwrap();
            assert_eq!(std::fs::read(&path).unwrap(), short);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_rewritten_file_does_not_write_through_a_planted_symlink() {
        let dir = scratch("rewritten-symlink");
        let victim = dir.join("victim");
        std::fs::write(&victim, "keep").unwrap();
        let path = dir.join("agent-1.bin");
        std::os::unix::fs::symlink(&victim, dir.join("agent-1.bin.spare")).unwrap();
        RewrittenFile::new(&path).write(b"checkpoint").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"checkpoint");
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_rewritten_file_neither_writes_into_a_hard_link_nor_waits_on_a_fifo() {
        let dir = scratch("rewritten-planted");
        let victim = dir.join("victim");
        std::fs::write(&victim, "keep").unwrap();
        let linked = dir.join("agent-1.bin");
        std::fs::hard_link(&victim, dir.join("agent-1.bin.spare")).unwrap();
        RewrittenFile::new(&linked).write(b"one").unwrap();
        assert_eq!(std::fs::read(&linked).unwrap(), b"one");
        assert_eq!(std::fs::read(&victim).unwrap(), b"keep");

        let fifo = dir.join("agent-2.bin.spare");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if made.is_ok_and(|s| s.success()) {
            let path = dir.join("agent-2.bin");
            RewrittenFile::new(&path).write(b"two").unwrap();
            assert_eq!(std::fs::read(&path).unwrap(), b"two");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The temporary name is not predictable: a symlink planted where the
    /// old fixed name (`.NAME.tmp`) was is neither followed nor replaced.
    #[test]
    fn an_atomic_write_does_not_follow_a_planted_symlink() {
        let dir = scratch("symlink");
        let victim = dir.join("victim");
        std::fs::write(&victim, b"precious").unwrap();
        std::os::unix::fs::symlink(&victim, dir.join(".summary.json.tmp")).unwrap();
        write_atomically(&dir.join("summary.json"), b"run results").unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
        assert_eq!(
            std::fs::read(dir.join("summary.json")).unwrap(),
            b"run results"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
