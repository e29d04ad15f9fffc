//! One robot's safety filter per tick with 0 … 8 sensed neighbours inside
//! reach of their barriers, and the arena walls: the exact 2-variable QP.
//!
//! `cargo bench -p agent --bench safety`

use agent::safety::{Bounds, Neighbour, SafetyFilter, SafetyInput, SafetyParams};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use swarm_common::Command;

fn crowd(k: usize) -> Vec<Neighbour> {
    (0..k)
        .map(|j| {
            let a = j as f64 * std::f64::consts::TAU / k as f64 + 0.3;
            let r = 0.24 + 0.03 * (j % 3) as f64;
            Neighbour {
                offset: [r * a.cos(), r * a.sin()],
                velocity: [0.0, 0.0],
                cooperative: j % 3 != 0,
            }
        })
        .collect()
}

fn safety(c: &mut Criterion) {
    let params = SafetyParams {
        enabled: true,
        ..SafetyParams::default()
    };
    let walls = Some(Bounds {
        x_min: 0.08,
        x_max: 2.92,
        y_min: 0.08,
        y_max: 2.17,
    });
    let mut group = c.benchmark_group("safety_filter");
    for k in [0usize, 2, 4, 8] {
        let neighbours = crowd(k);
        let mut filter = SafetyFilter::new();
        // Cycles through headings and nominal commands, near a wall.
        let inputs: Vec<SafetyInput<'_>> = (0..64)
            .map(|i| {
                let s = i as f64;
                SafetyInput {
                    nominal: Command {
                        v_ref: 0.29 * (s * 0.37).cos(),
                        omega_ref: 2.5 * (s * 0.23).sin(),
                    },
                    previous: Command {
                        v_ref: 0.1,
                        omega_ref: 0.0,
                    },
                    pose: [0.35, 1.0, s * 0.1],
                    neighbours: &neighbours,
                    walls,
                    dt: 0.05,
                }
            })
            .collect();
        let mut next = 0;
        group.bench_with_input(BenchmarkId::from_parameter(k), &k, |b, _| {
            b.iter(|| {
                next = (next + 1) % inputs.len();
                filter.filter(&params, black_box(&inputs[next]))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, safety);
criterion_main!(benches);
