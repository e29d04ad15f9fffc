//! `swarm sweep` as a user runs it: the real binary, a sweep file, one table.

use std::path::Path;
use swarm_common::results::{Summary, read_json};
use swarm_tests::{Scratch, swarm};

/// Two seeds × trust on/off on the default scenario, 2 s each, plus a value
/// that no scenario accepts: 4 points run, 4 fail, the sweep goes on.
const SWEEP: &str = r#"
name = "e2e"
[set]
duration = 2.0
[axes]
trust = [true, false]
seed = [3, 4]
"params.v_max" = [0.29, -1.0]
[[plot]]
figure = "collisions_any"
against = "seed"
by = "trust"
"#;

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    // Only `point`, `status` and `error` are read; the errors of this test
    // hold no commas.
    std::fs::read_to_string(path)
        .expect("results.csv written")
        .lines()
        .map(|l| l.splitn(4, ',').map(str::to_string).collect())
        .collect()
}

#[test]
fn a_sweep_runs_every_point_records_failures_and_resumes() {
    let dir = Scratch::new("sweep");
    let file = dir.join("sweep.toml");
    std::fs::write(&file, SWEEP).unwrap();
    let out = dir.join("out");
    let args = [
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ];
    let first = swarm(&args);
    let stderr = String::from_utf8_lossy(&first.stderr);
    assert!(
        !first.status.success(),
        "failed points make the exit non-zero"
    );
    assert!(stderr.contains("4 of 8 points failed"), "{stderr}");

    let rows = csv_rows(&out.join("results.csv"));
    assert_eq!(rows[0][..3], ["point", "status", "error"]);
    assert_eq!(rows.len(), 9, "a header and one row per point");
    let ok: Vec<&Vec<String>> = rows[1..].iter().filter(|r| r[1] == "ok").collect();
    let failed: Vec<&Vec<String>> = rows[1..].iter().filter(|r| r[1] == "failed").collect();
    assert_eq!((ok.len(), failed.len()), (4, 4));
    assert!(
        failed
            .iter()
            .all(|r| r[0].ends_with("v-max--1.0") && r[2].contains("v_max"))
    );

    // Each point is exactly the `swarm sim` of its scenario.
    let point = out.join("points/trust-false_seed-4_params.v-max-0.29");
    let summary: Summary = read_json(&point.join("summary.json")).unwrap();
    assert_eq!((summary.seed, summary.trust_enabled), (4, false));
    let direct = dir.join("direct");
    let o = swarm(&[
        "sim",
        "--seed",
        "4",
        "--no-trust",
        "--duration",
        "2",
        "--no-record",
        "--quiet",
        "--out",
        direct.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let direct: Summary = read_json(&direct.join("summary.json")).unwrap();
    assert_eq!(summary.ground_truth_sha256, direct.ground_truth_sha256);

    // The table has every summary figure, typed, in Parquet too.
    let header = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let header = header.lines().next().unwrap();
    for column in [
        "trust",
        "seed",
        "params.v_max",
        "collisions",
        "messages.fixes_fused",
        "ground_truth_sha256",
    ] {
        assert!(
            header.split(',').any(|c| c == column),
            "no column {column}: {header}"
        );
    }
    let parquet = std::fs::read(out.join("results.parquet")).unwrap();
    assert!(parquet.starts_with(b"PAR1") && parquet.ends_with(b"PAR1"));
    let png = std::fs::read(out.join("report/collisions_any-vs-seed.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));

    // Again, with one more seed: only the new points run.
    let modified = std::fs::metadata(point.join("summary.json"))
        .unwrap()
        .modified()
        .unwrap();
    std::fs::write(&file, SWEEP.replace("seed = [3, 4]", "seed = [3, 4, 5]")).unwrap();
    let second = swarm(&args);
    let stdout = String::from_utf8_lossy(&second.stdout);
    assert!(
        stdout.starts_with("12 points: 2 ran, 4 reused, 6 failed"),
        "{stdout}"
    );
    let again = std::fs::metadata(point.join("summary.json"))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(modified, again, "a finished point is not run again");
    assert_eq!(csv_rows(&out.join("results.csv")).len(), 13);
}

#[test]
fn a_bad_sweep_file_is_an_error_that_names_it() {
    let dir = Scratch::new("sweep-bad");
    let file = dir.join("bad.toml");
    std::fs::write(&file, "[axes]\nseed = []\n").unwrap();
    let o = swarm(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("bad.toml") && stderr.contains("axis `seed` has no values"),
        "{stderr}"
    );
    assert!(
        !dir.join("out").exists(),
        "nothing is written for a sweep that cannot start"
    );
}
