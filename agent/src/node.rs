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
use crate::validate::Validator;
use crate::{field, hops, links, peers, predictability, trust};
use swarm_common::robot_type::RobotTypeParams;
use swarm_common::scenario::{EkfParams, MisbehaviourMode, Params, Scenario};
use swarm_common::snapshot::AgentSnapshot;
use swarm_common::{AgentId, Command, Fix, PeerState, Request, RobotState, SensorPacket};

/// Consecutive rejected fixes after which the EKF re-anchors on the camera.
const RELOCALIZE_AFTER: u32 = 3;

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
    reported_trust: Vec<Vec<f64>>,
    trust: Vec<f64>,
    predictability: Vec<f64>,
    /// Last hop count each peer reported; own entry: h_i.
    hops: Vec<u32>,
    /// Nodes asked at k − 1 (`[0]`) and k − 2 (`[1]`).
    asked: [Vec<usize>; 2],
    /// Nodes sent to at the last tick.
    sent_to: Vec<usize>,
    /// Index of the waypoint the leader is heading for, as this agent tracks it.
    waypoint: usize,
    follower: Option<PathFollower>,
    /// Consecutive fixes the EKF gate rejected.
    rejected_in_a_row: u32,
    /// The tick of the last step.
    last_tick: Option<u64>,
    /// A restarted agent holds still until its first fix re-anchors it.
    waiting_for_fix: bool,
    stats: AgentStats,
    // Scratch buffers reused every tick.
    positions: Vec<[f64; 2]>,
    controls: Vec<Command>,
    errors: Vec<Option<f64>>,
}

impl Agent {
    pub fn new(config: AgentConfig) -> Self {
        let n = config.agent_ids.len();
        let start_positions: Vec<[f64; 2]> = config.starts.iter().map(|s| [s.x, s.y]).collect();
        let initial_hops = hops::initial_hops(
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
            reported_trust: vec![vec![1.0; n]; n],
            trust: vec![1.0; n],
            predictability: vec![0.0; n],
            hops: initial_hops,
            asked: [Vec::new(), Vec::new()],
            sent_to: Vec::new(),
            waypoint: 0,
            follower,
            rejected_in_a_row: 0,
            last_tick: None,
            waiting_for_fix: false,
            stats: AgentStats::default(),
            positions: vec![[0.0; 2]; n],
            controls: vec![Command::STOP; n],
            errors: vec![None; n],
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
        let ids = &self.config.agent_ids;
        let mut peer_estimates = self.estimates.clone();
        peer_estimates[self.config.index] = self.estimate();
        AgentSnapshot {
            mode: self.mode_at(tick).map(|m| m.name().to_string()),
            estimate: self.estimate(),
            hops: self.hops(),
            trust: self.trust.clone(),
            predictability: self.predictability.clone(),
            peer_estimates,
            asked: self.asked().iter().map(|&j| ids[j]).collect(),
            sent_to: self.sent_to.iter().map(|&j| ids[j]).collect(),
            counters: self.stats,
        }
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
            reported_trust: self.reported_trust.clone(),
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
            agent.reported_trust = cp.reported_trust.clone();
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
        let me = self.config.index;
        let tick = input.tick;
        let mode = self.mode_at(tick);
        self.update_own_estimate(input);

        // Requests received (sent at k − 1): the candidates R_i for the OUT choice.
        let mut askers: Vec<(usize, u32)> = Vec::with_capacity(input.requests.len());
        for r in input.requests {
            match self.validator.check_request(r) {
                Ok(j) => {
                    self.stats.requests_received += 1;
                    // E(d_j) of eq 196 is 0 at d_j = d_max, so an asker asking
                    // d_max nodes would never be served: score it by its other
                    // inputs, the in-degree it has besides this link.
                    if !askers.iter().any(|(a, _)| *a == j) {
                        askers.push((j, r.in_degree.saturating_sub(1)));
                    }
                }
                Err(_) => self.stats.rejected_invalid += 1,
            }
        }

        // States received (sent at k − 1), accepted only from nodes asked at k − 2.
        let mut heard: Vec<usize> = Vec::with_capacity(input.states.len());
        self.errors.iter_mut().for_each(|e| *e = None);
        for msg in input.states {
            let p = match self.validator.check_state(msg) {
                Ok(p) => p,
                Err(_) => {
                    self.stats.rejected_invalid += 1;
                    continue;
                }
            };
            if !self.asked[1].contains(&p) || heard.contains(&p) {
                self.stats.dropped_unsolicited += 1;
                continue;
            }
            self.stats.states_received += 1;
            heard.push(p);
            let predicted = self.estimates[p];
            self.errors[p] = Some((predicted.x - msg.state.x).hypot(predicted.y - msg.state.y));
            self.estimates[p] = msg.state;
            self.reported_trust[p].copy_from_slice(&msg.trust);
            self.hops[p] = msg.hops;
        }

        self.propagate_peers();
        self.estimates[me] = self.ekf.state();
        for (slot, s) in self.positions.iter_mut().zip(&self.estimates) {
            *slot = [s.x, s.y];
        }

        let p = &self.config.params;
        predictability::update_predictability(p, me, &mut self.predictability, &self.errors);
        let distances: Vec<f64> = self
            .positions
            .iter()
            .map(|q| (q[0] - self.positions[me][0]).hypot(q[1] - self.positions[me][1]))
            .collect();
        let heard_rows: Vec<(usize, &[f64])> = heard
            .iter()
            .map(|&j| (j, self.reported_trust[j].as_slice()))
            .collect();
        // Trust is part of the control a forced robot ignores (see
        // `Misbehaviour::updates_trust`).
        let taken_over = mode == Some(MisbehaviourMode::ForcedPath)
            && !self
                .config
                .misbehaviour
                .as_ref()
                .is_some_and(|m| m.updates_trust);
        if !taken_over {
            trust::update_trust(
                p,
                me,
                &mut self.trust,
                &heard_rows,
                &distances,
                &self.predictability,
            );
        }
        let heard_hops: Vec<u32> = heard.iter().map(|&j| self.hops[j]).collect();
        self.hops[me] = hops::update_hops(
            me == self.config.leader,
            self.hops[me],
            &heard_hops,
            p.hops_cap,
        );
        self.reported_trust[me].copy_from_slice(&self.trust);

        let command = if self.waiting_for_fix {
            Command::STOP
        } else {
            self.steer(mode)
        };
        let p = &self.config.params;

        // The game: whom to ask (IN, among visible nodes) and whom to answer
        // (OUT, among the askers).
        let visible = links::visible(&self.positions, me, p.r_vis);
        let (ask, answer) = match mode {
            Some(MisbehaviourMode::Silent) => (Vec::new(), Vec::new()),
            Some(MisbehaviourMode::Flood) => (visible.clone(), visible),
            _ => {
                let candidates: Vec<(usize, f64)> = visible
                    .iter()
                    .map(|&j| {
                        (
                            j,
                            links::in_score(p, self.trust[j], self.predictability[j], self.hops[j]),
                        )
                    })
                    .collect();
                (
                    links::choose_in(p, &candidates),
                    links::choose_out(p, &askers),
                )
            }
        };
        let in_degree = ask.len() as u32;
        let output = self.messages(tick, mode, &ask, &answer, in_degree, command);
        self.asked.swap(0, 1);
        self.asked[0] = ask;
        self.sent_to = answer;
        output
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
            .update_odometry(s.wheel_left, s.wheel_right, s.gyro)
            .is_ok();
        if let Some(fix) = input.fix.filter(|f| f.robot == self.config.id) {
            let outcome = if std::mem::take(&mut self.waiting_for_fix) {
                // A restarted agent's own estimate is stale: take the fix.
                self.ekf.relocalize(fix.x, fix.y, self.config.dt);
                Ok(FixOutcome::Fused { mahalanobis2: 0.0 })
            } else {
                self.ekf.update_fix(fix.x, fix.y, self.config.dt)
            };
            match outcome {
                Ok(FixOutcome::Fused { .. }) => {
                    self.stats.fixes_fused += 1;
                    self.rejected_in_a_row = 0;
                }
                Ok(FixOutcome::Rejected { .. }) => {
                    self.stats.fixes_rejected += 1;
                    self.rejected_in_a_row += 1;
                    // One rejected fix is a reflection; several in a row mean
                    // the filter, not the camera, is wrong.
                    if self.rejected_in_a_row >= RELOCALIZE_AFTER {
                        self.ekf.relocalize(fix.x, fix.y, self.config.dt);
                        self.stats.relocalizations += 1;
                        self.rejected_in_a_row = 0;
                    }
                }
                Err(_) => ok = false,
            }
        }
        if !ok {
            self.stats.ekf_errors += 1;
        }
    }

    /// Eq 183/184: every peer's estimate moves from k − 1 to k under the
    /// control this agent predicts for it.
    fn propagate_peers(&mut self) {
        let me = self.config.index;
        for (slot, s) in self.positions.iter_mut().zip(&self.estimates) {
            *slot = [s.x, s.y];
        }
        let leader_goal = self.tracked_leader_goal();
        let p = &self.config.params;
        for q in 0..self.estimates.len() {
            if q == me {
                continue;
            }
            let goal = if q == self.config.leader {
                leader_goal
            } else {
                None
            };
            let force = field::field_force(p, q, &self.positions, &self.reported_trust[q], goal);
            self.controls[q] = field::control_from_force(p, force, self.estimates[q].theta);
        }
        for q in 0..self.estimates.len() {
            if q != me {
                self.estimates[q] = peers::propagate(
                    &self.estimates[q],
                    self.controls[q],
                    p.peer_tau,
                    self.config.dt,
                );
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
        let goal = if me == self.config.leader {
            self.tracked_leader_goal()
        } else {
            None
        };
        let p = &self.config.params;
        let force = field::field_force(p, me, &self.positions, &self.trust, goal);
        field::control_from_force(p, force, own.theta)
    }

    fn messages(
        &mut self,
        tick: u64,
        mode: Option<MisbehaviourMode>,
        ask: &[usize],
        answer: &[usize],
        in_degree: u32,
        command: Command,
    ) -> AgentOutput {
        let me = self.config.index;
        let lie_offset = self
            .config
            .misbehaviour
            .as_ref()
            .map_or([0.0; 2], |m| m.lie_offset);
        let state = behaviour::reported_state(mode, self.estimates[me], lie_offset);
        let trust_row = if mode == Some(MisbehaviourMode::TrustAttack) {
            behaviour::forged_trust_row(self.trust.len(), me)
        } else {
            self.trust.clone()
        };
        let ids = &self.config.agent_ids;
        let states: Vec<PeerState> = answer
            .iter()
            .map(|&j| PeerState {
                from: self.config.id,
                to: ids[j],
                tick,
                state,
                trust: trust_row.clone(),
                hops: self.hops[me],
                in_degree,
            })
            .collect();
        let requests: Vec<Request> = ask
            .iter()
            .map(|&j| Request {
                from: self.config.id,
                to: ids[j],
                tick,
                in_degree,
            })
            .collect();
        self.stats.states_sent += states.len() as u64;
        self.stats.requests_sent += requests.len() as u64;
        AgentOutput {
            command,
            states,
            requests,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::scenario::Misbehaviour;

    fn agent(scenario: &Scenario, id: AgentId) -> Agent {
        Agent::new(AgentConfig::from_scenario(scenario, id).unwrap())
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
    fn a_restarted_agent_holds_still_until_a_fix_then_takes_it() {
        let s = Scenario::grid(3, 1).unwrap();
        let config = AgentConfig::from_scenario(&s, 1).unwrap();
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
        let fix = Fix {
            tick: 30,
            robot: 1,
            x: 1.0,
            y: 1.5,
            quality: 200.0,
        };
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
}
