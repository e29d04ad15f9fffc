//! The `SwarmHost` through its public API: the tick protocol both drivers
//! follow, rejoins, the watchdog through the host, and per-tick snapshots.

use swarm_common::results::AgentCounters;
use swarm_common::scenario::{Event, EventKind, ProcessKind, Scenario, Target};
use swarm_common::snapshot::AgentSnapshot;
use swarm_common::{AgentId, Command};
use world::host::{SwarmHost, UnknownRobot};

fn report(n: usize, fixes_fused: u64) -> AgentSnapshot {
    AgentSnapshot {
        trust: vec![1.0; n],
        counters: AgentCounters {
            fixes_fused,
            states_sent: 1,
            ..Default::default()
        },
        ..Default::default()
    }
}

const FORWARD: Command = Command {
    v_ref: 0.1,
    omega_ref: 0.0,
};

/// One tick in which the agents in `answering` answer with `command`.
fn tick(host: &mut SwarmHost, answering: &[usize], command: Command, fused: u64) {
    host.begin_tick();
    host.sensors();
    for &i in answering {
        host.answer(i, command, report(host.ids().len(), fused));
    }
    host.end_tick(false);
}

#[test]
fn the_led_goes_round_robin_and_scheduled_faults_come_at_their_tick() {
    let mut s = Scenario::grid(3, 1).unwrap();
    s.events = vec![Event {
        kind: EventKind::Kill,
        id: Target::Agent(2),
        at: 2.0 * s.dt,
    }];
    let mut host = SwarmHost::new(&s);
    let ids: Vec<AgentId> = s.agent_ids();
    let mut lit = Vec::new();
    for k in 0..4 {
        assert_eq!(host.tick(), k);
        lit.push(host.lit());
        let faults = host.scheduled();
        assert_eq!(faults.is_empty(), k != 2, "tick {k}: {faults:?}");
        tick(&mut host, &[0, 1, 2], FORWARD, 0);
    }
    assert_eq!(lit, vec![ids[0], ids[1], ids[2], ids[0]]);
}

#[test]
fn everyone_answered_waits_only_for_the_living() {
    let s = Scenario::grid(3, 1).unwrap();
    let mut host = SwarmHost::new(&s);
    host.begin_tick();
    host.kill(Target::Agent(s.agent_ids()[1])).unwrap();
    host.answer(0, FORWARD, report(3, 0));
    assert!(!host.everyone_answered());
    assert_eq!(host.unanswered(), 1);
    host.answer(2, FORWARD, report(3, 0));
    assert!(host.everyone_answered());
    let snap = host.end_tick(true).unwrap();
    assert!(snap.agents[0].is_some() && snap.agents[1].is_none());
    assert_eq!(snap.events.len(), 1, "the kill is this tick's event");
    assert_eq!(snap.events[0].kind, swarm_common::results::EventKind::Kill);
    assert_eq!(
        host.kill(Target::Agent(99)),
        Err(UnknownRobot(99)),
        "an id of another swarm is an error, not a panic"
    );
}

#[test]
fn a_restarted_agent_rejoins_at_its_first_fused_fix_and_counters_add_up() {
    let s = Scenario::grid(3, 1).unwrap();
    let id = s.agent_ids()[0];
    let mut host = SwarmHost::new(&s);
    tick(&mut host, &[0, 1, 2], FORWARD, 3);
    host.begin_tick();
    host.restart(Target::Agent(id)).unwrap();
    assert!(host.is_rejoining(0));
    host.sensors();
    host.answer(0, Command::STOP, report(3, 0));
    host.end_tick(false);
    assert!(host.is_rejoining(0), "no fix yet");
    tick(&mut host, &[0], Command::STOP, 0);
    tick(&mut host, &[0], Command::STOP, 1);
    assert!(!host.is_rejoining(0));
    let summary = host.finish("t".into(), "sim", 0.0);
    assert_eq!(
        summary.rejoin_ticks,
        vec![2],
        "restart at 1, first fix at 3"
    );
    let kinds: Vec<&str> = summary.events.iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds, vec!["restart", "rejoin"]);
    assert_eq!(summary.events[1].tick, 3);
    // The old process's 3 fixes and states plus the new one's last report;
    // agents 1 and 2 reported once.
    assert_eq!(summary.messages.fixes_fused, 3 + 1 + 3 + 3);
    assert_eq!(summary.ticks, 4);
}

#[test]
fn a_lost_agent_that_is_reachable_again_drives_and_rejoins_with_its_counters_going_on() {
    let s = Scenario::grid(3, 1).unwrap();
    let id = s.agent_ids()[0];
    let mut host = SwarmHost::new(&s);
    tick(&mut host, &[0, 1, 2], FORWARD, 3);
    host.begin_tick();
    host.lost(Target::Agent(id)).unwrap();
    assert!(host.is_lost(0) && !host.is_alive(0));
    host.sensors();
    host.end_tick(false);
    host.begin_tick();
    host.reconnect(0).unwrap();
    assert!(host.is_alive(0) && !host.is_lost(0));
    assert!(host.is_rejoining(0));
    host.sensors();
    // Its process lived on: its counters still say 3 fixes, which is not
    // a new one.
    host.answer(0, FORWARD, report(3, 3));
    host.end_tick(false);
    assert!(host.is_rejoining(0), "no new fix yet");
    tick(&mut host, &[0], FORWARD, 4);
    assert!(!host.is_rejoining(0));
    let summary = host.finish("t".into(), "sim", 0.0);
    let kinds: Vec<&str> = summary.events.iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds, vec!["lost", "reconnect", "rejoin"]);
    assert_eq!(
        summary.rejoin_ticks,
        vec![1],
        "reconnected at 2, a new fix at 3"
    );
    // One process all along: its last report counts, not its reports added.
    assert_eq!(summary.messages.fixes_fused, 4 + 3 + 3);
    // A killed agent is not lost: only a restart brings it back.
    let mut host = SwarmHost::new(&s);
    host.kill(Target::Agent(id)).unwrap();
    assert!(!host.is_lost(0));
}

#[test]
fn a_silent_agent_drives_on_its_last_command_until_the_watchdog_stops_it() {
    let s = Scenario::grid(2, 1).unwrap();
    let mut host = SwarmHost::new(&s);
    for _ in 0..5 {
        tick(&mut host, &[0, 1], FORWARD, 0);
    }
    let speed = |host: &SwarmHost| host.world().states()[1].v;
    assert!(speed(&host) > 0.01, "robot 1 is moving");
    // Agent 1 goes silent: its last command holds for the watchdog's ticks.
    tick(&mut host, &[0], FORWARD, 0);
    let holding = speed(&host);
    assert!(holding > 0.01, "held: {holding}");
    for _ in 0..world::WATCHDOG_TICKS + 10 {
        tick(&mut host, &[0], FORWARD, 0);
    }
    assert!(speed(&host).abs() < 1e-3, "stopped: {}", speed(&host));
    assert!(
        host.world().states()[0].v > 0.01,
        "the answering robot drives on"
    );
}

#[test]
fn a_killed_localizer_is_reported_and_comes_back() {
    let s = Scenario::grid(2, 1).unwrap();
    let loc = Target::Process(ProcessKind::Localizer);
    let mut host = SwarmHost::new(&s);
    host.begin_tick();
    host.kill(loc).unwrap();
    assert!(!host.localizer_alive());
    assert_eq!(host.target_alive(loc), Ok(false));
    host.restart(loc).unwrap();
    assert!(host.localizer_alive());
}
