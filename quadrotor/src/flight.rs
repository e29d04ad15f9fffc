//! Closed-loop flights: the model, the sensors and the controller of
//! Figure 32, with the controller sampled at 50 Hz as on the thesis's
//! testbed (ch. 3.1) and the model integrated with RK4 in between.

use crate::controller::{Adaptation, FlightController, Gains, PolicySearch, Reference};
use crate::inversion::{InversionError, hover_trim};
use crate::model::{Environment, Quadrotor, State};
use crate::params::Params;
use crate::sensors::{SensorNoise, Sensors};
use nalgebra::{Vector2, Vector3, Vector4};

/// The reference to fly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trajectory {
    /// Hold a point.
    Hover { position: Vector3<f64> },
    /// The square of ch. 5.9: corners (0,0)–(0,10)–(10,10)–(10,0) (north,
    /// east) at `altitude` metres, `laps` times round in `duration`
    /// seconds at constant speed.
    Square {
        side: f64,
        altitude: f64,
        laps: u32,
        duration: f64,
    },
}

impl Trajectory {
    /// The thesis's square: 10 m sides, twice round in 160 s.
    pub fn thesis_square() -> Self {
        Self::Square {
            side: 10.0,
            altitude: 5.0,
            laps: 2,
            duration: 160.0,
        }
    }

    pub fn start(&self) -> Vector3<f64> {
        self.reference(0.0).position
    }

    /// Reference at time `t` (s).
    pub fn reference(&self, t: f64) -> Reference {
        match *self {
            Self::Hover { position } => Reference::hold(position, 0.0),
            Self::Square {
                side,
                altitude,
                laps,
                duration,
            } => {
                let corners = [(0.0, 0.0), (0.0, side), (side, side), (side, 0.0)];
                let legs = 4 * laps as usize;
                let leg_time = duration / legs as f64;
                let speed = side / leg_time;
                if t >= duration {
                    return Reference::hold(Vector3::new(0.0, 0.0, -altitude), 0.0);
                }
                let leg = ((t / leg_time).floor() as usize).min(legs - 1);
                let along = t - leg as f64 * leg_time;
                let (from, to) = (corners[leg % 4], corners[(leg + 1) % 4]);
                let direction = Vector3::new(to.0 - from.0, to.1 - from.1, 0.0) / side;
                Reference {
                    position: Vector3::new(from.0, from.1, -altitude) + direction * (speed * along),
                    velocity: direction * speed,
                    acceleration: Vector3::zeros(),
                    yaw: 0.0,
                }
            }
        }
    }
}

/// A flight to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightConfig {
    pub trajectory: Trajectory,
    pub duration: f64,
    /// Controller sample period (s).
    pub control_dt: f64,
    /// Model integration steps per control period.
    pub substeps: usize,
    pub wind_ned: Vector3<f64>,
    pub noise: SensorNoise,
    pub seed: u64,
    pub gains: Gains,
    /// The vehicle flown; the controller always uses the nominal
    /// [`Params::f450_class`].
    pub plant: Params,
    /// Tracking error (m) beyond which the flight counts as lost.
    pub divergence: f64,
    /// Adapt the attitude actor; `None` flies the plain PD.
    pub adaptation: Option<Adaptation>,
    /// Fly the horizontal translation with the critic-trained actors.
    pub policy_search: Option<PolicySearch>,
}

impl FlightConfig {
    pub fn new(trajectory: Trajectory, duration: f64) -> Self {
        Self {
            trajectory,
            duration,
            control_dt: 0.02,
            substeps: 10,
            wind_ned: Vector3::zeros(),
            noise: SensorNoise::typical(),
            seed: 1,
            gains: Gains::default(),
            plant: Params::f450_class(),
            divergence: 20.0,
            adaptation: None,
            policy_search: None,
        }
    }
}

/// One control period's record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub time: f64,
    pub state: State,
    pub reference: Reference,
    pub voltages: Vector4<f64>,
    /// Angle between the estimated and the true attitude (rad).
    pub estimation_error: f64,
}

/// What the actors learned, one input dimension each (the thesis plots
/// one or two, Figures 47, 49, 50): (input, output) over the input range.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ActorProfiles {
    /// Attitude actor: body x angular acceleration (rad/s²) over the tilt
    /// error about x (rad).
    pub attitude: Vec<(f64, f64)>,
    /// Translation actor: north acceleration over the north velocity and
    /// east acceleration over the east velocity (m/s², m/s).
    pub north: Vec<(f64, f64)>,
    pub east: Vec<(f64, f64)>,
}

/// Figures of a flight.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightSummary {
    /// RMS and largest 3D distance to the reference (m).
    pub rms_error: f64,
    pub max_error: f64,
    /// RMS and largest attitude estimation error (rad).
    pub rms_estimation_error: f64,
    pub max_estimation_error: f64,
    /// Largest tilt of the vehicle (rad).
    pub max_tilt: f64,
    /// False when the error passed the divergence bound or the state
    /// stopped being finite; the flight then ends there.
    pub stable: bool,
    pub flown: f64,
    /// Neurons the actors added and removed.
    pub neurons_added: usize,
    pub neurons_removed: usize,
    /// Mean translation utility (eq 153) of the policy search, if flown.
    pub translation_utility: Option<f64>,
    pub actors: ActorProfiles,
    pub samples: Vec<Sample>,
}

/// Fly `config`: start hovering trimmed at the trajectory's start.
pub fn fly(config: &FlightConfig) -> Result<FlightSummary, InversionError> {
    let plant = Quadrotor::new(config.plant.clone());
    let nominal = Quadrotor::new(Params::f450_class());
    let env = Environment {
        wind_ned: config.wind_ned,
    };
    let mut state = State::at_rest(config.trajectory.start());
    let (speeds, mut voltages) = hover_trim(&nominal, &state, &Environment::default())?;
    state.rotor_speed = speeds;
    let mut controller = FlightController::new(nominal, config.gains, state.attitude, speeds);
    if let Some(adaptation) = config.adaptation {
        controller = controller.with_adaptation(adaptation);
    }
    if let Some(search) = config.policy_search {
        controller = controller.with_policy_search(search, config.control_dt);
    }
    let mut sensors = Sensors::new(config.noise, config.seed);
    let dt = config.control_dt / config.substeps as f64;
    let periods = (config.duration / config.control_dt).round() as usize;
    let mut samples = Vec::with_capacity(periods);
    let (mut sum_sq, mut max_error, mut est_sq, mut max_est, mut max_tilt) =
        (0.0, 0.0_f64, 0.0, 0.0_f64, 0.0_f64);
    let mut stable = true;
    for k in 0..periods {
        let time = k as f64 * config.control_dt;
        let reference = config.trajectory.reference(time);
        let specific_force = plant.evaluate(&state, &voltages, &env).specific_force;
        let readings = sensors.read(&state, &specific_force);
        let command = controller.step(&readings, &reference, config.control_dt);
        voltages = command.voltages;

        let error = (state.position - reference.position).norm();
        let estimation_error = command.estimated_attitude.angle_to(&state.attitude);
        let tilt = state
            .attitude
            .transform_vector(&Vector3::z())
            .z
            .clamp(-1.0, 1.0)
            .acos();
        sum_sq += error * error;
        est_sq += estimation_error * estimation_error;
        max_error = max_error.max(error);
        max_est = max_est.max(estimation_error);
        max_tilt = max_tilt.max(tilt);
        samples.push(Sample {
            time,
            state,
            reference,
            voltages,
            estimation_error,
        });
        if error > config.divergence
            || !error.is_finite()
            || !state.to_vector().iter().all(|x| x.is_finite())
        {
            stable = false;
            break;
        }
        for _ in 0..config.substeps {
            state = plant.step(&state, &voltages, &env, dt);
        }
    }
    let n = samples.len().max(1) as f64;
    let (neurons_added, neurons_removed) = controller.neurons_added_removed();
    Ok(FlightSummary {
        rms_error: (sum_sq / n).sqrt(),
        max_error,
        rms_estimation_error: (est_sq / n).sqrt(),
        max_estimation_error: max_est,
        max_tilt,
        stable,
        flown: samples.len() as f64 * config.control_dt,
        neurons_added,
        neurons_removed,
        translation_utility: controller.mean_translation_utility(),
        actors: actor_profiles(&controller),
        samples,
    })
}

/// Samples the actors along one input axis, a little beyond their range so
/// that the saturation at its edge shows.
fn actor_profiles(controller: &FlightController) -> ActorProfiles {
    const POINTS: usize = 81;
    let sweep = |range: f64, f: &dyn Fn(f64) -> Option<f64>| -> Vec<(f64, f64)> {
        (0..POINTS)
            .filter_map(|i| {
                let x = -1.5 * range + 3.0 * range * i as f64 / (POINTS - 1) as f64;
                f(x).map(|y| (x, y))
            })
            .collect()
    };
    let (attitude_range, translation_range) = controller.actor_ranges();
    let mut profiles = ActorProfiles::default();
    if let Some(range) = attitude_range {
        profiles.attitude = sweep(range, &|x| {
            controller
                .attitude_actor_output(&Vector2::new(x, 0.0))
                .map(|y| y.x)
        });
    }
    if let Some(range) = translation_range {
        profiles.north = sweep(range, &|x| {
            controller
                .translation_actor_output(&Vector2::new(x, 0.0))
                .map(|y| y.x)
        });
        profiles.east = sweep(range, &|x| {
            controller
                .translation_actor_output(&Vector2::new(0.0, x))
                .map(|y| y.y)
        });
    }
    profiles
}
