//! The server over plain TCP, as a browser would see it.

mod support;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::time::{Duration, Instant};

use swarm_view::{MAX_CONNECTIONS, ViewServer};

fn start() -> ViewServer {
    ViewServer::start(SocketAddr::from(([127, 0, 0, 1], 0)), &support::info()).unwrap()
}

fn request(addr: SocketAddr, head: &str) -> (String, String) {
    let mut stream = TcpStream::connect(addr).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    stream.write_all(head.as_bytes()).unwrap();
    let mut response = String::new();
    stream.read_to_string(&mut response).unwrap();
    let (head, body) = response.split_once("\r\n\r\n").expect("a header block");
    (head.to_string(), body.to_string())
}

fn get(addr: SocketAddr, path: &str) -> (String, String) {
    request(addr, &format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n"))
}

/// An `/events` client reading frames line by line.
struct EventClient {
    reader: BufReader<TcpStream>,
}

impl EventClient {
    fn connect(addr: SocketAddr, path: &str) -> (Self, String) {
        let mut stream = TcpStream::connect(addr).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(3)))
            .unwrap();
        write!(stream, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        let mut reader = BufReader::new(stream);
        let mut head = String::new();
        loop {
            let mut line = String::new();
            reader.read_line(&mut line).unwrap();
            if line == "\r\n" || line.is_empty() {
                break;
            }
            head.push_str(&line);
        }
        (Self { reader }, head)
    }

    /// The next frame, or None at the end of the stream.
    fn next_frame(&mut self) -> Option<serde_json::Value> {
        loop {
            let mut line = String::new();
            if self.reader.read_line(&mut line).ok()? == 0 {
                return None;
            }
            if let Some(json) = line.strip_prefix("data: ") {
                return Some(serde_json::from_str(json).unwrap());
            }
        }
    }

    /// Frames received during `window`.
    fn collect_for(&mut self, window: Duration) -> Vec<serde_json::Value> {
        let until = Instant::now() + window;
        let mut frames = Vec::new();
        while Instant::now() < until {
            frames.push(self.next_frame().expect("the stream ended early"));
        }
        frames
    }
}

#[test]
fn page_info_and_errors() {
    let server = start();
    let addr = server.local_addr();
    assert_eq!(server.url(), format!("http://127.0.0.1:{}/", addr.port()));

    let (head, body) = get(addr, "/");
    assert!(head.starts_with("HTTP/1.1 200 OK\r\n"), "{head}");
    assert!(head.contains("Content-Type: text/html"), "{head}");
    assert_eq!(body, swarm_view::PAGE);
    assert!(body.contains("<canvas id=\"arena\">"));

    let (head, body) = get(addr, "/info");
    assert!(head.starts_with("HTTP/1.1 200 OK\r\n"), "{head}");
    assert!(head.contains("Content-Type: application/json"), "{head}");
    let info: swarm_common::snapshot::RunInfo = serde_json::from_str(&body).unwrap();
    assert_eq!(info, support::info());

    let (head, _) = get(addr, "/nothing-here");
    assert!(head.starts_with("HTTP/1.1 404 "), "{head}");
    let (head, _) = request(addr, "POST / HTTP/1.1\r\nContent-Length: 0\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 405 "), "{head}");
    assert!(head.contains("Allow: GET"), "{head}");
    let (head, _) = request(addr, "garbage\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 400 "), "{head}");
    server.shutdown();
}

#[test]
fn events_arrive_at_the_publish_rate_and_carry_the_focus() {
    let server = Arc::new(start());
    let addr = server.local_addr();
    let (mut client, head) = EventClient::connect(addr, "/events?focus=2");
    assert!(head.starts_with("HTTP/1.1 200 OK\r\n"), "{head}");
    assert!(head.contains("Content-Type: text/event-stream"), "{head}");
    let publisher = support::Publisher::start(Arc::clone(&server), 20.0);
    // The first frame may wait for the first publish; measure after it.
    client.next_frame().unwrap();
    let started = Instant::now();
    let frames = client.collect_for(Duration::from_secs(1));
    let rate = frames.len() as f64 / started.elapsed().as_secs_f64();
    println!("received {rate:.1} frames/s at 20 Hz publishing");
    assert!(rate >= 10.0, "only {rate:.1} frames/s");
    let ticks: Vec<u64> = frames.iter().map(|f| f["tick"].as_u64().unwrap()).collect();
    assert!(ticks.windows(2).all(|w| w[0] < w[1]), "ticks {ticks:?}");

    let frame = frames.last().unwrap();
    assert_eq!(frame["truth"].as_array().unwrap().len(), support::ROBOTS);
    assert_eq!(frame["focus"]["id"], 2);
    assert_eq!(
        frame["focus"]["trust"][0].as_f64().unwrap(),
        support::DISTRUST
    );
    assert_eq!(frame["agents"][0]["mode"], "forced-path");
    // Robot 1 is distrusted by every other agent.
    assert_eq!(frame["trust_in"][0].as_f64().unwrap(), support::DISTRUST);
    drop(publisher);
    drop(client);
    Arc::into_inner(server).unwrap().shutdown();
}

#[test]
fn fast_publishing_is_thinned_but_no_event_is_dropped() {
    let server = Arc::new(start());
    let (mut client, _) = EventClient::connect(server.local_addr(), "/events");
    // 400 Hz: ticks 30 and 60 (the kill and the restart) pass within 0.2 s,
    // far faster than a client is sent frames.
    let publisher = support::Publisher::start(Arc::clone(&server), 400.0);
    let started = Instant::now();
    let frames = client.collect_for(Duration::from_secs(1));
    let elapsed = started.elapsed().as_secs_f64();
    let published = publisher.stop();
    let rate = frames.len() as f64 / elapsed;
    println!("{published} ticks published, {rate:.1} frames/s received");
    assert!(published > 200, "publisher too slow: {published}");
    assert!(rate <= 22.0, "{rate:.1} frames/s: not rate limited");
    assert!(rate >= 10.0, "{rate:.1} frames/s");
    let skipped = frames
        .windows(2)
        .any(|w| w[1]["tick"].as_u64() > Some(w[0]["tick"].as_u64().unwrap() + 1));
    assert!(skipped, "expected intermediate ticks to be skipped");
    let events: Vec<(String, u64)> = frames
        .iter()
        .flat_map(|f| f["events"].as_array().unwrap().clone())
        .map(|e| {
            (
                e["kind"].as_str().unwrap().to_string(),
                e["tick"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        events,
        vec![
            ("kill".to_string(), support::KILL_TICK),
            ("restart".to_string(), support::RESTART_TICK)
        ]
    );
    drop(client);
    Arc::into_inner(server).unwrap().shutdown();
}

#[test]
fn a_client_that_disconnects_does_not_disturb_the_others() {
    let server = Arc::new(start());
    let addr = server.local_addr();
    let publisher = support::Publisher::start(Arc::clone(&server), 20.0);
    let (mut staying, _) = EventClient::connect(addr, "/events");
    let (mut leaving, _) = EventClient::connect(addr, "/events?focus=3");
    leaving.next_frame().unwrap();
    staying.next_frame().unwrap();
    assert_eq!(server.open_connections(), 2);
    drop(leaving);
    // Its thread notices at one of the next writes and ends.
    let deadline = Instant::now() + Duration::from_secs(3);
    while server.open_connections() > 1 {
        assert!(
            Instant::now() < deadline,
            "the dropped client's thread lives on"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let frames = staying.collect_for(Duration::from_millis(500));
    assert!(
        frames.len() >= 5,
        "{} frames after the other left",
        frames.len()
    );
    // A late client still learns of the kill that happened before it came.
    let (mut late, _) = EventClient::connect(addr, "/events");
    while publisher_tick(&mut late) < support::KILL_TICK {}
    drop(publisher);
    drop((staying, late));
    Arc::into_inner(server).unwrap().shutdown();
}

fn publisher_tick(client: &mut EventClient) -> u64 {
    let frame = client.next_frame().unwrap();
    let tick = frame["tick"].as_u64().unwrap();
    if tick > support::KILL_TICK {
        let kinds: Vec<&str> = frame["events"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["kind"].as_str().unwrap())
            .collect();
        assert!(kinds.contains(&"kill"), "no replayed kill in {frame}");
        return u64::MAX;
    }
    tick
}

#[test]
fn connections_beyond_the_limit_are_refused_with_503() {
    let server = start();
    let addr = server.local_addr();
    // Idle connections that never send a request hold a thread each.
    let idle: Vec<TcpStream> = (0..MAX_CONNECTIONS)
        .map(|_| TcpStream::connect(addr).unwrap())
        .collect();
    let deadline = Instant::now() + Duration::from_secs(3);
    while server.open_connections() < MAX_CONNECTIONS {
        assert!(Instant::now() < deadline, "idle connections not accepted");
        std::thread::sleep(Duration::from_millis(10));
    }
    let (head, _) = get(addr, "/");
    assert!(head.starts_with("HTTP/1.1 503 "), "{head}");
    drop(idle);
    let deadline = Instant::now() + Duration::from_secs(3);
    while server.open_connections() > 0 {
        assert!(Instant::now() < deadline, "closed connections not released");
        std::thread::sleep(Duration::from_millis(10));
    }
    let (head, _) = get(addr, "/");
    assert!(head.starts_with("HTTP/1.1 200 "), "{head}");
    server.shutdown();
}

#[test]
fn shutdown_closes_streams_and_frees_the_port() {
    let server = Arc::new(start());
    let addr = server.local_addr();
    let publisher = support::Publisher::start(Arc::clone(&server), 20.0);
    let (mut client, _) = EventClient::connect(addr, "/events");
    client.next_frame().unwrap();
    // An idle connection blocked reading its request must not hold shutdown.
    let _idle = TcpStream::connect(addr).unwrap();
    drop(publisher);
    let started = Instant::now();
    Arc::into_inner(server).unwrap().shutdown();
    assert!(
        started.elapsed() < Duration::from_secs(1),
        "shutdown took {:?}",
        started.elapsed()
    );
    // The stream ends (after at most a frame already in flight).
    let mut rest = 0;
    while client.next_frame().is_some() {
        rest += 1;
        assert!(rest < 3, "the stream goes on after shutdown");
    }
    TcpListener::bind(addr).expect("the port is free again");
}

/// Sends `GET / HTTP/1.1\r\n` one byte every 90 ms (never the blank line)
/// until the server closes the connection or `for_at_most` passes; returns
/// how long the server put up with it.
fn trickle(addr: SocketAddr, for_at_most: Duration) -> Duration {
    let mut stream = TcpStream::connect(addr).unwrap();
    let started = Instant::now();
    let bytes = b"GET / HTTP/1.1\r\nX-Slow: "
        .iter()
        .chain(std::iter::repeat(&b'a'));
    for &b in bytes {
        if started.elapsed() > for_at_most || stream.write_all(&[b]).is_err() {
            break;
        }
        std::thread::sleep(Duration::from_millis(90));
    }
    started.elapsed()
}

#[test]
fn a_client_trickling_its_request_is_dropped_at_the_request_deadline() {
    let server = start();
    let addr = server.local_addr();
    let held = trickle(addr, Duration::from_secs(20));
    assert!(held < Duration::from_secs(9), "held for {held:?}");
    server.shutdown();
}

#[test]
fn slow_clients_and_a_trickle_into_the_overload_path_block_neither_accept_nor_shutdown() {
    let server = start();
    let addr = server.local_addr();
    let idle: Vec<TcpStream> = (0..MAX_CONNECTIONS)
        .map(|_| TcpStream::connect(addr).unwrap())
        .collect();
    let deadline = Instant::now() + Duration::from_secs(3);
    while server.open_connections() < MAX_CONNECTIONS {
        assert!(Instant::now() < deadline, "idle connections not accepted");
        std::thread::sleep(Duration::from_millis(10));
    }
    let trickler = std::thread::spawn(move || trickle(addr, Duration::from_secs(10)));
    std::thread::sleep(Duration::from_millis(300));
    // While the trickler is in the overload path, others still get their
    // 503 at once.
    let t0 = Instant::now();
    let (head, _) = get(addr, "/");
    assert!(head.starts_with("HTTP/1.1 503 "), "{head}");
    assert!(t0.elapsed() < Duration::from_secs(1), "{:?}", t0.elapsed());
    let t0 = Instant::now();
    server.shutdown();
    assert!(
        t0.elapsed() < Duration::from_secs(1),
        "shutdown took {:?}",
        t0.elapsed()
    );
    let held = trickler.join().unwrap();
    assert!(held < Duration::from_secs(5), "trickler held for {held:?}");
    drop(idle);
}
