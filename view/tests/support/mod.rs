//! A synthetic five-robot run for the tests: robots circle the arena centre,
//! robot 1 misbehaves (every agent distrusts it), robot 5 is killed at tick
//! 30 and restarted at tick 60, and every agent's estimate of every other
//! robot is 5 cm off so ghosts are visible.

#![allow(dead_code)] // Each test file uses a different part.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use swarm_common::RobotState;
use swarm_common::results::{AgentCounters, EventKind, EventRecord};
use swarm_common::robot_type::RobotKind;
use swarm_common::scenario::{Misbehaviour, MisbehaviourMode, RobotSpec, Scenario, Target};
use swarm_common::snapshot::{AgentSnapshot, RunInfo, TickSnapshot};
use swarm_view::ViewServer;

pub const ROBOTS: usize = 5;
pub const MISBEHAVING: u32 = 1;
pub const KILLED: u32 = 5;
pub const KILL_TICK: u64 = 30;
pub const RESTART_TICK: u64 = 60;
/// Every agent's trust in the misbehaving robot.
pub const DISTRUST: f64 = -0.8;

pub fn info() -> RunInfo {
    let scenario = Scenario {
        name: "view-test".into(),
        robots: (1..=ROBOTS as u32)
            .map(|id| RobotSpec {
                id,
                kind: RobotKind::ALL[id as usize % 3],
                start: [0.0, 0.0, 0.0],
            })
            .collect(),
        misbehaving: vec![Misbehaviour::new(
            MISBEHAVING,
            MisbehaviourMode::ForcedPath,
            0.0,
        )],
        ..Scenario::default()
    };
    RunInfo::new(
        "view-test-run",
        swarm_common::snapshot::RunMode::Sim,
        &scenario,
    )
}

fn pose(robot: usize, tick: u64) -> RobotState {
    let phase = robot as f64 * std::f64::consts::TAU / ROBOTS as f64 + tick as f64 * 0.01;
    RobotState {
        x: 1.5 + 0.7 * phase.cos(),
        y: 1.125 + 0.7 * phase.sin(),
        theta: phase + std::f64::consts::FRAC_PI_2,
        v: 0.1,
        omega: 0.14,
    }
}

pub fn snapshot(tick: u64) -> TickSnapshot {
    let truth: Vec<RobotState> = (0..ROBOTS).map(|i| pose(i, tick)).collect();
    let ids: Vec<u32> = (1..=ROBOTS as u32).collect();
    let agents = ids
        .iter()
        .enumerate()
        .map(|(i, &id)| {
            let dead = id == KILLED && (KILL_TICK..RESTART_TICK).contains(&tick);
            (!dead).then(|| AgentSnapshot {
                mode: (id == MISBEHAVING).then(|| "forced-path".to_string()),
                estimate: truth[i],
                hops: i as u32,
                trust: ids
                    .iter()
                    .map(|&j| {
                        if j == MISBEHAVING && j != id {
                            DISTRUST
                        } else {
                            1.0
                        }
                    })
                    .collect(),
                predictability: vec![0.6; ROBOTS],
                peer_estimates: truth
                    .iter()
                    .enumerate()
                    .map(|(j, s)| {
                        if j == i {
                            *s
                        } else {
                            RobotState {
                                x: s.x + 0.05,
                                ..*s
                            }
                        }
                    })
                    .collect(),
                asked: vec![ids[(i + 1) % ROBOTS]],
                sent_to: vec![ids[(i + 2) % ROBOTS]],
                counters: AgentCounters::default(),
            })
        })
        .collect();
    let events = match tick {
        KILL_TICK => vec![EventRecord::new(
            tick,
            EventKind::Kill,
            Target::Agent(KILLED),
        )],
        RESTART_TICK => vec![EventRecord::new(
            tick,
            EventKind::Restart,
            Target::Agent(KILLED),
        )],
        _ => vec![],
    };
    TickSnapshot {
        tick,
        time_s: tick as f64 * 0.05,
        truth,
        agents,
        events,
        contacts: vec![],
    }
}

/// Publishes ticks 0, 1, 2, ... at `hz` until dropped.
pub struct Publisher {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<u64>>,
}

impl Publisher {
    pub fn start(server: Arc<ViewServer>, hz: f64) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = Arc::clone(&stop);
            thread::spawn(move || {
                let period = Duration::from_secs_f64(1.0 / hz);
                let start = Instant::now();
                let mut tick = 0;
                while !stop.load(Ordering::SeqCst) {
                    server.publish(&snapshot(tick));
                    tick += 1;
                    let due = start + period.mul_f64(tick as f64);
                    thread::sleep(due.saturating_duration_since(Instant::now()));
                }
                tick
            })
        };
        Self {
            stop,
            thread: Some(thread),
        }
    }

    /// Stops publishing; returns how many ticks were published.
    pub fn stop(mut self) -> u64 {
        self.halt()
    }

    fn halt(&mut self) -> u64 {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.take().map_or(0, |t| t.join().unwrap())
    }
}

impl Drop for Publisher {
    fn drop(&mut self) {
        self.halt();
    }
}
