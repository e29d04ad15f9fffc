//! The three robot platforms of the testbed (3.4, Figure 21): the same
//! differential-drive model with different parameters, hence different
//! dynamics. The numbers are those of small hobby robots; the thesis gives
//! none.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Which of the three platforms a robot is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RobotKind {
    Small,
    Medium,
    Large,
}

impl RobotKind {
    pub const ALL: [RobotKind; 3] = [RobotKind::Small, RobotKind::Medium, RobotKind::Large];

    pub fn name(self) -> &'static str {
        match self {
            RobotKind::Small => "small",
            RobotKind::Medium => "medium",
            RobotKind::Large => "large",
        }
    }

    pub fn params(self) -> RobotTypeParams {
        match self {
            RobotKind::Small => RobotTypeParams {
                wheel_radius: 0.016,
                axle_length: 0.08,
                motor_tau: 0.05,
                max_wheel_speed: 31.0,
                encoder_ticks_per_rev: 360,
                kp_v: 4.0,
                ki_v: 6.0,
                kd_v: 0.0,
                kp_omega: 3.0,
                ki_omega: 4.0,
                kd_omega: 0.0,
                accel_noise: 0.04,
                gyro_noise: 0.01,
            },
            RobotKind::Medium => RobotTypeParams {
                wheel_radius: 0.021,
                axle_length: 0.10,
                motor_tau: 0.08,
                max_wheel_speed: 26.0,
                encoder_ticks_per_rev: 512,
                kp_v: 3.5,
                ki_v: 5.0,
                kd_v: 0.0,
                kp_omega: 2.5,
                ki_omega: 3.5,
                kd_omega: 0.0,
                accel_noise: 0.05,
                gyro_noise: 0.012,
            },
            RobotKind::Large => RobotTypeParams {
                wheel_radius: 0.03,
                axle_length: 0.13,
                motor_tau: 0.12,
                max_wheel_speed: 18.0,
                encoder_ticks_per_rev: 1024,
                kp_v: 3.0,
                ki_v: 4.0,
                kd_v: 0.0,
                kp_omega: 2.0,
                ki_omega: 3.0,
                kd_omega: 0.0,
                accel_noise: 0.06,
                gyro_noise: 0.015,
            },
        }
    }
}

impl fmt::Display for RobotKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for RobotKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        RobotKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!("unknown robot type `{s}` (expected one of: small, medium, large)")
            })
    }
}

/// Physical and on-board-controller parameters of one platform.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotTypeParams {
    /// Wheel radius r (m). V = r(Ω_L+Ω_R)/2, ω = r(Ω_R−Ω_L)/l.
    pub wheel_radius: f64,
    /// Distance between the wheels l (m).
    pub axle_length: f64,
    /// Wheel motor first-order time constant (s).
    pub motor_tau: f64,
    /// Wheel speed saturation (rad/s).
    pub max_wheel_speed: f64,
    /// Encoder resolution; wheel speeds are quantised to one tick per sample.
    pub encoder_ticks_per_rev: u32,
    /// On-board PID gains of the speed loop.
    pub kp_v: f64,
    pub ki_v: f64,
    pub kd_v: f64,
    /// On-board PID gains of the yaw-rate loop.
    pub kp_omega: f64,
    pub ki_omega: f64,
    pub kd_omega: f64,
    /// Accelerometer noise standard deviation (m/s²).
    pub accel_noise: f64,
    /// Gyro noise standard deviation (rad/s).
    pub gyro_noise: f64,
}

impl RobotTypeParams {
    /// Top forward speed the wheels allow (m/s).
    pub fn max_speed(&self) -> f64 {
        self.wheel_radius * self.max_wheel_speed
    }

    /// Wheel speeds (Ω_L, Ω_R) for body speeds (V, ω).
    pub fn wheel_speeds(&self, v: f64, omega: f64) -> (f64, f64) {
        let half = omega * self.axle_length / 2.0;
        (
            (v - half) / self.wheel_radius,
            (v + half) / self.wheel_radius,
        )
    }

    /// Body speeds (V, ω) for wheel speeds (Ω_L, Ω_R).
    pub fn body_speeds(&self, left: f64, right: f64) -> (f64, f64) {
        (
            self.wheel_radius * (left + right) / 2.0,
            self.wheel_radius * (right - left) / self.axle_length,
        )
    }

    /// One encoder tick expressed as a wheel speed over a sample period `dt`.
    pub fn encoder_quantum(&self, dt: f64) -> f64 {
        std::f64::consts::TAU / f64::from(self.encoder_ticks_per_rev) / dt
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wheel_and_body_speeds_are_inverse() {
        for kind in RobotKind::ALL {
            let p = kind.params();
            let (l, r) = p.wheel_speeds(0.2, 0.7);
            let (v, w) = p.body_speeds(l, r);
            assert!((v - 0.2).abs() < 1e-12 && (w - 0.7).abs() < 1e-12);
            assert!(
                r > l,
                "positive ω (counter-clockwise) spins the right wheel faster"
            );
        }
    }

    #[test]
    fn kinds_parse_by_name() {
        assert_eq!("medium".parse::<RobotKind>(), Ok(RobotKind::Medium));
        assert!(
            "tank"
                .parse::<RobotKind>()
                .unwrap_err()
                .contains("unknown robot type `tank`")
        );
    }
}
