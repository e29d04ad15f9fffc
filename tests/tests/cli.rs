//! `swarm sim` driven as a user drives it: the real binary, real files.

use swarm_tests::{Scratch, read_summary_json, summary, swarm};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn default_scenario_writes_every_summary_field() {
    let dir = Scratch::new("default-summary");
    let out = dir.path().to_str().unwrap();
    let o = swarm(&["sim", "--duration", "3", "--out", out, "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(o.stdout.is_empty(), "--quiet prints nothing on success");
    // The file's keys and how they are written, as JSON; the figures typed.
    let json = read_summary_json(dir.path());
    let s = summary(dir.path());
    for key in [
        "run_id",
        "mode",
        "seed",
        "dt",
        "ticks",
        "agent_ids",
        "misbehaving",
        "collisions",
        "collisions_any",
        "min_distance_m",
        "trust_min",
        "trust_final",
        "messages",
        "max_in_degree",
        "max_out_degree",
        "ekf_position_rmse_m",
        "ground_truth_sha256",
        "leader_goal_distance_m",
        "groups_at_end",
    ] {
        assert!(
            json.get(key).is_some(),
            "summary.json lacks `{key}`: {json}"
        );
    }
    assert_eq!(s.mode, "sim");
    assert_eq!(s.ticks, 60);
    assert_eq!(s.agent_ids, [1, 2, 3, 4, 5]);
    assert_eq!(s.misbehaving, [1]);
    assert_eq!(s.trust_final.len(), 5);
    assert_eq!(s.ground_truth_sha256.len(), 64);
    for key in [
        "peer_sent",
        "peer_received",
        "dropped_unsolicited",
        "rejected_invalid",
    ] {
        assert!(json["messages"][key].is_u64(), "messages.{key}");
    }
    assert!(s.messages.peer_sent > 0, "agents talk");
    // Five robots near each other, the leader holding formation.
    assert_eq!(s.groups_at_end, 1);
    assert_eq!(s.leader_goal_distance_m, None);
}

#[test]
fn human_summary_names_the_results() {
    let dir = Scratch::new("human-summary");
    let o = swarm(&[
        "sim",
        "--duration",
        "2",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("honest collisions"), "{text}");
    assert!(text.contains("summary.json"), "{text}");
}

#[test]
fn same_seed_same_ground_truth_different_seed_different() {
    let dirs: Vec<Scratch> = (0..3)
        .map(|i| Scratch::new(&format!("determinism-{i}")))
        .collect();
    let seeds = ["7", "7", "8"];
    let hashes: Vec<String> = dirs
        .iter()
        .zip(seeds)
        .map(|(d, seed)| {
            let o = swarm(&[
                "sim",
                "--duration",
                "4",
                "--seed",
                seed,
                "--quiet",
                "--out",
                d.path().to_str().unwrap(),
            ]);
            assert!(o.status.success(), "{}", stderr(&o));
            summary(d.path()).ground_truth_sha256
        })
        .collect();
    assert_eq!(hashes[0], hashes[1], "same scenario and seed, same bits");
    assert_ne!(hashes[0], hashes[2], "another seed, other noise");
}

#[test]
fn agents_flag_builds_a_grid_of_honest_robots() {
    let dir = Scratch::new("agents-grid");
    let o = swarm(&[
        "sim",
        "--agents",
        "7",
        "--duration",
        "1",
        "--quiet",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(dir.path());
    assert_eq!(s.agent_ids, [1, 2, 3, 4, 5, 6, 7]);
    assert_eq!(s.misbehaving, Vec::<u32>::new());
}

fn assert_fails_with(args: &[&str], needle: &str) {
    let o = swarm(args);
    assert!(!o.status.success(), "{args:?} should fail");
    let e = stderr(&o);
    assert!(
        e.contains(needle),
        "{args:?}: stderr should mention `{needle}`, got: {e}"
    );
}

#[test]
fn bad_input_is_a_clear_error_and_a_nonzero_exit() {
    let dir = Scratch::new("bad-input");
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    assert_fails_with(
        &["sim", "--scenario", "/nonexistent/s.toml", "--out", out],
        "/nonexistent/s.toml",
    );
    assert_fails_with(
        &["sim", "--agents", "0", "--out", out],
        "at least one robot",
    );
    assert_fails_with(&["sim", "--duration", "-3", "--out", out], "--duration");

    let bad_toml = dir.join("bad.toml");
    std::fs::write(&bad_toml, "dt = 0.05\nduration = = 3\n").unwrap();
    assert_fails_with(
        &[
            "sim",
            "--scenario",
            bad_toml.to_str().unwrap(),
            "--out",
            out,
        ],
        "bad.toml:2",
    );

    let bad_type = dir.join("type.toml");
    std::fs::write(
        &bad_type,
        "[[robots]]\nid = 1\ntype = \"tank\"\nstart = [0.5, 0.5, 0.0]\n",
    )
    .unwrap();
    assert_fails_with(
        &[
            "sim",
            "--scenario",
            bad_type.to_str().unwrap(),
            "--out",
            out,
        ],
        "type.toml:3",
    );

    let unknown_key = dir.join("key.toml");
    std::fs::write(
        &unknown_key,
        "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n[params]\nlamda1 = 0.1\n",
    )
    .unwrap();
    assert_fails_with(
        &[
            "sim",
            "--scenario",
            unknown_key.to_str().unwrap(),
            "--out",
            out,
        ],
        "lamda1",
    );

    let negative = dir.join("neg.toml");
    std::fs::write(
        &negative,
        "duration = -5.0\n[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n",
    )
    .unwrap();
    assert_fails_with(
        &[
            "sim",
            "--scenario",
            negative.to_str().unwrap(),
            "--out",
            out,
        ],
        "neg.toml:1: `duration`",
    );
    assert!(
        !dir.join("out").join("summary.json").exists(),
        "no results from a failed start"
    );
}

#[test]
fn shipped_scenario_file_is_the_builtin_default() {
    let root =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/thesis-fig56.toml");
    let dirs = [
        Scratch::new("file-default"),
        Scratch::new("builtin-default"),
    ];
    let file = swarm(&[
        "sim",
        "--scenario",
        root.to_str().unwrap(),
        "--duration",
        "2",
        "--quiet",
        "--out",
        dirs[0].path().to_str().unwrap(),
    ]);
    let builtin = swarm(&[
        "sim",
        "--duration",
        "2",
        "--quiet",
        "--out",
        dirs[1].path().to_str().unwrap(),
    ]);
    assert!(
        file.status.success() && builtin.status.success(),
        "{}{}",
        stderr(&file),
        stderr(&builtin)
    );
    assert_eq!(
        summary(dirs[0].path()).ground_truth_sha256,
        summary(dirs[1].path()).ground_truth_sha256
    );
}
