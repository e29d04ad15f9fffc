//! Two runs with the same agent ids on one machine never hear each other.

mod common;

use std::time::Duration;

use common::{DEADLINE, IDS, TestRun};
use swarm_common::{Command, PeerState, RobotState, SensorPacket};
use transport::messages::Telemetry;
use transport::{AgentPorts, Done, ModeControl, Wake, WorldPorts};

#[test]
fn two_runs_with_the_same_ids_do_not_see_each_other() {
    let t1 = TestRun::new("iso-one");
    let t2 = TestRun::new("iso-two");
    let world1 = WorldPorts::create(&t1.run, &IDS, 8, 8).unwrap();
    let world2 = WorldPorts::create(&t2.run, &IDS, 8, 8).unwrap();
    let mut a1 = AgentPorts::create(&t1.run, 1, &IDS).unwrap();
    let b1 = AgentPorts::create(&t1.run, 2, &IDS).unwrap();
    let a2 = AgentPorts::create(&t2.run, 1, &IDS).unwrap();
    let b2 = AgentPorts::create(&t2.run, 2, &IDS).unwrap();

    // run 1 ticks; only run 1 hears it
    let packets: Vec<SensorPacket> = IDS
        .iter()
        .map(|&robot| SensorPacket {
            tick: 1,
            robot,
            ..SensorPacket::default()
        })
        .collect();
    world1
        .publish_sensors(
            1,
            &packets,
            &[ModeControl::Scenario; IDS.len()],
            &Default::default(),
        )
        .unwrap();
    world1.notify_tick(1).unwrap();
    assert_eq!(a1.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    assert_eq!(
        a2.wait_tick(Duration::from_millis(100)).unwrap(),
        Wake::Timeout
    );
    assert!(a1.sensors().unwrap().is_some());
    assert_eq!(a2.sensors().unwrap(), None);

    // agent 1 of run 1 writes to agent 2: only run 1's agent 2 gets it
    a1.send_state(&PeerState {
        from: 1,
        to: 2,
        tick: 1,
        state: RobotState::default(),
        trust: vec![1.0; 3],
        hops: 0,
        in_degree: 0,
    })
    .unwrap();
    let (mut s1, mut r1, mut s2, mut r2) = (vec![], vec![], vec![], vec![]);
    b1.inbox(&mut s1, &mut r1).unwrap();
    b2.inbox(&mut s2, &mut r2).unwrap();
    assert_eq!((s1.len(), s2.len()), (1, 0));

    // commands and done stay in their run
    let telemetry = Telemetry {
        trust: vec![0.0; 3],
        ..Telemetry::default()
    };
    a1.send_command(1, Command::STOP, &telemetry).unwrap();
    a1.notify_done().unwrap();
    let (mut c1, mut c2) = (vec![], vec![]);
    world1.receive_commands(&mut c1).unwrap();
    world2.receive_commands(&mut c2).unwrap();
    assert_eq!((c1.len(), c2.len()), (1, 0));
    assert_eq!(world1.wait_done(DEADLINE).unwrap(), vec![Done::Agent(0)]);
    assert!(
        world2
            .wait_done(Duration::from_millis(50))
            .unwrap()
            .is_empty()
    );

    // and their files are apart
    assert_ne!(t1.run.shm_prefix(), t2.run.shm_prefix());
    assert_ne!(t1.run.root_path(), t2.run.root_path());
}
