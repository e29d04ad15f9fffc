//! A process that claims another agent's id is detected: it cannot add a
//! second publisher to that agent's command service, and what it manages to
//! publish comes out with `authentic = false` (commands) or is dropped
//! (inbox).

mod common;

use common::{IDS, TestRun};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::*;
use swarm_common::{Command, PeerState, RobotState};
use transport::messages::Telemetry;
use transport::services::Ipc;
use transport::wire::{CommandHeader, InboxHeader, WirePeerRow};
use transport::{AgentPorts, CreateErrorKind, RunId, WorldPorts, iceoryx_config, names};

fn rogue_node(run: &RunId) -> Node<Ipc> {
    NodeBuilder::new()
        .name(&"rogue".try_into().unwrap())
        .config(&iceoryx_config(run))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .unwrap()
}

fn telemetry() -> Telemetry {
    Telemetry {
        trust: vec![1.0; IDS.len()],
        ..Telemetry::default()
    }
}

#[test]
fn a_second_command_publisher_cannot_be_created() {
    let t = TestRun::new("auth-second");
    let _agent = AgentPorts::create(&t.run, 2, &IDS).unwrap();

    // Directly with iceoryx2: the service allows exactly one publisher.
    let rogue = rogue_node(&t.run);
    let service = rogue
        .service_builder(&names::command(&t.run, 2).as_str().try_into().unwrap())
        .publish_subscribe::<[WirePeerRow]>()
        .user_header::<CommandHeader>()
        .open()
        .unwrap();
    let err = service
        .publisher_builder()
        .initial_max_slice_len(IDS.len())
        .create()
        .unwrap_err();
    assert_eq!(err, PublisherCreateError::ExceedsMaxSupportedPublishers);

    // Through the API: a second agent 2 fails, and says where.
    let err = AgentPorts::create(&t.run, 2, &IDS)
        .err()
        .expect("must fail");
    assert!(
        matches!(
            err.kind,
            CreateErrorKind::Publisher(PublisherCreateError::ExceedsMaxSupportedPublishers)
        ),
        "{err}"
    );
    let msg = err.to_string();
    assert!(msg.contains(&names::command(&t.run, 2)), "{msg}");
    assert!(msg.contains("agent-2"), "{msg}");
}

#[test]
fn waiting_for_a_role_takes_it_once_the_holder_is_gone_but_never_shares_it() {
    let t = TestRun::new("auth-wait");
    let wait = std::time::Duration::from_millis(300);
    let holder = AgentPorts::create(&t.run, 2, &IDS).unwrap();

    // A live holder keeps the role: the claimant gives up after the wait.
    let start = std::time::Instant::now();
    let err = AgentPorts::create_waiting_for_role(&t.run, 2, &IDS, wait)
        .err()
        .expect("a live holder keeps the role");
    assert!(err.is_role_taken(), "{err}");
    assert!(start.elapsed() >= wait);

    // Held by another thread that lets go while the claimant waits.
    drop(holder);
    let (held, holding) = std::sync::mpsc::channel();
    let run = t.run.clone();
    let releaser = std::thread::spawn(move || {
        let ports = AgentPorts::create(&run, 2, &IDS).unwrap();
        held.send(()).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(150));
        drop(ports);
    });
    holding.recv().unwrap();
    let ports =
        AgentPorts::create_waiting_for_role(&t.run, 2, &IDS, std::time::Duration::from_secs(10))
            .expect("the role is free once the holder let go");
    assert_eq!(ports.me(), 2);
    releaser.join().unwrap();
}

#[test]
fn commands_from_a_foreign_port_are_not_authentic() {
    let t = TestRun::new("auth-foreign");
    let world = WorldPorts::create(&t.run, &IDS, 8, 8).unwrap();

    // Agent 2 is not running; a rogue takes its command publisher slot and
    // sends a command that claims to be agent 2's.
    let rogue = rogue_node(&t.run);
    let service = rogue
        .service_builder(&names::command(&t.run, 2).as_str().try_into().unwrap())
        .publish_subscribe::<[WirePeerRow]>()
        .user_header::<CommandHeader>()
        .open()
        .unwrap();
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(IDS.len())
        .create()
        .unwrap();
    let mut sample = publisher.loan_slice_uninit(IDS.len()).unwrap();
    *sample.user_header_mut() = CommandHeader::new(2, 7, Command::STOP, &telemetry());
    sample
        .write_from_fn(|_| WirePeerRow {
            trust: 1.0,
            ..Default::default()
        })
        .send()
        .unwrap();

    // Agent 1, genuine, for comparison.
    let a = AgentPorts::create(&t.run, 1, &IDS).unwrap();
    a.send_command(7, Command::STOP, &telemetry()).unwrap();

    let mut reports = vec![];
    world.receive_commands(&mut reports).unwrap();
    assert_eq!(reports.len(), 2);
    let by = |id| reports.iter().find(|r| r.agent == id).unwrap();
    assert!(by(1).authentic);
    assert!(!by(2).authentic, "the rogue's sample must not be authentic");
    assert_eq!(by(2).tick, 7);
}

#[test]
fn commands_naming_another_agent_are_not_authentic() {
    let t = TestRun::new("auth-header");
    let world = WorldPorts::create(&t.run, &IDS, 8, 8).unwrap();
    let a = AgentPorts::create(&t.run, 1, &IDS).unwrap();
    a.send_command(1, Command::STOP, &telemetry()).unwrap();
    let mut reports = vec![];
    world.receive_commands(&mut reports).unwrap();
    assert!(reports[0].authentic);

    // A port that carries agent 3's name, but a header that claims agent 1.
    let rogue = rogue_node(&t.run);
    let service = rogue
        .service_builder(&names::command(&t.run, 3).as_str().try_into().unwrap())
        .publish_subscribe::<[WirePeerRow]>()
        .user_header::<CommandHeader>()
        .open()
        .unwrap();
    let p = service
        .publisher_builder()
        .name(&"agent-3".try_into().unwrap())
        .initial_max_slice_len(3)
        .create()
        .unwrap();
    let mut s = p.loan_slice_uninit(3).unwrap();
    *s.user_header_mut() = CommandHeader::new(1, 2, Command::STOP, &telemetry());
    s.write_from_fn(|_| WirePeerRow::default()).send().unwrap();
    reports.clear();
    world.receive_commands(&mut reports).unwrap();
    assert_eq!(reports.len(), 1);
    assert_eq!(reports[0].agent, 3);
    assert!(!reports[0].authentic);
}

#[test]
fn inbox_messages_from_an_impostor_are_dropped() {
    let t = TestRun::new("auth-inbox");
    let b = AgentPorts::create(&t.run, 2, &IDS).unwrap();

    // The rogue claims to be agent 1.
    let rogue = rogue_node(&t.run);
    let service = rogue
        .service_builder(&names::inbox(&t.run, 2).as_str().try_into().unwrap())
        .publish_subscribe::<[f64]>()
        .user_header::<InboxHeader>()
        .open()
        .unwrap();
    let p = service
        .publisher_builder()
        .initial_max_slice_len(3)
        .create()
        .unwrap();
    let forged = PeerState {
        from: 1,
        to: 2,
        tick: 1,
        state: RobotState::default(),
        trust: vec![1.0, -1.0, -1.0],
        hops: 0,
        in_degree: 0,
    };
    let mut s = p.loan_slice_uninit(3).unwrap();
    *s.user_header_mut() = InboxHeader::for_state(&forged);
    s.write_from_slice(&forged.trust).send().unwrap();

    // The real agent 1 also writes.
    let mut a = AgentPorts::create(&t.run, 1, &IDS).unwrap();
    let genuine = PeerState {
        trust: vec![1.0, 1.0, 1.0],
        ..forged.clone()
    };
    a.send_state(&genuine).unwrap();

    let (mut states, mut requests) = (vec![], vec![]);
    b.inbox(&mut states, &mut requests).unwrap();
    assert_eq!(states, vec![genuine]);
    assert_eq!(b.impostors(), 1);

    // And the API refuses to send under another agent's name.
    let err = a.send_state(&forged.clone()).map(|_| ());
    assert!(err.is_ok(), "from = 1 is agent 1's own name");
    let mut as_three = forged;
    as_three.from = 3;
    let err = a.send_state(&as_three).unwrap_err();
    assert!(err.to_string().contains("agent-1"), "{err}");
}
