//! The 17-state quadrotor model of ch. 3.2 (eqs 14–58) and its fixed-step
//! RK4 integration.
//!
//! Frames: NED inertial axes, body axes x forward, y right, z down. The
//! attitude quaternion q turns body vectors into NED ones, r_e = q ⊗ r_b ⊗ q*
//! (eq 16), which is nalgebra's `UnitQuaternion::transform_vector`.
//!
//! Deviations from the printed equations, each for physical consistency:
//! - eq (35) writes Ω_a = Ω − ω_za, but (26) and (55) make odd rotors turn
//!   about +z, whose speed relative to the air is Ω + ω_z; that is used.
//! - the gyroscopic term of (55) is −ω × h with the rotor's whole spin-axis
//!   angular momentum h = I_r(sΩ + ω_z)ẑ, which makes the total angular
//!   momentum exactly conserved in vacuum (a test checks it).
//! - the hub velocity includes ω × R_ROT-CG.

use crate::params::{Params, SPIN};
use crate::rotor::{RotorLoads, rotor_loads};
use nalgebra::{Matrix3, Quaternion, SVector, UnitQuaternion, Vector3, Vector4};

/// The 17 states of eq (14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// ω_b, body angular velocity (rad/s).
    pub body_rate: Vector3<f64>,
    /// q, body-to-NED attitude.
    pub attitude: UnitQuaternion<f64>,
    /// V_b, velocity in body axes (m/s).
    pub velocity_body: Vector3<f64>,
    /// P_e, NED position (m).
    pub position: Vector3<f64>,
    /// Ω, rotor speeds relative to the body (rad/s), always ≥ 0.
    pub rotor_speed: Vector4<f64>,
}

/// A state as one vector, the form RK4 adds and scales.
pub type StateVector = SVector<f64, 17>;

impl State {
    /// At rest, level, facing north, at `position`, rotors stopped.
    pub fn at_rest(position: Vector3<f64>) -> Self {
        Self {
            body_rate: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            velocity_body: Vector3::zeros(),
            position,
            rotor_speed: Vector4::zeros(),
        }
    }

    /// Velocity in NED axes.
    pub fn velocity_ned(&self) -> Vector3<f64> {
        self.attitude.transform_vector(&self.velocity_body)
    }

    pub fn to_vector(&self) -> StateVector {
        let q = self.attitude.quaternion();
        let mut x = StateVector::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&self.body_rate);
        x.fixed_rows_mut::<4>(3)
            .copy_from(&Vector4::new(q.w, q.i, q.j, q.k));
        x.fixed_rows_mut::<3>(7).copy_from(&self.velocity_body);
        x.fixed_rows_mut::<3>(10).copy_from(&self.position);
        x.fixed_rows_mut::<4>(13).copy_from(&self.rotor_speed);
        x
    }

    /// The quaternion is renormalised: RK4 does not keep its norm.
    pub fn from_vector(x: &StateVector) -> Self {
        Self {
            body_rate: x.fixed_rows::<3>(0).into(),
            attitude: UnitQuaternion::from_quaternion(Quaternion::new(x[3], x[4], x[5], x[6])),
            velocity_body: x.fixed_rows::<3>(7).into(),
            position: x.fixed_rows::<3>(10).into(),
            rotor_speed: x.fixed_rows::<4>(13).into(),
        }
    }
}

/// What the environment adds to the inputs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Environment {
    /// Velocity of the air mass, NED (m/s).
    pub wind_ned: Vector3<f64>,
}

/// Time derivative of the state plus the quantities sensors and the
/// inversion need, from one evaluation of the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    pub derivative: StateVector,
    /// Total non-gravitational force over mass, body axes: what an ideal
    /// accelerometer at the centre of mass reads (m/s²).
    pub specific_force: Vector3<f64>,
    /// Total moment about the centre of mass, body axes (N m).
    pub moment: Vector3<f64>,
    /// Motor torques τ_mot (N m).
    pub motor_torque: Vector4<f64>,
    /// Rotor aerodynamic torques τ_rot (N m).
    pub rotor_torque: Vector4<f64>,
}

impl Evaluation {
    pub fn body_rate_derivative(&self) -> Vector3<f64> {
        self.derivative.fixed_rows::<3>(0).into()
    }

    pub fn velocity_derivative(&self) -> Vector3<f64> {
        self.derivative.fixed_rows::<3>(7).into()
    }

    pub fn rotor_acceleration(&self) -> Vector4<f64> {
        self.derivative.fixed_rows::<4>(13).into()
    }
}

/// The model: parameters plus what is precomputed from them.
#[derive(Debug, Clone)]
pub struct Quadrotor {
    pub params: Params,
    inertia_inverse: Matrix3<f64>,
}

impl Quadrotor {
    pub fn new(params: Params) -> Self {
        let inertia_inverse = params.inertia_inverse();
        Self {
            params,
            inertia_inverse,
        }
    }

    pub fn inertia_inverse(&self) -> &Matrix3<f64> {
        &self.inertia_inverse
    }

    /// Motor torque (eq 25) of a motor at `voltage` turning at `speed`.
    pub fn motor_torque(&self, voltage: f64, speed: f64) -> f64 {
        let m = &self.params.motor;
        m.torque_constant / m.resistance * voltage
            - m.torque_constant / (m.speed_constant * m.resistance) * speed
    }

    /// Voltages the speed controllers can apply: 0 to the battery voltage.
    pub fn saturate(&self, voltages: &Vector4<f64>) -> Vector4<f64> {
        voltages.map(|v| v.clamp(0.0, self.params.motor.max_voltage))
    }

    /// Loads of every rotor in `state` with `rotor_speed` in place of the
    /// state's (the inversion varies only these).
    pub fn rotor_loads(
        &self,
        state: &State,
        rotor_speed: &Vector4<f64>,
        env: &Environment,
    ) -> [RotorLoads; 4] {
        let wind_body = state.attitude.inverse_transform_vector(&env.wind_ned);
        let omega = &state.body_rate;
        std::array::from_fn(|i| {
            let r = &self.params.rotor_positions[i];
            let hub = state.velocity_body + omega.cross(r) - wind_body;
            let speed_air = (rotor_speed[i] + SPIN[i] * omega.z).max(0.0);
            rotor_loads(&self.params, SPIN[i], &hub, speed_air)
        })
    }

    /// Body angular and linear accelerations for `rotor_speed` and the
    /// motor torques (eqs 18, 20, 22, 23, 55): everything but the rotor
    /// speed dynamics. `None` for the motor torques means each motor just
    /// balances its rotor's drag (steady rotor speeds), the f_ω of eq (60).
    pub fn rigid_body_accelerations(
        &self,
        state: &State,
        rotor_speed: &Vector4<f64>,
        motor_torque: Option<&Vector4<f64>>,
        env: &Environment,
    ) -> RigidBodyAccelerations {
        let p = &self.params;
        let loads = self.rotor_loads(state, rotor_speed, env);
        let omega = state.body_rate;
        let mut force = Vector3::zeros();
        let mut moment = Vector3::zeros();
        for (i, load) in loads.iter().enumerate() {
            let spin = SPIN[i];
            force += load.force;
            moment += p.rotor_positions[i].cross(&load.force) + load.moment;
            // Reaction of the motor on the frame.
            moment.z -= spin * motor_torque.map_or(load.torque, |t| t[i]);
            let spin_momentum = p.rotor.inertia * (spin * rotor_speed[i] + omega.z);
            moment -= omega.cross(&(Vector3::z() * spin_momentum));
        }
        let wind_body = state.attitude.inverse_transform_vector(&env.wind_ned);
        let airspeed = state.velocity_body - wind_body;
        force -= 0.5 * p.air_density * p.fuselage_drag_area * airspeed.norm() * airspeed;

        let gravity_body = state
            .attitude
            .inverse_transform_vector(&Vector3::new(0.0, 0.0, p.gravity));
        let body_rate = self.inertia_inverse * (moment - omega.cross(&(p.inertia * omega)));
        let specific_force = force / p.mass;
        let velocity = specific_force + gravity_body - omega.cross(&state.velocity_body);
        RigidBodyAccelerations {
            body_rate,
            velocity,
            specific_force,
            moment,
            rotor_torque: Vector4::from_fn(|i, _| loads[i].torque),
        }
    }

    /// The full model ẋ = f(x, u) (eq 73), inputs the four motor voltages.
    pub fn evaluate(
        &self,
        state: &State,
        voltages: &Vector4<f64>,
        env: &Environment,
    ) -> Evaluation {
        let voltages = self.saturate(voltages);
        let motor_torque =
            Vector4::from_fn(|i, _| self.motor_torque(voltages[i], state.rotor_speed[i]));
        let acc =
            self.rigid_body_accelerations(state, &state.rotor_speed, Some(&motor_torque), env);
        let q = state.attitude.quaternion();
        let omega = &state.body_rate;
        // Eq (19): q̇ = ½ q ⊗ (0, ω).
        let q_dot = q * Quaternion::new(0.0, omega.x, omega.y, omega.z) * 0.5;
        let position = state.attitude.transform_vector(&state.velocity_body);
        // Eq (26), with the rotor's own inertia carrying the frame's yaw.
        let inertia = self.params.rotor.inertia;
        let rotor = Vector4::from_fn(|i, _| {
            (motor_torque[i] - acc.rotor_torque[i]) / inertia - SPIN[i] * acc.body_rate.z
        });

        let mut derivative = StateVector::zeros();
        derivative.fixed_rows_mut::<3>(0).copy_from(&acc.body_rate);
        derivative
            .fixed_rows_mut::<4>(3)
            .copy_from(&Vector4::new(q_dot.w, q_dot.i, q_dot.j, q_dot.k));
        derivative.fixed_rows_mut::<3>(7).copy_from(&acc.velocity);
        derivative.fixed_rows_mut::<3>(10).copy_from(&position);
        derivative.fixed_rows_mut::<4>(13).copy_from(&rotor);
        Evaluation {
            derivative,
            specific_force: acc.specific_force,
            moment: acc.moment,
            motor_torque,
            rotor_torque: acc.rotor_torque,
        }
    }

    /// One classic fourth-order Runge–Kutta step of `dt` seconds with the
    /// voltages held (zero-order hold, as the sampled system of ch. 5.2).
    pub fn step(
        &self,
        state: &State,
        voltages: &Vector4<f64>,
        env: &Environment,
        dt: f64,
    ) -> State {
        let x = state.to_vector();
        let f = |x: &StateVector| {
            // Every stage sees a renormalised quaternion (from_vector).
            self.evaluate(&State::from_vector(x), voltages, env)
                .derivative
        };
        let k1 = f(&x);
        let k2 = f(&(x + k1 * (dt / 2.0)));
        let k3 = f(&(x + k2 * (dt / 2.0)));
        let k4 = f(&(x + k3 * dt));
        let mut next = State::from_vector(&(x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0)));
        next.rotor_speed = next.rotor_speed.map(|w| w.max(0.0));
        next
    }

    /// Total angular momentum about the centre of mass, NED axes: the body's
    /// plus the rotors' spin.
    pub fn angular_momentum_ned(&self, state: &State) -> Vector3<f64> {
        let p = &self.params;
        let mut body = p.inertia * state.body_rate;
        for (spin, speed) in SPIN.iter().zip(state.rotor_speed.iter()) {
            body.z += p.rotor.inertia * (spin * speed + state.body_rate.z);
        }
        state.attitude.transform_vector(&body)
    }

    /// Kinetic plus potential energy of the rigid body (J), potential zero
    /// at D = 0, rotor spin excluded.
    pub fn rigid_body_energy(&self, state: &State) -> f64 {
        let p = &self.params;
        0.5 * p.mass * state.velocity_body.norm_squared()
            + 0.5 * state.body_rate.dot(&(p.inertia * state.body_rate))
            - p.mass * p.gravity * state.position.z
    }
}

/// Output of [`Quadrotor::rigid_body_accelerations`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBodyAccelerations {
    /// ω̇_b (rad/s²).
    pub body_rate: Vector3<f64>,
    /// V̇_b (m/s²).
    pub velocity: Vector3<f64>,
    pub specific_force: Vector3<f64>,
    pub moment: Vector3<f64>,
    pub rotor_torque: Vector4<f64>,
}
