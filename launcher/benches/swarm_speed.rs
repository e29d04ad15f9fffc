//! Multi-process speed, measured side by side in one run:
//! - lockstep ticks per second (as a multiple of real time) for N = 5, 20,
//!   100 agents vs `swarm sim` on the same scenario, the lockstep tick's
//!   cost as a multiple of sim's, and how often the world was woken per tick;
//! - realtime mode at 20 Hz: deadline misses and the start-up (launch to
//!   first tick) for growing N.
//!
//! `cargo bench -p launcher --bench swarm_speed` (builds the process
//! binaries first). `SWARM_BENCH_REALTIME=50,100,200` picks the realtime sizes.

use launcher::sim::{self, SimOptions};
use std::path::Path;
use std::process::Command;
use std::time::Instant;
use swarm_common::results::{Summary, read_json};
use swarm_common::scenario::Scenario;

fn swarm_run(n: usize, duration: f64, mode: &str, dir: &Path) -> Summary {
    let _ = std::fs::remove_dir_all(dir);
    let run_id = format!("bench-{mode}-{n}-{}", std::process::id());
    let status = Command::new(swarm_tests::binary("swarm"))
        .args([
            "run",
            "--quiet",
            // The transport's speed, without the recording's cost.
            "--no-record",
            "--mode",
            mode,
            "--agents",
            &n.to_string(),
            "--duration",
            &duration.to_string(),
        ])
        .args(["--run-id", &run_id, "--out"])
        .arg(dir)
        .status()
        .expect("start swarm run");
    assert!(
        status.success(),
        "swarm run failed; logs in {}",
        dir.join("logs").display()
    );
    read_json(&dir.join("summary.json")).expect("summary.json")
}

fn main() {
    let scratch = std::env::temp_dir().join(format!("swarm-bench-{}", std::process::id()));
    println!("lockstep vs sim (grid scenario, speed as a multiple of real time)");
    println!(
        "{:>5} {:>10} {:>16} {:>18} {:>10} {:>14} {:>12}",
        "N", "sim", "lockstep ticks", "lockstep w/ start", "cost/sim", "wake-ups/tick", "same bits"
    );
    for (n, duration) in [(5usize, 30.0), (20, 30.0), (100, 5.0)] {
        let mut scenario = Scenario::grid(n, 1).expect("grid");
        scenario.duration = duration;
        let started = Instant::now();
        let reference = sim::run(&scenario, SimOptions::default(), |_, _| {}).summary;
        let sim_speed = duration / started.elapsed().as_secs_f64();
        let total = swarm_run(
            n,
            duration,
            "lockstep",
            &scratch.join(format!("lockstep-{n}")),
        );
        let wakeups = total.world_wakeups.map_or("-".to_string(), |w| {
            format!("{:.2}", w as f64 / total.ticks.max(1) as f64)
        });
        // The ticks alone: the world's time from its first tick to its last.
        let ticking = total
            .ticking_wall_time_s
            .expect("a swarm run's summary has it");
        let ticks_speed = duration / ticking;
        println!(
            "{n:>5} {sim_speed:>9.0}x {:>15.0}x {:>17.0}x {:>9.2}x {wakeups:>14} {:>12}",
            ticks_speed,
            total.speed_x_realtime,
            sim_speed / ticks_speed,
            total.ground_truth_sha256 == reference.ground_truth_sha256
        );
    }
    let sizes = std::env::var("SWARM_BENCH_REALTIME").unwrap_or_else(|_| "20,50,100,200".into());
    println!("\nrealtime at 20 Hz, 10 s");
    println!(
        "{:>5} {:>16} {:>10} {:>14}",
        "N", "deadline misses", "rate", "start-up (s)"
    );
    for n in sizes
        .split(',')
        .filter_map(|s| s.trim().parse::<usize>().ok())
    {
        let total = swarm_run(n, 10.0, "realtime", &scratch.join(format!("realtime-{n}")));
        let slots = (n as u64 * total.ticks).max(1);
        println!(
            "{n:>5} {:>16} {:>9.2}% {:>14.1}",
            total.deadline_misses,
            100.0 * total.deadline_misses as f64 / slots as f64,
            total
                .startup_wall_time_s
                .expect("a swarm run's summary has it")
        );
    }
    let _ = std::fs::remove_dir_all(&scratch);
}
