//! Link faults (`[links]`, `--loss`, `--partition`, ...) in `swarm sim` and
//! a lockstep `swarm run`: the faults are decided by the receiving agent
//! from the seed, so processes and sim see the same ones, bit for bit.

use swarm_common::results::Summary;
use swarm_tests::{Scratch, assert_nothing_left, summary, swarm, unique_run_id};

const FAULTS: [&str; 10] = [
    "--duration",
    "15",
    "--loss",
    "0.3",
    "--jitter",
    "1",
    "--duplicate",
    "0.1",
    "--partition",
    "1,2|3,4,5@5-10",
];

/// Every kind of fault at once, for the determinism check.
const ALL_FAULTS: [&str; 16] = [
    "--duration",
    "15",
    "--loss",
    "0.2",
    "--burst",
    "0.05,0.3",
    "--jitter",
    "1",
    "--duplicate",
    "0.1",
    "--reorder",
    "0.1",
    "--partition",
    "1,2|3,4,5@5-10",
    "--partition",
    "4@2-3",
];

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn sim(test: &str, extra: &[&str]) -> Summary {
    let dir = Scratch::new(test);
    let mut args = vec!["sim", "--quiet", "--no-record", "--out"];
    args.push(dir.path().to_str().unwrap());
    args.extend_from_slice(extra);
    let o = swarm(&args);
    assert!(o.status.success(), "sim: {}", stderr(&o));
    summary(dir.path())
}

fn lockstep(test: &str, extra: &[&str]) -> Summary {
    let dir = Scratch::new(test);
    let run_id = unique_run_id(test);
    let mut args = vec![
        "run",
        "--mode",
        "lockstep",
        "--quiet",
        "--no-record",
        "--run-id",
        &run_id,
        "--out",
    ];
    args.push(dir.path().to_str().unwrap());
    args.extend_from_slice(extra);
    let o = swarm(&args);
    assert!(o.status.success(), "run: {}", stderr(&o));
    assert_nothing_left(&run_id);
    summary(dir.path())
}

/// `dir/NAME`: the default scenario's file with `extra` appended.
fn default_scenario_with(dir: &Scratch, name: &str, extra: &str) -> std::path::PathBuf {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/thesis-fig56.toml"
    ))
    .unwrap();
    let file = dir.join(name);
    std::fs::write(&file, format!("{base}\n{extra}")).unwrap();
    file
}

#[test]
fn lockstep_with_loss_delay_and_a_partition_is_deterministic_and_equals_sim() {
    let reference = sim("faults-sim", &ALL_FAULTS);
    let first = lockstep("faults-run1", &ALL_FAULTS);
    let second = lockstep("faults-run2", &ALL_FAULTS);
    for run in [&first, &second] {
        assert_eq!(run.mode, "lockstep");
        assert_eq!(run.ground_truth_sha256, reference.ground_truth_sha256);
        assert_eq!(run.messages, reference.messages, "the same faults");
        assert_eq!(run.trust_final, reference.trust_final);
        assert_eq!(run.events, reference.events);
    }
    let m = &reference.messages;
    for (key, n) in [
        ("lost", m.lost),
        ("delayed", m.delayed),
        ("duplicated", m.duplicated),
        ("partitioned", m.partitioned),
    ] {
        assert!(n > 0, "{key}");
    }
    let perfect = sim("faults-none", &FAULTS[..2]);
    assert_ne!(
        perfect.ground_truth_sha256, reference.ground_truth_sha256,
        "the faults change the run"
    );
    assert_eq!(perfect.messages.lost + perfect.messages.partitioned, 0);
}

#[test]
fn fault_counters_are_plausible_and_the_partition_is_an_event() {
    let s = sim("faults-counts", &FAULTS);
    let m = &s.messages;
    let sent = m.peer_sent;
    let (lost, delayed, duplicated, partitioned) = (m.lost, m.delayed, m.duplicated, m.partitioned);
    // Every message sent is judged once (no agent dies, none is late in a
    // sim): the cut first, then loss, then delay and duplication.
    let judged = sent - partitioned;
    let within = |hits: u64, n: u64, p: f64| {
        let sd = (n as f64 * p * (1.0 - p)).sqrt();
        (hits as f64 - p * n as f64).abs() <= 5.0 * sd
    };
    assert!(within(lost, judged, 0.3), "lost {lost} of {judged}");
    let delivered = judged - lost;
    assert!(
        within(delayed, delivered, 0.5),
        "delayed {delayed} of {delivered}"
    );
    assert!(
        within(duplicated, delivered, 0.1),
        "duplicated {duplicated} of {delivered}"
    );
    // Robots 1, 2 against 3, 4, 5 for 5..10 s: a third of the run, and
    // the cut links carry a good share of the traffic.
    assert!(
        partitioned > 0 && partitioned < sent / 2,
        "{partitioned} of {sent}"
    );
    let events: Vec<(u64, &str)> = s.events.iter().map(|e| (e.tick, e.kind.as_str())).collect();
    assert_eq!(events, vec![(100, "partition"), (200, "heal")]);
}

#[test]
fn a_scenario_links_section_reaches_the_agents_and_bad_flags_are_refused() {
    let dir = Scratch::new("faults-file");
    let file = default_scenario_with(
        &dir,
        "lossy.toml",
        "[links]\nloss = 0.3\njitter = 1\nduplicate = 0.1\n\n[[links.partitions]]\na = [1, 2]\nb = [3, 4, 5]\nfrom = 5.0\nuntil = 10.0\n",
    );
    let from_file = ["--scenario", file.to_str().unwrap(), "--duration", "15"];
    let a = lockstep("faults-file-run", &from_file);
    let b = sim("faults-flags", &FAULTS);
    assert_eq!(a.ground_truth_sha256, b.ground_truth_sha256);
    assert_eq!(a.messages, b.messages);

    for bad in [
        ["--loss", "1.5"],
        ["--partition", "1,9|2@1-2"],
        ["--partition", "1|2@3-1"],
    ] {
        let o = swarm(&[
            "sim",
            "--quiet",
            "--no-record",
            "--duration",
            "1",
            bad[0],
            bad[1],
        ]);
        assert!(!o.status.success(), "{bad:?} accepted");
        assert!(stderr(&o).contains("links."), "{bad:?}: {}", stderr(&o));
    }
}

/// `[[links.override]]`: robot 2's outgoing links dead from 3 s to 6 s and
/// every link delayed from 4 s on. The same in sim and lockstep, recorded
/// as events, and only robot 2's messages of the window are lost.
#[test]
fn scenario_link_overrides_act_on_their_links_and_window_alike_in_sim_and_lockstep() {
    let dir = Scratch::new("faults-override");
    let file = default_scenario_with(
        &dir,
        "override.toml",
        "[[links.override]]\nfrom = [2]\nstart = 3.0\nend = 6.0\nloss = 1.0\n\n[[links.override]]\nstart = 4.0\ndelay = 1\n",
    );
    let args = ["--scenario", file.to_str().unwrap(), "--duration", "8"];
    let a = sim("faults-override-sim", &args);
    let b = lockstep("faults-override-run", &args);
    assert_eq!(a.ground_truth_sha256, b.ground_truth_sha256);
    assert_eq!(a.messages, b.messages);
    assert_eq!(a.events, b.events);
    let events: Vec<(u64, &str, &str)> = a
        .events
        .iter()
        .map(|e| (e.tick, e.kind.as_str(), e.detail.as_deref().unwrap_or("")))
        .collect();
    assert_eq!(
        events,
        vec![
            (60, "links", "2->* loss=1"),
            (80, "links", "delay=1"),
            (120, "links-end", "2->* loss=1"),
        ]
    );
    // 60 ticks of robot 2's messages, at most a state and a request to each
    // of 4 peers a tick; it talks to someone every tick.
    let lost = a.messages.lost;
    assert!((60..=60 * 8).contains(&lost), "lost {lost}");
    // Delayed from tick 80 to the end (160): every message sent then and
    // not lost, as the run's first 4 s (the same ticks) tell apart, give or
    // take the messages of the window's edge ticks (5 robots, at most a
    // state and a request to each of 4 peers a tick).
    let before = sim(
        "faults-override-prefix",
        &[args[0], args[1], "--duration", "4"],
    );
    assert_eq!(before.messages.delayed, 0);
    let after = (a.messages.peer_sent - before.messages.peer_sent)
        - (a.messages.lost - before.messages.lost);
    let delayed = a.messages.delayed;
    assert!(after > 0);
    assert!(
        delayed.abs_diff(after) <= 40,
        "delayed {delayed}, sent and not lost from 4 s on {after}"
    );
    let flags = sim(
        "faults-override-flags",
        &[
            "--duration",
            "8",
            "--link",
            "2->* loss=1@3-6",
            "--link",
            "delay=1@4-",
        ],
    );
    assert_eq!(
        flags.ground_truth_sha256, a.ground_truth_sha256,
        "--link = the file"
    );
    let plain = sim("faults-override-plain", &args[2..]);
    assert_eq!(plain.messages.lost + plain.messages.delayed, 0);
}

/// 30 % independent loss on every link of an honest 20-robot grid (in
/// process, `swarm sim`'s loop; seeds 1–3, 30 s): no honest contact and no
/// honest pair ending in distrust, as on a perfect radio. Collision safety
/// rests on what each robot senses on board, not on the radio.
#[test]
fn thirty_percent_loss_costs_no_contact_and_no_false_distrust() {
    use launcher::sim::{self, SimOptions};
    use swarm_common::scenario::Scenario;
    for seed in 1..=3 {
        let mut scenario = Scenario::grid(20, seed).unwrap();
        scenario.duration = 30.0;
        scenario.links.loss = 0.3;
        let s = sim::run(&scenario, SimOptions::default(), |_, _| {}).summary;
        let lost = s.messages.lost;
        let received = s.messages.peer_received;
        let rate = lost as f64 / (lost + received) as f64;
        assert!(
            (0.25..0.35).contains(&rate),
            "seed {seed}: loss rate {rate:.3}"
        );
        assert_eq!(s.collisions, 0, "seed {seed}: honest contacts");
        assert_eq!(
            s.false_positive_pairs, 0,
            "seed {seed}: honest pairs ending in distrust"
        );
    }
}
