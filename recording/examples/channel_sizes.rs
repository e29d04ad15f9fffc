//! What each channel of a recording costs:
//!
//!     cargo run --release -p swarm-recording --example channel_sizes -- DIR/recording.mcap
//!
//! Per topic group (`/agent/*/status` counted together): messages, bytes
//! as written, and bytes after zstd at the writer's level (each group's
//! messages compressed on their own in 1 MiB pieces, as chunks are; the
//! file's chunks mix the channels, so the sum differs a little from the
//! file). Also the time zstd takes for each.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// zstd's default level, the writer's.
const LEVEL: i32 = 3;
const PIECE: usize = 1 << 20;

#[derive(Default)]
struct Group {
    messages: u64,
    raw: Vec<u8>,
    compressed: usize,
    time: Duration,
}

impl Group {
    fn compress(&mut self, all: bool) {
        while self.raw.len() >= PIECE || (all && !self.raw.is_empty()) {
            let n = self.raw.len().min(PIECE);
            let start = Instant::now();
            let out = zstd::bulk::compress(&self.raw[..n], LEVEL).expect("zstd");
            self.time += start.elapsed();
            self.compressed += out.len();
            self.raw.drain(..n);
        }
    }
}

fn group_of(topic: &str) -> String {
    match topic.strip_prefix("/agent/") {
        Some(rest) => match rest.split_once('/') {
            Some((_, kind)) => format!("/agent/*/{kind}"),
            None => topic.into(),
        },
        None => topic.into(),
    }
}

fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: channel_sizes FILE.mcap");
    let bytes = std::fs::read(&path).expect("read the file");
    let mut groups = BTreeMap::<String, (Group, u64)>::new();
    let mut ticks = 0u64;
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("a message");
        let (g, raw_total) = groups.entry(group_of(&m.channel.topic)).or_default();
        g.messages += 1;
        *raw_total += m.data.len() as u64;
        g.raw.extend_from_slice(&m.data);
        g.compress(false);
        if m.channel.topic == "/tf" {
            ticks += 1;
        }
    }
    println!(
        "{path}: {:.1} MB, {ticks} ticks, {:.0} bytes/tick",
        bytes.len() as f64 / 1e6,
        bytes.len() as f64 / ticks.max(1) as f64
    );
    println!(
        "{:<22} {:>9} {:>12} {:>12} {:>10} {:>9}",
        "channel", "messages", "raw B/tick", "zstd B/tick", "zstd µs/t", "ratio"
    );
    let (mut raw_sum, mut z_sum, mut t_sum) = (0u64, 0usize, Duration::ZERO);
    for (name, (g, raw)) in &mut groups {
        g.compress(true);
        raw_sum += *raw;
        z_sum += g.compressed;
        t_sum += g.time;
        let per = |x: f64| x / ticks.max(1) as f64;
        println!(
            "{name:<22} {:>9} {:>12.0} {:>12.0} {:>10.1} {:>9.2}",
            g.messages,
            per(*raw as f64),
            per(g.compressed as f64),
            per(g.time.as_secs_f64() * 1e6),
            *raw as f64 / g.compressed.max(1) as f64
        );
    }
    let per = |x: f64| x / ticks.max(1) as f64;
    println!(
        "{:<22} {:>9} {:>12.0} {:>12.0} {:>10.1}",
        "all",
        "",
        per(raw_sum as f64),
        per(z_sum as f64),
        per(t_sum.as_secs_f64() * 1e6)
    );
}
