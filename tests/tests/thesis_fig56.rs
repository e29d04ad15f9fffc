//! The built-in scenario is the thesis's Figures 56–59 experiment; these
//! tests hold the figures' story as numbers.

use launcher::sim::{self, SimOptions, SimResult};
use swarm_common::scenario::Scenario;

fn run(scenario: &Scenario) -> SimResult {
    sim::run(
        scenario,
        SimOptions {
            trace: true,
            ..Default::default()
        },
        |_, _| {},
    )
}

fn fig56() -> SimResult {
    run(&Scenario::thesis_fig56())
}

/// Indices in `agent_ids` order: robot 1 is index 0, robot 2 index 1.
const R1: usize = 0;
const R2: usize = 1;

#[test]
fn no_honest_collisions_and_robot_1_gets_through() {
    let scenario = Scenario::thesis_fig56();
    let r = run(&scenario);
    assert_eq!(
        r.summary.collisions, 0,
        "honest robots never touch: {:?}",
        r.summary
    );
    let trace = r.trace.unwrap();
    let goal = *scenario
        .forced_path(scenario.misbehaviour_of(1).unwrap())
        .last()
        .unwrap();
    let closest = trace
        .truth
        .iter()
        .map(|s| (s[R1].x - goal[0]).hypot(s[R1].y - goal[1]))
        .fold(f64::INFINITY, f64::min);
    assert!(
        closest < 0.1,
        "robot 1 reaches the upper-right end of its path: {closest:.3} m short"
    );
    // It got through the others, not around the arena: its path stays near the diagonal.
    let arrived = trace
        .truth
        .iter()
        .position(|s| (s[R1].x - goal[0]).hypot(s[R1].y - goal[1]) < 0.1)
        .unwrap();
    let max_off_track = trace.truth[..arrived]
        .iter()
        .map(|s| {
            let (x, y) = (s[R1].x - 0.2, s[R1].y - 0.2);
            let (dx, dy) = (2.6f64, 1.85f64);
            (x * dy - y * dx).abs() / dx.hypot(dy)
        })
        .fold(0.0, f64::max);
    assert!(
        max_off_track < 0.1,
        "robot 1 keeps to its diagonal: {max_off_track:.3} m off"
    );
}

#[test]
fn robot_2_distrusts_robot_1_when_close_then_trusts_again() {
    let r = fig56();
    let trace = r.trace.unwrap();
    let t21: Vec<f64> = trace.trust.iter().map(|t| t[R2][R1]).collect();
    let low = t21.iter().copied().fold(1.0, f64::min);
    assert!(
        low < 0.0,
        "robot 2's trust in robot 1 falls below 0 (min {low:.3})"
    );
    // It falls when robot 1 comes close to robot 2.
    let first_negative = t21.iter().position(|&t| t < 0.0).unwrap();
    let d = trace.truth[first_negative][R1].distance_to(&trace.truth[first_negative][R2]);
    assert!(
        d < 0.4,
        "trust turns negative while robot 1 is near robot 2 (distance {d:.2} m)"
    );
    let last = *t21.last().unwrap();
    assert!(
        last > 0.5,
        "trust recovers above 0.5 by the end (final {last:.3})"
    );
}

#[test]
fn honest_robots_keep_trusting_each_other() {
    let r = fig56();
    let s = &r.summary;
    for i in 1..5 {
        for j in 1..5 {
            if i != j {
                assert!(
                    s.trust_min[i][j] > 0.0,
                    "robot {}'s trust in robot {} stayed positive (min {:.3})",
                    i + 1,
                    j + 1,
                    s.trust_min[i][j]
                );
            }
        }
    }
}

#[test]
/// Figure 59: "Robot 2 asks for messages from robot 1 more often when the
/// trust is smaller": compared over the ticks robot 1 is visible to robot 2,
/// split at t21 = 0.
fn robot_2_asks_robot_1_more_often_while_distrusting_it() {
    let r = fig56();
    let trace = r.trace.unwrap();
    let (mut low, mut low_asked, mut high, mut high_asked) = (0u32, 0u32, 0u32, 0u32);
    for (k, t) in trace.trust.iter().enumerate() {
        let asked = trace.asked[k][R2].contains(&R1);
        // Only ticks where robot 1 is a candidate (visible) say anything about the choice.
        let visible = trace.truth[k][R1].distance_to(&trace.truth[k][R2])
            < Scenario::thesis_fig56().params.r_vis;
        if !visible {
            continue;
        }
        if t[R2][R1] < 0.0 {
            low += 1;
            low_asked += u32::from(asked);
        } else {
            high += 1;
            high_asked += u32::from(asked);
        }
    }
    assert!(
        low >= 10 && high >= 10,
        "both regimes occur (low {low}, high {high} ticks)"
    );
    let (low_rate, high_rate) = (
        f64::from(low_asked) / f64::from(low),
        f64::from(high_asked) / f64::from(high),
    );
    assert!(
        low_rate > high_rate + 0.1,
        "robot 2 asks robot 1 more often at low trust: {low_rate:.2} vs {high_rate:.2}"
    );
}

#[test]
fn ekf_tracks_every_honest_robot() {
    let r = fig56();
    assert!(
        r.summary.ekf_position_rmse_m < 0.01,
        "EKF position RMSE {:.4} m",
        r.summary.ekf_position_rmse_m
    );
}

#[test]
fn without_trust_robot_1_comes_measurably_closer() {
    // The thesis's own comparison: with issue 10's additions on, the forced
    // robot still reaches robot 1 (contact, with trust or without; see
    // docs/model.md, "Beyond the thesis", known limits).
    let mut scenario = Scenario::thesis_fig56();
    scenario.scaling = swarm_common::scenario::Scaling::thesis_only();
    let with = run(&scenario).summary;
    scenario.params.trust_enabled = false;
    let without = run(&scenario).summary;
    let (w, wo) = (
        with.min_distance_to_misbehaving_m.unwrap(),
        without.min_distance_to_misbehaving_m.unwrap(),
    );
    // Measured on the default scenario: 0.180 m with trust, 0.160 m (contact) without.
    assert!(
        wo < w - 0.01,
        "closest approach of robot 1: {w:.3} m with trust, {wo:.3} m without"
    );
    // Measured: 54 near misses with trust, 65 without; no contact with robot 1 vs 2.
    assert!(
        without.near_miss_ticks > with.near_miss_ticks,
        "near misses with robot 1: {} with trust, {} without",
        with.near_miss_ticks,
        without.near_miss_ticks
    );
    assert!(
        without.collisions_any > with.collisions_any,
        "contacts with robot 1: {} with trust, {} without",
        with.collisions_any,
        without.collisions_any
    );
    assert!(
        without.trust_min.iter().flatten().all(|&t| t == 1.0),
        "--no-trust holds every t at 1"
    );
}

#[test]
fn robot_1_is_caught_by_every_honest_robot_and_forgiven_by_the_end() {
    let d = &fig56().summary.detection[0];
    assert_eq!(d.id, 1);
    assert_eq!(d.caught, 4, "all four honest robots distrusted it: {d:?}");
    assert_eq!(
        d.distrusted_at_end, 0,
        "and forgave it after it rejoined: {d:?}"
    );
    let first = d.time_to_detect_s.expect("a time to detect");
    let ticks = d
        .first_negative_tick
        .iter()
        .filter_map(|o| o.tick)
        .min()
        .unwrap();
    assert!(
        (first - ticks as f64 * 0.05).abs() < 1e-9,
        "{first} s vs tick {ticks}"
    );
    assert_eq!(
        d.detection_rate,
        Some(0.0),
        "the old figure, which says the opposite"
    );
}
