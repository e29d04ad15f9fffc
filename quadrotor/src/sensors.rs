//! Simulated on-board sensors of ch. 3.1: gyroscopes, accelerometers and
//! magnetometer in body axes, GPS position and velocity, and the rotor
//! speeds. Noise is Gaussian from one seeded ChaCha8 stream per sensor, so
//! changing one sensor's noise leaves the others' draws alone.

use crate::model::State;
use nalgebra::{Vector3, Vector4};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Standard deviations and biases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    /// Gyro white noise (rad/s) and constant bias (rad/s): the bias is
    /// below the noise floor, as in ch. 4.4, yet drifts an integrated
    /// attitude.
    pub gyro: f64,
    pub gyro_bias: Vector3<f64>,
    /// Accelerometer noise including vibration (m/s²).
    pub accelerometer: f64,
    /// Magnetometer noise, relative to the field's strength.
    pub magnetometer: f64,
    /// GPS position (m) and velocity (m/s).
    pub position: f64,
    pub velocity: f64,
    /// Rotor speed sensing (rad/s).
    pub rotor_speed: f64,
}

impl SensorNoise {
    /// Small MEMS IMU and a good GPS.
    pub fn typical() -> Self {
        Self {
            gyro: 0.01,
            gyro_bias: Vector3::new(0.004, -0.003, 0.002),
            accelerometer: 0.3,
            magnetometer: 0.02,
            position: 0.02,
            velocity: 0.02,
            rotor_speed: 1.0,
        }
    }

    pub fn none() -> Self {
        Self {
            gyro: 0.0,
            gyro_bias: Vector3::zeros(),
            accelerometer: 0.0,
            magnetometer: 0.0,
            position: 0.0,
            velocity: 0.0,
            rotor_speed: 0.0,
        }
    }
}

/// One sample of every sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readings {
    pub gyro: Vector3<f64>,
    /// Specific force, body axes (m/s²): (0, 0, −g) in hover.
    pub accelerometer: Vector3<f64>,
    /// Earth field in body axes, unit strength.
    pub magnetometer: Vector3<f64>,
    pub position: Vector3<f64>,
    pub velocity_ned: Vector3<f64>,
    pub rotor_speed: Vector4<f64>,
}

/// Direction of the Earth's magnetic field in NED: pointing north and 60°
/// down, a mid-latitude inclination.
pub fn magnetic_field_ned() -> Vector3<f64> {
    let inclination = 60_f64.to_radians();
    Vector3::new(inclination.cos(), 0.0, inclination.sin())
}

struct Stream(ChaCha8Rng);

impl Stream {
    fn vector3(&mut self, sigma: f64) -> Vector3<f64> {
        Vector3::from_fn(|_, _| self.scalar(sigma))
    }

    fn scalar(&mut self, sigma: f64) -> f64 {
        let z: f64 = StandardNormal.sample(&mut self.0);
        sigma * z
    }
}

/// The sensor suite.
pub struct Sensors {
    noise: SensorNoise,
    field: Vector3<f64>,
    streams: [Stream; 6],
}

impl Sensors {
    pub fn new(noise: SensorNoise, seed: u64) -> Self {
        Self {
            noise,
            field: magnetic_field_ned(),
            streams: std::array::from_fn(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(i as u64 + 1);
                Stream(rng)
            }),
        }
    }

    /// Read every sensor in `state`, the accelerometer seeing
    /// `specific_force` (from the model's evaluation at the same instant).
    pub fn read(&mut self, state: &State, specific_force: &Vector3<f64>) -> Readings {
        let n = self.noise;
        let [gyro, accel, mag, pos, vel, rotor] = &mut self.streams;
        Readings {
            gyro: state.body_rate + n.gyro_bias + gyro.vector3(n.gyro),
            accelerometer: specific_force + accel.vector3(n.accelerometer),
            magnetometer: state.attitude.inverse_transform_vector(&self.field)
                + mag.vector3(n.magnetometer),
            position: state.position + pos.vector3(n.position),
            velocity_ned: state.velocity_ned() + vel.vector3(n.velocity),
            rotor_speed: state.rotor_speed + Vector4::from_fn(|_, _| rotor.scalar(n.rotor_speed)),
        }
    }
}
