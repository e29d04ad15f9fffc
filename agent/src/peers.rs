//! The model f_p an agent uses to predict a peer between messages
//! (eqs 183–184): unicycle kinematics (eq 81) whose speed and yaw rate follow
//! the commanded (V, ω) with a first-order lag, the behaviour of the robots'
//! on-board speed loops seen from outside.

use swarm_common::{Command, RobotState};

/// Sub-steps per tick of the peer model; two keep the midpoint rule accurate
/// at 20 Hz for the speeds of these robots.
const SUBSTEPS: u32 = 2;

/// Propagates a peer's state over `dt` under command `u` (eq 183/184's
/// `x + T f_p(x, u)`).
pub fn propagate(state: &RobotState, u: Command, tau: f64, dt: f64) -> RobotState {
    let h = dt / f64::from(SUBSTEPS);
    let blend = 1.0 - (-h / tau).exp();
    let mut s = *state;
    for _ in 0..SUBSTEPS {
        let v0 = s.v;
        let w0 = s.omega;
        s.v += (u.v_ref - s.v) * blend;
        s.omega += (u.omega_ref - s.omega) * blend;
        let v_mid = 0.5 * (v0 + s.v);
        let w_mid = 0.5 * (w0 + s.omega);
        let theta_mid = s.theta + 0.5 * w_mid * h;
        s.x += v_mid * theta_mid.cos() * h;
        s.y += v_mid * theta_mid.sin() * h;
        s.theta = swarm_common::angle::wrap(s.theta + w_mid * h);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_command_drives_straight_at_that_speed() {
        let mut s = RobotState {
            v: 0.2,
            ..Default::default()
        };
        for _ in 0..20 {
            s = propagate(
                &s,
                Command {
                    v_ref: 0.2,
                    omega_ref: 0.0,
                },
                0.1,
                0.05,
            );
        }
        assert!((s.x - 0.2).abs() < 1e-9, "1 s at 0.2 m/s: x = {}", s.x);
        assert!(s.y.abs() < 1e-12);
    }

    #[test]
    fn speed_lags_the_command_with_the_time_constant() {
        let mut s = RobotState::default();
        // After one time constant the speed reaches 1 − 1/e of the command.
        for _ in 0..2 {
            s = propagate(
                &s,
                Command {
                    v_ref: 1.0,
                    omega_ref: 0.0,
                },
                0.1,
                0.05,
            );
        }
        assert!((s.v - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "v = {}", s.v);
    }

    #[test]
    fn positive_yaw_rate_turns_counter_clockwise() {
        let mut s = RobotState {
            v: 0.1,
            omega: 1.0,
            ..Default::default()
        };
        s = propagate(
            &s,
            Command {
                v_ref: 0.1,
                omega_ref: 1.0,
            },
            0.1,
            0.05,
        );
        assert!(s.theta > 0.0 && s.y > 0.0);
    }
}
