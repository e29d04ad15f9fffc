//! Proximity sensing for N = 50 … 1000 robots at the `--agents N` grid's
//! density (0.45 m apart, so neighbours per robot stay flat as N grows):
//! the cost of one tick's [`ProximityScan::sense`] for the whole swarm.
//!
//! `cargo bench -p world --bench proximity`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use swarm_common::RobotState;
use world::proximity::{ProximityConfig, ProximityScan};

/// `n` robots 0.45 m apart on a square grid (the `--agents N` layout, which
/// stops at 512 robots), jiggled so that distances are not all equal.
fn layout(n: usize) -> Vec<RobotState> {
    let columns = (n as f64).sqrt().ceil() as usize;
    (0..n)
        .map(|i| {
            let w = 0.1 * (i as f64 * 1.7).sin();
            let (x, y) = ((i % columns) as f64 * 0.45, (i / columns) as f64 * 0.45);
            RobotState::at_rest(0.4 + x + w, 0.4 + y - w, i as f64)
        })
        .collect()
}

fn proximity(c: &mut Criterion) {
    let mut group = c.benchmark_group("proximity_sense");
    group.sample_size(30);
    for n in [50usize, 100, 200, 500, 1000] {
        let states = layout(n);
        let ids: Vec<u32> = (1..=n as u32).collect();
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
