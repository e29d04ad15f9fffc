//! One agent's whole tick (6.3, "Discrete-time loop"): the same `step` runs
//! in the in-process reference (`swarm sim`) and in the agent process, so
//! the transport is the only difference between the two.
//!
//! Message timing: what an agent sends at tick k is read at k + 1. A request
//! sent at k is answered at k + 1 and the answer read at k + 2, so state from
//! p is accepted at tick k only if p was asked at k − 2; anything else is
//! unsolicited and dropped.
//!
//! Peer estimates: at the start of `step` every estimate describes tick
//! k − 1. Received states (sent at k − 1) replace their estimate (eq 184),
//! then every peer is propagated to k with the control this agent computes
//! for it from its own estimates and the trust row that peer last reported
//! (eq 183).

use crate::behaviour::{self, PathFollower};
use crate::checkpoint::Checkpoint;
use crate::ekf::{Ekf, FixOutcome};
use crate::evidence::{self, Barrier, Check, Verdict};
use crate::field::{FieldPass, FieldVariant, LocalField, PeerGrid};
use crate::links::{LinkUtility, NeighbourLinks};
use crate::safety::{Bounds, Neighbour, SafetyFilter, SafetyInput, SafetyParams};
use crate::trust::PeerEvidence;
use crate::validate::Validator;
use crate::{field, hops, links, peers, predictability, trust};
use swarm_common::robot_type::RobotTypeParams;
use swarm_common::scenario::{
    EkfParams, MisbehaviourMode, Params, Scaling, Scenario, TrustConfig, TrustMode,
};
use swarm_common::snapshot::AgentSnapshot;
use swarm_common::{
    AgentId, Command, Fix, FixCandidate, PeerState, Request, RobotState, SensorPacket,
};

/// Rejected frames that must agree before the EKF re-anchors on the camera.
const REANCHOR_FRAMES: usize = 3;

/// Allowance for the odometry's error between two consecutive rejected
/// frames of one re-anchoring (m), on top of the fixes' own noise.
const REANCHOR_DRIFT: f64 = 0.01;

/// Speed (m/s) at which a robot may slide unseen by its odometry (pushed by
/// another, wheels slipping): after a frame whose every candidate the gate
/// rejected, the position variance grows by (this × the time since the
/// last frame)², so a filter that lost track widens its gate until the LED
/// is back in it, while a filter that is right rejects the reflections.
const SLIP_SPEED: f64 = 0.1;

/// Most ticks the peer estimates are propagated one by one in a step; a
/// longer stall is covered by a longer first step.
const MAX_PEER_STEPS: u64 = 40;

/// A peer whose state was accepted within this many ticks (2 s) is
/// predicted with the field wherever it is (see `select_predicted`).
const PREDICT_HEARD_TICKS: u64 = 40;

/// A sensed neighbour counts as cooperating in the safety layer (takes half
/// of each pair's barrier) only if its state was accepted within this many
/// ticks (1 s) and it is trusted above [`COOPERATION_TRUST`]; otherwise this
/// robot takes the whole.
const COOPERATION_TICKS: u64 = 20;

/// Trust a neighbour must keep to be counted on in the safety layer. Trust
/// starts at 1 and falls as soon as a peer comes close or is unpredictable
/// (eq 179), well before it turns negative: with 0 as the bar, a forced robot
/// touched an honest one on 6 of seeds 1–8 of the default scenario; with
/// 0.9, on 1 of seeds 1–20.
const COOPERATION_TRUST: f64 = 0.9;

/// Rate at which a voter's agreement with this robot's first-hand verdicts
/// follows each comparison (per message).
const AGREEMENT_RATE: f64 = 0.2;

/// A peer coming on at a robot escaping from it is chasing it only after
/// this many ticks in a row (0.15 s): the board's track of a robot that
/// turns lags, and an honest robot fleeing the forced one towards this one
/// can come on faster than its half for a tick or two. Over seeds 1–60 of
/// the default scenario, 2 ticks let honest trust fall to 0.14; 3 kept it
/// at 1 and still caught the forced robot on every seed (5: on 58).
const CHASE_TICKS: u32 = 3;

/// Allowance over the barrier speed for a peer's claimed motion before it
/// counts as chasing (m/s).
const CHASE_ALLOWANCE: f64 = 0.02;
/// A chase longer than this (ticks in a row) is not excused by the chaser
/// fleeing a third robot that does not drive it (counted on, within its
/// half of the barrier): an honest robot pushed on by one it escapes comes
/// at another for a few ticks (4 measured on a 20-robot grid's start).
const CHASE_EXCUSED_TICKS: u32 = 5;

/// Only a peer that claims to turn no faster than this (rad/s) is judged
/// chasing: a forced robot drives its path straight, honest robots jostled
/// in a crowd turn. Without it, 4 honest pairs ended in distrust on a
/// 20-robot forced-path grid (seed 3, robot 3); a peer that never claims
/// anything (silent) is not judged either.
const CHASE_STEADY_TURN: f64 = 0.5;

/// A robot fleeing one not to be counted on, within this many safe
/// distances of it, is excused for breaking the barrier with another. The
/// escape starts as soon as the board senses the intruder (0.5 m): at 2
/// (0.4 m) honest robots fleeing it were blamed on 8 of seeds 1–20 of the
/// default scenario.
const FLEEING_RANGE: f64 = 3.0;

/// An unresponsive peer is left out of the IN choice, but asked again this
/// long (s) after the last request to it: an answer makes it responsive
/// again at once. Shorter than [`TrustConfig::UNRESPONSIVE_GAP_S`], so the
/// state does not lapse between probes.
const UNRESPONSIVE_PROBE_S: f64 = 0.5;

/// Robust trust: an asker left waiting this long (s) is answered before
/// the others ([`links::choose_out_in_turn`]), well within the
/// `trust.unresponsive_s` after which it would take this robot for silent.
const OUT_PATIENCE_S: f64 = 0.5;

/// A duration in seconds as a whole number of ticks, at least one.
fn ticks_of(seconds: f64, dt: f64) -> u64 {
    ((seconds / dt).round() as u64).max(1)
}

/// Robust trust: added to eq 193's score of a peer the board senses whose
/// claims were not checked within [`COOPERATION_TICKS`] (above α = 1.1, the
/// most a trusted peer scores): a liar is asked while it can be caught.
/// With the turns of the OUT choice, on the 20-robot grids of
/// docs/model.md, 29 of 34 robots that sensed a liar distrusted it at the
/// end without it, 40 of 40 with it. [`Agent::evidence_bonus`] adds
/// α(1 − |t|) to it.
const EVIDENCE_ASK_BONUS: f64 = 1.5;

/// Agreement below which a voter's rows count as forged (robust trust).
const AGREEMENT_FLOOR: f64 = 0.5;

/// Requests to one peer not answered since its last answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Unanswered {
    /// Ticks of the first and the last of them.
    since: u64,
    last: u64,
    asks: u32,
}

impl Unanswered {
    fn at(tick: u64) -> Self {
        Self {
            since: tick,
            last: tick,
            asks: 0,
        }
    }
}

/// Why a message's tick rules it out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Untimely {
    /// Older than what the estimates already describe: dropped and counted.
    Stale,
    /// From a tick not reached yet: refused as invalid.
    Future,
}

/// A frame whose every candidate the gate rejected, kept to judge a
/// re-anchoring: its candidates and where the filter put the robot at the
/// frame's time.
#[derive(Clone, Copy, Debug)]
struct RejectedFrame {
    fix: Fix,
    predicted: [f64; 2],
}

/// Everything an agent knows before it starts: its id, the swarm's ids and
/// robot types, the start poses (the thesis's known initial configuration),
/// the leader and its waypoints, and the parameters.
#[derive(Clone, Debug)]
pub struct AgentConfig {
    pub id: AgentId,
    pub index: usize,
    pub agent_ids: Vec<AgentId>,
    pub robot: RobotTypeParams,
    pub starts: Vec<RobotState>,
    pub leader: usize,
    pub waypoints: Vec<[f64; 2]>,
    pub params: Params,
    pub ekf: EkfParams,
    pub dt: f64,
    pub arena: [f64; 2],
    pub misbehaviour: Option<MisbehaviourPlan>,
    /// The scenario's seed and link faults, for the runner's link model.
    pub seed: u64,
    pub links: swarm_common::linkfault::LinkFaults,
    /// The parts beyond the thesis in force (issue 10).
    pub scaling: Scaling,
    /// The trust update in force (issue 11).
    pub trust: TrustConfig,
}

impl AgentConfig {
    /// The form of eq 185 in force.
    pub fn field_variant(&self) -> FieldVariant {
        if self.scaling.local_field {
            FieldVariant::Local(LocalField {
                attraction_radius: self.params.r_vis,
                predict_out_of_reach: self.scaling.predict_out_of_reach,
                ..LocalField::default()
            })
        } else {
            FieldVariant::Thesis
        }
    }

    /// Whether the step is bounded by the radio's reach: sensing on and the
    /// local field predicting only the peers in reach (then the hop bound,
    /// the own field, eq 179's distances and the fleeing excuse follow the
    /// reach too; otherwise they are as before).
    pub fn reach_bounded(&self) -> bool {
        self.scaling.sensing
            && matches!(self.field_variant(), FieldVariant::Local(l) if !l.predict_out_of_reach)
    }

    /// Whether the robust trust layer runs: it needs the sensing.
    pub fn robust_trust(&self) -> bool {
        self.trust.mode == TrustMode::Robust && self.scaling.sensing
    }

    /// The IN utility (eq 193) in force.
    pub fn link_utility(&self) -> LinkUtility {
        if self.scaling.neighbour_links {
            LinkUtility::Neighbours(NeighbourLinks::default())
        } else {
            LinkUtility::Thesis
        }
    }

    /// The safety layer for this robot's type (off unless switched on).
    pub fn safety_params(&self) -> SafetyParams {
        SafetyParams {
            enabled: self.scaling.safety,
            safe_distance: self.scaling.safe_distance,
            v_min: -self.params.v_max,
            v_max: self.params.v_max,
            omega_max: self.params.omega_max,
            rim_speed_max: self.robot.wheel_radius * self.robot.max_wheel_speed,
            half_axle: 0.5 * self.robot.axle_length,
            ..SafetyParams::default()
        }
    }
}

/// A misbehaviour with its start tick and resolved path.
#[derive(Clone, Debug, PartialEq)]
pub struct MisbehaviourPlan {
    pub mode: MisbehaviourMode,
    pub from_tick: u64,
    pub path: Vec<[f64; 2]>,
    pub speed: f64,
    pub lie_offset: [f64; 2],
    pub updates_trust: bool,
}

impl AgentConfig {
    /// The configuration of agent `id` in `scenario`; None if it has no such robot.
    pub fn from_scenario(scenario: &Scenario, id: AgentId) -> Option<Self> {
        let index = scenario.index_of(id)?;
        let misbehaviour = scenario.misbehaviour_of(id).map(|m| MisbehaviourPlan {
            mode: m.mode,
            from_tick: (m.from / scenario.dt).round() as u64,
            path: scenario.forced_path(m),
            speed: m.speed,
            lie_offset: m.lie_offset,
            updates_trust: m.updates_trust,
        });
        Some(Self {
            id,
            index,
            agent_ids: scenario.agent_ids(),
            robot: scenario.robots[index].kind.params(),
            starts: scenario
                .robots
                .iter()
                .map(|r| RobotState::at_rest(r.start[0], r.start[1], r.start[2]))
                .collect(),
            leader: scenario.index_of(scenario.leader_id()).unwrap_or(0),
            waypoints: scenario.leader.waypoints.clone(),
            params: scenario.params.clone(),
            ekf: scenario.ekf.clone(),
            dt: scenario.dt,
            arena: [scenario.arena.width, scenario.arena.height],
            misbehaviour,
            seed: scenario.seed,
            links: scenario.links.clone(),
            scaling: scenario.scaling.clone(),
            trust: scenario.trust.clone(),
        })
    }
}

/// What an agent reads at tick k.
#[derive(Clone, Debug)]
pub struct AgentInput<'a> {
    pub tick: u64,
    pub sensors: SensorPacket,
    /// The fix from frame k − 1, when this robot's LED was lit in it.
    pub fix: Option<Fix>,
    /// Peer states sent to this agent at k − 1, in sender-id order.
    pub states: &'a [PeerState],
    /// Requests sent to this agent at k − 1, in sender-id order.
    pub requests: &'a [Request],
}

/// What an agent does at tick k.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AgentOutput {
    pub command: Command,
    /// Its state, one message per chosen out-link.
    pub states: Vec<PeerState>,
    /// Its requests, one per node it chose to ask.
    pub requests: Vec<Request>,
}

/// Counters an agent keeps about its own traffic and filter.
pub type AgentStats = swarm_common::results::AgentCounters;

/// One robot's mind.
#[derive(Clone, Debug)]
pub struct Agent {
    config: AgentConfig,
    validator: Validator,
    ekf: Ekf,
    /// x̂_ip for every p (own entry: the EKF estimate).
    estimates: Vec<RobotState>,
    /// The trust row each peer last reported (own entry: own row).
    reported_trust: peers::ReportedRows,
    trust: Vec<f64>,
    predictability: Vec<f64>,
    /// Robust trust: peers this robot caught itself, not yet forgiven.
    suspect: Vec<bool>,
    /// Robust trust: how well each voter's rows agree with this robot's
    /// first-hand verdicts, in [0, 1].
    agreement: Vec<f64>,
    /// Robust trust: the tick and outcome of each peer's last checked claim.
    last_check: Vec<Option<(u64, Check)>>,
    /// Robust trust: each peer's motion as the board follows it.
    tracks: Vec<Option<evidence::Track>>,
    /// Robust trust: the last tick each peer endangered this robot.
    last_danger: Vec<Option<u64>>,
    /// Robust trust: the peers with a check, a danger or an agreement on
    /// record (the rest have none of them: the evidence's standing and
    /// vouching passes skip them).
    firsthand: FlaggedList,
    /// Robust trust: each sensed peer's velocity this tick (its claim when
    /// it came this tick, else its track), for the evidence.
    sensed_velocity: Vec<Option<[f64; 2]>>,
    /// Per peer: the requests not answered since its last answer (the
    /// unresponsive state).
    unanswered: Vec<Option<Unanswered>>,
    /// Index by id when the ids are dense enough for a table (the world's
    /// lists name peers by id, tens of them a tick); else the validator's
    /// search.
    index_by_id: Vec<u32>,
    /// The peers whose `unanswered` may be set (a superset: answered ones
    /// are dropped when the list is next read), so that the per-tick
    /// passes over the unresponsive cost what this robot asked.
    open_runs: Vec<usize>,
    /// Per peer: the first tick it asked this robot since this robot last
    /// answered it (the OUT choice's turns, robust trust).
    declined_since: Vec<Option<u64>>,
    /// Last hop count each peer reported; own entry: h_i.
    hops: Vec<u32>,
    /// Nodes asked at k − 1 (`[0]`) and k − 2 (`[1]`).
    asked: [Vec<usize>; 2],
    /// Nodes sent to at the last tick.
    sent_to: Vec<usize>,
    /// Index of the waypoint the leader is heading for, as this agent tracks it.
    waypoint: usize,
    follower: Option<PathFollower>,
    /// The latest frames since the last fused fix whose every candidate the
    /// gate rejected, oldest first (at most [`REANCHOR_FRAMES`]).
    rejected: Vec<RejectedFrame>,
    /// The tick of the last step.
    last_tick: Option<u64>,
    /// A restarted agent holds still until its first fix re-anchors it.
    waiting_for_fix: bool,
    stats: AgentStats,
    /// Per peer: this robot escaped from it at its last step.
    escaping_from: Vec<bool>,
    /// Per peer: its latest claim as it sent it, and the tick it came in.
    /// Not the estimate made from it: that is moved on one tick by eq 183,
    /// which bends v and ω towards the field's command, so a robot driving
    /// straight past the field (the forced one) seemed to turn at 1.2 rad/s
    /// and was excused as turning. Between claims the estimate moves on
    /// further as the field predicts, which such a robot does not follow.
    last_claim: Vec<Option<(u64, RobotState)>>,
    /// Per peer: the last tick this robot sent it its state.
    last_sent: Vec<Option<u64>>,
    /// Per sensed peer: ticks in a row it has come on at this robot while
    /// this robot escaped from it.
    chase_ticks: Vec<u32>,
    /// The tick each peer's state was last accepted (safety cooperation).
    last_heard: Vec<Option<u64>>,
    /// The command sent last tick (the safety layer's acceleration limits).
    previous_command: Command,
    field_variant: FieldVariant,
    link_utility: LinkUtility,
    safety_params: SafetyParams,
    safety: SafetyFilter,
    // Scratch buffers reused every tick.
    /// `estimates`' positions, kept in step entry by entry once synced.
    positions: Vec<[f64; 2]>,
    positions_synced: bool,
    controls: Vec<Command>,
    errors: Vec<Option<f64>>,
    /// The peers `errors` holds an entry for (reset entry by entry).
    errors_of: Vec<usize>,
    /// This tick's sensed neighbours: (index, detection).
    sensed: Vec<(usize, swarm_common::Detection)>,
    /// Positions for this robot's own control: sensed where sensed.
    own_view: Vec<[f64; 2]>,
    distances: Vec<f64>,
    /// This tick's first-hand evidence and verdicts (robust trust).
    evidence: Vec<PeerEvidence>,
    verdicts: Vec<Verdict>,
    /// The peers of `verdicts` other than [`Verdict::Unknown`], with theirs.
    judged: Vec<(usize, Verdict)>,
    /// Sensed peers that do not keep their half of the barrier this tick.
    uncooperative: Vec<bool>,
    /// Sensed peers fleeing, this tick, one not counted on (here, or by
    /// their own word): no near miss is charged to them.
    fleeing_excused: Vec<usize>,
    /// The peers sensed at the last evidence: with the first-hand ones,
    /// the entries of `evidence`, `uncooperative` and `sensed_velocity`
    /// it may have written (reset entry by entry).
    evidence_sensed: Vec<usize>,
    neighbours: Vec<Neighbour>,
    grid: PeerGrid,
    field_pass: FieldPass,
    /// The peers predicted with the field this step ([`Self::select_predicted`]).
    predicted: Vec<bool>,
    /// Each peer's cruise (used while it is not predicted).
    cruise: Vec<Cruise>,
    /// The nodes the local field's grid holds this step.
    members: Vec<u32>,
    /// Whether `members` is exactly the predicted peers and this robot
    /// (the prediction within reach), so that passes over the predicted
    /// visit it instead of every peer.
    members_are_predicted: bool,
    /// A superset of the peers not predicted that may still be moving
    /// (the rest rest where they are): the propagation visits these and
    /// the predicted, not every peer.
    coasting: FlaggedList,
    hop_search: hops::HopSearch,
    /// [`AgentConfig::reach_bounded`], once.
    reach_bounded: bool,
    /// With sensing: this tick's peers in radio reach (the world's list),
    /// ascending.
    in_reach: Vec<usize>,
    /// With sensing: the peers this robot's own field sums over (in reach
    /// or sensed), ascending, with their positions (sensed where sensed).
    near: Vec<(usize, [f64; 2])>,
    /// Peers whose state was accepted within [`PREDICT_HEARD_TICKS`]
    /// (kept as a list so that the selection costs what it holds).
    heard_lately: Vec<usize>,
    /// A step's lists, kept so that a step allocates nothing once they
    /// have grown (taken out of `self` during the step, put back after).
    scratch: StepScratch,
}

/// The per-step lists of [`Agent::step_into`].
#[derive(Clone, Debug, Default)]
struct StepScratch {
    /// Askers this tick: (index, in-degree besides this link).
    askers: Vec<(usize, u32)>,
    /// Peers whose state was accepted this tick, and the index of that
    /// state in the input.
    heard: Vec<usize>,
    accepted: Vec<usize>,
    visible: Vec<usize>,
    candidates: Vec<(usize, f64)>,
    ask: Vec<usize>,
    answer: Vec<usize>,
    waited: Vec<u64>,
    choice: links::ChoiceScratch,
    /// Trust rows of messages the output no longer holds, for the next ones.
    spare_rows: Vec<Vec<f64>>,
}

impl StepScratch {
    /// Lists for a swarm of `n`, which never grow: no peer is in one twice;
    /// trust rows for `answers` messages a tick.
    fn for_swarm(n: usize, answers: usize) -> Self {
        Self {
            askers: Vec::with_capacity(n),
            heard: Vec::with_capacity(n),
            accepted: Vec::with_capacity(n),
            visible: Vec::with_capacity(n),
            candidates: Vec::with_capacity(n),
            ask: Vec::with_capacity(n),
            answer: Vec::with_capacity(n),
            waited: Vec::with_capacity(n),
            choice: links::ChoiceScratch::for_nodes(n),
            spare_rows: (0..answers).map(|_| Vec::with_capacity(n)).collect(),
        }
    }
}

impl Agent {
    pub fn new(config: AgentConfig) -> Self {
        let n = config.agent_ids.len();
        let start_positions: Vec<[f64; 2]> = config.starts.iter().map(|s| [s.x, s.y]).collect();
        let initial_hops = hops::graph_hops(
            &start_positions,
            config.leader,
            config.params.r_vis,
            config.params.hops_cap,
        );
        let validator = Validator::new(
            &config.agent_ids,
            config.id,
            config.params.hops_cap,
            config.params.d_max_in,
            config.arena,
        );
        let follower = config.misbehaviour.as_ref().and_then(|m| {
            (m.mode == MisbehaviourMode::ForcedPath)
                .then(|| PathFollower::new(m.path.clone(), m.speed))
        });
        Self {
            validator,
            ekf: Ekf::new(config.starts[config.index], &config.ekf, config.robot),
            estimates: config.starts.clone(),
            reported_trust: peers::ReportedRows::new(n),
            trust: vec![1.0; n],
            predictability: vec![0.0; n],
            suspect: vec![false; n],
            agreement: vec![1.0; n],
            last_check: vec![None; n],
            tracks: vec![None; n],
            last_danger: vec![None; n],
            firsthand: FlaggedList::new(n),
            sensed_velocity: vec![None; n],
            escaping_from: vec![false; n],
            last_claim: vec![None; n],
            last_sent: vec![None; n],
            chase_ticks: vec![0; n],
            unanswered: vec![None; n],
            open_runs: Vec::with_capacity(4 * swarm_common::MAX_IN_REACH),
            index_by_id: dense_index(&config.agent_ids),
            declined_since: vec![None; n],
            hops: initial_hops,
            asked: [Vec::new(), Vec::new()],
            sent_to: Vec::new(),
            waypoint: 0,
            follower,
            rejected: Vec::with_capacity(REANCHOR_FRAMES),
            last_tick: None,
            waiting_for_fix: false,
            stats: AgentStats::default(),
            last_heard: vec![None; n],
            previous_command: Command::STOP,
            field_variant: config.field_variant(),
            link_utility: config.link_utility(),
            safety_params: config.safety_params(),
            safety: SafetyFilter::for_neighbours(swarm_common::MAX_DETECTIONS),
            positions: vec![[0.0; 2]; n],
            positions_synced: false,
            controls: vec![Command::STOP; n],
            errors: vec![None; n],
            errors_of: Vec::with_capacity(n),
            sensed: Vec::with_capacity(swarm_common::MAX_DETECTIONS),
            own_view: vec![[0.0; 2]; n],
            distances: vec![0.0; n],
            evidence: vec![PeerEvidence::NONE; n],
            verdicts: vec![Verdict::Unknown; n],
            judged: Vec::with_capacity(n),
            uncooperative: vec![false; n],
            fleeing_excused: Vec::with_capacity(swarm_common::MAX_DETECTIONS),
            evidence_sensed: Vec::with_capacity(n),
            neighbours: Vec::with_capacity(swarm_common::MAX_DETECTIONS),
            grid: PeerGrid::for_nodes(n),
            field_pass: FieldPass::for_nodes(n),
            predicted: vec![false; n],
            cruise: vec![Cruise::default(); n],
            members: Vec::with_capacity(n),
            members_are_predicted: false,
            coasting: FlaggedList::full(n),
            hop_search: hops::HopSearch::for_nodes(n),
            reach_bounded: config.reach_bounded(),
            in_reach: Vec::with_capacity(swarm_common::MAX_IN_REACH),
            near: Vec::with_capacity(swarm_common::MAX_IN_REACH + swarm_common::MAX_DETECTIONS),
            heard_lately: Vec::with_capacity(
                2 * (PREDICT_HEARD_TICKS as usize + 1) * config.params.d_max_in as usize,
            ),
            scratch: StepScratch::for_swarm(n, config.params.d_max_out as usize),
            config,
        }
    }

    pub fn id(&self) -> AgentId {
        self.config.id
    }
    pub fn config(&self) -> &AgentConfig {
        &self.config
    }
    pub fn estimate(&self) -> RobotState {
        self.ekf.state()
    }
    pub fn ekf(&self) -> &Ekf {
        &self.ekf
    }
    pub fn peer_estimates(&self) -> &[RobotState] {
        &self.estimates
    }
    pub fn trust(&self) -> &[f64] {
        &self.trust
    }
    pub fn predictability(&self) -> &[f64] {
        &self.predictability
    }
    /// Robust trust: the peers this robot caught itself and has not forgiven.
    pub fn suspects(&self) -> &[bool] {
        &self.suspect
    }
    /// Robust trust: each voter's agreement with this robot's verdicts.
    pub fn agreement(&self) -> &[f64] {
        &self.agreement
    }
    /// Robust trust: the last step's first-hand evidence on every peer.
    pub fn evidence(&self) -> &[PeerEvidence] {
        &self.evidence
    }
    /// Robust trust: the last step's first-hand verdicts on every peer.
    pub fn verdicts(&self) -> &[Verdict] {
        &self.verdicts
    }
    /// Robust trust: the sensed peers not keeping their half of the
    /// safety barrier at the last step.
    pub fn uncooperative(&self) -> &[bool] {
        &self.uncooperative
    }
    pub fn hops(&self) -> u32 {
        self.hops[self.config.index]
    }
    /// Nodes asked for data at the last step (the in-links being formed).
    pub fn asked(&self) -> &[usize] {
        &self.asked[0]
    }
    /// Nodes sent state at the last step (out-links).
    pub fn sent_to(&self) -> &[usize] {
        &self.sent_to
    }
    pub fn stats(&self) -> &AgentStats {
        &self.stats
    }

    /// What it reports of itself after its step at `tick` (recording, view).
    pub fn snapshot(&self, tick: u64) -> AgentSnapshot {
        let mut report = AgentSnapshot::default();
        self.snapshot_into(tick, &mut report);
        report
    }

    /// [`Self::snapshot`] into `report`, in the room its tables already
    /// have: a large swarm's reports are N entries a table, every tick.
    pub fn snapshot_into(&self, tick: u64, report: &mut AgentSnapshot) {
        let ids = &self.config.agent_ids;
        let mode = self.mode_at(tick).map(|m| m.name());
        if report.mode.as_deref() != mode {
            report.mode = mode.map(str::to_string);
        }
        report.estimate = self.estimate();
        report.hops = self.hops();
        report.trust.clone_from(&self.trust);
        report.predictability.clone_from(&self.predictability);
        report.peer_estimates.clone_from(&self.estimates);
        report.peer_estimates[self.config.index] = self.estimate();
        report.asked.clear();
        report.asked.extend(self.asked().iter().map(|&j| ids[j]));
        report.sent_to.clear();
        report.sent_to.extend(self.sent_to.iter().map(|&j| ids[j]));
        report.counters = self.stats;
    }

    /// Whether this agent is waiting for a fix before it moves (after a restart).
    pub fn waiting_for_fix(&self) -> bool {
        self.waiting_for_fix
    }

    /// Its state after the step at `tick`, for a restart.
    pub fn checkpoint(&self, run_id: &str, tick: u64) -> Checkpoint {
        Checkpoint {
            version: crate::checkpoint::CHECKPOINT_VERSION,
            run_id: run_id.to_string(),
            agent: self.config.id,
            tick,
            own: self.ekf.state(),
            estimates: self.estimates.clone(),
            reported_trust: self.reported_trust.to_dense(),
            trust: self.trust.clone(),
            predictability: self.predictability.clone(),
            hops: self.hops.clone(),
            asked: self.asked.clone(),
            sent_to: self.sent_to.clone(),
            waypoint: self.waypoint,
        }
    }

    /// An agent restarted at `tick`: from `checkpoint` when there is a usable
    /// one, otherwise cold (its start pose and initial tables). Either way it
    /// does not move until a fix re-anchors its own estimate.
    pub fn restarted(config: AgentConfig, checkpoint: Option<&Checkpoint>, tick: u64) -> Self {
        let mut agent = Agent::new(config);
        let n_waypoints = agent.config.waypoints.len();
        if let Some(cp) =
            checkpoint.filter(|cp| cp.validate(agent.estimates.len(), n_waypoints).is_ok())
        {
            // At rest: the world's watchdog stopped the robot while it was dead.
            agent.ekf.reset(RobotState {
                v: 0.0,
                omega: 0.0,
                ..cp.own
            });
            agent.estimates = cp.estimates.clone();
            agent.reported_trust = peers::ReportedRows::from_dense(&cp.reported_trust);
            agent.trust = cp.trust.clone();
            agent.predictability = cp.predictability.clone();
            agent.hops = cp.hops.clone();
            agent.asked = cp.asked.clone();
            agent.sent_to = cp.sent_to.clone();
            agent.waypoint = cp.waypoint;
        }
        agent.last_tick = tick.checked_sub(1);
        agent.waiting_for_fix = true;
        agent
    }

    /// Switches this agent to misbehaviour `mode` (None: honest) from `tick`
    /// on, as `swarm ctl misbehave` / `honest` do on a running swarm. Settings
    /// the scenario gave for this agent (path, speed, lie offset) are kept;
    /// otherwise the defaults apply (a forced path along the arena diagonal).
    pub fn set_mode(&mut self, mode: Option<MisbehaviourMode>, tick: u64) {
        let Some(mode) = mode else {
            self.config.misbehaviour = None;
            self.follower = None;
            return;
        };
        let margin = 2.0 * self.config.params.r_robot;
        let [w, h] = self.config.arena;
        let defaults = swarm_common::scenario::Misbehaviour::new(self.config.id, mode, 0.0);
        let plan = self.config.misbehaviour.take().unwrap_or(MisbehaviourPlan {
            mode,
            from_tick: tick,
            path: vec![[margin, margin], [w - margin, h - margin]],
            speed: defaults.speed,
            lie_offset: defaults.lie_offset,
            updates_trust: defaults.updates_trust,
        });
        let plan = MisbehaviourPlan {
            mode,
            from_tick: tick,
            ..plan
        };
        self.follower = (mode == MisbehaviourMode::ForcedPath)
            .then(|| PathFollower::new(plan.path.clone(), plan.speed));
        self.config.misbehaviour = Some(plan);
    }

    /// The misbehaviour in force at `tick`, if any.
    pub fn mode_at(&self, tick: u64) -> Option<MisbehaviourMode> {
        self.config
            .misbehaviour
            .as_ref()
            .filter(|m| tick >= m.from_tick)
            .map(|m| m.mode)
    }

    /// One tick: estimate, update trust, predictability and hops, steer, and
    /// choose links.
    pub fn step(&mut self, input: &AgentInput<'_>) -> AgentOutput {
        let mut out = AgentOutput::default();
        self.step_into(input, &mut out);
        out
    }

    /// [`Self::step`] into `out`, reusing its buffers (its messages' trust
    /// rows too) when the caller keeps `out`. Allocation-free in steady
    /// state (`agent/tests/allocation_free.rs`): the lists, and the room
    /// for the reported trust rows, are sized when the agent is made.
    pub fn step_into(&mut self, input: &AgentInput<'_>, out: &mut AgentOutput) {
        let mut scratch = std::mem::take(&mut self.scratch);
        self.step_with(input, &mut scratch, out);
        self.scratch = scratch;
    }

    fn step_with(
        &mut self,
        input: &AgentInput<'_>,
        scratch: &mut StepScratch,
        out: &mut AgentOutput,
    ) {
        let me = self.config.index;
        let tick = input.tick;
        let mode = self.mode_at(tick);
        // Ticks the estimates must cover: 1 in lockstep, more when a realtime
        // agent fell behind. The estimates describe tick k − elapsed.
        let elapsed = self.last_tick.map_or(1, |last| tick.saturating_sub(last));
        let fresh_from = tick.saturating_sub(elapsed);
        self.update_own_estimate(input);
        self.take_reach(&input.sensors);

        // Requests received (sent at k − 1): the candidates R_i for the OUT choice.
        let askers = &mut scratch.askers;
        askers.clear();
        for r in input.requests {
            let Ok(j) = self.validator.check_request(r) else {
                self.stats.rejected_invalid += 1;
                continue;
            };
            if !timely(&mut self.stats, r.tick, tick, fresh_from) {
                continue;
            }
            self.stats.requests_received += 1;
            // E(d_j) of eq 196 is 0 at d_j = d_max, so an asker asking
            // d_max nodes would never be served: score it by its other
            // inputs, the in-degree it has besides this link.
            if !askers.iter().any(|(a, _)| *a == j) {
                askers.push((j, r.in_degree.saturating_sub(1)));
            }
        }

        // States received (sent at k − 1), accepted only from nodes asked at k − 2.
        let (heard, accepted) = (&mut scratch.heard, &mut scratch.accepted);
        heard.clear();
        accepted.clear();
        for (at_input, msg) in input.states.iter().enumerate() {
            let p = match self.validator.check_state(msg) {
                Ok(p) => p,
                Err(_) => {
                    self.stats.rejected_invalid += 1;
                    continue;
                }
            };
            if !timely(&mut self.stats, msg.tick, tick, fresh_from) {
                continue;
            }
            // After skipped ticks (realtime), answers to the requests of the
            // last step are in too.
            let solicited =
                self.asked[1].contains(&p) || (elapsed > 1 && self.asked[0].contains(&p));
            if !solicited {
                self.stats.dropped_unsolicited += 1;
                continue;
            }
            if let Some(at) = heard.iter().position(|&h| h == p) {
                // Several ticks' states from one peer: the newest counts.
                if msg.tick > input.states[accepted[at]].tick {
                    accepted[at] = at_input;
                }
                self.stats.dropped_stale += 1;
                continue;
            }
            self.stats.states_received += 1;
            if self.last_heard[p].is_none_or(|t| tick - t > PREDICT_HEARD_TICKS) {
                self.heard_lately.push(p);
            }
            self.last_heard[p] = Some(tick);
            self.unanswered[p] = None;
            heard.push(p);
            accepted.push(at_input);
        }
        let (heard, accepted) = (&scratch.heard, &scratch.accepted);

        for p in self.errors_of.drain(..) {
            self.errors[p] = None;
        }
        self.propagate_peers(tick, elapsed, heard, input.states, accepted);
        self.estimates[me] = self.ekf.state();
        self.positions[me] = [self.estimates[me].x, self.estimates[me].y];
        self.sense_neighbours(&input.sensors);
        if self.config.scaling.sensing {
            self.gather_near();
        }
        for (&p, &at) in heard.iter().zip(accepted) {
            self.last_claim[p] = Some((tick, input.states[at].state));
        }
        // A restarted agent's own estimate is stale until its first fix, and
        // every sensed position is placed from it: no evidence until then.
        if self.config.robust_trust() && !self.waiting_for_fix {
            self.gather_evidence(tick, &input.sensors, heard);
        }

        let p = &self.config.params;
        predictability::update_predictability(
            p,
            me,
            &mut self.predictability,
            &self.errors,
            elapsed,
        );
        // Eq 179's proximity incident: the sensed range where sensed, the
        // radio estimate elsewhere; with sensing, a peer out of radio reach
        // is far (its estimate is a guess, and its true distance is over
        // r_vis, where the term is below 1e-48).
        let own_at = self.positions[me];
        let range = |q: [f64; 2]| (q[0] - own_at[0]).hypot(q[1] - own_at[1]);
        if self.reach_bounded {
            self.distances.fill(f64::INFINITY);
            self.distances[me] = 0.0;
            for &j in &self.in_reach {
                self.distances[j] = range(self.positions[j]);
            }
        } else {
            for (d, &q) in self.distances.iter_mut().zip(&self.positions) {
                *d = range(q);
            }
        }
        for &(j, d) in &self.sensed {
            self.distances[j] = d.range;
        }
        let distances = &self.distances;
        // The voters' rows: on the stack (the in-degree is small by
        // construction), or collected when there are more.
        let mut inline_rows: [(usize, &[f64]); trust::INLINE_VOTERS] =
            [(0, &[]); trust::INLINE_VOTERS];
        let spilled_rows: Vec<(usize, &[f64])>;
        let heard_rows: &[(usize, &[f64])] = if heard.len() <= trust::INLINE_VOTERS {
            for (slot, &j) in inline_rows.iter_mut().zip(heard) {
                *slot = (j, self.reported_trust.row(j));
            }
            &inline_rows[..heard.len()]
        } else {
            spilled_rows = heard
                .iter()
                .map(|&j| (j, self.reported_trust.row(j)))
                .collect();
            &spilled_rows
        };
        // Trust is part of the control a forced robot ignores (see
        // `Misbehaviour::updates_trust`).
        let taken_over = mode == Some(MisbehaviourMode::ForcedPath)
            && !self
                .config
                .misbehaviour
                .as_ref()
                .is_some_and(|m| m.updates_trust);
        if taken_over {
            // A forced robot's trust row stays as it was taken over.
        } else if self.config.robust_trust() {
            trust::update_trust_robust(
                p,
                &self.config.trust,
                me,
                &mut self.trust,
                &mut self.suspect,
                heard_rows,
                &self.agreement,
                &self.evidence,
                distances,
                &self.predictability,
                elapsed,
            );
        } else {
            trust::update_trust(
                p,
                me,
                &mut self.trust,
                heard_rows,
                distances,
                &self.predictability,
                elapsed,
            );
        }
        // Pruned every tick, whatever the mode: it is filled on every ask.
        let unanswered = &self.unanswered;
        self.open_runs.retain(|&j| unanswered[j].is_some());
        // An unresponsive peer is held at neutral trust: not counted on, no
        // vote weight, and not distrusted (silence may be a fault, not
        // intent). It regrows at λ1 per tick once it answers again.
        if self.config.robust_trust() && !taken_over {
            for k in 0..self.open_runs.len() {
                let j = self.open_runs[k];
                if j != me && self.is_unresponsive(j, tick) {
                    self.trust[j] = self.trust[j].min(0.0);
                }
            }
        }
        // Eq 182 needs only the smallest count heard.
        let nearest_heard = heard.iter().map(|&j| self.hops[j]).min();
        let eq182 = hops::update_hops(
            me == self.config.leader,
            self.hops[me],
            nearest_heard.as_slice(),
            p.hops_cap,
        );
        // Eq 182 alone counts up round loops of nodes that hear only each
        // other: the graph bounds this agent's own count, and stands in for
        // a node never heard from, so that a node unreachable at the start
        // is not locked out for good (hops.rs). With sensing the graph's
        // edges here are the radio's reach; without, the graph is the one
        // this agent sees in its estimates of everyone.
        if self.reach_bounded {
            let bound = hops::reach_bound(&self.hops, &self.in_reach, p.hops_cap);
            self.hops[me] = eq182.min(bound);
            let next = self.hops[me].saturating_add(1).min(p.hops_cap);
            for &j in &self.in_reach {
                if self.hops[j] >= p.hops_cap {
                    self.hops[j] = next;
                }
            }
        } else {
            let graph =
                self.hop_search
                    .run(&self.positions, self.config.leader, p.r_vis, p.hops_cap);
            for (h, bound) in self.hops.iter_mut().zip(graph) {
                if *h >= p.hops_cap {
                    *h = *bound;
                }
            }
            self.hops[me] = eq182.min(graph[me]);
        }
        self.reported_trust.set(me, &self.trust);

        // Set again by the safety layer's escape, when it runs.
        self.escaping_from.fill(false);
        let command = if self.waiting_for_fix {
            Command::STOP
        } else {
            let nominal = self.steer(mode);
            // The misbehaving robot is not filtered: that is its misbehaviour.
            if mode.is_none() {
                self.keep_safe(nominal)
            } else {
                nominal
            }
        };
        self.previous_command = command;
        let p = &self.config.params;

        // The game: whom to ask (IN, among visible nodes) and whom to answer
        // (OUT, among the askers). With sensing, the world says whom the
        // radio reaches (true distance); otherwise eq 177 on the estimates.
        let StepScratch {
            askers,
            visible,
            candidates,
            ask,
            answer,
            waited,
            choice,
            spare_rows,
            ..
        } = scratch;
        visible.clear();
        if self.config.scaling.sensing {
            visible.extend_from_slice(&self.in_reach);
        } else {
            *visible = links::visible(&self.positions, me, p.r_vis);
        }
        ask.clear();
        answer.clear();
        match mode {
            Some(MisbehaviourMode::Silent) => {}
            Some(MisbehaviourMode::Flood) => {
                ask.extend_from_slice(visible);
                answer.extend_from_slice(visible);
            }
            _ => {
                let robust = self.config.robust_trust();
                // Robust trust: an unresponsive peer is not a source; it
                // is only probed (below).
                candidates.clear();
                let own_velocity = self.estimates[me].ground_velocity();
                candidates.extend(
                    visible
                        .iter()
                        .filter(|&&j| !(robust && self.is_unresponsive(j, tick)))
                        .map(|&j| {
                            let (distance, closing) = self.approach(j, own_velocity);
                            (
                                j,
                                links::in_score_with(
                                    p,
                                    &self.link_utility,
                                    self.trust[j],
                                    self.predictability[j],
                                    self.hops[j],
                                    distance,
                                    closing,
                                ) + self.evidence_bonus(j, tick),
                            )
                        }),
                );
                links::choose_in_into(p, candidates, choice, ask);
                if robust {
                    self.probe_unresponsive(tick, visible, candidates, ask);
                }
                if robust {
                    waited.clear();
                    waited.extend(askers.iter().map(|&(j, _)| {
                        self.declined_since[j].map_or(0, |t| tick.saturating_sub(t))
                    }));
                    let patience = ticks_of(OUT_PATIENCE_S, self.config.dt);
                    links::choose_out_in_turn_into(p, askers, waited, patience, choice, answer);
                } else {
                    links::choose_out_into(p, askers, choice, answer);
                }
            }
        }
        // An asker waits until it is answered, also over the ticks it asks
        // someone else (as its own count of unanswered requests does).
        for &(j, _) in askers.iter() {
            self.declined_since[j].get_or_insert(tick);
        }
        for &j in answer.iter() {
            self.declined_since[j] = None;
        }
        let gap = TrustConfig::unresponsive_gap_ticks(self.config.dt);
        for &j in ask.iter() {
            if self.unanswered[j].is_none() {
                self.open_runs.push(j);
            }
            let run = self.unanswered[j].get_or_insert(Unanswered::at(tick));
            // Asked again after a long gap: the need lapsed in between, and
            // a peer serving its askers in turn had no request to answer.
            if tick - run.last > gap {
                *run = Unanswered::at(tick);
            }
            run.last = tick;
            run.asks += 1;
        }
        let in_degree = ask.len() as u32;
        self.messages(tick, mode, ask, answer, in_degree, command, spare_rows, out);
        self.asked.swap(0, 1);
        self.asked[0].clear();
        self.asked[0].extend_from_slice(ask);
        self.sent_to.clear();
        self.sent_to.extend_from_slice(answer);
    }

    fn update_own_estimate(&mut self, input: &AgentInput<'_>) {
        let s = &input.sensors;
        let mut ok = true;
        // Normally one tick since the last step; a realtime agent that fell
        // behind skips ticks, and its filter must cover all of them.
        let elapsed = match self.last_tick {
            Some(last) => input.tick.saturating_sub(last),
            None => input.tick,
        };
        self.last_tick = Some(input.tick);
        if elapsed > 0 {
            ok &= self
                .ekf
                .predict(s.accel, elapsed as f64 * self.config.dt)
                .is_ok();
        }
        ok &= self
            .ekf
            // The world's encoders average over its last tick.
            .update_odometry(s.wheel_left, s.wheel_right, s.gyro, s.accel, self.config.dt)
            .is_ok();
        if let Some(fix) = input.fix.filter(|f| f.robot == self.config.id) {
            ok &= self.take_fix(&fix, input.tick);
        }
        if !ok {
            self.stats.ekf_errors += 1;
        }
    }

    /// Data association and re-anchoring for one frame's fix; false on a
    /// filter error. The candidate with the smallest Mahalanobis distance
    /// to the prediction is fused if it passes the gate. When none does, the
    /// frame is kept: the filter re-anchors only when [`REANCHOR_FRAMES`]
    /// such frames in a row hold a candidate each that agree with each other
    /// once the odometry since is accounted for (the same offset from the
    /// prediction), and only one such chain exists. A reflection that moves
    /// independently of the robot, or a fixed one while the robot moves,
    /// never forms a chain; the LED does whenever the filter, not the
    /// camera, is wrong (e.g. after wheels slipped against a wall).
    fn take_fix(&mut self, fix: &Fix, tick: u64) -> bool {
        // The frame of tick t is delivered at t + 1 (later in a realtime run
        // that fell behind): the fix shows the robot that long ago.
        let age = tick.saturating_sub(fix.tick).max(1) as f64 * self.config.dt;
        if self.waiting_for_fix && fix.candidates().len() == 1 {
            // A restarted agent's own estimate is stale: take the only spot.
            let c = fix.best();
            self.ekf.relocalize(c.x, c.y, age);
            self.waiting_for_fix = false;
            self.rejected.clear();
            self.stats.fixes_fused += 1;
            return true;
        }
        let mut nearest: Option<(f64, FixCandidate)> = None;
        for c in fix.candidates() {
            match self.ekf.fix_mahalanobis2(c.x, c.y, age) {
                Ok(d2) if nearest.is_none_or(|(best, _)| d2 < best) => nearest = Some((d2, *c)),
                Ok(_) => {}
                Err(_) => return false,
            }
        }
        if !self.waiting_for_fix
            && let Some((_, c)) = nearest
        {
            match self.ekf.update_fix(c.x, c.y, age) {
                Ok(FixOutcome::Fused { .. }) => {
                    self.stats.fixes_fused += 1;
                    self.rejected.clear();
                    return true;
                }
                Ok(FixOutcome::Rejected { .. }) => {
                    self.stats.fixes_rejected += 1;
                    let since = self
                        .rejected
                        .last()
                        .map_or(self.config.agent_ids.len() as u64, |f| {
                            fix.tick.saturating_sub(f.fix.tick)
                        });
                    let slide = SLIP_SPEED * since as f64 * self.config.dt;
                    self.ekf.inflate_position(slide * slide);
                }
                Err(_) => return false,
            }
        }
        if self.rejected.len() == REANCHOR_FRAMES {
            self.rejected.remove(0);
        }
        self.rejected.push(RejectedFrame {
            fix: *fix,
            predicted: self.ekf.position_at_age(age),
        });
        if let Some(c) = self.reanchor_candidate() {
            self.ekf.relocalize(c.x, c.y, age);
            self.rejected.clear();
            if std::mem::take(&mut self.waiting_for_fix) {
                self.stats.fixes_fused += 1;
            } else {
                self.stats.relocalizations += 1;
            }
        }
        true
    }

    /// The newest rejected frame's candidate that heads the one chain of
    /// agreeing candidates over the kept frames, if there is exactly one
    /// (see [`Self::take_fix`]): each frame's candidate must be offset from
    /// the prediction as the next frame's is, within the fixes' noise and
    /// the odometry error the time between them allows.
    fn reanchor_candidate(&self) -> Option<FixCandidate> {
        if self.rejected.len() < REANCHOR_FRAMES {
            return None;
        }
        // Two fixes of the same point differ by √2·σ_fix; allow 3 of those.
        let noise = 3.0 * std::f64::consts::SQRT_2 * self.config.ekf.fix_sigma + REANCHOR_DRIFT;
        let offset =
            |f: &RejectedFrame, c: &FixCandidate| [c.x - f.predicted[0], c.y - f.predicted[1]];
        let gap = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
        let (newest, older) = self.rejected.split_last()?;
        let mut chain: Option<(FixCandidate, [f64; 2])> = None;
        for c in newest.fix.candidates() {
            let head = offset(newest, c);
            let mut o = head;
            let mut agrees = true;
            for f in older.iter().rev() {
                let nearest = f
                    .fix
                    .candidates()
                    .iter()
                    .map(|d| offset(f, d))
                    .min_by(|a, b| gap(*a, o).total_cmp(&gap(*b, o)));
                match nearest {
                    Some(n) if gap(n, o) <= noise => o = n,
                    _ => {
                        agrees = false;
                        break;
                    }
                }
            }
            if !agrees {
                continue;
            }
            match chain {
                // Two different sources agree with the odometry: ambiguous.
                Some((_, first)) if gap(first, head) > noise => return None,
                Some(_) => {}
                None => chain = Some((*c, head)),
            }
        }
        chain.map(|(c, _)| c)
    }

    /// Eq 183/184: every peer's estimate moves from k − `elapsed` to k, one
    /// tick at a time, under the control this agent predicts for it. A
    /// received state (`heard[i]` sent `states[accepted[i]]`) replaces its estimate at
    /// the tick it carries (eq 184), after its prediction error for that
    /// tick is noted, and moves on from there.
    fn propagate_peers(
        &mut self,
        tick: u64,
        elapsed: u64,
        heard: &[usize],
        states: &[PeerState],
        accepted: &[usize],
    ) {
        let me = self.config.index;
        let dt = self.config.dt;
        // A long stall is covered by one longer first step, so that a step's
        // cost stays bounded.
        let steps = elapsed.min(MAX_PEER_STEPS);
        // Kept in step with the estimates, entry by entry, once synced.
        if !std::mem::replace(&mut self.positions_synced, true) {
            for (slot, s) in self.positions.iter_mut().zip(&self.estimates) {
                *slot = [s.x, s.y];
            }
        }
        for remaining in (0..=steps).rev() {
            // The estimates now describe tick k − remaining (or older, on the
            // first step after a long stall).
            for (&p, &at) in heard.iter().zip(accepted) {
                let msg = &states[at];
                let lag = tick - msg.tick;
                if lag == remaining || (remaining == steps && lag > steps) {
                    let predicted = self.estimates[p];
                    self.errors[p] =
                        Some((predicted.x - msg.state.x).hypot(predicted.y - msg.state.y));
                    self.errors_of.push(p);
                    self.estimates[p] = msg.state;
                    self.coasting.insert(p);
                    self.positions[p] = [msg.state.x, msg.state.y];
                    self.reported_trust.set(p, &msg.trust);
                    self.hops[p] = msg.hops;
                }
            }
            if remaining == 0 {
                break;
            }
            let span = if remaining == steps {
                (elapsed - steps + 1) as f64 * dt
            } else {
                dt
            };
            if remaining == steps {
                self.select_predicted(tick);
            }
            let leader_goal = self.tracked_leader_goal();
            self.predict_peer_controls(leader_goal);
            let p = &self.config.params;
            let decay = Cruise::decay(span, p.peer_tau);
            if !self.members_are_predicted {
                for q in (0..self.estimates.len()).filter(|&q| q != me) {
                    self.propagate_peer(q, span, decay);
                }
                continue;
            }
            for i in 0..self.members.len() {
                let q = self.members[i] as usize;
                if q != me {
                    self.propagate_peer(q, span, decay);
                }
            }
            // The predicted are done; a peer coasting at rest stays where
            // it is (and leaves the list until it moves again).
            let mut coasting = std::mem::take(&mut self.coasting);
            coasting.retain(|q| {
                let resting = self.estimates[q].v == 0.0 && self.estimates[q].omega == 0.0;
                let moves = q != me && !self.predicted[q] && !resting;
                if moves {
                    self.propagate_peer(q, span, decay);
                }
                moves
            });
            self.coasting = coasting;
        }
    }

    /// Peer q's estimate `span` on: with the field's prediction if it is
    /// predicted, else coasting (`decay` = [`Cruise::decay`] over `span`).
    /// A peer coasting at rest stays where it is.
    fn propagate_peer(&mut self, q: usize, span: f64, decay: f64) {
        let resting = self.estimates[q].v == 0.0 && self.estimates[q].omega == 0.0;
        if !self.predicted[q] && resting {
            return;
        }
        let tau = self.config.params.peer_tau;
        let next = if self.predicted[q] {
            peers::propagate(&self.estimates[q], self.controls[q], tau, span)
        } else {
            self.cruise[q].advance(&self.estimates[q], decay, tau)
        };
        self.estimates[q] = next;
        self.positions[q] = [next.x, next.y];
    }

    /// Which peers get eq 183's field prediction this step. The thesis
    /// predicts everyone, and so does the local field when the radio's
    /// reach is unknown (sensing off: the hop bound searches the map of
    /// everyone's estimates). With sensing the local field predicts only
    /// the peers in radio reach, those heard from within
    /// [`PREDICT_HEARD_TICKS`] (their next state is judged against the
    /// prediction: predictability) and the leader (everyone makes way out
    /// of its lane, placed from the estimate of it: coasting, it stopped
    /// where last heard, and on 50–200-robot grids the leader ended up to
    /// 1 m short of its goal); the rest coast (see [`Cruise`]), so
    /// that a step costs what the neighbourhood holds, not what the swarm
    /// does. The grid then holds the predicted peers and this robot: a
    /// coasting estimate is a guess, and is left out of the predictions.
    fn select_predicted(&mut self, tick: u64) {
        let me = self.config.index;
        // Pruned every tick, whatever the field: it is filled on every
        // state heard after a silence.
        let last_heard = &self.last_heard;
        self.heard_lately
            .retain(|&q| last_heard[q].is_some_and(|t| tick - t <= PREDICT_HEARD_TICKS));
        self.heard_lately.sort_unstable();
        self.heard_lately.dedup();
        self.members_are_predicted = false;
        let FieldVariant::Local(local) = self.field_variant else {
            self.predicted.iter_mut().for_each(|p| *p = true);
            return;
        };
        if !self.config.scaling.sensing || local.predict_out_of_reach {
            self.predict_everyone(local);
            return;
        }
        for &m in &self.members {
            self.predicted[m as usize] = false;
            // It may coast from now on.
            self.coasting.insert(m as usize);
        }
        self.members_are_predicted = true;
        self.members.clear();
        let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        let leader = [self.config.leader];
        for &q in self
            .in_reach
            .iter()
            .chain(&self.heard_lately)
            .chain(&leader)
        {
            // A NaN estimate is predicted by no one (and filed nowhere).
            if q != me && !self.predicted[q] && finite(&self.positions[q]) {
                self.predicted[q] = true;
                self.members.push(q as u32);
            }
        }
        self.members.push(me as u32);
        self.members.sort_unstable();
    }

    /// Every peer with a finite estimate predicted, the grid over all the
    /// nodes within reach of them.
    fn predict_everyone(&mut self, local: LocalField) {
        let me = self.config.index;
        let [x, y] = self.positions[me];
        let distance_sq = |[xq, yq]: [f64; 2]| (xq - x) * (xq - x) + (yq - y) * (yq - y);
        let mut farthest_sq: f64 = 0.0;
        for (q, &position) in self.positions.iter().enumerate() {
            let d_sq = distance_sq(position);
            // A NaN estimate is predicted by no one (and filed nowhere).
            self.predicted[q] = q != me && d_sq.is_finite();
            if self.predicted[q] {
                farthest_sq = farthest_sq.max(d_sq);
            }
        }
        let within = farthest_sq.sqrt() + local.reach(&self.config.params);
        self.members.clear();
        for (q, &position) in self.positions.iter().enumerate() {
            if distance_sq(position) <= within * within || q == me {
                self.members.push(q as u32);
            }
        }
    }

    /// The index of robot `id`, if it is one of the swarm's.
    fn index_of(&self, id: AgentId) -> Option<usize> {
        if self.index_by_id.is_empty() {
            return self.validator.index_of(id);
        }
        match self.index_by_id.get(id as usize) {
            Some(&i) if i != u32::MAX => Some(i as usize),
            _ => None,
        }
    }

    /// This tick's radio reach as peer indices (with sensing; the world's
    /// list, unknown ids and this robot left out), ascending.
    fn take_reach(&mut self, sensors: &SensorPacket) {
        self.in_reach.clear();
        if !self.config.scaling.sensing {
            return;
        }
        let me = self.config.index;
        for &id in sensors.in_reach.ids() {
            if let Some(j) = self.index_of(id).filter(|&j| j != me) {
                self.in_reach.push(j);
            }
        }
        self.in_reach.sort_unstable();
        self.in_reach.dedup();
    }

    /// The peers this robot's own field sums over with sensing: those in
    /// radio reach at their estimates and those the board senses where it
    /// senses them, ascending. An estimate of a peer out of reach is a
    /// guess (it coasts), and must not pull or push this robot.
    fn gather_near(&mut self) {
        self.near.clear();
        for &j in &self.in_reach {
            self.near.push((j, self.positions[j]));
        }
        for k in 0..self.sensed.len() {
            let (j, d) = self.sensed[k];
            let at = self.own_view_of(d);
            match self.near.binary_search_by_key(&j, |&(q, _)| q) {
                Ok(slot) => self.near[slot].1 = at,
                Err(slot) => self.near.insert(slot, (j, at)),
            }
        }
    }

    /// The leader's current waypoint as this agent tracks it from its
    /// estimate of the leader (the pilot's command is known to everyone).
    fn tracked_leader_goal(&mut self) -> Option<[f64; 2]> {
        let leader = self.estimates[self.config.leader];
        while let Some(w) = self.config.waypoints.get(self.waypoint) {
            let last = self.waypoint + 1 == self.config.waypoints.len();
            if !last
                && (w[0] - leader.x).hypot(w[1] - leader.y) < self.config.params.waypoint_radius
            {
                self.waypoint += 1;
            } else {
                return Some(*w);
            }
        }
        None
    }

    fn steer(&mut self, mode: Option<MisbehaviourMode>) -> Command {
        let me = self.config.index;
        let own = self.estimates[me];
        // A forced robot drives its path, then rejoins the formation.
        if mode == Some(MisbehaviourMode::ForcedPath)
            && let Some(f) = self.follower.as_mut().filter(|f| !f.finished())
        {
            return f.command(&own, self.config.params.omega_max);
        }
        let leader_goal = self.tracked_leader_goal();
        let (goal, migration) = self.goal_terms(me, leader_goal);
        let p = &self.config.params;
        if let FieldVariant::Local(local) = &self.field_variant
            && self.reach_bounded
        {
            // The peers in reach or sensed (`gather_near`), sensed where
            // sensed: O(neighbours).
            let trust = &self.trust;
            let peers = self.near.iter().map(|&(j, at)| (at, trust[j]));
            let force =
                field::local_field_force(p, local, self.positions[me], peers, goal, migration);
            return field::control_from_force(p, force, own.theta);
        }
        // Sensed neighbours where they are sensed, radio estimates elsewhere.
        self.own_view.copy_from_slice(&self.positions);
        let (sin, cos) = own.theta.sin_cos();
        for &(j, d) in &self.sensed {
            let [ax, ay] = d.offset();
            self.own_view[j] = [own.x + cos * ax - sin * ay, own.y + sin * ax + cos * ay];
        }
        let p = &self.config.params;
        let force = match &self.field_variant {
            FieldVariant::Thesis => field::field_force(p, me, &self.own_view, &self.trust, goal),
            FieldVariant::Local(local) => field::local_field_force(
                p,
                local,
                self.own_view[me],
                self.own_view
                    .iter()
                    .zip(&self.trust)
                    .enumerate()
                    .filter(|&(j, _)| j != me)
                    .map(|(_, (&q, &t))| (q, t)),
                goal,
                migration,
            ),
        };
        field::control_from_force(p, force, own.theta)
    }

    /// Node `q`'s goal (the leader's own waypoint, leader only) and migration
    /// target (the leader's waypoint, for everyone else under the local
    /// field) given the leader's current waypoint.
    fn goal_terms(
        &self,
        q: usize,
        leader_goal: Option<[f64; 2]>,
    ) -> (Option<[f64; 2]>, Option<field::Migration>) {
        let is_leader = q == self.config.leader;
        let goal = leader_goal.filter(|_| is_leader);
        let leader = self.positions[self.config.leader];
        let migration = match self.field_variant {
            FieldVariant::Local(_) => leader_goal
                .filter(|_| !is_leader)
                .map(|waypoint| field::Migration { waypoint, leader }),
            FieldVariant::Thesis => None,
        };
        (goal, migration)
    }

    /// Eq 183: the control this agent predicts for every peer from its
    /// estimates (`positions`) and the peer's reported trust row, with the
    /// field variant in force; the local field visits only the pairs of
    /// peers within reach of each other (a grid over the estimates), each
    /// pair once, so the whole is O(N·neighbours).
    fn predict_peer_controls(&mut self, leader_goal: Option<[f64; 2]>) {
        let me = self.config.index;
        if let FieldVariant::Local(local) = self.field_variant {
            // Cells of half the reach: the 25 cells about a node that its
            // pairs are looked for in cover 30 % less ground than 9 cells of
            // the whole reach.
            self.grid.rebuild_over(
                &self.positions,
                &self.members,
                0.5 * local.reach(&self.config.params),
            );
            // Out of self while the pass reads the rest of it (no allocation).
            let mut pass = std::mem::take(&mut self.field_pass);
            pass.run(
                &self.config.params,
                &local,
                &self.grid,
                &self.positions,
                |q| self.reported_trust.distrusting_row(q),
                |q| self.goal_terms(q, leader_goal),
            );
            // Every predicted peer is one of the members.
            for (&q, &force) in self.grid.members().iter().zip(pass.forces()) {
                let q = q as usize;
                if q != me && self.predicted[q] {
                    let p = &self.config.params;
                    self.controls[q] = field::control_from_force(p, force, self.estimates[q].theta);
                }
            }
            self.field_pass = pass;
            return;
        }
        for q in 0..self.estimates.len() {
            if q == me || !self.predicted[q] {
                continue;
            }
            let (goal, _) = self.goal_terms(q, leader_goal);
            let p = &self.config.params;
            let force = field::field_force(p, q, &self.positions, self.reported_trust.row(q), goal);
            self.controls[q] = field::control_from_force(p, force, self.estimates[q].theta);
        }
    }

    /// This tick's detections as (peer index, detection); unknown ids and
    /// this robot itself are left out.
    fn sense_neighbours(&mut self, sensors: &SensorPacket) {
        self.sensed.clear();
        if !self.config.scaling.sensing {
            return;
        }
        let me = self.config.index;
        for d in sensors.proximity.detections() {
            if let Some(j) = self.index_of(d.id).filter(|&j| j != me) {
                self.sensed.push((j, *d));
            }
        }
    }

    /// Whether peer j is unresponsive (robust trust): asked at least
    /// [`TrustConfig::UNRESPONSIVE_ASKS`] times over `trust.unresponsive_s`
    /// (never [`TrustConfig::UNRESPONSIVE_GAP_S`] apart, the last no longer
    /// ago than that, the requests spanning half of `unresponsive_s` at
    /// least) without a single answer. A peer behind a lossy radio answers some of
    /// them and is not; a live honest peer answers every asker in turn
    /// ([`links::choose_out_in_turn`]), so only a silent, dead or cut-off
    /// one is. It is held at trust ≤ 0, left out of the IN choice and only
    /// probed ([`Self::probe_unresponsive`]); one answer clears it.
    fn is_unresponsive(&self, j: usize, tick: u64) -> bool {
        // Most peers were never asked: no division for them.
        if self.unanswered[j].is_none() || !self.config.robust_trust() {
            return false;
        }
        let span = self.config.trust.unresponsive_ticks(self.config.dt);
        let gap = TrustConfig::unresponsive_gap_ticks(self.config.dt);
        self.unanswered[j].is_some_and(|run| {
            // Asked over half the span at least: a need of half a second
            // that lapsed (a busy peer answering others in turn, then out
            // of reach) is not silence a second later.
            run.asks >= TrustConfig::UNRESPONSIVE_ASKS
                && tick.saturating_sub(run.since) >= span
                && 2 * run.last.saturating_sub(run.since) >= span
                && tick.saturating_sub(run.last) <= gap
        })
    }

    /// Asks the unresponsive peers in reach [`UNRESPONSIVE_PROBE_S`] after
    /// the last request to them, in
    /// a free slot of `ask` or in place of its lowest-scored choice, so that
    /// one that answers again is heard at once.
    fn probe_unresponsive(
        &self,
        tick: u64,
        visible: &[usize],
        candidates: &[(usize, f64)],
        ask: &mut Vec<usize>,
    ) {
        let d_max = self.config.params.d_max_in as usize;
        for &j in visible {
            let probe = ticks_of(UNRESPONSIVE_PROBE_S, self.config.dt);
            let due = self.unanswered[j]
                .is_some_and(|Unanswered { last, .. }| tick.saturating_sub(last) >= probe);
            if !due || !self.is_unresponsive(j, tick) || ask.contains(&j) || d_max == 0 {
                continue;
            }
            if ask.len() >= d_max {
                let score = |k: usize| {
                    candidates
                        .iter()
                        .find(|(c, _)| *c == k)
                        .map_or(f64::INFINITY, |(_, s)| *s)
                };
                let lowest = (0..ask.len()).min_by(|&a, &b| {
                    score(ask[a])
                        .total_cmp(&score(ask[b]))
                        .then(ask[b].cmp(&ask[a]))
                });
                match lowest {
                    Some(at) if !self.is_unresponsive(ask[at], tick) => {
                        ask.remove(at);
                    }
                    _ => continue,
                }
            }
            ask.push(j);
            ask.sort_unstable();
        }
    }

    /// Robust trust: an IN bonus for a peer the board senses whose claims
    /// this robot has not checked lately, so that what it claims is heard
    /// while it can be checked. It also tops eq 193's α|t| up to α: checking
    /// a claim is worth as much whatever the peer's trust, and a peer that
    /// the votes of others left near 0 (a liar caught elsewhere) otherwise
    /// lost every tick to the trusted neighbours that were also unchecked,
    /// and was never checked here.
    fn evidence_bonus(&self, j: usize, tick: u64) -> f64 {
        if !self.config.robust_trust() {
            return 0.0;
        }
        let sensed = self.sensed.iter().any(|(k, _)| *k == j);
        let checked = self.last_check[j].is_some_and(|(t, _)| tick - t <= COOPERATION_TICKS);
        if sensed && !checked {
            let alpha = self.config.params.alpha;
            EVIDENCE_ASK_BONUS + alpha * (1.0 - self.trust[j].abs())
        } else {
            0.0
        }
    }

    /// Every peer's unresponsive state at `tick` (see [`Self::is_unresponsive`]).
    pub fn unresponsive(&self, tick: u64) -> Vec<bool> {
        (0..self.unanswered.len())
            .map(|j| self.is_unresponsive(j, tick))
            .collect()
    }

    /// Robust trust's first-hand evidence for this tick (see
    /// [`crate::evidence`]): every claim heard is checked against the board,
    /// every sensed peer's approach against the barrier, every voter's row
    /// against this robot's verdicts. Fills `evidence`, `verdicts` and
    /// `uncooperative`, and moves `agreement` and `last_check` on.
    fn gather_evidence(&mut self, tick: u64, sensors: &SensorPacket, heard: &[usize]) {
        let me = self.config.index;
        let own = self.estimates[me];
        let own_at = [own.x, own.y];
        let velocity = RobotState::ground_velocity;
        let own_velocity = velocity(&own);
        let cfg = &self.config.trust;
        let detections = sensors.proximity.detections();
        // The board reports the nearest first: a full board vouches only
        // for the range of its farthest detection.
        let horizon = if detections.len() < swarm_common::MAX_DETECTIONS {
            self.config.scaling.r_sense
        } else {
            detections.iter().map(|d| d.range).fold(0.0, f64::max)
        };
        let safety = &self.safety_params;
        // Where eq 179's proximity term may rightly lower a voter's trust.
        let near_miss = 3.0 * self.config.params.r_robot;
        let barrier = Barrier {
            safe_distance: safety.safe_distance,
            lookahead: safety.lookahead,
            gamma: safety.gamma,
        };
        // Verdicts from what this robot knew before this tick's evidence:
        // bad wherever caught, honest only where sensed.
        for (p, _) in self.judged.drain(..) {
            self.verdicts[p] = Verdict::Unknown;
        }
        // Only a peer heard from can have been caught (a suspect).
        for &p in self.firsthand.items() {
            if p != me && self.suspect[p] && self.trust[p] < 0.0 {
                self.verdicts[p] = Verdict::Bad;
                self.judged.push((p, Verdict::Bad));
            }
        }
        for &(p, _) in &self.sensed {
            let checked = self.last_check[p]
                .filter(|(t, _)| tick - t <= COOPERATION_TICKS)
                .map(|(_, c)| c);
            if self.verdicts[p] == Verdict::Unknown
                && checked != Some(Check::Lie)
                && self.trust[p] > COOPERATION_TRUST
            {
                self.verdicts[p] = Verdict::Honest;
                self.judged.push((p, Verdict::Honest));
            }
        }
        // Only the sensed and the first-hand peers' entries are written.
        for &j in &self.evidence_sensed {
            self.evidence[j] = PeerEvidence::NONE;
            self.uncooperative[j] = false;
            self.sensed_velocity[j] = None;
        }
        for &p in self.firsthand.items() {
            self.evidence[p] = PeerEvidence::NONE;
        }
        for &(j, d) in &self.sensed {
            let at = self.own_view_of(d);
            let e = &mut self.evidence[j];
            e.observed = true;
            let offset = [at[0] - own_at[0], at[1] - own_at[1]];
            let track = evidence::Track::follow(self.tracks[j], tick, at, self.config.dt);
            self.tracks[j] = Some(track);
            // Its claimed motion when its claim came this tick, else its
            // motion as the board follows it: an estimate carried on from an
            // older claim is the field's guess, which a robot that ignores
            // the field does not follow.
            let peer_velocity = match self.last_claim[j] {
                Some((t, claimed)) if t == tick => Some(velocity(&claimed)),
                _ => track.velocity(),
            };
            self.sensed_velocity[j] = peer_velocity;
            if let Some(peer_velocity) = peer_velocity {
                self.uncooperative[j] =
                    evidence::endangers(offset, peer_velocity, own_velocity, &barrier, 0.0);
                e.endangering = evidence::endangers(
                    offset,
                    peer_velocity,
                    own_velocity,
                    &barrier,
                    cfg.danger_margin,
                );
                // Judged on a claim of the last second, by a peer driving
                // steadily, and on the board's track too when there is one:
                // a claim carries the peer's estimation error (a leader
                // claimed 0.21 m/s at 0.15), the track lags a robot that
                // turns. The allowance covers noise and, as a robot keeps
                // its barrier for the point ahead of its axle, the l·|ω|
                // its centre may come on faster while it turns.
                let claim = self.last_claim[j]
                    .filter(|(t, s)| {
                        tick - t <= COOPERATION_TICKS && s.omega.abs() <= CHASE_STEADY_TURN
                    })
                    .map(|(_, s)| s);
                // A peer this robot has not sent its state to lately does
                // not count on it and may take the whole barrier: come on
                // at up to twice its half while this robot stands.
                let counts_on_me = self.last_sent[j].is_some_and(|t| tick - t <= COOPERATION_TICKS);
                let share = if counts_on_me { 1.0 } else { 2.0 };
                let chasing = self.escaping_from[j]
                    && claim.is_some_and(|claimed| {
                        let allowance = CHASE_ALLOWANCE + safety.lookahead * claimed.omega.abs();
                        [Some(claimed.ground_velocity()), track.velocity()]
                            .into_iter()
                            .flatten()
                            .all(|m| evidence::chases(offset, m, &barrier, share, allowance))
                    });
                self.chase_ticks[j] = if chasing {
                    self.chase_ticks[j].saturating_add(1)
                } else {
                    0
                };
                e.chasing = self.chase_ticks[j] >= CHASE_TICKS;
            } else {
                self.chase_ticks[j] = 0;
            }
        }
        // A chase counts only while sensed: every count was set at a tick
        // the peer was sensed, so those sensed last time are all to look at.
        for &j in &self.evidence_sensed {
            if !self.evidence[j].observed {
                self.chase_ticks[j] = 0;
            }
        }
        self.evidence_sensed.clear();
        self.evidence_sensed
            .extend(self.sensed.iter().map(|&(j, _)| j));
        // A robot fleeing one that is not to be counted on may have to break
        // the barrier with a third: not its fault (`evidence::flees`).
        // Only sensed peers endanger, and what chases one within
        // FLEEING_RANGE·D_s is within the radio's reach.
        let motion = |q: usize| {
            known_motion(&self.sensed_velocity, &self.last_claim, q, tick)
                .unwrap_or_else(|| velocity(&self.estimates[q]))
        };
        self.fleeing_excused.clear();
        for k in 0..self.sensed.len() {
            let (j, detection) = self.sensed[k];
            // A near miss is charged for a second after a danger, but not
            // while the peer flees one not counted on (a robot escaping the
            // forced one backed onto a third robot that had not met the
            // forced one yet, and was distrusted by it).
            let near_after_danger = self.near_after_danger(j, detection.range, near_miss, tick);
            if !(self.evidence[j].endangering || self.evidence[j].chasing || near_after_danger) {
                continue;
            }
            let at = self.view_of(j);
            // Breaking the barrier is excused only for fleeing one not
            // counted on here, or one pressing it from within the safe
            // distance (where a robot keeping its barrier never goes of
            // itself: j is pushed on, and the pusher need be neither sensed
            // coming here nor doubted); coming on at a robot that escapes
            // it, for fleeing one that drives it (not counted on, or coming
            // on faster than its half), and for 5 ticks for fleeing any
            // other robot that comes at it (j escapes as this robot does,
            // from what it senses coming, which need not be sensed here:
            // honest robots fleeing the forced one were blamed).
            let endangering = self.evidence[j].endangering;
            // Whether j flees q, and whether q drives it: q is not counted on
            // here, or comes at j faster than its half of the barrier allows.
            let flight = |q: usize, view: [f64; 2]| {
                // q as seen from j.
                let offset = [view[0] - at[0], view[1] - at[1]];
                let d = offset[0].hypot(offset[1]);
                let pressing =
                    || evidence::approach_speed(offset, motion(q)) > barrier.half_speed(d).max(0.0);
                // Or j itself said lately that it does not count on q, and q
                // comes at it faster than its half: j takes the whole
                // barrier with q and escapes it before this robot may have
                // met q. Not a suspect's word, nor a row found forged; and
                // the pressing is this robot's own evidence, so a forger
                // whose rows distrust everyone is not excused for fleeing
                // robots that keep their half.
                let doubted_by_runner = || {
                    !self.suspect[j]
                        && self.agreement[j] >= AGREEMENT_FLOOR
                        && self.last_heard[j].is_some_and(|t| tick - t <= COOPERATION_TICKS)
                        && self
                            .reported_trust
                            .distrusting_row(j)
                            .is_some_and(|row| row.get(q).is_some_and(|&t| t < COOPERATION_TRUST))
                        && pressing()
                };
                let doubted = self.suspect[q]
                    || self.uncooperative[q]
                    || self.trust[q] < COOPERATION_TRUST
                    || doubted_by_runner();
                let flees = q != j
                    && q != me
                    && evidence::flees(
                        at,
                        motion(j),
                        view,
                        motion(q),
                        FLEEING_RANGE * safety.safe_distance,
                    )
                    && (doubted || !endangering || (d < safety.safe_distance && pressing()));
                (flees, flees && (doubted || pressing()), flees && doubted)
            };
            let (mut driven, mut from_counted_on, mut fleeing_doubted) = (false, false, false);
            let mut note = |(flees, drives, from_doubted): (bool, bool, bool)| {
                driven |= drives;
                from_counted_on |= flees && !drives;
                fleeing_doubted |= from_doubted;
            };
            if self.reach_bounded {
                self.near
                    .iter()
                    .for_each(|&(q, view)| note(flight(q, view)));
            } else {
                (0..self.evidence.len()).for_each(|q| note(flight(q, self.view_of(q))));
            }
            if driven || from_counted_on {
                self.evidence[j].endangering = false;
            }
            if fleeing_doubted {
                // Not charged, but not counted on either: it cannot keep its
                // half while it flees.
                self.fleeing_excused.push(j);
                self.uncooperative[j] = true;
            }
            // Fleeing one that does not drive it excuses a short chase only:
            // followers queueing behind the forced robot on its way to the
            // goal seemed to drive it while it came at a robot escaping it
            // for seconds.
            if driven {
                self.evidence[j].chasing = false;
            } else if from_counted_on {
                self.evidence[j].chasing &= self.chase_ticks[j] > CHASE_EXCUSED_TICKS;
            }
        }
        for &(j, d) in &self.sensed {
            if self.evidence[j].endangering || self.evidence[j].chasing {
                self.last_danger[j] = Some(tick);
                self.firsthand.insert(j);
            }
            self.evidence[j].near_miss = self.near_after_danger(j, d.range, near_miss, tick)
                && !self.fleeing_excused.contains(&j);
        }
        for &p in heard {
            // Its check and agreement are set below.
            self.firsthand.insert(p);
            let sensed = self
                .sensed
                .iter()
                .find(|(j, _)| *j == p)
                .map(|&(_, d)| self.own_view_of(d));
            let check = evidence::check_claim(
                self.positions[p],
                own_at,
                sensed,
                horizon,
                cfg.lie_tolerance,
            );
            self.evidence[p].check = check;
            if check != Check::Unchecked {
                self.last_check[p] = Some((tick, check));
            }
            let voter_at = self.view_of(p);
            // Only peers judged first-hand count, so only they are placed.
            let verdicts = &self.verdicts;
            let near_voter = |q: usize| {
                verdicts[q] != Verdict::Unknown && {
                    let at = self.view_of(q);
                    (at[0] - voter_at[0]).hypot(at[1] - voter_at[1]) < near_miss
                }
            };
            if let Some(a) = evidence::vote_agreement(
                self.reported_trust.row(p),
                &self.judged,
                p,
                me,
                near_voter,
            ) {
                self.agreement[p] += AGREEMENT_RATE * (a - self.agreement[p]);
            }
            self.evidence[p].vote_lie = self.agreement[p] < AGREEMENT_FLOOR;
        }
        let lately = |t: u64| tick - t <= COOPERATION_TICKS;
        // Without a check, a danger or an agreement below the floor on
        // record a peer neither stands accused nor is vouched for: its
        // evidence stays as filled.
        for &p in self.firsthand.items() {
            let e = &mut self.evidence[p];
            let lied = self.last_check[p].is_some_and(|(_, c)| c == Check::Lie);
            e.standing = lied || self.agreement[p] < AGREEMENT_FLOOR;
            let held = self.last_check[p].is_some_and(|(t, c)| c == Check::Held && lately(t));
            let danger = self.last_danger[p].is_some_and(lately);
            e.vouched = held && !danger && !e.standing;
        }
    }

    /// Whether peer j, sensed at `range`, is within `near_miss` of this
    /// robot within a second of its last danger to it.
    fn near_after_danger(&self, j: usize, range: f64, near_miss: f64, tick: u64) -> bool {
        range < near_miss && self.last_danger[j].is_some_and(|t| tick - t <= COOPERATION_TICKS)
    }

    /// Where this robot places peer q with sensing: sensed where sensed,
    /// else its estimate.
    fn view_of(&self, q: usize) -> [f64; 2] {
        match self.near.binary_search_by_key(&q, |&(j, _)| j) {
            Ok(slot) => self.near[slot].1,
            Err(_) => self.positions[q],
        }
    }

    /// Where a detection puts the sensed robot in the arena.
    fn own_view_of(&self, d: swarm_common::Detection) -> [f64; 2] {
        let own = self.estimates[self.config.index];
        let (sin, cos) = own.theta.sin_cos();
        let [ax, ay] = d.offset();
        [own.x + cos * ax - sin * ay, own.y + sin * ax + cos * ay]
    }

    /// Peer j's distance (sensed where sensed, else estimated) and closing
    /// speed (from the estimates, this robot moving at `vo`), for the
    /// neighbour link utility.
    fn approach(&self, j: usize, vo: [f64; 2]) -> (f64, f64) {
        let me = self.config.index;
        let (own, peer) = (self.estimates[me], self.estimates[j]);
        let vp = peer.ground_velocity();
        let offset = [peer.x - own.x, peer.y - own.y];
        let closing = links::closing_speed(offset, [vp[0] - vo[0], vp[1] - vo[1]]);
        let distance = self
            .sensed
            .iter()
            .find(|(k, _)| *k == j)
            .map_or(offset[0].hypot(offset[1]), |(_, d)| d.range);
        (distance, closing)
    }

    /// The safety layer on an honest robot's command: barriers over the
    /// sensed neighbours and the walls. A neighbour that is distrusted or not
    /// heard from lately (dead, silent, misbehaving, or simply not asked)
    /// is not counted on to take its half of the pair's barrier.
    fn keep_safe(&mut self, nominal: Command) -> Command {
        if !self.safety_params.enabled {
            return nominal;
        }
        let me = self.config.index;
        let tick = self.last_tick.unwrap_or(0);
        let own = self.estimates[me];
        let (sin, cos) = own.theta.sin_cos();
        self.neighbours.clear();
        for &(j, d) in &self.sensed {
            let peer = self.estimates[j];
            // Its velocity over the ground, in this robot's axes. (The
            // board's track in its place, for robots not heard this tick,
            // let the forced robot touch one on the default scenario, seed 15.)
            let rotate = |[wx, wy]: [f64; 2]| [cos * wx + sin * wy, -sin * wx + cos * wy];
            let finite = |v: [f64; 2]| v.iter().all(|c| c.is_finite());
            let velocity = Some(rotate(peer.ground_velocity()))
                .filter(|&v| finite(v))
                .unwrap_or([0.0; 2]);
            let recent = self.last_heard[j].is_some_and(|t| tick - t <= COOPERATION_TICKS);
            // Robust trust: one caught, or not keeping its half of the
            // barrier right now, is not counted on, whatever its trust.
            let doubted = self.config.robust_trust() && (self.suspect[j] || self.uncooperative[j]);
            let motion = known_motion(&self.sensed_velocity, &self.last_claim, j, tick)
                .map(rotate)
                .filter(|&m| finite(m))
                .unwrap_or([0.0; 2]);
            self.neighbours.push(Neighbour {
                offset: d.offset(),
                velocity,
                motion,
                cooperative: recent && self.trust[j] > COOPERATION_TRUST && !doubted,
                trusted: self.trust[j] > COOPERATION_TRUST && !doubted,
            });
        }
        let r = self.config.params.r_robot;
        let [w, h] = self.config.arena;
        let out = self.safety.filter(
            &self.safety_params,
            &SafetyInput {
                nominal,
                previous: self.previous_command,
                pose: [own.x, own.y, own.theta],
                neighbours: &self.neighbours,
                walls: Some(Bounds {
                    x_min: r,
                    x_max: w - r,
                    y_min: r,
                    y_max: h - r,
                }),
                dt: self.config.dt,
            },
        );
        if out.intervened {
            self.stats.safety_interventions += 1;
        }
        for (&(j, _), &escaped) in self.sensed.iter().zip(self.safety.escaped()) {
            self.escaping_from[j] = escaped;
        }
        out.command
    }

    /// This tick's messages into `out`: the state to every node answered,
    /// a request to every node asked. The trust rows of the messages `out`
    /// held are reused (`spare_rows` keeps those it no longer needs).
    #[allow(clippy::too_many_arguments)] // the tick's choices and the buffers
    fn messages(
        &mut self,
        tick: u64,
        mode: Option<MisbehaviourMode>,
        ask: &[usize],
        answer: &[usize],
        in_degree: u32,
        command: Command,
        spare_rows: &mut Vec<Vec<f64>>,
        out: &mut AgentOutput,
    ) {
        let me = self.config.index;
        let lie_offset = self
            .config
            .misbehaviour
            .as_ref()
            .map_or([0.0; 2], |m| m.lie_offset);
        let state = behaviour::reported_state(mode, self.estimates[me], lie_offset);
        let forged;
        let trust_row: &[f64] = if mode == Some(MisbehaviourMode::TrustAttack) {
            forged = behaviour::forged_trust_row(self.trust.len(), me);
            &forged
        } else {
            &self.trust
        };
        let ids = &self.config.agent_ids;
        out.command = command;
        while out.states.len() > answer.len() {
            if let Some(old) = out.states.pop() {
                spare_rows.push(old.trust);
            }
        }
        for (k, &j) in answer.iter().enumerate() {
            self.last_sent[j] = Some(tick);
            let row = match out.states.get_mut(k) {
                Some(old) => std::mem::take(&mut old.trust),
                None => spare_rows.pop().unwrap_or_default(),
            };
            let mut row = row;
            row.clear();
            row.extend_from_slice(trust_row);
            let message = PeerState {
                from: self.config.id,
                to: ids[j],
                tick,
                state,
                trust: row,
                hops: self.hops[me],
                in_degree,
            };
            match out.states.get_mut(k) {
                Some(slot) => *slot = message,
                None => out.states.push(message),
            }
        }
        out.requests.clear();
        out.requests.extend(ask.iter().map(|&j| Request {
            from: self.config.id,
            to: ids[j],
            tick,
            in_degree,
        }));
        self.stats.states_sent += answer.len() as u64;
        self.stats.requests_sent += ask.len() as u64;
    }
}

/// Index by id for ids up to four times the swarm's size (a grid's 1..=N,
/// a scenario's few ids); empty (search instead) for sparser ids.
fn dense_index(ids: &[AgentId]) -> Vec<u32> {
    let largest = ids.iter().copied().max().unwrap_or(0) as usize;
    if largest >= 4 * ids.len().max(16) {
        return Vec::new();
    }
    let mut table = vec![u32::MAX; largest + 1];
    for (i, &id) in ids.iter().enumerate() {
        table[id as usize] = i as u32;
    }
    table
}

/// A coasting peer's speed (m/s) below which it is taken to be at rest.
const STOPPED: f64 = 1e-6;

/// How a peer beyond the field prediction's reach is propagated: it coasts
/// to a stop along its heading, its speed falling with the peer model's
/// lag τ and its yaw rate dropped, as if commanded to stop. It matters to
/// no control of this robot's until it comes near, and its next state
/// replaces the guess; a guess that stops stays near where the peer was
/// last known, so the map the hop bound searches does not fly apart. The
/// heading's sine and cosine are kept while the heading holds.
#[derive(Clone, Copy, Debug)]
struct Cruise {
    theta: f64,
    cos: f64,
    sin: f64,
}

impl Default for Cruise {
    fn default() -> Self {
        Self {
            theta: 0.0,
            cos: 1.0,
            sin: 0.0,
        }
    }
}

impl Cruise {
    /// The speed's decay over `dt`, e^(−dt/τ) (the same for every peer).
    fn decay(dt: f64, tau: f64) -> f64 {
        (-dt / tau).exp()
    }

    /// The peer's state `dt` on, `decay` = [`Self::decay`]`(dt, tau)`.
    fn advance(&mut self, peer: &RobotState, decay: f64, tau: f64) -> RobotState {
        // Bit patterns: a NaN heading is recomputed (and stays NaN).
        if self.theta.to_bits() != peer.theta.to_bits() {
            (self.sin, self.cos) = peer.theta.sin_cos();
            self.theta = peer.theta;
        }
        // v(t) = v·e^(−t/τ): over dt it covers v·τ·(1 − e^(−dt/τ)).
        let covered = peer.v * tau * (1.0 - decay);
        let v = peer.v * decay;
        RobotState {
            x: peer.x + covered * self.cos,
            y: peer.y + covered * self.sin,
            // Below this it would cover less than 0.1 µm more: at rest, so
            // that it costs nothing from then on.
            v: if v.abs() < STOPPED { 0.0 } else { v },
            omega: 0.0,
            ..*peer
        }
    }
}

/// A set of indices below N, in the order first inserted: O(1) to insert,
/// visited without a pass over all N.
#[derive(Clone, Debug, Default)]
struct FlaggedList {
    flags: Vec<bool>,
    items: Vec<usize>,
}

impl FlaggedList {
    fn new(n: usize) -> Self {
        Self {
            flags: vec![false; n],
            items: Vec::with_capacity(n),
        }
    }

    /// Every index below `n`.
    fn full(n: usize) -> Self {
        Self {
            flags: vec![true; n],
            items: (0..n).collect(),
        }
    }

    /// Keeps the indices `keep` holds to, in their order.
    fn retain(&mut self, mut keep: impl FnMut(usize) -> bool) {
        let flags = &mut self.flags;
        self.items.retain(|&i| {
            let kept = keep(i);
            flags[i] = kept;
            kept
        });
    }

    fn insert(&mut self, i: usize) {
        if !std::mem::replace(&mut self.flags[i], true) {
            self.items.push(i);
        }
    }

    fn items(&self) -> &[usize] {
        &self.items
    }
}

/// Whether a message carrying `sent` may be read at `tick`: it must be
/// from before `tick` (what is sent at k is read at k + 1; a later tick
/// is refused) and no older than `fresh_from`, the tick the estimates
/// already describe (older news is stale).
/// Whether a message sent at `sent` may be read now; an untimely one is
/// counted (stale or refused) in `stats`.
fn timely(stats: &mut AgentStats, sent: u64, tick: u64, fresh_from: u64) -> bool {
    match judge_tick(sent, tick, fresh_from) {
        Ok(()) => true,
        Err(Untimely::Stale) => {
            stats.dropped_stale += 1;
            false
        }
        Err(Untimely::Future) => {
            stats.rejected_invalid += 1;
            false
        }
    }
}

fn judge_tick(sent: u64, tick: u64, fresh_from: u64) -> Result<(), Untimely> {
    if sent >= tick {
        Err(Untimely::Future)
    } else if sent < fresh_from {
        Err(Untimely::Stale)
    } else {
        Ok(())
    }
}

/// A peer's motion over the ground as a robot knows it: as its board
/// follows it (or its claim of this tick), else its last claim of the last
/// second. `None` rather than the estimate's field-predicted guess, which a
/// robot driven past the field does not follow.
fn known_motion(
    sensed: &[Option<[f64; 2]>],
    claims: &[Option<(u64, RobotState)>],
    q: usize,
    tick: u64,
) -> Option<[f64; 2]> {
    sensed[q].or_else(|| {
        claims[q]
            .filter(|(t, _)| tick - t <= COOPERATION_TICKS)
            .map(|(_, s)| s.ground_velocity())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::scenario::Misbehaviour;

    /// The thesis's agent: these tests hand it packets without the world's
    /// proximity and radio-reach slots (the additions have tests of their own).
    fn thesis_config(scenario: &Scenario, id: AgentId) -> AgentConfig {
        AgentConfig {
            scaling: Scaling::thesis_only(),
            trust: TrustConfig::thesis(),
            ..AgentConfig::from_scenario(scenario, id).unwrap()
        }
    }

    fn agent(scenario: &Scenario, id: AgentId) -> Agent {
        Agent::new(thesis_config(scenario, id))
    }

    fn state_from(scenario: &Scenario, from: AgentId, to: AgentId, tick: u64) -> PeerState {
        let start = scenario.robots[scenario.index_of(from).unwrap()].start;
        PeerState {
            from,
            to,
            tick,
            state: RobotState::at_rest(start[0], start[1], start[2]),
            trust: vec![1.0; scenario.robots.len()],
            hops: 1,
            in_degree: 1,
        }
    }

    fn step(a: &mut Agent, tick: u64, states: &[PeerState], requests: &[Request]) -> AgentOutput {
        let sensors = SensorPacket {
            tick,
            robot: a.id(),
            ..Default::default()
        };
        a.step(&AgentInput {
            tick,
            sensors,
            fix: None,
            states,
            requests,
        })
    }

    #[test]
    fn state_is_accepted_only_from_a_node_asked_two_ticks_before() {
        let s = Scenario::grid(5, 1).unwrap();
        let mut a = agent(&s, 1);
        let out = step(&mut a, 0, &[], &[]);
        let asked: Vec<AgentId> = out.requests.iter().map(|r| r.to).collect();
        assert!(!asked.is_empty(), "robot 1 asks its visible peers");
        let other = s
            .agent_ids()
            .into_iter()
            .find(|id| *id != 1 && !asked.contains(id));
        assert!(other.is_some(), "d_max_in leaves someone unasked");
        step(&mut a, 1, &[], &[]);
        // Tick 2: answers to the tick-0 requests are solicited, the other's is not.
        let mut inbox: Vec<PeerState> = asked.iter().map(|&p| state_from(&s, p, 1, 1)).collect();
        inbox.extend(other.map(|o| state_from(&s, o, 1, 1)));
        inbox.sort_by_key(|m| m.from);
        step(&mut a, 2, &inbox, &[]);
        assert_eq!(a.stats().states_received, asked.len() as u64);
        assert_eq!(a.stats().dropped_unsolicited, 1);
    }

    #[test]
    fn a_live_mode_switch_takes_effect_at_its_tick_and_honest_undoes_it() {
        let s = Scenario::grid(6, 1).unwrap();
        let mut a = agent(&s, 2);
        assert_eq!(a.mode_at(0), None);
        a.set_mode(Some(MisbehaviourMode::Silent), 5);
        assert_eq!(a.mode_at(4), None);
        assert_eq!(a.mode_at(5), Some(MisbehaviourMode::Silent));
        assert_eq!(a.snapshot(5).mode.as_deref(), Some("silent"));
        let out = step(&mut a, 5, &[], &[]);
        assert!(
            out.states.is_empty() && out.requests.is_empty(),
            "silent sends nothing"
        );
        a.set_mode(Some(MisbehaviourMode::ForcedPath), 6);
        assert!(a.follower.is_some(), "a forced path gets a path to follow");
        a.set_mode(None, 7);
        assert_eq!(a.mode_at(7), None);
        assert!(a.follower.is_none());
        let out = step(&mut a, 7, &[], &[]);
        assert!(!out.requests.is_empty(), "honest again: it asks its peers");
    }

    #[test]
    fn an_invalid_message_is_counted_and_not_trusted() {
        let s = Scenario::grid(3, 1).unwrap();
        let mut a = agent(&s, 1);
        step(&mut a, 0, &[], &[]);
        step(&mut a, 1, &[], &[]);
        let mut forged = state_from(&s, 2, 1, 1);
        forged.trust[2] = 7.0;
        step(&mut a, 2, &[forged], &[]);
        assert_eq!(a.stats().rejected_invalid, 1);
        assert_eq!(a.stats().states_received, 0);
    }

    #[test]
    fn skipped_ticks_are_covered_by_the_filter_prediction() {
        // Regression: a realtime agent that missed ticks predicted one dt only.
        let s = Scenario::grid(1, 1).unwrap();
        let wheel = 0.1 / s.robots[0].kind.params().wheel_radius;
        let moving = |tick| SensorPacket {
            tick,
            robot: 1,
            wheel_left: wheel,
            wheel_right: wheel,
            ..Default::default()
        };
        let (mut every, mut skipping) = (agent(&s, 1), agent(&s, 1));
        let run = |a: &mut Agent, ticks: &[u64]| {
            for &tick in ticks {
                a.step(&AgentInput {
                    tick,
                    sensors: moving(tick),
                    fix: None,
                    states: &[],
                    requests: &[],
                });
            }
        };
        let warm_up: Vec<u64> = (0..40).collect();
        run(&mut every, &warm_up);
        run(&mut skipping, &warm_up);
        run(&mut every, &[40, 41, 42, 43]);
        run(&mut skipping, &[43]);
        // Both have moved for 43 ticks at about 0.1 m/s; skipped ticks left
        // unaccounted for would leave one about 1 cm behind.
        let gap = (every.estimate().x - skipping.estimate().x).abs();
        assert!(gap < 1e-3, "estimates {gap} m apart");
    }

    #[test]
    fn states_are_judged_by_their_tick_stale_dropped_future_refused() {
        let s = Scenario::grid(5, 1).unwrap();
        let mut a = agent(&s, 1);
        let out = step(&mut a, 0, &[], &[]);
        let asked: Vec<AgentId> = out.requests.iter().map(|r| r.to).collect();
        assert!(asked.len() >= 2, "robot 1 asks at least two peers");
        step(&mut a, 1, &[], &[]);
        // At tick 2 the estimates describe tick 1: a state from 0 is old
        // news, one from 2 cannot have been sent yet, one from 1 is on time.
        let inbox = [
            state_from(&s, asked[0], 1, 0),
            state_from(&s, asked[1], 1, 2),
        ];
        step(&mut a, 2, &inbox, &[]);
        assert_eq!(a.stats().dropped_stale, 1);
        assert_eq!(a.stats().rejected_invalid, 1);
        assert_eq!(a.stats().states_received, 0);
        let request = |tick| Request {
            from: asked[0],
            to: 1,
            tick,
            in_degree: 1,
        };
        step(&mut a, 3, &[], &[request(1), request(3), request(2)]);
        assert_eq!(a.stats().dropped_stale, 2);
        assert_eq!(a.stats().rejected_invalid, 2);
        assert_eq!(a.stats().requests_received, 1);
    }

    #[test]
    fn peers_trust_and_predictability_cover_skipped_ticks() {
        // Regression: peers moved one dt per step and λ1/λ3 applied once per
        // step, however many ticks the step covered.
        let s = Scenario::grid(4, 1).unwrap();
        let (mut every, mut skipping) = (agent(&s, 2), agent(&s, 2));
        for tick in 0..=12 {
            step(&mut every, tick, &[], &[]);
            if tick <= 4 || tick == 12 {
                step(&mut skipping, tick, &[], &[]);
            }
        }
        let leader = s.index_of(1).unwrap();
        let moved = {
            let (a, b) = (every.peer_estimates()[leader], s.robots[leader].start);
            (a.x - b[0]).hypot(a.y - b[1])
        };
        assert!(moved > 1e-3, "the leader heads for its goal: {moved} m");
        for (e, k) in every.peer_estimates().iter().zip(skipping.peer_estimates()) {
            let gap = (e.x - k.x).hypot(e.y - k.y);
            assert!(gap < 1e-9, "peer estimates {gap} m apart");
        }
        for (e, k) in every.predictability().iter().zip(skipping.predictability()) {
            assert!((e - k).abs() < 1e-12, "predictability {e} vs {k}");
        }
        assert!(
            every.predictability()[leader] < -0.05,
            "unheard peers decay"
        );
        for (e, k) in every.trust().iter().zip(skipping.trust()) {
            assert!((e - k).abs() < 1e-12, "trust {e} vs {k}");
        }
    }

    #[test]
    fn a_restarted_agent_holds_still_until_a_fix_then_takes_it() {
        let s = Scenario::grid(3, 1).unwrap();
        let config = thesis_config(&s, 1);
        let mut before = Agent::new(config.clone());
        for tick in 0..21 {
            step(&mut before, tick, &[], &[]);
        }
        let cp = before.checkpoint("r", 20);
        let mut a = Agent::restarted(config, Some(&cp), 30);
        assert_eq!(
            a.trust(),
            before.trust(),
            "tables come back from the checkpoint"
        );
        let out = step(&mut a, 30, &[], &[]);
        assert_eq!(out.command, Command::STOP, "no fix yet: it does not move");
        assert!(a.waiting_for_fix());
        let fix = Fix::single(30, 1, 1.0, 1.5, 200.0);
        let sensors = SensorPacket {
            tick: 31,
            robot: 1,
            ..Default::default()
        };
        a.step(&AgentInput {
            tick: 31,
            sensors,
            fix: Some(fix),
            states: &[],
            requests: &[],
        });
        assert!(!a.waiting_for_fix());
        let e = a.estimate();
        assert!(
            (e.x - 1.0).abs() < 1e-9 && (e.y - 1.5).abs() < 1e-9,
            "re-anchored on the fix: {e:?}"
        );
    }

    /// Steps a lone robot `a` at `tick` with wheel speeds for `speed` m/s
    /// straight ahead and the fix `candidates` of frame `tick − 1`.
    fn step_with_fix(a: &mut Agent, tick: u64, speed: f64, candidates: &[FixCandidate]) {
        let wheel = speed / a.config.robot.wheel_radius;
        let sensors = SensorPacket {
            tick,
            robot: a.id(),
            wheel_left: wheel,
            wheel_right: wheel,
            ..Default::default()
        };
        a.step(&AgentInput {
            tick,
            sensors,
            fix: Fix::new(tick - 1, a.id(), candidates),
            states: &[],
            requests: &[],
        });
    }

    fn at(x: f64, y: f64) -> FixCandidate {
        FixCandidate {
            x,
            y,
            quality: 150.0,
        }
    }

    fn lone_robot() -> (Agent, [f64; 2]) {
        let s = Scenario::grid(1, 1).unwrap();
        let start = s.robots[0].start;
        (agent(&s, 1), [start[0], start[1]])
    }

    #[test]
    fn the_candidate_the_filter_predicts_is_fused_not_the_brighter_reflection() {
        let (mut a, [x, y]) = lone_robot();
        for tick in 1..40 {
            // Brightest first: a reflection somewhere else, then the LED.
            let reflection = at(2.0 - 0.01 * tick as f64, 1.5);
            step_with_fix(&mut a, tick, 0.0, &[reflection, at(x + 0.001, y)]);
        }
        let e = a.estimate();
        assert_eq!(a.stats().fixes_fused, 39);
        assert_eq!(a.stats().fixes_rejected, 0);
        assert_eq!(a.stats().relocalizations, 0);
        assert!(
            (e.x - x - 0.001).abs() < 5e-4 && (e.y - y).abs() < 5e-4,
            "{e:?}"
        );
    }

    #[test]
    fn reflections_alone_never_re_anchor_the_filter() {
        let (mut a, [x, y]) = lone_robot();
        // The LED hidden: only reflections, scattered as the renderer's are.
        for tick in 1..60u64 {
            let r = (tick * 7919 % 101) as f64 / 101.0;
            let q = (tick * 104_729 % 97) as f64 / 97.0;
            step_with_fix(&mut a, tick, 0.0, &[at(3.0 * r, 2.2 * q)]);
        }
        // A fixed reflection while the robot drives: its offset from the
        // prediction changes with the odometry. One frame every 5 ticks, as
        // for each of 5 robots sharing the camera. (Not for ever: without a
        // fix the filter's uncertainty grows until its gate takes the
        // reflection as the robot, as any filter's would.)
        for tick in (60..150u64).step_by(5) {
            step_with_fix(&mut a, tick, 0.2, &[at(1.6, 1.2)]);
        }
        assert_eq!(a.stats().relocalizations, 0);
        assert_eq!(a.stats().fixes_fused, 0);
        let e = a.estimate();
        assert!((e.x - x).hypot(e.y - y) > 0.4, "it drove on: {e:?}");
    }

    #[test]
    fn fixes_that_agree_with_each_other_and_the_odometry_re_anchor_it() {
        let (mut a, [x, y]) = lone_robot();
        // The robot really is 0.3 m from where the filter starts (e.g. it
        // slid), and the camera keeps saying so, next to a reflection.
        let truth = [x + 0.3, y];
        for (i, tick) in (5..=15u64).step_by(5).enumerate() {
            let reflection = at(2.5 - 0.2 * i as f64, 0.3);
            step_with_fix(&mut a, tick, 0.0, &[reflection, at(truth[0], truth[1])]);
            let expected = u64::from(i == 2);
            assert_eq!(a.stats().relocalizations, expected, "frame {i}");
        }
        let e = a.estimate();
        assert!((e.x - truth[0]).hypot(e.y - truth[1]) < 1e-6, "{e:?}");
        assert_eq!(a.stats().fixes_rejected, 3);
        // From then on the LED passes the gate.
        step_with_fix(&mut a, 20, 0.0, &[at(truth[0], truth[1])]);
        assert_eq!(a.stats().fixes_fused, 1);
    }

    #[test]
    fn two_sources_that_both_agree_leave_the_filter_alone() {
        let (mut a, [x, y]) = lone_robot();
        // Two fixed lights, both far from the prediction, the robot still:
        // either could be the LED, so neither is taken.
        for tick in (5..=30u64).step_by(5) {
            step_with_fix(&mut a, tick, 0.0, &[at(x + 0.3, y), at(x, y + 0.4)]);
        }
        assert_eq!(a.stats().relocalizations, 0);
        let e = a.estimate();
        assert!((e.x - x).hypot(e.y - y) < 1e-3, "{e:?}");
    }

    #[test]
    fn a_restarted_agent_with_several_candidates_waits_until_one_holds_still() {
        let s = Scenario::grid(1, 1).unwrap();
        let config = thesis_config(&s, 1);
        let mut a = Agent::restarted(config, None, 10);
        let led = at(1.0, 0.9);
        for (i, tick) in (10..13u64).enumerate() {
            let reflection = at(2.5 - 0.3 * i as f64, 1.8);
            step_with_fix(&mut a, tick, 0.0, &[reflection, led]);
            assert_eq!(a.waiting_for_fix(), i < 2, "frame {i}");
        }
        let e = a.estimate();
        assert!((e.x - led.x).hypot(e.y - led.y) < 1e-6, "{e:?}");
        assert_eq!(
            a.stats().fixes_fused,
            1,
            "the re-anchoring counts as its first fix"
        );
    }

    #[test]
    fn silent_sends_nothing_and_flood_sends_to_every_visible_node() {
        let mut s = Scenario::grid(4, 1).unwrap();
        s.misbehaving = vec![Misbehaviour::new(1, MisbehaviourMode::Silent, 0.0)];
        let out = step(&mut agent(&s, 1), 0, &[], &[]);
        assert!(out.states.is_empty() && out.requests.is_empty());
        s.misbehaving = vec![Misbehaviour::new(1, MisbehaviourMode::Flood, 0.0)];
        let out = step(&mut agent(&s, 1), 0, &[], &[]);
        let starts: Vec<[f64; 2]> = s.robots.iter().map(|r| [r.start[0], r.start[1]]).collect();
        let visible = links::visible(&starts, 0, s.params.r_vis);
        assert!(!visible.is_empty());
        assert_eq!(out.states.len(), visible.len());
        assert_eq!(out.requests.len(), visible.len());
    }

    /// A packet whose board sees robot `id` `range` metres dead ahead.
    fn sensing(
        tick: u64,
        robot: AgentId,
        id: AgentId,
        range: f64,
        reach: &[AgentId],
    ) -> SensorPacket {
        SensorPacket {
            tick,
            robot,
            proximity: swarm_common::Proximity::new(&[swarm_common::Detection {
                id,
                range,
                bearing: 0.0,
            }]),
            in_reach: swarm_common::InReach::new(reach.iter().copied()),
            ..Default::default()
        }
    }

    fn step_sensing(a: &mut Agent, sensors: SensorPacket) -> AgentOutput {
        a.step(&AgentInput {
            tick: sensors.tick,
            sensors,
            fix: None,
            states: &[],
            requests: &[],
        })
    }

    #[test]
    fn an_honest_robot_backs_off_a_sensed_neighbour_inside_the_safe_distance() {
        let s = Scenario::thesis_fig56();
        assert!(s.scaling.safety && s.scaling.sensing, "on by default");
        let mut a = Agent::new(AgentConfig::from_scenario(&s, 2).unwrap());
        // The field never drives backwards (eq 189 with V ≥ 0): only the
        // filter can, and must, with robot 3 at 0.17 m < D_s = 0.2 m ahead.
        let out = step_sensing(&mut a, sensing(1, 2, 3, 0.17, &[3]));
        assert!(out.command.v_ref < 0.0, "{:?}", out.command);
        // From rest, at most a_max·dt = 0.1 m/s of change in one tick.
        assert!(out.command.v_ref >= -0.1 - 1e-9, "{:?}", out.command);
        assert_eq!(a.stats().safety_interventions, 1);
        // Far away, the same robot is left alone.
        let mut b = Agent::new(AgentConfig::from_scenario(&s, 2).unwrap());
        let out = step_sensing(&mut b, sensing(1, 2, 3, 0.45, &[3]));
        assert!(out.command.v_ref >= 0.0);
    }

    /// What robot 2 made of robots 3 and 4 in [`pressed_at_robot_2`].
    struct Pressed {
        /// Robot 3 judged endangering robot 2 at some tick.
        endangered: bool,
        /// The ticks at which a near miss was charged to robot 3.
        near_misses: Vec<u64>,
        /// Robot 2's lowest trust in robot 3 and in robot 4.
        trust_in_pressed: f64,
        trust_in_presser: f64,
    }

    /// Robot 2 of the default scenario, at rest, senses robot 3 coming at
    /// it at 0.12 m/s from 0.3 m while robot 4, starting `behind` robot 3
    /// (world offset), closes on robot 3 at 0.15 m/s, over 14 ticks. Robot
    /// 3 answers robot 2's requests (with its true state) when
    /// `robot_3_trusts_4` gives its trust in robot 4 for the tick it
    /// answers at, and stays silent when it gives `None`.
    fn pressed_at_robot_2(
        behind: [f64; 2],
        robot_3_trusts_4: impl Fn(u64) -> Option<f64>,
    ) -> Pressed {
        let s = Scenario::thesis_fig56();
        let mut a = Agent::new(AgentConfig::from_scenario(&s, 2).unwrap());
        let [x0, y0, theta] = s.robots[a.config.index].start;
        let (sin, cos) = theta.sin_cos();
        // A world offset from robot 2, seen in its own frame.
        let detection = |id: AgentId, [dx, dy]: [f64; 2]| {
            let (x, y) = (cos * dx + sin * dy, -sin * dx + cos * dy);
            swarm_common::Detection {
                id,
                range: x.hypot(y),
                bearing: y.atan2(x),
            }
        };
        let index = |id: AgentId| a.config.agent_ids.iter().position(|&i| i == id).unwrap();
        let (pressed, presser) = (index(3), index(4));
        let mut seen = Pressed {
            endangered: false,
            near_misses: Vec::new(),
            trust_in_pressed: f64::INFINITY,
            trust_in_presser: f64::INFINITY,
        };
        let mut asked_3_at = Vec::new();
        for tick in 1..=14 {
            let t = 0.05 * tick as f64;
            let mut sensed = [
                detection(3, [0.30 - 0.12 * t, 0.0]),
                detection(4, [0.30 + behind[0] - 0.15 * t, behind[1]]),
            ];
            sensed.sort_by(|a, b| a.range.total_cmp(&b.range));
            // An answer to a request of tick k − 2, sent at k − 1.
            let states: Vec<PeerState> = match robot_3_trusts_4(tick) {
                Some(trust_in_4) if asked_3_at.contains(&tick.saturating_sub(2)) => {
                    let sent = 0.05 * (tick - 1) as f64;
                    let mut state = state_from(&s, 3, 2, tick - 1);
                    state.state = RobotState {
                        v: 0.12,
                        ..RobotState::at_rest(x0 + 0.30 - 0.12 * sent, y0, std::f64::consts::PI)
                    };
                    state.trust[presser] = trust_in_4;
                    vec![state]
                }
                _ => Vec::new(),
            };
            let out = a.step(&AgentInput {
                tick,
                sensors: SensorPacket {
                    tick,
                    robot: 2,
                    proximity: swarm_common::Proximity::new(&sensed),
                    in_reach: swarm_common::InReach::new([3, 4]),
                    ..Default::default()
                },
                fix: None,
                states: &states,
                requests: &[],
            });
            if out.requests.iter().any(|r| r.to == 3) {
                asked_3_at.push(tick);
            }
            assert_eq!(a.estimate().x, x0, "robot 2 stays where it is");
            assert_eq!(a.estimate().y, y0);
            assert_ne!(
                a.evidence()[pressed].check,
                Check::Lie,
                "robot 3 tells the truth"
            );
            seen.endangered |= a.evidence()[pressed].endangering;
            if a.evidence()[pressed].near_miss {
                seen.near_misses.push(tick);
            }
            seen.trust_in_pressed = seen.trust_in_pressed.min(a.trust()[pressed]);
            seen.trust_in_presser = seen.trust_in_presser.min(a.trust()[presser]);
        }
        seen
    }

    #[test]
    fn a_robot_pushed_from_within_the_safe_distance_is_not_blamed_for_coming_on() {
        // Robot 4 is 0.17 m behind robot 3 and closing: inside the safe
        // distance, where a robot keeping its barrier never goes by itself.
        let pushed = pressed_at_robot_2([0.14, -0.10], |_| None);
        assert!(!pushed.endangered, "robot 3 is pushed on, not coming on");
        // Robot 2 still counts on robot 4: the excuse is the push, not doubt
        // of the one pushing.
        assert!(
            pushed.trust_in_presser >= COOPERATION_TRUST,
            "{}",
            pushed.trust_in_presser
        );
        // From 0.22 m, outside the safe distance, robot 4 does not push it:
        // robot 3 came on by itself.
        let followed = pressed_at_robot_2([0.18, -0.12], |_| None);
        assert!(
            followed.endangered,
            "robot 3 comes on faster than its barrier allows"
        );
    }

    #[test]
    fn a_robot_fleeing_one_it_said_it_does_not_count_on_is_not_blamed() {
        // Robot 4 follows robot 3 from 0.22 m as above, and robot 2 counts
        // on robot 4; but robot 3's own messages say it does not count on
        // robot 4 (trust 0.5): robot 3 escapes it, taking the whole of
        // their barrier, before robot 2 has met robot 4 itself.
        let says_so = pressed_at_robot_2([0.18, -0.12], |_| Some(0.5));
        assert!(!says_so.endangered, "robot 3 flees robot 4");
        assert!(
            says_so.near_misses.is_empty(),
            "nor is a near miss charged to it"
        );
        assert!(
            says_so.trust_in_pressed >= COOPERATION_TRUST,
            "{}",
            says_so.trust_in_pressed
        );
        // The same messages trusting robot 4: robot 3 came on by itself.
        let trusting = pressed_at_robot_2([0.18, -0.12], |_| Some(1.0));
        assert!(trusting.endangered);
        assert!(trusting.trust_in_pressed < says_so.trust_in_pressed);
        // Robot 4 0.38-0.40 m behind keeps its half (0.15 m/s, 0.18-0.20
        // allowed): the word alone excuses nothing (a trust attacker's rows
        // distrust everyone).
        let unpressed = pressed_at_robot_2([0.40, 0.0], |_| Some(0.5));
        assert!(unpressed.endangered, "robot 3 came on by itself");
    }

    #[test]
    fn a_near_miss_is_not_charged_once_the_fleeing_robot_says_whom_it_flees() {
        // Robot 3's first messages trust robot 4, so its first dangers are
        // its own; from tick 9 on they say it does not count on robot 4.
        // A near miss is charged for a second after a danger, but not while
        // the robot flees one it does not count on: robot 3 stays trusted
        // more than when its word never comes.
        let word_at_9 = |tick: u64| Some(if tick < 9 { 1.0 } else { 0.5 });
        let late = pressed_at_robot_2([0.18, -0.12], word_at_9);
        let never = pressed_at_robot_2([0.18, -0.12], |_| Some(1.0));
        assert!(
            late.endangered && never.endangered,
            "dangers before the word"
        );
        // Within 0.24 m from tick 11 on, within a second of its dangers.
        assert_eq!(never.near_misses, [11, 12, 13, 14]);
        assert!(late.near_misses.is_empty(), "{:?}", late.near_misses);
        assert!(
            late.trust_in_pressed > never.trust_in_pressed,
            "{} against {}",
            late.trust_in_pressed,
            never.trust_in_pressed
        );
    }

    #[test]
    fn a_misbehaving_robot_is_not_filtered() {
        let s = Scenario::thesis_fig56();
        let mut a = Agent::new(AgentConfig::from_scenario(&s, 2).unwrap());
        a.set_mode(Some(MisbehaviourMode::Liar), 0);
        let out = step_sensing(&mut a, sensing(1, 2, 3, 0.17, &[3]));
        assert!(out.command.v_ref >= 0.0, "{:?}", out.command);
        assert_eq!(a.stats().safety_interventions, 0);
    }

    #[test]
    fn with_sensing_the_game_asks_only_among_the_peers_the_radio_reaches() {
        let s = Scenario::thesis_fig56();
        let mut a = Agent::new(AgentConfig::from_scenario(&s, 2).unwrap());
        // The estimates put every robot within r_vis; the world says only
        // robot 5 is reached.
        let out = step_sensing(&mut a, sensing(1, 2, 5, 0.45, &[5]));
        assert_eq!(
            out.requests.iter().map(|r| r.to).collect::<Vec<_>>(),
            [5],
            "{:?}",
            out.requests
        );
        let mut thesis = agent(&s, 2);
        let out = step_sensing(&mut thesis, sensing(1, 2, 5, 0.45, &[5]));
        assert!(
            out.requests.len() > 1,
            "eq 177 on the estimates: {:?}",
            out.requests
        );
    }

    /// Robot 2 of the default scenario, sensing and reaching only robot 3,
    /// for `ticks` ticks; robot 3 answers the requests `answers` says.
    fn asked_robot_3(ticks: u64, answers: impl Fn(u64) -> bool) -> (Agent, Vec<u64>) {
        asked_robot_3_in(&Scenario::thesis_fig56(), ticks, answers)
    }

    /// [`asked_robot_3`] in scenario `s` (the default one, changed).
    fn asked_robot_3_in(
        s: &Scenario,
        ticks: u64,
        answers: impl Fn(u64) -> bool,
    ) -> (Agent, Vec<u64>) {
        let mut a = Agent::new(AgentConfig::from_scenario(s, 2).unwrap());
        let mut asked_at = Vec::new();
        for tick in 1..=ticks {
            // An answer to a request of tick k − 2, sent at k − 1.
            let states: Vec<PeerState> =
                if asked_at.contains(&(tick.saturating_sub(2))) && answers(tick) {
                    vec![state_from(s, 3, 2, tick - 1)]
                } else {
                    Vec::new()
                };
            let out = a.step(&AgentInput {
                tick,
                sensors: sensing(tick, 2, 3, 0.45, &[3]),
                fix: None,
                states: &states,
                requests: &[],
            });
            if out.requests.iter().any(|r| r.to == 3) {
                asked_at.push(tick);
            }
        }
        (a, asked_at)
    }

    /// The lists an agent keeps to make its passes cost what it heard or
    /// asked are pruned every tick in every mode: a peer answering every
    /// request over a long run leaves them no longer than the swarm.
    #[test]
    fn request_and_heard_lists_stay_bounded_in_every_trust_mode() {
        for mode in [TrustMode::Thesis, TrustMode::Robust] {
            let mut s = Scenario::thesis_fig56();
            s.trust.mode = mode;
            let n = s.agent_ids().len();
            // An answer to each request, but 3 s of silence every 10 s.
            let (a, asked_at) = asked_robot_3_in(&s, 2000, |tick| tick % 200 < 140);
            assert!(
                asked_at.len() > 300,
                "{mode:?}: asked {} times",
                asked_at.len()
            );
            assert!(
                a.open_runs.len() <= n,
                "{mode:?}: {} open runs",
                a.open_runs.len()
            );
            assert!(
                a.heard_lately.len() <= n,
                "{mode:?}: {} heard",
                a.heard_lately.len()
            );
        }
    }

    #[test]
    fn a_silent_peer_is_unresponsive_within_two_seconds() {
        let (a, asked) = asked_robot_3(100, |_| false);
        let three = 2;
        let first = *asked.first().unwrap();
        assert!(a.unresponsive(100)[three]);
        // Noticed 1.5 s (30 ticks) after the first request, not before.
        let (b, _) = asked_robot_3(first + 30, |_| false);
        assert!(b.unresponsive(first + 30)[three]);
        let (c, _) = asked_robot_3(first + 29, |_| false);
        assert!(!c.unresponsive(first + 29)[three]);
        // Held at neutral trust, no longer a source: asked only as a probe,
        // 0.5 s after the request before.
        assert!(a.trust()[three] <= 0.0, "{}", a.trust()[three]);
        assert!(c.trust()[three] > 0.9, "{}", c.trust()[three]);
        let later: Vec<u64> = asked.iter().copied().filter(|&t| t >= first + 30).collect();
        assert!(later.len() >= 3, "{later:?}");
        assert!(
            later.windows(2).all(|w| w[1] - w[0] == 10),
            "{later:?} (first request {first})"
        );
        // The first answer, to a probe, makes it responsive again at once.
        let back = first + 50;
        let (_, asked_d) = asked_robot_3(back + 12, |t| t > back);
        let answered = asked_d.iter().find(|&&t| t + 2 > back).unwrap() + 2;
        let (e, _) = asked_robot_3(answered, |t| t > back);
        assert!(!e.unresponsive(answered)[three], "answered at {answered}");
        let (f, _) = asked_robot_3(answered - 1, |t| t > back);
        assert!(f.unresponsive(answered - 1)[three]);
    }

    /// A busy peer that answers others in turn leaves a short need
    /// unanswered: asked on 12 ticks, then out of reach, it is not called
    /// unresponsive when its first request is 1.5 s old.
    #[test]
    fn a_need_that_lapsed_is_not_silence() {
        let s = Scenario::thesis_fig56();
        let mut a = Agent::new(AgentConfig::from_scenario(&s, 2).unwrap());
        let mut asked_at = Vec::new();
        for tick in 1..=60 {
            let reach: &[AgentId] = if asked_at.len() < 12 { &[3] } else { &[] };
            let out = step_sensing(&mut a, sensing(tick, 2, 3, 0.45, reach));
            if out.requests.iter().any(|r| r.to == 3) {
                asked_at.push(tick);
            }
            // Never, from 1.5 s after the first request to 1 s after the
            // last (where the rule before flagged it).
            let first = asked_at[0];
            if tick >= first + 30 {
                assert!(
                    !a.unresponsive(tick)[2],
                    "tick {tick}, asked at {asked_at:?}"
                );
            }
        }
        assert_eq!(asked_at.len(), 12, "{asked_at:?}");
        assert!(a.trust()[2] > 0.9, "{}", a.trust()[2]);
    }

    #[test]
    fn a_peer_that_loses_half_its_answers_is_never_unresponsive() {
        // Every other answer lost, and some runs of three.
        let (a, asked) = asked_robot_3(200, |t| t % 2 == 0 && t % 7 != 0);
        assert!(!a.unresponsive(200)[2]);
        assert!(asked.len() > 150, "asked on most ticks: {}", asked.len());
        let (thesis, _) = {
            let s = Scenario::thesis_fig56();
            let mut a = agent(&s, 2);
            for tick in 1..=100 {
                step(&mut a, tick, &[], &[]);
            }
            (a, ())
        };
        assert!(
            thesis.unresponsive(100).iter().all(|u| !u),
            "thesis trust has no such state"
        );
    }

    /// With sensing, the local field predicts the peers in radio reach and
    /// lets a peer out of reach coast to a stop along its heading (yaw rate
    /// A report written into an old one's room is the report made afresh,
    /// whatever the old one held (another mode, longer tables).
    #[test]
    fn a_report_written_into_a_used_one_is_the_fresh_report() {
        let s = Scenario::grid(12, 1).unwrap();
        let mut a = Agent::new(AgentConfig::from_scenario(&s, 3).unwrap());
        for tick in 1..4 {
            step(&mut a, tick, &[], &[]);
        }
        let mut used = AgentSnapshot {
            mode: Some("liar".to_string()),
            trust: vec![-1.0; 40],
            peer_estimates: vec![RobotState::at_rest(9.0, 9.0, 1.0); 40],
            asked: vec![7; 5],
            ..AgentSnapshot::default()
        };
        a.snapshot_into(3, &mut used);
        assert_eq!(used, a.snapshot(3));
        assert_eq!(used.trust.len(), 12);
    }

    /// dropped), by default; the local field without sensing, or with
    /// `predict_out_of_reach`, predicts both with the field.
    #[test]
    fn peers_out_of_reach_cruise_and_peers_in_reach_are_predicted_with_the_field() {
        let s = Scenario::grid(50, 1).unwrap();
        let (near, far) = (1, 49);
        let moving = |i: usize| {
            let start = s.robots[i].start;
            RobotState {
                v: 0.2,
                omega: 1.0,
                ..RobotState::at_rest(start[0], start[1], 0.3)
            }
        };
        let near_id = s.robots[near].id;
        let mut a = Agent::new(AgentConfig::from_scenario(&s, 1).unwrap());
        assert!(matches!(a.field_variant, FieldVariant::Local(l) if !l.predict_out_of_reach));
        for i in [near, far] {
            a.estimates[i] = moving(i);
        }
        let mut packet = sensing(1, 1, near_id, 0.45, &[near_id]);
        packet.proximity = swarm_common::Proximity::default();
        step_sensing(&mut a, packet);
        let dt = s.dt;
        let cruised = a.estimates[far];
        let start = moving(far);
        let tau = s.params.peer_tau;
        let covered = 0.2 * tau * (1.0 - (-dt / tau).exp());
        assert_eq!(cruised.x, start.x + covered * 0.3f64.cos());
        assert_eq!(cruised.y, start.y + covered * 0.3f64.sin());
        assert_eq!(cruised.theta, 0.3);
        assert_eq!((cruised.v, cruised.omega), (0.2 * (-dt / tau).exp(), 0.0));
        assert!(a.predicted[near] && !a.predicted[far]);
        assert_eq!(a.predicted.iter().filter(|&&p| p).count(), 1);
        assert_ne!(
            a.estimates[near].omega, 0.0,
            "the peer model's lag, not a cruise"
        );

        let unsensing = AgentConfig {
            scaling: Scaling {
                sensing: false,
                ..s.scaling.clone()
            },
            trust: TrustConfig::thesis(),
            ..AgentConfig::from_scenario(&s, 1).unwrap()
        };
        let everyone = AgentConfig {
            scaling: Scaling {
                predict_out_of_reach: true,
                ..s.scaling.clone()
            },
            ..AgentConfig::from_scenario(&s, 1).unwrap()
        };
        for config in [unsensing, everyone] {
            let mut other = Agent::new(config);
            for i in [near, far] {
                other.estimates[i] = moving(i);
            }
            step(&mut other, 1, &[], &[]);
            assert!((0..50).filter(|&q| q != 0).all(|q| other.predicted[q]));
            assert_ne!(other.estimates[far].omega, 0.0);
        }
    }

    /// The leader is predicted wherever it is: every robot makes way out of
    /// its lane, and a coasting leader's lane stops where it was last heard.
    #[test]
    fn the_leader_is_predicted_out_of_reach_too() {
        let s = Scenario::grid(50, 1).unwrap();
        let far = 49;
        let mut a = Agent::new(AgentConfig::from_scenario(&s, s.robots[far].id).unwrap());
        let leader = a.config.leader;
        a.estimates[leader] = RobotState {
            v: 0.2,
            omega: 1.0,
            ..a.estimates[leader]
        };
        let neighbour = s.robots[far - 1].id;
        step_sensing(
            &mut a,
            sensing(1, s.robots[far].id, neighbour, 0.45, &[neighbour]),
        );
        assert!(a.predicted[leader], "the leader, out of reach");
        assert!(a.predicted[far - 1], "the peer in reach");
        assert_eq!(a.predicted.iter().filter(|&&p| p).count(), 2);
        assert_ne!(a.estimates[leader].omega, 0.0, "predicted, not coasting");
    }

    /// Bounded by the reach, the hop bound follows the radio: one more than
    /// the smallest count known in reach, and a peer in reach held as
    /// unknown gets one more than this robot's count.
    #[test]
    fn with_sensing_the_hop_bound_follows_the_radio_reach() {
        let s = Scenario::grid(50, 1).unwrap();
        let mut a = Agent::new(AgentConfig::from_scenario(&s, 10).unwrap());
        assert!(a.reach_bounded, "the default");
        let cap = s.params.hops_cap;
        let me = a.config.index;
        // Counts as if the start graph were unknown but for robot 3 (index 2).
        a.hops.iter_mut().for_each(|h| *h = cap);
        a.hops[2] = 4;
        let reach = [3, 40];
        step_sensing(&mut a, sensing(1, 10, 3, 0.45, &reach));
        assert_eq!(a.hops[me], 5, "1 + robot 3's count");
        assert_eq!(a.hops[39], 6, "unknown in reach: 1 + this robot's");
        assert_eq!(a.hops[20], cap, "out of reach: still unknown");
        // Nobody in reach: eq 182 alone (nobody heard: the count is kept).
        step_sensing(&mut a, sensing(2, 10, 3, 0.45, &[]));
        assert_eq!(a.hops[me], 5);
    }
}
