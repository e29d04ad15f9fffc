//! Bad input and a hostile local setup against the real `swarm` binary:
//! each is refused before a process starts or a file is touched.

use std::os::unix::fs::PermissionsExt;
use std::process::Command;
use swarm_tests::{Scratch, assert_nothing_left, binary, unique_run_id};

fn run_swarm(runs: &std::path::Path, args: &[&str]) -> (bool, String) {
    let o = Command::new(binary("swarm"))
        .args(args)
        .env("SWARM_RUNS_DIR", runs)
        .output()
        .expect("start swarm");
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn a_registry_directory_others_can_write_is_refused() {
    let scratch = Scratch::new("hd-reg");
    let runs = scratch.join("runs");
    std::fs::create_dir(&runs).unwrap();
    std::fs::set_permissions(&runs, std::fs::Permissions::from_mode(0o777)).unwrap();
    let run_id = unique_run_id("hdreg");
    let out = scratch.join("out");
    let (ok, err) = run_swarm(
        &runs,
        &[
            "run",
            "--quiet",
            "--agents",
            "2",
            "--duration",
            "1",
            "--run-id",
            &run_id,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(!ok);
    assert!(err.contains("not safe to use as the run registry"), "{err}");
    assert!(!out.exists(), "nothing was written");
    let (ok, err) = run_swarm(&runs, &["ps"]);
    assert!(!ok && err.contains("0777"), "{err}");
    let (ok, err) = run_swarm(&runs, &["ctl", &run_id, "stop"]);
    assert!(!ok && err.contains("not safe"), "{err}");
    assert_nothing_left(&run_id);
}

#[test]
fn an_out_directory_holding_another_runs_results_is_refused_and_kept() {
    let scratch = Scratch::new("hd-out");
    let runs = scratch.join("runs");
    let out = scratch.join("out");
    std::fs::create_dir_all(out.join("checkpoints")).unwrap();
    std::fs::write(out.join("summary.json"), "{\"precious\": true}").unwrap();
    std::fs::write(out.join("checkpoints/notes.txt"), "mine").unwrap();
    let run_id = unique_run_id("hdout");
    for force in [false, true] {
        let mut args = vec![
            "run",
            "--quiet",
            "--agents",
            "2",
            "--duration",
            "1",
            "--run-id",
            &run_id,
            "--out",
            out.to_str().unwrap(),
        ];
        if force {
            args.push("--force");
        }
        let (ok, err) = run_swarm(&runs, &args);
        assert!(!ok, "force {force}");
        assert!(
            err.contains("--out") || err.contains("which no run writes"),
            "{err}"
        );
        assert_eq!(
            std::fs::read_to_string(out.join("summary.json")).unwrap(),
            "{\"precious\": true}"
        );
        assert_eq!(
            std::fs::read_to_string(out.join("checkpoints/notes.txt")).unwrap(),
            "mine"
        );
    }
    let (ok, err) = run_swarm(
        &runs,
        &[
            "sim",
            "--quiet",
            "--agents",
            "2",
            "--duration",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(!ok && err.contains("--force"), "{err}");
    assert_nothing_left(&run_id);
}

#[test]
fn nonsense_flags_are_refused_with_the_reason() {
    let scratch = Scratch::new("hd-flags");
    let runs = scratch.join("runs");
    let cases: [(&[&str], &str); 4] = [
        (&["sim", "--duration", "0.01"], "0 ticks"),
        (&["sim", "--duration", "1e9"], "at most"),
        (
            &["sim", "--duration", "2", "--kill", "1@1.99"],
            "never happen",
        ),
        (
            &["run", "--run-id=-x", "--duration", "1"],
            "read it as a flag",
        ),
    ];
    for (args, needle) in cases {
        let (ok, err) = run_swarm(&runs, args);
        assert!(!ok, "{args:?}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    let fifo = scratch.join("scenario.toml");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo in our scratch directory.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let (ok, err) = run_swarm(&runs, &["sim", "--scenario", fifo.to_str().unwrap()]);
    assert!(!ok && err.contains("not a regular file"), "{err}");
}
