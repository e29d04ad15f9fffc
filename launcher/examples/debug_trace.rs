//! Prints the figures of the thesis experiment for a scenario: used while
//! tuning the defaults. `cargo run --release --example debug_trace [FILE]`
use launcher::sim::{self, SimOptions};
use std::path::Path;
use swarm_common::scenario::Scenario;
fn main() {
    let s = match std::env::args().nth(1) {
        Some(p) => Scenario::load(Path::new(&p)).unwrap(),
        None => Scenario::thesis_fig56(),
    };
    let verbose = std::env::args().nth(2).is_some();
    let r = sim::run(
        &s,
        SimOptions {
            trace: true,
            ..Default::default()
        },
        |_, _| {},
    );
    let t = r.trace.unwrap();
    let n = s.robots.len();
    let (mut low, mut low_a, mut high, mut high_a) = (0, 0, 0, 0);
    let mut worst_err: Vec<f64> = vec![0.0; n];
    for k in 0..t.truth.len() {
        let asked = t.asked[k][1].contains(&0);
        let vis = t.truth[k][0].distance_to(&t.truth[k][1]) < s.params.r_vis;
        if vis {
            if t.trust[k][1][0] < 0.5 {
                low += 1;
                low_a += asked as u32;
            } else {
                high += 1;
                high_a += asked as u32;
            }
        }
        for i in 0..n {
            let e = t.estimates[k][i];
            let tr = if k == 0 {
                t.truth[0][i]
            } else {
                t.truth[k - 1][i]
            };
            worst_err[i] = worst_err[i].max((e.x - tr.x).hypot(e.y - tr.y));
        }
        if verbose && k % 10 == 0 {
            let d: Vec<String> = (1..n)
                .map(|j| format!("{:.2}", t.truth[k][0].distance_to(&t.truth[k][j])))
                .collect();
            let tr: Vec<String> = (1..n)
                .map(|j| format!("{:+.2}", t.trust[k][j][0]))
                .collect();
            println!("{k:4} d1j {:?} t_j1 {:?} asked2 {:?}", d, tr, t.asked[k][1]);
        }
    }
    let sm = &r.summary;
    let mut honest_min: f64 = 1.0;
    for i in 1..n {
        for j in 1..n {
            if i != j {
                honest_min = honest_min.min(sm.trust_min[i][j]);
            }
        }
    }
    println!(
        "collisions {} any {} min_honest_d {:?} min_to_mis {:?} rmse {:.1}mm rejected {}",
        sm.collisions,
        sm.collisions_any,
        sm.min_distance_m,
        sm.min_distance_to_misbehaving_m,
        sm.ekf_position_rmse_m * 1e3,
        sm.messages.fixes_rejected
    );
    println!(
        "t21 min {:.2} final {:.2}; honest trust min {:.2}; ask rate low {}/{} high {}/{}",
        sm.trust_min[1][0], sm.trust_final[1][0], honest_min, low_a, low, high_a, high
    );
    let mut worst = (1.0f64, 0, 0, 0usize);
    for k in 0..t.trust.len() {
        for i in 1..n {
            for j in 1..n {
                if i != j && t.trust[k][i][j] < worst.0 {
                    worst = (t.trust[k][i][j], i, j, k);
                }
            }
        }
    }
    if worst.0 < 1.0 {
        let (_, i, j, k) = worst;
        let dmin = t
            .truth
            .iter()
            .map(|s| s[i].distance_to(&s[j]))
            .fold(f64::INFINITY, f64::min);
        let d1 = t.truth[k][0].distance_to(&t.truth[k][j]);
        println!(
            "worst honest trust {:.2}: robot {} in {} at tick {k}; their min distance {dmin:.3}; robot1 to {} then {d1:.2}; t_1{} then {:.2}",
            worst.0,
            i + 1,
            j + 1,
            j + 1,
            j + 1,
            t.trust[k][0][j]
        );
    }
    for lim in [0.2, 0.25, 0.3, 0.4] {
        let c = t
            .truth
            .iter()
            .map(|st| (1..n).filter(|&j| st[0].distance_to(&st[j]) < lim).count())
            .sum::<usize>();
        print!("ticks·robots within {lim} of robot1: {c}  ");
    }
    println!();
    let last = t.truth.last().unwrap()[0];
    println!(
        "robot1 end ({:.2},{:.2}); worst ekf err per robot {:?}",
        last.x,
        last.y,
        worst_err
            .iter()
            .map(|e| format!("{:.3}", e))
            .collect::<Vec<_>>()
    );
}
