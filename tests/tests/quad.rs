//! `swarm quad` driven as a user drives it: the real binary, real files.

use launcher::quad::QuadSummary;
use swarm_tests::{Scratch, quad_summary, swarm};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A short piece of the windy square: the first leg's first 4 s.
fn fly(dir: &Scratch, extra: &[&str]) -> QuadSummary {
    let out = dir.path().to_str().unwrap();
    let mut args = vec!["quad", "--duration", "4", "--wind", "5,5", "--out", out];
    args.extend_from_slice(extra);
    let o = swarm(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    quad_summary(dir.path())
}

#[test]
fn a_short_flight_writes_summary_recording_and_plots() {
    let dir = Scratch::new("quad-files");
    let s = fly(&dir, &["--imbalance", "0.1,0.1,0.1", "--seed", "3"]);
    assert!(s.stable);
    assert_eq!(s.flown, 4.0);
    assert_eq!(s.flight.wind, [5.0, 5.0]);
    assert_eq!(s.flight.imbalance.map(|i| i.mass), Some(0.1));
    assert_eq!(s.flight.seed, 3);
    // Tracking within a metre of the reference this early, and learning.
    let (rms, max) = (s.rms_error, s.max_error);
    assert!(rms > 0.0 && rms <= max && max < 1.5, "rms {rms}, max {max}");
    assert!(s.neurons_added > 0);

    let messages = swarm_recording::quad::read_messages(&dir.join("recording.mcap")).unwrap();
    let topics = swarm_recording::quad::topic_counts(&messages);
    // 4 s at 50 Hz, every 5th period recorded.
    assert_eq!(topics.get("/tf"), Some(&40), "{topics:?}");
    assert_eq!(topics.get("/scene"), Some(&40), "{topics:?}");
    for plot in ["trajectory", "pitch", "attitude-actor", "translation-actor"] {
        for ext in ["png", "svg"] {
            let path = dir.join(&format!("report/{plot}.{ext}"));
            assert!(std::fs::metadata(&path).unwrap().len() > 1000, "{path:?}");
        }
    }
}

#[test]
fn the_same_seed_gives_the_same_summary_and_the_pd_learns_nothing() {
    let (a, b, c) = (
        Scratch::new("quad-seed-a"),
        Scratch::new("quad-seed-b"),
        Scratch::new("quad-pd"),
    );
    let first = fly(&a, &["--seed", "7"]);
    let second = fly(&b, &["--seed", "7"]);
    assert_eq!(first, second);
    let messages =
        |d: &Scratch| swarm_recording::quad::read_messages(&d.join("recording.mcap")).unwrap();
    let (first_messages, second_messages) = (messages(&a), messages(&b));
    assert_eq!(first_messages.len(), 80);
    assert!(first_messages == second_messages, "the recordings differ");
    let pd = fly(&c, &["--seed", "7", "--no-adapt"]);
    assert!(!pd.flight.adapt);
    assert_eq!(pd.neurons_added, 0);
    assert_ne!(pd.rms_error, first.rms_error);
    assert!(!c.join("report/translation-actor.png").exists());
}

#[test]
fn a_scenario_file_sets_the_flight_and_flags_override_it() {
    let dir = Scratch::new("quad-scenario");
    let file = dir.join("flight.toml");
    std::fs::write(
        &file,
        "trajectory = \"hover\"\nduration = 2.0\nwind = [1.0, 0.0]\nseed = 5\n",
    )
    .unwrap();
    let out = dir.join("out");
    let o = swarm(&[
        "quad",
        "--scenario",
        file.to_str().unwrap(),
        "--wind",
        "0,2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = quad_summary(&out);
    assert_eq!(s.flight.trajectory, "hover");
    assert_eq!(s.flown, 2.0);
    assert_eq!(s.flight.wind, [0.0, 2.0]);
    assert_eq!(s.flight.seed, 5);

    // The out directory is claimed as `swarm sim` claims it: its
    // scenario.toml holds the settings flown, and a second flight there
    // needs --force.
    let written = out.join("scenario.toml");
    let again = |extra: &[&str]| {
        let mut args = vec!["quad", "--scenario", written.to_str().unwrap(), "--out"];
        args.push(out.to_str().unwrap());
        args.extend_from_slice(extra);
        swarm(&args)
    };
    let refused = again(&[]);
    assert!(!refused.status.success());
    assert!(stderr(&refused).contains("--force"), "{}", stderr(&refused));
    let settings = std::fs::read_to_string(&written).unwrap();
    let copy = dir.join("flown.toml");
    std::fs::write(&copy, settings).unwrap();
    let replayed = swarm(&[
        "quad",
        "--scenario",
        copy.to_str().unwrap(),
        "--force",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(replayed.status.success(), "{}", stderr(&replayed));
    assert_eq!(
        quad_summary(&out),
        s,
        "the recorded settings fly the same flight"
    );
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = Scratch::new("quad-bad");
    let out = dir.path().to_str().unwrap();
    for (args, expected) in [
        (vec!["quad", "--wind", "5", "--out", out], "NORTH,EAST"),
        (
            vec!["quad", "--imbalance", "0.1,0.1", "--out", out],
            "KG,X,Y",
        ),
        (
            vec!["quad", "--wind", "5,abc", "--out", out],
            "not a number",
        ),
        (vec!["quad", "--duration=-3", "--out", out], "duration"),
    ] {
        let o = swarm(&args);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(stderr(&o).contains(expected), "{args:?}: {}", stderr(&o));
    }
    assert!(!dir.join("summary.json").exists());
}
