//! `swarm run --view`: the world of a real multi-process swarm serves the
//! live view, which streams the swarm's ticks at ≥ 10 Hz. (The page itself is
//! tested in a real headless browser in view/tests/browser.rs.)

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use swarm_tests::{Scratch, binary, summary, swarm, unique_run_id, wait_for};

/// Ends the launcher by pid if the test fails before it exits.
struct Launcher(std::process::Child);

impl Drop for Launcher {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

#[test]
fn a_running_swarm_streams_its_ticks_to_the_live_view() {
    let dir = Scratch::new("view-run");
    let run_id = unique_run_id("view");
    let mut launcher = Launcher(
        Command::new(binary("swarm"))
            .args([
                "run",
                "--mode",
                "realtime",
                "--agents",
                "3",
                "--duration",
                "60",
            ])
            .args([
                "--view",
                "--quiet",
                "--no-record",
                "--run-id",
                &run_id,
                "--out",
            ])
            .arg(dir.path())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // The launcher learns the URL from the world and reports it in `status`.
    let url = wait_for("the view's URL", Duration::from_secs(60), || {
        let o = swarm(&["ctl", &run_id, "status", "--json"]);
        let reply: launcher::ctl::Reply = serde_json::from_slice(&o.stdout).ok()?;
        reply.status?.view
    });
    let addr = url
        .trim()
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string();

    let mut stream = TcpStream::connect(&addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    write!(stream, "GET /events HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut reader = BufReader::new(stream);
    let mut head = String::new();
    while !head.ends_with("\r\n\r\n") {
        assert!(reader.read_line(&mut head).unwrap() > 0, "{head}");
    }
    assert!(head.contains("text/event-stream"), "{head}");
    // Frames over two seconds of a 20 Hz realtime run.
    let started = Instant::now();
    let mut ticks = Vec::new();
    while started.elapsed() < Duration::from_secs(2) {
        let mut line = String::new();
        assert!(reader.read_line(&mut line).unwrap() > 0, "stream ended");
        if let Some(json) = line.strip_prefix("data: ") {
            let frame: serde_json::Value = serde_json::from_str(json).unwrap();
            assert_eq!(frame["truth"].as_array().unwrap().len(), 3);
            ticks.push(frame["tick"].as_u64().unwrap());
        }
    }
    let rate = ticks.len() as f64 / started.elapsed().as_secs_f64();
    assert!(rate >= 10.0, "{rate:.1} updates/s");
    assert!(
        ticks.windows(2).all(|w| w[0] < w[1]),
        "ticks advance: {ticks:?}"
    );

    let o = swarm(&["ctl", &run_id, "stop"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let status = wait_for("the launcher to exit", Duration::from_secs(30), || {
        launcher.0.try_wait().unwrap()
    });
    assert!(status.success());
    assert!(summary(dir.path()).ticks < 1200, "stopped early");
    assert!(
        TcpStream::connect(&addr).is_err(),
        "the view is shut down with the world"
    );
}
