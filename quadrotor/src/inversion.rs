//! Dynamic inversion of the model (ch. 3.3), the three steps of eq (60):
//! 1. accelerations and yaw → body thrust F_z and attitude q (eqs 61–68);
//! 2. angular accelerations and V̇_z → rotor speeds Ω, by Newton–Raphson on
//!    the model itself with a perturbation Jacobian (eqs 69–75);
//! 3. rotor accelerations → motor voltages (eqs 76–80).

use crate::model::{Environment, Quadrotor, State};
use crate::params::SPIN;
use nalgebra::{Matrix4, UnitQuaternion, Vector3, Vector4};
use std::f64::consts::PI;

/// Step 1's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustAndAttitude {
    /// Body z force F_z (N), negative: the rotors push up.
    pub force_z: f64,
    pub attitude: UnitQuaternion<f64>,
}

/// Step 1 (eqs 63–68): the attitude with heading `yaw` whose body z axis is
/// parallel to the required specific force, and that force's size, for the
/// NED acceleration `accel` (m/s²). The ω_b × V_b term is ignored as in the
/// thesis; (63) gives |F_z|, the sign here is the body-axis one.
pub fn thrust_and_attitude(
    accel: &Vector3<f64>,
    yaw: f64,
    mass: f64,
    gravity: f64,
) -> ThrustAndAttitude {
    let specific = Vector3::new(accel.x, accel.y, accel.z - gravity);
    let yaw_rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    // (65): the tilt axis is horizontal, perpendicular to the force.
    let axis = Vector3::new(0.0, 0.0, -1.0).cross(&specific);
    let horizontal = accel.x.hypot(accel.y);
    let tilt = horizontal.atan2(-specific.z);
    let tilt_rotation = match nalgebra::Unit::try_new(axis, 1e-12) {
        Some(axis) => UnitQuaternion::from_axis_angle(&axis, tilt),
        // Straight up or down: the horizontal axis is arbitrary, so is x.
        None => UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt),
    };
    ThrustAndAttitude {
        force_z: -mass * specific.norm(),
        attitude: tilt_rotation * yaw_rotation,
    }
}

/// Why step 2 gave up.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InversionError {
    /// The perturbation Jacobian of eq (74) cannot be inverted, e.g. with the
    /// rotors in the vortex ring state or stopped.
    #[error(
        "rotor-speed Jacobian is singular at Newton iteration {iteration} (Ω = {rotor_speed:?})"
    )]
    SingularJacobian {
        iteration: usize,
        rotor_speed: [f64; 4],
    },
}

/// What step 2 is asked for: body angular accelerations and the body z
/// acceleration V̇_z, gravity included (0 in hover).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorSpeedTarget {
    pub body_rate_derivative: Vector3<f64>,
    pub velocity_z_derivative: f64,
}

/// Step 2's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorSpeedSolution {
    pub rotor_speed: Vector4<f64>,
    /// Norm of the remaining error in (ω̇, V̇_z); large when the target
    /// needs a rotor beyond its no-load speed (it is held there).
    pub residual: f64,
    pub iterations: usize,
}

/// Newton–Raphson settings for step 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NewtonOptions {
    pub max_iterations: usize,
    /// Stop when the acceleration error's norm is below this.
    pub tolerance: f64,
    /// Perturbation of each Ω for the Jacobian (rad/s).
    pub perturbation: f64,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self {
            max_iterations: 8,
            tolerance: 1e-9,
            perturbation: 1e-2,
        }
    }
}

fn accelerations(
    model: &Quadrotor,
    state: &State,
    rotor_speed: &Vector4<f64>,
    env: &Environment,
) -> Vector4<f64> {
    let acc = model.rigid_body_accelerations(state, rotor_speed, None, env);
    Vector4::new(
        acc.body_rate.x,
        acc.body_rate.y,
        acc.body_rate.z,
        acc.velocity.z,
    )
}

/// Starting point of step 2 (eqs 69–71): hover inflow, B_T = 1, ε = 0, the
/// thrust shared equally, solved for Ω from the thrust quadratic of (43).
pub fn hover_start(model: &Quadrotor, state: &State, velocity_z_derivative: f64) -> f64 {
    let p = &model.params;
    let r = &p.rotor;
    let gravity_z = state
        .attitude
        .inverse_transform_vector(&Vector3::new(0.0, 0.0, p.gravity))
        .z;
    let force_z = ((velocity_z_derivative - gravity_z) * p.mass / 4.0).min(0.0);
    let thrust = -force_z;
    let area = PI * r.radius * r.radius;
    let wash = (thrust / (2.0 * p.air_density * area)).sqrt();
    let k = r.blades * r.chord / (PI * r.radius) * r.lift_slope / 2.0;
    // T = ρA·k·[(θ0/3 + θT/4)·V_T² − ½·w·V_T], V_T = ΩR.
    let a = p.air_density * area * k * (r.pitch_root / 3.0 + r.twist / 4.0);
    let b = p.air_density * area * k * 0.5 * wash;
    let tip_speed = (b + (b * b + 4.0 * a * thrust).sqrt()) / (2.0 * a);
    tip_speed / r.radius
}

/// Step 2 (eqs 74–75): rotor speeds that give `target` in `state`, all
/// other states held. `start` is the first guess (the previous solution,
/// or [`hover_start`] on every rotor).
pub fn rotor_speeds(
    model: &Quadrotor,
    state: &State,
    target: &RotorSpeedTarget,
    env: &Environment,
    start: &Vector4<f64>,
    options: &NewtonOptions,
) -> Result<RotorSpeedSolution, InversionError> {
    let wanted = Vector4::new(
        target.body_rate_derivative.x,
        target.body_rate_derivative.y,
        target.body_rate_derivative.z,
        target.velocity_z_derivative,
    );
    // No reversing, and no faster than the motors turn unloaded on the
    // full battery.
    let limit = model.params.motor.speed_constant * model.params.motor.max_voltage;
    let clamp = |w: f64| w.clamp(0.0, limit);
    let mut omega = start.map(clamp);
    let mut error = accelerations(model, state, &omega, env) - wanted;
    let mut iterations = 0;
    while iterations < options.max_iterations && error.norm() > options.tolerance {
        let mut jacobian = Matrix4::zeros();
        for j in 0..4 {
            let mut plus = omega;
            let mut minus = omega;
            plus[j] += options.perturbation;
            minus[j] -= options.perturbation;
            let column = (accelerations(model, state, &plus, env)
                - accelerations(model, state, &minus, env))
                / (2.0 * options.perturbation);
            jacobian.set_column(j, &column);
        }
        let step = jacobian
            .lu()
            .solve(&error)
            .filter(|s| s.iter().all(|x| x.is_finite()))
            .ok_or(InversionError::SingularJacobian {
                iteration: iterations,
                rotor_speed: omega.into(),
            })?;
        omega = (omega - step).map(clamp);
        error = accelerations(model, state, &omega, env) - wanted;
        iterations += 1;
    }
    Ok(RotorSpeedSolution {
        rotor_speed: omega,
        residual: error.norm(),
        iterations,
    })
}

/// Step 3 (eqs 76–80): motor voltages that give the rotor accelerations
/// `rotor_acceleration` in `state`.
///
/// Eq (80) needs ω̇_z, which itself depends on the motor torques through
/// their reaction on the frame; the two are linear in the torques, so they
/// are solved together here instead of taking ω̇_z as given. The voltages
/// are not saturated: the round trip through the model is exact inside the
/// battery range, and the caller decides what to do outside it.
pub fn motor_voltages(
    model: &Quadrotor,
    state: &State,
    rotor_acceleration: &Vector4<f64>,
    env: &Environment,
) -> Vector4<f64> {
    let p = &model.params;
    let inertia = p.rotor.inertia;
    let free =
        model.rigid_body_accelerations(state, &state.rotor_speed, Some(&Vector4::zeros()), env);
    // ω̇_z = free + j·(−Σ s_i τ_mot,i).
    let j = model.inertia_inverse()[(2, 2)];
    let spin = Vector4::from(SPIN);
    let reaction_sum = (spin.dot(&free.rotor_torque)
        + inertia * spin.dot(rotor_acceleration)
        + 4.0 * inertia * free.body_rate.z)
        / (1.0 + 4.0 * inertia * j);
    let yaw_acceleration = free.body_rate.z - j * reaction_sum;
    let m = &p.motor;
    Vector4::from_fn(|i, _| {
        let torque =
            free.rotor_torque[i] + inertia * (rotor_acceleration[i] + SPIN[i] * yaw_acceleration);
        m.resistance / m.torque_constant * torque + state.rotor_speed[i] / m.speed_constant
    })
}

/// Rotor speeds and voltages that hold `state` in hover (zero angular and
/// z accelerations, steady rotors): the trim the tests start from.
pub fn hover_trim(
    model: &Quadrotor,
    state: &State,
    env: &Environment,
) -> Result<(Vector4<f64>, Vector4<f64>), InversionError> {
    let start = Vector4::repeat(hover_start(model, state, 0.0));
    let target = RotorSpeedTarget {
        body_rate_derivative: Vector3::zeros(),
        velocity_z_derivative: 0.0,
    };
    let solution = rotor_speeds(
        model,
        state,
        &target,
        env,
        &start,
        &NewtonOptions::default(),
    )?;
    let mut trimmed = *state;
    trimmed.rotor_speed = solution.rotor_speed;
    let voltages = motor_voltages(model, &trimmed, &Vector4::zeros(), env);
    Ok((solution.rotor_speed, voltages))
}
