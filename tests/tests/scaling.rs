//! Issue 10's additions in the whole tick (proximity sensing and radio reach,
//! the safety layer, the local field, neighbour links): growing honest swarms
//! keep apart, `--thesis-only` is the thesis's own behaviour, and a lockstep
//! `swarm run` still equals `swarm sim` with the additions on.

use swarm_common::results::Summary;
use swarm_tests::{Scratch, assert_nothing_left, summary, swarm, unique_run_id};

fn sim(test: &str, args: &[&str]) -> Summary {
    let dir = Scratch::new(test);
    let mut all = vec![
        "sim",
        "--quiet",
        "--no-record",
        "--out",
        dir.path().to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    let o = swarm(&all);
    assert!(
        o.status.success(),
        "swarm {all:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    summary(dir.path())
}

/// The grids that collide under the thesis's own control (issue 10's table:
/// 9 contacts at N = 20 and 261 at N = 50, seed 1) do not with the additions.
#[test]
fn honest_grids_of_20_and_50_never_touch() {
    for (n, seeds) in [("20", ["1", "2", "3"].as_slice()), ("50", &["1", "2"])] {
        for seed in seeds {
            let s = sim(
                &format!("scaling-{n}-{seed}"),
                &["--agents", n, "--seed", seed, "--duration", "20"],
            );
            let at = format!("N = {n}, seed {seed}");
            assert_eq!(s.collisions_any, 0, "{at}: contacts");
            let closest = s.min_distance_m.unwrap();
            assert!(closest > 0.2, "{at}: closest pair {closest} m");
            assert_eq!(s.false_positive_pairs, 0, "{at}: distrust");
            assert!(
                s.safety_interventions > 0,
                "{at}: a packed crowd needs the safety layer"
            );
        }
    }
}

/// The leader reaches its goal and the swarm stays one group (the queue, the
/// lane and the leader without springs: README, "The formation's goal"),
/// on seeds and sizes the README's table does not use; the 20-robot
/// leader's path takes 14 s at v_max, the 40-robot one's 18 s.
#[test]
fn the_leader_reaches_its_goal_and_the_swarm_stays_together() {
    for (n, seed) in [("20", "7"), ("40", "8")] {
        let s = sim(
            &format!("goal-{n}-{seed}"),
            &["--agents", n, "--seed", seed, "--duration", "30"],
        );
        let at = format!("N = {n}, seed {seed}");
        let off = s
            .leader_goal_distance_m
            .expect("the grid's leader has a goal");
        assert!(off < 0.1, "{at}: the leader ends {off} m from its goal");
        assert_eq!(s.groups_at_end, 1, "{at}");
        assert_eq!(s.collisions_any, 0, "{at}");
    }
}

/// The same grid without the additions collides, so
/// `honest_grids_of_20_and_50_never_touch` is about them; and
/// `--thesis-only` is the four scenario keys turned off.
#[test]
fn thesis_only_is_the_thesis_and_collides_at_20() {
    let args = ["--agents", "20", "--seed", "1", "--duration", "20"];
    let thesis = sim("scaling-thesis", &[&args[..], &["--thesis-only"]].concat());
    assert!(thesis.collisions > 0, "{thesis:?}");
    assert_eq!(thesis.safety_interventions, 0);

    let dir = Scratch::new("scaling-keys");
    // Runs the built-in scenario with `[scaling]` changed by `change`,
    // written to a file.
    let base = swarm_common::scenario::Scenario::thesis_fig56();
    let with_scaling = |name: &str, change: &dyn Fn(&mut toml::Table)| {
        let mut table = toml::Table::try_from(&base).unwrap();
        change(table["scaling"].as_table_mut().unwrap());
        let file = dir.join(&format!("{name}.toml"));
        std::fs::write(&file, toml::to_string(&table).unwrap()).unwrap();
        sim(name, &["--scenario", file.to_str().unwrap()])
    };
    // The built-in scenario with the keys off equals --thesis-only on it.
    let keys = with_scaling("scaling-keys-run", &|scaling| {
        for key in ["sensing", "safety", "local_field", "neighbour_links"] {
            scaling.insert(key.into(), toml::Value::Boolean(false));
        }
    });
    let flag = sim("scaling-flag-run", &["--thesis-only"]);
    let on = sim("scaling-on-run", &[]);
    assert_eq!(keys.ground_truth_sha256, flag.ground_truth_sha256);
    assert_ne!(on.ground_truth_sha256, flag.ground_truth_sha256);

    // The prediction cut is a key of its own and reaches the agents.
    let cut = with_scaling("scaling-cut-run", &|scaling| {
        assert_eq!(scaling["predict_out_of_reach"], toml::Value::Boolean(false));
        scaling.insert("predict_out_of_reach".into(), toml::Value::Boolean(true));
    });
    assert_ne!(cut.ground_truth_sha256, on.ground_truth_sha256);
    // The file without the change is the built-in run: the key made it.
    let unchanged = with_scaling("scaling-base-run", &|_| {});
    assert_eq!(unchanged.ground_truth_sha256, on.ground_truth_sha256);
}

/// The default scenario's story holds with the additions on, and the forced
/// robot is escaped: no contact of any kind (measured: none on seeds 1–20,
/// one with the forced robot on seed 39 of 1–40).
#[test]
fn the_forced_robot_is_escaped_and_the_story_holds() {
    for seed in ["8", "1", "2"] {
        let s = sim(&format!("scaling-story-{seed}"), &["--seed", seed]);
        assert_eq!(s.collisions_any, 0, "seed {seed}");
        assert_eq!(s.false_positive_pairs, 0, "seed {seed}");
        // Robot 2 (row 1) in robot 1 (column 0): dips below 0, recovers.
        let dip = s.trust_min[1][0];
        let end = s.trust_final[1][0];
        assert!(dip < 0.0 && end > 0.5, "seed {seed}: t21 {dip} -> {end}");
    }
}

/// With the additions on, the processes (proximity and reach slots over the
/// transport, the new counter in the command) still equal `swarm sim`.
#[test]
fn lockstep_equals_sim_with_the_additions_and_a_forced_robot() {
    let args = [
        "--agents",
        "20",
        "--duration",
        "6",
        "--misbehave",
        "5=forced-path",
    ];
    let dirs = [
        Scratch::new("scaling-ls-sim"),
        Scratch::new("scaling-ls-run"),
    ];
    let run_id = unique_run_id("scaling-ls");
    let mut sim_args = vec![
        "sim",
        "--quiet",
        "--no-record",
        "--out",
        dirs[0].path().to_str().unwrap(),
    ];
    sim_args.extend_from_slice(&args);
    assert!(swarm(&sim_args).status.success());
    let mut run_args = vec![
        "run",
        "--mode",
        "lockstep",
        "--quiet",
        "--no-record",
        "--run-id",
        &run_id,
        "--out",
        dirs[1].path().to_str().unwrap(),
    ];
    run_args.extend_from_slice(&args);
    let o = swarm(&run_args);
    assert_nothing_left(&run_id);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (sim, run) = (summary(dirs[0].path()), summary(dirs[1].path()));
    assert_eq!(run.ground_truth_sha256, sim.ground_truth_sha256);
    assert_eq!(run.safety_interventions, sim.safety_interventions);
    assert!(sim.safety_interventions > 0);
    assert_eq!(run.messages, sim.messages);
}
