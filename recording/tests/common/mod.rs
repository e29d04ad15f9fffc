//! Synthetic runs for the tests and the bench: deterministic, with every
//! kind of content a recording must carry (dead agents, misbehaviour modes,
//! events on agents and the localizer, contacts, awkward floats).

#![allow(dead_code)]

use swarm_common::results::{AgentCounters, EventKind, EventRecord};
use swarm_common::scenario::{ProcessKind, Scenario, Target};
use swarm_common::snapshot::{AgentSnapshot, RunInfo, TickSnapshot};
use swarm_common::{AgentId, RobotState};

pub fn info(agents: usize) -> RunInfo {
    let scenario = Scenario::grid(agents, 42).expect("grid scenario");
    RunInfo::new("test-run", swarm_common::snapshot::RunMode::Sim, &scenario)
}

fn state(tick: u64, i: usize, salt: f64) -> RobotState {
    let t = tick as f64 * 0.05 + i as f64 + salt;
    RobotState {
        x: 1.0 + 0.7 * t.sin() + salt * 1e-9,
        y: 0.8 + 0.6 * (1.3 * t).cos(),
        theta: (0.4 * t).sin() * 3.1,
        v: if tick == 0 { -0.0 } else { 0.2 * t.cos() },
        omega: if i == 0 {
            5.060427097882861e-21
        } else {
            0.1 * t
        },
    }
}

/// Tick `tick` of a run of `info`: agent 2 (index 1) is dead on ticks 5..8,
/// agent 1 misbehaves, events on ticks 3, 5, 8.
pub fn snapshot(info: &RunInfo, tick: u64) -> TickSnapshot {
    let ids = info.scenario.agent_ids();
    let n = ids.len();
    let truth: Vec<RobotState> = (0..n).map(|i| state(tick, i, 0.0)).collect();
    let agents = (0..n)
        .map(|i| {
            if i == 1 && (5..8).contains(&tick) {
                return None;
            }
            let others: Vec<AgentId> = ids.iter().copied().filter(|&id| id != ids[i]).collect();
            let k = (tick as usize + i) % others.len().max(1);
            Some(AgentSnapshot {
                mode: (i == 0).then(|| "forced-path".to_string()),
                estimate: state(tick, i, 0.01),
                hops: (i as u32 + tick as u32) % 4,
                trust: (0..n)
                    .map(|j| {
                        if i == j {
                            1.0
                        } else {
                            (tick as f64 * 0.1 + j as f64).cos()
                        }
                    })
                    .collect(),
                predictability: (0..n).map(|j| -0.01 * j as f64).collect(),
                peer_estimates: (0..n).map(|j| state(tick, j, 0.02)).collect(),
                asked: others.iter().copied().take(k + 1).collect(),
                sent_to: others.iter().copied().skip(k).take(2).collect(),
                counters: AgentCounters {
                    states_sent: tick * 2,
                    requests_sent: tick + i as u64,
                    fixes_fused: tick / 3,
                    ekf_errors: u64::MAX - tick,
                    ..Default::default()
                },
            })
        })
        .collect();
    let mut events = Vec::new();
    match tick {
        3 => {
            events.push(EventRecord::new(
                tick,
                EventKind::Misbehave,
                Target::Agent(ids[0]),
            ));
            events[0].detail = Some("forced-path".into());
        }
        5 => {
            events.push(EventRecord::new(
                tick,
                EventKind::Kill,
                Target::Agent(ids[1]),
            ));
            events.push(EventRecord::new(
                tick,
                EventKind::Kill,
                Target::Process(ProcessKind::Localizer),
            ));
        }
        8 => events.push(EventRecord::new(
            tick,
            EventKind::Restart,
            Target::Agent(ids[1]),
        )),
        _ => {}
    }
    TickSnapshot {
        tick,
        time_s: tick as f64 * info.scenario.dt,
        truth,
        agents,
        events,
        contacts: if tick % 4 == 1 {
            vec![(ids[0], ids[n - 1])]
        } else {
            vec![]
        },
    }
}

pub fn frame_pixels(tick: u64, width: u32, height: u32) -> Vec<u8> {
    (0..width * height)
        .map(|p| ((p as u64 * 7 + tick * 13) % 251) as u8)
        .collect()
}
