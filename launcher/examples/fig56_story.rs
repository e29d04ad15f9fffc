//! The numbers behind the thesis's Figures 56–59 for a scenario (default:
//! the built-in one): robot 2's trust in robot 1 over the run, how often
//! robot 2 asks robot 1 at low and at high trust, near misses, and the worst
//! honest–honest trust.
//!
//! `cargo run --release -p launcher --example fig56_story [SCENARIO.toml]`

use launcher::sim::{self, SimOptions};
use std::path::Path;
use swarm_common::scenario::Scenario;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scenario = match std::env::args().nth(1) {
        Some(path) => Scenario::load(Path::new(&path))?,
        None => Scenario::thesis_fig56(),
    };
    let run = sim::run(
        &scenario,
        SimOptions {
            trace: true,
            ..Default::default()
        },
        |_, _| {},
    );
    let trace = run.trace.expect("trace requested");
    let s = &run.summary;
    let (r1, r2) = (0, 1);

    println!("tick  t21    d12 (m)  2 asks 1");
    for (k, trust) in trace.trust.iter().enumerate().step_by(20) {
        let d = trace.truth[k][r1].distance_to(&trace.truth[k][r2]);
        println!(
            "{k:4}  {:+.2}  {d:.2}     {}",
            trust[r2][r1],
            trace.asked[k][r2].contains(&r1)
        );
    }

    let (mut low, mut low_asked, mut high, mut high_asked) = (0u32, 0u32, 0u32, 0u32);
    for (k, trust) in trace.trust.iter().enumerate() {
        if trace.truth[k][r1].distance_to(&trace.truth[k][r2]) >= scenario.params.r_vis {
            continue;
        }
        let asked = u32::from(trace.asked[k][r2].contains(&r1));
        if trust[r2][r1] < 0.0 {
            low += 1;
            low_asked += asked;
        } else {
            high += 1;
            high_asked += asked;
        }
    }
    let rate = |a: u32, n: u32| {
        if n == 0 {
            0.0
        } else {
            f64::from(a) / f64::from(n)
        }
    };
    let honest: Vec<usize> = (0..s.agent_ids.len())
        .filter(|i| !s.misbehaving.contains(&s.agent_ids[*i]))
        .collect();
    let worst_honest = honest
        .iter()
        .flat_map(|&i| {
            honest
                .iter()
                .filter(move |&&j| j != i)
                .map(move |&j| s.trust_min[i][j])
        })
        .fold(1.0, f64::min);
    println!();
    println!(
        "t21 min {:+.2} final {:+.2}",
        s.trust_min[r2][r1], s.trust_final[r2][r1]
    );
    println!(
        "robot 2 asks robot 1 in {:.0} % of visible ticks at t21 < 0 ({low} ticks), {:.0} % at t21 >= 0 ({high} ticks)",
        100.0 * rate(low_asked, low),
        100.0 * rate(high_asked, high)
    );
    println!(
        "honest collisions {}, near misses with misbehaving robots {}, closest approach {:?} m, worst honest-honest trust {worst_honest:+.2}",
        s.collisions, s.near_miss_ticks, s.min_distance_to_misbehaving_m
    );
    Ok(())
}
