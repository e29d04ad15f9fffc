//! The output directory (`--out DIR`) of `swarm sim` and `swarm run`: a run
//! writes only files of its own names there and never deletes what it did
//! not create. A directory that already holds a run's outputs (another run's
//! results, or a run still going) is refused unless `--force`; with
//! `--force` those outputs are replaced, but `checkpoints/` is cleared only
//! if it holds nothing but what a run writes there.

use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// What a run writes in its output directory.
pub const RUN_OUTPUTS: [&str; 7] = [
    "scenario.toml",
    "summary.json",
    "recording.mcap",
    "report",
    "logs",
    "checkpoints",
    // `swarm sim --view`'s (`swarm run` tells `swarm ctl status`).
    "view-url",
];

/// The file whose exclusive creation claims a directory for one run.
pub const SCENARIO_FILE: &str = "scenario.toml";

#[derive(Debug, thiserror::Error)]
pub enum OutError {
    #[error(
        "{dir} already holds the outputs of a run ({found}); choose another --out, \
         or pass --force to replace them"
    )]
    Taken { dir: PathBuf, found: String },
    #[error(
        "{path} holds {what}, which no run writes; it is left alone and the run refused \
         (move it away or choose another --out)"
    )]
    Foreign { path: PathBuf, what: String },
    #[error("{path} is not a directory")]
    NotADirectory { path: PathBuf },
    #[error("output directory {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutError + '_ {
    move |source| OutError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Makes `dir` ready for a run and claims it by creating
/// `dir/scenario.toml` (holding `scenario_text`) exclusively, so of two runs
/// started with the same `--out` at once only one gets it.
pub fn prepare(dir: &Path, force: bool, scenario_text: &str) -> Result<(), OutError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    if !std::fs::metadata(dir).map_err(io(dir))?.is_dir() {
        return Err(OutError::NotADirectory {
            path: dir.to_path_buf(),
        });
    }
    let found: Vec<&str> = RUN_OUTPUTS
        .iter()
        .copied()
        .filter(|name| std::fs::symlink_metadata(dir.join(name)).is_ok())
        .collect();
    if !found.is_empty() {
        if !force {
            return Err(OutError::Taken {
                dir: dir.to_path_buf(),
                found: found.join(", "),
            });
        }
        clear_checked(&dir.join("checkpoints"), &is_checkpoint_file)?;
        let scenario = dir.join(SCENARIO_FILE);
        match std::fs::remove_file(&scenario) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(io(&scenario)(e)),
            _ => {}
        }
    }
    let path = dir.join(SCENARIO_FILE);
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .custom_flags(libc::O_NOFOLLOW)
        .open(&path)
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::AlreadyExists => OutError::Taken {
                dir: dir.to_path_buf(),
                found: format!("{SCENARIO_FILE}, written just now by another run"),
            },
            _ => io(&path)(e),
        })?;
    file.write_all(scenario_text.as_bytes()).map_err(io(&path))
}

/// A checkpoint file's name (`agent-ID.bin`, or its spare `agent-ID.bin.spare`).
fn is_checkpoint_file(name: &str) -> bool {
    name.strip_prefix("agent-")
        .and_then(|rest| rest.split_once(".bin"))
        .is_some_and(|(id, _)| !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()))
}

/// Removes `dir` if everything in it is a regular file or directory whose
/// file names pass `ours`; refuses (removing nothing) otherwise.
fn clear_checked(dir: &Path, ours: &dyn Fn(&str) -> bool) -> Result<(), OutError> {
    let meta = match std::fs::symlink_metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io(dir)(e)),
    };
    check_tree(dir, &meta, ours)?;
    std::fs::remove_dir_all(dir).map_err(io(dir))
}

fn check_tree(
    path: &Path,
    meta: &std::fs::Metadata,
    ours: &dyn Fn(&str) -> bool,
) -> Result<(), OutError> {
    let foreign = |what: &str| OutError::Foreign {
        path: path.to_path_buf(),
        what: what.to_string(),
    };
    if meta.file_type().is_symlink() {
        return Err(foreign("a symbolic link"));
    }
    if meta.is_file() {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        return match ours(name) {
            true => Ok(()),
            false => Err(foreign("a file")),
        };
    }
    if !meta.is_dir() {
        return Err(foreign("a special file"));
    }
    for entry in std::fs::read_dir(path).map_err(io(path))? {
        let entry = entry.map_err(io(path))?;
        let meta = std::fs::symlink_metadata(entry.path()).map_err(io(path))?;
        check_tree(&entry.path(), &meta, ours)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Scratch(PathBuf);
    impl Scratch {
        fn new(name: &str) -> Self {
            let nanos = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos());
            let d = std::env::temp_dir()
                .join(format!("swarm-out-{name}-{}-{nanos}", std::process::id()));
            std::fs::create_dir_all(&d).unwrap();
            Self(d)
        }
    }
    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn a_new_or_unrelated_directory_is_claimed() {
        let s = Scratch::new("new");
        prepare(&s.0.join("a"), false, "x").unwrap();
        assert_eq!(
            std::fs::read_to_string(s.0.join("a/scenario.toml")).unwrap(),
            "x"
        );
        std::fs::write(s.0.join("notes.txt"), "mine").unwrap();
        prepare(&s.0, false, "y").unwrap();
        assert_eq!(
            std::fs::read_to_string(s.0.join("notes.txt")).unwrap(),
            "mine"
        );
    }

    #[test]
    fn another_runs_results_are_refused_without_force() {
        let s = Scratch::new("taken");
        prepare(&s.0, false, "first").unwrap();
        std::fs::write(s.0.join("summary.json"), "{}").unwrap();
        let e = prepare(&s.0, false, "second").unwrap_err();
        assert!(matches!(e, OutError::Taken { .. }), "{e}");
        assert_eq!(
            std::fs::read_to_string(s.0.join("scenario.toml")).unwrap(),
            "first"
        );
        prepare(&s.0, true, "second").unwrap();
        assert_eq!(
            std::fs::read_to_string(s.0.join("scenario.toml")).unwrap(),
            "second"
        );
    }

    #[test]
    fn checkpoints_and_their_spares_are_run_files() {
        for ours in ["agent-3.bin", "agent-3.bin.spare", "agent-1024.bin"] {
            assert!(is_checkpoint_file(ours), "{ours}");
        }
        for theirs in ["agent-.bin", "agent-x.bin", "thesis.tex", "3.bin"] {
            assert!(!is_checkpoint_file(theirs), "{theirs}");
        }
    }

    #[test]
    fn user_files_in_checkpoints_are_never_deleted() {
        let s = Scratch::new("user");
        std::fs::create_dir_all(s.0.join("checkpoints")).unwrap();
        std::fs::write(s.0.join("checkpoints/thesis.tex"), "years of work").unwrap();
        std::fs::write(s.0.join("checkpoints/agent-3.bin"), "cp").unwrap();
        for force in [false, true] {
            assert!(prepare(&s.0, force, "x").is_err(), "force {force}");
            assert!(s.0.join("checkpoints/thesis.tex").exists());
            assert!(s.0.join("checkpoints/agent-3.bin").exists());
        }
        std::fs::remove_file(s.0.join("checkpoints/thesis.tex")).unwrap();
        prepare(&s.0, true, "x").unwrap();
        assert!(!s.0.join("checkpoints").exists(), "only run files: cleared");
    }

    #[test]
    fn a_symlink_inside_is_not_followed_or_removed() {
        let s = Scratch::new("link");
        let elsewhere = s.0.join("elsewhere");
        std::fs::create_dir_all(&elsewhere).unwrap();
        std::fs::write(elsewhere.join("agent-1.bin"), "keep").unwrap();
        let out = s.0.join("out");
        std::fs::create_dir_all(&out).unwrap();
        std::os::unix::fs::symlink(&elsewhere, out.join("checkpoints")).unwrap();
        assert!(prepare(&out, true, "x").is_err());
        assert!(elsewhere.join("agent-1.bin").exists());
    }

    #[test]
    fn checkpoint_names() {
        assert!(is_checkpoint_file("agent-12.bin"));
        assert!(is_checkpoint_file("agent-12.bin.tmp"));
        assert!(!is_checkpoint_file("agent-.bin"));
        assert!(!is_checkpoint_file("agent-1x.bin"));
        assert!(!is_checkpoint_file("notes.bin"));
    }
}
