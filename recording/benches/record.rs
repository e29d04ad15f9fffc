//! Cost of recording per tick and size of the file.
//!
//!     cargo bench -p swarm-recording --bench record [-- INPUT [FRAME.gray]]
//!
//! Without INPUT: synthetic runs (`tests/common`) of 5 and 50 robots side by
//! side (their trust rows change in every entry every tick, the worst case
//! for format 3's changes), 640x480 frames; SWARM_RECORDING_BENCH_N=5,20,50
//! picks other sizes and SWARM_RECORDING_BENCH_TICKS the run length
//! (default 400). INPUT is either a `recording.mcap` (its ticks are
//! recorded again; a format-3 file holds peer estimates at keyframes only,
//! so its keyframes are recorded smaller than the run's were) or a
//! SNAPSHOTS.jsonl (a RunInfo JSON line, then one TickSnapshot JSON per line);
//! FRAME.gray is one raw mono8 frame of the scenario's camera size, recorded
//! on every decimated tick. The runs are repeated alternately (the machine is
//! shared and noisy, so ratios are only meaningful side by side) and the best
//! time of each is kept. With SWARM_RECORDING_BENCH_OUT=DIR the recording of
//! the last run (frame_every 20) is kept as DIR/recording.mcap.

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::time::{Duration, Instant};
use swarm_common::snapshot::{FrameView, RunInfo, TickSnapshot};
use swarm_recording::{RecordOptions, Recorder};

const REPEATS: usize = 5;

struct Run {
    label: String,
    info: RunInfo,
    ticks: Vec<TickSnapshot>,
    frame: Vec<u8>,
    size: (u32, u32),
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .map(|v| {
            v.parse()
                .unwrap_or_else(|_| panic!("{name}: bad value {v:?}"))
        })
        .unwrap_or(default)
}

fn load(path: &str, frame: Option<&String>) -> Run {
    let (info, ticks) = if path.ends_with(".mcap") {
        let rec = swarm_recording::read(Path::new(path)).expect("recording");
        (rec.info, rec.ticks)
    } else {
        let text = std::fs::read_to_string(path).expect("snapshots file");
        let mut lines = text.lines();
        let info: RunInfo = serde_json::from_str(lines.next().unwrap()).unwrap();
        let ticks = lines.map(|l| serde_json::from_str(l).unwrap()).collect();
        (info, ticks)
    };
    let size = (
        info.scenario.camera.width_px,
        info.scenario.camera.height_px,
    );
    let frame = match frame {
        Some(f) => std::fs::read(f).expect("frame file"),
        None => common::frame_pixels(0, size.0, size.1),
    };
    Run {
        label: path.into(),
        info,
        ticks,
        frame,
        size,
    }
}

fn synthetic(n: usize, ticks: u64) -> Run {
    let info = common::info(n);
    Run {
        label: format!("synthetic N={n}"),
        ticks: (0..ticks).map(|t| common::snapshot(&info, t)).collect(),
        info,
        frame: common::frame_pixels(0, 640, 480),
        size: (640, 480),
    }
}

/// Records `run` once into `path`; returns the wall time, create to finish.
fn record(run: &Run, path: &Path, frame_every: u64) -> Duration {
    let options = RecordOptions {
        frame_every,
        flush_interval: Duration::from_secs(1),
        ..RecordOptions::default()
    };
    let (w, h) = run.size;
    let start = Instant::now();
    let mut rec = Recorder::create(path, &run.info, options).unwrap();
    for snap in &run.ticks {
        if rec.wants_frame(snap.tick) {
            rec.record_frame(&FrameView {
                tick: snap.tick,
                lit: 1,
                width: w,
                height: h,
                pixels: &run.frame,
            })
            .unwrap();
        }
        rec.record(snap).unwrap();
    }
    rec.finish().unwrap();
    start.elapsed()
}

/// Whether `back` is `written` as a recording keeps it: everything (its
/// robot states rounded), the peer estimates only where `back` has them
/// (keyframes).
fn same_but_peer_estimates(back: &[TickSnapshot], written: &[TickSnapshot]) -> bool {
    back.len() == written.len()
        && back.iter().zip(written).all(|(b, w)| {
            let mut w = swarm_recording::as_recorded(w);
            for (b, w) in b.agents.iter().zip(&mut w.agents) {
                if let (Some(b), Some(w)) = (b, w) {
                    if b.peer_estimates.is_empty() {
                        w.peer_estimates.clear();
                    }
                }
            }
            *b == w
        })
}

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let runs: Vec<Run> = match args.first() {
        Some(path) => vec![load(path, args.get(1))],
        None => {
            let ticks = env_or("SWARM_RECORDING_BENCH_TICKS", 400u64);
            std::env::var("SWARM_RECORDING_BENCH_N")
                .unwrap_or_else(|_| "5,50".into())
                .split(',')
                .map(|n| synthetic(n.trim().parse().expect("SWARM_RECORDING_BENCH_N"), ticks))
                .collect()
        }
    };
    for run in &runs {
        assert_eq!(
            run.frame.len(),
            (run.size.0 * run.size.1) as usize,
            "frame size"
        );
    }
    let dir = std::env::temp_dir().join(format!("swarm-recording-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("recording.mcap");
    for (label, frame_every) in [("no frames", 0), ("frame_every 20", 20)] {
        let mut best = vec![Duration::MAX; runs.len()];
        for _ in 0..REPEATS {
            for (run, best) in runs.iter().zip(&mut best) {
                *best = (*best).min(record(run, &path, frame_every));
            }
        }
        println!("{label}:");
        for (run, best) in runs.iter().zip(best) {
            // Each run's file is written once more to measure it and read it
            // back (the timed repeats overwrite one another).
            record(run, &path, frame_every);
            let size = std::fs::metadata(&path).unwrap().len();
            let start = Instant::now();
            let back = swarm_recording::read(&path).unwrap();
            let read_time = start.elapsed();
            assert!(
                same_but_peer_estimates(&back.ticks, &run.ticks),
                "{}: read back differs",
                run.label
            );
            let n = run.ticks.len() as f64;
            println!(
                "  {:<18} {:>5} ticks, {:>3} robots: {:>8.1} µs/tick (best of {REPEATS}, \
                 incl. create+finish), {:>9.0} bytes/tick, file {:>6.2} MB, read back {:>5.1} µs/tick",
                run.label,
                run.ticks.len(),
                run.info.scenario.robots.len(),
                best.as_secs_f64() * 1e6 / n,
                size as f64 / n,
                size as f64 / 1e6,
                read_time.as_secs_f64() * 1e6 / n,
            );
        }
    }
    match std::env::var_os("SWARM_RECORDING_BENCH_OUT") {
        Some(out) => {
            let out = Path::new(&out);
            std::fs::create_dir_all(out).unwrap();
            std::fs::rename(&path, out.join("recording.mcap")).unwrap();
        }
        None => std::fs::remove_file(&path).unwrap(),
    }
    std::fs::remove_dir(&dir).ok();
}
