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

use crate::summary::Summary;
use agent::checkpoint::Checkpoint;
use agent::node::{Agent, AgentConfig};
use agent::runner::AgentRunner;
use camera_localizer::Localizer;
use swarm_common::camera::Camera;
use swarm_common::scenario::{EventKind, ProcessKind, Scenario, Target};
use swarm_common::snapshot::{FrameView, TickSnapshot};
use swarm_common::{Fix, RobotState};
use world::World;
use world::host::SwarmHost;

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

/// A swarm in one process, advanced one tick at a time: the same
/// [`SwarmHost`] and [`AgentRunner`]s as the processes of `swarm run`, with
/// messages handed over in memory.
pub struct Sim {
    options: SimOptions,
    started: std::time::Instant,
    host: SwarmHost,
    localizer: Localizer,
    frame: Vec<u8>,
    runners: Vec<AgentRunner>,
    /// Each agent's last checkpoint (what its process would have written).
    checkpoints: Vec<Option<Checkpoint>>,
    trace: Option<Trace>,
    snapshot: Option<TickSnapshot>,
}

impl Sim {
    pub fn new(scenario: &Scenario, options: SimOptions) -> Self {
        let camera = Camera::new(scenario.camera.clone(), scenario.arena.center());
        let host = SwarmHost::new(scenario);
        let runners = host
            .ids()
            .iter()
            .map(|&id| {
                let config =
                    AgentConfig::from_scenario(scenario, id).expect("id from the scenario");
                AgentRunner::new(Agent::new(config), &options.run_id)
            })
            .collect();
        Self {
            localizer: Localizer::new(camera),
            frame: vec![
                0u8;
                scenario.camera.width_px as usize * scenario.camera.height_px as usize
            ],
            checkpoints: vec![None; host.ids().len()],
            runners,
            host,
            trace: options.trace.then(Trace::default),
            snapshot: None,
            options,
            started: std::time::Instant::now(),
        }
    }

    pub fn tick(&self) -> u64 {
        self.host.tick()
    }

    pub fn agents(&self) -> impl ExactSizeIterator<Item = &Agent> {
        self.runners.iter().map(AgentRunner::agent)
    }

    pub fn world(&self) -> &World {
        self.host.world()
    }

    /// The last tick's snapshot (with `SimOptions::snapshots`).
    pub fn snapshot(&self) -> Option<&TickSnapshot> {
        self.snapshot.as_ref()
    }

    /// The camera frame of the last tick.
    pub fn frame(&self) -> FrameView<'_> {
        let scenario = self.host.scenario();
        let ids = self.host.ids();
        let tick = self.tick().saturating_sub(1);
        FrameView {
            tick,
            lit: ids[(tick % ids.len() as u64) as usize],
            width: scenario.camera.width_px,
            height: scenario.camera.height_px,
            pixels: &self.frame,
        }
    }

    /// Carries out this tick's scheduled faults, as the processes' supervisor would.
    fn faults(&mut self) {
        let tick = self.tick();
        for (kind, target) in self.host.scheduled() {
            let done = match (kind, target) {
                (EventKind::Kill, _) => self.host.kill(target),
                (EventKind::Restart, Target::Process(ProcessKind::Localizer)) => {
                    self.host.restart(target)
                }
                (EventKind::Restart, Target::Agent(id)) => {
                    // A new process: it has missed what was sent to it while
                    // it was dead, and the fix of the last frame.
                    let i = self.host.index_of(id).expect("validated event");
                    let config = AgentConfig::from_scenario(self.host.scenario(), id)
                        .expect("validated event");
                    let agent = Agent::restarted(config, self.checkpoints[i].as_ref(), tick);
                    self.runners[i] = AgentRunner::new(agent, &self.options.run_id);
                    self.host.restart(target)
                }
            };
            done.expect("validated event");
        }
    }

    /// Advances the whole swarm by one tick.
    pub fn step(&mut self) {
        let tick = self.tick();
        self.host.begin_tick();
        self.faults();
        let sensors = self.host.sensors();
        let header = self.host.render_frame(&mut self.frame);
        // A restarted localizer sees this tick's frame; a killed one has
        // already published the last frame's fix.
        let fix: Option<Fix> = self
            .host
            .localizer_alive()
            .then(|| self.localizer.locate(&header, &self.frame))
            .flatten();
        for (i, &packet) in sensors.iter().enumerate() {
            if !self.host.is_alive(i) {
                continue; // a killed agent neither reads nor sends
            }
            let Some(stepped) = self.runners[i].step(tick, packet) else {
                continue;
            };
            if let Some(cp) = self.runners[i].due_checkpoint() {
                self.checkpoints[i] = Some(cp);
            }
            for m in stepped.output.states {
                if let Ok(j) = self.host.index_of(m.to)
                    && self.host.is_alive(j)
                {
                    self.runners[j].deliver_state(m);
                }
            }
            for r in stepped.output.requests {
                if let Ok(j) = self.host.index_of(r.to)
                    && self.host.is_alive(j)
                {
                    self.runners[j].deliver_request(r);
                }
            }
            self.host.answer(i, stepped.output.command, stepped.report);
        }
        if let Some(f) = fix
            && let Ok(j) = self.host.index_of(f.robot)
            && self.host.is_alive(j)
        {
            self.runners[j].deliver_fix(f);
        }
        self.snapshot = self.host.end_tick(self.options.snapshots);
        if let Some(t) = self.trace.as_mut() {
            let agents = || self.runners.iter().map(AgentRunner::agent);
            t.trust.push(agents().map(|a| a.trust().to_vec()).collect());
            t.asked.push(agents().map(|a| a.asked().to_vec()).collect());
            t.truth.push(self.host.world().states().to_vec());
            t.estimates.push(agents().map(|a| a.estimate()).collect());
        }
    }

    pub fn finish(self) -> SimResult {
        let wall_time_s = self.started.elapsed().as_secs_f64();
        SimResult {
            summary: self
                .host
                .finish(self.options.run_id.clone(), "sim", wall_time_s),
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
