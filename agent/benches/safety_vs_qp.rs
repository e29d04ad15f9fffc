//! The safety filter's exact 2-variable QP against a general QP solver
//! (Clarabel, interior point) on the same problems: first both answers are
//! checked to agree, then each is timed. This is the measurement behind
//! solving the QP exactly (docs/model.md, "Beyond the thesis").
//!
//! `cargo bench -p agent --bench safety_vs_qp`

use agent::safety::{Bounds, Neighbour, SafetyFilter, SafetyInput, SafetyParams};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus};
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

/// min ‖z − target‖² s.t. n·z ≥ b for every constraint, with Clarabel:
/// ½zᵀ(2I)z − 2·targetᵀz, and −n·z + s = −b, s ≥ 0.
fn clarabel_solve(target: [f64; 2], constraints: &[([f64; 2], f64)]) -> Option<[f64; 2]> {
    let m = constraints.len();
    let p = CscMatrix::new(2, 2, vec![0, 1, 2], vec![0, 1], vec![2.0, 2.0]);
    let q = [-2.0 * target[0], -2.0 * target[1]];
    let rows: Vec<usize> = (0..m).chain(0..m).collect();
    let values: Vec<f64> = constraints
        .iter()
        .map(|(n, _)| -n[0])
        .chain(constraints.iter().map(|(n, _)| -n[1]))
        .collect();
    let a = CscMatrix::new(m, 2, vec![0, m, 2 * m], rows, values);
    let b: Vec<f64> = constraints.iter().map(|(_, b)| -b).collect();
    let settings = DefaultSettings {
        verbose: false,
        ..DefaultSettings::default()
    };
    let cones = [NonnegativeConeT(m)];
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings).ok()?;
    solver.solve();
    (solver.solution.status == SolverStatus::Solved)
        .then(|| [solver.solution.x[0], solver.solution.x[1]])
}

fn safety_vs_qp(c: &mut Criterion) {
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
    let l = params.lookahead;
    let mut group = c.benchmark_group("safety_qp");
    for k in [2usize, 8] {
        let neighbours = crowd(k, 0.3);
        let mut filter = SafetyFilter::new();
        let mut problems = Vec::new();
        for i in 0..64 {
            let s = f64::from(i);
            let input = SafetyInput {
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
            };
            let out = filter.filter(&params, &input);
            let constraints: Vec<([f64; 2], f64)> = filter.constraints().collect();
            let target = [input.nominal.v_ref, l * input.nominal.omega_ref];
            if out.feasible {
                let z = clarabel_solve(target, &constraints).expect("Clarabel solves it");
                let ours = [out.command.v_ref, l * out.command.omega_ref];
                assert!(
                    (z[0] - ours[0]).abs() < 1e-5 && (z[1] - ours[1]).abs() < 1e-5,
                    "problem {i}: Clarabel {z:?}, exact {ours:?}"
                );
                problems.push((input, target, constraints));
            }
        }
        assert!(problems.len() > 32, "{}", problems.len());
        let mut next = 0;
        group.bench_with_input(BenchmarkId::new("exact", k), &k, |b, _| {
            b.iter(|| {
                next = (next + 1) % problems.len();
                filter.filter(&params, black_box(&problems[next].0))
            })
        });
        group.bench_with_input(BenchmarkId::new("clarabel", k), &k, |b, _| {
            b.iter(|| {
                next = (next + 1) % problems.len();
                let (_, target, constraints) = &problems[next];
                clarabel_solve(*target, black_box(constraints))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, safety_vs_qp);
criterion_main!(benches);
