//! Replays a snapshot file (first line RunInfo JSON, then one TickSnapshot
//! JSON per line) into the live view at the scenario's tick rate, to look at
//! the page without running a swarm:
//!
//!     cargo run -p swarm-view --example replay -- FILE.jsonl [PORT]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use swarm_common::snapshot::{RunInfo, TickSnapshot};
use swarm_view::ViewServer;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args.next().ok_or("usage: replay FILE.jsonl [PORT]")?;
    let port: u16 = args.next().map(|p| p.parse()).transpose()?.unwrap_or(0);
    let mut lines = BufReader::new(std::fs::File::open(&path)?).lines();
    let info: RunInfo = serde_json::from_str(&lines.next().ok_or("empty file")??)?;
    let server = ViewServer::start(SocketAddr::from(([127, 0, 0, 1], port)), &info)?;
    println!("{}", server.url());
    let period = Duration::from_secs_f64(info.scenario.dt);
    let start = Instant::now();
    for (k, line) in lines.enumerate() {
        let snap: TickSnapshot = serde_json::from_str(&line?)?;
        server.publish(&snap);
        let due = start + period * (k as u32 + 1);
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
    }
    println!("replay finished; serving the last tick, Ctrl-C to stop");
    loop {
        std::thread::park();
    }
}
