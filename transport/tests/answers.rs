//! One wake-up of the world per tick: answers are counted, and only the one
//! that completes the tick notifies `done`.

mod common;

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use common::{DEADLINE, IDS, TestRun};
use transport::{AgentPorts, Done, LocalizerPorts, Wake, WorldPorts};

const W: u32 = 8;
const H: u32 = 6;

/// The swarm after start-up: everyone's "ready" has reached the world.
fn started(t: &TestRun) -> (WorldPorts, Vec<AgentPorts>, LocalizerPorts) {
    let world = WorldPorts::create(&t.run, &IDS, W, H).unwrap();
    let agents: Vec<_> = IDS
        .iter()
        .map(|&id| AgentPorts::create(&t.run, id, &IDS).unwrap())
        .collect();
    let loc = LocalizerPorts::create(&t.run, &IDS, W, H).unwrap();
    agents.iter().for_each(|a| a.notify_done().unwrap());
    loc.notify_done().unwrap();
    let want: BTreeSet<Done> = std::iter::once(Done::Localizer)
        .chain((0..IDS.len()).map(Done::Agent))
        .collect();
    let mut seen = BTreeSet::new();
    let start = Instant::now();
    while !want.is_subset(&seen) {
        assert!(start.elapsed() < DEADLINE, "ready: saw {seen:?}");
        seen.extend(world.wait_done(Duration::from_millis(200)).unwrap());
    }
    (world, agents, loc)
}

#[test]
fn only_the_last_answer_of_a_tick_wakes_the_world() {
    let t = TestRun::new("answers-last");
    let (world, agents, loc) = started(&t);
    let woken_before = world.wakeups();
    for tick in 1..=3u64 {
        world.notify_tick_awaiting(tick, true, IDS.len()).unwrap();
        assert!(!world.localizer_answered(tick));
        assert_eq!(loc.wait_tick(DEADLINE).unwrap(), Wake::Tick(tick));
        loc.notify_done().unwrap();
        assert!(world.localizer_answered(tick), "tick {tick}");
        for (i, agent) in agents.iter().enumerate() {
            assert_eq!(
                world.wait_done(Duration::ZERO).unwrap(),
                Vec::<Done>::new(),
                "tick {tick}: woken before agent #{i} answered"
            );
            assert_eq!(agent.wait_tick(DEADLINE).unwrap(), Wake::Tick(tick));
            agent.notify_done().unwrap();
        }
        // The last answerer woke it, once.
        assert_eq!(
            world.wait_done(DEADLINE).unwrap(),
            vec![Done::Agent(IDS.len() - 1)]
        );
        assert!(world.wait_done(Duration::ZERO).unwrap().is_empty());
    }
    assert_eq!(world.wakeups() - woken_before, 3, "one wake-up per tick");
}

#[test]
fn a_late_answer_does_not_wake_the_world_and_a_surplus_one_does() {
    let t = TestRun::new("answers-late");
    let (world, agents, _loc) = started(&t);
    world.notify_tick_awaiting(1, false, 1).unwrap();
    assert_eq!(agents[0].wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    assert_eq!(agents[1].wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    agents[0].notify_done().unwrap();
    assert_eq!(world.wait_done(DEADLINE).unwrap(), vec![Done::Agent(0)]);
    // Not expected (one agent was), but the world may be waiting: it wakes.
    agents[1].notify_done().unwrap();
    assert_eq!(world.wait_done(DEADLINE).unwrap(), vec![Done::Agent(1)]);

    // Agent 3 answers tick 1 after the world moved on to tick 2.
    assert_eq!(agents[2].wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    world.notify_tick_awaiting(2, false, 1).unwrap();
    agents[2].notify_done().unwrap();
    assert!(
        world
            .wait_done(Duration::from_millis(50))
            .unwrap()
            .is_empty(),
        "an answer to an old tick woke the world"
    );
    // A localizer that was not expected does not count as missing.
    assert!(world.localizer_answered(2));
}

#[test]
fn a_ready_repeated_during_a_tick_wakes_the_world_but_is_no_answer() {
    let t = TestRun::new("answers-ready-again");
    let (world, _agents, loc) = started(&t);
    world.notify_tick_awaiting(1, true, IDS.len()).unwrap();
    // Its "ready" again, as when it reads the world's hello late: the
    // world wakes, but the localizer has not answered tick 1.
    loc.notify_done().unwrap();
    assert_eq!(world.wait_done(DEADLINE).unwrap(), vec![Done::Localizer]);
    assert!(!world.localizer_answered(1));
    assert_eq!(loc.wait_tick(DEADLINE).unwrap(), Wake::Tick(1));
    loc.notify_done().unwrap();
    assert!(world.localizer_answered(1));
    // Agents still owe their answers: the real one woke no one.
    assert!(world.wait_done(Duration::ZERO).unwrap().is_empty());
}
