//! Misbehaviour modes (DESIGN.md "Misbehaving agents"). The misbehaving agent
//! runs the same `step` as an honest one; a mode only changes what it drives
//! or what it sends, so the honest agents' defences meet a real agent.

use swarm_common::scenario::MisbehaviourMode;
use swarm_common::{Command, RobotState};

/// Follows a polyline at a cruise speed, ignoring the potential field (the
/// thesis's forced robot 1). Stops at the last point.
#[derive(Clone, Debug, PartialEq)]
pub struct PathFollower {
    path: Vec<[f64; 2]>,
    speed: f64,
    /// Index of the path point being driven to.
    target: usize,
}

/// Within this distance a path point counts as passed (m).
const REACHED: f64 = 0.05;
/// Heading gain of the follower (rad/s per rad).
const HEADING_GAIN: f64 = 3.0;

impl PathFollower {
    pub fn new(path: Vec<[f64; 2]>, speed: f64) -> Self {
        // The first point is the start: aim at the second one when there is one.
        let target = usize::from(path.len() > 1);
        Self {
            path,
            speed,
            target,
        }
    }

    pub fn finished(&self) -> bool {
        self.target >= self.path.len()
    }

    /// The command that steers `pose` along the path.
    pub fn command(&mut self, pose: &RobotState, omega_max: f64) -> Command {
        while let Some(p) = self.path.get(self.target) {
            let last = self.target + 1 == self.path.len();
            let dist = (p[0] - pose.x).hypot(p[1] - pose.y);
            if dist < REACHED || (!last && dist < 2.0 * REACHED) {
                self.target += 1;
            } else {
                break;
            }
        }
        let Some(p) = self.path.get(self.target) else {
            return Command::STOP;
        };
        let bearing = (p[1] - pose.y).atan2(p[0] - pose.x);
        let error = swarm_common::angle::wrap(bearing - pose.theta);
        Command {
            v_ref: self.speed * error.cos().max(0.0),
            omega_ref: (HEADING_GAIN * error).clamp(-omega_max, omega_max),
        }
    }
}

/// The trust row a `trust-attack` agent reports: itself +1, everyone else −1.
pub fn forged_trust_row(len: usize, self_index: usize) -> Vec<f64> {
    (0..len)
        .map(|j| if j == self_index { 1.0 } else { -1.0 })
        .collect()
}

/// What a mode sends as its own state.
pub fn reported_state(
    mode: Option<MisbehaviourMode>,
    state: RobotState,
    lie_offset: [f64; 2],
) -> RobotState {
    match mode {
        Some(MisbehaviourMode::Liar) => RobotState {
            x: state.x + lie_offset[0],
            y: state.y + lie_offset[1],
            ..state
        },
        _ => state,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follower_heads_for_the_next_point_and_stops_at_the_end() {
        let mut f = PathFollower::new(vec![[0.0, 0.0], [1.0, 1.0]], 0.1);
        let c = f.command(&RobotState::at_rest(0.0, 0.0, 0.0), 3.0);
        // Bearing 45° left of the heading: turn left, drive at cos 45° of cruise.
        assert!(c.omega_ref > 0.0);
        assert!((c.v_ref - 0.1 * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        let c = f.command(&RobotState::at_rest(0.99, 0.99, 0.785), 3.0);
        assert_eq!(c, Command::STOP);
        assert!(f.finished());
    }

    #[test]
    fn forged_row_trusts_only_itself() {
        assert_eq!(forged_trust_row(3, 1), vec![-1.0, 1.0, -1.0]);
    }

    #[test]
    fn liar_shifts_only_its_position() {
        let s = RobotState {
            x: 1.0,
            y: 1.0,
            theta: 0.3,
            v: 0.1,
            omega: 0.0,
        };
        let r = reported_state(Some(MisbehaviourMode::Liar), s, [0.5, -0.5]);
        assert_eq!((r.x, r.y, r.theta, r.v), (1.5, 0.5, 0.3, 0.1));
        assert_eq!(
            reported_state(Some(MisbehaviourMode::Flood), s, [0.5, -0.5]),
            s
        );
    }
}
