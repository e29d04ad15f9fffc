//! Scenario files (TOML): robots, leader, misbehaving agents, every thesis
//! parameter, noise, camera, timing and seed.
//!
//! Every table has defaults, so a scenario only says what differs. Unknown
//! keys and out-of-range values are errors naming the file, the line and the
//! key. Parameters are documented field by field below and in
//! `docs/model.md`; the thesis gives no numbers, so the defaults are our
//! tuning for the testbed-sized arena of the built-in scenario.
//!
//! Here the types and their defaults; `builtin` the built-in scenarios,
//! `parse` reading files and the errors, `validate` the range and cross
//! reference checks.

use crate::AgentId;
use crate::camera::CameraConfig;
use crate::linkfault::LinkFaults;
use crate::robot_type::RobotKind;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// The largest swarm a scenario may describe; fixed-size wire types hold
/// one trust value per agent.
pub const MAX_AGENTS: usize = 1024;

/// Longest run accepted, in ticks (a day of simulated time at the thesis's
/// 20 Hz): a run, its recording and its report stay finite.
pub const MAX_TICKS: u64 = 24 * 3600 * 20;

/// Largest scenario file read (real ones are a few kB).
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;

/// Longest scenario name, in characters.
pub const MAX_NAME_CHARS: usize = 128;

/// Most waypoints in a leader's or a forced path.
pub const MAX_PATH_POINTS: usize = 10_000;

/// Largest proximity-board reach (m): a board, not a radio.
pub const MAX_R_SENSE: f64 = 10.0;

/// Longest supervision time (window, hang timeout, back-off), in seconds.
pub const MAX_SUPERVISION_S: f64 = 3600.0;

/// The built-in default scenario: the thesis's Figures 56–59 experiment.
pub const THESIS_FIG56_TOML: &str = include_str!("../../../scenarios/thesis-fig56.toml");
pub const THESIS_FIG56_NAME: &str = "scenarios/thesis-fig56.toml (built in)";

/// A complete, validated scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// A name for summaries and logs.
    pub name: String,
    /// Master seed; every noise stream is derived from it.
    pub seed: u64,
    /// Sample period T (s). The thesis testbed runs at 20 Hz.
    pub dt: f64,
    /// Run length (s).
    pub duration: f64,
    /// Physics sub-steps per tick (the on-board PID loops run at this rate).
    pub substeps: u32,
    pub arena: Arena,
    pub leader: Leader,
    pub robots: Vec<RobotSpec>,
    pub misbehaving: Vec<Misbehaviour>,
    /// Faults injected at scenario times (`swarm run` and `swarm sim` alike).
    pub events: Vec<Event>,
    pub params: Params,
    pub ekf: EkfParams,
    pub noise: Noise,
    pub camera: CameraConfig,
    /// What `swarm run` does when a process fails.
    pub supervision: Supervision,
    /// Faults on the peer links (loss, delay, duplication, partitions).
    pub links: LinkFaults,
    /// The parts beyond the thesis that make a large swarm safe (issue 10).
    pub scaling: Scaling,
    /// Which trust update runs (issue 11): the thesis's eq 179 or the
    /// robust layer over it.
    pub trust: TrustConfig,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            name: "unnamed".into(),
            seed: 1,
            dt: 0.05,
            duration: 30.0,
            substeps: 10,
            arena: Arena::default(),
            leader: Leader::default(),
            robots: Vec::new(),
            misbehaving: Vec::new(),
            events: Vec::new(),
            params: Params::default(),
            ekf: EkfParams::default(),
            noise: Noise::default(),
            camera: CameraConfig::default(),
            supervision: Supervision::default(),
            links: LinkFaults::default(),
            scaling: Scaling::default(),
            trust: TrustConfig::default(),
        }
    }
}

/// The parts beyond the thesis (issue 10; docs/model.md, "Beyond the
/// thesis"), each switched on its own; [`Scaling::thesis_only`] turns them
/// all off and reproduces the thesis's behaviour bit for bit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scaling {
    /// Each robot's proximity board senses the robots within `r_sense`
    /// (range, bearing, id), and the world tells each agent who its radio
    /// reaches (true distance < r_vis): repulsion, the proximity incident of
    /// eq 179 and the safety layer use what is sensed, eq 177 what is reached.
    pub sensing: bool,
    /// The proximity board's reach (m).
    pub r_sense: f64,
    /// Standard deviation of a sensed range (m).
    pub range_sigma: f64,
    /// Standard deviation of a sensed bearing (degrees).
    pub bearing_sigma_deg: f64,
    /// The control-barrier safety filter on honest robots' (V, ω) over the
    /// sensed neighbours and the walls (needs `sensing` for neighbours).
    pub safety: bool,
    /// Centres are kept at least this far apart by the safety filter (m).
    pub safe_distance: f64,
    /// Eq 185 over the neighbourhood: attraction normalised to 4 peers,
    /// repulsion cut off below resolution, and everyone drawn to the
    /// leader's waypoint (migration).
    pub local_field: bool,
    /// Nearer and faster-approaching peers first in eq 193.
    pub neighbour_links: bool,
    /// With `sensing` and `local_field`, whether every peer is predicted
    /// with the field each tick (eq 183), or only those in radio reach or
    /// heard from lately, the others coasting: then a step costs what the
    /// neighbourhood holds, not what the swarm does (docs/model.md).
    pub predict_out_of_reach: bool,
}

impl Default for Scaling {
    /// Every addition on, with the defaults of docs/model.md.
    fn default() -> Self {
        Self {
            sensing: true,
            r_sense: 0.5,
            range_sigma: 0.005,
            bearing_sigma_deg: 1.0,
            safety: true,
            safe_distance: 0.2,
            local_field: true,
            neighbour_links: true,
            predict_out_of_reach: false,
        }
    }
}

impl Scaling {
    /// Every addition off: the thesis's own behaviour.
    pub fn thesis_only() -> Self {
        Self {
            sensing: false,
            safety: false,
            local_field: false,
            neighbour_links: false,
            ..Self::default()
        }
    }

    /// Whether every addition is off.
    pub fn is_thesis_only(&self) -> bool {
        !(self.sensing || self.safety || self.local_field || self.neighbour_links)
    }
}

/// Which trust update an honest agent runs (docs/model.md, "Robust trust").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrustMode {
    /// Eq 179 as printed (with DESIGN.md's λ6 term): the ablation baseline.
    Thesis,
    /// Eq 179 with first-hand evidence from the sensing, a trimmed and
    /// agreement-weighted vote, and stated forgiveness. Needs
    /// `scaling.sensing`; without it the thesis's update runs.
    Robust,
}

/// The robust trust layer's settings (`[trust]`; issue 11). Every penalty is
/// per tick (or per checked claim) in trust units; trust lives in [−1, 1].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrustConfig {
    pub mode: TrustMode,
    /// F of the W-MSR vote: the F highest and F lowest votes beyond the
    /// observer's own value are dropped (resilient to F attackers among
    /// the voters of each observer).
    pub f: usize,
    /// A claimed position farther than this from where the peer is sensed
    /// (or a claim inside the sensing range of a peer not sensed) is a lie (m).
    pub lie_tolerance: f64,
    /// Trust lost per claim found to be a lie.
    pub lie_penalty: f64,
    /// Trust lost per tick in which a sensed peer closes in faster than a
    /// robot keeping its half of the safety barrier can.
    pub danger_penalty: f64,
    /// Allowance over that barrier speed for noise and lag (m/s).
    pub danger_margin: f64,
    /// Trust lost per tick in which a sensed peer this robot is escaping
    /// from keeps coming at it faster than a robot keeping its half of the
    /// barrier may (it chases a robot getting out of its way).
    pub chase_penalty: f64,
    /// Trust lost per tick heard while a voter's trust row disagrees with
    /// what this robot senses for most of the peers both can judge.
    pub vote_penalty: f64,
    /// A peer asked this long (s) without a single answer, by requests that
    /// span half of it at least, is unresponsive.
    pub unresponsive_s: f64,
}

impl Default for TrustConfig {
    fn default() -> Self {
        Self {
            mode: TrustMode::Robust,
            f: 1,
            lie_tolerance: 0.25,
            lie_penalty: 0.5,
            danger_penalty: 0.0,
            danger_margin: 0.05,
            chase_penalty: 0.5,
            vote_penalty: 0.2,
            unresponsive_s: 1.5,
        }
    }
}

impl TrustConfig {
    /// Requests a peer must have left unanswered, besides `unresponsive_s`,
    /// before it counts as unresponsive (and, in `summary.json`, before an
    /// observer counts as needing it): one or two asks prove nothing.
    pub const UNRESPONSIVE_ASKS: u32 = 10;

    /// A request after a longer gap than this (s) without one starts the
    /// count afresh: the need lapsed in between (unresponsive peers are
    /// probed twice as often).
    pub const UNRESPONSIVE_GAP_S: f64 = 1.0;

    /// `unresponsive_s` in ticks of `dt`.
    pub fn unresponsive_ticks(&self, dt: f64) -> u64 {
        (self.unresponsive_s / dt).round() as u64
    }

    /// [`Self::UNRESPONSIVE_GAP_S`] in ticks of `dt`.
    pub fn unresponsive_gap_ticks(dt: f64) -> u64 {
        (Self::UNRESPONSIVE_GAP_S / dt).round() as u64
    }

    /// The thesis's update, the robust settings kept for a switch back.
    pub fn thesis() -> Self {
        Self {
            mode: TrustMode::Thesis,
            ..Self::default()
        }
    }
}

/// When `swarm run` starts a failed process again.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// A failed process stays down.
    Never,
    /// Restart after a crash, a kill from outside or a hang; not after a
    /// clean exit.
    OnFailure,
    /// Restart whenever the process ends before the run does.
    Always,
}

impl RestartPolicy {
    pub fn name(self) -> &'static str {
        match self {
            RestartPolicy::Never => "never",
            RestartPolicy::OnFailure => "on-failure",
            RestartPolicy::Always => "always",
        }
    }
}

/// Supervision of the agents and the camera-localizer, as Erlang/OTP
/// supervisors do it: a restart policy, an intensity limit (at most
/// `max_restarts` restarts in any `window` seconds, past which the process is
/// marked failed and left down), and capped exponential backoff between a
/// failure and its restart. Faults a scenario or `swarm ctl` asks for are
/// not failures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Supervision {
    pub agents: RestartPolicy,
    pub localizer: RestartPolicy,
    pub max_restarts: u32,
    /// Intensity window P (s, wall clock).
    pub window: f64,
    /// Delay before the first restart after a failure (s); doubles with each
    /// further restart inside the window.
    pub backoff: f64,
    /// Cap of the backoff (s).
    pub backoff_max: f64,
    /// An agent whose process is alive but has sent no command for this long
    /// (s, wall clock) is hung: it is killed and counts as failed.
    pub hang_timeout: f64,
}

impl Default for Supervision {
    fn default() -> Self {
        Self {
            agents: RestartPolicy::Never,
            localizer: RestartPolicy::OnFailure,
            max_restarts: 3,
            window: 10.0,
            backoff: 0.1,
            backoff_max: 2.0,
            hang_timeout: 3.0,
        }
    }
}

impl Supervision {
    /// Backoff before restart number `n` (0-based) inside the window.
    pub fn backoff_for(&self, n: u32) -> f64 {
        (self.backoff * 2f64.powi(n.min(30) as i32)).min(self.backoff_max)
    }
}

/// The rectangular arena `[0, width] × [0, height]`, walled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Arena {
    pub width: f64,
    pub height: f64,
}

impl Default for Arena {
    fn default() -> Self {
        Self {
            width: 3.0,
            height: 2.25,
        }
    }
}

impl Arena {
    pub fn center(&self) -> [f64; 2] {
        [self.width / 2.0, self.height / 2.0]
    }
}

/// The formation leader (hops root) and the pilot's low-bandwidth command:
/// waypoints it is attracted to, one after the other.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Leader {
    /// Leader id; defaults to the first robot.
    pub id: Option<AgentId>,
    /// Goal or waypoints `[x, y]` (m); empty means the leader holds formation.
    pub waypoints: Vec<[f64; 2]>,
}

/// One robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    pub id: AgentId,
    #[serde(rename = "type", default = "default_kind")]
    pub kind: RobotKind,
    /// Start pose `[x, y, θ]` (m, m, rad).
    pub start: [f64; 3],
}

fn default_kind() -> RobotKind {
    RobotKind::Small
}

/// What a scheduled event does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// SIGKILL the agent's process (in `sim`: the agent stops stepping).
    Kill,
    /// Start the agent again, from its last checkpoint.
    Restart,
}

impl EventKind {
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Kill => "kill",
            EventKind::Restart => "restart",
        }
    }
}

/// What an event acts on: an agent (by robot id) or the camera-localizer
/// (`id = "localizer"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Target {
    Agent(AgentId),
    Process(ProcessKind),
}

/// Processes of a swarm other than the agents that an event or `swarm ctl`
/// can act on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProcessKind {
    Localizer,
}

impl Target {
    pub fn agent(self) -> Option<AgentId> {
        match self {
            Target::Agent(id) => Some(id),
            Target::Process(_) => None,
        }
    }
}

impl fmt::Display for Target {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Target::Agent(id) => write!(f, "agent {id}"),
            Target::Process(ProcessKind::Localizer) => f.write_str("camera-localizer"),
        }
    }
}

impl std::str::FromStr for Target {
    type Err = String;
    /// A robot id, or `localizer`.
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "localizer" | "camera-localizer" => Ok(Target::Process(ProcessKind::Localizer)),
            id => id
                .parse()
                .map(Target::Agent)
                .map_err(|_| format!("`{id}` is not a robot id or `localizer`")),
        }
    }
}

/// A fault at a scenario time; it happens at the start of tick
/// `round(at / dt)`, exactly, so runs with events stay deterministic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Event {
    pub kind: EventKind,
    pub id: Target,
    /// Scenario time (s).
    pub at: f64,
}

impl Event {
    /// Parses the command line's `ID@SECONDS` (ID a robot id or `localizer`).
    pub fn parse_flag(kind: EventKind, text: &str) -> Result<Self, String> {
        let (id, at) = text
            .split_once('@')
            .ok_or_else(|| format!("`{text}`: expected ID@SECONDS"))?;
        Ok(Self {
            kind,
            id: id.parse().map_err(|e| format!("`{text}`: {e}"))?,
            at: at
                .trim()
                .parse()
                .map_err(|_| format!("`{text}`: `{at}` is not a number of seconds"))?,
        })
    }

    pub fn tick(&self, dt: f64) -> u64 {
        (self.at / dt).round() as u64
    }
}

/// The misbehaviours of DESIGN.md.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MisbehaviourMode {
    /// Drives a fixed path ignoring the field, communicating honestly.
    ForcedPath,
    /// Reports a false position (its true one plus `lie_offset`).
    Liar,
    /// Reports a forged trust row: itself +1, everyone else −1.
    TrustAttack,
    /// Sends to every visible node every tick, ignoring the game.
    Flood,
    /// Keeps driving but sends nothing.
    Silent,
}

impl MisbehaviourMode {
    pub const ALL: [MisbehaviourMode; 5] = [
        MisbehaviourMode::ForcedPath,
        MisbehaviourMode::Liar,
        MisbehaviourMode::TrustAttack,
        MisbehaviourMode::Flood,
        MisbehaviourMode::Silent,
    ];

    pub fn name(self) -> &'static str {
        match self {
            MisbehaviourMode::ForcedPath => "forced-path",
            MisbehaviourMode::Liar => "liar",
            MisbehaviourMode::TrustAttack => "trust-attack",
            MisbehaviourMode::Flood => "flood",
            MisbehaviourMode::Silent => "silent",
        }
    }
}

impl fmt::Display for MisbehaviourMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for MisbehaviourMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        MisbehaviourMode::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            format!("unknown misbehaviour `{s}` (expected forced-path, liar, trust-attack, flood or silent)")
        })
    }
}

/// A misbehaving agent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Misbehaviour {
    pub id: AgentId,
    pub mode: MisbehaviourMode,
    /// Scenario time the misbehaviour starts (s).
    #[serde(default)]
    pub from: f64,
    /// `forced-path`: the polyline to drive; default the arena diagonal from
    /// the lower-left to the upper-right corner.
    #[serde(default)]
    pub path: Vec<[f64; 2]>,
    /// `forced-path`: cruise speed (m/s).
    #[serde(default = "default_forced_speed")]
    pub speed: f64,
    /// `liar`: offset added to the reported position (m).
    #[serde(default = "default_lie_offset")]
    pub lie_offset: [f64; 2],
    /// `forced-path`: whether the forced robot keeps updating (and reporting)
    /// its trust row. Trust is part of the control a forced robot ignores, so
    /// by default it reports the row it had when it was taken over; with
    /// `true` its honest distrust of the robot it nearly hit spreads to the
    /// others through the vote of eq 179 (see docs/model.md).
    #[serde(default)]
    pub updates_trust: bool,
}

impl Misbehaviour {
    /// `mode` from `from` seconds on, every other setting at its default.
    pub fn new(id: AgentId, mode: MisbehaviourMode, from: f64) -> Self {
        Self {
            id,
            mode,
            from,
            path: Vec::new(),
            speed: default_forced_speed(),
            lie_offset: default_lie_offset(),
            updates_trust: false,
        }
    }

    /// Parses the command line's `ID=MODE` or `ID=MODE@SECONDS`.
    pub fn parse_flag(text: &str) -> Result<Self, String> {
        let (id, rest) = text
            .split_once('=')
            .ok_or_else(|| format!("`{text}`: expected ID=MODE or ID=MODE@SECONDS"))?;
        let id: AgentId = id
            .trim()
            .parse()
            .map_err(|_| format!("`{text}`: `{id}` is not a robot id"))?;
        let (mode, from) = match rest.split_once('@') {
            Some((mode, from)) => {
                let from: f64 = from
                    .trim()
                    .parse()
                    .map_err(|_| format!("`{text}`: `{from}` is not a number of seconds"))?;
                (mode, from)
            }
            None => (rest, 0.0),
        };
        Ok(Self::new(id, mode.trim().parse()?, from))
    }
}

fn default_forced_speed() -> f64 {
    0.15
}

fn default_lie_offset() -> [f64; 2] {
    [0.5, -0.5]
}

/// The thesis's parameters (Chapter 6), plus the few a runnable system needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// λ1, eq 179: trust growth per tick without incidents.
    pub lambda1: f64,
    /// λ2, eq 179: trust lost per tick at zero distance (proximity incident).
    pub lambda2: f64,
    /// λ3, eq 180: predictability lost per tick without data.
    pub lambda3: f64,
    /// λ4, eq 181: predictability gained per message.
    pub lambda4: f64,
    /// λ5, eq 181: predictability lost per metre of prediction error.
    pub lambda5: f64,
    /// λ6 (DESIGN.md): trust lost per tick per unit of negative
    /// predictability; 0 reproduces the printed eq 179.
    pub lambda6: f64,
    /// K2, eq 185: attraction gain (per metre, scaled by trust).
    pub k2: f64,
    /// K3, eq 185: height of the repulsive field.
    pub k3: f64,
    /// K4, eq 185: how much wider repulsion gets as trust falls (m).
    pub k4: f64,
    /// K_V, eq 189: speed per unit of field.
    pub k_v: f64,
    /// K_ω, eq 189: yaw rate per radian of heading error.
    pub k_omega: f64,
    /// Leader's attraction to its current waypoint (field units, saturating
    /// at 1 m so it does not swamp the formation far from the goal).
    pub k_goal: f64,
    /// A waypoint counts as reached within this distance (m).
    pub waypoint_radius: f64,
    /// r_robot: body radius (m). Contact is distance < 2·r_robot; also the
    /// base width of the repulsive field.
    pub r_robot: f64,
    /// r_min, eq 179: length scale of a proximity incident (m).
    pub r_min: f64,
    /// r_vis, eq 177: visibility (communication) radius (m).
    pub r_vis: f64,
    /// d_max: largest in-degree a node may choose (reachable; see `links`).
    pub d_max_in: u32,
    /// d_max^o: largest out-degree.
    pub d_max_out: u32,
    /// c, eq 194: in-degree cost.
    pub c: f64,
    /// c^o, eq 195: out-degree cost.
    pub c_out: f64,
    /// c^e, eq 196: benefit of feeding a node with few inputs.
    pub c_e: f64,
    /// α, eq 193: preference for strongly trusted or distrusted nodes.
    pub alpha: f64,
    /// β, eq 192: altruism.
    pub beta: f64,
    /// γ, eq 193: discount for trusted, predictable nodes.
    pub gamma: f64,
    /// ρ, eq 193: penalty per hop of a candidate.
    pub rho: f64,
    /// Command saturation: forward speed (m/s).
    pub v_max: f64,
    /// Command saturation: yaw rate (rad/s).
    pub omega_max: f64,
    /// Hops of a node never heard from (eq 182's "unknown").
    pub hops_cap: u32,
    /// Time constant of the first-order speed response used to predict peers (s).
    pub peer_tau: f64,
    /// `false` holds every trust value at 1 (the no-trust baseline).
    pub trust_enabled: bool,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            lambda1: 0.015,
            lambda2: 8.0,
            lambda3: 0.01,
            lambda4: 0.05,
            lambda5: 1.0,
            lambda6: 0.0,
            k2: 0.025,
            k3: 145.0,
            k4: 0.02,
            k_v: 2.6,
            k_omega: 3.0,
            k_goal: 0.6,
            waypoint_radius: 0.1,
            r_robot: 0.08,
            r_min: 0.08,
            r_vis: 1.2,
            d_max_in: 3,
            d_max_out: 2,
            c: 0.2,
            c_out: 0.1,
            c_e: 1.0,
            alpha: 1.1,
            beta: 1.0,
            gamma: 1.6,
            rho: 0.04,
            v_max: 0.29,
            omega_max: 3.0,
            hops_cap: 64,
            peer_tau: 0.1,
            trust_enabled: true,
        }
    }
}

/// EKF tuning (eqs 83–98).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EkfParams {
    /// q_v, eq 96: position process noise density, split q_v·cos²θ, q_v·sin²θ.
    pub q_v: f64,
    /// q_ω, eq 96: heading process noise density.
    pub q_theta: f64,
    /// q_a, eq 96: speed process noise density.
    pub q_a: f64,
    /// q_ω̇, eq 96: yaw-rate process noise density.
    pub q_omega_dot: f64,
    /// Standard deviation of a camera fix (m).
    pub fix_sigma: f64,
    /// Standard deviation of an encoder wheel speed (rad/s).
    pub wheel_sigma: f64,
    /// Standard deviation of the gyro (rad/s).
    pub gyro_sigma: f64,
    /// Mahalanobis gate on fixes: squared distance above which a fix is rejected
    /// (χ² with 2 dof; 13.8 is the 99.9 % quantile).
    pub gate_chi2: f64,
    /// Initial standard deviation of position (m) and heading (rad).
    pub initial_position_sigma: f64,
    pub initial_heading_sigma: f64,
}

impl Default for EkfParams {
    fn default() -> Self {
        Self {
            q_v: 1e-4,
            q_theta: 1e-3,
            q_a: 0.05,
            q_omega_dot: 0.5,
            fix_sigma: 0.004,
            wheel_sigma: 0.5,
            gyro_sigma: 0.02,
            gate_chi2: 13.8,
            initial_position_sigma: 0.02,
            initial_heading_sigma: 0.05,
        }
    }
}

/// Global noise settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Multiplies every robot type's sensor noise (0 = noiseless sensors;
    /// encoders stay quantised).
    pub sensor_scale: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Self { sensor_scale: 1.0 }
    }
}

impl Scenario {
    /// Robot ids in scenario order: the order of every per-agent table.
    pub fn agent_ids(&self) -> Vec<AgentId> {
        self.robots.iter().map(|r| r.id).collect()
    }

    pub fn index_of(&self, id: AgentId) -> Option<usize> {
        self.robots.iter().position(|r| r.id == id)
    }

    pub fn leader_id(&self) -> AgentId {
        self.leader
            .id
            .unwrap_or_else(|| self.robots.first().map_or(0, |r| r.id))
    }

    /// Number of ticks the run lasts.
    pub fn ticks(&self) -> u64 {
        (self.duration / self.dt).round() as u64
    }

    pub fn misbehaviour_of(&self, id: AgentId) -> Option<&Misbehaviour> {
        self.misbehaving.iter().find(|m| m.id == id)
    }

    /// The forced path of a misbehaviour, with the default filled in.
    pub fn forced_path(&self, m: &Misbehaviour) -> Vec<[f64; 2]> {
        if !m.path.is_empty() {
            return m.path.clone();
        }
        let margin = 2.0 * self.params.r_robot;
        vec![
            [margin, margin],
            [self.arena.width - margin, self.arena.height - margin],
        ]
    }
}

mod builtin;
mod parse;
mod validate;

pub use builtin::camera_height_to_fit;
pub use parse::{ScenarioError, read_limited};

#[cfg(test)]
mod tests;

#[cfg(test)]
mod properties;
