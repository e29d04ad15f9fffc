//! The world puts each robot's proximity detections and the ids its radio
//! reaches into its sensor packet (issue 10), from the true poses, with
//! per-robot noise; with sensing off the slots stay empty.

use swarm_common::scenario::{Scaling, Scenario};
use swarm_common::{MAX_DETECTIONS, RobotState};
use world::World;

/// Five robots: robot 1 at (1, 1) heading +y, robot 2 0.3 m ahead of it,
/// robot 3 0.45 m to its left, robot 4 1.0 m behind (radio, not board),
/// robot 5 far away.
fn placed(scaling: Scaling) -> World {
    let scenario = Scenario {
        scaling,
        ..Scenario::thesis_fig56()
    };
    let mut world = World::new(&scenario);
    let poses = [
        (1.0, 1.0, std::f64::consts::FRAC_PI_2),
        (1.0, 1.3, 0.0),
        (0.55, 1.0, 0.0),
        (1.0, 0.0, 0.0),
        (2.5, 2.5, 0.0),
    ];
    for (i, (x, y, theta)) in poses.into_iter().enumerate() {
        world.set_state(i, RobotState::at_rest(x, y, theta));
    }
    world
}

#[test]
fn packets_carry_what_the_board_senses_and_whom_the_radio_reaches() {
    let mut world = placed(Scaling::default());
    let packets = world.sensors();
    let d = packets[0].proximity.detections();
    assert_eq!(d.iter().map(|d| d.id).collect::<Vec<_>>(), [2, 3], "{d:?}");
    // 5 mm and 1° of noise around the truth.
    assert!((d[0].range - 0.3).abs() < 0.03 && d[0].bearing.abs() < 0.1);
    assert!((d[1].range - 0.45).abs() < 0.03);
    assert!((d[1].bearing - std::f64::consts::FRAC_PI_2).abs() < 0.1);
    assert!(d.len() <= MAX_DETECTIONS);
    // Radio reach (r_vis = 1.2 m): true distances, nearest first.
    assert_eq!(packets[0].in_reach.ids(), &[2, 3, 4]);
    assert!(packets[4].proximity.detections().is_empty());
    // Robot 2 sees robot 1 behind it (it heads +x; robot 1 is at −y).
    let back = packets[1].proximity.detections()[0];
    assert_eq!(back.id, 1);
    assert!((back.bearing + std::f64::consts::FRAC_PI_2).abs() < 0.1);
}

#[test]
fn readings_are_reproducible_and_empty_without_sensing() {
    let a = placed(Scaling::default()).sensors();
    let b = placed(Scaling::default()).sensors();
    assert_eq!(a, b, "same seed, same poses, same readings");
    for p in placed(Scaling::thesis_only()).sensors() {
        assert!(p.proximity.detections().is_empty() && p.in_reach.ids().is_empty());
    }
    // The other sensors do not depend on the proximity board.
    let thesis = placed(Scaling::thesis_only()).sensors();
    for (p, q) in a.iter().zip(&thesis) {
        assert_eq!(
            [p.accel, p.gyro, p.wheel_left, p.wheel_right],
            [q.accel, q.gyro, q.wheel_left, q.wheel_right]
        );
    }
}
