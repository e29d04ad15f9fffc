//! One-way latency between two *processes*, receiver blocked until woken,
//! three ways side by side with the same payload:
//!
//! 1. `transport`: a `PeerState` through `AgentPorts::send_state`/`inbox`,
//!    woken the way agents are woken: the sender (holding `WorldPorts` and
//!    agent 1) sends the state and `notify_tick`s; the peer (agent 2)
//!    `wait_tick`s, drains its inbox, answers with `send_state` and
//!    `notify_done`; the sender `wait_done`s and drains its inbox;
//! 2. `bare iceoryx2`: one publisher/subscriber pair plus one
//!    notifier/listener pair per direction, `ipc::Service`, same bytes;
//! 3. `UDP loopback`: the same bytes over a blocking UDP socket.
//!
//! Each is a ping-pong with a re-executed copy of this binary as the peer;
//! one-way latency = round trip / 2. Each runs twice: with the scheduler free
//! to put the two processes on different CPUs (the usual case), and with
//! both pinned to CPU 0, because on these VMs waking a process on the other,
//! idle vCPU costs far more than the messaging itself. Run with
//! `cargo bench -p transport` (env: `LATENCY_MESSAGES` round trips, default
//! 10,000; `LATENCY_AGENTS` sets the trust row length n, default 8).

use std::net::{SocketAddr, UdpSocket};
use std::process::{Child, Command as Process, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use swarm_common::{AgentId, PeerState, RobotState};
use transport::wire::InboxHeader;
use transport::{AgentPorts, Done, RunId, Wake, WorldPorts, iceoryx_config, remove_run_files};

const PEER: &str = "LATENCY_PEER";
const RUN: &str = "LATENCY_RUN";
const UDP_PORT: &str = "LATENCY_UDP_PORT";
const TIMEOUT: Duration = Duration::from_secs(5);
const WARMUP: usize = 500;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn agents() -> usize {
    env_usize("LATENCY_AGENTS", 8).clamp(2, 512)
}

fn ids() -> Vec<AgentId> {
    (1..=agents() as AgentId).collect()
}

/// Bytes of one `PeerState` on the wire: header + trust row.
fn payload_bytes() -> usize {
    size_of::<InboxHeader>() + 8 * agents()
}

fn state(from: AgentId, to: AgentId, tick: u64) -> PeerState {
    PeerState {
        from,
        to,
        tick,
        state: RobotState::at_rest(1.0, 2.0, 0.5),
        trust: vec![0.5; agents()],
        hops: 1,
        in_degree: 2,
    }
}

/// The peer process; killed on drop if it has not exited.
struct Peer(Child);

impl Peer {
    fn spawn(mode: &str, run: &RunId, extra: &[(&str, String)]) -> Self {
        let mut cmd = Process::new(std::env::current_exe().expect("own path"));
        cmd.env(PEER, mode)
            .env(RUN, run.as_str())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        for (k, v) in extra {
            cmd.env(k, v);
        }
        Self(cmd.spawn().expect("spawn peer"))
    }

    fn finish(mut self) {
        let deadline = Instant::now() + TIMEOUT;
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// One-way latencies in µs (round trip / 2), warm-up removed.
fn measure(messages: usize, mut round_trip: impl FnMut(u64)) -> Vec<f64> {
    let mut out = Vec::with_capacity(messages);
    for i in 0..WARMUP + messages {
        let t0 = Instant::now();
        round_trip(i as u64 + 1);
        let dt = t0.elapsed();
        if i >= WARMUP {
            out.push(dt.as_secs_f64() * 1e6 / 2.0);
        }
    }
    out
}

fn transport_ping(messages: usize) -> Vec<f64> {
    let run = RunId::unique("bench-transport");
    let ids = ids();
    let world = WorldPorts::create(&run, &ids, 8, 8).expect("world");
    let mut a = AgentPorts::create(&run, 1, &ids).expect("agent 1");
    let peer = Peer::spawn("transport", &run, &[]);
    // the peer's "ready": agent 2 has index 1
    let deadline = Instant::now() + TIMEOUT;
    while !world
        .wait_done(TIMEOUT)
        .expect("wait_done")
        .contains(&Done::Agent(1))
    {
        assert!(Instant::now() < deadline, "peer did not start");
    }
    let (mut states, mut requests) = (Vec::new(), Vec::new());
    let out = measure(messages, |tick| {
        a.send_state(&state(1, 2, tick)).expect("send_state");
        world.notify_tick(tick).expect("notify_tick");
        let done = world.wait_done(TIMEOUT).expect("wait_done");
        assert!(done.contains(&Done::Agent(1)), "no answer for tick {tick}");
        states.clear();
        a.inbox(&mut states, &mut requests).expect("inbox");
        assert!(states.iter().any(|s| s.tick == tick), "tick {tick} lost");
    });
    world.notify_stop().expect("stop");
    peer.finish();
    drop((world, a));
    let _ = remove_run_files(&run);
    out
}

fn transport_peer(run: &RunId) {
    let ids = ids();
    let mut b = AgentPorts::create(run, 2, &ids).expect("agent 2");
    b.notify_done().expect("ready");
    let (mut states, mut requests) = (Vec::new(), Vec::new());
    loop {
        match b.wait_tick(TIMEOUT).expect("wait_tick") {
            Wake::Stop | Wake::Timeout => return,
            Wake::Tick(tick) => {
                states.clear();
                b.inbox(&mut states, &mut requests).expect("inbox");
                b.send_state(&state(2, 1, tick)).expect("send_state");
                b.notify_done().expect("done");
            }
        }
    }
}

type Bare = ipc::Service;

struct BareEnd {
    _node: Node<Bare>,
    publisher: iceoryx2::port::publisher::Publisher<Bare, [u8], ()>,
    subscriber: iceoryx2::port::subscriber::Subscriber<Bare, [u8], ()>,
    notifier: iceoryx2::port::notifier::Notifier<Bare>,
    listener: iceoryx2::port::listener::Listener<Bare>,
}

/// `out`/`inn` name the directions ("ping", "pong").
fn bare_end(run: &RunId, out: &str, inn: &str) -> BareEnd {
    let node = NodeBuilder::new()
        .config(&iceoryx_config(run))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Bare>()
        .expect("node");
    let pubsub = |dir: &str| {
        node.service_builder(&format!("bench/{run}/{dir}").as_str().try_into().unwrap())
            .publish_subscribe::<[u8]>()
            .enable_safe_overflow(true)
            .open_or_create()
            .expect("pub/sub service")
    };
    let event = |dir: &str| {
        node.service_builder(
            &format!("bench/{run}/{dir}-event")
                .as_str()
                .try_into()
                .unwrap(),
        )
        .event()
        .open_or_create()
        .expect("event service")
    };
    let publisher = pubsub(out)
        .publisher_builder()
        .initial_max_slice_len(payload_bytes())
        .create()
        .expect("publisher");
    let subscriber = pubsub(inn)
        .subscriber_builder()
        .create()
        .expect("subscriber");
    let notifier = event(out).notifier_builder().create().expect("notifier");
    let listener = event(inn).listener_builder().create().expect("listener");
    BareEnd {
        _node: node,
        publisher,
        subscriber,
        notifier,
        listener,
    }
}

impl BareEnd {
    fn send(&self, bytes: &[u8]) {
        let sample = self.publisher.loan_slice_uninit(bytes.len()).expect("loan");
        sample.write_from_slice(bytes).send().expect("send");
        self.notifier.notify().expect("notify");
    }

    /// Waits for the notification, then takes the sample (iceoryx2's
    /// event-based pattern: one notification per sample); returns its first
    /// byte.
    fn receive(&self) -> Option<u8> {
        let deadline = Instant::now() + TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            self.listener.timed_wait(|_| {}, left).expect("wait");
            if let Some(s) = self.subscriber.receive().expect("receive") {
                return Some(s.payload()[0]);
            }
        }
    }
}

fn bare_ping(messages: usize) -> Vec<f64> {
    let run = RunId::unique("bench-bare");
    let end = bare_end(&run, "ping", "pong");
    let peer = Peer::spawn("bare", &run, &[]);
    assert_eq!(end.receive(), Some(0xee), "peer did not start");
    let mut bytes = vec![0u8; payload_bytes()];
    let out = measure(messages, |i| {
        bytes[0] = (i % 200) as u8;
        end.send(&bytes);
        assert_eq!(end.receive(), Some(bytes[0]), "lost message {i}");
    });
    bytes[0] = 0xff; // stop
    end.send(&bytes);
    peer.finish();
    drop(end);
    let _ = remove_run_files(&run);
    out
}

fn bare_peer(run: &RunId) {
    let end = bare_end(run, "pong", "ping");
    let mut bytes = vec![0u8; payload_bytes()];
    bytes[0] = 0xee; // ready
    end.send(&bytes);
    while let Some(b) = end.receive() {
        if b == 0xff {
            return;
        }
        bytes[0] = b;
        end.send(&bytes);
    }
}

fn udp_ping(messages: usize) -> Vec<f64> {
    let socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
    socket.set_read_timeout(Some(TIMEOUT)).unwrap();
    let port = socket.local_addr().unwrap().port();
    let run = RunId::unique("bench-udp");
    let peer = Peer::spawn("udp", &run, &[(UDP_PORT, port.to_string())]);
    let mut buf = vec![0u8; 65536];
    let (_, peer_addr) = socket.recv_from(&mut buf).expect("peer did not start");
    socket.connect(peer_addr).unwrap();
    let mut bytes = vec![0u8; payload_bytes()];
    let out = measure(messages, |i| {
        bytes[0] = (i % 200) as u8;
        socket.send(&bytes).expect("send");
        let n = socket.recv(&mut buf).expect("recv");
        assert_eq!((n, buf[0]), (bytes.len(), bytes[0]), "lost message {i}");
    });
    socket.send(&[0xff]).expect("stop");
    peer.finish();
    out
}

fn udp_peer() {
    let port: u16 = std::env::var(UDP_PORT).unwrap().parse().unwrap();
    let socket = UdpSocket::bind("127.0.0.1:0").expect("bind");
    socket.set_read_timeout(Some(TIMEOUT)).unwrap();
    let parent: SocketAddr = ([127, 0, 0, 1], port).into();
    socket.connect(parent).unwrap();
    socket.send(&[0xee]).expect("ready");
    let mut buf = vec![0u8; 65536];
    while let Ok(n) = socket.recv(&mut buf) {
        if n == 1 && buf[0] == 0xff {
            return;
        }
        socket.send(&buf[..n]).expect("send");
    }
}

/// Sets this process's CPU affinity (inherited by peers spawned after it);
/// returns the previous mask.
fn set_affinity(mask: Option<libc::cpu_set_t>) -> libc::cpu_set_t {
    // SAFETY: plain libc calls on a zeroed, correctly sized cpu_set_t for
    // the calling process (pid 0).
    unsafe {
        let mut old: libc::cpu_set_t = std::mem::zeroed();
        let size = size_of::<libc::cpu_set_t>();
        libc::sched_getaffinity(0, size, &mut old);
        let new = mask.unwrap_or_else(|| {
            let mut one: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(0, &mut one);
            one
        });
        if libc::sched_setaffinity(0, size, &new) != 0 {
            eprintln!("cannot pin to CPU 0: {}", std::io::Error::last_os_error());
        }
        old
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i]
}

fn main() {
    if let Ok(mode) = std::env::var(PEER) {
        let run = RunId::new(std::env::var(RUN).expect("run id")).expect("valid run id");
        match mode.as_str() {
            "transport" => transport_peer(&run),
            "bare" => bare_peer(&run),
            "udp" => udp_peer(),
            other => panic!("unknown peer mode {other}"),
        }
        return;
    }
    // `cargo bench` passes --bench; `cargo test --all-targets` does not, and
    // then a short smoke run is enough.
    let benching = std::env::args().any(|a| a == "--bench");
    let messages = env_usize("LATENCY_MESSAGES", if benching { 10_000 } else { 100 }).max(1);
    println!(
        "one-way latency, two processes, receiver woken (not polling); \
         {messages} round trips each (+{WARMUP} warm-up), one-way = RTT/2; \
         payload {} bytes (PeerState, n = {})",
        payload_bytes(),
        agents()
    );
    println!(
        "{:<52} {:>10} {:>10} {:>10}",
        "path", "median µs", "p99 µs", "max µs"
    );
    type Bench = fn(usize) -> Vec<f64>;
    let rows: [(&str, Bench); 3] = [
        (
            "transport: send_state/inbox + tick/done events",
            transport_ping,
        ),
        ("bare iceoryx2: pub/sub + notifier/listener", bare_ping),
        ("UDP loopback socket, blocking recv", udp_ping),
    ];
    for pinned in [false, true] {
        println!(
            "{}",
            if pinned {
                "-- both processes pinned to CPU 0 (wake-up is a context switch)"
            } else {
                "-- unpinned (wake-up usually crosses to the other CPU)"
            }
        );
        let saved = pinned.then(|| set_affinity(None));
        for (name, run) in rows {
            let mut v = run(messages);
            v.sort_by(f64::total_cmp);
            println!(
                "{:<52} {:>10.2} {:>10.2} {:>10.2}",
                name,
                percentile(&v, 0.5),
                percentile(&v, 0.99),
                v[v.len() - 1]
            );
        }
        if let Some(mask) = saved {
            set_affinity(Some(mask));
        }
    }
}
