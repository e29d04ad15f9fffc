//! The `World` through its public API: motion, walls, contacts, sensors,
//! noise streams and determinism.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_6, PI};
use swarm_common::robot_type::RobotKind;
use swarm_common::scenario::{Noise, RobotSpec, Scenario};
use swarm_common::{AgentId, Command, RobotState};
use world::World;

/// A default 3 × 2.25 m arena (dt 0.05 s, 10 sub-steps, r_robot 0.08 m)
/// with the given robots `(id, kind, [x, y, θ])`.
fn scenario(robots: &[(AgentId, RobotKind, [f64; 3])], seed: u64, sensor_scale: f64) -> Scenario {
    Scenario {
        seed,
        robots: robots
            .iter()
            .map(|&(id, kind, start)| RobotSpec { id, kind, start })
            .collect(),
        noise: Noise { sensor_scale },
        ..Scenario::default()
    }
}

fn run(world: &mut World, commands: &[Command], ticks: usize) {
    for _ in 0..ticks {
        world.sensors();
        world.step(commands);
    }
}

/// Commands that vary with robot and tick, turning and reversing.
fn wobbly(tick: u64, i: usize) -> Command {
    let t = tick as f64 * 0.05;
    Command {
        v_ref: 0.15 * (0.7 * t + i as f64).sin(),
        omega_ref: 1.5 * (1.3 * t + 0.5 * i as f64).cos(),
    }
}

#[test]
fn starts_at_rest_at_the_start_poses() {
    let s = scenario(
        &[
            (4, RobotKind::Small, [0.5, 0.6, 1.0]),
            (2, RobotKind::Large, [2.0, 1.0, -2.0]),
        ],
        1,
        1.0,
    );
    let w = World::new(&s);
    assert_eq!(w.tick(), 0);
    assert_eq!(w.robot_ids(), &[4, 2]);
    assert_eq!(
        w.states(),
        &[
            RobotState::at_rest(0.5, 0.6, 1.0),
            RobotState::at_rest(2.0, 1.0, -2.0)
        ]
    );
}

#[test]
fn straight_command_for_two_seconds_moves_point_two_metres_along_the_heading() {
    for kind in RobotKind::ALL {
        let mut w = World::new(&scenario(&[(1, kind, [1.0, 0.8, FRAC_PI_6])], 1, 1.0));
        run(
            &mut w,
            &[Command {
                v_ref: 0.1,
                omega_ref: 0.0,
            }],
            40,
        );
        assert_eq!(w.tick(), 40);
        let s = w.states()[0];
        let (dx, dy) = (s.x - 1.0, s.y - 0.8);
        assert!(
            (dx.hypot(dy) - 0.2).abs() < 0.2 * 0.03,
            "{kind}: moved {}",
            dx.hypot(dy)
        );
        assert!(
            (dy.atan2(dx) - FRAC_PI_6).abs() < 1e-9,
            "{kind}: off the heading"
        );
    }
}

#[test]
fn positive_yaw_rate_turns_counter_clockwise() {
    let mut w = World::new(&scenario(
        &[(1, RobotKind::Medium, [1.5, 1.0, FRAC_PI_2])],
        1,
        1.0,
    ));
    run(
        &mut w,
        &[Command {
            v_ref: 0.0,
            omega_ref: 1.0,
        }],
        20,
    );
    // One second at 1 rad/s from facing +y: facing about 90° + 57°.
    let theta = w.states()[0].theta;
    assert!((theta - (FRAC_PI_2 + 1.0)).abs() < 0.05, "θ = {theta}");
}

#[test]
fn a_robot_driving_into_a_wall_stops_r_robot_from_it() {
    let mut w = World::new(&scenario(&[(1, RobotKind::Small, [2.5, 1.0, 0.0])], 1, 1.0));
    run(
        &mut w,
        &[Command {
            v_ref: 0.25,
            omega_ref: 0.0,
        }],
        60,
    );
    let s = w.states()[0];
    assert_eq!(s.x, 3.0 - 0.08);
    assert!((s.y - 1.0).abs() < 1e-12);
    assert_eq!(
        w.wall_contacts(),
        &[1],
        "pressing against the wall is one contact"
    );
    // The wheels slip: the encoders still see 0.25 m/s on a 16 mm wheel.
    let r = w.sensors()[0];
    assert!(
        (r.wheel_left - 0.25 / 0.016).abs() < 0.4,
        "Ω_L = {}",
        r.wheel_left
    );
}

#[test]
fn head_on_robots_touch_once_and_never_pass_through() {
    // Ids out of order in the scenario: the report puts the smaller first.
    let s = scenario(
        &[
            (7, RobotKind::Small, [1.0, 1.0, 0.0]),
            (3, RobotKind::Large, [2.0, 1.0, PI]),
        ],
        1,
        1.0,
    );
    let mut w = World::new(&s);
    let drive = [Command {
        v_ref: 0.2,
        omega_ref: 0.0,
    }; 2];
    let mut events = Vec::new();
    for _ in 0..100 {
        let report = w.step(&drive);
        events.extend(report.new_contacts);
        let d = w.pair_distance_min(&[true, true]);
        assert!(d > 0.16 - 1e-9, "tick {}: centres {d} apart", report.tick);
        assert!(
            w.states()[0].x < w.states()[1].x,
            "tick {}: passed through",
            report.tick
        );
    }
    assert_eq!(events, vec![(3, 7)]);
    assert_eq!(w.in_contact(), &[(0, 1)], "still pressing at the end");
    // Same speed towards each other and symmetric pushes (the bodies are
    // kinematic, no masses): they meet, and stay, near the midpoint x = 1.5.
    let mid = (w.states()[0].x + w.states()[1].x) / 2.0;
    assert!((mid - 1.5).abs() < 0.01, "contact at {mid}");
}

#[test]
fn step_reports_the_tick_reached() {
    let mut w = World::new(&scenario(&[(1, RobotKind::Small, [1.0, 1.0, 0.0])], 1, 1.0));
    assert_eq!(w.step(&[Command::STOP]).tick, 1);
    assert_eq!(w.step(&[Command::STOP]).tick, 2);
    assert_eq!(w.tick(), 2);
}

#[test]
fn pair_distance_min_uses_the_include_mask() {
    let s = scenario(
        &[
            (1, RobotKind::Small, [1.0, 1.0, 0.0]),
            (2, RobotKind::Small, [1.3, 1.0, 0.0]),
            (3, RobotKind::Small, [1.0, 1.4, 0.0]),
        ],
        1,
        1.0,
    );
    let w = World::new(&s);
    assert!((w.pair_distance_min(&[true; 3]) - 0.3).abs() < 1e-12);
    assert!((w.pair_distance_min(&[false, true, true]) - 0.5).abs() < 1e-12);
    assert_eq!(w.pair_distance_min(&[true, false, false]), f64::INFINITY);
}

#[test]
fn noiseless_sensors_read_the_true_motion() {
    let mut w = World::new(&scenario(&[(1, RobotKind::Small, [1.0, 1.0, 0.0])], 1, 0.0));
    let first = w.sensors()[0];
    assert_eq!(
        (first.tick, first.robot, first.accel, first.gyro),
        (0, 1, 0.0, 0.0)
    );
    assert_eq!((first.wheel_left, first.wheel_right), (0.0, 0.0));
    let cmd = [Command {
        v_ref: 0.1,
        omega_ref: 0.4,
    }];
    let mut v_prev = 0.0;
    for k in 1..=40 {
        w.step(&cmd);
        let s = w.states()[0];
        let r = w.sensors()[0];
        assert_eq!(r.tick, k);
        assert_eq!(r.accel, (s.v - v_prev) / 0.05);
        assert_eq!(r.gyro, s.omega);
        v_prev = s.v;
    }
    // Settled: V 0.1, ω 0.4 → Ω_L = (0.1 − 0.016)/0.016 = 5.25, Ω_R = 7.25
    // rad/s, read to within one count (2π/360/0.05 = 0.35 rad/s).
    let r = w.sensors()[0];
    assert!(
        (r.wheel_left - 5.25).abs() <= 0.35 && (r.wheel_right - 7.25).abs() <= 0.35,
        "{r:?}"
    );
}

#[test]
fn same_seed_same_bits() {
    let s = Scenario::grid(20, 5).unwrap();
    let (mut a, mut b) = (World::new(&s), World::new(&s));
    for tick in 0..200 {
        let commands: Vec<Command> = (0..20).map(|i| wobbly(tick, i)).collect();
        assert_eq!(a.sensors(), b.sensors(), "tick {tick}");
        assert_eq!(a.step(&commands), b.step(&commands));
        let bits = |w: &World| -> Vec<[u64; 5]> {
            w.states()
                .iter()
                .map(|s| [s.x, s.y, s.theta, s.v, s.omega].map(f64::to_bits))
                .collect()
        };
        assert_eq!(bits(&a), bits(&b), "tick {tick}");
    }
    // The run did something worth comparing.
    let moved: Vec<f64> = a
        .states()
        .iter()
        .zip(&s.robots)
        .map(|(st, r)| (st.x - r.start[0]).hypot(st.y - r.start[1]))
        .collect();
    assert!(
        moved.iter().all(|&d| d > 1e-3) && moved.iter().any(|&d| d > 0.1),
        "{moved:?}"
    );
}

#[test]
fn another_seed_changes_the_noise_not_the_physics() {
    let (s5, s6) = (Scenario::grid(4, 5).unwrap(), Scenario::grid(4, 6).unwrap());
    let (mut a, mut b) = (World::new(&s5), World::new(&s6));
    for tick in 0..50 {
        let commands: Vec<Command> = (0..4).map(|i| wobbly(tick, i)).collect();
        let (ra, rb) = (a.sensors(), b.sensors());
        for (x, y) in ra.iter().zip(&rb) {
            assert_ne!(x.accel, y.accel, "tick {tick}");
            assert_ne!(x.gyro, y.gyro, "tick {tick}");
        }
        a.step(&commands);
        b.step(&commands);
        assert_eq!(a.states(), b.states());
    }
}

#[test]
fn adding_a_robot_leaves_the_others_readings_alone() {
    let two = [
        (1, RobotKind::Small, [0.5, 0.5, 0.0]),
        (2, RobotKind::Medium, [1.0, 1.5, 0.0]),
    ];
    let mut three = two.to_vec();
    three.insert(1, (9, RobotKind::Large, [2.5, 1.0, 0.0]));
    let (mut a, mut b) = (
        World::new(&scenario(&two, 3, 1.0)),
        World::new(&scenario(&three, 3, 1.0)),
    );
    for tick in 0..50 {
        let (ra, rb) = (a.sensors(), b.sensors());
        assert_eq!((ra[0], ra[1]), (rb[0], rb[2]), "tick {tick}");
        a.step(&[wobbly(tick, 0), wobbly(tick, 1)]);
        b.step(&[wobbly(tick, 0), wobbly(tick, 9), wobbly(tick, 1)]);
    }
}

#[test]
fn readings_are_sampled_once_per_tick_however_often_they_are_asked_for() {
    let s = scenario(&[(1, RobotKind::Small, [1.0, 1.0, 0.0])], 8, 1.0);
    let (mut every, mut twice, mut odd) = (World::new(&s), World::new(&s), World::new(&s));
    let cmd = [Command {
        v_ref: 0.1,
        omega_ref: 0.2,
    }];
    for tick in 0..20 {
        let r = every.sensors();
        let first = twice.sensors();
        assert_eq!(
            first,
            twice.sensors(),
            "asking again gives the same readings"
        );
        assert_eq!(r, first);
        if tick % 2 == 1 {
            assert_eq!(r, odd.sensors(), "skipping ticks does not shift the noise");
        }
        every.step(&cmd);
        twice.step(&cmd);
        odd.step(&cmd);
    }
}

#[test]
fn non_finite_commands_are_taken_as_stop() {
    let mut w = World::new(&scenario(&[(1, RobotKind::Small, [1.0, 1.0, 0.5])], 1, 1.0));
    run(
        &mut w,
        &[Command {
            v_ref: f64::NAN,
            omega_ref: f64::INFINITY,
        }],
        10,
    );
    assert_eq!(w.states()[0], RobotState::at_rest(1.0, 1.0, 0.5));
}

#[test]
fn set_state_moves_the_robot_and_spins_its_wheels() {
    let mut w = World::new(&scenario(&[(1, RobotKind::Small, [1.0, 1.0, 0.0])], 1, 0.0));
    let moving = RobotState {
        x: 1.2,
        y: 0.9,
        theta: 0.0,
        v: 0.1,
        omega: 0.0,
    };
    w.set_state(0, moving);
    assert_eq!(w.states()[0], moving);
    assert_eq!(w.wheel_speeds(0), [0.1 / 0.016; 2]);
    // Already at the commanded speed: one tick covers exactly V·T.
    w.step(&[Command {
        v_ref: 0.1,
        omega_ref: 0.0,
    }]);
    assert!(
        (w.states()[0].x - (1.2 + 0.005)).abs() < 1e-12,
        "x = {}",
        w.states()[0].x
    );
}

#[test]
#[should_panic(expected = "World::step at tick 0 needs one command per robot")]
fn a_missing_command_is_a_caller_bug() {
    let mut w = World::new(&scenario(&[(1, RobotKind::Small, [1.0, 1.0, 0.0])], 1, 1.0));
    w.step(&[]);
}

#[test]
fn a_cloned_world_continues_bit_identically() {
    let s = Scenario::grid(9, 2).unwrap();
    let mut a = World::new(&s);
    let commands = |tick| -> Vec<Command> { (0..9).map(|i| wobbly(tick, i)).collect() };
    for tick in 0..50 {
        a.sensors();
        a.step(&commands(tick));
    }
    let mut b = a.clone();
    for tick in 50..100 {
        assert_eq!(a.sensors(), b.sensors());
        assert_eq!(a.step(&commands(tick)), b.step(&commands(tick)));
        assert_eq!(a.states(), b.states());
    }
}
