//! Running swarms, for `swarm ps` and `swarm ctl`: each `swarm run`
//! registers itself as `RUN_ID.json` (its pid and that process's start time,
//! mode, agents, output directory) in a directory private to the user, and
//! removes the entry when it ends. An entry whose launcher is gone (a
//! launcher that was SIGKILLed, or a pid since reused by another process) is
//! stale and pruned.
//!
//! The directory is `$SWARM_RUNS_DIR` (tests), else `$XDG_RUNTIME_DIR/swarm`,
//! else `/tmp/swarm-runs-UID`. Whoever owns it can forge entries and ctl
//! sockets, so it is used only when it is a real directory (not a symlink)
//! owned by this user with no access for group or others, and refused
//! otherwise. Entries are created exclusively, never through a symlink, and
//! under a lock, so a run id cannot be claimed twice.

use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};

/// The registry directory, before it is checked (see [`Registry::open`]).
pub fn dir() -> PathBuf {
    if let Some(d) = std::env::var_os("SWARM_RUNS_DIR") {
        return PathBuf::from(d);
    }
    match std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        Some(d) => PathBuf::from(d).join("swarm"),
        // SAFETY: geteuid has no preconditions and cannot fail.
        None => PathBuf::from(format!("/tmp/swarm-runs-{}", unsafe { libc::geteuid() })),
    }
}

/// Longest registry file this launcher reads (a real entry is ~200 bytes).
const MAX_ENTRY_BYTES: u64 = 64 * 1024;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub run_id: String,
    /// The launcher's pid.
    pub pid: u32,
    /// When that pid's process started (clock ticks after boot, field 22 of
    /// `/proc/PID/stat`): tells a reused pid from the launcher.
    #[serde(default)]
    pub pid_start: u64,
    pub mode: String,
    pub agents: usize,
    pub out: PathBuf,
    /// Seconds since the Unix epoch.
    pub started: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    #[error(
        "{path} is not safe to use as the run registry: {why}. Anyone who controls it can \
         forge runs and answer `swarm ctl` in their place; remove it, or point \
         SWARM_RUNS_DIR at a directory of your own with mode 0700"
    )]
    Unsafe { path: PathBuf, why: String },
    #[error(
        "run id `{run_id}` is already running (launcher pid {pid}, output {out}): \
         choose another --run-id"
    )]
    AlreadyRunning {
        run_id: String,
        pid: u32,
        out: PathBuf,
    },
    #[error("run registry {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RegistryError + '_ {
    move |source| RegistryError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A checked registry directory.
#[derive(Clone, Debug)]
pub struct Registry {
    dir: PathBuf,
}

/// A registration that removes itself when dropped.
pub struct Registration(PathBuf);

impl Drop for Registration {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// An exclusive `flock` on the registry's lock file, released when dropped
/// (also if the holder is killed: the kernel drops the lock with the fd).
struct Lock(#[allow(dead_code)] File);

impl Registry {
    /// The registry at [`dir`].
    pub fn open_default() -> Result<Self, RegistryError> {
        Self::open(&dir(), true)
    }

    /// The registry at [`dir`] if it exists (checked), None if it does not:
    /// for readers, which have nothing to list then.
    pub fn open_existing() -> Result<Option<Self>, RegistryError> {
        match Self::open(&dir(), false) {
            Ok(r) => Ok(Some(r)),
            Err(RegistryError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::NotFound =>
            {
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// Checks `dir` (creating it 0700 when missing and `create`): a
    /// directory, not a symlink, owned by this user, without group or other
    /// permissions.
    pub fn open(dir: &Path, create: bool) -> Result<Self, RegistryError> {
        if create {
            match std::fs::DirBuilder::new().mode(0o700).create(dir) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(io(dir)(e)),
            }
        }
        let meta = std::fs::symlink_metadata(dir).map_err(io(dir))?;
        let unsafe_because = |why: String| RegistryError::Unsafe {
            path: dir.to_path_buf(),
            why,
        };
        if meta.file_type().is_symlink() {
            return Err(unsafe_because("it is a symbolic link".into()));
        }
        if !meta.is_dir() {
            return Err(unsafe_because("it is not a directory".into()));
        }
        // SAFETY: geteuid has no preconditions and cannot fail.
        let me = unsafe { libc::geteuid() };
        if meta.uid() != me {
            return Err(unsafe_because(format!(
                "it belongs to uid {}, not to you (uid {me})",
                meta.uid()
            )));
        }
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(unsafe_because(format!(
                "its mode is {mode:04o}: group or others have access (it must be 0700)"
            )));
        }
        Ok(Self {
            dir: dir.to_path_buf(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.dir
    }

    fn entry_path(&self, run_id: &str) -> PathBuf {
        self.dir.join(format!("{run_id}.json"))
    }

    /// Where run `run_id`'s ctl socket lives.
    pub fn socket_path(&self, run_id: &str) -> PathBuf {
        self.dir.join(format!("{run_id}.sock"))
    }

    fn lock(&self) -> Result<Lock, RegistryError> {
        let path = self.dir.join(".lock");
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(io(&path))?;
        // SAFETY: flock on an fd we own; it blocks until the lock is free.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX) } != 0 {
            return Err(io(&path)(std::io::Error::last_os_error()));
        }
        Ok(Lock(file))
    }

    /// Registers `entry`, unless its run id is held by a live launcher.
    /// Check and claim happen under one lock, so of launchers starting with
    /// the same id at once exactly one gets through.
    pub fn register(&self, entry: &Entry) -> Result<Registration, RegistryError> {
        let _lock = self.lock()?;
        let path = self.entry_path(&entry.run_id);
        if let Some(other) = read_entry(&path).filter(is_alive) {
            return Err(RegistryError::AlreadyRunning {
                run_id: other.run_id,
                pid: other.pid,
                out: other.out,
            });
        }
        // Stale, unreadable or not a regular file: whatever is there is not a
        // live run (remove_file does not follow a symlink).
        match std::fs::remove_file(&path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io(&path)(e)),
        }
        let mut file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&path)
            .map_err(io(&path))?;
        let text = serde_json::to_vec_pretty(entry).expect("entries always serialise");
        file.write_all(&text).map_err(io(&path))?;
        Ok(Registration(path))
    }

    /// The swarms running now, oldest first; stale entries are removed.
    pub fn running(&self) -> Vec<Entry> {
        let Ok(_lock) = self.lock() else {
            return Vec::new();
        };
        let mut entries: Vec<Entry> = std::fs::read_dir(&self.dir)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
            .filter_map(|e| {
                let entry = read_entry(&e.path())?;
                if is_alive(&entry) {
                    Some(entry)
                } else {
                    let _ = std::fs::remove_file(e.path());
                    let _ = std::fs::remove_file(e.path().with_extension("sock"));
                    None
                }
            })
            .collect();
        entries.sort_by(|a, b| (a.started, &a.run_id).cmp(&(b.started, &b.run_id)));
        entries
    }
}

/// The entry at `path` if it is a regular file (not followed through a
/// symlink), small, and names the run its file name says.
fn read_entry(path: &Path) -> Option<Entry> {
    use std::io::Read;
    let file = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
        .open(path)
        .ok()?;
    if !file.metadata().ok()?.is_file() {
        return None;
    }
    let mut text = Vec::new();
    file.take(MAX_ENTRY_BYTES).read_to_end(&mut text).ok()?;
    let entry: Entry = serde_json::from_slice(&text).ok()?;
    let named = path.file_stem().and_then(|s| s.to_str());
    (named == Some(entry.run_id.as_str())).then_some(entry)
}

/// When process `pid` started (clock ticks after boot), if it exists.
pub fn process_start_time(pid: u32) -> Option<u64> {
    start_time_from_stat(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)
}

fn start_time_from_stat(stat: &str) -> Option<u64> {
    // The command name (field 2) is in parentheses and may hold spaces and
    // parentheses itself: the fields after it start after the last ')'.
    let rest = &stat[stat.rfind(')')? + 1..];
    // Fields 3.. follow; starttime is field 22.
    rest.split_whitespace().nth(22 - 3)?.parse().ok()
}

/// The entry's launcher is still the process that registered it: only
/// looks (the process is never signalled).
fn is_alive(entry: &Entry) -> bool {
    process_start_time(entry.pid) == Some(entry.pid_start)
}

/// An entry for this process, started now.
pub fn entry_for_this_process(run_id: &str, mode: &str, agents: usize, out: &Path) -> Entry {
    let pid = std::process::id();
    Entry {
        run_id: run_id.to_string(),
        pid,
        pid_start: process_start_time(pid).unwrap_or(0),
        mode: mode.to_string(),
        agents,
        out: out.to_path_buf(),
        started: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::symlink;

    fn scratch(name: &str) -> PathBuf {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let d = std::env::temp_dir().join(format!(
            "swarm-registry-{name}-{}-{nanos}",
            std::process::id()
        ));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    struct Cleanup(PathBuf);
    impl Drop for Cleanup {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn entry(id: &str) -> Entry {
        entry_for_this_process(id, "lockstep", 3, Path::new("runs/x"))
    }

    #[test]
    fn a_missing_directory_is_created_private() {
        let s = scratch("create");
        let _c = Cleanup(s.clone());
        let reg = Registry::open(&s.join("runs"), true).unwrap();
        let mode = std::fs::metadata(reg.path()).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
    }

    #[test]
    fn a_directory_open_to_others_is_refused() {
        let s = scratch("mode");
        let _c = Cleanup(s.clone());
        let d = s.join("runs");
        std::fs::create_dir(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o1777)).unwrap();
        let e = Registry::open(&d, true).unwrap_err();
        assert!(matches!(e, RegistryError::Unsafe { .. }), "{e}");
        assert!(e.to_string().contains("1777"), "{e}");
    }

    #[test]
    fn a_directory_of_another_user_is_refused() {
        let s = scratch("owner");
        let _c = Cleanup(s.clone());
        let d = s.join("runs");
        std::fs::DirBuilder::new().mode(0o700).create(&d).unwrap();
        // SAFETY: geteuid has no preconditions.
        let me = unsafe { libc::geteuid() };
        let other = if me == 65534 { 65533 } else { 65534 };
        let c = std::ffi::CString::new(d.to_str().unwrap()).unwrap();
        // SAFETY: chown on a path we created; it fails unless we are root.
        if unsafe { libc::chown(c.as_ptr(), other, other) } != 0 {
            eprintln!("skipped: changing a directory's owner needs root");
            return;
        }
        let e = Registry::open(&d, true).unwrap_err();
        assert!(e.to_string().contains(&format!("uid {other}")), "{e}");
    }

    #[test]
    fn a_symlinked_directory_is_refused() {
        let s = scratch("dirlink");
        let _c = Cleanup(s.clone());
        let real = s.join("real");
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&real)
            .unwrap();
        symlink(&real, s.join("runs")).unwrap();
        let e = Registry::open(&s.join("runs"), true).unwrap_err();
        assert!(e.to_string().contains("symbolic link"), "{e}");
    }

    #[test]
    fn registering_never_writes_through_a_planted_symlink() {
        let s = scratch("symlink");
        let _c = Cleanup(s.clone());
        let reg = Registry::open(&s.join("runs"), true).unwrap();
        let victim = s.join("victim");
        std::fs::write(&victim, "precious").unwrap();
        symlink(&victim, reg.path().join("r1.json")).unwrap();
        symlink(&victim, reg.path().join("r1.json.tmp")).unwrap();
        let registration = reg.register(&entry("r1")).unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        let meta = std::fs::symlink_metadata(reg.path().join("r1.json")).unwrap();
        assert!(meta.is_file());
        assert_eq!(meta.permissions().mode() & 0o777, 0o600);
        assert_eq!(reg.running(), vec![entry("r1")]);
        drop(registration);
        assert!(reg.running().is_empty());
    }

    #[test]
    fn a_run_id_is_claimed_once_even_by_simultaneous_starts() {
        let s = scratch("race");
        let _c = Cleanup(s.clone());
        let reg = Registry::open(&s.join("runs"), true).unwrap();
        for round in 0..20 {
            let id = format!("race-{round}");
            let barrier = std::sync::Barrier::new(8);
            let wins: Vec<Registration> = std::thread::scope(|scope| {
                let handles: Vec<_> = (0..8)
                    .map(|_| {
                        scope.spawn(|| {
                            barrier.wait();
                            reg.register(&entry(&id))
                        })
                    })
                    .collect();
                let results: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
                for r in &results {
                    if let Err(e) = r {
                        assert!(matches!(e, RegistryError::AlreadyRunning { .. }), "{e}");
                    }
                }
                results.into_iter().flatten().collect()
            });
            assert_eq!(wins.len(), 1, "round {round}: one start wins");
        }
    }

    #[test]
    fn a_reused_pid_is_not_a_live_launcher() {
        let s = scratch("reuse");
        let _c = Cleanup(s.clone());
        let reg = Registry::open(&s.join("runs"), true).unwrap();
        // Our own pid, but a start time that is not ours: another process
        // that once had this pid.
        let mut stale = entry("reused");
        stale.pid_start += 1;
        let text = serde_json::to_string(&stale).unwrap();
        std::fs::write(reg.path().join("reused.json"), text).unwrap();
        assert!(reg.running().is_empty(), "pruned as stale");
        assert!(!reg.path().join("reused.json").exists());
        let _r = reg.register(&entry("reused")).unwrap();
        assert_eq!(reg.running(), vec![entry("reused")]);
    }

    #[test]
    fn start_time_survives_names_with_spaces_and_parentheses() {
        let stat = "42 (a) b (c) S 1 42 42 0 -1 4194560 1 0 0 0 0 0 0 0 20 0 1 0 123456 0 0";
        assert_eq!(start_time_from_stat(stat), Some(123456));
        assert!(process_start_time(std::process::id()).is_some());
        assert_eq!(process_start_time(u32::MAX), None);
    }

    #[test]
    fn an_entry_under_another_name_is_ignored() {
        let s = scratch("rename");
        let _c = Cleanup(s.clone());
        let reg = Registry::open(&s.join("runs"), true).unwrap();
        let text = serde_json::to_string(&entry("real")).unwrap();
        std::fs::write(reg.path().join("fake.json"), text).unwrap();
        assert!(reg.running().is_empty());
    }
}
