//! Scenario files (TOML): robots, leader, misbehaving agents, every thesis
//! parameter, noise, camera, timing and seed.
//!
//! Every table has defaults, so a scenario only says what differs. Unknown
//! keys and out-of-range values are errors naming the file, the line and the
//! key. Parameters are documented field by field below and in
//! `docs/model.md`; the thesis gives no numbers, so the defaults are our
//! tuning for the testbed-sized arena of the built-in scenario.

use crate::AgentId;
use crate::camera::CameraConfig;
use crate::linkfault::LinkFaults;
use crate::robot_type::RobotKind;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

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
pub const THESIS_FIG56_TOML: &str = include_str!("../../scenarios/thesis-fig56.toml");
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
    /// Trust lost per tick heard while a voter's trust row disagrees with
    /// what this robot senses for most of the peers both can judge.
    pub vote_penalty: f64,
    /// A peer asked this long (s) without a single answer is unresponsive.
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

    /// The built-in default scenario (thesis Figures 56–59).
    pub fn thesis_fig56() -> Scenario {
        Scenario::from_toml_str(THESIS_FIG56_TOML, Path::new(THESIS_FIG56_NAME))
            .expect("the built-in scenario is valid")
    }

    /// `n` honest robots with ids 1..=n on a grid in an arena sized to fit,
    /// robot 1 the leader with a goal across the arena.
    pub fn grid(n: usize, seed: u64) -> Result<Scenario, ScenarioError> {
        let spacing = 0.45;
        let margin = 0.4;
        let cols = (n as f64).sqrt().ceil().max(1.0) as usize;
        let rows = n.div_ceil(cols.max(1)).max(1);
        let block_w = (cols - 1) as f64 * spacing;
        let block_h = (rows - 1) as f64 * spacing;
        // Room beyond the block for the leader's goal.
        let width = 2.0 * margin + block_w + 1.5;
        let height = 2.0 * margin + block_h + 1.0;
        let robots = (0..n)
            .map(|i| RobotSpec {
                id: i as AgentId + 1,
                kind: RobotKind::ALL[i % 3],
                start: [
                    margin + (i % cols) as f64 * spacing,
                    margin + (i / cols) as f64 * spacing,
                    std::f64::consts::FRAC_PI_4,
                ],
            })
            .collect();
        let mut camera = CameraConfig::default();
        camera.height = camera
            .height
            .max(camera_height_to_fit(&camera, width, height));
        let scenario = Scenario {
            name: format!("grid-{n}"),
            seed,
            arena: Arena { width, height },
            leader: Leader {
                id: Some(1),
                waypoints: vec![[width - margin, height - margin]],
            },
            robots,
            camera,
            ..Scenario::default()
        };
        scenario.validate(Path::new("--agents"), None)?;
        Ok(scenario)
    }

    /// Reads and validates a scenario file: a regular file (a FIFO or a
    /// device could never end) of at most [`MAX_SCENARIO_BYTES`].
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let error = |message: String| ScenarioError {
            file: path.to_path_buf(),
            line: None,
            key: None,
            message,
        };
        let text = read_limited(path, MAX_SCENARIO_BYTES)
            .map_err(|e| error(format!("cannot read scenario file: {e}")))?;
        Scenario::from_toml_str(&text, path)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Scenario, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError {
            file: file.to_path_buf(),
            line: e.span().map(|s| line_of(text, s.start)),
            key: None,
            message: e.message().trim().to_string(),
        })?;
        scenario.validate(file, Some(text))?;
        Ok(scenario)
    }

    /// Checks every value's range and the cross references; the first problem
    /// is reported with the line of its key when `text` is given.
    pub fn validate(&self, file: &Path, text: Option<&str>) -> Result<(), ScenarioError> {
        let mut problems = Vec::new();
        self.collect_problems(&mut problems);
        match problems.into_iter().next() {
            None => Ok(()),
            Some((path, message)) => Err(ScenarioError {
                file: file.to_path_buf(),
                line: text.and_then(|t| line_of_key(t, &path)),
                key: Some(key_display(&path)),
                message,
            }),
        }
    }

    fn collect_problems(&self, out: &mut Vec<(Vec<KeyPart>, String)>) {
        let mut v = Checker { out };
        v.positive(&["dt"], self.dt);
        v.positive(&["duration"], self.duration);
        let ticks = self.ticks();
        if self.dt > 0.0 && self.duration > 0.0 {
            v.check(
                &["duration"],
                ticks >= 1,
                format!(
                    "gives a run of 0 ticks (duration {} s / dt {} s rounds to 0)",
                    self.duration, self.dt
                ),
            );
            v.check(
                &["duration"],
                ticks <= MAX_TICKS,
                format!(
                    "gives {} ticks, at most {MAX_TICKS} are allowed",
                    (self.duration / self.dt).round()
                ),
            );
        }
        v.check(
            &["name"],
            self.name.chars().count() <= MAX_NAME_CHARS,
            format!(
                "is {} characters long, at most {MAX_NAME_CHARS} are allowed",
                self.name.chars().count()
            ),
        );
        v.check(
            &["name"],
            !self.name.chars().any(char::is_control),
            "must not hold control characters (they would reach terminals and logs raw)".into(),
        );
        v.check(
            &["leader", "waypoints"],
            self.leader.waypoints.len() <= MAX_PATH_POINTS,
            format!("at most {MAX_PATH_POINTS} waypoints are allowed"),
        );
        v.check(
            &["substeps"],
            self.substeps >= 1,
            format!("must be at least 1 (got {})", self.substeps),
        );
        let sv = &self.supervision;
        v.positive(&["supervision", "window"], sv.window);
        v.positive(&["supervision", "hang_timeout"], sv.hang_timeout);
        for (key, value) in [
            ("window", sv.window),
            ("hang_timeout", sv.hang_timeout),
            ("backoff_max", sv.backoff_max),
        ] {
            v.check(
                &["supervision", key],
                value.is_nan() || value <= MAX_SUPERVISION_S,
                format!("must be at most {MAX_SUPERVISION_S} s (got {value})"),
            );
        }
        v.check(
            &["supervision", "backoff"],
            sv.backoff.is_finite() && sv.backoff >= 0.0 && sv.backoff <= sv.backoff_max,
            format!(
                "must be within 0 ≤ backoff ≤ backoff_max = {} s (got {})",
                sv.backoff_max, sv.backoff
            ),
        );
        let sc = &self.scaling;
        v.positive(&["scaling", "r_sense"], sc.r_sense);
        v.check(
            &["scaling", "r_sense"],
            sc.r_sense.is_nan() || sc.r_sense <= MAX_R_SENSE,
            format!("must be at most {MAX_R_SENSE} m (got {})", sc.r_sense),
        );
        v.non_negative(&["scaling", "range_sigma"], sc.range_sigma);
        v.non_negative(&["scaling", "bearing_sigma_deg"], sc.bearing_sigma_deg);
        v.check(
            &["scaling", "safe_distance"],
            sc.safe_distance.is_finite()
                && sc.safe_distance >= 2.0 * self.params.r_robot
                && sc.safe_distance < sc.r_sense,
            format!(
                "must be at least the contact distance 2·r_robot = {} m and below r_sense = {} m (got {})",
                2.0 * self.params.r_robot,
                sc.r_sense,
                sc.safe_distance
            ),
        );
        let tc = &self.trust;
        v.positive(&["trust", "lie_tolerance"], tc.lie_tolerance);
        v.non_negative(&["trust", "lie_penalty"], tc.lie_penalty);
        v.non_negative(&["trust", "danger_penalty"], tc.danger_penalty);
        v.non_negative(&["trust", "danger_margin"], tc.danger_margin);
        v.non_negative(&["trust", "vote_penalty"], tc.vote_penalty);
        v.positive(&["trust", "unresponsive_s"], tc.unresponsive_s);
        v.check(
            &["trust", "f"],
            tc.f <= 8,
            format!("must be at most 8 (got {})", tc.f),
        );
        v.positive(&["arena", "width"], self.arena.width);
        v.positive(&["arena", "height"], self.arena.height);
        v.check(
            &["robots"],
            !self.robots.is_empty(),
            "a scenario needs at least one robot (got 0)".into(),
        );
        v.check(
            &["robots"],
            self.robots.len() <= MAX_AGENTS,
            format!(
                "at most {MAX_AGENTS} robots are supported (got {})",
                self.robots.len()
            ),
        );
        let p = &self.params;
        for (i, r) in self.robots.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("robots".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            v.check_at(
                at("id"),
                r.id >= 1,
                format!("robot ids start at 1 (got {})", r.id),
            );
            if self.robots[..i].iter().any(|o| o.id == r.id) {
                v.check_at(at("id"), false, format!("robot id {} appears twice", r.id));
            }
            let [x, y, th] = r.start;
            let inside = x.is_finite()
                && y.is_finite()
                && th.is_finite()
                && x >= p.r_robot
                && y >= p.r_robot
                && x <= self.arena.width - p.r_robot
                && y <= self.arena.height - p.r_robot;
            v.check_at(
                at("start"),
                inside,
                format!(
                    "start [{x}, {y}, {th}] must be finite and inside the {}×{} m arena (at least r_robot from the walls)",
                    self.arena.width, self.arena.height
                ),
            );
            if let Some(o) = self.robots[..i]
                .iter()
                .find(|o| (o.start[0] - x).hypot(o.start[1] - y) < 2.0 * p.r_robot)
            {
                v.check_at(
                    at("start"),
                    false,
                    format!("robot {} starts in contact with robot {}", r.id, o.id),
                );
            }
        }
        if let Some(id) = self.leader.id {
            v.check(
                &["leader", "id"],
                self.index_of(id).is_some(),
                format!("leader {id} is not one of the robots"),
            );
        }
        for (i, w) in self.leader.waypoints.iter().enumerate() {
            v.check_at(
                vec![
                    KeyPart::Key("leader".into()),
                    KeyPart::Key("waypoints".into()),
                    KeyPart::Index(i),
                ],
                self.inside_arena(*w),
                format!("waypoint [{}, {}] is outside the arena", w[0], w[1]),
            );
        }
        for (i, e) in self.events.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("events".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            v.check_at(
                at("id"),
                e.id.agent().is_none_or(|id| self.index_of(id).is_some()),
                format!(
                    "event for robot {}, which is not one of the robots",
                    e.id.agent().unwrap_or_default()
                ),
            );
            let within = e.at.is_finite() && e.at >= 0.0 && e.at < self.duration;
            v.check_at(
                at("at"),
                within,
                format!(
                    "must be within the run, 0 ≤ at < duration = {} s (got {})",
                    self.duration, e.at
                ),
            );
            if within && self.dt > 0.0 {
                v.check_at(
                    at("at"),
                    e.tick(self.dt) < ticks,
                    format!(
                        "{} s falls on tick {}, past the run's last tick {}: it would never happen",
                        e.at,
                        e.tick(self.dt),
                        ticks.saturating_sub(1)
                    ),
                );
            }
        }
        for (i, m) in self.misbehaving.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("misbehaving".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            v.check_at(
                at("id"),
                self.index_of(m.id).is_some(),
                format!("misbehaving agent {} is not one of the robots", m.id),
            );
            if self.misbehaving[..i].iter().any(|o| o.id == m.id) {
                v.check_at(
                    at("id"),
                    false,
                    format!("agent {} is listed as misbehaving twice", m.id),
                );
            }
            v.check_at(
                at("from"),
                m.from.is_finite() && m.from >= 0.0,
                format!("must be ≥ 0 s (got {})", m.from),
            );
            v.check_at(
                at("speed"),
                m.speed.is_finite() && m.speed > 0.0,
                format!("must be > 0 m/s (got {})", m.speed),
            );
            v.check_at(
                at("path"),
                m.path.iter().all(|w| self.inside_arena(*w)),
                "every path point must be inside the arena".into(),
            );
            v.check_at(
                at("path"),
                m.path.len() <= MAX_PATH_POINTS,
                format!("at most {MAX_PATH_POINTS} path points are allowed"),
            );
            v.check_at(
                at("lie_offset"),
                m.lie_offset.iter().all(|c| c.is_finite()),
                "must be finite".into(),
            );
        }
        for (key, value) in [
            ("lambda1", p.lambda1),
            ("lambda2", p.lambda2),
            ("lambda3", p.lambda3),
            ("lambda4", p.lambda4),
            ("lambda5", p.lambda5),
            ("lambda6", p.lambda6),
            ("k2", p.k2),
            ("k3", p.k3),
            ("k4", p.k4),
            ("k_goal", p.k_goal),
            ("c", p.c),
            ("c_out", p.c_out),
            ("c_e", p.c_e),
            ("alpha", p.alpha),
            ("beta", p.beta),
            ("gamma", p.gamma),
            ("rho", p.rho),
        ] {
            v.non_negative(&["params", key], value);
        }
        for (key, value) in [
            ("k_v", p.k_v),
            ("k_omega", p.k_omega),
            ("waypoint_radius", p.waypoint_radius),
            ("r_robot", p.r_robot),
            ("r_min", p.r_min),
            ("r_vis", p.r_vis),
            ("v_max", p.v_max),
            ("omega_max", p.omega_max),
            ("peer_tau", p.peer_tau),
        ] {
            v.positive(&["params", key], value);
        }
        v.check(
            &["params", "d_max_in"],
            p.d_max_in >= 1,
            format!("must be at least 1 (got {})", p.d_max_in),
        );
        v.check(
            &["params", "d_max_out"],
            p.d_max_out >= 1,
            format!("must be at least 1 (got {})", p.d_max_out),
        );
        v.check(
            &["params", "hops_cap"],
            p.hops_cap >= 1,
            format!("must be at least 1 (got {})", p.hops_cap),
        );
        let e = &self.ekf;
        for (key, value) in [
            ("q_v", e.q_v),
            ("q_theta", e.q_theta),
            ("q_a", e.q_a),
            ("q_omega_dot", e.q_omega_dot),
        ] {
            v.non_negative(&["ekf", key], value);
        }
        for (key, value) in [
            ("fix_sigma", e.fix_sigma),
            ("wheel_sigma", e.wheel_sigma),
            ("gyro_sigma", e.gyro_sigma),
            ("gate_chi2", e.gate_chi2),
            ("initial_position_sigma", e.initial_position_sigma),
            ("initial_heading_sigma", e.initial_heading_sigma),
        ] {
            v.positive(&["ekf", key], value);
        }
        v.non_negative(&["noise", "sensor_scale"], self.noise.sensor_scale);
        self.check_links(&mut v);
        let c = &self.camera;
        v.check(
            &["camera", "width_px"],
            (16..=8192).contains(&c.width_px),
            format!("must be 16..=8192 (got {})", c.width_px),
        );
        v.check(
            &["camera", "height_px"],
            (16..=8192).contains(&c.height_px),
            format!("must be 16..=8192 (got {})", c.height_px),
        );
        v.positive(&["camera", "focal_px"], c.focal_px);
        v.non_negative(&["camera", "led_height"], c.led_height);
        v.check(
            &["camera", "height"],
            c.height.is_finite() && c.height > c.led_height,
            format!("must be above led_height (got {})", c.height),
        );
        v.check(
            &["camera", "k1"],
            c.k1.is_finite() && c.k1.abs() < 0.5,
            format!("must be in (-0.5, 0.5) (got {})", c.k1),
        );
        v.check(
            &["camera", "k2"],
            c.k2.is_finite() && c.k2.abs() < 0.5,
            format!("must be in (-0.5, 0.5) (got {})", c.k2),
        );
        for (key, value) in [
            ("background_mean", c.background_mean),
            ("background_noise", c.background_noise),
            ("distractor_peak", c.distractor_peak),
            ("quality_threshold", c.quality_threshold),
        ] {
            v.non_negative(&["camera", key], value);
        }
        v.positive(&["camera", "led_peak"], c.led_peak);
        v.positive(&["camera", "led_sigma_px"], c.led_sigma_px);
    }

    fn check_links(&self, v: &mut Checker<'_>) {
        for (key, message) in self.links.problems() {
            let mut path = vec![KeyPart::Key("links".into())];
            path.extend(key.split('.').map(|k| KeyPart::Key(k.into())));
            v.check_at(path, false, message);
        }
        let base = self.links.base();
        for (i, o) in self.links.overrides.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("links".into()),
                    KeyPart::Key("override".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            for (key, message) in o.problems(&base) {
                v.check_at(at(&key), false, message);
            }
            for (key, side) in [("from", &o.from), ("to", &o.to)] {
                if let Some(id) = side.iter().find(|id| self.index_of(**id).is_none()) {
                    v.check_at(
                        at(key),
                        false,
                        format!("robot {id} is not one of the robots"),
                    );
                }
            }
        }
        for (i, part) in self.links.partitions.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("links".into()),
                    KeyPart::Key("partitions".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            v.check_at(
                at("a"),
                !part.a.is_empty(),
                "a partition needs at least one robot on side `a`".into(),
            );
            for (key, side) in [("a", &part.a), ("b", &part.b)] {
                if let Some(id) = side.iter().find(|id| self.index_of(**id).is_none()) {
                    v.check_at(
                        at(key),
                        false,
                        format!("robot {id} is not one of the robots"),
                    );
                }
            }
            if let Some(id) = part.a.iter().find(|id| part.b.contains(id)) {
                v.check_at(
                    at("b"),
                    false,
                    format!("robot {id} is on both sides of the partition"),
                );
            }
            v.check_at(
                at("from"),
                part.from.is_finite() && part.from >= 0.0,
                format!("must be ≥ 0 s (got {})", part.from),
            );
            v.check_at(
                at("until"),
                part.until.is_finite() && part.until > part.from,
                format!(
                    "must be after `from` = {} s (got {})",
                    part.from, part.until
                ),
            );
        }
    }

    fn inside_arena(&self, w: [f64; 2]) -> bool {
        w[0].is_finite()
            && w[1].is_finite()
            && (0.0..=self.arena.width).contains(&w[0])
            && (0.0..=self.arena.height).contains(&w[1])
    }
}

/// The text of the regular file at `path`, if it has at most `limit` bytes.
/// Opened without blocking (a FIFO would wait for a writer) and checked on
/// the open file, so it cannot be swapped between check and read.
pub fn read_limited(path: &Path, limit: u64) -> std::io::Result<String> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    if !file.metadata()?.is_file() {
        return Err(std::io::Error::other("not a regular file"));
    }
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::other(format!("larger than {limit} bytes")));
    }
    String::from_utf8(bytes).map_err(|_| std::io::Error::other("not UTF-8 text"))
}

/// The camera height at which the whole arena is in view with a 5 % margin.
pub fn camera_height_to_fit(camera: &CameraConfig, width: f64, height: f64) -> f64 {
    let half_w = f64::from(camera.width_px) / 2.0 / camera.focal_px;
    let half_h = f64::from(camera.height_px) / 2.0 / camera.focal_px;
    camera.led_height + 1.05 * (width / 2.0 / half_w).max(height / 2.0 / half_h)
}

struct Checker<'a> {
    out: &'a mut Vec<(Vec<KeyPart>, String)>,
}

impl Checker<'_> {
    fn check(&mut self, path: &[&str], ok: bool, message: String) {
        self.check_at(
            path.iter().map(|k| KeyPart::Key((*k).into())).collect(),
            ok,
            message,
        );
    }

    fn check_at(&mut self, path: Vec<KeyPart>, ok: bool, message: String) {
        if !ok {
            self.out.push((path, message));
        }
    }

    fn positive(&mut self, path: &[&str], value: f64) {
        self.check(
            path,
            value.is_finite() && value > 0.0,
            format!("must be a finite number > 0 (got {value})"),
        );
    }

    fn non_negative(&mut self, path: &[&str], value: f64) {
        self.check(
            path,
            value.is_finite() && value >= 0.0,
            format!("must be a finite number ≥ 0 (got {value})"),
        );
    }
}

#[derive(Clone, Debug, PartialEq)]
enum KeyPart {
    Key(String),
    Index(usize),
}

fn key_display(path: &[KeyPart]) -> String {
    let mut s = String::new();
    for part in path {
        match part {
            KeyPart::Key(k) if s.is_empty() => s.push_str(k),
            KeyPart::Key(k) => {
                s.push('.');
                s.push_str(k);
            }
            KeyPart::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The line of the deepest part of `path` present in the document: the key
/// itself, or the table it is missing from.
fn line_of_key(text: &str, path: &[KeyPart]) -> Option<usize> {
    use toml::de::{DeTable, DeValue};
    let root = DeTable::parse(text).ok()?;
    let mut table = root.get_ref();
    let mut array: Option<&[toml::Spanned<DeValue<'_>>]> = None;
    let mut best = None;
    for part in path {
        let found = match (part, array) {
            (KeyPart::Index(i), Some(items)) => {
                items.get(*i).map(|v| (v.span().start, v.get_ref()))
            }
            (KeyPart::Key(k), None) => table
                .iter()
                .find(|(key, _)| key.get_ref().as_ref() == k.as_str())
                .map(|(key, v)| (key.span().start, v.get_ref())),
            _ => None,
        };
        let Some((offset, value)) = found else { break };
        best = Some(line_of(text, offset));
        array = None;
        match value {
            DeValue::Table(t) => table = t,
            DeValue::Array(items) => array = Some(items.as_ref()),
            _ => break,
        }
    }
    best
}

/// A scenario that could not be loaded: the file, the line and key when
/// known, and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct ScenarioError {
    pub file: PathBuf,
    pub line: Option<usize>,
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": `{key}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_toml_str(text, Path::new("test.toml"))
    }

    const MINIMAL: &str = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n";

    #[test]
    fn minimal_scenario_gets_defaults() {
        let s = parse(MINIMAL).unwrap();
        assert_eq!(s.agent_ids(), vec![1]);
        assert_eq!(s.leader_id(), 1);
        assert_eq!(s.dt, 0.05);
        assert_eq!(s.robots[0].kind, RobotKind::Small);
        assert_eq!(s.ticks(), 600);
    }

    #[test]
    fn unknown_key_names_file_line_and_key() {
        let text = format!("{MINIMAL}\n[params]\nlambda1 = 0.1\nlambda9 = 2.0\n");
        let e = parse(&text).unwrap_err();
        assert_eq!(e.line, Some(7), "{e}");
        assert!(e.to_string().starts_with("test.toml:7"), "{e}");
        assert!(e.message.contains("lambda9"), "{e}");
    }

    #[test]
    fn out_of_range_value_names_line_and_key() {
        let text = format!("{MINIMAL}\n[params]\nlambda1 = 0.1\nr_vis = -2.0\n");
        let e = parse(&text).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("params.r_vis"));
        assert_eq!(e.line, Some(7), "{e}");
        assert!(e.message.contains("-2"), "{e}");
    }

    #[test]
    fn links_parse_and_bad_values_name_their_key() {
        let two = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n[[robots]]\nid = 2\nstart = [1.0, 0.5, 0.0]\n";
        let ok = format!(
            "{two}[links]\nloss = 0.3\ndelay = 2\nburst = {{ enter_bad = 0.1, leave_bad = 0.5 }}\n[[links.partitions]]\na = [1]\nfrom = 1.0\nuntil = 2.0\n"
        );
        let s = parse(&ok).unwrap();
        assert_eq!((s.links.loss, s.links.delay), (0.3, 2));
        assert_eq!(s.links.burst.as_ref().map(|b| b.loss_bad), Some(1.0));
        assert!(s.links.partitions[0].separates(1, 2));
        // What the launcher writes for the processes reads back the same.
        let text = toml::to_string(&s).unwrap();
        assert_eq!(parse(&text).unwrap().links, s.links);
        assert!(!parse(two).unwrap().links.any(), "perfect links by default");

        let e = parse(&format!("{two}[links]\nloss = 1.5\n")).unwrap_err();
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("links.loss"), Some(8)),
            "{e}"
        );
        let e = parse(&format!("{two}[links]\ndelay = 100\n")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("links.delay"), "{e}");
        for (partition, key, words) in [
            ("a = [1]\nb = [7]\nfrom = 1.0\nuntil = 2.0", "b", "robot 7"),
            (
                "a = [1]\nb = [1, 2]\nfrom = 1.0\nuntil = 2.0",
                "b",
                "both sides",
            ),
            ("a = [1]\nfrom = 3.0\nuntil = 2.0", "until", "after"),
            ("a = []\nfrom = 1.0\nuntil = 2.0", "a", "at least one"),
        ] {
            let e = parse(&format!("{two}[[links.partitions]]\n{partition}\n")).unwrap_err();
            assert_eq!(
                e.key.as_deref(),
                Some(format!("links.partitions[0].{key}").as_str()),
                "{e}"
            );
            assert!(e.message.contains(words), "{e}");
        }
    }

    #[test]
    fn link_overrides_parse_apply_to_their_links_and_window_and_are_checked() {
        let two = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n[[robots]]\nid = 2\nstart = [1.0, 0.5, 0.0]\n";
        let ok = format!(
            "{two}[links]\nloss = 0.1\n[[links.override]]\nfrom = [1]\nto = [2]\nloss = 0.9\ndelay = 3\n[[links.override]]\nstart = 10.0\nend = 20.0\nduplicate = 0.5\n"
        );
        let s = parse(&ok).unwrap();
        let l = &s.links;
        let dt = 0.05;
        assert_eq!(
            (l.settings(1, 2, 0, dt).loss, l.settings(1, 2, 0, dt).delay),
            (0.9, 3)
        );
        assert_eq!(l.settings(2, 1, 0, dt), l.base(), "only 1 → 2");
        // The second override: ticks 200..400, every link, on top of the first.
        let at = |tick| l.settings(1, 2, tick, dt);
        assert_eq!(
            (at(199).duplicate, at(200).duplicate, at(399).duplicate),
            (0.0, 0.5, 0.5)
        );
        assert_eq!((at(400).duplicate, at(200).loss), (0.0, 0.9));
        assert_eq!(l.settings(2, 1, 300, dt).duplicate, 0.5);
        let text = toml::to_string(&s).unwrap();
        assert_eq!(parse(&text).unwrap().links, s.links);

        for (body, key, words) in [
            ("from = [7]\nloss = 0.5", "from", "robot 7"),
            ("loss = 2.0", "loss", "probability"),
            ("delay = 99\njitter = 5", "delay", "at most"),
            ("start = 5.0\nend = 5.0\nloss = 0.5", "end", "after"),
        ] {
            let e = parse(&format!("{two}[[links.override]]\n{body}\n")).unwrap_err();
            assert_eq!(
                e.key.as_deref(),
                Some(format!("links.override[0].{key}").as_str()),
                "{e}"
            );
            assert!(e.message.contains(words), "{e}");
        }
        // Each alone within the bound, together past it.
        let e = parse(&format!(
            "{two}[[links.override]]\nfrom = [1]\ndelay = 90\n[[links.override]]\nto = [1]\njitter = 20\n"
        ))
        .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("links.override"), "{e}");
        assert!(e.message.contains("together"), "{e}");
    }

    #[test]
    fn unknown_robot_type_is_an_error_on_its_line() {
        let text = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n\n[[robots]]\nid = 2\ntype = \"tank\"\nstart = [1.0, 0.5, 0.0]\n";
        let e = parse(text).unwrap_err();
        assert_eq!(e.line, Some(7), "{e}");
        assert!(e.message.contains("tank"), "{e}");
    }

    #[test]
    fn errors_inside_arrays_of_tables_point_at_the_element() {
        let text = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n\n[[robots]]\nid = 1\nstart = [1.0, 0.5, 0.0]\n";
        let e = parse(text).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("robots[1].id"));
        assert_eq!(e.line, Some(6), "{e}");
    }

    #[test]
    fn no_robots_and_negative_duration_are_rejected() {
        let e = parse("duration = 10.0\n").unwrap_err();
        assert!(e.message.contains("at least one robot"), "{e}");
        let e = parse(&format!("duration = -1.0\n{MINIMAL}")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("duration"));
        assert_eq!(e.line, Some(1));
    }

    #[test]
    fn bad_toml_reports_its_line() {
        let e = parse("dt = 0.05\nduration = = 3\n").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
    }

    #[test]
    fn misbehave_flag_parses_id_mode_and_start() {
        let m = Misbehaviour::parse_flag("3=liar@2.5").unwrap();
        assert_eq!((m.id, m.mode, m.from), (3, MisbehaviourMode::Liar, 2.5));
        let m = Misbehaviour::parse_flag("7=silent").unwrap();
        assert_eq!((m.id, m.mode, m.from), (7, MisbehaviourMode::Silent, 0.0));
        assert!(
            Misbehaviour::parse_flag("3")
                .unwrap_err()
                .contains("ID=MODE")
        );
        assert!(
            Misbehaviour::parse_flag("x=liar")
                .unwrap_err()
                .contains("not a robot id")
        );
        assert!(
            Misbehaviour::parse_flag("3=sneaky")
                .unwrap_err()
                .contains("unknown misbehaviour")
        );
    }

    #[test]
    fn events_parse_and_must_fall_within_the_run() {
        let e = Event::parse_flag(EventKind::Kill, "4@10").unwrap();
        assert_eq!(
            (e.kind, e.id, e.at, e.tick(0.05)),
            (EventKind::Kill, Target::Agent(4), 10.0, 200)
        );
        assert!(
            Event::parse_flag(EventKind::Kill, "4")
                .unwrap_err()
                .contains("ID@SECONDS")
        );
        let text = format!("{MINIMAL}\n[[events]]\nkind = \"kill\"\nid = 1\nat = 99.0\n");
        let e = parse(&text).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("events[0].at"), "{e}");
        assert_eq!(e.line, Some(8), "{e}");
        let text = format!("{MINIMAL}\n[[events]]\nkind = \"kill\"\nid = 9\nat = 1.0\n");
        assert!(parse(&text).unwrap_err().message.contains("robot 9"));
    }

    #[test]
    fn nonsense_runs_are_refused_with_the_reason() {
        let problem = |extra: &str| {
            parse(&format!("{extra}{MINIMAL}"))
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        assert!(
            problem("duration = 0.02\n")
                .unwrap_err()
                .contains("0 ticks")
        );
        assert!(problem("duration = 1e9\n").unwrap_err().contains("at most"));
        // 29.99 s rounds to tick 600 of a 600-tick run: it would never happen.
        let late = "duration = 30.0\n[[events]]\nkind = \"kill\"\nid = 1\nat = 29.99\n";
        assert!(problem(late).unwrap_err().contains("never happen"));
        let long = format!("name = \"{}\"\n", "n".repeat(MAX_NAME_CHARS + 1));
        assert!(problem(&long).unwrap_err().contains("characters long"));
        assert!(
            problem("name = \"a\\u001b[2Jb\"\n")
                .unwrap_err()
                .contains("control")
        );
        assert!(
            problem("[supervision]\nhang_timeout = 1e12\n")
                .unwrap_err()
                .contains("at most")
        );
    }

    #[test]
    fn scenario_files_must_be_small_regular_files() {
        let dir = std::env::temp_dir().join(format!("swarm-scn-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.toml");
        let mut text = MINIMAL.to_string();
        text.push_str(&"# padding\n".repeat(MAX_SCENARIO_BYTES as usize / 10 + 1));
        std::fs::write(&big, text).unwrap();
        assert!(
            Scenario::load(&big)
                .unwrap_err()
                .to_string()
                .contains("larger than")
        );
        let fifo = dir.join("fifo.toml");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo on a path in our own scratch directory.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        // A FIFO nobody writes to would block a plain read for ever.
        let e = Scenario::load(&fifo).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        let e = Scenario::load(Path::new("/dev/zero")).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn events_name_agents_or_the_localizer() {
        let e = Event::parse_flag(EventKind::Kill, "localizer@2.5").unwrap();
        assert_eq!(e.id, Target::Process(ProcessKind::Localizer));
        assert_eq!(e.tick(0.05), 50);
        let text = format!(
            "{MINIMAL}\n[[events]]\nkind = \"kill\"\nid = \"localizer\"\nat = 0.5\n[[events]]\nkind = \"restart\"\nid = \"localizer\"\nat = 1.0\n"
        );
        assert_eq!(
            parse(&text).unwrap().events[1].id,
            Target::Process(ProcessKind::Localizer)
        );
        assert!(
            Event::parse_flag(EventKind::Kill, "world@1")
                .unwrap_err()
                .contains("`world` is not a robot id or `localizer`")
        );
    }

    #[test]
    fn supervision_parses_and_backoff_doubles_up_to_its_cap() {
        let text = format!(
            "{MINIMAL}\n[supervision]\nagents = \"on-failure\"\nmax_restarts = 2\nbackoff = 0.5\nbackoff_max = 1.5\n"
        );
        let s = parse(&text).unwrap();
        assert_eq!(s.supervision.agents, RestartPolicy::OnFailure);
        assert_eq!(s.supervision.max_restarts, 2);
        let delays: Vec<f64> = (0..4).map(|n| s.supervision.backoff_for(n)).collect();
        assert_eq!(delays, vec![0.5, 1.0, 1.5, 1.5]);
        let text = format!("{MINIMAL}\n[supervision]\nagents = \"sometimes\"\n");
        assert!(parse(&text).unwrap_err().to_string().contains("sometimes"));
        let text = format!("{MINIMAL}\n[supervision]\nbackoff = 5.0\nbackoff_max = 1.0\n");
        assert_eq!(
            parse(&text).unwrap_err().key.as_deref(),
            Some("supervision.backoff")
        );
    }

    #[test]
    fn builtin_scenario_is_the_thesis_experiment() {
        let s = Scenario::thesis_fig56();
        assert_eq!(s.agent_ids(), vec![1, 2, 3, 4, 5]);
        let m = s.misbehaviour_of(1).expect("robot 1 is forced");
        assert_eq!(m.mode, MisbehaviourMode::ForcedPath);
        let path = s.forced_path(m);
        let (start, end) = (path[0], *path.last().unwrap());
        assert!(start[0] < 0.5 && start[1] < 0.5, "starts lower-left");
        assert!(
            end[0] > s.arena.width - 0.5 && end[1] > s.arena.height - 0.5,
            "ends upper-right"
        );
    }

    #[test]
    fn grid_fits_every_robot_and_camera_sees_the_arena() {
        for n in [1, 5, 50, 200] {
            let s = Scenario::grid(n, 3).unwrap();
            assert_eq!(s.robots.len(), n);
            let cam = crate::camera::Camera::new(s.camera.clone(), s.arena.center());
            for corner in [[0.0, 0.0], [s.arena.width, s.arena.height]] {
                let (u, v) = cam.project(corner[0], corner[1], s.camera.led_height);
                assert!(cam.in_image(u, v), "n={n}: corner {corner:?} at ({u}, {v})");
            }
        }
        assert!(
            Scenario::grid(0, 1)
                .unwrap_err()
                .message
                .contains("at least one robot")
        );
    }
}

/// Property tests: whatever the text, parsing a scenario returns a scenario
/// that passes validation or an error, never a panic; every accepted
/// scenario's run is bounded.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    /// Bits of scenario syntax, so mutations reach past the TOML parser.
    fn fragment() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n".to_string()),
            Just("[[robots]]\nid = 2\nstart = [1.5, 0.5, 0.0]\n".to_string()),
            Just("[[events]]\nkind = \"kill\"\nid = 1\n".to_string()),
            Just("[[events]]\nkind = \"restart\"\nid = \"localizer\"\n".to_string()),
            Just("[supervision]\n".to_string()),
            Just("[leader]\n".to_string()),
            (
                prop::sample::select(vec![
                    "duration",
                    "dt",
                    "at",
                    "seed",
                    "substeps",
                    "name",
                    "hang_timeout",
                    "waypoints",
                    "width",
                    "id",
                    "from",
                ]),
                prop_oneof![
                    any::<f64>().prop_map(|v| format!("{v:?}")),
                    any::<i64>().prop_map(|v| v.to_string()),
                    "[a-z\\\\\"]{0,8}".prop_map(|v| format!("\"{v}\"")),
                    Just("[[0.1, 0.2]]".to_string()),
                    Just("nan".to_string()),
                    Just("inf".to_string()),
                ]
            )
                .prop_map(|(k, v)| format!("{k} = {v}\n")),
            "\\PC{0,12}",
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn scenario_text_never_panics_and_what_is_accepted_is_bounded(parts in prop::collection::vec(fragment(), 0..8)) {
            let text = parts.concat();
            if let Ok(s) = Scenario::from_toml_str(&text, Path::new("prop.toml")) {
                prop_assert!(s.validate(Path::new("again"), None).is_ok());
                prop_assert!((1..=MAX_TICKS).contains(&s.ticks()));
                prop_assert!(!s.robots.is_empty() && s.robots.len() <= MAX_AGENTS);
                prop_assert!(s.events.iter().all(|e| e.tick(s.dt) < s.ticks()));
                prop_assert!(!s.name.chars().any(char::is_control));
                // What was accepted round-trips through its own TOML.
                let again = toml::to_string(&s).unwrap();
                prop_assert_eq!(Scenario::from_toml_str(&again, Path::new("rt")).unwrap(), s);
            }
        }
    }
}
