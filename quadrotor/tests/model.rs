//! The model against analytic cases: hover equilibrium, free fall, pure yaw
//! torque, and the conservation laws in vacuum.

use nalgebra::{UnitQuaternion, Vector3, Vector4};
use quadrotor::inversion::hover_trim;
use quadrotor::model::{Environment, Quadrotor, State};
use quadrotor::params::{Params, SPIN};

const DT: f64 = 0.002;

fn model() -> Quadrotor {
    Quadrotor::new(Params::f450_class())
}

fn vacuum() -> Quadrotor {
    let mut params = Params::f450_class();
    params.air_density = 0.0;
    Quadrotor::new(params)
}

fn fly(model: &Quadrotor, mut state: State, voltages: Vector4<f64>, seconds: f64) -> State {
    let env = Environment::default();
    for _ in 0..(seconds / DT).round() as usize {
        state = model.step(&state, &voltages, &env, DT);
    }
    state
}

fn trimmed(model: &Quadrotor) -> (State, Vector4<f64>) {
    let mut state = State::at_rest(Vector3::new(0.0, 0.0, -10.0));
    let (speeds, voltages) = hover_trim(model, &state, &Environment::default()).unwrap();
    state.rotor_speed = speeds;
    (state, voltages)
}

#[test]
fn hover_trim_is_an_equilibrium() {
    let model = model();
    let (start, voltages) = trimmed(&model);
    // Plausible numbers for a 1 kg quadrotor on 10 in propellers and 3S.
    for i in 0..4 {
        assert!((start.rotor_speed[i] - start.rotor_speed[0]).abs() < 1e-6);
        assert!((voltages[i] - voltages[0]).abs() < 1e-6);
    }
    assert!(
        (400.0..650.0).contains(&start.rotor_speed[0]),
        "{}",
        start.rotor_speed[0]
    );
    assert!((4.0..8.0).contains(&voltages[0]), "{}", voltages[0]);

    let env = Environment::default();
    let eval = model.evaluate(&start, &voltages, &env);
    assert!(eval.derivative.norm() < 1e-8, "{:?}", eval.derivative);
    let end = fly(&model, start, voltages, 5.0);
    assert!(
        (end.position - start.position).norm() < 1e-6,
        "{:?}",
        end.position
    );
    assert!(end.body_rate.norm() < 1e-9);
    assert!((end.rotor_speed - start.rotor_speed).norm() < 1e-6);
}

#[test]
fn free_fall_in_vacuum_is_a_parabola_whatever_the_tumbling() {
    let model = vacuum();
    let mut start = State::at_rest(Vector3::new(1.0, 2.0, -100.0));
    start.attitude = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
    start.body_rate = Vector3::new(1.0, -2.0, 0.5);
    let v0 = Vector3::new(3.0, -1.0, -4.0);
    start.velocity_body = start.attitude.inverse_transform_vector(&v0);
    let t = 2.0;
    let end = fly(&model, start, Vector4::zeros(), t);
    let g = Vector3::new(0.0, 0.0, 9.81);
    let expected = start.position + v0 * t + g * (0.5 * t * t);
    assert!(
        (end.position - expected).norm() < 1e-8,
        "{:?} vs {expected:?}",
        end.position
    );
    assert!((end.velocity_ned() - (v0 + g * t)).norm() < 1e-8);
}

#[test]
fn free_fall_in_air_approaches_terminal_velocity() {
    let model = model();
    let end = fly(
        &model,
        State::at_rest(Vector3::zeros()),
        Vector4::zeros(),
        20.0,
    );
    let p = &model.params;
    // m g = ½ ρ C_D A v².
    let terminal = (2.0 * p.mass * p.gravity / (p.air_density * p.fuselage_drag_area)).sqrt();
    assert!(
        (end.velocity_ned().z - terminal).abs() / terminal < 0.02,
        "{}",
        end.velocity_ned().z
    );
}

#[test]
fn differential_voltage_is_a_pure_yaw_torque() {
    let model = model();
    let (start, trim) = trimmed(&model);
    let delta = 0.3;
    // More voltage on the rotors turning about +z (1 and 3), less on 2 and 4.
    let voltages = trim + Vector4::new(delta, -delta, delta, -delta);
    let eval = model.evaluate(&start, &voltages, &Environment::default());
    let p = &model.params;
    // The motor torque step reacts on the frame: I_zz ω̇_z = −Σ s_i Δτ_i.
    let reaction = 4.0 * delta * p.motor.torque_constant / p.motor.resistance;
    let expected = -reaction / p.inertia[(2, 2)];
    assert!((eval.body_rate_derivative().z - expected).abs() < 1e-9 * expected.abs());
    assert!(eval.body_rate_derivative().xy().norm() < 1e-12);

    let end = fly(&model, start, voltages, 1.0);
    assert!(end.body_rate.z < -0.5, "yaws about −z: {}", end.body_rate.z);
    assert!(end.body_rate.xy().norm() < 1e-9);
    // Still level: the body z axis still points down.
    let down = end.attitude.transform_vector(&Vector3::z());
    assert!((down - Vector3::z()).norm() < 1e-9);
    assert!(end.position.xy().norm() < 1e-9);
}

#[test]
fn vacuum_conserves_angular_momentum_while_the_motors_work() {
    let model = vacuum();
    let mut start = State::at_rest(Vector3::zeros());
    start.body_rate = Vector3::new(0.7, -0.4, 1.1);
    start.rotor_speed = Vector4::new(300.0, 500.0, 200.0, 450.0);
    start.attitude = UnitQuaternion::from_euler_angles(0.2, 0.1, -0.5);
    let before = model.angular_momentum_ned(&start);
    let end = fly(&model, start, Vector4::new(9.0, 2.0, 6.0, 0.5), 3.0);
    let after = model.angular_momentum_ned(&end);
    assert!(
        (after - before).norm() < 1e-9 * before.norm(),
        "{before:?} → {after:?}"
    );
    // The motors did change the rotor speeds, so momentum moved around.
    assert!((end.rotor_speed - start.rotor_speed).norm() > 100.0);
}

#[test]
fn torque_free_tumbling_conserves_energy_and_momentum() {
    let mut params = Params::f450_class();
    params.air_density = 0.0;
    // An asymmetric body so that the tumbling is not trivial.
    params.inertia =
        nalgebra::Matrix3::new(0.010, 0.001, 0.0, 0.001, 0.014, 0.002, 0.0, 0.002, 0.020);
    // Unpowered motors brake their rotors through the back-EMF into the
    // windings; without that coupling the rotors free-wheel and no energy
    // leaves the system.
    params.motor.torque_constant = 0.0;
    let model = Quadrotor::new(params);
    let energy = |s: &State| {
        let rotors: f64 = (0..4)
            .map(|i| {
                0.5 * model.params.rotor.inertia
                    * (SPIN[i] * s.rotor_speed[i] + s.body_rate.z).powi(2)
            })
            .sum();
        model.rigid_body_energy(s) + rotors
    };
    let mut start = State::at_rest(Vector3::new(0.0, 0.0, -50.0));
    start.body_rate = Vector3::new(3.0, 0.2, -1.5);
    start.velocity_body = Vector3::new(1.0, 2.0, -3.0);
    // Spinning, so that the frame's yaw never drives a rotor backwards
    // relative to the frame (the speed controllers cannot reverse).
    start.rotor_speed = Vector4::repeat(300.0);
    let (e0, l0) = (energy(&start), model.angular_momentum_ned(&start));
    let end = fly(&model, start, Vector4::zeros(), 5.0);
    let (e1, l1) = (energy(&end), model.angular_momentum_ned(&end));
    assert!((e1 - e0).abs() < 1e-9 * e0.abs(), "{e0} → {e1}");
    assert!((l1 - l0).norm() < 1e-9 * l0.norm());
    // It did tumble: the rate in body axes changed direction.
    assert!((end.body_rate - start.body_rate).norm() > 0.1);
}

#[test]
fn snapshot_restored_continues_bit_identically() {
    let model = model();
    let (start, trim) = trimmed(&model);
    let voltages = trim + Vector4::new(0.5, 0.1, -0.2, 0.0);
    let a = fly(&model, start, voltages, 0.5);
    let restored = State::from_vector(&a.to_vector());
    let b = fly(&model, a, voltages, 0.5);
    let c = fly(&model, restored, voltages, 0.5);
    assert_eq!(b.to_vector(), c.to_vector());
}
