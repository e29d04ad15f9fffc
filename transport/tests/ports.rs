//! One world, three agents (A = 1, B = 2, C = 3) and a localizer in one test
//! process, over real iceoryx2 ipc services: every service and event once,
//! step by step, then a multi-threaded lockstep run.

mod common;

use std::collections::BTreeSet;
use std::thread;
use std::time::{Duration, Instant};

use common::{DEADLINE, IDS, TestRun};
use swarm_common::results::AgentCounters;
use swarm_common::{AgentId, Command, Fix, PeerState, Request, RobotState, SensorPacket};
use transport::messages::Telemetry;
use transport::{AgentPorts, Done, LocalizerPorts, ModeControl, SensorSample, Wake, WorldPorts};

const W: u32 = 64;
const H: u32 = 48;

fn packets(tick: u64) -> Vec<SensorPacket> {
    IDS.iter()
        .map(|&robot| SensorPacket {
            tick,
            robot,
            accel: robot as f64 * 0.5 + tick as f64,
            gyro: -(robot as f64),
            wheel_left: 1.25,
            wheel_right: tick as f64 / 3.0,
            ..SensorPacket::default()
        })
        .collect()
}

fn pixel(tick: u64, i: usize) -> u8 {
    ((i as u64 * 31 + tick * 7) % 251) as u8
}

fn state_of(from: AgentId, to: AgentId, tick: u64) -> PeerState {
    PeerState {
        from,
        to,
        tick,
        state: RobotState {
            x: from as f64,
            y: tick as f64,
            theta: 0.5,
            v: 0.1,
            omega: -0.2,
        },
        trust: vec![1.0, 0.5, -0.25],
        hops: from,
        in_degree: 1,
    }
}

fn telemetry(agent: AgentId) -> Telemetry {
    Telemetry {
        estimate: RobotState::at_rest(agent as f64, 2.0, 0.25),
        trust: vec![1.0, agent as f64 / 10.0, -1.0],
        predictability: vec![0.5; 3],
        peer_estimates: vec![RobotState::at_rest(1.0, 1.0, 0.0); 3],
        hops: agent,
        asked: vec![1],
        sent_to: vec![2, 3],
        counters: AgentCounters::from_array([agent as u64; AgentCounters::COUNT]),
        mode: None,
    }
}

/// Waits until `wait_done` has reported every id in `want`.
fn wait_all_done(world: &WorldPorts, want: &BTreeSet<Done>) {
    let start = Instant::now();
    let mut seen = BTreeSet::new();
    while !want.is_subset(&seen) {
        assert!(
            start.elapsed() < DEADLINE,
            "done: saw {seen:?}, want {want:?}"
        );
        seen.extend(world.wait_done(Duration::from_millis(200)).unwrap());
    }
}

fn everyone() -> BTreeSet<Done> {
    std::iter::once(Done::Localizer)
        .chain((0..IDS.len()).map(Done::Agent))
        .collect()
}

#[test]
fn ports_are_send() {
    fn send<T: Send>() {}
    send::<WorldPorts>();
    send::<AgentPorts>();
    send::<LocalizerPorts>();
}

#[test]
fn every_service_delivers_to_the_right_receiver() {
    let t = TestRun::new("ports");
    // Any creation order works: agents before the world, localizer last.
    let mut a = AgentPorts::create(&t.run, 1, &IDS).unwrap();
    let b = AgentPorts::create(&t.run, 2, &IDS).unwrap();
    let c = AgentPorts::create(&t.run, 3, &IDS).unwrap();
    let world = WorldPorts::create(&t.run, &IDS, W, H).unwrap();
    let loc = LocalizerPorts::create(&t.run, &IDS, W, H).unwrap();

    // "ready" at start-up
    for agent in [&a, &b, &c] {
        agent.notify_done().unwrap();
    }
    loc.notify_done().unwrap();
    wait_all_done(&world, &everyone());

    // tick 1: sensors, frame, tick
    world
        .publish_sensors(
            1,
            &packets(1),
            &[ModeControl::Scenario; 3],
            &Default::default(),
        )
        .unwrap();
    let mut rendered = Vec::new();
    world
        .publish_frame(1, 2, |px| {
            assert_eq!(px.len(), (W * H) as usize);
            for (i, p) in px.iter_mut().enumerate() {
                *p = pixel(1, i);
            }
            rendered = px.to_vec();
        })
        .unwrap();
    world.notify_tick(1).unwrap();

    for (agent, expected) in [&a, &b, &c].into_iter().zip(packets(1)) {
        assert_eq!(agent.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
        assert_eq!(
            agent.sensors().unwrap(),
            Some(SensorSample {
                tick: 1,
                packet: expected,
                mode: ModeControl::Scenario,
                links: Default::default(),
            })
        );
        assert_eq!(agent.sensors().unwrap(), None, "each sample is read once");
    }
    assert_eq!(loc.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    let seen = loc
        .with_frame(|h, px| {
            assert_eq!((h.tick, h.lit_robot, h.width, h.height), (1, 2, W, H));
            px.to_vec()
        })
        .unwrap()
        .expect("a frame");
    assert_eq!(seen, rendered, "localizer reads exactly what render wrote");
    assert_eq!(loc.with_frame(|_, _| ()).unwrap(), None);

    // fix for B only; "no fix" for C is not reported
    let fix = Fix::single(1, 2, 1.5, -2.5, 200.0);
    loc.publish_fix(1, 2, Some(fix)).unwrap();
    loc.publish_fix(1, 3, None).unwrap();
    assert_eq!(b.fixes().unwrap(), vec![fix]);
    assert_eq!(a.fixes().unwrap(), vec![]);
    assert_eq!(c.fixes().unwrap(), vec![]);

    // inbox: A → B reaches only B
    let msg = state_of(1, 2, 1);
    a.send_state(&msg).unwrap();
    let req = Request {
        from: 1,
        to: 2,
        tick: 1,
        in_degree: 1,
    };
    a.send_request(&req).unwrap();
    assert_eq!(a.peer_publishers(), 1, "one cached publisher for B");
    let (mut states, mut requests) = (vec![], vec![]);
    b.inbox(&mut states, &mut requests).unwrap();
    assert_eq!(states, vec![msg]);
    assert_eq!(requests, vec![req]);
    for other in [&a, &c] {
        let (mut s, mut r) = (vec![], vec![]);
        other.inbox(&mut s, &mut r).unwrap();
        assert!(s.is_empty() && r.is_empty());
    }
    assert_eq!((b.dropped(), b.impostors()), (0, 0));

    // commands reach the world, authentic
    for agent in [&a, &b, &c] {
        let cmd = Command {
            v_ref: agent.me() as f64 * 0.1,
            omega_ref: -0.3,
        };
        agent.send_command(1, cmd, &telemetry(agent.me())).unwrap();
        agent.notify_done().unwrap();
    }
    loc.notify_done().unwrap();
    wait_all_done(&world, &everyone());
    let mut reports = vec![];
    world.receive_commands(&mut reports).unwrap();
    assert_eq!(reports.len(), 3);
    for (r, &id) in reports.iter().zip(&IDS) {
        assert_eq!((r.agent, r.tick), (id, 1));
        assert!(r.authentic, "{r:?}");
        assert_eq!(r.command.v_ref, id as f64 * 0.1);
        assert_eq!(r.telemetry, telemetry(id));
    }

    // several pending ticks: the newest wins; a quiet wait times out
    world.notify_tick(2).unwrap();
    world.notify_tick(3).unwrap();
    assert_eq!(a.wait_tick(DEADLINE).unwrap(), Wake::Tick(3));
    let t0 = Instant::now();
    assert_eq!(
        a.wait_tick(Duration::from_millis(50)).unwrap(),
        Wake::Timeout
    );
    assert!(t0.elapsed() >= Duration::from_millis(40));

    // stop wins over a pending tick
    world.notify_tick(4).unwrap();
    world.notify_stop().unwrap();
    for agent in [&a, &b, &c] {
        assert_eq!(agent.wait_tick(DEADLINE).unwrap(), Wake::Stop);
    }
    assert_eq!(loc.wait_tick(DEADLINE).unwrap(), Wake::Stop);

    // nobody answered: wait_done times out empty
    assert!(
        world
            .wait_done(Duration::from_millis(20))
            .unwrap()
            .is_empty()
    );
    assert_eq!(
        Done::from_event_id(Done::Localizer.event_id()),
        Done::Localizer
    );
    assert_eq!(
        Done::from_event_id(Done::Agent(4).event_id()),
        Done::Agent(4)
    );
    assert_ne!(Done::Localizer.event_id(), Done::Agent(0).event_id());
}

/// "Ready" sent before the world exists is lost by iceoryx2; the world's
/// hello makes waiting processes repeat it.
#[test]
fn ready_survives_the_world_starting_last() {
    let t = TestRun::new("ready-late");
    let agents: Vec<AgentPorts> = IDS
        .iter()
        .map(|&id| AgentPorts::create(&t.run, id, &IDS).unwrap())
        .collect();
    let loc = LocalizerPorts::create(&t.run, &IDS, W, H).unwrap();
    for a in &agents {
        a.notify_done().unwrap(); // nobody listens yet
    }
    loc.notify_done().unwrap();

    let world = WorldPorts::create(&t.run, &IDS, W, H).unwrap();
    // The processes are in their wait_tick loops: they see the hello.
    for a in &agents {
        assert_eq!(
            a.wait_tick(Duration::from_millis(10)).unwrap(),
            Wake::Timeout
        );
    }
    assert_eq!(
        loc.wait_tick(Duration::from_millis(10)).unwrap(),
        Wake::Timeout
    );
    wait_all_done(&world, &everyone());
}

/// The per-tick protocol in lockstep, each process role on its own thread:
/// no wake-up is missed, messages sent at k are read at k + 1, and every
/// command the world collects for tick k says k.
#[test]
fn lockstep_over_threads() {
    const TICKS: u64 = 200;
    let t = TestRun::new("lockstep");
    let world = WorldPorts::create(&t.run, &IDS, W, H).unwrap();
    let mut handles = vec![];
    for &me in &IDS {
        let run = t.run.clone();
        handles.push(thread::spawn(move || {
            let mut ports = AgentPorts::create(&run, me, &IDS).unwrap();
            ports.notify_done().unwrap();
            let next = IDS[(ports.index() + 1) % IDS.len()];
            let prev = IDS[(ports.index() + IDS.len() - 1) % IDS.len()];
            let mut ticks = 0;
            let (mut received, mut requests) = (vec![], vec![]);
            loop {
                match ports.wait_tick(DEADLINE).unwrap() {
                    Wake::Stop => break,
                    Wake::Timeout => panic!("agent {me}: no tick within {DEADLINE:?}"),
                    Wake::Tick(k) => {
                        ticks += 1;
                        let s = ports.sensors().unwrap().expect("sensors");
                        let (tick, packet) = (s.tick, s.packet);
                        assert_eq!((tick, packet.robot), (k, me));
                        // A peer's state of tick k may arrive during k
                        // (peers run concurrently) but must be here by k + 1.
                        ports.inbox(&mut received, &mut requests).unwrap();
                        if k > 1 {
                            assert!(
                                received.iter().any(|s| s.from == prev && s.tick == k - 1),
                                "agent {me} at tick {k}: no state of tick {} from {prev}",
                                k - 1
                            );
                        }
                        ports.send_state(&state_of(me, next, k)).unwrap();
                        let cmd = Command {
                            v_ref: k as f64,
                            omega_ref: 0.0,
                        };
                        ports.send_command(k, cmd, &telemetry(me)).unwrap();
                        ports.notify_done().unwrap();
                    }
                }
            }
            assert!(requests.is_empty());
            assert!(received.len() as u64 >= TICKS - 1);
            ticks
        }));
    }
    let run = t.run.clone();
    handles.push(thread::spawn(move || {
        let loc = LocalizerPorts::create(&run, &IDS, W, H).unwrap();
        loc.notify_done().unwrap();
        let mut ticks = 0;
        loop {
            match loc.wait_tick(DEADLINE).unwrap() {
                Wake::Stop => break,
                Wake::Timeout => panic!("localizer: no tick within {DEADLINE:?}"),
                Wake::Tick(k) => {
                    ticks += 1;
                    let lit = loc
                        .with_frame(|h, px| {
                            assert_eq!(h.tick, k);
                            assert!(px.iter().enumerate().all(|(i, &p)| p == pixel(k, i)));
                            h.lit_robot
                        })
                        .unwrap()
                        .expect("frame");
                    loc.publish_fix(k, lit, None).unwrap();
                    loc.notify_done().unwrap();
                }
            }
        }
        ticks
    }));

    wait_all_done(&world, &everyone());
    let mut reports = vec![];
    for k in 1..=TICKS {
        world
            .publish_sensors(
                k,
                &packets(k),
                &[ModeControl::Scenario; 3],
                &Default::default(),
            )
            .unwrap();
        let lit = IDS[k as usize % IDS.len()];
        world
            .publish_frame(k, lit, |px| {
                for (i, p) in px.iter_mut().enumerate() {
                    *p = pixel(k, i);
                }
            })
            .unwrap();
        world.notify_tick(k).unwrap();
        wait_all_done(&world, &everyone());
        reports.clear();
        world.receive_commands(&mut reports).unwrap();
        assert_eq!(reports.len(), IDS.len(), "tick {k}");
        assert!(reports.iter().all(|r| r.tick == k && r.authentic));
    }
    world.notify_stop().unwrap();
    for h in handles {
        assert_eq!(h.join().unwrap(), TICKS);
    }
}

#[test]
fn waits_with_no_time_left_return_at_once() {
    // Regression: a zero receive timeout meant "block for ever" to the
    // socket under iceoryx2's event, so draining pending `done`s hung.
    let t = TestRun::new("zero-wait");
    let world = WorldPorts::create(&t.run, &IDS, W, H).unwrap();
    let agent = AgentPorts::create(&t.run, 1, &IDS).unwrap();
    let started = Instant::now();
    assert!(world.wait_done(Duration::ZERO).unwrap().is_empty());
    assert!(agent.wait_tick(Duration::ZERO).unwrap() == Wake::Timeout);
    agent.notify_done().unwrap();
    assert_eq!(
        world.wait_done(Duration::ZERO).unwrap(),
        vec![Done::Agent(0)]
    );
    assert!(
        world.wait_done(Duration::ZERO).unwrap().is_empty(),
        "drained"
    );
    assert!(started.elapsed() < Duration::from_secs(2));
}

/// The world renders a tick's frame after announcing the tick: the
/// localizer, woken by the tick, finds no frame yet and is woken again by
/// `frame-ready` when it is in.
#[test]
fn the_localizer_is_woken_for_a_frame_published_after_the_tick() {
    let t = TestRun::new("frame-ready");
    let world = WorldPorts::create(&t.run, &IDS, W, H).unwrap();
    let loc = LocalizerPorts::create(&t.run, &IDS, W, H).unwrap();
    assert!(
        !loc.wait_frame(Duration::ZERO).unwrap(),
        "no word before any frame"
    );
    world.notify_tick(1).unwrap();
    assert_eq!(loc.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    assert_eq!(loc.with_frame(|h, _| h.tick).unwrap(), None, "not yet");
    thread::scope(|s| {
        s.spawn(|| {
            thread::sleep(Duration::from_millis(50));
            world.publish_frame(1, 3, |px| px.fill(7)).unwrap();
        });
        let started = Instant::now();
        assert!(loc.wait_frame(DEADLINE).unwrap(), "woken for the frame");
        assert!(
            started.elapsed() >= Duration::from_millis(40),
            "not before it"
        );
    });
    assert_eq!(
        loc.with_frame(|h, px| (h.tick, h.lit_robot, px[0]))
            .unwrap(),
        Some((1, 3, 7))
    );
}
