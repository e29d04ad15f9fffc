//! Per-agent cost of the field (eq 185) as N grows, at the `--agents N`
//! grid's density: the thesis's sum over all N nodes, the local field over a
//! peer grid (O(neighbours)), and the grid's rebuild (once per agent tick,
//! shared by the agent's own control and every prediction).
//!
//! `cargo bench -p agent --bench field`

use agent::field::{LocalField, Migration, PeerGrid, field_force, local_field_force_near};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use swarm_common::scenario::Params;

/// `n` nodes 0.45 m apart on a square grid (the `--agents N` layout, which
/// stops at 512 robots), jiggled so that distances are not all equal.
fn positions(n: usize) -> Vec<[f64; 2]> {
    let columns = (n as f64).sqrt().ceil() as usize;
    (0..n)
        .map(|i| {
            let w = 0.1 * (i as f64 * 1.7).sin();
            let (x, y) = ((i % columns) as f64 * 0.45, (i / columns) as f64 * 0.45);
            [0.4 + x + w, 0.4 + y - w]
        })
        .collect()
}

fn field(c: &mut Criterion) {
    let params = Params::default();
    let local = LocalField::default();
    let sizes = [50usize, 100, 200, 500, 1000];
    let mut group = c.benchmark_group("field_per_agent");
    for n in sizes {
        let positions = positions(n);
        let trust = vec![0.5; n];
        let mut grid = PeerGrid::new();
        grid.rebuild(&positions, local.reach(&params));
        // The agent in the middle of the crowd (the most neighbours).
        let p = n / 2;
        group.bench_with_input(BenchmarkId::new("thesis", n), &n, |b, _| {
            b.iter(|| field_force(&params, black_box(p), &positions, &trust, None))
        });
        group.bench_with_input(BenchmarkId::new("local", n), &n, |b, _| {
            b.iter(|| {
                local_field_force_near(
                    &params,
                    &local,
                    &grid,
                    black_box(p),
                    &positions,
                    &trust,
                    None,
                    Some(Migration {
                        waypoint: [0.0, 0.0],
                        leader: positions[0],
                    }),
                )
            })
        });
        group.bench_with_input(BenchmarkId::new("grid_rebuild", n), &n, |b, _| {
            b.iter(|| grid.rebuild(black_box(&positions), local.reach(&params)))
        });
    }
    group.finish();
}

criterion_group!(benches, field);
criterion_main!(benches);
