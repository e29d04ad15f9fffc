//! The world, two agents and the localizer of one run as threads of this
//! process over the process-local iceoryx2 service: the tick protocol of
//! the real processes, with nothing in `/dev/shm` or under the run's root.

mod common;

use std::thread;

use common::{DEADLINE, TestRun};
use swarm_common::results::AgentCounters;
use swarm_common::{AgentId, Command, Fix, RobotState, SensorPacket};
use transport::messages::Telemetry;
use transport::services::Local;
use transport::{
    AgentPorts, CommandReport, Done, LocalizerPorts, ModeControl, Wake, WorldPorts, run_file_count,
};

const IDS: [AgentId; 2] = [4, 9];
const W: u32 = 16;
const H: u32 = 8;
const TICKS: u64 = 5;

fn packet(tick: u64, robot: AgentId) -> SensorPacket {
    SensorPacket {
        tick,
        robot,
        accel: robot as f64 + tick as f64 / 8.0,
        gyro: -(tick as f64),
        ..SensorPacket::default()
    }
}

fn lit_at(tick: u64) -> AgentId {
    IDS[tick as usize % IDS.len()]
}

/// The localizer's "position" of the lit robot, from the frame's first
/// pixel, so the agents' fixes prove the frame went through.
fn fix_for(tick: u64, robot: AgentId, first_pixel: u8) -> Fix {
    Fix::single(tick, robot, f64::from(first_pixel), -1.0, 100.0)
}

fn telemetry(agent: AgentId) -> Telemetry {
    Telemetry {
        estimate: RobotState::at_rest(agent as f64, 0.0, 0.0),
        trust: vec![1.0, 0.5],
        predictability: vec![0.5; 2],
        peer_estimates: vec![RobotState::at_rest(0.0, 0.0, 0.0); 2],
        hops: 1,
        asked: vec![],
        sent_to: vec![],
        counters: AgentCounters::from_array([agent as u64; AgentCounters::COUNT]),
        mode: None,
    }
}

/// An agent process's loop: read the sensors, answer with a command that
/// echoes them, until the world stops the run. Returns the ticks it saw and
/// the fixes for it.
fn agent_loop(ports: AgentPorts<Local>) -> (Vec<u64>, Vec<Fix>) {
    let me = ports.me();
    ports.notify_done().unwrap();
    let (mut ticks, mut fixes) = (vec![], vec![]);
    loop {
        match ports.wait_tick(DEADLINE).unwrap() {
            Wake::Stop => break,
            Wake::Timeout => panic!("agent {me}: no tick within {DEADLINE:?}"),
            Wake::Tick(k) => {
                ticks.push(k);
                let s = ports.sensors().unwrap().expect("sensors every tick");
                assert_eq!((s.tick, s.packet), (k, packet(k, me)));
                fixes.extend(ports.fixes().unwrap());
                let cmd = Command {
                    v_ref: s.packet.accel,
                    omega_ref: s.packet.gyro,
                };
                ports.send_command(k, cmd, &telemetry(me)).unwrap();
                ports.notify_done().unwrap();
            }
        }
    }
    // The last frame's fix came after this agent's last answer.
    fixes.extend(ports.fixes().unwrap());
    (ticks, fixes)
}

fn localizer_loop(ports: LocalizerPorts<Local>) -> u64 {
    ports.notify_done().unwrap();
    let mut frames = 0;
    loop {
        match ports.wait_tick(DEADLINE).unwrap() {
            Wake::Stop => return frames,
            Wake::Timeout => panic!("localizer: no tick within {DEADLINE:?}"),
            Wake::Tick(k) => {
                let (lit, first) = ports
                    .with_frame(|h, px| {
                        assert_eq!(h.tick, k);
                        (h.lit_robot, px[0])
                    })
                    .unwrap()
                    .expect("a frame every tick");
                frames += 1;
                ports
                    .publish_fix(k, lit, Some(fix_for(k, lit, first)))
                    .unwrap();
                ports.notify_done().unwrap();
            }
        }
    }
}

#[test]
fn one_run_in_one_process_over_the_local_service() {
    let t = TestRun::new("local");
    let world = WorldPorts::<Local>::create_with_service(&t.run, &IDS, W, H).unwrap();
    let agents: Vec<_> = IDS
        .iter()
        .map(|&me| {
            let ports = AgentPorts::<Local>::create_with_service(&t.run, me, &IDS).unwrap();
            thread::spawn(move || agent_loop(ports))
        })
        .collect();
    let localizer = LocalizerPorts::<Local>::create_with_service(&t.run, &IDS, W, H).unwrap();
    let localizer = thread::spawn(move || localizer_loop(localizer));

    // Everyone's "ready".
    let mut ready = vec![];
    while ready.len() < IDS.len() + 1 {
        let got = world.wait_done(DEADLINE).unwrap();
        assert!(!got.is_empty(), "ready: only {ready:?} within {DEADLINE:?}");
        ready.extend(got);
        ready.sort_unstable();
        ready.dedup();
    }
    assert_eq!(ready, [Done::Localizer, Done::Agent(0), Done::Agent(1)]);
    let ready_wakeups = world.wakeups();

    for k in 1..=TICKS {
        let packets: Vec<_> = IDS.iter().map(|&id| packet(k, id)).collect();
        world
            .publish_sensors(
                k,
                &packets,
                &[ModeControl::Scenario; 2],
                &Default::default(),
            )
            .unwrap();
        world
            .publish_frame(k, lit_at(k), |px| px.fill(k as u8 * 10))
            .unwrap();
        let wakeups = world.wakeups();
        world.notify_tick_awaiting(k, true, IDS.len()).unwrap();

        // One wake-up, by whoever answered last, and by then every answer
        // is in.
        let woken_by = world.wait_done(DEADLINE).unwrap();
        assert_eq!(woken_by.len(), 1, "tick {k}: woken by {woken_by:?}");
        assert_eq!(world.wakeups(), wakeups + 1, "tick {k}");
        assert!(world.localizer_answered(k), "tick {k}");
        let mut reports = vec![];
        world.receive_commands(&mut reports).unwrap();
        let expected: Vec<_> = IDS
            .iter()
            .map(|&agent| CommandReport {
                agent,
                tick: k,
                command: Command {
                    v_ref: packet(k, agent).accel,
                    omega_ref: packet(k, agent).gyro,
                },
                telemetry: telemetry(agent),
                authentic: true,
            })
            .collect();
        assert_eq!(reports, expected, "tick {k}");

        // The run lives entirely in this process's memory.
        assert_eq!(run_file_count(&t.run), 0, "tick {k}: files on disk");
    }
    assert_eq!(world.dropped(), 0);
    world.notify_stop().unwrap();

    for (handle, &me) in agents.into_iter().zip(&IDS) {
        let (ticks, fixes) = handle.join().unwrap();
        assert_eq!(ticks, (1..=TICKS).collect::<Vec<_>>(), "agent {me}");
        let expected: Vec<_> = (1..=TICKS)
            .filter(|&k| lit_at(k) == me)
            .map(|k| fix_for(k, me, k as u8 * 10))
            .collect();
        assert_eq!(fixes, expected, "agent {me}");
    }
    assert_eq!(localizer.join().unwrap(), TICKS);
    assert_eq!(world.wakeups(), ready_wakeups + TICKS, "one per tick");
    drop(world);
    assert_eq!(run_file_count(&t.run), 0);
}
