//! On-board sensors at the sample rate (thesis 3.5): a longitudinal
//! accelerometer, a gyro and two quantised wheel encoders. The agent's EKF
//! (eqs 83–98) takes a as its input and ω, Ω_L, Ω_R as measurements.
//!
//! - accel: the mean longitudinal acceleration over the last tick,
//!   (V_k − V_{k−1})/T, plus N(0, σ_a·scale);
//! - gyro: ω_k plus N(0, σ_g·scale);
//! - encoders: a wheel's count is floor((φ + φ₀)/q) for its true accumulated
//!   angle φ, encoder quantum q = 2π/ticks_per_rev and an unknown zero φ₀ (a
//!   real encoder is mounted at an arbitrary phase); the reported speed is
//!   (count_k − count_{k−1})·q/T, so it is exact on average and off by up
//!   to one quantum per sample. The quantisation is the encoders' only noise,
//!   and it stays when `sensor_scale` is 0. It is the mean over the tick, not
//!   the speed at its end: the agent's EKF models it so ("Encoder timing" in
//!   `agent/src/ekf.rs`).
//!
//! Each robot draws from its own named streams (accel, gyro, and the two
//! encoders' phases), so adding a robot changes nobody else's readings.
//! Exactly one accel and one gyro sample are drawn per tick, in that order.

use crate::physics::{DriveTrain, encoder_quantum};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use swarm_common::rng::{Stream, stream};
use swarm_common::{AgentId, RobotState, SensorPacket};

/// One robot's sensors: noise streams and what they remember of the last tick.
#[derive(Clone, Debug)]
pub struct SensorModel {
    robot: AgentId,
    accel_rng: ChaCha8Rng,
    gyro_rng: ChaCha8Rng,
    accel_sigma: f64,
    gyro_sigma: f64,
    /// Encoder quantum q (rad per count).
    quantum: f64,
    /// Encoder zero offsets φ₀ (left, right), in [0, q).
    phase: [f64; 2],
    /// V at the previous tick.
    last_v: f64,
    /// Encoder counts at the previous tick.
    last_counts: [i64; 2],
}

impl SensorModel {
    /// The sensors of robot `robot` (scenario `seed`), with the noise of its
    /// type scaled by `sensor_scale`, for a robot now in `state` with wheels
    /// `drive`: the first reading shows no acceleration and no wheel motion.
    pub fn new(
        seed: u64,
        robot: AgentId,
        sensor_scale: f64,
        state: &RobotState,
        drive: &DriveTrain,
    ) -> Self {
        let p = &drive.params;
        let quantum = encoder_quantum(p.encoder_ticks_per_rev);
        let phase = [Stream::EncoderLeft, Stream::EncoderRight]
            .map(|s| stream(seed, robot, s).random::<f64>() * quantum);
        let mut model = Self {
            robot,
            accel_rng: stream(seed, robot, Stream::Accel),
            gyro_rng: stream(seed, robot, Stream::Gyro),
            accel_sigma: p.accel_noise * sensor_scale,
            gyro_sigma: p.gyro_noise * sensor_scale,
            quantum,
            phase,
            last_v: 0.0,
            last_counts: [0, 0],
        };
        model.latch(state, drive);
        model
    }

    /// The encoder counts for `drive`'s current wheel angles.
    pub fn counts(&self, drive: &DriveTrain) -> [i64; 2] {
        let angles = drive.wheel_angles();
        [0, 1].map(|w| ((angles[w] + self.phase[w]) / self.quantum).floor() as i64)
    }

    /// The readings at `tick` for a robot in `state` with wheels `drive`,
    /// `dt` after the last [`Self::latch`]. Draws this tick's noise: call
    /// once per tick.
    pub fn read(
        &mut self,
        tick: u64,
        state: &RobotState,
        drive: &DriveTrain,
        dt: f64,
    ) -> SensorPacket {
        let accel_noise: f64 = self.accel_rng.sample(StandardNormal);
        let gyro_noise: f64 = self.gyro_rng.sample(StandardNormal);
        let counts = self.counts(drive);
        let wheel = [0, 1].map(|w| (counts[w] - self.last_counts[w]) as f64 * self.quantum / dt);
        SensorPacket {
            tick,
            robot: self.robot,
            accel: (state.v - self.last_v) / dt + self.accel_sigma * accel_noise,
            gyro: state.omega + self.gyro_sigma * gyro_noise,
            wheel_left: wheel[0],
            wheel_right: wheel[1],
            // The world fills the proximity slots (`World::sensors`).
            ..SensorPacket::default()
        }
    }

    /// Remembers the tick-boundary values the next reading differences
    /// against: call at every tick, just before the physics step.
    pub fn latch(&mut self, state: &RobotState, drive: &DriveTrain) {
        self.last_v = state.v;
        self.last_counts = self.counts(drive);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::Command;
    use swarm_common::robot_type::RobotKind;

    const DT: f64 = 0.05;

    /// A noiseless Small robot at rest and its sensors.
    fn robot(scale: f64) -> (RobotState, DriveTrain, SensorModel) {
        let state = RobotState::at_rest(1.0, 1.0, 0.0);
        let drive = DriveTrain::new(RobotKind::Small.params(), &state);
        let sensors = SensorModel::new(3, 1, scale, &state, &drive);
        (state, drive, sensors)
    }

    fn tick(
        state: &mut RobotState,
        drive: &mut DriveTrain,
        sensors: &mut SensorModel,
        cmd: Command,
    ) {
        sensors.latch(state, drive);
        for _ in 0..10 {
            drive.substep(state, cmd, DT / 10.0);
        }
    }

    #[test]
    fn first_reading_at_rest_is_zero() {
        let (state, drive, mut sensors) = robot(0.0);
        let r = sensors.read(0, &state, &drive, DT);
        assert_eq!(
            r,
            SensorPacket {
                tick: 0,
                robot: 1,
                ..Default::default()
            }
        );
    }

    #[test]
    fn noiseless_accel_is_the_mean_acceleration_over_the_tick() {
        let (mut state, mut drive, mut sensors) = robot(0.0);
        sensors.read(0, &state, &drive, DT);
        let v0 = state.v;
        tick(
            &mut state,
            &mut drive,
            &mut sensors,
            Command {
                v_ref: 0.2,
                omega_ref: 0.3,
            },
        );
        let r = sensors.read(1, &state, &drive, DT);
        assert_eq!(r.accel, (state.v - v0) / DT);
        assert!(
            r.accel > 1.0,
            "a 0.2 m/s step in one tick is several m/s², got {}",
            r.accel
        );
        assert_eq!(r.gyro, state.omega);
    }

    #[test]
    fn encoders_are_quantised_and_exact_on_average() {
        let (mut state, mut drive, mut sensors) = robot(0.0);
        let p = RobotKind::Small.params();
        let q = p.encoder_quantum(DT);
        let cmd = Command {
            v_ref: 0.1,
            omega_ref: 0.0,
        };
        let mut sum = 0.0;
        let ticks = 200;
        for k in 0..ticks {
            tick(&mut state, &mut drive, &mut sensors, cmd);
            let r = sensors.read(k + 1, &state, &drive, DT);
            for w in [r.wheel_left, r.wheel_right] {
                let counts = w / q;
                assert!(
                    (counts - counts.round()).abs() < 1e-9,
                    "{w} is not a multiple of {q}"
                );
            }
            sum += r.wheel_left;
        }
        // The counts telescope: the mean speed is the total angle over the
        // time, to within one quantum over the whole run.
        let mean = sum / ticks as f64;
        let true_mean = drive.wheel_angles()[0] / (ticks as f64 * DT);
        assert!(
            (mean - true_mean).abs() <= q / ticks as f64 + 1e-9,
            "{mean} vs {true_mean}"
        );
        // 0.1 m/s on a 16 mm wheel is 6.25 rad/s; one count is 0.35 rad/s.
        let last = sensors.read(ticks + 1, &state, &drive, DT);
        assert!((last.wheel_left - 6.25).abs() <= q, "{}", last.wheel_left);
    }

    #[test]
    fn noise_has_the_type_sigma_times_the_scale() {
        let (state, drive, mut sensors) = robot(2.0);
        let n = 4000;
        let (mut sa, mut saa, mut sg, mut sgg) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..n {
            let r = sensors.read(k, &state, &drive, DT);
            sa += r.accel;
            saa += r.accel * r.accel;
            sg += r.gyro;
            sgg += r.gyro * r.gyro;
        }
        let n = n as f64;
        let (ma, mg) = (sa / n, sg / n);
        let (sd_a, sd_g) = ((saa / n - ma * ma).sqrt(), (sgg / n - mg * mg).sqrt());
        // Small: σ_a = 0.04, σ_g = 0.01, doubled; 4000 samples: ±3.4 % (3σ).
        assert!((sd_a - 0.08).abs() < 0.08 * 0.04, "σ_a = {sd_a}");
        assert!((sd_g - 0.02).abs() < 0.02 * 0.04, "σ_g = {sd_g}");
        assert!(ma.abs() < 3.0 * 0.08 / n.sqrt() && mg.abs() < 3.0 * 0.02 / n.sqrt());
    }

    #[test]
    fn encoder_phase_comes_from_the_robot_own_streams() {
        let state = RobotState::at_rest(1.0, 1.0, 0.0);
        let drive = DriveTrain::new(RobotKind::Small.params(), &state);
        let a = SensorModel::new(3, 1, 1.0, &state, &drive);
        let b = SensorModel::new(3, 2, 1.0, &state, &drive);
        let q = encoder_quantum(360);
        assert!(a.phase.iter().all(|&p| (0.0..q).contains(&p)));
        assert_ne!(a.phase, b.phase);
        assert_ne!(a.phase[0], a.phase[1]);
        assert_eq!(a.phase, SensorModel::new(3, 1, 0.0, &state, &drive).phase);
    }
}
