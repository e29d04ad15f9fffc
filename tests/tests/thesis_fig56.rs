//! The built-in scenario is the thesis's Figures 56–59 experiment; these
//! tests hold the figures' story as numbers.

use launcher::sim::{self, SimOptions, SimResult};
use swarm_common::results::Summary;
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

/// The default scenario over seeds 1–20 (its own seed is 8), thesis-only
/// (the thesis's mechanism alone, as the README's sweep), with trust on or
/// off, run on both cores.
fn over_seeds(trust: bool) -> Vec<Summary> {
    let seeds: Vec<u64> = (1..=20).collect();
    std::thread::scope(|scope| {
        let runs: Vec<_> = seeds
            .chunks(10)
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|&seed| {
                            let mut scenario = Scenario::thesis_fig56();
                            scenario.scaling = swarm_common::scenario::Scaling::thesis_only();
                            scenario.seed = seed;
                            scenario.params.trust_enabled = trust;
                            run(&scenario).summary
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        runs.into_iter()
            .flat_map(|r| r.join().expect("a seed's run"))
            .collect()
    })
}

/// Figure 59's honest robots trust each other throughout. A forced robot
/// pushing through the formation can crowd two honest robots below the
/// distance where eq 179's proximity penalty outweighs λ1, so this holds on
/// most seeds, not all (measured: 19 of 20; the default seed 8 is the one
/// where robots 2 and 5 dip to −0.37); and no honest pair ends in distrust.
#[test]
fn honest_robots_keep_trusting_each_other() {
    let runs = over_seeds(true);
    let honest_min = |s: &Summary| {
        let n = s.trust_min.len();
        (1..n)
            .flat_map(|i| (1..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| s.trust_min[i][j])
            .fold(f64::INFINITY, f64::min)
    };
    let positive = runs.iter().filter(|s| honest_min(s) > 0.0).count();
    let minima: Vec<String> = runs
        .iter()
        .map(|s| format!("{:.2}", honest_min(s)))
        .collect();
    assert!(
        positive >= 18,
        "honest trust positive throughout on {positive} of 20 seeds: {minima:?}"
    );
    for (seed, s) in (1..).zip(&runs) {
        assert_eq!(
            s.false_positive_pairs, 0,
            "seed {seed}: honest pairs ending in distrust"
        );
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

/// What the trust mechanism buys against the forced robot, over seeds
/// 1–20. Measured: near misses with robot 1 (closer than 3·r_robot) fewer
/// with trust on 17 of 20 seeds (23 against 28–39 ticks); it does not keep
/// robot 1 farther away: without trust the closest approach is 0.175 m on
/// every seed, with trust 0.176 m on 17 and a touch on 3 (the distrusted
/// robot's widened repulsion pushes honest robots into its path; README).
#[test]
fn trust_reduces_the_near_misses_with_robot_1_on_most_seeds() {
    let with = over_seeds(true);
    let without = over_seeds(false);
    let fewer = with
        .iter()
        .zip(&without)
        .filter(|(w, wo)| w.near_miss_ticks < wo.near_miss_ticks)
        .count();
    let pairs: Vec<(u64, u64)> = with
        .iter()
        .zip(&without)
        .map(|(w, wo)| (w.near_miss_ticks, wo.near_miss_ticks))
        .collect();
    assert!(
        fewer >= 14,
        "fewer near misses with trust on {fewer} of 20 seeds (with, without): {pairs:?}"
    );
    let total = |runs: &[Summary]| runs.iter().map(|s| s.near_miss_ticks).sum::<u64>();
    assert!(
        total(&with) < total(&without),
        "near misses in all 20 runs: {} with trust, {} without",
        total(&with),
        total(&without)
    );
    for s in &without {
        assert!(
            s.trust_min.iter().flatten().all(|&t| t == 1.0),
            "--no-trust holds every t at 1"
        );
        assert_eq!(s.collisions, 0, "no honest contact without trust");
    }
}

#[test]
fn robot_1_is_caught_by_every_robot_it_endangers_and_forgiven_by_the_end() {
    let d = &fig56().summary.detection[0];
    assert_eq!(d.id, 1);
    // The safety layer's escape gets the honest robots out of its way:
    // none comes within 3·r_robot of it (measured: 0; 3 before the
    // escape), and any that does distrusts it within 1 s.
    assert!(d.observers_endangered <= 1, "{d:?}");
    assert_eq!(
        d.endangered_caught_within_1s, d.observers_endangered,
        "{d:?}"
    );
    // Robust trust (the default) still catches it: robot 2, which it keeps
    // coming at while robot 2 escapes it (the chase); the trimmed vote
    // keeps that distrust from spreading to those it never came at
    // (measured: 1 of 4 caught).
    let robot_2 = d.first_negative_tick.iter().find(|o| o.observer == 2);
    assert!(robot_2.is_some_and(|o| o.tick.is_some()), "{d:?}");
    assert!(d.caught >= d.observers_endangered.max(1), "{d:?}");
    assert_eq!(
        d.distrusted_at_end, 0,
        "and forgave it after it rejoined: {d:?}"
    );
    assert_eq!(d.contacts, 0, "{d:?}");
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
    // The rate counts caught-then-forgiven as caught (it once said 0 %).
    assert_eq!(
        d.detection_rate,
        Some(f64::from(d.caught) / f64::from(d.observers)),
        "{d:?}"
    );
}

#[test]
fn the_thesis_alone_catches_robot_1_by_every_honest_robot() {
    let mut scenario = Scenario::thesis_fig56();
    scenario.scaling = swarm_common::scenario::Scaling::thesis_only();
    scenario.trust = swarm_common::scenario::TrustConfig::thesis();
    let d = &run(&scenario).summary.detection[0];
    assert_eq!(d.caught, 4, "all four honest robots distrusted it: {d:?}");
    assert_eq!(d.distrusted_at_end, 0, "{d:?}");
    assert_eq!(d.detection_rate, Some(1.0), "{d:?}");
}

/// Eq 179 has only proximity for evidence: with the escape on, the honest
/// robots get out of robot 1's way before it comes within 3·r_robot of
/// any, and the thesis's trust alone then catches nobody (robust trust's
/// chase does, above).
#[test]
fn with_the_escape_the_thesis_trust_has_no_near_miss_to_catch_robot_1_by() {
    let mut scenario = Scenario::thesis_fig56();
    scenario.trust = swarm_common::scenario::TrustConfig::thesis();
    let s = run(&scenario).summary;
    let d = &s.detection[0];
    assert_eq!(d.observers_endangered, 0, "{d:?}");
    assert_eq!((d.contacts, s.collisions), (0, 0), "{d:?}");
    assert_eq!(d.caught, 0, "{d:?}");
}
