//! Tick round trip through the bridge against local iceoryx2: the world
//! announces a tick, an agent wakes and answers `done`, the world wakes.
//! Locally that is two iceoryx2 events; through the bridge the agent is in
//! another iceoryx2 domain and both events cross two `swarm-bridge` ends
//! and a Zenoh TCP session on loopback.
//!
//!     cargo bench -p swarm-bridge --bench latency

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use swarm_bridge::{Side, serve, zenoh_config};
use transport::{AgentPorts, RunId, Wake, WorldPorts, remove_run_files};
use zenoh::Wait;

const IDS: [u32; 2] = [1, 2];
const WARMUP: usize = 200;
const ROUND_TRIPS: usize = 3000;

/// Answers every tick until the stop.
fn echo(agent: AgentPorts) {
    loop {
        match agent.wait_tick(Duration::from_secs(5)) {
            Ok(Wake::Tick(_)) => agent.notify_done().expect("done"),
            Ok(Wake::Stop) | Err(_) => return,
            Ok(Wake::Timeout) => {}
        }
    }
}

/// Round trips in µs, sorted.
fn measure(world: &WorldPorts) -> Vec<f64> {
    let mut out = Vec::with_capacity(ROUND_TRIPS);
    for k in 1..=(WARMUP + ROUND_TRIPS) as u64 {
        let start = Instant::now();
        world.notify_tick(k).expect("tick");
        loop {
            let done = world.wait_done(Duration::from_secs(5)).expect("wait");
            assert!(!done.is_empty(), "no answer to tick {k}");
            if done.contains(&transport::Done::Agent(1)) {
                break;
            }
        }
        if k as usize > WARMUP {
            out.push(start.elapsed().as_secs_f64() * 1e6);
        }
    }
    out.sort_by(f64::total_cmp);
    out
}

fn wait_ready(world: &WorldPorts) {
    let start = Instant::now();
    while !world
        .wait_done(Duration::from_millis(100))
        .expect("wait")
        .contains(&transport::Done::Agent(1))
    {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "agent 2 never ready"
        );
    }
}

fn report(what: &str, v: &[f64]) {
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    println!(
        "{what:<40} median {:>8.1} µs   p99 {:>8.1} µs   ({} round trips)",
        at(0.5),
        at(0.99),
        v.len()
    );
}

fn local() -> Vec<f64> {
    let run = RunId::unique("bench-local");
    let world = WorldPorts::create(&run, &IDS, 8, 8).expect("world");
    let agent = AgentPorts::create(&run, 2, &IDS).expect("agent");
    agent.notify_done().expect("ready");
    let t = std::thread::spawn(move || echo(agent));
    wait_ready(&world);
    let v = measure(&world);
    world.notify_stop().expect("stop");
    t.join().expect("echo");
    drop(world);
    let _ = remove_run_files(&run);
    v
}

fn bridged() -> Vec<f64> {
    let base = RunId::unique("bench-bridge");
    let w = base.clone().in_domain("w").expect("domain");
    let a = base.in_domain("a").expect("domain");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("free port")
        .port();
    let endpoint = vec![format!("tcp/127.0.0.1:{port}")];
    let world = WorldPorts::create(&w, &IDS, 8, 8).expect("world");
    let stop = Arc::new(AtomicBool::new(false));
    let side = |side, run: RunId, listen: Vec<String>, connect: Vec<String>| {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let session = zenoh::open(zenoh_config(&listen, &connect).expect("config"))
                .wait()
                .expect("zenoh session");
            serve(side, &session, &run, &IDS, &[2], &stop).expect("bridge");
        })
    };
    let world_side = side(Side::World, w.clone(), endpoint.clone(), vec![]);
    let agents_side = side(Side::Agents, a.clone(), vec![], endpoint);
    // The agents' side creates its `world` node: wait for it before the agent.
    let start = Instant::now();
    while !transport::list_nodes(&a)
        .map(|n| n.iter().any(|n| n.name == "world"))
        .unwrap_or(false)
    {
        assert!(start.elapsed() < Duration::from_secs(20), "no agents' side");
        std::thread::sleep(Duration::from_millis(20));
    }
    let agent = AgentPorts::create(&a, 2, &IDS).expect("agent");
    agent.notify_done().expect("ready");
    let t = std::thread::spawn(move || echo(agent));
    wait_ready(&world);
    let v = measure(&world);
    world.notify_stop().expect("stop");
    t.join().expect("echo");
    stop.store(true, Ordering::Relaxed);
    world_side.join().expect("world side");
    agents_side.join().expect("agents side");
    drop(world);
    let _ = remove_run_files(&w);
    let _ = remove_run_files(&a);
    v
}

fn main() {
    // `cargo bench` passes `--bench`; nothing to parse.
    transport::init_iceoryx_logging();
    report("local iceoryx2 (tick -> done)", &local());
    report("through the bridge (Zenoh TCP loopback)", &bridged());
}
