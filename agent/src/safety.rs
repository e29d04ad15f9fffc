//! A safety layer on the (V, ω) command: control barrier functions in the
//! manner of the Robotarium's safety barrier certificates (Wang, Ames &
//! Egerstedt, 2016–17). Not part of the thesis; switched by `scaling.safety`
//! (docs/model.md, "Beyond the thesis").
//!
//! The potential field (eqs 185–189) stays the nominal controller; this
//! filter changes its command as little as possible so that, for every
//! sensed neighbour j and every arena wall, a barrier h ≥ 0 stays
//! non-negative:
//!
//! * the unicycle is handled through a point q = p + l·(cos θ, sin θ) a
//!   distance l ahead of the axle (the near-identity diffeomorphism): in the
//!   robot's own frame q̇ = (V, l·ω) =: z, so q is fully actuated and every
//!   barrier constraint is linear in z;
//! * neighbour: h_j = ‖q − p_j‖² − (D_s + l)², p_j the neighbour's sensed
//!   centre. Since ‖p − p_j‖ ≥ ‖q − p_j‖ − l, h_j ≥ 0 keeps the centres at
//!   least D_s apart whatever the heading;
//! * wall: h_w = (distance from q to the wall's centre line) − l − clearance,
//!   the same argument keeping the centre `clearance` off the wall;
//! * each constraint is ḣ ≥ −γ·h. With ḣ_j = 2(q − p_j)·(q̇ − ṗ_j), a
//!   cooperating neighbour (one running this filter) is trusted to take half:
//!   2(q − p_j)·z ≥ −(γ/2)·h_j. A neighbour that does not cooperate
//!   (distrusted, dead, silent, misbehaving) leaves the whole to us, and its
//!   estimated velocity w_j is accounted for: 2(q − p_j)·(z − w_j) ≥ −γ·h_j;
//! * hard limits on the command: V ∈ [v_min, v_max], |ω| ≤ ω_max, the change
//!   from the previous command at most (a_max, α_max)·dt, and the wheels'
//!   rim speed |V| + (L/2)·|ω| ≤ r·Ω_max.
//!
//! The objective, ‖z − z_nom‖² = (V − V_nom)² + l²·(ω − ω_nom)², is the
//! Robotarium's (the distance between the single-integrator velocities of
//! q), so the problem is a 2-variable QP over a convex polygon, solved
//! exactly: the speed box is clipped by every other half-plane in turn
//! (O(m·vertices) for m constraints, m ≤ about 20, with barriers that cannot
//! bind within the limits dropped first), and the answer is the nominal
//! point if it is inside, else the nearest point of the polygon's boundary.
//! docs/model.md gives the measurement against a general QP crate and why
//! this was kept.
//!
//! When the barriers cannot all be met within the limits (a neighbour faster
//! than the robot can get away from, or a crowd on every side), the barrier
//! constraints are relaxed by the smallest common margin that makes them
//! feasible (bisection), three times that margin for a neighbour that does
//! not cooperate ([`YIELD_WEIGHT`]), so the command is the least unsafe one
//! the robot can drive; the output says so.

use crate::evasion::{self, EscapeParams, EscapeScratch};
use swarm_common::Command;

/// The filter's tuning and the robot's limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyParams {
    /// `false` passes every command through untouched (the thesis).
    pub enabled: bool,
    /// D_s: centres are kept at least this far apart (m). Contact is at
    /// 2·r_robot = 0.16 m.
    pub safe_distance: f64,
    /// l: how far ahead of the axle the controlled point is (m).
    pub lookahead: f64,
    /// γ: how fast a barrier may be approached (1/s).
    pub gamma: f64,
    /// A robot's centre is kept this far inside the walls' centre region (m).
    pub wall_clearance: f64,
    /// Forward speed limits (m/s); a negative `v_min` lets the filter back off.
    pub v_min: f64,
    pub v_max: f64,
    /// Yaw-rate limit (rad/s).
    pub omega_max: f64,
    /// Largest change of V per second between commands (m/s²).
    pub accel_max: f64,
    /// Largest change of ω per second between commands (rad/s²).
    pub yaw_accel_max: f64,
    /// r·Ω_max: the largest wheel rim speed (m/s); `f64::INFINITY` for none.
    pub rim_speed_max: f64,
    /// L/2: half the axle length (m).
    pub half_axle: f64,
    /// How far ahead the escape from a robot that does not cooperate looks
    /// (s; 0: no escape, the barriers alone). See [`crate::evasion`].
    pub escape_horizon: f64,
    /// The escape starts when the current motion would keep less than this
    /// beyond the safe distance to such a robot (m).
    pub escape_margin: f64,
}

impl Default for SafetyParams {
    /// Off; when on, 0.2 m between centres (a 4 cm margin over contact),
    /// l = 3 cm, γ = 3/s, and the small robot's limits with the project's
    /// command saturation (v_max 0.29 m/s, ω_max 3 rad/s).
    fn default() -> Self {
        Self {
            enabled: false,
            safe_distance: 0.2,
            lookahead: 0.03,
            gamma: 3.0,
            wall_clearance: 0.01,
            v_min: -0.29,
            v_max: 0.29,
            omega_max: 3.0,
            accel_max: 2.0,
            yaw_accel_max: 30.0,
            rim_speed_max: 0.016 * 31.0,
            half_axle: 0.04,
            escape_horizon: 4.0,
            escape_margin: 0.05,
        }
    }
}

/// A sensed neighbour, in the filtering robot's frame (x ahead, y left).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbour {
    /// Its centre relative to ours (m).
    pub offset: [f64; 2],
    /// Its velocity over the ground, in our axes (m/s); used only when it
    /// does not cooperate. Zero when unknown.
    pub velocity: [f64; 2],
    /// Its velocity as this robot's board follows it (its own claim when
    /// one came this tick), in our axes (m/s): what the escape predicts it
    /// from ([`crate::evasion`]). Zero when unknown.
    pub motion: [f64; 2],
    /// Trusted, and not caught breaking its barrier, whether or not heard
    /// from lately: the escape does not run from a trusted robot unless it
    /// comes on faster than its half of the barrier allows.
    pub trusted: bool,
    /// Whether it runs this filter too (honest, trusted and alive).
    pub cooperative: bool,
}

/// The centre region of the arena: where robot centres may be (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    pub x_min: f64,
    pub x_max: f64,
    pub y_min: f64,
    pub y_max: f64,
}

/// What the filter needs for one robot and one tick.
#[derive(Clone, Copy, Debug)]
pub struct SafetyInput<'a> {
    /// The field's command.
    pub nominal: Command,
    /// The command sent last tick (the acceleration limits start from it).
    pub previous: Command,
    /// Own pose `[x, y, θ]` in the arena (estimated); only the walls use it.
    pub pose: [f64; 3],
    pub neighbours: &'a [Neighbour],
    /// The walls, if they are to be respected.
    pub walls: Option<Bounds>,
    /// Tick length (s).
    pub dt: f64,
}

/// The filtered command.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyOutput {
    pub command: Command,
    /// A barrier changed the command (the nominal one, within the limits,
    /// would have broken one). Limits alone do not count.
    pub intervened: bool,
    /// `false`: the barriers could not all be met within the limits and
    /// were relaxed by the smallest common margin.
    pub feasible: bool,
}

/// n·z ≥ b, with ‖n‖ = 1 (so slack is in metres per second of q).
#[derive(Clone, Copy, Debug)]
struct HalfPlane {
    n: [f64; 2],
    b: f64,
    /// A barrier to a neighbour that does not cooperate: relaxed
    /// [`YIELD_WEIGHT`] times as much as the others when they must be.
    yields: bool,
}

impl HalfPlane {
    fn slack(&self, z: [f64; 2]) -> f64 {
        self.n[0] * z[0] + self.n[1] * z[1] - self.b
    }
}

/// Rounding allowance on a constraint (m/s).
const TOLERANCE: f64 = 1e-10;

/// When the barriers cannot all be met, a barrier to a neighbour that does
/// not cooperate is relaxed this many times the common margin. A cooperating
/// neighbour counts on this robot for its half of their barrier, so breaking
/// it hands the squeeze on; a forced robot pushing into a crowd broke its
/// barrier anyway. Relaxing all alike let the pushed robot shove its
/// neighbours: 117 honest–honest contacts over 80 forced-path runs on
/// 8-robot grids (21 with 3, 13 with the non-cooperating barriers relaxed
/// alone, which on 20-robot grids let the forced robot push a robot
/// through the crowd: 130 against 71 over 70 runs; 86 with 3).
const YIELD_WEIGHT: f64 = 3.0;

/// Bisection steps when the barriers must be relaxed (the margin resolved to
/// 2⁻³⁰ of its bound, below a micrometre per second).
const RELAX_STEPS: usize = 30;

/// The filter's scratch space: nothing allocates once it has seen the
/// largest neighbourhood, or from the start when made [`Self::for_neighbours`].
#[derive(Clone, Debug, Default)]
pub struct SafetyFilter {
    /// This call's allowed V and ω ranges (speed, rate and acceleration).
    v_window: (f64, f64),
    omega_window: (f64, f64),
    hard: Vec<HalfPlane>,
    barriers: Vec<HalfPlane>,
    /// Scratch: the feasible polygon, and the next clip of it.
    polygon: Vec<[f64; 2]>,
    clipped: Vec<[f64; 2]>,
    /// The direction of last call's escape, if it escaped.
    escape_direction: Option<f64>,
    /// The escape's working space; its `threats`, per neighbour: escaped
    /// this call. The escape plans past such a
    /// robot over seconds where the barrier sees only this instant (and
    /// held it in the intruder's path); its barrier is left out.
    escape: EscapeScratch,
}

impl SafetyFilter {
    pub fn new() -> Self {
        Self::default()
    }

    /// A filter whose scratch already holds `neighbours` neighbours and the
    /// walls, so that it never allocates for up to that many.
    pub fn for_neighbours(neighbours: usize) -> Self {
        // The speed box, the rim-speed limits and the walls.
        const HARD: usize = 8;
        const WALLS: usize = 4;
        let planes = HARD + WALLS + neighbours;
        Self {
            hard: Vec::with_capacity(HARD),
            barriers: Vec::with_capacity(WALLS + neighbours),
            // Each clip adds at most one vertex to the speed box's four.
            polygon: Vec::with_capacity(4 + planes),
            clipped: Vec::with_capacity(4 + planes),
            escape: EscapeScratch::for_neighbours(neighbours),
            ..Self::default()
        }
    }

    /// The command closest to `input.nominal` (in the metric of q's
    /// velocity) that keeps every barrier within the limits.
    pub fn filter(&mut self, params: &SafetyParams, input: &SafetyInput<'_>) -> SafetyOutput {
        let untouched = SafetyOutput {
            command: input.nominal,
            intervened: false,
            feasible: true,
        };
        let l = params.lookahead;
        let nominal = input.nominal;
        // Nothing escaped unless this call escapes (below).
        self.escape.threats.clear();
        self.escape.threats.resize(input.neighbours.len(), false);
        let previous_escape = self.escape_direction.take();
        if !params.enabled || l.is_nan() || l <= 0.0 {
            return untouched;
        }
        if !(nominal.v_ref.is_finite() && nominal.omega_ref.is_finite()) {
            return SafetyOutput {
                command: Command::STOP,
                ..untouched
            };
        }
        let escape = evasion::escape(
            &EscapeParams {
                horizon: params.escape_horizon,
                margin: params.escape_margin,
                safe_distance: params.safe_distance,
                lookahead: params.lookahead,
                gamma: params.gamma,
                v_max: params.v_max,
                omega_max: params.omega_max,
            },
            input.pose,
            nominal,
            previous_escape,
            input.neighbours,
            input.walls,
            &mut self.escape,
        );
        self.escape_direction = escape.map(|e| e.direction);
        let escaping = escape.is_some();
        let nominal = escape.map_or(nominal, |e| e.command);
        let untouched = SafetyOutput {
            intervened: escaping,
            ..untouched
        };
        self.set_limits(params, input);
        let z_nominal = [nominal.v_ref, l * nominal.omega_ref];
        let reach = self.reach();
        self.set_barriers(params, input, reach);

        // Candidates meet constraints to within TOLERANCE; the speed and
        // rate windows are met exactly.
        let ((v_lo, v_hi), (w_lo, w_hi)) = (self.v_window, self.omega_window);
        let to_command = |z: [f64; 2]| Command {
            v_ref: z[0].clamp(v_lo, v_hi),
            omega_ref: (z[1] / l).clamp(w_lo, w_hi),
        };
        let Some(limited) = self.solve(z_nominal, false, 0.0) else {
            // The limits contradict each other (a previous command far
            // outside them): hold the nominal inside the speed box.
            return SafetyOutput {
                command: Command {
                    v_ref: nominal.v_ref.clamp(params.v_min, params.v_max),
                    omega_ref: nominal.omega_ref.clamp(-params.omega_max, params.omega_max),
                },
                intervened: false,
                feasible: false,
            };
        };
        let limited_command = if limited == z_nominal {
            nominal
        } else {
            to_command(limited)
        };
        if self.barriers.iter().all(|h| h.slack(limited) >= -TOLERANCE) {
            return SafetyOutput {
                command: limited_command,
                ..untouched
            };
        }
        if let Some(z) = self.solve(z_nominal, true, 0.0) {
            return SafetyOutput {
                command: to_command(z),
                intervened: true,
                feasible: true,
            };
        }
        // Smallest common relaxation that is feasible; at `high` every
        // barrier is met by any command within the limits.
        let (mut low, mut high) = (0.0, 0.0f64);
        for h in &self.barriers {
            high = high.max(h.b + reach);
        }
        high += TOLERANCE;
        for _ in 0..RELAX_STEPS {
            let mid = 0.5 * (low + high);
            if self.solve(z_nominal, true, mid).is_some() {
                high = mid;
            } else {
                low = mid;
            }
        }
        let z = self.solve(z_nominal, true, high).unwrap_or(limited);
        SafetyOutput {
            command: to_command(z),
            intervened: true,
            feasible: false,
        }
    }

    /// Per neighbour of the last call: whether it was escaped
    /// ([`crate::evasion`]).
    pub fn escaped(&self) -> &[bool] {
        &self.escape.threats
    }

    /// The last call's constraints, `(n, b)` meaning n·z ≥ b with
    /// z = (V, l·ω) and ‖n‖ = 1: the limits first, then the barriers that can
    /// bind (for inspection, and for checking against a general QP solver).
    pub fn constraints(&self) -> impl Iterator<Item = ([f64; 2], f64)> + '_ {
        self.hard.iter().chain(&self.barriers).map(|h| (h.n, h.b))
    }

    /// Speed, rate, acceleration and wheel limits as half-planes in z.
    fn set_limits(&mut self, params: &SafetyParams, input: &SafetyInput<'_>) {
        let l = params.lookahead;
        let window = |previous: f64, step: f64, low: f64, high: f64| {
            let previous = if previous.is_finite() { previous } else { 0.0 };
            let (lo, hi) = ((previous - step).max(low), (previous + step).min(high));
            if lo <= hi {
                (lo, hi)
            } else {
                // Previous command outside the limits: the limits win.
                let held = previous.clamp(low, high);
                (held, held)
            }
        };
        let (v_lo, v_hi) = window(
            input.previous.v_ref,
            params.accel_max * input.dt,
            params.v_min,
            params.v_max,
        );
        let (w_lo, w_hi) = window(
            input.previous.omega_ref,
            params.yaw_accel_max * input.dt,
            -params.omega_max,
            params.omega_max,
        );
        self.v_window = (v_lo, v_hi);
        self.omega_window = (w_lo, w_hi);
        self.hard.clear();
        self.hard.extend([
            HalfPlane {
                n: [1.0, 0.0],
                b: v_lo,
                yields: false,
            },
            HalfPlane {
                n: [-1.0, 0.0],
                b: -v_hi,
                yields: false,
            },
            HalfPlane {
                n: [0.0, 1.0],
                b: l * w_lo,
                yields: false,
            },
            HalfPlane {
                n: [0.0, -1.0],
                b: -l * w_hi,
                yields: false,
            },
        ]);
        if params.rim_speed_max.is_finite() {
            // |V| + (L/2)|ω| ≤ rim, i.e. |z₀| + (L/2l)|z₁| ≤ rim.
            let k = params.half_axle / l;
            let norm = 1.0f64.hypot(k);
            for (sv, sw) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
                self.hard.push(HalfPlane {
                    n: [-sv / norm, -sw * k / norm],
                    b: -params.rim_speed_max / norm,
                    yields: false,
                });
            }
        }
    }

    /// The largest ‖z‖ within the speed box: no barrier with b ≤ −reach can
    /// bind.
    fn reach(&self) -> f64 {
        let (v_lo, v_hi) = (self.hard[0].b, -self.hard[1].b);
        let (w_lo, w_hi) = (self.hard[2].b, -self.hard[3].b);
        v_lo.abs().max(v_hi.abs()).hypot(w_lo.abs().max(w_hi.abs()))
    }

    fn set_barriers(&mut self, params: &SafetyParams, input: &SafetyInput<'_>, reach: f64) {
        let l = params.lookahead;
        let gamma = params.gamma;
        self.barriers.clear();
        let push = |n: [f64; 2], b: f64, yields: bool, barriers: &mut Vec<HalfPlane>| {
            if b > -reach && b.is_finite() {
                barriers.push(HalfPlane { n, b, yields });
            }
        };
        let radius = params.safe_distance + l;
        for (k, j) in input.neighbours.iter().enumerate() {
            if self.escape.threats.get(k) == Some(&true) {
                continue;
            }
            let delta = [l - j.offset[0], -j.offset[1]];
            let distance = delta[0].hypot(delta[1]);
            if !(distance > 1e-9 && distance.is_finite()) {
                continue;
            }
            let h = distance * distance - radius * radius;
            let n = [delta[0] / distance, delta[1] / distance];
            // 2Δ·z ≥ −γ' h (+ 2Δ·w), divided by 2‖Δ‖.
            let b = if j.cooperative {
                -0.5 * gamma * h / (2.0 * distance)
            } else {
                -gamma * h / (2.0 * distance) + n[0] * j.velocity[0] + n[1] * j.velocity[1]
            };
            push(n, b, !j.cooperative, &mut self.barriers);
        }
        let [x, y, theta] = input.pose;
        // An escape's plan stops at the walls already; their barriers, on
        // the point ahead of the axle, would hold a robot at a wall from
        // turning to run along it. (So an escaping robot may touch a wall
        // as it turns: the point ahead swings by up to v_max/(2·ω_max).)
        let escaping = self.escape_direction.is_some();
        if let Some(walls) = input.walls
            && !escaping
            && x.is_finite()
            && y.is_finite()
            && theta.is_finite()
        {
            let (c, s) = (theta.cos(), theta.sin());
            let (qx, qy) = (x + l * c, y + l * s);
            let margin = l + params.wall_clearance;
            // World velocity of q: (c·z₀ − s·z₁, s·z₀ + c·z₁).
            let walls = [
                ([c, -s], qx - walls.x_min - margin),
                ([-c, s], walls.x_max - margin - qx),
                ([s, c], qy - walls.y_min - margin),
                ([-s, -c], walls.y_max - margin - qy),
            ];
            for (n, h) in walls {
                push(n, -gamma * h, false, &mut self.barriers);
            }
        }
    }

    /// argmin ‖z − target‖² over the limits (and the barriers, relaxed by
    /// `relax`, if `with_barriers`); `None` if that set is empty.
    ///
    /// The feasible set is a convex polygon: the speed box clipped by every
    /// other half-plane in turn (O(m·vertices)). The target if it is inside,
    /// else the nearest point of the polygon's boundary.
    fn solve(&mut self, target: [f64; 2], with_barriers: bool, relax: f64) -> Option<[f64; 2]> {
        let barriers = if with_barriers {
            self.barriers.len()
        } else {
            0
        };
        let plane = |filter: &Self, k: usize| -> HalfPlane {
            if k < filter.hard.len() {
                filter.hard[k]
            } else {
                let h = filter.barriers[k - filter.hard.len()];
                HalfPlane {
                    n: h.n,
                    b: h.b - relax * if h.yields { YIELD_WEIGHT } else { 1.0 },
                    yields: h.yields,
                }
            }
        };
        let m = self.hard.len() + barriers;
        if (0..m).all(|k| plane(self, k).slack(target) >= -TOLERANCE) {
            return Some(target);
        }
        let (v_lo, v_hi) = (self.hard[0].b, -self.hard[1].b);
        let (w_lo, w_hi) = (self.hard[2].b, -self.hard[3].b);
        let mut polygon = std::mem::take(&mut self.polygon);
        let mut clipped = std::mem::take(&mut self.clipped);
        polygon.clear();
        polygon.extend([[v_lo, w_lo], [v_hi, w_lo], [v_hi, w_hi], [v_lo, w_hi]]);
        for k in 4..m {
            clip(&polygon, plane(self, k), &mut clipped);
            std::mem::swap(&mut polygon, &mut clipped);
            if polygon.is_empty() {
                break;
            }
        }
        let nearest = nearest_on_boundary(&polygon, target);
        self.polygon = polygon;
        self.clipped = clipped;
        nearest
    }
}

/// The convex polygon `polygon` (vertices in order) cut by `h` into `out`;
/// vertices within [`TOLERANCE`] of the line are kept.
fn clip(polygon: &[[f64; 2]], h: HalfPlane, out: &mut Vec<[f64; 2]>) {
    out.clear();
    let count = polygon.len();
    for i in 0..count {
        let (a, b) = (polygon[i], polygon[(i + 1) % count]);
        let (sa, sb) = (h.slack(a), h.slack(b));
        let (a_in, b_in) = (sa >= -TOLERANCE, sb >= -TOLERANCE);
        if a_in {
            out.push(a);
        }
        if a_in != b_in {
            // The crossing of the exact line (the tolerance only decides
            // which vertices are kept).
            let t = if sa != sb {
                (sa / (sa - sb)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
}

/// The point of the polygon's boundary nearest to `target`; `None` for an
/// empty polygon.
fn nearest_on_boundary(polygon: &[[f64; 2]], target: [f64; 2]) -> Option<[f64; 2]> {
    let count = polygon.len();
    let mut best: Option<([f64; 2], f64)> = None;
    for i in 0..count {
        let (a, b) = (polygon[i], polygon[(i + 1) % count]);
        let edge = [b[0] - a[0], b[1] - a[1]];
        let length_sq = edge[0] * edge[0] + edge[1] * edge[1];
        let t = if length_sq > 0.0 {
            (((target[0] - a[0]) * edge[0] + (target[1] - a[1]) * edge[1]) / length_sq)
                .clamp(0.0, 1.0)
        } else {
            0.0
        };
        let z = [a[0] + t * edge[0], a[1] + t * edge[1]];
        let cost = (z[0] - target[0]).powi(2) + (z[1] - target[1]).powi(2);
        if best.is_none_or(|(_, c)| cost < c) {
            best = Some((z, cost));
        }
    }
    best.map(|(z, _)| z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn on() -> SafetyParams {
        SafetyParams {
            enabled: true,
            ..SafetyParams::default()
        }
    }

    const ARENA: Bounds = Bounds {
        x_min: 0.08,
        x_max: 2.92,
        y_min: 0.08,
        y_max: 2.92,
    };

    fn input<'a>(nominal: Command, pose: [f64; 3], neighbours: &'a [Neighbour]) -> SafetyInput<'a> {
        SafetyInput {
            nominal,
            previous: nominal,
            pose,
            neighbours,
            walls: Some(ARENA),
            dt: 0.05,
        }
    }

    fn cooperative(offset: [f64; 2]) -> Neighbour {
        Neighbour {
            offset,
            velocity: [0.0, 0.0],
            motion: [0.0, 0.0],
            trusted: true,
            cooperative: true,
        }
    }

    fn random_command(rng: &mut ChaCha8Rng, p: &SafetyParams) -> Command {
        Command {
            v_ref: rng.random_range(p.v_min..=p.v_max),
            omega_ref: rng.random_range(-p.omega_max..=p.omega_max),
        }
    }

    fn within_limits(p: &SafetyParams, previous: Command, c: Command, dt: f64) -> bool {
        let eps = 1e-9;
        c.v_ref >= p.v_min - eps
            && c.v_ref <= p.v_max + eps
            && c.omega_ref.abs() <= p.omega_max + eps
            && (c.v_ref - previous.v_ref).abs() <= p.accel_max * dt + eps
            && (c.omega_ref - previous.omega_ref).abs() <= p.yaw_accel_max * dt + eps
            && c.v_ref.abs() + p.half_axle * c.omega_ref.abs() <= p.rim_speed_max + eps
    }

    #[test]
    fn a_safe_command_passes_unchanged() {
        let p = on();
        let mut filter = SafetyFilter::new();
        let mut rng = ChaCha8Rng::seed_from_u64(0x5AFE);
        let far = [cooperative([0.9, 0.3]), cooperative([-0.5, -0.8])];
        let mut passed = 0;
        for _ in 0..2000 {
            let nominal = random_command(&mut rng, &p);
            let theta = rng.random_range(-PI..PI);
            let out = filter.filter(&p, &input(nominal, [1.5, 1.5, theta], &far));
            // Within the wheel limit it is bit for bit the nominal command.
            if nominal.v_ref.abs() + p.half_axle * nominal.omega_ref.abs() <= p.rim_speed_max {
                assert_eq!(out.command, nominal);
                passed += 1;
            }
            assert!(!out.intervened && out.feasible, "{out:?}");
        }
        assert!(passed > 1000, "{passed}");
        // Off: untouched even with a neighbour in contact ahead.
        let touching = [cooperative([0.1, 0.0])];
        let nominal = Command {
            v_ref: 0.29,
            omega_ref: 0.0,
        };
        let out = filter.filter(
            &SafetyParams::default(),
            &input(nominal, [1.5, 1.5, 0.0], &touching),
        );
        assert_eq!(out.command, nominal);
        assert!(!out.intervened);
    }

    #[test]
    fn a_robot_ahead_slows_it_and_one_behind_does_not() {
        let p = on();
        let mut filter = SafetyFilter::new();
        let full = Command {
            v_ref: 0.29,
            omega_ref: 0.0,
        };
        // 0.3 m dead ahead: the barrier caps the speed at γh/(4‖Δ‖), ‖Δ‖ = 0.27.
        let ahead = [cooperative([0.3, 0.0])];
        let from_rest = |pose, neighbours| SafetyInput {
            previous: Command::STOP,
            ..input(full, pose, neighbours)
        };
        let out = filter.filter(&p, &from_rest([1.5, 1.5, 0.0], &ahead));
        let (d, radius) = (0.27, p.safe_distance + p.lookahead);
        let cap = p.gamma * (d * d - radius * radius) / (4.0 * d);
        assert!(out.intervened && out.feasible);
        assert!((out.command.v_ref - cap).abs() < 1e-12, "{out:?} vs {cap}");
        assert!(out.command.omega_ref.abs() < 1e-12);
        // The same robot behind: driving away is always allowed.
        let behind = [cooperative([-0.3, 0.0])];
        let out = filter.filter(&p, &input(full, [1.5, 1.5, 0.0], &behind));
        assert_eq!(out.command, full);
        assert!(!out.intervened);
        // A wall ahead does the same: 0.1 m from the centre region's edge.
        let out = filter.filter(&p, &from_rest([ARENA.x_max - 0.1, 1.5, 0.0], &[]));
        let h: f64 = 0.1 - p.lookahead - (p.lookahead + p.wall_clearance);
        assert!(
            out.intervened && (out.command.v_ref - p.gamma * h).abs() < 1e-12,
            "{out:?}"
        );
    }

    #[test]
    fn the_output_is_the_exact_optimum_within_the_limits() {
        // Against dense sampling: no command that meets every constraint is
        // closer to the nominal one (in the metric of q's velocity). The
        // barriers' problem alone: no escape replacing the nominal command.
        let p = SafetyParams {
            escape_horizon: 0.0,
            ..on()
        };
        let l = p.lookahead;
        let mut filter = SafetyFilter::new();
        let mut rng = ChaCha8Rng::seed_from_u64(0x0971);
        let mut interventions = 0;
        for case in 0..300 {
            let neighbours: Vec<Neighbour> = (0..rng.random_range(0..=6))
                .map(|_| {
                    let (r, b) = (rng.random_range(0.2..0.5), rng.random_range(-PI..PI));
                    let velocity = [rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)];
                    Neighbour {
                        offset: [r * b.cos(), r * b.sin()],
                        velocity,
                        motion: velocity,
                        trusted: false,
                        cooperative: rng.random_bool(0.5),
                    }
                })
                .collect();
            let previous = random_command(&mut rng, &p);
            let nominal = random_command(&mut rng, &p);
            let pose = [
                rng.random_range(0.2..2.8),
                rng.random_range(0.2..2.8),
                rng.random_range(-PI..PI),
            ];
            let case_input = SafetyInput {
                previous,
                ..input(nominal, pose, &neighbours)
            };
            let out = filter.filter(&p, &case_input);
            assert!(
                within_limits(&p, previous, out.command, 0.05),
                "case {case}: {out:?} from {previous:?}"
            );
            if !out.feasible {
                continue;
            }
            interventions += usize::from(out.intervened);
            let cost = |c: Command| {
                (c.v_ref - nominal.v_ref).powi(2) + (l * (c.omega_ref - nominal.omega_ref)).powi(2)
            };
            let best = cost(out.command);
            let meets_all = |c: Command| {
                let z = [c.v_ref, l * c.omega_ref];
                within_limits(&p, previous, c, 0.05)
                    && filter.barriers.iter().all(|h| h.slack(z) >= -1e-9)
            };
            assert!(meets_all(out.command), "case {case}");
            for _ in 0..2000 {
                let c = Command {
                    v_ref: previous.v_ref + rng.random_range(-0.1..=0.1),
                    omega_ref: previous.omega_ref + rng.random_range(-1.5..=1.5),
                };
                if meets_all(c) {
                    assert!(cost(c) >= best - 1e-12, "case {case}: {c:?} beats {out:?}");
                }
            }
        }
        assert!(interventions > 30, "{interventions}");
    }

    /// Exact unicycle motion over `dt` at constant (V, ω).
    fn drive(pose: &mut [f64; 3], c: Command, dt: f64) {
        let [x, y, theta] = *pose;
        let turn = c.omega_ref * dt;
        let (dx, dy) = if turn.abs() < 1e-9 {
            (c.v_ref * dt * theta.cos(), c.v_ref * dt * theta.sin())
        } else {
            let r = c.v_ref / c.omega_ref;
            (
                r * ((theta + turn).sin() - theta.sin()),
                -r * ((theta + turn).cos() - theta.cos()),
            )
        };
        *pose = [x + dx, y + dy, theta + turn];
    }

    /// `other` as seen from `me`, in `me`'s frame.
    fn seen_from(
        me: [f64; 3],
        other: [f64; 3],
        velocity: [f64; 2],
        cooperative: bool,
    ) -> Neighbour {
        let (c, s) = (me[2].cos(), me[2].sin());
        let (dx, dy) = (other[0] - me[0], other[1] - me[1]);
        let velocity = [
            c * velocity[0] + s * velocity[1],
            -s * velocity[0] + c * velocity[1],
        ];
        Neighbour {
            offset: [c * dx + s * dy, -s * dx + c * dy],
            velocity,
            motion: velocity,
            trusted: cooperative,
            cooperative,
        }
    }

    fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    #[test]
    fn a_head_on_pair_keeps_the_safe_distance() {
        let p = on();
        let dt = 0.05;
        for offset in [0.0, 0.03, 0.12] {
            let mut poses = [[1.0, 1.5, 0.0], [2.0, 1.5 + offset, PI]];
            let mut previous = [Command::STOP; 2];
            let mut filters = [SafetyFilter::new(), SafetyFilter::new()];
            let mut closest = f64::INFINITY;
            let mut intervened = false;
            for _ in 0..400 {
                let mut commands = [Command::STOP; 2];
                for i in 0..2 {
                    let neighbour = [seen_from(poses[i], poses[1 - i], [0.0; 2], true)];
                    let nominal = Command {
                        v_ref: p.v_max,
                        omega_ref: 0.0,
                    };
                    let input = SafetyInput {
                        previous: previous[i],
                        ..input(nominal, poses[i], &neighbour)
                    };
                    let out = filters[i].filter(&p, &input);
                    intervened |= out.intervened;
                    commands[i] = out.command;
                }
                for i in 0..2 {
                    drive(&mut poses[i], commands[i], dt);
                }
                previous = commands;
                closest = closest.min(distance(poses[0], poses[1]));
            }
            assert!(intervened);
            assert!(
                closest >= p.safe_distance - 1e-3,
                "offset {offset}: {closest}"
            );
        }
    }

    #[test]
    fn a_robot_squeezed_by_a_non_cooperating_one_breaks_its_barrier_before_a_neighbours() {
        // A cooperating neighbour ahead, a robot not counted on closing in
        // from behind faster than the barriers allow: not every barrier can
        // be met. The one to the robot that does not cooperate gives three
        // times as much as the one the neighbour counts on. (The barriers
        // alone: the escape would drive off sideways.)
        let p = SafetyParams {
            escape_horizon: 0.0,
            ..on()
        };
        let coming = Neighbour {
            offset: [-0.24, 0.0],
            velocity: [0.1, 0.0],
            motion: [0.1, 0.0],
            trusted: false,
            cooperative: false,
        };
        let neighbours = [cooperative([0.24, 0.0]), coming];
        let mut filter = SafetyFilter::new();
        let out = filter.filter(&p, &input(Command::STOP, [1.5, 1.5, 0.0], &neighbours));
        assert!(out.intervened && !out.feasible, "{out:?}");
        let z = [out.command.v_ref, p.lookahead * out.command.omega_ref];
        // Each barrier's shortfall: b − n·z (> 0: broken by that much).
        let shortfall = |ahead: bool| {
            filter
                .constraints()
                .skip(filter.hard.len())
                .filter(|(n, _)| (n[0] < 0.0) == ahead && n[0].abs() > 0.99)
                .map(|(n, b)| b - n[0] * z[0] - n[1] * z[1])
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let (neighbour, chaser) = (shortfall(true), shortfall(false));
        assert!(neighbour > 1e-4, "{neighbour} {chaser} {out:?}");
        assert!(
            (chaser - 3.0 * neighbour).abs() < 1e-6,
            "{neighbour} {chaser}"
        );
    }

    #[test]
    fn a_non_cooperating_robot_driving_at_us_is_escaped() {
        // Robot 0 wants to stay put, facing across the intruder's path; the
        // intruder drives straight through where robot 0 stands, at 0.2 m/s.
        let dt = 0.05;
        let run = |p: SafetyParams, cooperative: bool| {
            let mut me = [1.5, 1.5, FRAC_PI_2];
            let mut intruder = [2.5, 1.5, PI];
            let mut previous = Command::STOP;
            let mut filter = SafetyFilter::new();
            let mut closest = f64::INFINITY;
            for _ in 0..200 {
                let velocity = [0.2 * intruder[2].cos(), 0.2 * intruder[2].sin()];
                let neighbour = [seen_from(me, intruder, velocity, cooperative)];
                let input = SafetyInput {
                    previous,
                    ..input(Command::STOP, me, &neighbour)
                };
                previous = filter.filter(&p, &input).command;
                drive(&mut me, previous, dt);
                drive(
                    &mut intruder,
                    Command {
                        v_ref: 0.2,
                        omega_ref: 0.0,
                    },
                    dt,
                );
                closest = closest.min(distance(me, intruder));
            }
            closest
        };
        let p = on();
        let barriers_only = SafetyParams {
            escape_horizon: 0.0,
            ..p
        };
        let escaped = run(barriers_only, false);
        assert!(escaped >= p.safe_distance - 1e-3, "{escaped}");
        // Meeting it halfway is not enough: it does not take its half.
        let halfway = run(barriers_only, true);
        assert!(halfway < p.safe_distance - 0.02, "{halfway}");
        // The escape sees that it does not, counted on or not, and gets
        // further out of its way than the barriers alone.
        for cooperative in [false, true] {
            let escaped_early = run(p, cooperative);
            assert!(escaped_early > escaped + 0.02, "{escaped_early} {escaped}");
        }
    }

    /// Robot 0 stands still, facing `facing`, at `me`; an intruder not
    /// counted on drives from `from` at 0.15 m/s through where it stands
    /// and on for 4 s. The closest the two come.
    fn intruded(p: &SafetyParams, me: [f64; 2], facing: f64, from: [f64; 2]) -> f64 {
        let dt = 0.05;
        let heading = (me[1] - from[1]).atan2(me[0] - from[0]);
        let mut me = [me[0], me[1], facing];
        let mut intruder = [from[0], from[1], heading];
        let mut previous = Command::STOP;
        let mut filter = SafetyFilter::new();
        let mut closest = f64::INFINITY;
        let speed = 0.15;
        for _ in 0..((4.0 + distance(me, intruder) / speed) / dt) as usize {
            let velocity = [speed * intruder[2].cos(), speed * intruder[2].sin()];
            let sensed = distance(me, intruder) < 0.5;
            let neighbour = [seen_from(me, intruder, velocity, false)];
            let input = SafetyInput {
                previous,
                ..input(Command::STOP, me, if sensed { &neighbour } else { &[] })
            };
            previous = filter.filter(p, &input).command;
            drive(&mut me, previous, dt);
            // The intruder stops at the walls too.
            let mut next = intruder;
            drive(
                &mut next,
                Command {
                    v_ref: speed,
                    omega_ref: 0.0,
                },
                dt,
            );
            if next[0] > ARENA.x_min
                && next[0] < ARENA.x_max
                && next[1] > ARENA.y_min
                && next[1] < ARENA.y_max
            {
                intruder = next;
            }
            closest = closest.min(distance(me, intruder));
        }
        closest
    }

    #[test]
    fn a_robot_at_a_wall_or_in_a_corner_escapes_one_driving_at_it() {
        let p = on();
        let (top, right) = (ARENA.y_max, ARENA.x_max);
        let mut worst = (f64::INFINITY, String::new());
        for facing in (0..8).map(|k| k as f64 * PI / 4.0) {
            for (place, me) in [
                ("open", [1.5, 1.5]),
                // As close as the wall's barrier lets a robot facing it
                // come, and a little further off.
                ("wall", [1.5, top - 0.04]),
                ("near wall", [1.5, top - 0.1]),
                ("corner", [right - 0.04, top - 0.04]),
                ("near corner", [right - 0.1, top - 0.1]),
            ] {
                for angle in [-100.0f64, -135.0, -160.0, -45.0, 0.0, 180.0] {
                    let a = angle.to_radians();
                    let from = [me[0] + 0.6 * a.cos(), me[1] + 0.6 * a.sin()];
                    if from[1] > top || from[0] > right {
                        continue;
                    }
                    let closest = intruded(&p, me, facing, from);
                    if closest < worst.0 {
                        worst = (
                            closest,
                            format!("{place}, facing {facing:.2}, from {angle}°"),
                        );
                    }
                }
            }
        }
        assert!(worst.0 > 2.0 * 0.08 + 0.02, "{worst:?}");
    }

    #[test]
    fn a_crowd_with_random_commands_never_gets_closer_than_the_safe_distance() {
        use world::proximity::{ProximityConfig, ProximityScan};
        let p = on();
        let dt = 0.05;
        let mut rng = ChaCha8Rng::seed_from_u64(0xC20D);
        // 40 robots in a 3 m × 3 m arena, at least 0.25 m apart.
        let mut poses: Vec<[f64; 3]> = Vec::new();
        while poses.len() < 40 {
            let candidate = [
                rng.random_range(0.3..2.7),
                rng.random_range(0.3..2.7),
                rng.random_range(-PI..PI),
            ];
            if poses.iter().all(|q| distance(*q, candidate) >= 0.25) {
                poses.push(candidate);
            }
        }
        let n = poses.len();
        let ids: Vec<u32> = (1..=n as u32).collect();
        let config = ProximityConfig {
            range_sigma: 0.0,
            bearing_sigma: 0.0,
            ..ProximityConfig::default()
        };
        let mut noise: Vec<ChaCha8Rng> = (0..n as u64).map(ChaCha8Rng::seed_from_u64).collect();
        let mut scan = ProximityScan::new();
        let mut filters = vec![SafetyFilter::new(); n];
        let mut previous = vec![Command::STOP; n];
        let mut nominal = vec![Command::STOP; n];
        let mut neighbours = Vec::new();
        let (mut closest, mut closest_wall, mut interventions) = (f64::INFINITY, f64::INFINITY, 0);
        for tick in 0..1200 {
            if tick % 20 == 0 {
                for c in &mut nominal {
                    *c = Command {
                        v_ref: rng.random_range(0.0..=p.v_max),
                        omega_ref: rng.random_range(-1.5..=1.5),
                    };
                }
            }
            let states: Vec<_> = poses
                .iter()
                .map(|q| swarm_common::RobotState::at_rest(q[0], q[1], q[2]))
                .collect();
            scan.sense(&ids, &states, &config, &mut noise);
            let mut commands = vec![Command::STOP; n];
            for i in 0..n {
                neighbours.clear();
                neighbours.extend(scan.detections(i).iter().map(|d| cooperative(d.offset())));
                let input = SafetyInput {
                    previous: previous[i],
                    ..input(nominal[i], poses[i], &neighbours)
                };
                let out = filters[i].filter(&p, &input);
                assert!(within_limits(&p, previous[i], out.command, dt));
                interventions += usize::from(out.intervened);
                commands[i] = out.command;
            }
            for (pose, c) in poses.iter_mut().zip(&commands) {
                drive(pose, *c, dt);
                closest_wall = closest_wall
                    .min(pose[0] - ARENA.x_min)
                    .min(ARENA.x_max - pose[0])
                    .min(pose[1] - ARENA.y_min)
                    .min(ARENA.y_max - pose[1]);
            }
            previous = commands;
            for i in 0..n {
                for j in i + 1..n {
                    closest = closest.min(distance(poses[i], poses[j]));
                }
            }
        }
        assert!(interventions > 1000, "{interventions}");
        assert!(closest >= p.safe_distance - 2e-3, "{closest}");
        assert!(closest_wall >= 0.0, "{closest_wall}");
    }
}
