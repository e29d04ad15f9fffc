//! Proximity sensing for N = 50 … 1000 robots at the `--agents N` grid's
//! density (0.45 m apart, so neighbours per robot stay flat as N grows):
//! the cost of one tick's [`ProximityScan::sense`] for the whole swarm.
//!
//! `cargo bench -p world --bench proximity`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use swarm_common::RobotState;
use swarm_common::scenario::Scenario;
use world::proximity::{ProximityConfig, ProximityScan};

fn proximity(c: &mut Criterion) {
    let mut group = c.benchmark_group("proximity_sense");
    group.sample_size(30);
    for n in [50usize, 100, 200, 500, 1000] {
        let scenario = Scenario::grid(n, 1).expect("grid scenario");
        // Jiggled off the grid so that distances are not all equal.
        let states: Vec<RobotState> = scenario
            .robots
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let w = 0.1 * (i as f64 * 1.7).sin();
                RobotState::at_rest(r.start[0] + w, r.start[1] - w, r.start[2])
            })
            .collect();
        let ids = scenario.agent_ids();
        let mut rngs: Vec<ChaCha8Rng> = (0..n as u64).map(ChaCha8Rng::seed_from_u64).collect();
        let config = ProximityConfig::default();
        let mut scan = ProximityScan::new();
        scan.sense(&ids, &states, &config, &mut rngs);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| scan.sense(&ids, &states, &config, &mut rngs))
        });
    }
    group.finish();
}

criterion_group!(benches, proximity);
criterion_main!(benches);
