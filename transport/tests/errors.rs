//! Errors name the service (and the node, which names the agent).

mod common;

use common::{IDS, TestRun};
use iceoryx2::prelude::*;
use swarm_common::{PeerState, Request, RobotState};
use transport::messages::Telemetry;
use transport::services::Ipc;
use transport::{
    AgentPorts, CreateErrorKind, LocalizerPorts, SendErrorKind, WorldPorts, iceoryx_config, names,
};

#[test]
fn a_different_agent_count_is_an_incompatible_open_that_names_the_service() {
    let t = TestRun::new("err-count");
    let _a = AgentPorts::create(&t.run, 1, &IDS).unwrap();
    // A process started with a bigger agent list asks for more subscribers
    // and publishers than the existing services have.
    let err = AgentPorts::create(&t.run, 4, &[1, 2, 3, 4])
        .err()
        .expect("must fail");
    assert!(matches!(err.kind, CreateErrorKind::PubSub(_)), "{err}");
    let service = err.service.clone().expect("a service");
    assert!(
        service.starts_with(&format!("swarm/{}/", t.run)),
        "{service}"
    );
    let msg = err.to_string();
    assert!(msg.contains(&format!("\"{service}\"")), "{msg}");
    assert!(msg.starts_with("agent-4: "), "{msg}");
}

#[test]
fn a_different_payload_type_names_the_service() {
    let t = TestRun::new("err-type");
    let node = NodeBuilder::new()
        .config(&iceoryx_config(&t.run))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .unwrap();
    let _other = node
        .service_builder(&names::sensors(&t.run).as_str().try_into().unwrap())
        .publish_subscribe::<u64>()
        .open_or_create()
        .unwrap();
    let err = WorldPorts::create(&t.run, &IDS, 8, 8)
        .err()
        .expect("must fail");
    assert_eq!(
        err.service.as_deref(),
        Some(names::sensors(&t.run).as_str())
    );
    assert!(err.to_string().contains(&names::sensors(&t.run)), "{err}");
    assert!(err.to_string().starts_with("world: "), "{err}");
}

#[test]
fn invalid_arguments_are_explained() {
    let t = TestRun::new("err-args");
    let e = AgentPorts::create(&t.run, 9, &IDS).err().unwrap();
    assert!(
        e.to_string().contains("agent 9 is not in the agent list"),
        "{e}"
    );
    let e = AgentPorts::create(&t.run, 1, &[1, 2, 1]).err().unwrap();
    assert!(e.to_string().contains("appears twice"), "{e}");
    let e = WorldPorts::create(&t.run, &[], 8, 8).err().unwrap();
    assert!(e.to_string().contains("empty"), "{e}");
    let e = LocalizerPorts::create(&t.run, &IDS, 0, 8).err().unwrap();
    assert!(e.to_string().contains("no pixels"), "{e}");
}

#[test]
fn send_errors_name_the_service_and_the_sender() {
    let t = TestRun::new("err-send");
    let mut a = AgentPorts::create(&t.run, 1, &IDS).unwrap();
    let world = WorldPorts::create(&t.run, &IDS, 8, 8).unwrap();

    let short = PeerState {
        from: 1,
        to: 2,
        tick: 0,
        state: RobotState::default(),
        trust: vec![1.0],
        hops: 0,
        in_degree: 0,
    };
    let e = a.send_state(&short).unwrap_err();
    assert!(matches!(e.kind, SendErrorKind::Invalid(_)));
    assert_eq!(e.service, names::inbox(&t.run, 2));
    let msg = e.to_string();
    assert!(msg.starts_with("agent-1: "), "{msg}");
    assert!(msg.contains(&names::inbox(&t.run, 2)), "{msg}");
    assert!(msg.contains("1 entries"), "{msg}");

    let e = a
        .send_request(&Request {
            from: 1,
            to: 42,
            tick: 0,
            in_degree: 0,
        })
        .unwrap_err();
    assert!(
        e.to_string().contains("agent 42 is not in the agent list"),
        "{e}"
    );

    let e = a
        .send_command(0, Default::default(), &Telemetry::default())
        .unwrap_err();
    assert_eq!(e.service, names::command(&t.run, 1));

    let e = world
        .publish_sensors(0, &[], &[], &Default::default())
        .unwrap_err();
    assert!(e.to_string().contains(&names::sensors(&t.run)), "{e}");
}
