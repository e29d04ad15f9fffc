//! Cost of one model step (RK4, 4 model evaluations) and of one controller
//! step (estimator, three loops, Newton–Raphson rotor-speed inversion), and
//! of one sample stored into an adaptive RBF network, and of one ADP
//! update (critic backup, policy search, actor store).
//!
//! `cargo bench -p quadrotor --bench step`

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use quadrotor::controller::{FlightController, Gains, Reference};
use quadrotor::inversion::hover_trim;
use quadrotor::model::{Environment, Quadrotor, State};
use quadrotor::params::Params;
use quadrotor::sensors::{SensorNoise, Sensors};
use std::hint::black_box;

fn steps(c: &mut Criterion) {
    let model = Quadrotor::new(Params::f450_class());
    let env = Environment {
        wind_ned: Vector3::new(5.0, 5.0, 0.0),
    };
    let mut state = State::at_rest(Vector3::new(0.0, 0.0, -5.0));
    let (speeds, voltages) = hover_trim(&model, &state, &env).expect("hover trim");
    state.rotor_speed = speeds;
    c.bench_function("model_step_rk4", |b| {
        b.iter(|| model.step(black_box(&state), black_box(&voltages), &env, 0.002))
    });

    let mut controller =
        FlightController::new(model.clone(), Gains::default(), state.attitude, speeds);
    let mut sensors = Sensors::new(SensorNoise::typical(), 1);
    let specific_force = model.evaluate(&state, &voltages, &env).specific_force;
    let reference = Reference::hold(Vector3::new(0.0, 0.0, -5.0), 0.0);
    c.bench_function("controller_step", |b| {
        b.iter(|| {
            let readings = sensors.read(black_box(&state), &specific_force);
            controller.step(&readings, &reference, 0.02)
        })
    });
}

/// One sample stored into a 2-input network with a few dozen neurons, the
/// primitive of every actor and critic update of ch. 5 (eqs 171, 173).
fn rbf_store(c: &mut Criterion) {
    use nalgebra::{Matrix1x2, Vector1, Vector2};
    use quadrotor::rbf::{RbfConfig, RbfNetwork};
    let config = RbfConfig {
        input_min: Vector2::new(-5.0, -1.0),
        input_max: Vector2::new(5.0, 1.0),
        new_width: Vector2::new(0.5, f64::INFINITY),
        tolerance: 0.05,
        coverage: 0.6,
        capacity: 64,
        max_age: 1e9,
    };
    let mut net = RbfNetwork::<2, 1>::linear(config, Vector1::zeros(), Matrix1x2::new(1.5, 2.0));
    for k in 0..2000 {
        let t = k as f64 * 0.02;
        let x = Vector2::new(4.0 * (0.1 * t).sin(), (0.7 * t).cos());
        net.store(&x, &Vector1::new(x.x.sin()), 0.3, t);
    }
    let x = Vector2::new(1.3, 0.2);
    c.bench_function("rbf_store", |b| {
        b.iter(|| net.store(black_box(&x), &Vector1::new(0.9), 0.3, 50.0))
    });
}

/// One ADP update of one axis (ch. 5.4): critic backup (eq 171), the
/// ∂Q/∂u search (eq 172, 3 Newton steps of 3 Q evaluations) and the actor
/// store (eq 173), on networks grown by a few hundred updates first.
fn adp_update(c: &mut Criterion) {
    use nalgebra::Vector2;
    use quadrotor::controller::PolicySearch;
    let search = PolicySearch::default();
    let mut learner = search.axis_learner(Vector2::new(-1.44, -2.2));
    for k in 0..600 {
        let t = k as f64 * 0.1;
        let z = Vector2::new(0.4 * (0.3 * t).sin(), 0.3 * (0.3 * t).cos());
        learner.update(&z, 0.0, t);
    }
    let z = Vector2::new(0.1, -0.05);
    let mut t = 60.0;
    c.bench_function("adp_update", |b| {
        b.iter(|| {
            t += 0.1;
            learner.update(black_box(&z), 0.0, t)
        })
    });
}

criterion_group!(benches, steps, rbf_store, adp_update);
criterion_main!(benches);
