//! Cost of one `swarm sim` tick (world, camera frame, localizer and every
//! agent's step) for N = 5, 50 and 200 agents on the `--agents N` grid.
//!
//! `cargo bench -p launcher --bench sim_tick`

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use launcher::sim::{Sim, SimOptions};
use swarm_common::scenario::Scenario;

fn sim_tick(c: &mut Criterion) {
    let mut group = c.benchmark_group("sim_tick");
    group.sample_size(20);
    for n in [5usize, 50, 200] {
        let scenario = Scenario::grid(n, 1).expect("grid scenario");
        let mut sim = Sim::new(&scenario, SimOptions::default());
        // Past the start-up transient, links formed.
        for _ in 0..20 {
            sim.step();
        }
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| sim.step())
        });
    }
    group.finish();
}

criterion_group!(benches, sim_tick);
criterion_main!(benches);
