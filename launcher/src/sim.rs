//! `swarm sim`: the in-process reference run. All agents, the world and the
//! localizer in one process, single-threaded, with exactly the message
//! semantics of the multi-process system (DESIGN.md "Timing"):
//!
//! 1. the world produces every robot's sensor packet for tick k and frame k
//!    (LED of robot `k mod N` lit);
//! 2. the localizer computes the fix from frame k, delivered at k + 1;
//! 3. every agent steps with its sensors, the fix from frame k − 1 and the
//!    messages sent to it at k − 1 (sorted by sender id);
//! 4. the world applies the commands over [k, k + 1).

use crate::summary::{Collector, EventRecord, Messages, RetiredCounters, Summary};
use agent::checkpoint::{CHECKPOINT_EVERY, Checkpoint};
use agent::node::{Agent, AgentConfig, AgentInput};
use camera_localizer::Localizer;
use std::collections::HashMap;
use swarm_common::camera::Camera;
use swarm_common::scenario::{EventKind, ProcessKind, Scenario, Target};
use swarm_common::snapshot::{FrameView, TickSnapshot};
use swarm_common::{AgentId, Command, Fix, PeerState, Request, RobotState};
use world::World;
use world::render::FrameRenderer;

/// Options of an in-process run.
#[derive(Clone, Debug, Default)]
pub struct SimOptions {
    pub run_id: String,
    /// Keep a per-tick trace (for tests and plots; O(ticks·N²) memory).
    pub trace: bool,
    /// Build a [`TickSnapshot`] every tick (recording, live view).
    pub snapshots: bool,
}

/// Per-tick record of a run.
#[derive(Clone, Debug, Default)]
pub struct Trace {
    /// `trust[k][i][j]`: agent i's trust in j after its step at tick k.
    pub trust: Vec<Vec<Vec<f64>>>,
    /// `asked[k][i]`: the agents i asked for data at tick k (indices).
    pub asked: Vec<Vec<Vec<usize>>>,
    /// `truth[k]`: true states after the world step of tick k.
    pub truth: Vec<Vec<RobotState>>,
    /// `estimates[k][i]`: agent i's own EKF estimate at tick k.
    pub estimates: Vec<Vec<RobotState>>,
}

/// The result of an in-process run.
#[derive(Clone, Debug)]
pub struct SimResult {
    pub summary: Summary,
    pub trace: Option<Trace>,
}

/// A swarm in one process, advanced one tick at a time.
pub struct Sim {
    scenario: Scenario,
    options: SimOptions,
    started: std::time::Instant,
    ids: Vec<AgentId>,
    index_of: HashMap<AgentId, usize>,
    world: World,
    renderer: FrameRenderer,
    localizer: Localizer,
    frame: Vec<u8>,
    agents: Vec<Agent>,
    collector: Collector,
    honest: Vec<bool>,
    trace: Option<Trace>,
    inbox_states: Vec<Vec<PeerState>>,
    inbox_requests: Vec<Vec<Request>>,
    next_states: Vec<Vec<PeerState>>,
    next_requests: Vec<Vec<Request>>,
    pending_fix: Option<Fix>,
    commands: Vec<Command>,
    last_command_tick: Vec<Option<u64>>,
    alive: Vec<bool>,
    events: Vec<EventRecord>,
    /// Each agent's last checkpoint (taken every CHECKPOINT_EVERY ticks).
    checkpoints: Vec<Option<Checkpoint>>,
    /// Counters of agents replaced by a restart.
    retired: Vec<RetiredCounters>,
    /// Restart tick of agents that have not rejoined yet.
    rejoining: Vec<Option<u64>>,
    rejoin_ticks: Vec<u64>,
    snapshot: Option<TickSnapshot>,
    localizer_alive: bool,
    tick: u64,
}

impl Sim {
    pub fn new(scenario: &Scenario, options: SimOptions) -> Self {
        let ids = scenario.agent_ids();
        let n = ids.len();
        let camera = Camera::new(scenario.camera.clone(), scenario.arena.center());
        let world = World::new(scenario);
        let mut collector = Collector::new(scenario);
        collector.record_truth(world.states());
        let honest = collector.honest().to_vec();
        Self {
            index_of: ids.iter().enumerate().map(|(i, &id)| (id, i)).collect(),
            world,
            renderer: FrameRenderer::new(camera.clone(), scenario.seed),
            localizer: Localizer::new(camera),
            frame: vec![
                0u8;
                scenario.camera.width_px as usize * scenario.camera.height_px as usize
            ],
            agents: ids
                .iter()
                .map(|&id| {
                    Agent::new(
                        AgentConfig::from_scenario(scenario, id).expect("id from the scenario"),
                    )
                })
                .collect(),
            collector,
            honest,
            trace: options.trace.then(Trace::default),
            inbox_states: vec![Vec::new(); n],
            inbox_requests: vec![Vec::new(); n],
            next_states: vec![Vec::new(); n],
            next_requests: vec![Vec::new(); n],
            pending_fix: None,
            commands: vec![Command::STOP; n],
            last_command_tick: vec![None; n],
            alive: vec![true; n],
            events: Vec::new(),
            checkpoints: vec![None; n],
            retired: vec![RetiredCounters::default(); n],
            rejoining: vec![None; n],
            rejoin_ticks: Vec::new(),
            snapshot: None,
            localizer_alive: true,
            tick: 0,
            ids,
            scenario: scenario.clone(),
            options,
            started: std::time::Instant::now(),
        }
    }

    pub fn tick(&self) -> u64 {
        self.tick
    }

    pub fn agents(&self) -> &[Agent] {
        &self.agents
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// The last tick's snapshot (with `SimOptions::snapshots`).
    pub fn snapshot(&self) -> Option<&TickSnapshot> {
        self.snapshot.as_ref()
    }

    /// The camera frame of the last tick.
    pub fn frame(&self) -> FrameView<'_> {
        let tick = self.tick.saturating_sub(1);
        FrameView {
            tick,
            lit: self.ids[(tick % self.ids.len() as u64) as usize],
            width: self.scenario.camera.width_px,
            height: self.scenario.camera.height_px,
            pixels: &self.frame,
        }
    }

    /// Advances the whole swarm by one tick.
    pub fn step(&mut self) {
        let tick = self.tick;
        let events_before = self.events.len();
        let truth_before = self.options.snapshots.then(|| self.world.states().to_vec());
        let sensors = self.world.sensors();
        let lit = (tick % self.ids.len() as u64) as usize;
        let led = self.world.states()[lit];
        let header =
            self.renderer
                .render(tick, self.ids[lit], Some((led.x, led.y)), &mut self.frame);
        for e in self
            .scenario
            .events
            .iter()
            .filter(|e| e.tick(self.scenario.dt) == tick)
        {
            match e.id {
                Target::Process(ProcessKind::Localizer) => {
                    // A restarted localizer sees this tick's frame; a killed
                    // one has already published the last frame's fix.
                    self.localizer_alive = e.kind == EventKind::Restart;
                }
                Target::Agent(id) => {
                    let i = self.index_of[&id];
                    match e.kind {
                        EventKind::Kill => self.alive[i] = false,
                        EventKind::Restart => {
                            // As a new process would: it has missed what was
                            // sent to it while it was dead, and the fix of
                            // the last frame.
                            let config = AgentConfig::from_scenario(&self.scenario, id)
                                .expect("validated event");
                            let old = std::mem::replace(
                                &mut self.agents[i],
                                Agent::restarted(config, self.checkpoints[i].as_ref(), tick),
                            );
                            self.retired[i].add(old.stats());
                            self.inbox_states[i].clear();
                            self.inbox_requests[i].clear();
                            self.alive[i] = true;
                            self.rejoining[i] = Some(tick);
                        }
                    }
                }
            }
            self.events
                .push(EventRecord::new(tick, e.kind.name(), e.id));
        }
        let fix_now = self
            .localizer_alive
            .then(|| self.localizer.locate(&header, &self.frame))
            .flatten();
        let restarted_now: Vec<usize> = (0..self.ids.len())
            .filter(|&i| self.rejoining[i] == Some(tick))
            .collect();
        for (i, agent) in self.agents.iter_mut().enumerate() {
            if !self.alive[i] {
                continue; // a killed agent neither reads nor sends
            }
            // Arrival order in shared memory is not deterministic; sender-id order is.
            self.inbox_states[i].sort_by_key(|m| m.from);
            self.inbox_requests[i].sort_by_key(|m| m.from);
            let input = AgentInput {
                tick,
                sensors: sensors[i],
                fix: self
                    .pending_fix
                    .filter(|f| f.robot == self.ids[i] && !restarted_now.contains(&i)),
                states: &self.inbox_states[i],
                requests: &self.inbox_requests[i],
            };
            let out = agent.step(&input);
            self.commands[i] = out.command;
            if tick.is_multiple_of(CHECKPOINT_EVERY) {
                self.checkpoints[i] = Some(agent.checkpoint(&self.options.run_id, tick));
            }
            if let Some(since) = self.rejoining[i]
                && agent.stats().fixes_fused > 0
            {
                self.rejoining[i] = None;
                self.events
                    .push(EventRecord::new(tick, "rejoin", Target::Agent(self.ids[i])));
                self.rejoin_ticks.push(tick - since);
            }
            for m in out.states {
                if let Some(&j) = self.index_of.get(&m.to) {
                    self.next_states[j].push(m);
                }
            }
            for r in out.requests {
                if let Some(&j) = self.index_of.get(&r.to) {
                    self.next_requests[j].push(r);
                }
            }
        }
        std::mem::swap(&mut self.inbox_states, &mut self.next_states);
        std::mem::swap(&mut self.inbox_requests, &mut self.next_requests);
        self.next_states.iter_mut().for_each(Vec::clear);
        self.next_requests.iter_mut().for_each(Vec::clear);
        self.pending_fix = fix_now;

        let truth = self.world.states();
        for (i, agent) in self
            .agents
            .iter()
            .enumerate()
            .filter(|(i, _)| self.alive[*i])
        {
            self.collector.record_agent(
                i,
                agent.trust(),
                &agent.estimate(),
                &truth[i],
                agent.asked().len(),
                agent.sent_to().len(),
            );
            self.collector.record_traffic(
                i,
                agent.stats(),
                agent.asked().len(),
                agent.sent_to().len(),
            );
        }
        for (last, alive) in self.last_command_tick.iter_mut().zip(&self.alive) {
            if *alive {
                *last = Some(tick);
            }
        }
        world::apply_command_watchdog(tick, &self.last_command_tick, &mut self.commands);
        let report = self.world.step(&self.commands);
        self.collector.record_truth(self.world.states());
        self.collector.record_step(
            &report.new_contacts,
            self.world.pair_distance_min(&self.honest),
            self.world.states(),
        );

        if let Some(truth) = truth_before {
            self.snapshot = Some(TickSnapshot {
                tick,
                time_s: tick as f64 * self.scenario.dt,
                truth,
                agents: self
                    .agents
                    .iter()
                    .zip(&self.alive)
                    .map(|(a, alive)| alive.then(|| a.snapshot(tick)))
                    .collect(),
                events: self.events[events_before..].to_vec(),
                contacts: report.new_contacts.clone(),
            });
        }
        if let Some(t) = self.trace.as_mut() {
            t.trust
                .push(self.agents.iter().map(|a| a.trust().to_vec()).collect());
            t.asked
                .push(self.agents.iter().map(|a| a.asked().to_vec()).collect());
            t.truth.push(self.world.states().to_vec());
            t.estimates
                .push(self.agents.iter().map(|a| a.estimate()).collect());
        }
        self.tick += 1;
    }

    pub fn finish(self) -> SimResult {
        let mut messages = Messages::default();
        for (a, retired) in self.agents.iter().zip(&self.retired) {
            messages.add(a.stats());
            messages.add(&retired.counters());
        }
        let mut summary = self.collector.finish(
            self.options.run_id.clone(),
            "sim",
            &self.scenario,
            messages,
            self.started.elapsed().as_secs_f64(),
        );
        summary.events = self.events;
        summary.rejoin_ticks = self.rejoin_ticks;
        SimResult {
            summary,
            trace: self.trace,
        }
    }
}

/// Runs `scenario` to the end; `progress` is called after every tick with
/// (ticks done, ticks in all).
pub fn run(
    scenario: &Scenario,
    options: SimOptions,
    mut progress: impl FnMut(u64, u64),
) -> SimResult {
    let ticks = scenario.ticks();
    let mut sim = Sim::new(scenario, options);
    while sim.tick() < ticks {
        sim.step();
        progress(sim.tick(), ticks);
    }
    sim.finish()
}
