//! Estimation end to end, in process (`swarm sim`'s own loop): the EKF with
//! the camera's reflections brighter than any LED, and the hop counts
//! against the true graph distance.

use launcher::sim::{Sim, SimOptions};
use std::path::Path;
use swarm_common::RobotState;
use swarm_common::results::Summary;
use swarm_common::scenario::Scenario;

/// Hops may exceed the true graph distance by this much: the bound is the
/// graph of the agent's estimates, which differs from the true one only
/// where two robots are within a peer-estimate error of r_vis.
const HOPS_SLACK: u32 = 1;

fn default_scenario() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/thesis-fig56.toml");
    Scenario::load(&path).expect("the built-in scenario")
}

/// One reflection per frame, brighter than any LED.
fn with_reflections(mut s: Scenario) -> Scenario {
    s.camera.distractors = 1;
    s.camera.distractor_peak = 240.0;
    s
}

/// BFS distances to `leader` over the graph of `states` closer than `r_vis`
/// (None: unreachable).
fn true_hops(states: &[RobotState], leader: usize, r_vis: f64) -> Vec<Option<u32>> {
    let mut hops = vec![None; states.len()];
    hops[leader] = Some(0);
    let mut frontier = vec![leader];
    let mut h = 0;
    while !frontier.is_empty() {
        h += 1;
        let mut next = Vec::new();
        for &i in &frontier {
            for (j, s) in states.iter().enumerate() {
                if hops[j].is_none() && (s.x - states[i].x).hypot(s.y - states[i].y) < r_vis {
                    hops[j] = Some(h);
                    next.push(j);
                }
            }
        }
        frontier = next;
    }
    hops
}

struct Run {
    summary: Summary,
    /// Largest (agent hops − true graph distance) over the run, for agents
    /// the leader can reach.
    hops_excess: i64,
    hops_max: u32,
    true_max: u32,
}

fn run(scenario: &Scenario) -> Run {
    let mut sim = Sim::new(scenario, SimOptions::default());
    let leader = scenario.index_of(scenario.leader_id()).unwrap();
    let (mut hops_excess, mut hops_max, mut true_max) = (i64::MIN, 0, 0);
    while sim.tick() < scenario.ticks() {
        sim.step();
        let truth = true_hops(sim.world().states(), leader, scenario.params.r_vis);
        for (a, d) in sim.agents().zip(&truth) {
            hops_max = hops_max.max(a.hops());
            if let Some(d) = *d {
                true_max = true_max.max(d);
                hops_excess = hops_excess.max(i64::from(a.hops()) - i64::from(d));
            }
        }
    }
    Run {
        summary: sim.finish().summary,
        hops_excess,
        hops_max,
        true_max,
    }
}

/// Runs `scenario` and checks the estimation figures; returns the run for
/// more checks.
fn check(name: &str, scenario: &Scenario) -> Run {
    let r = run(scenario);
    let s = &r.summary;
    eprintln!(
        "{name}: EKF RMSE {:.2} mm, honest contacts {}, fixes fused {} rejected {}, hops max {} (true {}), excess {}",
        s.ekf_position_rmse_m * 1e3,
        s.collisions,
        s.messages.fixes_fused,
        s.messages.fixes_rejected,
        r.hops_max,
        r.true_max,
        r.hops_excess
    );
    assert!(
        s.ekf_position_rmse_m <= 0.005,
        "{name}: EKF RMSE {} m",
        s.ekf_position_rmse_m
    );
    assert!(
        r.hops_excess <= i64::from(HOPS_SLACK),
        "{name}: hops {} above the graph distance",
        r.hops_excess
    );
    r
}

#[test]
fn the_default_scenario_holds_with_reflections_brighter_than_the_leds() {
    let r = check(
        "default, reflections",
        &with_reflections(default_scenario()),
    );
    assert_eq!(r.summary.collisions, 0, "honest contacts");
}

#[test]
fn the_default_scenario_holds_without_reflections() {
    let r = check("default", &default_scenario());
    assert_eq!(r.summary.collisions, 0, "honest contacts");
}

#[test]
fn a_20_robot_grid_holds_with_reflections_brighter_than_the_leds() {
    // With the default additions (sensing, safety layer): thesis-only the
    // crowded grid touches with or without reflections (the field law), so
    // contacts there would not measure the estimation.
    let r = check(
        "grid-20, reflections",
        &with_reflections(Scenario::grid(20, 1).unwrap()),
    );
    assert_eq!(r.summary.collisions, 0, "honest contacts");
}
