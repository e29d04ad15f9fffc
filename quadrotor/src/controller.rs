//! The structured flight controller of ch. 4 (Figure 32), closed through
//! the three inversion steps of ch. 3.3, one loop per subsystem of Figure
//! 20:
//!
//! 1. translation: a PD (plus altitude integral, ch. 4.6) on the NED
//!    position gives the acceleration to fly; inversion step 1 turns it and
//!    the yaw reference into the desired attitude q_d and F_z, with F_z
//!    divided by K_tilt of the *measured* attitude (eq 138) so that the
//!    vertical force is right while the attitude still converges;
//! 2. attitude: the body-frame tilt and yaw errors (eq 135–137), tilt and
//!    yaw closed independently, give the body angular accelerations;
//!    inversion step 2 turns them and V̇_z into rotor speeds;
//! 3. motors: a proportional loop on the measured rotor speeds gives rotor
//!    accelerations; inversion step 3 turns them into motor voltages.
//!
//! The motor loop treats the yaw pattern of the rotor speeds (1 and 3
//! against 2 and 4) apart. Accelerating the rotors in that pattern reacts
//! on the frame: per rad/s² of rotor acceleration it yaws the frame by
//! I_r/I_zz, per rad/s of steady speed difference only by (∂τ_rot/∂Ω)/I_zz,
//! so a fast rotor loop would turn every yaw correction into a kick many
//! times larger than asked for. With the loop gain of that pattern at
//! (∂τ_rot/∂Ω)/I_r the reaction's zero cancels the loop's pole and the
//! frame's yaw acceleration follows the attitude loop's demand at once.
//!
//! The controller owns a nominal model for the inversions: it does not know
//! the wind or any imbalance.

use crate::attitude::{TiltYawError, body_error};
use crate::critic::{AxisLearner, ErrorModel, LearnerConfig, Utility};
use crate::estimator::AttitudeEstimator;
use crate::inversion::{
    NewtonOptions, RotorSpeedTarget, motor_voltages, rotor_speeds, thrust_and_attitude,
};
use crate::model::{Environment, Quadrotor, State};
use crate::params::SPIN;
use crate::rbf::{RbfConfig, RbfNetwork};
use crate::sensors::Readings;
use nalgebra::{SMatrix, UnitQuaternion, Vector2, Vector3, Vector4};

/// Loop gains, as accelerations per unit error so that they do not depend
/// on mass or inertia.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Horizontal position P (1/s²) and D (1/s).
    pub horizontal_p: f64,
    pub horizontal_d: f64,
    /// Vertical position P, I (1/s³) and D.
    pub vertical_p: f64,
    pub vertical_i: f64,
    pub vertical_d: f64,
    /// K_PH, K_DH of eqs (136–137) over the inertia (1/s², 1/s).
    pub tilt_p: f64,
    pub tilt_d: f64,
    /// K_Pz, K_Dz over the inertia.
    pub yaw_p: f64,
    pub yaw_d: f64,
    /// Rotor speed loop (1/s).
    pub rotor_p: f64,
    /// Largest tilt the translation loop may ask for (rad).
    pub max_tilt: f64,
    /// K_e of the attitude estimator (1/s).
    pub estimator: f64,
}

impl Default for Gains {
    fn default() -> Self {
        // Attitude: ω_n = 8 rad/s, ζ = 0.8, well inside the rotor loop's
        // 25 rad/s and the 50 Hz sampling. Translation: ω_n ≈ 1.2 rad/s,
        // ζ ≈ 0.9, a decade slower than attitude.
        Self {
            horizontal_p: 1.44,
            horizontal_d: 2.2,
            vertical_p: 2.25,
            vertical_i: 0.5,
            vertical_d: 3.0,
            tilt_p: 64.0,
            tilt_d: 12.8,
            yaw_p: 16.0,
            yaw_d: 8.0,
            rotor_p: 25.0,
            max_tilt: 30_f64.to_radians(),
            estimator: 0.5,
        }
    }
}

/// Where the vehicle should be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    pub yaw: f64,
}

impl Reference {
    pub fn hold(position: Vector3<f64>, yaw: f64) -> Self {
        Self {
            position,
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
            yaw,
        }
    }
}

/// What one control step decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Motor voltages, within the battery range.
    pub voltages: Vector4<f64>,
    pub desired_attitude: UnitQuaternion<f64>,
    pub attitude_error: TiltYawError,
    pub rotor_speed_target: Vector4<f64>,
    /// The estimator's attitude the step used.
    pub estimated_attitude: UnitQuaternion<f64>,
}

/// Figure 32's controller.
pub struct FlightController {
    model: Quadrotor,
    gains: Gains,
    estimator: AttitudeEstimator,
    altitude_integral: f64,
    rotor_speed_target: Vector4<f64>,
    newton: NewtonOptions,
    /// Gain of the yaw pattern in the motor loop (1/s), see the module doc.
    yaw_pattern_gain: f64,
    attitude_actor: Option<AttitudeActor>,
    translation_actor: Option<TranslationActor>,
    /// Sum of the sample periods seen: the actor's clock.
    elapsed: f64,
    policy_search: Option<TranslationLearners>,
}

/// The critic-driven translation actors: one [`AxisLearner`] per
/// horizontal axis over that axis's error (position, velocity), replacing
/// the horizontal PD they start as.
#[derive(Debug, Clone)]
struct TranslationLearners {
    north: AxisLearner<2>,
    east: AxisLearner<2>,
    /// Control periods per ADP update, and periods left to the next.
    every: usize,
    countdown: usize,
}

/// Settings of the critic scheme of ch. 5.4 for the translation subsystem
/// (see [`crate::critic`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicySearch {
    /// Period of the ADP updates (s): the critic's slower time scale.
    pub period: f64,
    /// Q diagonal on (position, velocity) error, R, S of eq (153).
    pub error_weight: Vector2<f64>,
    pub change_weight: f64,
    pub deviation_weight: f64,
    /// γ, α, β.
    pub discount: f64,
    pub critic_rate: f64,
    pub actor_rate: f64,
    /// Error range of the actor and critic networks, (m, m/s).
    pub range: Vector2<f64>,
    /// Width of added actor / critic neurons, (m, m/s).
    pub actor_width: Vector2<f64>,
    pub critic_width: Vector2<f64>,
    /// Largest command change per policy update (m/s²).
    pub max_step: f64,
    /// Probing noise on the command (m/s², standard deviation).
    pub exploration: f64,
    pub seed: u64,
}

impl Default for PolicySearch {
    fn default() -> Self {
        Self {
            period: 0.1,
            error_weight: Vector2::new(1.0, 0.25),
            change_weight: 0.5,
            deviation_weight: 0.05,
            discount: 0.95,
            critic_rate: 0.2,
            actor_rate: 0.02,
            range: Vector2::new(2.0, 2.0),
            actor_width: Vector2::new(0.3, 0.3),
            critic_width: Vector2::new(0.25, 0.25),
            max_step: 0.1,
            exploration: 0.05,
            seed: 1,
        }
    }
}

impl PolicySearch {
    /// One axis's learner with the actor starting at the feedback
    /// `gains` · (position error, velocity error).
    pub fn axis_learner(&self, gains: Vector2<f64>) -> AxisLearner<2> {
        AxisLearner::new(self.learner_config(), gains, self.seed)
    }

    fn learner_config(&self) -> LearnerConfig<2> {
        let network = |width: Vector2<f64>, tolerance: f64, capacity: usize| RbfConfig {
            input_min: -self.range,
            input_max: self.range,
            new_width: width,
            tolerance,
            coverage: 0.6,
            capacity,
            max_age: 60.0,
        };
        LearnerConfig {
            utility: Utility {
                error_weight: self.error_weight,
                change_weight: self.change_weight,
                deviation_weight: self.deviation_weight,
            },
            model: ErrorModel::double_integrator(self.period),
            actor: network(self.actor_width, 0.01, 64),
            actor_rate: self.actor_rate,
            critic: network(self.critic_width, 0.005, 128),
            discount: self.discount,
            critic_rate: self.critic_rate,
            max_step: self.max_step,
            exploration: self.exploration,
        }
    }
}

/// The attitude subsystem's adaptive actor (ch. 5.3, 5.7): the PD of eq
/// (135) plus an RBF augmentation over the body-frame tilt error (the
/// parameterization of Figure 40), zero at the start, so the actor starts
/// as the PD. After each period the body angular acceleration the PD asked
/// for is compared with the one the gyros saw, and the augmentation at the
/// previous operating point is moved by the miss: it learns what the
/// nominal inversion gets wrong, e.g. an unmodelled imbalance's moment.
///
/// This is the reference-model half of the thesis's ADP only: there is no
/// critic and no utility-driven policy update here.
#[derive(Debug, Clone)]
struct AttitudeActor {
    network: RbfNetwork<2, 3>,
    rate: f64,
    last: Option<(Vector2<f64>, Vector3<f64>, Vector3<f64>)>,
}

/// The translation subsystem's adaptive actor, the same scheme one level
/// up: the PD's NED acceleration plus an RBF augmentation over the
/// horizontal velocity (the wind's drag depends on it), learning the miss
/// between the acceleration the PD asked for and the one the GPS velocity
/// shows. Its input range is the thesis's "interval allowed for the
/// translation velocities" (ch. 5.10).
#[derive(Debug, Clone)]
struct TranslationActor {
    network: RbfNetwork<2, 3>,
    rate: f64,
    last: Option<(Vector2<f64>, Vector3<f64>, Vector3<f64>)>,
}

/// Settings of the actors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adaptation {
    /// β of eq (173).
    pub rate: f64,
    /// Width of added neurons on the tilt error (rad); infinite on nothing
    /// else because the actor sees only the tilt error.
    pub width: f64,
    /// Tilt error range the actor covers (rad).
    pub range: f64,
    /// β of the translation actor; 0 leaves translation to the PD.
    pub translation_rate: f64,
    /// Width of its added neurons (m/s) and its velocity range (m/s).
    pub translation_width: f64,
    pub translation_range: f64,
}

impl Default for Adaptation {
    fn default() -> Self {
        Self {
            rate: 0.02,
            width: 0.1,
            range: 0.5,
            translation_rate: 0.01,
            translation_width: 0.5,
            translation_range: 1.0,
        }
    }
}

impl FlightController {
    /// `model` is the controller's nominal model; `initial_attitude` and
    /// `rotor_speed` seed the estimator and the Newton iteration.
    pub fn new(
        model: Quadrotor,
        gains: Gains,
        initial_attitude: UnitQuaternion<f64>,
        rotor_speed: Vector4<f64>,
    ) -> Self {
        // ∂τ_rot/∂Ω at the hover speed: τ_rot grows as Ω².
        let hover = State {
            rotor_speed,
            ..State::at_rest(Vector3::zeros())
        };
        let drag = model
            .rigid_body_accelerations(&hover, &rotor_speed, None, &Environment::default())
            .rotor_torque;
        let yaw_pattern_gain =
            2.0 * drag.mean() / rotor_speed.mean().max(1.0) / model.params.rotor.inertia;
        Self {
            yaw_pattern_gain,
            attitude_actor: None,
            translation_actor: None,
            elapsed: 0.0,
            policy_search: None,
            model,
            estimator: AttitudeEstimator::new(initial_attitude, gains.estimator),
            gains,
            altitude_integral: 0.0,
            rotor_speed_target: rotor_speed,
            newton: NewtonOptions {
                max_iterations: 4,
                tolerance: 1e-6,
                ..NewtonOptions::default()
            },
        }
    }

    /// Adapt the attitude actor as configured.
    pub fn with_adaptation(mut self, adaptation: Adaptation) -> Self {
        let config = RbfConfig {
            input_min: Vector2::repeat(-adaptation.range),
            input_max: Vector2::repeat(adaptation.range),
            new_width: Vector2::repeat(adaptation.width),
            // Below the gyro-difference noise at 50 Hz (≈ 0.7 rad/s²).
            tolerance: 0.5,
            coverage: 0.6,
            capacity: 64,
            max_age: 60.0,
        };
        self.attitude_actor = Some(AttitudeActor {
            network: RbfNetwork::linear(config, Vector3::zeros(), SMatrix::zeros()),
            rate: adaptation.rate,
            last: None,
        });
        if adaptation.translation_rate > 0.0 {
            let range = adaptation.translation_range;
            let config = RbfConfig {
                input_min: Vector2::repeat(-range),
                input_max: Vector2::repeat(range),
                new_width: Vector2::repeat(adaptation.translation_width),
                // Below the GPS-velocity-difference noise at 50 Hz.
                tolerance: 0.5,
                coverage: 0.6,
                capacity: 64,
                max_age: 60.0,
            };
            self.translation_actor = Some(TranslationActor {
                network: RbfNetwork::linear(config, Vector3::zeros(), SMatrix::zeros()),
                rate: adaptation.translation_rate,
                last: None,
            });
        }
        self
    }

    /// Fly the horizontal translation with critic-trained actors that start
    /// as the horizontal PD; `dt` is the control period.
    pub fn with_policy_search(mut self, search: PolicySearch, dt: f64) -> Self {
        let gains = Vector2::new(-self.gains.horizontal_p, -self.gains.horizontal_d);
        let every = ((search.period / dt).round() as usize).max(1);
        self.policy_search = Some(TranslationLearners {
            north: search.axis_learner(gains),
            east: AxisLearner::new(
                search.learner_config(),
                gains,
                search.seed ^ 0x9e37_79b9_7f4a_7c15,
            ),
            every,
            countdown: 0,
        });
        self
    }

    /// Mean utility (eq 153) the translation learners collected, summed
    /// over the two axes; `None` without policy search.
    pub fn mean_translation_utility(&self) -> Option<f64> {
        self.policy_search
            .as_ref()
            .map(|l| l.north.mean_cost() + l.east.mean_cost())
    }

    /// The translation actors' outputs at a grid of errors for plots:
    /// `(north, east)` learners, if any.
    pub fn translation_learners(&self) -> Option<(&AxisLearner<2>, &AxisLearner<2>)> {
        self.policy_search.as_ref().map(|l| (&l.north, &l.east))
    }

    /// The attitude actor's augmentation (rad/s²) at a body tilt error
    /// (rad); `None` without adaptation.
    pub fn attitude_actor_output(&self, tilt: &Vector2<f64>) -> Option<Vector3<f64>> {
        self.attitude_actor
            .as_ref()
            .map(|a| a.network.evaluate(tilt))
    }

    /// The translation actor's augmentation (m/s², NED) at a horizontal
    /// velocity (m/s); `None` without it.
    pub fn translation_actor_output(&self, velocity: &Vector2<f64>) -> Option<Vector3<f64>> {
        self.translation_actor
            .as_ref()
            .map(|a| a.network.evaluate(velocity))
    }

    /// Input ranges of the attitude and translation actors.
    pub fn actor_ranges(&self) -> (Option<f64>, Option<f64>) {
        let edge = |n: &RbfNetwork<2, 3>| n.clamp(&Vector2::repeat(f64::INFINITY)).x;
        (
            self.attitude_actor.as_ref().map(|a| edge(&a.network)),
            self.translation_actor.as_ref().map(|a| edge(&a.network)),
        )
    }

    /// Neurons added to and removed from the actors so far.
    pub fn neurons_added_removed(&self) -> (usize, usize) {
        let attitude = self
            .attitude_actor
            .as_ref()
            .map_or((0, 0), |a| (a.network.added(), a.network.removed()));
        let translation = self
            .translation_actor
            .as_ref()
            .map_or((0, 0), |a| (a.network.added(), a.network.removed()));
        let search = self.policy_search.as_ref().map_or((0, 0), |l| {
            let (n, e) = (
                l.north.neurons_added_removed(),
                l.east.neurons_added_removed(),
            );
            (n.0 + e.0, n.1 + e.1)
        });
        (
            attitude.0 + translation.0 + search.0,
            attitude.1 + translation.1 + search.1,
        )
    }

    pub fn attitude_estimate(&self) -> UnitQuaternion<f64> {
        self.estimator.estimate()
    }

    /// One sample period: sensors in, voltages out.
    pub fn step(&mut self, readings: &Readings, reference: &Reference, dt: f64) -> Command {
        let g = &self.gains;
        let p = &self.model.params;
        let attitude = self.estimator.update(
            &readings.gyro,
            &readings.accelerometer,
            &readings.magnetometer,
            dt,
        );

        // Translation loop.
        let position_error = reference.position - readings.position;
        let velocity_error = reference.velocity - readings.velocity_ned;
        self.altitude_integral = (self.altitude_integral + position_error.z * dt).clamp(-8.0, 8.0);
        let mut accel = reference.acceleration
            + Vector3::new(
                g.horizontal_p * position_error.x + g.horizontal_d * velocity_error.x,
                g.horizontal_p * position_error.y + g.horizontal_d * velocity_error.y,
                g.vertical_p * position_error.z
                    + g.vertical_i * self.altitude_integral
                    + g.vertical_d * velocity_error.z,
            );
        if let Some(learners) = &mut self.policy_search {
            // The horizontal feedback is the actors' (they start as the
            // PD above); z = (position, velocity) error per axis.
            let z_north = Vector2::new(-position_error.x, -velocity_error.x);
            let z_east = Vector2::new(-position_error.y, -velocity_error.y);
            let now = self.elapsed + dt;
            let (north, east) = if learners.countdown == 0 {
                learners.countdown = learners.every;
                (
                    learners.north.update(&z_north, 0.0, now),
                    learners.east.update(&z_east, 0.0, now),
                )
            } else {
                (
                    learners.north.command(&z_north),
                    learners.east.command(&z_east),
                )
            };
            learners.countdown -= 1;
            accel.x = reference.acceleration.x + north;
            accel.y = reference.acceleration.y + east;
        }
        if let Some(actor) = &mut self.translation_actor {
            if let Some((input, demanded, velocity)) = actor.last {
                let achieved = (readings.velocity_ned - velocity) / dt;
                let target = actor.network.evaluate(&input) + (demanded - achieved);
                actor
                    .network
                    .store(&input, &target, actor.rate, self.elapsed + dt);
                actor.network.prune(self.elapsed + dt);
            }
            let input = readings.velocity_ned.xy();
            actor.last = Some((input, accel, readings.velocity_ned));
            accel += actor.network.evaluate(&input);
        }
        // Never ask to fall faster than 0.5 g, and lean at most max_tilt.
        accel.z = accel.z.min(0.5 * p.gravity);
        let horizontal_limit = (p.gravity - accel.z) * g.max_tilt.tan();
        let horizontal = accel.xy().norm();
        if horizontal > horizontal_limit {
            let scale = horizontal_limit / horizontal;
            accel.x *= scale;
            accel.y *= scale;
        }
        let step1 = thrust_and_attitude(&accel, reference.yaw, p.mass, p.gravity);

        // Attitude loop: tilt and yaw closed independently (eq 135).
        let error = body_error(&step1.attitude, &attitude);
        let tilt = error.tilt_vector();
        let rate = readings.gyro;
        let mut body_rate_derivative = Vector3::new(
            g.tilt_p * tilt.x - g.tilt_d * rate.x,
            g.tilt_p * tilt.y - g.tilt_d * rate.y,
            g.yaw_p * error.yaw - g.yaw_d * rate.z,
        );
        self.elapsed += dt;
        if let Some(actor) = &mut self.attitude_actor {
            if let Some((input, commanded, gyro)) = actor.last {
                let achieved = (rate - gyro) / dt;
                let target = actor.network.evaluate(&input) + (commanded - achieved);
                actor
                    .network
                    .store(&input, &target, actor.rate, self.elapsed);
                actor.network.prune(self.elapsed);
            }
            // What the PD asked for is what the frame should do; the
            // augmentation is the means, not part of the demand.
            actor.last = Some((tilt, body_rate_derivative, rate));
            body_rate_derivative += actor.network.evaluate(&tilt);
        }
        // Eq (138): the vertical part of F_z along the measured body z.
        let k_tilt = attitude.transform_vector(&Vector3::z()).z.max(0.5);
        let force_z = p.mass * (accel.z - p.gravity) / k_tilt;
        let gravity_z = attitude
            .inverse_transform_vector(&Vector3::new(0.0, 0.0, p.gravity))
            .z;

        let estimated = State {
            body_rate: rate,
            attitude,
            velocity_body: attitude.inverse_transform_vector(&readings.velocity_ned),
            position: readings.position,
            rotor_speed: readings.rotor_speed.map(|w| w.max(0.0)),
        };
        let env = Environment::default();
        let target = RotorSpeedTarget {
            body_rate_derivative,
            velocity_z_derivative: force_z / p.mass + gravity_z,
        };
        // On a singular Jacobian keep the previous rotor speeds.
        if let Ok(solution) = rotor_speeds(
            &self.model,
            &estimated,
            &target,
            &env,
            &self.rotor_speed_target,
            &self.newton,
        ) {
            self.rotor_speed_target = solution.rotor_speed;
        }

        // Motor loop.
        let speed_error = self.rotor_speed_target - estimated.rotor_speed;
        let pattern = Vector4::from(SPIN);
        let yaw_part = pattern * (pattern.dot(&speed_error) / 4.0);
        let rotor_acceleration =
            (speed_error - yaw_part) * g.rotor_p + yaw_part * self.yaw_pattern_gain;
        let voltages = self.model.saturate(&motor_voltages(
            &self.model,
            &estimated,
            &rotor_acceleration,
            &env,
        ));
        Command {
            voltages,
            desired_attitude: step1.attitude,
            attitude_error: error,
            rotor_speed_target: self.rotor_speed_target,
            estimated_attitude: attitude,
        }
    }
}
