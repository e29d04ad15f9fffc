//! Cost of one model step.
//!
//! `cargo bench -p quadrotor --bench step`

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use quadrotor::inversion::hover_trim;
use quadrotor::model::{Environment, Quadrotor, State};
use quadrotor::params::Params;
use std::hint::black_box;

fn model_step(c: &mut Criterion) {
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
}

criterion_group!(benches, model_step);
criterion_main!(benches);
