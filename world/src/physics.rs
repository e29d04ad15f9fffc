//! Rigid-body physics of the differential-drive robots (thesis 3.4–3.5, eq 81):
//! the on-board speed and yaw-rate loops, the wheel motors, the kinematics,
//! the arena walls and robot–robot contacts.
//!
//! The pieces are kept apart so each can be tested on its own:
//! - [`Pid`]: the plain controller, as a robot's firmware would run it;
//! - [`DriveTrain`]: one robot's controllers and wheels; [`DriveTrain::substep`]
//!   advances a [`RobotState`] by one physics sub-step;
//! - [`Walls`]: keeps centres `r_robot` away from the arena's walls;
//! - [`Contacts`]: finds touching pairs, pushes them apart and reports which
//!   pairs *entered* contact.
//!
//! Robot states are held by the caller in one slice (scenario order) rather
//! than inside [`DriveTrain`], so the world can hand out `&[RobotState]` and
//! the contact sweep reads positions from contiguous memory.

use std::f64::consts::TAU;
use swarm_common::robot_type::RobotTypeParams;
use swarm_common::{Command, RobotState, angle};

/// A PID controller with feed-forward of the reference, derivative on the
/// measurement (no kick when the reference steps) and an anti-windup integral.
///
/// Output `u = ff·r + kp·e + ki·∫e − kd·dy/dt`, clamped to `±limit`. The
/// integral is frozen while the output is saturated in the direction the
/// error pushes (conditional integration), and `|ki·∫e|` never exceeds
/// `limit`, so after a long saturation the loop recovers at once.
#[derive(Clone, Debug, PartialEq)]
pub struct Pid {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    /// Feed-forward gain on the reference (1 when output and reference share
    /// units, as in the robots' loops).
    pub feed_forward: f64,
    /// Output saturation (symmetric).
    pub limit: f64,
    integral: f64,
    last_measured: Option<f64>,
}

impl Pid {
    pub fn new(kp: f64, ki: f64, kd: f64, feed_forward: f64, limit: f64) -> Self {
        Self {
            kp,
            ki,
            kd,
            feed_forward,
            limit,
            integral: 0.0,
            last_measured: None,
        }
    }

    /// Forgets the integral and the derivative's memory.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.last_measured = None;
    }

    /// The accumulated integral of the error (error × s).
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// One control period of length `dt`: the output for `reference` given
    /// `measured`.
    pub fn step(&mut self, reference: f64, measured: f64, dt: f64) -> f64 {
        let error = reference - measured;
        let rate = match self.last_measured {
            Some(last) if dt > 0.0 => (measured - last) / dt,
            _ => 0.0,
        };
        self.last_measured = Some(measured);
        let base = self.feed_forward * reference + self.kp * error - self.kd * rate;
        if self.ki != 0.0 {
            let bound = self.limit / self.ki.abs();
            let candidate = (self.integral + error * dt).clamp(-bound, bound);
            let u = base + self.ki * candidate;
            let winding_up = u.abs() > self.limit && u.signum() == error.signum();
            if !winding_up {
                self.integral = candidate;
            }
        }
        (base + self.ki * self.integral).clamp(-self.limit, self.limit)
    }
}

/// One robot's on-board control and wheels: the V and ω loops, two
/// first-order wheel motors with saturation, and the wheels' true angles
/// (which the encoders read).
#[derive(Clone, Debug, PartialEq)]
pub struct DriveTrain {
    pub params: RobotTypeParams,
    pid_v: Pid,
    pid_omega: Pid,
    /// True wheel speeds (Ω_L, Ω_R) (rad/s).
    wheel_speed: [f64; 2],
    /// Accumulated true wheel angles (left, right) (rad).
    wheel_angle: [f64; 2],
}

impl DriveTrain {
    /// A drive train whose wheels already turn at the speeds of `state`'s
    /// (V, ω), controllers at rest.
    pub fn new(params: RobotTypeParams, state: &RobotState) -> Self {
        let p = &params;
        // The loops may ask for as much as the wheels can give.
        let v_limit = p.max_speed();
        let omega_limit = 2.0 * p.max_speed() / p.axle_length;
        let (left, right) = p.wheel_speeds(state.v, state.omega);
        Self {
            pid_v: Pid::new(p.kp_v, p.ki_v, p.kd_v, 1.0, v_limit),
            pid_omega: Pid::new(p.kp_omega, p.ki_omega, p.kd_omega, 1.0, omega_limit),
            params,
            wheel_speed: [left, right],
            wheel_angle: [0.0, 0.0],
        }
    }

    /// Makes the wheels turn at the speeds of `state`'s (V, ω) and resets the
    /// controllers; the wheel angles (encoders) carry on.
    pub fn set_speeds(&mut self, state: &RobotState) {
        let (left, right) = self.params.wheel_speeds(state.v, state.omega);
        self.wheel_speed = [left, right];
        self.pid_v.reset();
        self.pid_omega.reset();
    }

    /// True wheel speeds (Ω_L, Ω_R) (rad/s).
    pub fn wheel_speeds(&self) -> [f64; 2] {
        self.wheel_speed
    }

    /// Accumulated true wheel angles (left, right) (rad).
    pub fn wheel_angles(&self) -> [f64; 2] {
        self.wheel_angle
    }

    /// Advances `state` by one sub-step of `h` seconds under `command`.
    ///
    /// The controllers run once at the start of the sub-step (the firmware's
    /// control period is the sub-step) and their wheel-speed commands are
    /// held over it, so the motor lag dΩ/dt = (Ω* − Ω)/τ is integrated
    /// exactly, and so is the angle each wheel turns. The body then moves
    /// along the arc those wheel angles describe (eq 81 for constant V and ω
    /// over the sub-step): heading changes by r(Δφ_R − Δφ_L)/l, position by
    /// the arc's chord. Walls and contacts are the caller's business.
    pub fn substep(&mut self, state: &mut RobotState, command: Command, h: f64) {
        let p = &self.params;
        let (v_measured, omega_measured) = p.body_speeds(self.wheel_speed[0], self.wheel_speed[1]);
        let v_cmd = self.pid_v.step(command.v_ref, v_measured, h);
        let omega_cmd = self.pid_omega.step(command.omega_ref, omega_measured, h);
        let (left, right) = p.wheel_speeds(v_cmd, omega_cmd);
        let max = p.max_wheel_speed;
        let target = [left.clamp(-max, max), right.clamp(-max, max)];

        let decay = (-h / p.motor_tau).exp();
        let mut turned = [0.0; 2];
        for w in 0..2 {
            let gap = self.wheel_speed[w] - target[w];
            // ∫ Ω dt over the sub-step for Ω(t) = Ω* + gap·e^(−t/τ).
            turned[w] = target[w] * h + gap * p.motor_tau * (1.0 - decay);
            self.wheel_speed[w] = target[w] + gap * decay;
            self.wheel_angle[w] += turned[w];
        }

        let distance = p.wheel_radius * (turned[0] + turned[1]) / 2.0;
        let dtheta = p.wheel_radius * (turned[1] - turned[0]) / p.axle_length;
        let half = dtheta / 2.0;
        let chord = distance * sinc(half);
        let (sin, cos) = (state.theta + half).sin_cos();
        state.x += chord * cos;
        state.y += chord * sin;
        state.theta = angle::wrap(state.theta + dtheta);
        (state.v, state.omega) = p.body_speeds(self.wheel_speed[0], self.wheel_speed[1]);
    }
}

/// sin(x)/x: the chord of an arc of angle 2x is its length times sinc(x).
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// The region robot centres may occupy: the arena shrunk by `r_robot`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Walls {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
}

impl Walls {
    /// Walls of the `width × height` arena for bodies of radius `r_robot`.
    pub fn new(width: f64, height: f64, r_robot: f64) -> Self {
        Self {
            x_min: r_robot,
            x_max: width - r_robot,
            y_min: r_robot,
            y_max: height - r_robot,
        }
    }

    /// Moves a centre that went through a wall back onto it. The velocity
    /// into the wall is killed by the position clamp alone: the wheels keep
    /// turning (they slip), as a real robot's would against a wall.
    pub fn clamp(&self, state: &mut RobotState) {
        // max-then-min rather than f64::clamp: no panic for an arena narrower
        // than a robot, and a NaN coordinate is pulled inside.
        state.x = state.x.max(self.x_min).min(self.x_max);
        state.y = state.y.max(self.y_min).min(self.y_max);
    }

    /// Whether a centre is on (or beyond) a wall.
    pub fn touching(&self, state: &RobotState) -> bool {
        state.x <= self.x_min
            || state.x >= self.x_max
            || state.y <= self.y_min
            || state.y >= self.y_max
    }
}

/// Most sweeps of detect-and-push per sub-step: pushing one pair apart can
/// press another together, and a crowd needs a few passes to settle.
const RESOLVE_PASSES: usize = 16;

/// Rounding allowance (m). Pushing to exactly 2·r_robot can leave
/// rounding-level overlaps: they are not worth another pass, and a pair this
/// close to touching is still in contact.
pub const SLOP: f64 = 1e-9;

/// Robot–robot contacts: detection, separation and contact events.
///
/// Two robots come into contact when their centres get closer than
/// `min_distance` (2·r_robot), and stay in contact until they are more than
/// [`SLOP`] beyond it. Each sub-step, [`Contacts::resolve`] pushes
/// every such pair apart symmetrically along the line of centres to exactly
/// `min_distance`, in ascending (i, j) index order so the result is
/// deterministic, and reports the pairs that were not in contact at the
/// previous sub-step. Detection is a sweep over centres sorted by x: the
/// order is kept between sub-steps and re-sorted by insertion, which is
/// linear for the small moves of one sub-step. Nothing allocates after the
/// first sub-steps have grown the scratch lists.
#[derive(Clone, Debug)]
pub struct Contacts {
    n: usize,
    /// Robot indices sorted by x at the last detection.
    order: Vec<u32>,
    /// `in_contact[i * n + j]` (i < j): the pair was in contact at the last sub-step.
    in_contact: Vec<bool>,
    /// The pairs flagged in `in_contact`.
    previous: Vec<(u32, u32)>,
    /// This sub-step's contacts (all passes).
    current: Vec<(u32, u32)>,
    /// One pass's overlapping pairs.
    overlaps: Vec<(u32, u32)>,
}

impl Contacts {
    /// Contact tracking for `n` robots, none in contact yet.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            order: (0..n as u32).collect(),
            in_contact: vec![false; n * n],
            previous: Vec::new(),
            current: Vec::new(),
            overlaps: Vec::new(),
        }
    }

    /// Index pairs (i < j) in contact at the last sub-step, ascending.
    pub fn in_contact(&self) -> &[(u32, u32)] {
        &self.previous
    }

    /// Separates every touching pair of `states` (each robot kept inside
    /// `walls`) and appends to `entered` the index pairs (i < j, ascending)
    /// that came into contact since the previous call.
    ///
    /// # Panics
    /// If `states` does not hold the `n` robots this was made for.
    pub fn resolve(
        &mut self,
        states: &mut [RobotState],
        min_distance: f64,
        walls: &Walls,
        entered: &mut Vec<(u32, u32)>,
    ) {
        assert_eq!(
            states.len(),
            self.n,
            "contact tracking was set up for {} robots",
            self.n
        );
        self.current.clear();
        for _ in 0..RESOLVE_PASSES {
            let deepest = self.detect(states, min_distance);
            if self.overlaps.is_empty() {
                break;
            }
            for &(i, j) in &self.overlaps {
                separate(states, i as usize, j as usize, min_distance);
                walls.clamp(&mut states[i as usize]);
                walls.clamp(&mut states[j as usize]);
            }
            self.current.extend_from_slice(&self.overlaps);
            if deepest < SLOP {
                break;
            }
        }
        let n = self.n;
        // Hysteresis: a pair leaves contact only once it is SLOP beyond
        // touching, so robots resting against each other (pushed to exactly
        // 2·r_robot, give or take rounding) do not flicker in and out.
        for &(i, j) in &self.previous {
            let (a, b) = (&states[i as usize], &states[j as usize]);
            if a.distance_to(b) < min_distance + SLOP {
                self.current.push((i, j));
            }
        }
        self.current.sort_unstable();
        self.current.dedup();

        for &(i, j) in &self.current {
            if !self.in_contact[i as usize * n + j as usize] {
                entered.push((i, j));
            }
        }
        for &(i, j) in &self.previous {
            self.in_contact[i as usize * n + j as usize] = false;
        }
        for &(i, j) in &self.current {
            self.in_contact[i as usize * n + j as usize] = true;
        }
        std::mem::swap(&mut self.previous, &mut self.current);
    }

    /// Fills `overlaps` with the pairs closer than `min_distance`, ascending;
    /// returns the deepest overlap (m), 0 when there is none.
    fn detect(&mut self, states: &[RobotState], min_distance: f64) -> f64 {
        let order = &mut self.order;
        // Insertion sort: near-linear on the almost sorted order of the last
        // sub-step, and deterministic (total order on x, stable).
        for a in 1..order.len() {
            let mut b = a;
            while b > 0
                && states[order[b - 1] as usize]
                    .x
                    .total_cmp(&states[order[b] as usize].x)
                    .is_gt()
            {
                order.swap(b - 1, b);
                b -= 1;
            }
        }
        self.overlaps.clear();
        let d2 = min_distance * min_distance;
        let mut closest2 = d2;
        for (a, &i) in order.iter().enumerate() {
            let si = &states[i as usize];
            for &j in &order[a + 1..] {
                let sj = &states[j as usize];
                let dx = sj.x - si.x;
                if dx >= min_distance {
                    break;
                }
                let dy = sj.y - si.y;
                let dist2 = dx * dx + dy * dy;
                if dist2 < d2 {
                    self.overlaps.push((i.min(j), i.max(j)));
                    closest2 = closest2.min(dist2);
                }
            }
        }
        self.overlaps.sort_unstable();
        min_distance - closest2.sqrt()
    }
}

/// Pushes robots `i` and `j` apart symmetrically along the line of their
/// centres until they are `min_distance` apart (if they are closer).
fn separate(states: &mut [RobotState], i: usize, j: usize, min_distance: f64) {
    let (dx, dy) = (states[j].x - states[i].x, states[j].y - states[i].y);
    let d = dx.hypot(dy);
    if d >= min_distance {
        return; // an earlier push in this pass already separated them
    }
    // Coincident centres have no line between them: part them along x.
    let (nx, ny) = if d > 0.0 {
        (dx / d, dy / d)
    } else {
        (1.0, 0.0)
    };
    let push = (min_distance - d) / 2.0;
    states[i].x -= nx * push;
    states[i].y -= ny * push;
    states[j].x += nx * push;
    states[j].y += ny * push;
}

/// The smallest centre distance among robots `i < j` with `include[i]` and
/// `include[j]`; `f64::INFINITY` when fewer than two are included.
///
/// # Panics
/// If `include` is shorter than `states`.
pub fn pair_distance_min(states: &[RobotState], include: &[bool]) -> f64 {
    let include = &include[..states.len()];
    let mut best2 = f64::INFINITY;
    for (i, si) in states.iter().enumerate() {
        if !include[i] {
            continue;
        }
        for (sj, _) in states[i + 1..]
            .iter()
            .zip(&include[i + 1..])
            .filter(|(_, inc)| **inc)
        {
            let dx = sj.x - si.x;
            if dx * dx >= best2 {
                continue;
            }
            let dy = sj.y - si.y;
            best2 = best2.min(dx * dx + dy * dy);
        }
    }
    best2.sqrt()
}

/// Encoder angle per count for `ticks_per_rev` counts per revolution.
pub fn encoder_quantum(ticks_per_rev: u32) -> f64 {
    TAU / f64::from(ticks_per_rev)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_6;
    use swarm_common::robot_type::RobotKind;

    /// First-order plant x' = (gain·u − x)/τ, integrated exactly over `dt`.
    fn plant(x: f64, u: f64, gain: f64, tau: f64, dt: f64) -> f64 {
        let target = gain * u;
        target + (x - target) * (-dt / tau).exp()
    }

    #[test]
    fn pid_step_response_settles_to_the_reference() {
        // A plant with half the expected gain: feed-forward alone would stop
        // at 0.5; the integral must make up the rest.
        let mut pid = Pid::new(4.0, 6.0, 0.0, 1.0, 10.0);
        let (dt, mut x) = (0.005, 0.0);
        for _ in 0..2000 {
            let u = pid.step(1.0, x, dt);
            x = plant(x, u, 0.5, 0.05, dt);
        }
        assert!((x - 1.0).abs() < 1e-3, "settled at {x}");
        // At equilibrium 0.5·u = 1 and u = ff·1 + ki·I: I = (2 − 1)/6.
        assert!(
            (pid.integral() - 1.0 / 6.0).abs() < 1e-3,
            "integral {}",
            pid.integral()
        );
    }

    #[test]
    fn pid_output_respects_saturation_and_does_not_wind_up() {
        let mut pid = Pid::new(4.0, 6.0, 0.0, 1.0, 1.0);
        let (dt, mut x) = (0.005, 0.0);
        // Reference out of reach for 10 s: the output sits at the limit.
        for _ in 0..2000 {
            let u = pid.step(5.0, x, dt);
            assert!(u.abs() <= 1.0, "u = {u}");
            x = plant(x, u, 1.0, 0.05, dt);
        }
        assert!(
            (x - 1.0).abs() < 1e-6,
            "plant at the saturated input, x = {x}"
        );
        assert!(
            6.0 * pid.integral() <= 1.0 + 1e-12,
            "|ki·I| bounded by the limit"
        );
        // Reference drops to 0: the output must leave saturation at once
        // (a wound-up integral would hold it at +1 for seconds).
        let u = pid.step(0.0, x, dt);
        assert!(u < 0.0, "first output after the drop is {u}");
    }

    #[test]
    fn pid_derivative_acts_on_the_measurement_only() {
        let mut pid = Pid::new(0.0, 0.0, 2.0, 0.0, 100.0);
        assert_eq!(pid.step(0.0, 0.0, 0.1), 0.0);
        assert_eq!(
            pid.step(5.0, 0.0, 0.1),
            0.0,
            "a reference step gives no kick"
        );
        // Measurement rising at 1 per second: output −kd·1.
        assert!((pid.step(5.0, 0.1, 0.1) + 2.0).abs() < 1e-12);
    }

    fn drive(kind: RobotKind, state: &mut RobotState, cmd: Command, seconds: f64) -> DriveTrain {
        let mut d = DriveTrain::new(kind.params(), state);
        let h = 0.005;
        for _ in 0..(seconds / h).round() as usize {
            d.substep(state, cmd, h);
        }
        d
    }

    #[test]
    fn straight_command_moves_along_the_heading() {
        for kind in RobotKind::ALL {
            let mut s = RobotState::at_rest(1.0, 1.0, FRAC_PI_6);
            drive(
                kind,
                &mut s,
                Command {
                    v_ref: 0.1,
                    omega_ref: 0.0,
                },
                2.0,
            );
            let (dx, dy) = (s.x - 1.0, s.y - 1.0);
            let travelled = dx.hypot(dy);
            assert!(
                (travelled - 0.2).abs() < 0.2 * 0.03,
                "{kind}: travelled {travelled}"
            );
            // Along 30°: dy/dx = tan 30°, heading untouched.
            assert!((dy.atan2(dx) - FRAC_PI_6).abs() < 1e-9, "{kind}: direction");
            assert!(
                (s.theta - FRAC_PI_6).abs() < 1e-12,
                "{kind}: heading {}",
                s.theta
            );
            assert!((s.v - 0.1).abs() < 0.002, "{kind}: V = {}", s.v);
        }
    }

    #[test]
    fn positive_yaw_rate_turns_counter_clockwise() {
        for kind in RobotKind::ALL {
            let mut s = RobotState::at_rest(1.0, 1.0, 0.0);
            drive(
                kind,
                &mut s,
                Command {
                    v_ref: 0.1,
                    omega_ref: 0.5,
                },
                2.0,
            );
            // ≈ 1 rad turned (less the motor lag), to the left: +y.
            assert!((s.theta - 1.0).abs() < 0.03, "{kind}: θ = {}", s.theta);
            assert!(s.y > 1.05, "{kind}: y = {}", s.y);
            assert!((s.omega - 0.5).abs() < 0.01, "{kind}: ω = {}", s.omega);
        }
    }

    #[test]
    fn turning_in_place_follows_a_circle_of_zero_radius() {
        let mut s = RobotState::at_rest(1.0, 1.0, 0.0);
        drive(
            RobotKind::Medium,
            &mut s,
            Command {
                v_ref: 0.0,
                omega_ref: -1.0,
            },
            1.0,
        );
        assert!((s.x - 1.0).abs() < 1e-12 && (s.y - 1.0).abs() < 1e-12);
        assert!((s.theta + 1.0).abs() < 0.05, "θ = {}", s.theta);
    }

    #[test]
    fn circle_closes_on_itself() {
        // V = 0.1, ω = 0.5: a 0.2 m-radius circle, one lap in 4π s. Start
        // already moving so there is no transient.
        let start = RobotState {
            x: 1.0,
            y: 1.0,
            theta: 0.0,
            v: 0.1,
            omega: 0.5,
        };
        let mut s = start;
        drive(
            RobotKind::Small,
            &mut s,
            Command {
                v_ref: 0.1,
                omega_ref: 0.5,
            },
            4.0 * std::f64::consts::PI,
        );
        assert!(s.distance_to(&start) < 1e-3, "ended {:?}", s);
    }

    #[test]
    fn wheel_speeds_saturate() {
        let p = RobotKind::Large.params();
        let mut s = RobotState::at_rest(1.0, 1.0, 0.0);
        let d = drive(
            RobotKind::Large,
            &mut s,
            Command {
                v_ref: 5.0,
                omega_ref: 0.0,
            },
            2.0,
        );
        for w in d.wheel_speeds() {
            assert!(
                w <= p.max_wheel_speed + 1e-12 && w > 0.999 * p.max_wheel_speed,
                "Ω = {w}"
            );
        }
        assert!(
            (s.v - p.max_speed()).abs() < 1e-3 * p.max_speed(),
            "V = {}",
            s.v
        );
    }

    #[test]
    fn wheel_angles_integrate_wheel_speeds() {
        let p = RobotKind::Small.params();
        let mut s = RobotState {
            v: 0.1,
            ..RobotState::at_rest(1.0, 1.0, 0.0)
        };
        let d = drive(
            RobotKind::Small,
            &mut s,
            Command {
                v_ref: 0.1,
                omega_ref: 0.0,
            },
            1.0,
        );
        // Steady 0.1 m/s for 1 s: 0.1 / r rad on each wheel.
        for a in d.wheel_angles() {
            assert!((a - 0.1 / p.wheel_radius).abs() < 1e-9, "angle {a}");
        }
    }

    #[test]
    fn walls_hold_centres_r_robot_inside() {
        let walls = Walls::new(3.0, 2.0, 0.08);
        let mut s = RobotState::at_rest(3.5, -0.2, 0.0);
        walls.clamp(&mut s);
        assert_eq!((s.x, s.y), (2.92, 0.08));
        assert!(walls.touching(&s));
        assert!(!walls.touching(&RobotState::at_rest(1.0, 1.0, 0.0)));
    }

    fn at(points: &[(f64, f64)]) -> Vec<RobotState> {
        points
            .iter()
            .map(|&(x, y)| RobotState::at_rest(x, y, 0.0))
            .collect()
    }

    #[test]
    fn overlapping_pair_is_pushed_apart_symmetrically() {
        let walls = Walls::new(3.0, 3.0, 0.08);
        let mut states = at(&[(1.0, 1.0), (1.06, 1.08)]); // 0.1 apart
        let mut contacts = Contacts::new(2);
        let mut entered = Vec::new();
        contacts.resolve(&mut states, 0.16, &walls, &mut entered);
        assert_eq!(entered, vec![(0, 1)]);
        assert!((states[0].distance_to(&states[1]) - 0.16).abs() < 1e-12);
        // Each moved 0.03 along the 3-4-5 line of centres; midpoint kept.
        assert!(
            (states[0].x - (1.0 - 0.018)).abs() < 1e-12
                && (states[0].y - (1.0 - 0.024)).abs() < 1e-12
        );
        assert!(
            (states[1].x - (1.06 + 0.018)).abs() < 1e-12
                && (states[1].y - (1.08 + 0.024)).abs() < 1e-12
        );
    }

    #[test]
    fn contact_events_count_entries_not_sub_steps() {
        let walls = Walls::new(3.0, 3.0, 0.08);
        let mut contacts = Contacts::new(3);
        let mut entered = Vec::new();
        // Robot 1 and 2 pressed together for three sub-steps: one event.
        for _ in 0..3 {
            let mut states = at(&[(1.0, 1.0), (1.15, 1.0), (2.0, 2.0)]);
            contacts.resolve(&mut states, 0.16, &walls, &mut entered);
        }
        assert_eq!(entered, vec![(0, 1)]);
        assert_eq!(contacts.in_contact(), &[(0, 1)]);
        // Apart, then together again: a second event.
        contacts.resolve(
            &mut at(&[(1.0, 1.0), (1.5, 1.0), (2.0, 2.0)]),
            0.16,
            &walls,
            &mut entered,
        );
        assert!(contacts.in_contact().is_empty());
        contacts.resolve(
            &mut at(&[(1.0, 1.0), (1.1, 1.0), (2.0, 2.0)]),
            0.16,
            &walls,
            &mut entered,
        );
        assert_eq!(entered, vec![(0, 1), (0, 1)]);
    }

    #[test]
    fn a_row_pressed_together_is_separated_and_does_not_flicker() {
        let walls = Walls::new(3.0, 3.0, 0.08);
        // Five robots 0.12 apart on a line (out of index order in x).
        let mut states = at(&[
            (1.48, 1.0),
            (1.0, 1.0),
            (1.24, 1.0),
            (1.12, 1.0),
            (1.36, 1.0),
        ]);
        let mut contacts = Contacts::new(5);
        let mut entered = Vec::new();
        for _ in 0..200 {
            contacts.resolve(&mut states, 0.16, &walls, &mut entered);
        }
        let all = vec![true; 5];
        assert!(
            pair_distance_min(&states, &all) > 0.16 - 1e-9,
            "min {}",
            pair_distance_min(&states, &all)
        );
        // The chain's neighbours, as index pairs: (1,3), (2,3), (2,4), (0,4),
        // each once. Regression: pushed to 2·r_robot, the pairs sit there ±
        // rounding, and before the SLOP hysteresis every rounding flip across
        // 2·r_robot was reported as a new contact.
        assert_eq!(entered, vec![(0, 4), (1, 3), (2, 3), (2, 4)]);
        assert_eq!(
            contacts.in_contact(),
            entered.as_slice(),
            "resting, still touching"
        );
    }

    #[test]
    fn coincident_centres_part_along_x() {
        let walls = Walls::new(3.0, 3.0, 0.08);
        let mut states = at(&[(1.0, 1.0), (1.0, 1.0)]);
        Contacts::new(2).resolve(&mut states, 0.16, &walls, &mut Vec::new());
        assert_eq!((states[0].x, states[1].x), (0.92, 1.08));
    }

    #[test]
    fn pair_distance_min_honours_the_mask() {
        // 3-4-5 triangle scaled by 0.1: distances 0.3 (0-1), 0.4 (0-2), 0.5 (1-2).
        let states = at(&[(0.0, 0.0), (0.3, 0.0), (0.0, 0.4)]);
        assert!((pair_distance_min(&states, &[true, true, true]) - 0.3).abs() < 1e-12);
        assert!((pair_distance_min(&states, &[true, false, true]) - 0.4).abs() < 1e-12);
        assert!((pair_distance_min(&states, &[false, true, true]) - 0.5).abs() < 1e-12);
        assert_eq!(
            pair_distance_min(&states, &[false, true, false]),
            f64::INFINITY
        );
        assert_eq!(pair_distance_min(&states[..1], &[true]), f64::INFINITY);
    }
}
