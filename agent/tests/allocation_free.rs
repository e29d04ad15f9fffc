//! The pure parts of issue 10 do not allocate in steady state: the safety
//! filter, the local field over a peer grid, and proximity sensing, each
//! counted with a counting allocator once its buffers have been sized.

use agent::field::{LocalField, PeerGrid, local_field_force_near};
use agent::safety::{Bounds, Neighbour, SafetyFilter, SafetyInput, SafetyParams};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use swarm_common::scenario::{Params, Scenario};
use swarm_common::{Command, RobotState};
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
                    Some([5.0, 5.0]),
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
