//! The model step and the controller step (with its adapting actor)
//! allocate nothing in steady
//! state. A binary of its own because it installs a counting global
//! allocator; counts are per thread so the test harness's own threads do
//! not interfere.

use nalgebra::Vector3;
use quadrotor::controller::{Adaptation, FlightController, Gains, PolicySearch, Reference};
use quadrotor::inversion::hover_trim;
use quadrotor::model::{Environment, Quadrotor, State};
use quadrotor::params::Params;
use quadrotor::sensors::{SensorNoise, Sensors};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn model_and_controller_steps_do_not_allocate() {
    let model = Quadrotor::new(Params::f450_class());
    let env = Environment {
        wind_ned: Vector3::new(5.0, 5.0, 0.0),
    };
    let mut state = State::at_rest(Vector3::new(0.0, 0.0, -5.0));
    let (speeds, mut voltages) = hover_trim(&model, &state, &Environment::default()).unwrap();
    state.rotor_speed = speeds;
    let mut controller =
        FlightController::new(model.clone(), Gains::default(), state.attitude, speeds)
            .with_adaptation(Adaptation::default())
            .with_policy_search(PolicySearch::default(), 0.02);
    let mut sensors = Sensors::new(SensorNoise::typical(), 7);
    let reference = Reference::hold(Vector3::new(1.0, -1.0, -6.0), 0.3);
    let mut run = |periods: usize| {
        for _ in 0..periods {
            let specific_force = model.evaluate(&state, &voltages, &env).specific_force;
            let readings = sensors.read(&state, &specific_force);
            voltages = controller.step(&readings, &reference, 0.02).voltages;
            for _ in 0..10 {
                state = model.step(&state, &voltages, &env, 0.002);
            }
        }
    };
    run(10);
    // The counter does count this thread's allocations.
    let probe = allocations();
    drop(std::hint::black_box(Box::new(1_u64)));
    assert_eq!(allocations(), probe + 1);
    let before = allocations();
    run(200);
    assert_eq!(allocations() - before, 0);
    // And it was flying towards the reference, not stuck.
    assert!((state.position - Vector3::new(0.0, 0.0, -5.0)).norm() > 0.5);
    assert!(
        controller.neurons_added_removed().0 > 0,
        "the actor learned"
    );
}

#[test]
fn storing_into_and_pruning_an_rbf_network_does_not_allocate() {
    use nalgebra::{Matrix1x2, Vector1, Vector2};
    use quadrotor::rbf::{RbfConfig, RbfNetwork};
    let config = RbfConfig {
        input_min: Vector2::new(-5.0, -1.0),
        input_max: Vector2::new(5.0, 1.0),
        new_width: Vector2::new(0.5, f64::INFINITY),
        tolerance: 0.05,
        coverage: 0.6,
        capacity: 64,
        max_age: 1.0,
    };
    let mut net = RbfNetwork::<2, 1>::linear(config, Vector1::zeros(), Matrix1x2::new(1.5, 2.0));
    let before = allocations();
    // A constant offset learned over the whole range, then only the
    // negative half visited: the neurons left behind age and, storing what
    // their neighbours store, are pruned.
    for k in 0..4000 {
        let t = k as f64 * 0.02;
        let sweep = if t < 40.0 {
            4.0 * (0.4 * t).sin()
        } else {
            -2.0 + 2.0 * (0.4 * t).sin()
        };
        let x = Vector2::new(sweep, (0.7 * t).cos());
        let pd = 1.5 * x.x + 2.0 * x.y;
        net.store(&x, &Vector1::new(pd + 0.5), 0.3, t);
        net.prune(t);
    }
    assert_eq!(allocations() - before, 0);
    assert!(
        net.added() > 5 && net.removed() > 0,
        "{} added, {} removed",
        net.added(),
        net.removed()
    );
}
