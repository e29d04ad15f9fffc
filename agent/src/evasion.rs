//! Getting out of the way of a robot that does not cooperate: the safety
//! layer's escape (docs/model.md, "Beyond the thesis").
//!
//! The barriers of [`crate::safety`] change the field's command as little as
//! possible, which is right for neighbours that take their half, but a
//! robot that keeps driving at this one (forced, or simply not counted on)
//! is then only backed away from, straight ahead of it: a robot facing
//! across its path can only move its lookahead point sideways at l·ω_max,
//! and one that flees along the intruder's line runs ahead of it into a
//! wall or a crowd. Minimal change cannot plan an escape; this does.
//!
//! When a moving neighbour not counted on (or not keeping its half of the
//! barrier) would come within the safe distance plus a margin over the
//! next few seconds if this robot drove the field's command, that command
//! is replaced by the best of a few escapes: every heading in steps of
//! 22.5°, driven forward or backward at full speed after turning to it at
//! the yaw-rate limit, the motion stopping at the walls. Each is scored by
//! the smallest clearance it keeps over the horizon to every sensed
//! neighbour, these moving on at their sensed velocities (and stopping at
//! the walls too); among those within a centimetre of the best, the one
//! nearest last tick's escape (or, at the start, the field's motion) is
//! steered. The barriers then filter it like any nominal command, less the
//! barriers to the robots escaped and to the walls, which the plan has
//! already seen further ahead than they can ([`crate::safety`]).

use crate::evidence::{Barrier, approach_speed};
use crate::safety::{Bounds, Neighbour};
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use swarm_common::Command;
use swarm_common::angle::wrap;

/// The escape's tuning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EscapeParams {
    /// How far ahead motions are compared (s); 0 turns the escape off.
    pub horizon: f64,
    /// An escape starts when the clearance kept at the field's command would
    /// fall below this (m, beyond the safe distance).
    pub margin: f64,
    pub safe_distance: f64,
    /// The barriers' look-ahead l (m) and rate γ (1/s): a neighbour coming
    /// faster than its half of the barrier allows is not keeping it.
    pub lookahead: f64,
    pub gamma: f64,
    pub v_max: f64,
    pub omega_max: f64,
}

/// Headings compared (the circle in equal steps).
const HEADINGS: usize = 16;

/// Time step of the comparison (s).
const STEP_S: f64 = 0.1;

/// A neighbour coming at the robot slower than this (m/s) is as good as
/// standing, which the barriers alone keep clear of.
const MOVING: f64 = 0.02;

/// Escapes whose clearances differ by less than this (m) count as equal.
const EQUAL_CLEARANCE: f64 = 0.01;

/// How much closer than the safe distance an escape may plan to come to a
/// cooperating neighbour that is not coming at it (m): that one's barrier
/// makes it give way. Without it a robot in a crowd has no escape that
/// clears everyone and none is chosen.
const GIVES_WAY: f64 = 0.05;

/// Heading gain of the escape (rad/s per rad).
const HEADING_GAIN: f64 = 4.0;

/// A candidate motion: after `turn_s` of turning, the robot's centre moves
/// at `velocity` (world axes, m/s).
#[derive(Clone, Copy, Debug)]
struct Motion {
    velocity: [f64; 2],
    turn_s: f64,
}

/// A sensed neighbour as the escape sees it, in world axes: where it is,
/// how it moves, when it stops at a wall (s), and how much closer than the
/// safe distance an escape may plan to come to it (m). Worked out once per
/// call, not at every step of every candidate.
#[derive(Clone, Copy, Debug, Default)]
struct Seen {
    at: [f64; 2],
    velocity: [f64; 2],
    stops_after: f64,
    allowance: f64,
}

/// The escape's working space, kept between calls so that nothing
/// allocates once it has seen the largest neighbourhood.
#[derive(Clone, Debug, Default)]
pub struct EscapeScratch {
    /// Per neighbour of the last call: escaped (see [`escape`]).
    pub threats: Vec<bool>,
    seen: Vec<Seen>,
}

impl EscapeScratch {
    /// Scratch that holds `neighbours` without growing.
    pub fn for_neighbours(neighbours: usize) -> Self {
        Self {
            threats: Vec::with_capacity(neighbours),
            seen: Vec::with_capacity(neighbours),
        }
    }
}

/// An escape: the command, and the direction (world, rad) the robot is to
/// move in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Escape {
    pub command: Command,
    pub direction: f64,
}

/// The escape, if one is needed; `scratch.threats` is set to which
/// neighbours it escapes (all false without one). `pose` is the robot's `[x, y, θ]`,
/// neighbours in its frame; `previous` the direction of last tick's
/// escape, kept among equally good ones so that the robot does not turn
/// back and forth between them.
pub fn escape(
    params: &EscapeParams,
    pose: [f64; 3],
    nominal: Command,
    previous: Option<f64>,
    neighbours: &[Neighbour],
    walls: Option<Bounds>,
    scratch: &mut EscapeScratch,
) -> Option<Escape> {
    let EscapeScratch { threats, seen } = scratch;
    threats.clear();
    threats.resize(neighbours.len(), false);
    let [x, y, theta] = pose;
    if !(params.horizon > 0.0 && x.is_finite() && y.is_finite() && theta.is_finite()) {
        return None;
    }
    let (c, s) = (theta.cos(), theta.sin());
    let to_world = |v: [f64; 2]| [c * v[0] - s * v[1], s * v[0] + c * v[1]];
    // What the field's command would do.
    let planned = Motion {
        velocity: to_world([nominal.v_ref, 0.0]),
        turn_s: 0.0,
    };
    let barrier = Barrier {
        safe_distance: params.safe_distance,
        lookahead: params.lookahead,
        gamma: params.gamma,
    };
    // Coming at this robot: not counted on, or not keeping its half. One
    // passing by or driving away is not escaped (were it, the robot would
    // flee on after the danger and into its neighbours).
    let coming = |j: &Neighbour| {
        let d = j.offset[0].hypot(j.offset[1]);
        let approach = approach_speed(j.offset, j.motion);
        let half = barrier.half_speed(d);
        approach > MOVING && (!j.trusted || approach > half.max(0.0))
    };
    // A cooperating neighbour that is not coming at it gives way too.
    let allowance = |j: &Neighbour| {
        if j.cooperative && !coming(j) {
            GIVES_WAY
        } else {
            0.0
        }
    };
    seen.clear();
    seen.extend(neighbours.iter().map(|j| {
        let o = to_world(j.offset);
        let velocity = to_world(j.motion);
        let at = [x + o[0], y + o[1]];
        Seen {
            at,
            velocity,
            stops_after: walls.map_or(f64::INFINITY, |b| room_along(b, at, velocity)),
            allowance: allowance(j),
        }
    }));
    for ((threat, j), sighting) in threats.iter_mut().zip(neighbours).zip(seen.iter()) {
        let alone = Seen {
            allowance: 0.0,
            ..*sighting
        };
        *threat = coming(j) && clearance(params, [x, y], planned, &[alone], walls) < params.margin;
    }
    if !threats.contains(&true) {
        return None;
    }
    // (clearance, cost, direction, heading, backward)
    let mut best: Option<(f64, f64, f64, f64, bool)> = None;
    let mut consider = |direction: f64, heading: f64, backward: bool, motion: Motion| {
        let kept = clearance(params, [x, y], motion, seen, walls);
        let cost = match previous {
            Some(previous) => wrap(direction - previous).abs(),
            None => {
                let wanted = planned.velocity;
                (motion.velocity[0] - wanted[0]).powi(2) + (motion.velocity[1] - wanted[1]).powi(2)
            }
        };
        let better = match best {
            None => true,
            Some((b, bc, ..)) => {
                kept > b + EQUAL_CLEARANCE || (kept > b - EQUAL_CLEARANCE && cost < bc)
            }
        };
        if better {
            best = Some((kept, cost, direction, heading, backward));
        }
    };
    for k in 0..HEADINGS {
        let direction = theta + TAU * k as f64 / HEADINGS as f64;
        let error = wrap(direction - theta);
        // Forward if it faces that way, else backward along the opposite
        // heading: never more than a quarter turn.
        let backward = error.abs() > FRAC_PI_2;
        let heading = if backward {
            wrap(direction + PI)
        } else {
            direction
        };
        let turn_s = wrap(heading - theta).abs() / params.omega_max;
        consider(
            direction,
            heading,
            backward,
            Motion {
                velocity: [
                    params.v_max * direction.cos(),
                    params.v_max * direction.sin(),
                ],
                turn_s,
            },
        );
    }
    let (kept, _, direction, heading, backward) = best?;
    let kept_planned = clearance(params, [x, y], planned, seen, walls);
    if kept <= kept_planned + EQUAL_CLEARANCE {
        threats.fill(false);
        return None;
    }
    let error = wrap(heading - theta);
    let v = params.v_max * error.cos().max(0.0);
    Some(Escape {
        command: Command {
            v_ref: if backward { -v } else { v },
            omega_ref: (HEADING_GAIN * error).clamp(-params.omega_max, params.omega_max),
        },
        direction,
    })
}

/// The smallest clearance beyond the safe distance that `motion` keeps to
/// `seen` over the horizon (m), each one's allowance added, the robot and
/// its neighbours stopping at the walls.
fn clearance(
    params: &EscapeParams,
    at: [f64; 2],
    motion: Motion,
    seen: &[Seen],
    walls: Option<Bounds>,
) -> f64 {
    let room = walls.map_or(f64::INFINITY, |b| room_along(b, at, motion.velocity));
    let steps = (params.horizon / STEP_S).ceil() as usize;
    let offset = |step: usize, j: &Seen| {
        let t = step as f64 * STEP_S;
        let moving = (t - motion.turn_s).max(0.0).min(room);
        let t_j = t.min(j.stops_after);
        [
            at[0] + motion.velocity[0] * moving - (j.at[0] + j.velocity[0] * t_j),
            at[1] + motion.velocity[1] * moving - (j.at[1] + j.velocity[1] * t_j),
        ]
    };
    let mut kept = f64::INFINITY;
    for j in seen {
        // The nearest approach by the squares, then `hypot` only where the
        // squares are within rounding of the nearest: the same minimum as
        // `hypot` at every step (monotone in the distance), at a fraction
        // of the cost.
        let mut nearest_sq = f64::INFINITY;
        for step in 1..=steps {
            let [dx, dy] = offset(step, j);
            nearest_sq = nearest_sq.min(dx * dx + dy * dy);
        }
        let within_rounding = nearest_sq * (1.0 + 1e-9);
        for step in 1..=steps {
            let [dx, dy] = offset(step, j);
            if dx * dx + dy * dy <= within_rounding {
                kept = kept.min(dx.hypot(dy) - params.safe_distance + j.allowance);
            }
        }
    }
    kept
}

/// How long (s) the centre can move at `velocity` from `at` before it
/// leaves the walls' centre region.
fn room_along(b: Bounds, at: [f64; 2], velocity: [f64; 2]) -> f64 {
    let along = |p: f64, v: f64, lo: f64, hi: f64| {
        let p = p.clamp(lo, hi);
        if v > 0.0 {
            (hi - p) / v
        } else if v < 0.0 {
            (lo - p) / v
        } else {
            f64::INFINITY
        }
    };
    along(at[0], velocity[0], b.x_min, b.x_max).min(along(at[1], velocity[1], b.y_min, b.y_max))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> EscapeParams {
        EscapeParams {
            horizon: 4.0,
            margin: 0.05,
            safe_distance: 0.2,
            lookahead: 0.03,
            gamma: 3.0,
            v_max: 0.29,
            omega_max: 3.0,
        }
    }

    const OPEN: Bounds = Bounds {
        x_min: 0.08,
        x_max: 2.92,
        y_min: 0.08,
        y_max: 2.92,
    };

    /// A neighbour in the robot's frame (the robot faces +x at the origin
    /// of its frame in these tests).
    fn neighbour(offset: [f64; 2], motion: [f64; 2], cooperative: bool) -> Neighbour {
        Neighbour {
            offset,
            velocity: motion,
            motion,
            trusted: cooperative,
            cooperative,
        }
    }

    fn run(
        pose: [f64; 3],
        nominal: Command,
        neighbours: &[Neighbour],
    ) -> (Option<Escape>, Vec<bool>) {
        let mut scratch = EscapeScratch::default();
        let out = escape(
            &params(),
            pose,
            nominal,
            None,
            neighbours,
            Some(OPEN),
            &mut scratch,
        );
        (out, scratch.threats)
    }

    /// The clearance by the squares is the clearance by `hypot` at every
    /// step, to the bit, walls or none, near ties included.
    #[test]
    fn the_clearance_is_the_least_distance_at_every_step_to_the_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0xC1EA);
        let p = params();
        let every_step = |at: [f64; 2], motion: Motion, seen: &[Seen], walls: Option<Bounds>| {
            let room = walls.map_or(f64::INFINITY, |b| room_along(b, at, motion.velocity));
            let mut kept = f64::INFINITY;
            for step in 1..=(p.horizon / STEP_S).ceil() as usize {
                let t = step as f64 * STEP_S;
                let moving = (t - motion.turn_s).max(0.0).min(room);
                let me = [
                    at[0] + motion.velocity[0] * moving,
                    at[1] + motion.velocity[1] * moving,
                ];
                for j in seen {
                    let t_j = t.min(j.stops_after);
                    let there = [j.at[0] + j.velocity[0] * t_j, j.at[1] + j.velocity[1] * t_j];
                    let d =
                        (me[0] - there[0]).hypot(me[1] - there[1]) - p.safe_distance + j.allowance;
                    kept = kept.min(d);
                }
            }
            kept
        };
        let velocity = |rng: &mut rand_chacha::ChaCha8Rng| {
            let (speed, heading): (f64, f64) =
                (rng.random_range(0.0..0.3), rng.random_range(0.0..6.3));
            [speed * heading.cos(), speed * heading.sin()]
        };
        for case in 0..2000 {
            let at = [rng.random_range(0.0..3.0), rng.random_range(0.0..3.0)];
            let motion = Motion {
                velocity: velocity(&mut rng),
                turn_s: rng.random_range(0.0..1.0),
            };
            let seen: Vec<Seen> = (0..rng.random_range(0..6))
                .map(|_| {
                    // Some neighbours moving with the robot: ties at every step.
                    let v = if rng.random_bool(0.2) {
                        motion.velocity
                    } else {
                        velocity(&mut rng)
                    };
                    Seen {
                        at: [
                            at[0] + rng.random_range(-0.6..0.6),
                            at[1] + rng.random_range(-0.6..0.6),
                        ],
                        velocity: v,
                        stops_after: if rng.random_bool(0.5) {
                            f64::INFINITY
                        } else {
                            rng.random_range(0.0..4.0)
                        },
                        allowance: [0.0, 0.05][rng.random_range(0..2)],
                    }
                })
                .collect();
            let walls = rng.random_bool(0.5).then_some(OPEN);
            let (want, got) = (
                every_step(at, motion, &seen, walls),
                clearance(&p, at, motion, &seen, walls),
            );
            assert_eq!(
                want.to_bits(),
                got.to_bits(),
                "case {case}: {want} vs {got}"
            );
        }
    }

    #[test]
    fn no_escape_without_a_robot_coming_at_it() {
        let pose = [1.5, 1.5, 0.0];
        // Standing neighbours, a cooperating one passing at its half, and
        // an intruder driving away: nothing to escape.
        let calm = [
            neighbour([0.3, 0.0], [0.0, 0.0], false),
            neighbour([0.0, 0.4], [0.05, 0.0], true),
            neighbour([-0.3, 0.0], [-0.15, 0.0], false),
        ];
        let (out, threats) = run(pose, Command::STOP, &calm);
        assert!(out.is_none(), "{out:?}");
        assert_eq!(threats, [false; 3]);
        // Off: no escape even from one driving straight at it.
        let coming = [neighbour([0.0, 0.4], [0.0, -0.15], false)];
        let mut scratch = EscapeScratch::default();
        let off = EscapeParams {
            horizon: 0.0,
            ..params()
        };
        assert!(
            escape(
                &off,
                pose,
                Command::STOP,
                None,
                &coming,
                Some(OPEN),
                &mut scratch
            )
            .is_none()
        );
    }

    #[test]
    fn a_robot_driving_at_its_side_is_escaped_along_its_axis() {
        // The intruder comes from the left (+y), at 0.15 m/s, straight at
        // the robot, which faces +x: it drives off along its own axis,
        // across the intruder's path, without turning first.
        let pose = [1.5, 1.5, 0.0];
        for (offset, cooperative) in [(0.45, false), (0.3, true)] {
            // Not counted on; or counted on but coming faster than its half
            // of the barrier allows (0.09 m/s at 0.3 m).
            let coming = [neighbour([0.0, offset], [0.0, -0.15], cooperative)];
            let (out, threats) = run(pose, Command::STOP, &coming);
            let out = out.expect("an escape");
            assert_eq!(threats, [true]);
            assert!(out.command.v_ref.abs() > 0.25, "{out:?}");
            let across = out.direction.cos().abs();
            assert!(across > 0.9, "{out:?}");
        }
        // A cooperating neighbour keeping its half is not escaped.
        let keeping = [neighbour([0.0, 0.3], [0.0, -0.05], true)];
        assert!(run(pose, Command::STOP, &keeping).0.is_none());
    }

    #[test]
    fn a_robot_near_a_corner_is_not_run_into_it() {
        // Facing the corner 0.1 m away in each axis, the intruder coming
        // along the diagonal behind it: running ahead of it into the corner
        // would be caught there; the escape runs along a wall, away from it.
        let pose = [
            OPEN.x_max - 0.1,
            OPEN.y_max - 0.1,
            std::f64::consts::FRAC_PI_4,
        ];
        let (c, s) = (pose[2].cos(), pose[2].sin());
        // 0.45 m behind it, coming at 0.15 m/s (in its frame: from −x).
        let coming = [neighbour([-0.45, 0.0], [0.15, 0.0], false)];
        let (out, _) = run(pose, Command::STOP, &coming);
        let out = out.expect("an escape");
        let corner = [c, s];
        let towards = out.direction.cos() * corner[0] + out.direction.sin() * corner[1];
        assert!(towards < 0.0, "{out:?}");
    }

    #[test]
    fn the_last_escape_is_kept_among_equal_ones() {
        // Straight at its side: forward and backward are as good; the one
        // taken last tick is kept.
        let pose = [1.5, 1.5, 0.0];
        let coming = [neighbour([0.0, 0.45], [0.0, -0.15], false)];
        let mut scratch = EscapeScratch::default();
        for previous in [0.0, PI] {
            let out = escape(
                &params(),
                pose,
                Command::STOP,
                Some(previous),
                &coming,
                Some(OPEN),
                &mut scratch,
            )
            .expect("an escape");
            assert!(
                wrap(out.direction - previous).abs() < 0.5,
                "{previous}: {out:?}"
            );
        }
    }
}
