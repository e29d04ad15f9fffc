//! Each misbehaviour mode, run as real processes (`swarm run`, lockstep) on
//! six robots of the `--agents` grid with robot 3 misbehaving from the start.
//! The figures asserted are the ones measured (README, "Misbehaving agents"),
//! with margin: what the thesis's defences catch, and what they do not, so
//! the runs are `--thesis-only` (issue 10's additions off).

use swarm_common::results::Summary;
use swarm_tests::{Scratch, summary, swarm, unique_run_id};

/// Runs the six-robot grid for 30 s with robot 3 in `mode`; the summary.
fn run_with(mode: &str) -> Summary {
    let dir = Scratch::new(&format!("misbehave-{mode}"));
    let run_id = unique_run_id(mode);
    let flag = format!("3={mode}");
    let o = swarm(&[
        "run",
        "--mode",
        "lockstep",
        "--quiet",
        "--agents",
        "6",
        "--duration",
        "30",
        "--misbehave",
        &flag,
        "--thesis-only",
        "--run-id",
        &run_id,
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(dir.path());
    assert_eq!(s.misbehaving, [3]);
    assert_eq!(s.detection[0].mode, mode);
    s
}

fn first_negative_ticks(s: &Summary) -> Vec<Option<u64>> {
    s.detection[0]
        .first_negative_tick
        .iter()
        .map(|o| o.tick)
        .collect()
}

/// Peer messages robot 3 (index 2) sent, and the largest any honest robot sent.
fn sent_by_3_and_most_honest(s: &Summary) -> (u64, u64) {
    let sent = &s.peer_sent_by_agent;
    let honest = sent
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 2)
        .map(|(_, v)| *v)
        .max()
        .unwrap();
    (sent[2], honest)
}

/// The thesis's trust catches a forced robot only through eq 179's
/// proximity incidents. On the grid the honest robots, with good estimates
/// of it (issue 15's bounded hop counts keep it askable), keep out of its
/// way: measured on seeds 1–10, closest approach 0.21–0.25 m, 0–15 near-miss
/// ticks, no contact, and no honest robot's trust in it below 0 (the
/// default scenario, where it pushes through a packed formation, is caught:
/// `thesis_fig56`).
#[test]
fn forced_path_is_avoided_on_the_grid_and_never_caught() {
    let s = run_with("forced-path");
    let closest = s.min_distance_to_misbehaving_m.unwrap();
    assert!(
        closest > 0.19,
        "closest approach to robot 3: {closest:.3} m"
    );
    assert_eq!(s.collisions_any, 0);
    assert_eq!(
        s.detection[0].observers, 5,
        "every honest robot came near it"
    );
    assert_eq!(s.detection[0].caught, 0);
    let ticks = first_negative_ticks(&s);
    assert!(ticks.iter().all(Option::is_none), "{ticks:?}");
    assert_eq!(s.false_positive_pairs, 0);
}

#[test]
fn a_liar_is_not_caught_and_its_lies_cost_the_honest_robots() {
    let s = run_with("liar");
    // Finding: nothing in eq 179 sees a false position (λ6 = 0 by default).
    assert!(first_negative_ticks(&s).iter().all(Option::is_none));
    assert_eq!(s.detection[0].detection_rate, Some(0.0));
    // Measured: 4 contacts with the liar's real body, 12 honest pairs ending in distrust.
    assert!(s.collisions_any >= 2, "{}", s.collisions_any);
    assert!(s.false_positive_pairs >= 6, "{}", s.false_positive_pairs);
    assert_eq!(
        s.collisions, 0,
        "honest robots still never touch each other"
    );
}

#[test]
fn a_trust_attack_turns_honest_robots_against_each_other() {
    let s = run_with("trust-attack");
    // Finding: the forged row (itself +1, everyone else −1) is believed
    // through the vote of eq 179: measured 19 of 20 honest pairs end negative.
    assert!(
        first_negative_ticks(&s).iter().all(Option::is_none),
        "the attacker stays trusted"
    );
    assert!(s.false_positive_pairs >= 15, "{}", s.false_positive_pairs);
    assert_eq!(s.collisions, 0);
}

#[test]
fn a_flood_is_stopped_by_validation() {
    let s = run_with("flood");
    let (flooder, honest) = sent_by_3_and_most_honest(&s);
    // Measured: it sends 6000 messages (every visible node, every tick) vs at most 1581.
    assert!(
        flooder > 3 * honest,
        "flooder {flooder}, honest at most {honest}"
    );
    // Its messages claim more inputs than d_max allows, so every one is rejected.
    let rejected = s.messages.rejected_invalid;
    assert!(
        rejected >= flooder * 9 / 10,
        "rejected {rejected} of {flooder}"
    );
    assert_eq!(s.false_positive_pairs, 0);
    assert_eq!(s.collisions, 0);
}

#[test]
fn a_silent_agent_sends_nothing_and_is_not_caught() {
    let s = run_with("silent");
    let (silent, honest) = sent_by_3_and_most_honest(&s);
    assert_eq!(silent, 0);
    assert!(honest > 0);
    // Finding: predictability falls without data, but with λ6 = 0 that never reaches trust.
    assert!(first_negative_ticks(&s).iter().all(Option::is_none));
    assert_eq!(s.false_positive_pairs, 0);
    assert_eq!(s.collisions, 0);
}
