//! Cost of one `swarm sim` tick (world, camera frame, localizer and every
//! agent's step) on the `--agents N` grid, for N = 5 … 1000, on one thread
//! and on all cores, with the growth exponent of the cost in N; and beside
//! it, on all cores, the same with every peer predicted (`[scaling]
//! predict_out_of_reach = true`, the default before 2026-12-18).
//!
//! `cargo bench -p launcher --bench sim_tick`; `SWARM_BENCH_SIZES=50,200`
//! picks the sizes, `SWARM_BENCH_SECONDS` the time spent per size (default 3).

use launcher::sim::{Sim, SimOptions};
use std::time::{Duration, Instant};
use swarm_common::scenario::Scenario;

/// Ticks stepped before timing: the start-up transient, links formed.
const WARM_UP: usize = 20;

/// The quickest batch's time per tick, after the warm-up: on a machine
/// shared with other work the quickest batch is the one least disturbed.
fn per_tick(n: usize, threads: usize, predict_everyone: bool, budget: Duration) -> Duration {
    let mut scenario = Scenario::grid(n, 1).expect("grid scenario");
    scenario.scaling.predict_out_of_reach = predict_everyone;
    let mut sim = Sim::new(
        &scenario,
        SimOptions {
            threads,
            ..SimOptions::default()
        },
    );
    for _ in 0..WARM_UP {
        sim.step();
    }
    let started = Instant::now();
    let mut batches = Vec::new();
    while started.elapsed() < budget || batches.len() < 5 {
        let t = Instant::now();
        for _ in 0..5 {
            sim.step();
        }
        batches.push(t.elapsed() / 5);
    }
    batches.into_iter().min().expect("five batches at least")
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument is not supported.
    let sizes: Vec<usize> = std::env::var("SWARM_BENCH_SIZES")
        .ok()
        .map(|s| {
            s.split(',')
                .map(|n| n.trim().parse().expect("a size"))
                .collect()
        })
        .unwrap_or_else(|| vec![5, 20, 50, 100, 200, 500, 1000]);
    let seconds: f64 = std::env::var("SWARM_BENCH_SECONDS")
        .ok()
        .map_or(3.0, |s| s.parse().expect("seconds"));
    let budget = Duration::from_secs_f64(seconds);
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    let dt = Scenario::grid(5, 1).expect("grid scenario").dt;
    println!(
        "| N | 1 thread, per tick | {cores} threads, per tick | speed ({cores} threads, × real time) | every peer predicted, {cores} threads | speed, every peer predicted |"
    );
    println!("|---|---|---|---|---|---|");
    let mut figures = Vec::new();
    for &n in &sizes {
        let one = per_tick(n, 1, false, budget);
        let all = per_tick(n, cores, false, budget);
        let everyone = per_tick(n, cores, true, budget);
        println!(
            "| {n} | {:.3} ms | {:.3} ms | {:.1}× | {:.3} ms | {:.2}× |",
            one.as_secs_f64() * 1e3,
            all.as_secs_f64() * 1e3,
            dt / all.as_secs_f64(),
            everyone.as_secs_f64() * 1e3,
            dt / everyone.as_secs_f64()
        );
        figures.push((n as f64, one.as_secs_f64()));
    }
    for pair in figures.windows(2) {
        let [(n0, t0), (n1, t1)] = [pair[0], pair[1]];
        println!(
            "growth exponent {n0} → {n1} (1 thread): {:.2}",
            (t1 / t0).ln() / (n1 / n0).ln()
        );
    }
}
