//! Renders the report of a snapshot file and prints how long it took:
//!
//!     cargo run --release -p swarm-report --example render_jsonl -- SNAPSHOTS.jsonl OUT_DIR [WIDTH HEIGHT]
//!
//! SNAPSHOTS.jsonl: the run's RunInfo as JSON on the first line, then one
//! TickSnapshot as JSON per line.

use std::io::BufRead;
use std::time::Instant;
use swarm_common::snapshot::{RunInfo, TickSnapshot};
use swarm_report::{ReportOptions, write_report};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let (Some(input), Some(out)) = (args.next(), args.next()) else {
        return Err("usage: render_jsonl SNAPSHOTS.jsonl OUT_DIR [WIDTH HEIGHT]".into());
    };
    let mut options = ReportOptions::default();
    if let (Some(width), Some(height)) = (args.next(), args.next()) {
        (options.width, options.height) = (width.parse()?, height.parse()?);
    }
    let started = Instant::now();
    let mut lines = std::io::BufReader::new(std::fs::File::open(&input)?).lines();
    let info: RunInfo = serde_json::from_str(&lines.next().ok_or("empty file")??)?;
    let ticks = lines
        .map(|line| Ok(serde_json::from_str::<TickSnapshot>(&line?)?))
        .collect::<Result<Vec<_>, Box<dyn std::error::Error>>>()?;
    let parsed = started.elapsed();

    let started = Instant::now();
    let written = write_report(out.as_ref(), &info, &ticks, &options)?;
    let rendered = started.elapsed();
    for path in &written {
        println!("{}", path.display());
    }
    println!(
        "{} ticks, {} robots: parsed in {:.3} s, write_report took {:.3} s for {} files",
        ticks.len(),
        info.scenario.robots.len(),
        parsed.as_secs_f64(),
        rendered.as_secs_f64(),
        written.len()
    );
    Ok(())
}
