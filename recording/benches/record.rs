//! Cost of recording per tick and size of the file.
//!
//!     cargo bench -p swarm-recording --bench record [-- SNAPSHOTS.jsonl [FRAME.gray]]
//!
//! SNAPSHOTS.jsonl: a RunInfo JSON line, then one TickSnapshot JSON per line;
//! FRAME.gray: one raw mono8 frame of the scenario's camera size, recorded on
//! every decimated tick. Without arguments: a synthetic 5-robot, 1200-tick run
//! with 640x480 frames. With SWARM_RECORDING_BENCH_OUT=DIR the last
//! recording (frame_every 20) is kept as DIR/recording.mcap.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::{Duration, Instant};
use swarm_common::snapshot::{FrameView, RunInfo, TickSnapshot};
use swarm_recording::{RecordOptions, Recorder};

fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let (info, ticks, frame, (w, h)) = match args.first() {
        Some(path) => {
            let text = std::fs::read_to_string(path).expect("snapshots file");
            let mut lines = text.lines();
            let info: RunInfo = serde_json::from_str(lines.next().unwrap()).unwrap();
            let ticks: Vec<TickSnapshot> =
                lines.map(|l| serde_json::from_str(l).unwrap()).collect();
            let size = (
                info.scenario.camera.width_px,
                info.scenario.camera.height_px,
            );
            let frame = match args.get(1) {
                Some(f) => std::fs::read(f).expect("frame file"),
                None => common::frame_pixels(0, size.0, size.1),
            };
            (info, ticks, frame, size)
        }
        None => {
            let info = common::info(5);
            let ticks = (0..1200).map(|t| common::snapshot(&info, t)).collect();
            (info, ticks, common::frame_pixels(0, 640, 480), (640, 480))
        }
    };
    assert_eq!(frame.len(), (w * h) as usize, "frame size");
    let dir = std::env::temp_dir().join(format!("swarm-recording-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("recording.mcap");
    for (label, frame_every) in [("no frames", 0), ("frame_every 20", 20)] {
        let options = RecordOptions {
            frame_every,
            flush_interval: Duration::from_secs(1),
        };
        let mut best = Duration::MAX;
        for _ in 0..3 {
            let start = Instant::now();
            let mut rec = Recorder::create(&path, &info, options).unwrap();
            for snap in &ticks {
                if rec.wants_frame(snap.tick) {
                    rec.record_frame(&FrameView {
                        tick: snap.tick,
                        lit: 1,
                        width: w,
                        height: h,
                        pixels: &frame,
                    })
                    .unwrap();
                }
                rec.record(snap).unwrap();
            }
            rec.finish().unwrap();
            best = best.min(start.elapsed());
        }
        let size = std::fs::metadata(&path).unwrap().len();
        let start = Instant::now();
        let back = swarm_recording::read(&path).unwrap();
        let read_time = start.elapsed();
        assert_eq!(back.ticks, ticks);
        println!(
            "{label}: {} ticks, {} robots: {:.1} µs/tick (best of 3, incl. create+finish), \
             file {:.2} MB, read back {:.0} ms",
            ticks.len(),
            info.scenario.robots.len(),
            best.as_secs_f64() * 1e6 / ticks.len() as f64,
            size as f64 / 1e6,
            read_time.as_secs_f64() * 1e3,
        );
    }
    match std::env::var_os("SWARM_RECORDING_BENCH_OUT") {
        Some(out) => {
            let out = std::path::Path::new(&out);
            std::fs::create_dir_all(out).unwrap();
            std::fs::rename(&path, out.join("recording.mcap")).unwrap();
        }
        None => std::fs::remove_file(&path).unwrap(),
    }
    std::fs::remove_dir(&dir).ok();
}
