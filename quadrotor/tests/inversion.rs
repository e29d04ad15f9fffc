//! The three inversion steps of ch. 3.3 as round trips through the forward
//! model.

use nalgebra::{UnitQuaternion, Vector3, Vector4};
use quadrotor::inversion::{
    InversionError, NewtonOptions, RotorSpeedTarget, hover_start, motor_voltages, rotor_speeds,
    thrust_and_attitude,
};
use quadrotor::model::{Environment, Quadrotor, State};
use quadrotor::params::Params;

fn model() -> Quadrotor {
    Quadrotor::new(Params::f450_class())
}

/// A state away from hover: tilted, yawed, moving, rotating, in wind.
fn manoeuvring() -> (State, Environment) {
    let mut state = State::at_rest(Vector3::new(3.0, -2.0, -8.0));
    state.attitude = UnitQuaternion::from_euler_angles(0.15, -0.1, 2.0);
    state.body_rate = Vector3::new(0.3, -0.2, 0.4);
    state.velocity_body = Vector3::new(2.0, -1.0, 0.3);
    state.rotor_speed = Vector4::new(520.0, 480.0, 540.0, 500.0);
    let env = Environment {
        wind_ned: Vector3::new(3.0, 4.0, 0.0),
    };
    (state, env)
}

#[test]
fn step1_attitude_and_thrust_produce_the_acceleration_and_the_yaw() {
    let g = 9.81;
    for (accel, yaw) in [
        (Vector3::new(0.0, 0.0, 0.0), 0.0),
        (Vector3::new(2.0, -1.0, 0.5), 1.2),
        (Vector3::new(-3.0, 4.0, -2.0), -2.5),
        (Vector3::new(0.0, 0.0, 3.0), 0.7),
    ] {
        let out = thrust_and_attitude(&accel, yaw, 1.0, g);
        assert!(out.force_z < 0.0);
        // Forward eq (61): F_z along body z plus gravity is the acceleration.
        let produced = out
            .attitude
            .transform_vector(&Vector3::new(0.0, 0.0, out.force_z))
            + Vector3::new(0.0, 0.0, g);
        assert!(
            (produced - accel).norm() < 1e-12,
            "{produced:?} vs {accel:?}"
        );
        // The heading: the body x axis's horizontal direction. Removing the
        // tilt (q_α) leaves exactly the yaw rotation of (64).
        let body_z = out.attitude.transform_vector(&Vector3::z());
        let tilt = UnitQuaternion::rotation_between(&Vector3::z(), &body_z)
            .unwrap_or_else(UnitQuaternion::identity);
        let remaining = tilt.inverse() * out.attitude;
        let (roll, pitch, heading) = remaining.euler_angles();
        assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12);
        assert!((heading - yaw).abs() < 1e-12, "{heading} vs {yaw}");
    }
}

#[test]
fn step2_rotor_speeds_produce_the_requested_accelerations() {
    let model = model();
    let (state, env) = manoeuvring();
    let target = RotorSpeedTarget {
        body_rate_derivative: Vector3::new(1.5, -2.0, 0.8),
        velocity_z_derivative: -0.7,
    };
    let start = Vector4::repeat(hover_start(&model, &state, target.velocity_z_derivative));
    let solution = rotor_speeds(
        &model,
        &state,
        &target,
        &env,
        &start,
        &NewtonOptions::default(),
    )
    .unwrap();
    assert!(
        solution.iterations <= 6,
        "{} iterations",
        solution.iterations
    );
    // Forward: steady rotors at these speeds give the target.
    let acc = model.rigid_body_accelerations(&state, &solution.rotor_speed, None, &env);
    assert!((acc.body_rate - target.body_rate_derivative).norm() < 1e-8);
    assert!((acc.velocity.z - target.velocity_z_derivative).abs() < 1e-8);
    // The rotors differ: the target is not a hover.
    assert!(solution.rotor_speed.max() - solution.rotor_speed.min() > 10.0);
}

#[test]
fn step2_hover_start_is_near_the_hover_solution() {
    let model = model();
    let state = State::at_rest(Vector3::zeros());
    let start = hover_start(&model, &state, 0.0);
    let target = RotorSpeedTarget {
        body_rate_derivative: Vector3::zeros(),
        velocity_z_derivative: 0.0,
    };
    let solution = rotor_speeds(
        &model,
        &state,
        &target,
        &Environment::default(),
        &Vector4::repeat(start),
        &NewtonOptions::default(),
    )
    .unwrap();
    // The simplified start (B_T = 1, ε = 0) is within 10 % of the trim.
    assert!(
        (start - solution.rotor_speed[0]).abs() < 0.1 * start,
        "{start} vs {:?}",
        solution.rotor_speed
    );
}

#[test]
fn step2_refuses_a_downward_push_it_cannot_make() {
    let model = model();
    let (state, env) = manoeuvring();
    // Falling faster than gravity needs the rotors to push down: Newton
    // drives them to zero speed, where the Jacobian vanishes.
    let target = RotorSpeedTarget {
        body_rate_derivative: Vector3::zeros(),
        velocity_z_derivative: 30.0,
    };
    let start = Vector4::repeat(hover_start(&model, &state, 0.0));
    let result = rotor_speeds(
        &model,
        &state,
        &target,
        &env,
        &start,
        &NewtonOptions::default(),
    );
    assert!(
        matches!(result, Err(InversionError::SingularJacobian { .. })),
        "{result:?}"
    );
}

#[test]
fn step2_holds_the_rotors_below_their_no_load_speed() {
    let model = model();
    let (state, env) = manoeuvring();
    // Climbing at 10 g is beyond the motors: the best effort is reported
    // with its residual, at the speed limit.
    let target = RotorSpeedTarget {
        body_rate_derivative: Vector3::zeros(),
        velocity_z_derivative: -100.0,
    };
    let start = Vector4::repeat(hover_start(&model, &state, 0.0));
    let solution = rotor_speeds(
        &model,
        &state,
        &target,
        &env,
        &start,
        &NewtonOptions::default(),
    )
    .unwrap();
    let limit = model.params.motor.speed_constant * model.params.motor.max_voltage;
    assert!(solution.residual > 1.0, "{}", solution.residual);
    assert!(
        solution.rotor_speed.iter().all(|w| *w <= limit + 1e-9),
        "{:?}",
        solution.rotor_speed
    );
}

#[test]
fn step3_voltages_produce_the_requested_rotor_accelerations() {
    let model = model();
    let (state, env) = manoeuvring();
    let wanted = Vector4::new(300.0, -150.0, 50.0, 0.0);
    let voltages = motor_voltages(&model, &state, &wanted, &env);
    assert!(
        voltages
            .iter()
            .all(|v| (0.0..=model.params.motor.max_voltage).contains(v)),
        "{voltages:?}"
    );
    let eval = model.evaluate(&state, &voltages, &env);
    assert!(
        (eval.rotor_acceleration() - wanted).norm() < 1e-8,
        "{:?}",
        eval.rotor_acceleration()
    );
}

#[test]
fn three_steps_chained_fly_the_requested_acceleration() {
    // Step 1 → attitude; with the vehicle in that attitude step 2 → Ω;
    // with the rotors there step 3 → voltages; the model then gives the
    // NED acceleration asked for (ω × V aside, so at rest).
    let model = model();
    let env = Environment::default();
    let accel = Vector3::new(1.0, -0.5, -0.3);
    let step1 = thrust_and_attitude(&accel, 0.4, model.params.mass, model.params.gravity);
    let mut state = State::at_rest(Vector3::zeros());
    state.attitude = step1.attitude;
    let wanted_vz = step1.force_z / model.params.mass
        + state
            .attitude
            .inverse_transform_vector(&Vector3::new(0.0, 0.0, 9.81))
            .z;
    let target = RotorSpeedTarget {
        body_rate_derivative: Vector3::zeros(),
        velocity_z_derivative: wanted_vz,
    };
    let start = Vector4::repeat(hover_start(&model, &state, wanted_vz));
    state.rotor_speed = rotor_speeds(
        &model,
        &state,
        &target,
        &env,
        &start,
        &NewtonOptions::default(),
    )
    .unwrap()
    .rotor_speed;
    let voltages = motor_voltages(&model, &state, &Vector4::zeros(), &env);
    let eval = model.evaluate(&state, &voltages, &env);
    let accel_ned = state.attitude.transform_vector(&eval.velocity_derivative());
    assert!((accel_ned - accel).norm() < 1e-8, "{accel_ned:?}");
    assert!(eval.body_rate_derivative().norm() < 1e-8);
    assert!(eval.rotor_acceleration().norm() < 1e-6);
}
