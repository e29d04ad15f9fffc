//! The page in a real browser: headless chromium, driven over the DevTools
//! protocol in real time (with `--virtual-time-budget` chromium never lets
//! virtual time pass while an SSE stream is open, and `--dump-dom` without
//! it dumps at the load event, before any frame, so neither shows a live
//! page). The test loads the page while synthetic ticks are published at
//! 20 Hz, measures the update rate the page sees, clicks robot 2 with a real
//! mouse event, checks the page shows agent 2's ghosts and trust colours,
//! and saves a screenshot.
//!
//! Needs Debian's chromium (`apt-get install -y chromium`) at
//! $SWARM_CHROMIUM, default /usr/bin/chromium; without it the test fails.

mod support;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use swarm_view::ViewServer;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

const WINDOW: (u32, u32) = (1280, 800);

/// Chromium and its profile; killed (its whole process group, by pid) and
/// removed when dropped, also when the test fails.
struct Chromium {
    child: Child,
    profile: PathBuf,
}

impl Chromium {
    fn launch() -> Self {
        let binary = std::env::var("SWARM_CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
        assert!(
            Path::new(&binary).exists(),
            "chromium not found at {binary}: `cargo xtask test` installs it, or \
             `apt-get install -y chromium` \
             (or point SWARM_CHROMIUM at a chromium binary)"
        );
        let profile = std::env::temp_dir().join(format!(
            "swarm-view-chromium-{}-{}",
            std::process::id(),
            unique_suffix()
        ));
        std::fs::create_dir_all(&profile).unwrap();
        let log = std::fs::File::create(profile.join("chromium.log")).unwrap();
        let child = Command::new(&binary)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--remote-debugging-port=0",
                "--hide-scrollbars",
                &format!("--window-size={},{}", WINDOW.0, WINDOW.1),
                &format!("--user-data-dir={}", profile.display()),
                "about:blank",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            // Its own process group, so its helpers die with it.
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {binary}: {e}"));
        Self { child, profile }
    }

    /// The DevTools port chromium picked, from the file it writes.
    fn devtools_port(&mut self) -> u16 {
        let file = self.profile.join("DevToolsActivePort");
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Ok(text) = std::fs::read_to_string(&file)
                && let Some(port) = text.lines().next().and_then(|l| l.parse().ok())
            {
                return port;
            }
            if let Some(status) = self.child.try_wait().unwrap() {
                panic!(
                    "chromium exited ({status}); see {}",
                    self.profile.join("chromium.log").display()
                );
            }
            assert!(
                Instant::now() < deadline,
                "chromium wrote no DevToolsActivePort in 30 s"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

/// Distinguishes profiles of runs that reuse a pid.
fn unique_suffix() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

impl Drop for Chromium {
    fn drop(&mut self) {
        let pid = self.child.id() as libc::pid_t;
        // SAFETY: kill(2) on the process group this test created.
        unsafe {
            libc::kill(-pid, libc::SIGKILL);
        }
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.profile);
    }
}

/// A GET to chromium's DevTools HTTP endpoint, which keeps the connection
/// open: read the head, then exactly Content-Length bytes.
fn http_get(port: u16, path: &str) -> String {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n"
    )
    .unwrap();
    let mut received = Vec::new();
    let mut chunk = [0u8; 4096];
    loop {
        let n = stream.read(&mut chunk).expect("DevTools HTTP answer");
        assert!(n > 0, "DevTools HTTP closed early");
        received.extend_from_slice(&chunk[..n]);
        let text = String::from_utf8_lossy(&received).to_string();
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let length: usize = head
                .lines()
                .find_map(|l| {
                    let (name, value) = l.split_once(':')?;
                    name.eq_ignore_ascii_case("content-length")
                        .then(|| value.trim().parse().ok())?
                })
                .expect("a Content-Length");
            if body.len() >= length {
                return body[..length].to_string();
            }
        }
    }
}

/// A DevTools protocol session with one page.
struct DevTools {
    socket: WebSocket<MaybeTlsStream<TcpStream>>,
    next_id: u64,
}

impl DevTools {
    fn attach(port: u16) -> Self {
        let targets: Value = serde_json::from_str(&http_get(port, "/json/list")).unwrap();
        let page = targets
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["type"] == "page")
            .expect("chromium has a page");
        let url = page["webSocketDebuggerUrl"].as_str().unwrap();
        let (socket, _) = tungstenite::connect(url).unwrap();
        if let MaybeTlsStream::Plain(stream) = socket.get_ref() {
            stream
                .set_read_timeout(Some(Duration::from_secs(10)))
                .unwrap();
        }
        Self { socket, next_id: 1 }
    }

    fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let request = json!({"id": id, "method": method, "params": params});
        self.socket
            .send(Message::Text(request.to_string().into()))
            .unwrap();
        loop {
            let Message::Text(text) = self.socket.read().unwrap() else {
                continue;
            };
            let reply: Value = serde_json::from_str(text.as_str()).unwrap();
            // Protocol events (no id) and other replies are not ours.
            if reply["id"] != id {
                continue;
            }
            assert!(reply.get("error").is_none(), "{method}: {reply}");
            return reply["result"].clone();
        }
    }

    fn evaluate(&mut self, expression: &str) -> Value {
        let result = self.call(
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true}),
        );
        result["result"]["value"].clone()
    }

    /// The state the page publishes for tests (null before it has one).
    fn page_state(&mut self) -> Value {
        let text = self.evaluate("JSON.stringify(window.swarmViewState || null)");
        serde_json::from_str(text.as_str().unwrap()).unwrap()
    }

    fn wait_for(&mut self, what: &str, ok: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            let state = self.page_state();
            if ok(&state) {
                return state;
            }
            assert!(
                Instant::now() < deadline,
                "page never showed {what}; last state {state}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn click(&mut self, x: f64, y: f64) {
        for kind in ["mousePressed", "mouseReleased"] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1}),
            );
        }
    }
}

/// `rgb(r,g,b)` as numbers.
fn rgb(colour: &Value) -> [u32; 3] {
    let text = colour.as_str().unwrap();
    let inner = text.trim_start_matches("rgb(").trim_end_matches(')');
    let parts: Vec<u32> = inner
        .split(',')
        .map(|p| p.trim().parse().unwrap())
        .collect();
    [parts[0], parts[1], parts[2]]
}

#[test]
fn the_page_renders_live_and_a_click_selects_an_agent() {
    let server = Arc::new(
        ViewServer::start(SocketAddr::from(([127, 0, 0, 1], 0)), &support::info()).unwrap(),
    );
    let publisher = support::Publisher::start(Arc::clone(&server), 20.0);
    let mut chromium = Chromium::launch();
    let port = chromium.devtools_port();
    let mut devtools = DevTools::attach(port);
    // The window's viewport is smaller than the window; fix it exactly.
    devtools.call(
        "Emulation.setDeviceMetricsOverride",
        json!({"width": WINDOW.0, "height": WINDOW.1, "deviceScaleFactor": 1, "mobile": false}),
    );
    devtools.call("Page.navigate", json!({"url": server.url()}));

    let first = devtools.wait_for("five frames", |s| s["messages"].as_u64() >= Some(5));
    assert_eq!(first["runId"], "view-test-run");
    std::thread::sleep(Duration::from_secs(1));
    let second = devtools.page_state();
    let frames = second["messages"].as_u64().unwrap() - first["messages"].as_u64().unwrap();
    let seconds = (second["at"].as_f64().unwrap() - first["at"].as_f64().unwrap()) / 1000.0;
    let rate = frames as f64 / seconds;
    println!(
        "page received {rate:.1} updates/s (its own count over the last second: {})",
        second["rate"]
    );
    assert!(rate >= 10.0, "page updated {rate:.1} times/s");
    assert!(
        second["rate"].as_u64() >= Some(10),
        "page's own rate {}",
        second["rate"]
    );
    assert!(
        second["tick"].as_u64() > first["tick"].as_u64(),
        "ticks do not advance"
    );
    assert_eq!(second["robotsDrawn"], support::ROBOTS);
    assert!(second["linksDrawn"].as_u64() > Some(0), "no links drawn");
    assert_eq!(second["ghostsDrawn"], 0, "ghosts without a selection");
    let header = devtools.evaluate("document.querySelector('header').innerText");
    assert!(
        header.as_str().unwrap().contains("view-test-run"),
        "{header}"
    );

    // A real click on robot 2, where the page says it drew it.
    let state = devtools.page_state();
    let at = &state["screen"]["2"];
    devtools.click(at[0].as_f64().unwrap(), at[1].as_f64().unwrap());
    let selected = devtools.wait_for("agent 2 selected with its ghosts", |s| {
        s["selected"] == 2 && s["focusId"] == 2 && s["ghostsDrawn"] == support::ROBOTS - 1
    });
    // Coloured by agent 2's trust: distrusted robot 1 red, robot 3 green.
    let [r, g, _] = rgb(&selected["fills"]["1"]);
    assert!(
        r > 150 && g < 100,
        "robot 1 not red: {}",
        selected["fills"]["1"]
    );
    let [r, g, _] = rgb(&selected["fills"]["3"]);
    assert!(
        g > 120 && r < 100,
        "robot 3 not green: {}",
        selected["fills"]["3"]
    );
    let panel = devtools.evaluate("document.getElementById('selected-panel').innerText");
    assert!(panel.as_str().unwrap().contains("Agent 2"), "{panel}");

    // The kill of robot 5 (tick 30) is in the event list by now.
    let events = devtools.wait_for("the kill event", |s| s["events"].as_u64() >= Some(1));
    let list = devtools.evaluate("document.getElementById('events').innerText");
    assert!(
        list.as_str().unwrap().contains("kill 5"),
        "{list} ({events})"
    );

    let shot = devtools.call("Page.captureScreenshot", json!({"format": "png"}));
    let png = data_encoding::BASE64
        .decode(shot["data"].as_str().unwrap().as_bytes())
        .unwrap();
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("swarm-view-browser.png");
    std::fs::write(&path, &png).unwrap();
    println!("screenshot: {}", path.display());
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(&png[12..16], b"IHDR");
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(png[20..24].try_into().unwrap());
    assert_eq!((width, height), WINDOW);
    assert!(
        png.len() > 20_000,
        "suspiciously small screenshot: {} bytes",
        png.len()
    );

    drop(devtools);
    drop(chromium);
    drop(publisher);
    Arc::into_inner(server).unwrap().shutdown();
}
