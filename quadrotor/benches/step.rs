//! Cost of one model step (RK4, 4 model evaluations) and of one controller
//! step (estimator, three loops, Newton–Raphson rotor-speed inversion), and
//! of one sample stored into an adaptive RBF network.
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

criterion_group!(benches, steps, rbf_store);
criterion_main!(benches);
