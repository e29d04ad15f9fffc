//! An honest agent's step with and without a flooding neighbour (issue 11:
//! "flood: no honest robot slowed, its tick time unchanged within noise").
//!
//! A 20-robot grid (robust trust and every scaling addition on, as by
//! default) runs in memory: the world's physics and sensors, a perfect
//! camera fix for the robot whose LED is lit, every message delivered the
//! next tick. Only the step of robot 4, next to robot 3, is timed; in
//! `flooder` robot 3 sends its state and a request to every robot in radio
//! reach every tick (`flood`), in `honest` it does not. The swarm restarts
//! every [`EPISODE`] ticks so both variants time the same phases of the run.
//!
//! `cargo bench -p agent --bench flood`

use agent::node::{Agent, AgentConfig, AgentInput};
use criterion::{Criterion, criterion_group, criterion_main};
use std::time::{Duration, Instant};
use swarm_common::scenario::{Misbehaviour, MisbehaviourMode, Scenario};
use swarm_common::{Command, Fix, FixCandidate, PeerState, Request};
use world::World;

/// Ticks of one run of the swarm before it starts over (30 s).
const EPISODE: u64 = 600;
/// Ticks run before timing starts in each episode (the links settle).
const WARM_UP: u64 = 40;
/// The robot that floods (in `flooder`) and the honest one timed.
const FLOODER: u32 = 3;
const TIMED: u32 = 4;

struct Swarm {
    scenario: Scenario,
    world: World,
    agents: Vec<Agent>,
    states: Vec<Vec<PeerState>>,
    requests: Vec<Vec<Request>>,
    fix: Option<Fix>,
    commands: Vec<Command>,
}

impl Swarm {
    fn new(scenario: &Scenario) -> Self {
        let agents: Vec<Agent> = scenario
            .agent_ids()
            .into_iter()
            .map(|id| Agent::new(AgentConfig::from_scenario(scenario, id).expect("in the grid")))
            .collect();
        let n = agents.len();
        Self {
            scenario: scenario.clone(),
            world: World::new(scenario),
            agents,
            states: vec![Vec::new(); n],
            requests: vec![Vec::new(); n],
            fix: None,
            commands: vec![Command::STOP; n],
        }
    }

    /// One tick of everyone; returns how long robot `timed` (index) took.
    fn tick(&mut self, timed: usize) -> Duration {
        let tick = self.world.tick();
        let sensors = self.world.sensors();
        let n = self.agents.len();
        let (mut states, mut requests) = (vec![Vec::new(); n], vec![Vec::new(); n]);
        let mut took = Duration::ZERO;
        let ids = self.scenario.agent_ids();
        for (i, agent) in self.agents.iter_mut().enumerate() {
            // The senders' order, as every driver delivers them.
            self.states[i].sort_by_key(|m| m.from);
            self.requests[i].sort_by_key(|r| r.from);
            let fix = self.fix.filter(|f| f.robot == ids[i]);
            let input = AgentInput {
                tick,
                sensors: sensors[i],
                fix,
                states: &self.states[i],
                requests: &self.requests[i],
            };
            let started = Instant::now();
            let out = agent.step(&input);
            if i == timed {
                took = started.elapsed();
            }
            self.commands[i] = out.command;
            for m in out.states {
                if let Some(j) = ids.iter().position(|&id| id == m.to) {
                    states[j].push(m);
                }
            }
            for r in out.requests {
                if let Some(j) = ids.iter().position(|&id| id == r.to) {
                    requests[j].push(r);
                }
            }
        }
        // This tick's LED, seen perfectly: the fix reaches its robot next tick.
        let lit = (tick as usize) % n;
        let s = self.world.states()[lit];
        let candidate = FixCandidate {
            x: s.x,
            y: s.y,
            quality: 200.0,
        };
        self.fix = Fix::new(tick, ids[lit], &[candidate]);
        self.states = states;
        self.requests = requests;
        self.world.step(&self.commands);
        took
    }
}

fn scenario(flooder: bool) -> Scenario {
    let mut s = Scenario::grid(20, 1).expect("grid scenario");
    if flooder {
        s.misbehaving = vec![Misbehaviour::new(FLOODER, MisbehaviourMode::Flood, 0.0)];
    }
    s
}

fn flood(c: &mut Criterion) {
    let mut group = c.benchmark_group("honest_step_next_to");
    for (name, flooder) in [("honest", false), ("flooder", true)] {
        let scenario = scenario(flooder);
        let timed = scenario.index_of(TIMED).expect("in the grid");
        let mut swarm = Swarm::new(&scenario);
        let mut ticks = 0u64;
        group.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                let mut timed_ticks = 0;
                while timed_ticks < iters {
                    if ticks == EPISODE {
                        swarm = Swarm::new(&scenario);
                        ticks = 0;
                    }
                    let took = swarm.tick(timed);
                    ticks += 1;
                    if ticks > WARM_UP {
                        total += took;
                        timed_ticks += 1;
                    }
                }
                total
            })
        });
        // What reached the timed robot: the flood's messages are refused
        // by validation (more inputs claimed than d_max allows).
        let stats = swarm.agents[timed].stats();
        eprintln!(
            "{name}: robot {TIMED} received {} states, rejected {} invalid, dropped {} unsolicited",
            stats.states_received, stats.rejected_invalid, stats.dropped_unsolicited
        );
    }
    group.finish();
}

criterion_group!(benches, flood);
criterion_main!(benches);
