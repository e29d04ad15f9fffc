//! A recording (format 3 and later) keeps an agent's rows whole only at its keyframes and
//! their changes in between: read back, a real run's trust and
//! predictability rows are exactly those of the run's own snapshots on every
//! tick, and the report drawn from the file is the report drawn from the
//! run's snapshots, byte for byte. In-process (`Sim`), no processes.

use launcher::sim::{Sim, SimOptions};
use swarm_common::scenario::{Event, EventKind, Scenario, Target};
use swarm_common::snapshot::{RunInfo, RunMode, TickSnapshot};
use swarm_recording::{RecordOptions, Recorder};
use swarm_report::ReportOptions;
use swarm_tests::Scratch;

/// The default scenario (robot 1 misbehaves, robot 2's trust in it dips and
/// recovers) for 12 s, robot 3 killed at 4 s and restarted at 6 s.
fn scenario() -> Scenario {
    let mut s = Scenario::thesis_fig56();
    s.duration = 12.0;
    s.events.push(Event {
        kind: EventKind::Kill,
        id: Target::Agent(3),
        at: 4.0,
    });
    s.events.push(Event {
        kind: EventKind::Restart,
        id: Target::Agent(3),
        at: 6.0,
    });
    s
}

fn run(scenario: &Scenario, dir: &Scratch, keyframe_every: u64) -> (RunInfo, Vec<TickSnapshot>) {
    let info = RunInfo::new("recording-rows", RunMode::Sim, scenario);
    let options = RecordOptions {
        keyframe_every: Some(keyframe_every),
        ..RecordOptions::default()
    };
    let mut rec = Recorder::create(&dir.join("recording.mcap"), &info, options).unwrap();
    let mut sim = Sim::new(
        scenario,
        SimOptions {
            run_id: "recording-rows".into(),
            snapshots: true,
            threads: 1,
            ..Default::default()
        },
    );
    let mut ticks = Vec::new();
    while sim.tick() < scenario.ticks() {
        sim.step();
        let snap = sim.snapshot().expect("snapshots on").clone();
        rec.record(&snap).unwrap();
        ticks.push(snap);
    }
    rec.finish().unwrap();
    (info, ticks)
}

#[test]
fn a_real_run_reads_back_with_its_rows_and_draws_the_same_report() {
    let scenario = scenario();
    let dir = Scratch::new("recording-rows");
    let (info, ticks) = run(&scenario, &dir, 40);
    let back = swarm_recording::read(&dir.join("recording.mcap")).unwrap();
    assert!(back.complete);
    assert_eq!(back.ticks.len(), ticks.len());
    let bits = |row: &[f64]| row.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let (mut keyframes, mut between, mut trust_changed) = (0, 0, 0);
    let recorded: Vec<_> = ticks.iter().map(swarm_recording::as_recorded).collect();
    for (k, (b, w)) in back.ticks.iter().zip(&recorded).enumerate() {
        assert_eq!((b.tick, &b.truth, &b.events), (w.tick, &w.truth, &w.events));
        for (i, (b, w)) in b.agents.iter().zip(&w.agents).enumerate() {
            let (Some(b), Some(w)) = (b, w) else {
                assert_eq!(b.is_none(), w.is_none(), "tick {k} agent {i}");
                continue;
            };
            assert_eq!(bits(&b.trust), bits(&w.trust), "trust, tick {k} agent {i}");
            assert_eq!(bits(&b.predictability), bits(&w.predictability));
            assert_eq!((&b.estimate, &b.counters), (&w.estimate, &w.counters));
            if b.peer_estimates.is_empty() {
                between += 1;
            } else {
                keyframes += 1;
                assert_eq!(b.peer_estimates, w.peer_estimates, "tick {k} agent {i}");
            }
            if k > 0 {
                let before = recorded[k - 1].agents[i].as_ref();
                trust_changed += usize::from(before.is_some_and(|p| p.trust != w.trust));
            }
        }
    }
    // Each agent's turn every 40 ticks, plus robot 3's return.
    assert!(
        between > 10 * keyframes,
        "{keyframes} keyframes, {between} without"
    );
    assert!(
        trust_changed > 100,
        "the run's trust moves: {trust_changed}"
    );
    let kills = back.ticks.iter().filter(|t| t.agents[2].is_none()).count();
    assert!(kills > 30, "robot 3 was dead for 2 s: {kills} ticks");

    let options = ReportOptions {
        width: 480,
        height: 320,
    };
    let from_file =
        swarm_report::write_report(&dir.join("from-file"), &back.info, &back.ticks, &options)
            .unwrap();
    // Drawn from the run's states as recorded: the plots' autoscaled axes
    // can move a pixel with a micrometre.
    let from_run =
        swarm_report::write_report(&dir.join("from-run"), &info, &recorded, &options).unwrap();
    assert_eq!(from_file.len(), from_run.len());
    assert!(
        from_file
            .iter()
            .any(|p| p.ends_with("trust-in-misbehaving.png")),
        "{from_file:?}"
    );
    for (f, r) in from_file.iter().zip(&from_run) {
        assert_eq!(f.file_name(), r.file_name());
        assert!(
            std::fs::read(f).unwrap() == std::fs::read(r).unwrap(),
            "{} differs from the run's own",
            f.display()
        );
    }
}
