//! Dead-node detection and cleanup, and removal of a finished run's files.
//!
//! The dead-node test re-executes this test binary as a child agent process
//! (the `child_agent` test below does the work only when
//! `TRANSPORT_TEST_CHILD_RUN` is set), kills it with SIGKILL, and shows the
//! node is reported dead, cleaned, and that the same agent id can start
//! again.

mod common;

use std::process::{Command as Process, Stdio};
use std::time::Duration;

use common::{DEADLINE, IDS, TestRun, eventually};
use swarm_common::{Command, PeerState, RobotState};
use transport::messages::Telemetry;
use transport::{
    AgentPorts, Done, NodeStatus, RunId, WorldPorts, cleanup_dead_nodes, list_nodes, names,
    remove_run_files, run_file_count,
};

const CHILD_RUN: &str = "TRANSPORT_TEST_CHILD_RUN";
const CHILD_AGENT: u32 = 2;

/// Not a test of its own: the child process of
/// `a_killed_agent_is_detected_cleaned_and_can_restart`. Without the
/// environment variable it returns at once.
#[test]
fn child_agent() {
    let Ok(run) = std::env::var(CHILD_RUN) else {
        return;
    };
    let run = RunId::new(run).unwrap();
    let ports = AgentPorts::create(&run, CHILD_AGENT, &IDS).unwrap();
    ports.notify_done().unwrap();
    // Wait to be killed; bounded so an orphan cannot linger.
    std::thread::sleep(Duration::from_secs(60));
}

fn telemetry() -> Telemetry {
    Telemetry {
        trust: vec![1.0; IDS.len()],
        ..Telemetry::default()
    }
}

#[test]
fn a_killed_agent_is_detected_cleaned_and_can_restart() {
    let t = TestRun::new("dead-node");
    let world = WorldPorts::create(&t.run, &IDS, 8, 8).unwrap();
    let mut a = AgentPorts::create(&t.run, 1, &IDS).unwrap();

    let mut child = Process::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_agent", "--nocapture"])
        .env(CHILD_RUN, t.run.as_str())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child_stderr = child.stderr.take().unwrap();
    // Kill the child even if an assertion below fails.
    struct Reap(std::process::Child);
    impl Drop for Reap {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let pid = child.id() as i32;

    // The child's "ready" (agent index 1).
    eventually("the child's ready", || {
        world
            .wait_done(Duration::from_millis(100))
            .unwrap()
            .contains(&Done::Agent(1))
            .then_some(())
    });
    // A's publisher into the child's inbox connects to a live subscriber.
    a.send_state(&PeerState {
        from: 1,
        to: CHILD_AGENT,
        tick: 0,
        state: RobotState::default(),
        trust: vec![1.0; 3],
        hops: 0,
        in_degree: 0,
    })
    .unwrap();

    child.kill().unwrap(); // SIGKILL, by pid
    child.wait().unwrap();
    let _reap = Reap(child);
    // The per-run config reached iceoryx2: it did not go looking for a
    // config file (and warn) on start.
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child_stderr, &mut stderr).unwrap();
    assert!(!stderr.contains("No config file"), "{stderr}");

    let child_name = names::agent_node(CHILD_AGENT);
    let dead = eventually("the child's node to show as dead", || {
        list_nodes(&t.run)
            .unwrap()
            .into_iter()
            .find(|n| n.name == child_name && n.status == NodeStatus::Dead)
    });
    assert_eq!(dead.pid, Some(pid));

    let report = cleanup_dead_nodes(&t.run).unwrap();
    assert!(
        report.dead.iter().any(|n| n.name == child_name),
        "{report:?}"
    );
    assert!(
        report.cleaned >= 1 && report.failed.is_empty(),
        "{report:?}"
    );
    let names_alive: Vec<_> = report.alive.iter().map(|n| n.name.as_str()).collect();
    assert!(names_alive.contains(&"world") && names_alive.contains(&"agent-1"));
    assert!(
        !list_nodes(&t.run)
            .unwrap()
            .iter()
            .any(|n| n.name == child_name),
        "the dead node is gone"
    );

    // The same id starts again: its command publisher slot (max 1) is free.
    let restarted = AgentPorts::create(&t.run, CHILD_AGENT, &IDS).unwrap();
    restarted
        .send_command(5, Command::STOP, &telemetry())
        .unwrap();
    let mut reports = vec![];
    world.receive_commands(&mut reports).unwrap();
    assert!(
        reports
            .iter()
            .any(|r| r.agent == CHILD_AGENT && r.authentic)
    );
    // and survivors reach it
    a.send_state(&PeerState {
        from: 1,
        to: CHILD_AGENT,
        tick: 6,
        state: RobotState::default(),
        trust: vec![1.0; 3],
        hops: 0,
        in_degree: 0,
    })
    .unwrap();
    let (mut states, mut requests) = (vec![], vec![]);
    restarted.inbox(&mut states, &mut requests).unwrap();
    assert_eq!(states.iter().map(|s| s.tick).collect::<Vec<_>>(), vec![6]);
    let _ = DEADLINE;
}

#[test]
fn remove_run_files_removes_everything_of_one_run_only() {
    let gone = TestRun::new("files-gone");
    let kept = TestRun::new("files-kept");
    let world_kept = WorldPorts::create(&kept.run, &IDS, 8, 8).unwrap();
    let mut a_kept = AgentPorts::create(&kept.run, 1, &IDS).unwrap();
    let b_kept = AgentPorts::create(&kept.run, 2, &IDS).unwrap();
    {
        let _w = WorldPorts::create(&gone.run, &IDS, 8, 8).unwrap();
        let _a = AgentPorts::create(&gone.run, 1, &IDS).unwrap();
    }
    // Even a clean shutdown leaves files behind (node management segment,
    // directories): that is what remove_run_files is for.
    let before = run_file_count(&gone.run);
    assert!(before > 0);
    let kept_before = run_file_count(&kept.run);
    assert!(kept_before > 0);

    let removed = remove_run_files(&gone.run).unwrap();
    assert_eq!(removed, before);
    assert_eq!(run_file_count(&gone.run), 0);
    assert_eq!(remove_run_files(&gone.run).unwrap(), 0, "idempotent");

    // The other run is untouched and still works.
    assert_eq!(run_file_count(&kept.run), kept_before);
    a_kept
        .send_state(&PeerState {
            from: 1,
            to: 2,
            tick: 1,
            state: RobotState::default(),
            trust: vec![0.5; 3],
            hops: 0,
            in_degree: 0,
        })
        .unwrap();
    let (mut s, mut r) = (vec![], vec![]);
    b_kept.inbox(&mut s, &mut r).unwrap();
    assert_eq!(s.len(), 1);
    a_kept.send_command(1, Command::STOP, &telemetry()).unwrap();
    let mut reports = vec![];
    world_kept.receive_commands(&mut reports).unwrap();
    assert_eq!(reports.len(), 1);

    drop((world_kept, a_kept, b_kept));
    remove_run_files(&kept.run).unwrap();
    assert_eq!(run_file_count(&kept.run), 0);
}
