//! Issue 10's agent step does not allocate in steady state: the whole
//! `Agent::step_into`, and its pure parts (the safety filter, the local
//! field over a peer grid) and the world's proximity sensing, each counted
//! with a counting allocator once its buffers have been sized.

use agent::field::{LocalField, Migration, PeerGrid, local_field_force_near};
use agent::node::{Agent, AgentConfig, AgentInput, AgentOutput};
use agent::safety::{Bounds, Neighbour, SafetyFilter, SafetyInput, SafetyParams};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use swarm_common::scenario::{Params, Scenario};
use swarm_common::{Command, Fix, FixCandidate, PeerState, Request, RobotState};
use world::host::SwarmHost;
use world::proximity::{ProximityConfig, ProximityScan};

/// Counts this thread's allocations (tests run on parallel threads).
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}

/// A 200-robot grid layout, jiggled per tick so cells and neighbours change.
fn layout(tick: u64) -> Vec<RobotState> {
    let scenario = Scenario::grid(200, 1).expect("grid scenario");
    scenario
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let wobble = 0.2 * ((tick as f64) * 0.3 + i as f64).sin();
            RobotState::at_rest(r.start[0] + wobble, r.start[1] - wobble, r.start[2])
        })
        .collect()
}

#[test]
fn the_counter_sees_an_allocation() {
    let counted = allocations_during(|| drop(std::hint::black_box(vec![0u8; 16])));
    assert_eq!(counted, 1);
}

#[test]
fn proximity_sensing_allocates_nothing_once_sized() {
    let ids: Vec<u32> = (1..=200).collect();
    let mut rngs: Vec<ChaCha8Rng> = (0..200).map(ChaCha8Rng::seed_from_u64).collect();
    let config = ProximityConfig::default();
    let mut scan = ProximityScan::new();
    let frames: Vec<Vec<RobotState>> = (0..50).map(layout).collect();
    for states in &frames {
        scan.sense(&ids, states, &config, &mut rngs);
    }
    let mut detections = 0;
    let counted = allocations_during(|| {
        for states in &frames {
            scan.sense(&ids, states, &config, &mut rngs);
            detections += (0..200).map(|i| scan.detections(i).len()).sum::<usize>();
        }
    });
    assert!(detections > 50 * 200, "{detections}");
    assert_eq!(counted, 0);
}

#[test]
fn the_local_field_over_a_peer_grid_allocates_nothing_once_sized() {
    let params = Params::default();
    let local = LocalField::default();
    let mut grid = PeerGrid::new();
    let frames: Vec<Vec<[f64; 2]>> = (0..50)
        .map(|t| layout(t).iter().map(|s| [s.x, s.y]).collect())
        .collect();
    let trust = vec![0.5; 200];
    let mut total = [0.0, 0.0];
    for positions in &frames {
        grid.rebuild(positions, local.reach(&params));
    }
    let counted = allocations_during(|| {
        for positions in &frames {
            grid.rebuild(positions, local.reach(&params));
            for p in 0..200 {
                let f = local_field_force_near(
                    &params,
                    &local,
                    &grid,
                    p,
                    positions,
                    &trust,
                    None,
                    Some(Migration {
                        waypoint: [5.0, 5.0],
                        leader: positions[0],
                    }),
                );
                total = [total[0] + f[0].abs(), total[1] + f[1].abs()];
            }
        }
    });
    assert!(total[0] > 0.0 && total[1] > 0.0);
    assert_eq!(counted, 0);
}

#[test]
fn the_safety_filter_allocates_nothing_once_sized() {
    let params = SafetyParams {
        enabled: true,
        ..SafetyParams::default()
    };
    let crowd: Vec<Neighbour> = (0..8)
        .map(|k| {
            let a = f64::from(k) * 0.8;
            Neighbour {
                offset: [0.22 * a.cos(), 0.22 * a.sin()],
                velocity: [0.05, -0.02],
                motion: [0.05, -0.02],
                trusted: k % 2 == 0,
                cooperative: k % 2 == 0,
            }
        })
        .collect();
    let walls = Some(Bounds {
        x_min: 0.08,
        x_max: 2.92,
        y_min: 0.08,
        y_max: 2.17,
    });
    let mut filter = SafetyFilter::new();
    let run = |filter: &mut SafetyFilter| {
        let mut interventions = 0;
        for k in 0..100u32 {
            let nominal = Command {
                v_ref: 0.29 * (f64::from(k) * 0.1).cos(),
                omega_ref: 2.0 * (f64::from(k) * 0.07).sin(),
            };
            let out = filter.filter(
                &params,
                &SafetyInput {
                    nominal,
                    previous: Command::STOP,
                    pose: [0.3, 1.0, f64::from(k) * 0.06],
                    neighbours: &crowd[..(k % 9) as usize],
                    walls,
                    dt: 0.05,
                },
            );
            interventions += usize::from(out.intervened);
        }
        interventions
    };
    run(&mut filter);
    let mut interventions = 0;
    let counted = allocations_during(|| interventions = run(&mut filter));
    assert!(interventions > 50, "{interventions}");
    assert_eq!(counted, 0);
}

/// A whole agent step: `Agent::step_into` on a 50-robot grid driven by the
/// world's host (its sensors, proximity and radio reach), a camera fix for
/// the lit robot from the truth, and every message delivered (copied, as a
/// transport does). Only the agents' steps are counted, after a warm-up in
/// which their buffers are sized; with every peer predicted (the default)
/// and with the prediction bounded by the reach.
#[test]
fn the_agent_step_allocates_nothing_in_steady_state() {
    for predict_out_of_reach in [true, false] {
        let mut scenario = Scenario::grid(50, 3).expect("grid scenario");
        scenario.scaling.predict_out_of_reach = predict_out_of_reach;
        let (counted, messages, moved) = steady_state_allocations(&scenario, 200, 200);
        let what = format!("predict_out_of_reach {predict_out_of_reach}");
        // The swarm talked and moved while counted.
        assert!(messages > 200 * 50, "{what}: {messages} messages");
        assert!(moved > 0.3, "{what}: the leader moved {moved} m");
        assert_eq!(counted, 0, "{what}: allocations in 200 ticks of 50 agents");
    }
}

/// Runs `scenario` for `warm_up` + `counted_ticks` ticks; returns the
/// allocations of the agents' steps over the last `counted_ticks`, the
/// messages they sent then, and how far the leader moved.
fn steady_state_allocations(
    scenario: &Scenario,
    warm_up: u64,
    counted_ticks: u64,
) -> (u64, usize, f64) {
    let mut host = SwarmHost::new(scenario);
    let ids = host.ids().to_vec();
    let n = ids.len();
    let mut agents: Vec<Agent> = ids
        .iter()
        .map(|&id| Agent::new(AgentConfig::from_scenario(scenario, id).expect("its id")))
        .collect();
    let mut outputs = vec![AgentOutput::default(); n];
    let mut states: Vec<Vec<PeerState>> = vec![Vec::new(); n];
    let mut requests: Vec<Vec<Request>> = vec![Vec::new(); n];
    let (mut counted, mut messages) = (0, 0);
    let mut fix = None;
    for _ in 0..warm_up + counted_ticks {
        host.begin_tick();
        let tick = host.tick();
        let sensors = host.sensors();
        for (i, agent) in agents.iter_mut().enumerate() {
            let input = AgentInput {
                tick,
                sensors: sensors[i],
                fix: fix.filter(|f: &Fix| f.robot == ids[i]),
                states: &states[i],
                requests: &requests[i],
            };
            let during = allocations_during(|| agent.step_into(&input, &mut outputs[i]));
            if tick >= warm_up {
                counted += during;
                messages += outputs[i].states.len() + outputs[i].requests.len();
            }
        }
        // This tick's frame: the lit robot's fix arrives with the next tick.
        let lit = host.lit();
        let at = host.world().states()[host.index_of(lit).expect("a robot")];
        let spot = FixCandidate {
            x: at.x,
            y: at.y,
            quality: 100.0,
        };
        fix = Fix::new(tick, lit, &[spot]);
        states.iter_mut().for_each(Vec::clear);
        requests.iter_mut().for_each(Vec::clear);
        for (i, out) in outputs.iter().enumerate() {
            for m in &out.states {
                states[host.index_of(m.to).expect("a robot")].push(m.clone());
            }
            for r in &out.requests {
                requests[host.index_of(r.to).expect("a robot")].push(*r);
            }
            host.answer(i, out.command, agents[i].snapshot(tick));
        }
        // In sender-id order, as the runner gives them.
        states.iter_mut().for_each(|s| s.sort_by_key(|m| m.from));
        requests.iter_mut().for_each(|r| r.sort_by_key(|m| m.from));
        host.end_tick(false);
    }
    let [x, y, _] = scenario.robots[0].start;
    let moved = host.world().states()[0].distance_to(&RobotState::at_rest(x, y, 0.0));
    (counted, messages, moved)
}
