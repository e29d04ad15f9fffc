//! The two ends of a bridge ([`transport::relay`]) between two iceoryx2
//! domains of this machine, with the network in between replaced by handing
//! each message over: a world, a localizer and agents 1 and 2 in domain
//! `w`, agent 3 in domain `a`. What agent 3 reads is what the world sent,
//! bit for bit; what it sends reaches the world and agent 1 as from agent 3
//! (its provenance holds); an impostor on either side is dropped and
//! counted; the stop reaches agent 3.

mod common;

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use common::{DEADLINE, IDS};
use iceoryx2::prelude::*;
use swarm_common::results::AgentCounters;
use swarm_common::{AgentId, Command, Fix, PeerState, RobotState, SensorPacket};
use transport::messages::Telemetry;
use transport::relay::{AgentSide, Downlink, Uplink, WorldSide};
use transport::services::Ipc;
use transport::wire::{InboxHeader, KIND_STATE, WIRE_VERSION, WireState};
use transport::{
    AgentPorts, Done, LocalizerPorts, ModeControl, RunId, Wake, WorldPorts, iceoryx_config, names,
    remove_run_files,
};

const REMOTE: [AgentId; 1] = [3];

/// One run in two domains, both sides' files removed on drop.
struct TwoDomains {
    world_host: RunId,
    agents_host: RunId,
}

impl TwoDomains {
    fn new(label: &str) -> Self {
        let run = RunId::unique(label);
        Self {
            world_host: run.clone().in_domain("w").unwrap(),
            agents_host: run.in_domain("a").unwrap(),
        }
    }
}

impl Drop for TwoDomains {
    fn drop(&mut self) {
        let _ = remove_run_files(&self.world_host);
        let _ = remove_run_files(&self.agents_host);
    }
}

fn packets(tick: u64) -> Vec<SensorPacket> {
    IDS.iter()
        .map(|&robot| SensorPacket {
            tick,
            robot,
            // Values whose bits a lossy carrier would change.
            accel: -0.0,
            gyro: f64::MIN_POSITIVE / 3.0,
            wheel_left: robot as f64 / 7.0,
            wheel_right: tick as f64 * std::f64::consts::PI,
            ..SensorPacket::default()
        })
        .collect()
}

fn state_of(from: AgentId, to: AgentId, tick: u64) -> PeerState {
    PeerState {
        from,
        to,
        tick,
        state: RobotState {
            x: from as f64 / 3.0,
            y: tick as f64,
            theta: 0.1 + 0.2,
            v: 1e-300,
            omega: -0.0,
        },
        trust: vec![1.0, 1.0 / 3.0, 0.75],
        hops: from,
        in_degree: 1,
    }
}

fn telemetry(agent: AgentId) -> Telemetry {
    Telemetry {
        estimate: RobotState::at_rest(agent as f64 / 3.0, 2.0, 0.25),
        trust: vec![1.0, agent as f64 / 10.0, 0.5],
        predictability: vec![0.5; 3],
        peer_estimates: vec![RobotState::at_rest(1.0, 1.0, 0.0); 3],
        hops: agent,
        asked: vec![1],
        sent_to: vec![1],
        counters: AgentCounters::from_array([agent as u64; AgentCounters::COUNT]),
        mode: None,
    }
}

fn command(agent: AgentId) -> Command {
    Command {
        v_ref: agent as f64 / 9.0,
        omega_ref: -1.0 / 7.0,
    }
}

fn bits(s: &PeerState) -> Vec<u64> {
    let r = &s.state;
    [r.x, r.y, r.theta, r.v, r.omega]
        .iter()
        .chain(&s.trust)
        .map(|v| v.to_bits())
        .collect()
}

/// Hands the world host's next downlink to the agents' host.
fn carry_down(w: &WorldSide, a: &AgentSide) -> Downlink {
    let start = Instant::now();
    loop {
        assert!(start.elapsed() < DEADLINE, "no downlink");
        if let Some(d) = w.wait_world(Duration::from_millis(100)).unwrap() {
            a.apply_downlink(&d).unwrap();
            return d;
        }
    }
}

/// Hands the agents' host's uplinks over until `agent`'s done has crossed.
fn carry_up_until_done(a: &AgentSide, w: &WorldSide, agent: AgentId) -> Uplink {
    let start = Instant::now();
    let mut all = Uplink::default();
    loop {
        assert!(start.elapsed() < DEADLINE, "no done from agent {agent}");
        if let Some(u) = a.wait_agents(Duration::from_millis(100)).unwrap() {
            w.apply_uplink(&u).unwrap();
            all.inbox.extend(u.inbox);
            all.commands.extend(u.commands);
            all.done.extend(u.done.iter().copied());
            if u.done.contains(&agent) {
                return all;
            }
        }
    }
}

fn wait_all_done(world: &WorldPorts, want: &BTreeSet<Done>) {
    let start = Instant::now();
    let mut seen = BTreeSet::new();
    while !want.is_subset(&seen) {
        assert!(
            start.elapsed() < DEADLINE,
            "done: saw {seen:?}, want {want:?}"
        );
        seen.extend(world.wait_done(Duration::from_millis(100)).unwrap());
    }
}

/// A foreign node that has published into an inbox (kept alive, so its
/// sample stays readable).
struct Rogue {
    _publisher: iceoryx2::port::publisher::Publisher<Ipc, [f64], InboxHeader>,
    _node: Node<Ipc>,
}

/// A foreign node that publishes into `to`'s inbox a state claiming to be
/// from `claimed`.
fn forge_state(run: &RunId, to: AgentId, claimed: AgentId) -> Rogue {
    let node = NodeBuilder::new()
        .name(&"rogue".try_into().unwrap())
        .config(&iceoryx_config(run))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .unwrap();
    let service = node
        .service_builder(&names::inbox(run, to).as_str().try_into().unwrap())
        .publish_subscribe::<[f64]>()
        .user_header::<InboxHeader>()
        .open()
        .unwrap();
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(IDS.len())
        .create()
        .unwrap();
    let mut sample = publisher.loan_slice_uninit(IDS.len()).unwrap();
    *sample.user_header_mut() = InboxHeader {
        version: WIRE_VERSION,
        kind: KIND_STATE,
        from: claimed,
        to,
        tick: 1,
        hops: 0,
        in_degree: 0,
        state: WireState::default(),
    };
    sample.write_from_slice(&[9.0; 3]).send().unwrap();
    Rogue {
        _publisher: publisher,
        _node: node,
    }
}

/// The names of `run`'s nodes that are alive.
fn nodes(run: &RunId) -> Vec<String> {
    transport::list_nodes(run)
        .unwrap()
        .into_iter()
        .filter(|n| n.status == transport::NodeStatus::Alive)
        .map(|n| n.name)
        .collect()
}

#[test]
fn a_run_crosses_two_domains_bit_for_bit_with_provenance_kept() {
    let d = TwoDomains::new("relay");
    let (w, a) = (&d.world_host, &d.agents_host);
    let world = WorldPorts::create(w, &IDS, 8, 8).unwrap();
    let loc = LocalizerPorts::create(w, &IDS, 8, 8).unwrap();
    let bridge_w = WorldSide::create(w, &IDS, &REMOTE).unwrap();
    let mut agent1 = AgentPorts::create(w, 1, &IDS).unwrap();
    let agent2 = AgentPorts::create(w, 2, &IDS).unwrap();
    let bridge_a = AgentSide::create(a, &IDS, &REMOTE).unwrap();
    let mut agent3 = AgentPorts::create(a, 3, &IDS).unwrap();

    // Domains are separate: agent 3's node is not in the world's domain,
    // only its stand-in, made when a heartbeat says agent 3 is alive; the
    // bridge's "world" is not the real world.
    assert_eq!(nodes(w).iter().filter(|n| *n == "agent-3").count(), 0);
    let beat = bridge_a.heartbeat().unwrap();
    assert_eq!(beat.alive, Some(vec![3]));
    bridge_w.apply_uplink(&beat).unwrap();
    assert_eq!(nodes(w).iter().filter(|n| *n == "agent-3").count(), 1);
    assert_eq!(nodes(a).iter().filter(|n| *n == "world").count(), 1);
    assert!(!nodes(a).contains(&"camera-localizer".to_string()));

    // Ready: agent 3's crosses the bridge and reaches the world as its own.
    agent1.notify_done().unwrap();
    agent2.notify_done().unwrap();
    loc.notify_done().unwrap();
    agent3.notify_done().unwrap();
    let up = carry_up_until_done(&bridge_a, &bridge_w, 3);
    assert!(up.commands.is_empty() && up.inbox.is_empty());
    wait_all_done(
        &world,
        &[
            Done::Localizer,
            Done::Agent(0),
            Done::Agent(1),
            Done::Agent(2),
        ]
        .into(),
    );

    // Tick 1: sensors and a fix for robot 3 cross with the tick.
    let fix = Fix::single(0, 3, 1.0 / 3.0, -2.5, 200.0);
    loc.publish_fix(0, 3, Some(fix)).unwrap();
    world
        .publish_sensors(
            1,
            &packets(1),
            &[ModeControl::Scenario; 3],
            &Default::default(),
        )
        .unwrap();
    world.notify_tick_awaiting(1, false, 3).unwrap();
    let down = carry_down(&bridge_w, &bridge_a);
    assert!(matches!(down, Downlink::Tick { tick: 1, .. }), "{down:?}");
    assert_eq!(agent3.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    let sample = agent3.sensors().unwrap().expect("agent 3's sensors");
    let sent = &packets(1)[2];
    assert_eq!(sample.tick, 1);
    assert_eq!(sample.packet.robot, 3);
    for (got, want) in [
        (sample.packet.accel, sent.accel),
        (sample.packet.gyro, sent.gyro),
        (sample.packet.wheel_left, sent.wheel_left),
        (sample.packet.wheel_right, sent.wheel_right),
    ] {
        assert_eq!(got.to_bits(), want.to_bits());
    }
    let fixes = agent3.fixes().unwrap();
    assert_eq!(fixes.len(), 1);
    assert_eq!(
        fixes[0].candidates()[0].x.to_bits(),
        (1.0f64 / 3.0).to_bits()
    );

    // Agents 1 and 3 talk across the bridge; everyone answers tick 1.
    assert_eq!(agent1.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    assert_eq!(agent2.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    agent1.send_state(&state_of(1, 3, 1)).unwrap();
    agent3.send_state(&state_of(3, 1, 1)).unwrap();
    for (agent, ports) in [(1, &agent1), (2, &agent2), (3, &agent3)] {
        ports
            .send_command(1, command(agent), &telemetry(agent))
            .unwrap();
        ports.notify_done().unwrap();
    }
    let up = carry_up_until_done(&bridge_a, &bridge_w, 3);
    assert_eq!(up.inbox.len(), 1);
    assert_eq!(up.commands.len(), 1);

    // The world wakes once everyone answered, and the command of agent 3
    // comes from agent 3's node.
    let start = Instant::now();
    let mut reports = Vec::new();
    while reports.len() < 3 {
        assert!(start.elapsed() < DEADLINE, "commands: {reports:?}");
        world.wait_done(Duration::from_millis(100)).unwrap();
        world.receive_commands(&mut reports).unwrap();
    }
    let r3 = reports
        .iter()
        .find(|r| r.agent == 3)
        .expect("agent 3's command");
    assert!(r3.authentic, "the stand-in publishes as agent 3");
    assert_eq!(r3.tick, 1);
    assert_eq!(r3.command.v_ref.to_bits(), command(3).v_ref.to_bits());
    assert_eq!(r3.telemetry.trust, telemetry(3).trust);
    assert!(reports.iter().all(|r| r.authentic));

    // Agent 1 reads agent 3's state as from agent 3 (its own check holds).
    let (mut states, mut requests) = (Vec::new(), Vec::new());
    agent1.inbox(&mut states, &mut requests).unwrap();
    assert_eq!(states.len(), 1);
    assert_eq!(bits(&states[0]), bits(&state_of(3, 1, 1)));
    assert_eq!(agent1.impostors(), 0);

    // Forged states on both sides: dropped and counted by the bridge,
    // never carried.
    let _rogue_a = forge_state(a, 1, 3);
    let _rogue_w = forge_state(w, 3, 1);
    let start = Instant::now();
    while bridge_a.counts().impostors < 1 {
        assert!(
            start.elapsed() < DEADLINE,
            "the forged state on the agents' host"
        );
        if let Some(u) = bridge_a.wait_agents(Duration::from_millis(50)).unwrap() {
            assert!(u.inbox.is_empty(), "a forged state was carried: {u:?}");
        }
    }

    // Tick 2: agent 1's state reaches agent 3, the forged one does not.
    world
        .publish_sensors(
            2,
            &packets(2),
            &[ModeControl::Scenario; 3],
            &Default::default(),
        )
        .unwrap();
    world.notify_tick_awaiting(2, false, 3).unwrap();
    let Downlink::Tick { tick: 2, inbox, .. } = carry_down(&bridge_w, &bridge_a) else {
        panic!("tick 2 expected");
    };
    assert_eq!(inbox.len(), 1, "only agent 1's genuine state");
    assert_eq!(bridge_w.counts().impostors, 1);
    assert_eq!(agent3.wait_tick(DEADLINE).unwrap(), Wake::Tick(2));
    let (mut states, mut requests) = (Vec::new(), Vec::new());
    agent3.inbox(&mut states, &mut requests).unwrap();
    assert_eq!(states.len(), 1);
    assert_eq!(states[0].from, 1);
    assert_eq!(bits(&states[0]), bits(&state_of(1, 3, 1)));
    assert_eq!(agent3.impostors(), 0, "published from agent 1's node");

    // The stop crosses too.
    world.notify_stop().unwrap();
    assert!(matches!(
        carry_down(&bridge_w, &bridge_a),
        Downlink::Stop { .. }
    ));
    assert!(bridge_a.stopped());
    assert_eq!(agent3.wait_tick(DEADLINE).unwrap(), Wake::Stop);
}

/// A remote agent's stand-in lives as long as the agent does on its host
/// and the link carries heartbeats: the world sees the agent's node go when
/// the agent dies or the link falls silent, and come back with it. A tick
/// sent while the link was down is sent again, and replayed only once.
#[test]
fn stand_ins_follow_the_remote_agents_and_the_link() {
    let d = TwoDomains::new("relay-live");
    let (w, a) = (&d.world_host, &d.agents_host);
    let world = WorldPorts::create(w, &IDS, 8, 8).unwrap();
    let bridge_w = WorldSide::create(w, &IDS, &REMOTE).unwrap();
    let bridge_a = AgentSide::create(a, &IDS, &REMOTE).unwrap();
    let mut agent1 = AgentPorts::create(w, 1, &IDS).unwrap();
    let agent3_in_w = || nodes(w).iter().filter(|n| *n == "agent-3").count();

    let agent3 = AgentPorts::create(a, 3, &IDS).unwrap();
    bridge_w
        .apply_uplink(&bridge_a.heartbeat().unwrap())
        .unwrap();
    assert_eq!((agent3_in_w(), bridge_w.present()), (1, vec![3]));

    // Agent 3 dies on its host: the next heartbeat takes its stand-in away.
    drop(agent3);
    let beat = bridge_a.heartbeat().unwrap();
    assert_eq!(beat.alive, Some(vec![]));
    bridge_w.apply_uplink(&beat).unwrap();
    assert_eq!((agent3_in_w(), bridge_w.present()), (0, vec![]));

    // It is back (a restart): so is its stand-in.
    let agent3 = AgentPorts::create(a, 3, &IDS).unwrap();
    bridge_w
        .apply_uplink(&bridge_a.heartbeat().unwrap())
        .unwrap();
    assert_eq!(agent3_in_w(), 1);

    // Heard just now: a silence of an hour has not passed.
    assert!(
        bridge_w
            .drop_if_silent(Duration::from_secs(3600))
            .is_empty()
    );
    // The world ticks while the link is down (agent 1 sends agent 3 its
    // state): the downlink never arrives, and once the link has been silent
    // long enough the stand-in goes.
    agent1.send_state(&state_of(1, 3, 1)).unwrap();
    world
        .publish_sensors(
            1,
            &packets(1),
            &[ModeControl::Scenario; 3],
            &Default::default(),
        )
        .unwrap();
    world.notify_tick_awaiting(1, false, 3).unwrap();
    let lost_with_the_link = loop {
        if let Some(down) = bridge_w.wait_world(DEADLINE).unwrap() {
            break down;
        }
    };
    std::thread::sleep(Duration::from_millis(20));
    assert_eq!(bridge_w.drop_if_silent(Duration::from_millis(10)), vec![3]);
    assert_eq!((agent3_in_w(), bridge_w.present()), (0, vec![]));

    // The link is back: the heartbeat says tick 1 was never replayed, so
    // it is sent again; until it has been, the link is proven one way only
    // and the stand-in stays away (agent 3 could not answer).
    let beat = bridge_a.heartbeat().unwrap();
    assert_eq!(beat.last_tick, None);
    bridge_w.apply_uplink(&beat).unwrap();
    assert!(!bridge_w.link_up());
    assert_eq!(agent3_in_w(), 0);
    let missed = bridge_w.missed(&beat).expect("tick 1 is sent again");
    assert_eq!(missed, lost_with_the_link);
    bridge_a.apply_downlink(&missed).unwrap();
    assert_eq!(agent3.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    assert_eq!(agent3.sensors().unwrap().expect("its sensors").tick, 1);
    let (mut states, mut requests) = (Vec::new(), Vec::new());
    agent3.inbox(&mut states, &mut requests).unwrap();
    assert_eq!(states.len(), 1, "agent 1's state, carried with tick 1");
    let beat = bridge_a.heartbeat().unwrap();
    assert_eq!(beat.last_tick, Some(1));
    assert_eq!(bridge_w.missed(&beat), None, "nothing missed now");
    bridge_w.apply_uplink(&beat).unwrap();
    assert!(bridge_w.link_up());
    assert_eq!(agent3_in_w(), 1, "the stand-in is back with the link");

    // Had the first copy got through after all, the second is dropped:
    // agent 3 reads agent 1's state once.
    bridge_a.apply_downlink(&missed).unwrap();
    assert_eq!(
        agent3.wait_tick(Duration::from_millis(200)).unwrap(),
        Wake::Timeout
    );
    states.clear();
    agent3.inbox(&mut states, &mut requests).unwrap();
    assert!(states.is_empty() && requests.is_empty());
}
