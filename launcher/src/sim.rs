//! `swarm sim`: the in-process reference run. All agents, the world and the
//! localizer in one process, with exactly the message semantics of the
//! multi-process system (DESIGN.md "Timing"):
//!
//! 1. the world produces every robot's sensor packet for tick k and frame k
//!    (LED of robot `k mod N` lit);
//! 2. the localizer computes the fix from frame k, delivered at k + 1;
//! 3. every agent steps with its sensors, the fix from frame k − 1 and the
//!    messages sent to it at k − 1 (sorted by sender id);
//! 4. the world applies the commands over [k, k + 1).
//!
//! The agents' steps of one tick read only what was sent before the tick,
//! so they run on [`SimOptions::threads`] threads (with the camera frame and
//! the localizer on one of them); what they send is then delivered, and
//! their answers given to the world, in agent order, so the run does not
//! depend on the thread count.

use crate::summary::Summary;
use agent::checkpoint::Checkpoint;
use agent::node::{Agent, AgentConfig};
use agent::runner::{AgentRunner, Stepped};
use camera_localizer::Localizer;
use swarm_common::camera::Camera;
use swarm_common::scenario::{EventKind, ProcessKind, Scenario, Target};
use swarm_common::snapshot::{FrameView, TickSnapshot};
use swarm_common::{Fix, RobotState, SensorPacket};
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
    /// Threads for the agents' steps; 0: one per available core.
    pub threads: usize,
}

/// Agents handed to a thread at a time: small enough to even out the
/// threads' shares, large enough that taking one costs nothing.
const AGENTS_PER_TAKE: usize = 8;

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
    /// Whether the scenario restarts an agent: only then is a checkpoint
    /// ever read, and taking them costs O(N²) per agent.
    keeps_checkpoints: bool,
    trace: Option<Trace>,
    snapshot: Option<TickSnapshot>,
    /// This tick's steps, by agent index (kept to reuse the slots).
    stepped: Vec<Option<Stepped>>,
    /// Who is alive this tick (a copy the agents' threads read).
    alive: Vec<bool>,
    threads: usize,
    /// The last step's sensor packets and the fixes its agents took (for
    /// the recording's sensor channels).
    sensors: Vec<SensorPacket>,
    fixes_taken: Vec<Fix>,
    /// The fix delivered at the end of the last step, taken at this one.
    fix_delivered: Option<Fix>,
}

impl Sim {
    pub fn new(scenario: &Scenario, options: SimOptions) -> Self {
        let camera = Camera::new(scenario.camera.clone(), scenario.arena.center());
        let mut host = SwarmHost::new(scenario);
        host.recycle_reports();
        let runners = host
            .ids()
            .iter()
            .map(|&id| {
                let config =
                    AgentConfig::from_scenario(scenario, id).expect("id from the scenario");
                AgentRunner::new(Agent::new(config), &options.run_id)
            })
            .collect();
        let runners_len = host.ids().len();
        Self {
            localizer: Localizer::new(camera),
            frame: vec![
                0u8;
                scenario.camera.width_px as usize * scenario.camera.height_px as usize
            ],
            checkpoints: vec![None; host.ids().len()],
            keeps_checkpoints: scenario
                .events
                .iter()
                .any(|e| e.kind == EventKind::Restart && matches!(e.id, Target::Agent(_))),
            runners,
            host,
            trace: options.trace.then(Trace::default),
            snapshot: None,
            stepped: (0..runners_len).map(|_| None).collect(),
            alive: Vec::new(),
            sensors: Vec::new(),
            fixes_taken: Vec::new(),
            fix_delivered: None,
            threads: match options.threads {
                0 => std::thread::available_parallelism().map_or(1, usize::from),
                n => n,
            },
            options,
            started: std::time::Instant::now(),
        }
    }

    pub fn tick(&self) -> u64 {
        self.host.tick()
    }

    /// What the last step gave its agents: every robot's sensor packet, the
    /// fixes taken, and who was alive (for [`Recorder::record_sensors`]).
    ///
    /// [`Recorder::record_sensors`]: swarm_recording::Recorder::record_sensors
    pub fn sensors_given(&self) -> (&[SensorPacket], &[Fix], &[bool]) {
        (&self.sensors, &self.fixes_taken, &self.alive)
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

    /// Renders and locates this tick's frame and steps every live agent
    /// (into `self.stepped`), spread over the threads; returns the fix.
    fn step_agents(&mut self, tick: u64, sensors: &[swarm_common::SensorPacket]) -> Option<Fix> {
        for (i, runner) in self.runners.iter_mut().enumerate() {
            if let Some(report) = self.host.take_recycled(i) {
                runner.recycle(report);
            }
        }
        self.alive.clear();
        self.alive.extend_from_slice(self.host.alive());
        let alive = &self.alive;
        let (host, localizer, frame) = (&mut self.host, &self.localizer, &mut self.frame);
        // This thread's own work beside the agents: the frame, its fix,
        // and the last tick's statistics.
        let mut locate = || {
            let header = host.render_frame(frame);
            // A restarted localizer sees this tick's frame; a killed one has
            // already published the last frame's fix.
            let fix = host
                .localizer_alive()
                .then(|| localizer.locate(&header, frame))
                .flatten();
            host.settle();
            fix
        };
        let step = |(i, (runner, slot)): (usize, (&mut AgentRunner, &mut Option<Stepped>))| {
            // A killed agent neither reads nor sends.
            *slot = alive[i].then(|| runner.step(tick, sensors[i])).flatten();
        };
        let work = self
            .runners
            .iter_mut()
            .zip(self.stepped.iter_mut())
            .enumerate();
        if self.threads <= 1 {
            let fix = locate();
            work.for_each(step);
            return fix;
        }
        let chunks: Vec<_> = work.collect::<Vec<_>>();
        let queue = std::sync::Mutex::new(chunks.into_iter());
        let take = || {
            let mut q = queue.lock().expect("no thread panics holding the queue");
            q.by_ref().take(AGENTS_PER_TAKE).collect::<Vec<_>>()
        };
        let drain = || {
            loop {
                let batch = take();
                if batch.is_empty() {
                    break;
                }
                batch.into_iter().for_each(step);
            }
        };
        std::thread::scope(|s| {
            for _ in 1..self.threads {
                s.spawn(drain);
            }
            let fix = locate();
            drain();
            fix
        })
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
        self.fixes_taken.clear();
        self.fixes_taken.extend(self.fix_delivered.take());
        self.host.keep_fixes_taken(&mut self.fixes_taken);
        let sensors = self.host.sensors();
        let fix = self.step_agents(tick, &sensors);
        self.sensors = sensors;
        for i in 0..self.runners.len() {
            let Some(stepped) = self.stepped[i].take() else {
                continue;
            };
            if self.keeps_checkpoints
                && let Some(cp) = self.runners[i].due_checkpoint()
            {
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
            self.fix_delivered = Some(f);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The agents' steps on several threads give the run one thread gives,
    /// bit for bit (states, trust and messages), with a kill and a restart.
    #[test]
    fn the_thread_count_does_not_change_the_run() {
        let mut scenario = Scenario::grid(30, 3).expect("grid scenario");
        for (kind, at) in [(EventKind::Kill, 0.5), (EventKind::Restart, 1.0)] {
            scenario.events.push(swarm_common::scenario::Event {
                kind,
                at,
                id: Target::Agent(7),
            });
        }
        let run = |threads: usize| {
            let mut sim = Sim::new(
                &scenario,
                SimOptions {
                    threads,
                    ..SimOptions::default()
                },
            );
            for _ in 0..40 {
                sim.step();
            }
            let states: Vec<[u64; 5]> = (sim.world().states().iter())
                .map(|s| [s.x, s.y, s.theta, s.v, s.omega].map(f64::to_bits))
                .collect();
            let trust: Vec<Vec<u64>> = sim
                .agents()
                .map(|a| a.trust().iter().map(|t| t.to_bits()).collect())
                .collect();
            let sent: Vec<u64> = sim.agents().map(|a| a.stats().states_sent).collect();
            (
                states,
                trust,
                sent,
                sim.finish().summary.ground_truth_sha256,
            )
        };
        let one = run(1);
        assert!(one.2.iter().sum::<u64>() > 0, "messages flowed");
        assert_eq!(one, run(2));
        assert_eq!(one, run(3));
    }
}
