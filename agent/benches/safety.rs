//! One robot's safety filter per tick with 0 … 8 sensed neighbours within
//! reach of their barriers, near a wall: `clear/k`, neighbours 0.30–0.36 m
//! away (the barriers bind, the QP is feasible), and `squeezed/k`,
//! 0.24–0.30 m (inside the safe distance of the point ahead: the barriers
//! must be relaxed, the worst case).
//!
//! `cargo bench -p agent --bench safety`

use agent::safety::{Bounds, Neighbour, SafetyFilter, SafetyInput, SafetyParams};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use swarm_common::Command;

/// `k` neighbours around the robot, `base` … `base` + 6 cm away.
fn crowd(k: usize, base: f64) -> Vec<Neighbour> {
    (0..k)
        .map(|j| {
            let a = j as f64 * std::f64::consts::TAU / k as f64 + 0.3;
            let r = base + 0.03 * (j % 3) as f64;
            Neighbour {
                offset: [r * a.cos(), r * a.sin()],
                velocity: [0.0, 0.0],
                motion: [0.0, 0.0],
                trusted: j % 3 != 0,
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
    for (name, base, k) in [
        ("clear", 0.3, 0usize),
        ("clear", 0.3, 2),
        ("clear", 0.3, 4),
        ("clear", 0.3, 8),
        ("squeezed", 0.24, 2),
        ("squeezed", 0.24, 8),
    ] {
        let neighbours = crowd(k, base);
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
        let relaxed = inputs
            .iter()
            .filter(|i| !filter.filter(&params, i).feasible)
            .count();
        eprintln!("{name}/{k}: {relaxed} of {} relaxed", inputs.len());
        group.bench_with_input(BenchmarkId::new(name, k), &k, |b, _| {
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
