//! The run id and the per-run iceoryx2 [`Config`].
//!
//! Isolation between runs rests on two things: every service name starts with
//! `swarm/{run_id}/` (see [`crate::names`]), and every file iceoryx2 creates
//! lives under a per-run `global.prefix` (in `/dev/shm`) and a per-run root
//! path (under `/dev/shm/iox2/`). The second makes "delete everything this
//! run left behind" ([`crate::health::remove_run_files`]) a plain directory
//! and prefix removal that cannot touch another run.
//!
//! iceoryx2 puts each event listener's Unix datagram socket at
//! `{root}/{prefix}{listener id}.event`, and `sun_path` holds at most 108
//! bytes. With a 39-digit listener id and a 40-character run id spelt out
//! twice the path would be ~150 bytes and every listener creation fails
//! (`SocketNameTooLong`). So the on-disk tag is short: at most 8 characters
//! of the run id for people reading `/dev/shm`, plus a 48-bit hash of the
//! whole id for uniqueness (`{head}-{hash:012x}`), which keeps the longest
//! socket path at 103 bytes.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::Once;
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// Longest accepted run id.
pub const RUN_ID_MAX_LEN: usize = 40;

/// Where every run's iceoryx2 root directory is created: on the tmpfs of
/// `/dev/shm` rather than iceoryx2's default `/tmp/iceoryx2`, because
/// iceoryx2 creates and syncs several files there for every port. On the
/// ext4 disk of these machines, opening an inbox publisher took 6–13 ms
/// while 20 agents started (0.6–2.7 ms on tmpfs), and a 20-agent lockstep
/// run ticked about a third slower. As short as `/tmp/iceoryx2`, for the
/// socket paths below.
pub const RUNS_ROOT: &str = "/dev/shm/iox2";

/// Where POSIX shared memory objects appear on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// How many characters of the run id appear in file names.
const TAG_HEAD_LEN: usize = 8;

/// The environment variable that names this host's iceoryx2 domain (see
/// [`RunId::domain`]). Unset: the default domain, as before domains existed.
pub const DOMAIN_ENV: &str = "SWARM_IPC_DOMAIN";

/// Longest accepted domain name.
pub const DOMAIN_MAX_LEN: usize = 16;

/// A validated run id: 1 to 40 ASCII alphanumerics, `-` or `_`.
///
/// These characters are safe in service names, file names and shell
/// commands, so the id can be used everywhere without escaping.
///
/// A run id also carries the iceoryx2 *domain* of the process that holds it:
/// the processes of one run on one host share a domain, and a `swarm-bridge`
/// joins two domains (two hosts, or two network namespaces of one host,
/// which still share `/dev/shm`). The domain changes where the run's files
/// live ([`Self::file_tag`]), never the service names.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RunId {
    id: String,
    domain: Option<String>,
}

/// Why a string is not a valid [`RunId`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RunIdError {
    #[error(
        "invalid run id: it is empty (use 1 to {RUN_ID_MAX_LEN} characters from A-Z a-z 0-9 - _)"
    )]
    Empty,
    #[error(
        "invalid run id {id:?}: {len} characters, at most {RUN_ID_MAX_LEN} are allowed \
         (iceoryx2 socket paths are limited to 108 bytes)"
    )]
    TooLong { id: String, len: usize },
    #[error(
        "invalid run id {id:?}: character {ch:?} at byte {index} is not allowed \
         (use only A-Z a-z 0-9 - _)"
    )]
    InvalidChar { id: String, ch: char, index: usize },
    #[error(
        "invalid run id {id:?}: it starts with `-`, so the processes it is passed to \
         would read it as a flag (start it with a letter, digit or `_`)"
    )]
    LeadingDash { id: String },
    #[error(
        "invalid iceoryx2 domain {domain:?} (from {DOMAIN_ENV}): use 1 to {DOMAIN_MAX_LEN} \
         characters from A-Z a-z 0-9 - _"
    )]
    InvalidDomain { domain: String },
}

/// Whether `domain` is a valid domain name.
pub fn valid_domain(domain: &str) -> bool {
    !domain.is_empty()
        && domain.len() <= DOMAIN_MAX_LEN
        && domain
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

impl RunId {
    /// Validates `id`; the domain is [`DOMAIN_ENV`]'s (none if unset), so
    /// every process started with that variable joins its host's domain.
    pub fn new(id: impl Into<String>) -> Result<Self, RunIdError> {
        let run = Self::without_domain(id)?;
        match std::env::var(DOMAIN_ENV) {
            Ok(d) if !d.is_empty() => run.in_domain(&d),
            _ => Ok(run),
        }
    }

    /// The same run in the iceoryx2 domain `domain`.
    pub fn in_domain(self, domain: &str) -> Result<Self, RunIdError> {
        if !valid_domain(domain) {
            return Err(RunIdError::InvalidDomain {
                domain: domain.to_string(),
            });
        }
        Ok(Self {
            domain: Some(domain.to_string()),
            ..self
        })
    }

    /// The same run in the default domain.
    pub fn in_default_domain(self) -> Self {
        Self {
            domain: None,
            ..self
        }
    }

    /// This run's iceoryx2 domain; `None` is the default one.
    pub fn domain(&self) -> Option<&str> {
        self.domain.as_deref()
    }

    fn without_domain(id: impl Into<String>) -> Result<Self, RunIdError> {
        let id = id.into();
        if id.is_empty() {
            return Err(RunIdError::Empty);
        }
        if let Some((index, ch)) = id
            .char_indices()
            .find(|&(_, c)| !(c.is_ascii_alphanumeric() || c == '-' || c == '_'))
        {
            return Err(RunIdError::InvalidChar { id, ch, index });
        }
        if id.starts_with('-') {
            return Err(RunIdError::LeadingDash { id });
        }
        if id.len() > RUN_ID_MAX_LEN {
            let len = id.len();
            return Err(RunIdError::TooLong { id, len });
        }
        Ok(Self { id, domain: None })
    }

    /// A run id that no other run on this machine has: `{label}-{pid}-{n}-{t}`
    /// with the process id, a per-process counter and the clock's low bits.
    /// Invalid characters in `label` become `-` and it is cut to 16 characters,
    /// so this never fails. Meant for tests and ad-hoc runs.
    pub fn unique(label: &str) -> Self {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let label: String = label
            .chars()
            .take(16)
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        let label = if label.is_empty() || label.starts_with('-') {
            format!("run{label}")
        } else {
            label
        };
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        let id = format!("{label}-{}-{n}-{t:x}", std::process::id());
        let id: String = id.chars().take(RUN_ID_MAX_LEN).collect();
        Self::new(id).expect("sanitised label, digits and '-' form a valid run id")
    }

    pub fn as_str(&self) -> &str {
        &self.id
    }

    /// The short, unique name used on disk: `{head}-{hash:012x}`. In a
    /// domain other than the default, the hash covers the domain too, so
    /// the two sides of a bridge on one machine have separate files (and
    /// the length, which the socket paths depend on, is the same).
    pub fn file_tag(&self) -> String {
        let head: String = self.id.chars().take(TAG_HEAD_LEN).collect();
        let hash = match &self.domain {
            None => fnv1a_48(self.id.as_bytes()),
            Some(d) => fnv1a_48(format!("{}\0{d}", self.id).as_bytes()),
        };
        format!("{head}-{hash:012x}")
    }

    /// The iceoryx2 `global.prefix` of this run: every `/dev/shm` object of
    /// the run starts with it.
    pub fn shm_prefix(&self) -> String {
        format!("{}_", self.file_tag())
    }

    /// The iceoryx2 root path of this run (nodes, services, event sockets).
    pub fn root_path(&self) -> PathBuf {
        PathBuf::from(RUNS_ROOT).join(self.file_tag())
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.id)
    }
}

impl FromStr for RunId {
    type Err = RunIdError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

/// FNV-1a, folded to 48 bits: stable across Rust releases and processes
/// (unlike `DefaultHasher`), which is what a name on disk needs.
fn fnv1a_48(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    (h ^ (h >> 48)) & 0xffff_ffff_ffff
}

/// How long opening a service that another process is creating may take.
pub const SERVICE_CREATION_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(20);

/// Sets iceoryx2's log level once per process: `Warn`, or whatever
/// `IOX2_LOG_LEVEL` says (handy when debugging a failing open).
pub fn init_iceoryx_logging() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| set_log_level_from_env_or(LogLevel::Warn));
}

/// The iceoryx2 configuration every process of `run` uses. One function for
/// all binaries, because processes that disagree on prefix or root simply do
/// not see each other.
///
/// - per-run `global.prefix` and root path (isolation, safe file removal);
/// - `cleanup_dead_nodes_on_open = false`: the default scans every node on
///   every service open, which made an N = 100 start 4.6x slower; dead nodes
///   are cleaned by [`crate::health::cleanup_dead_nodes`] (the launcher
///   after a kill it carries out, the world before it creates its ports,
///   and a restarted agent, localizer or bridge whose single-writer slot a
///   dead node still holds);
/// - `node.cleanup_dead_nodes_on_creation = false` (default true): every
///   new node read all of the run's nodes, each a few files and a TOML
///   parse, so starting N processes cost O(N²); with 200 agents on 2 cores
///   that was about 5 of the 13 s of the start-up;
/// - `creation_timeout` [`SERVICE_CREATION_TIMEOUT`] (default 1 s): how long
///   opening a service another process is still creating may take; on an
///   overloaded machine (200 agents on 2 cores) creation took longer, and an
///   agent failed the start with `DoesNotExist`;
/// - `node.cleanup_dead_nodes_on_destruction = false` (default true): every
///   process cleaned up every dead node of the run as it exited; with the
///   200 agents of an overloaded run killed as hung, the world took minutes
///   to exit after its summary (each dead port lists all of `/dev/shm`).
///   The launcher cleans dead nodes during the run and removes the run's
///   files at its end;
/// - `subscriber_expired_connection_buffer = 4` (default 128): each slot
///   costs memory in every subscriber, and a departed publisher's unread
///   samples are worth little here;
/// - the log level is set ([`init_iceoryx_logging`]); passing this config to
///   every `NodeBuilder` is what keeps iceoryx2 from looking for a config
///   file and warning "No config file was loaded" on every start.
pub fn iceoryx_config(run: &RunId) -> Config {
    init_iceoryx_logging();
    let mut config = Config::default();
    // The tag is ASCII alphanumerics, '-' and '_' and at most 21 bytes, so
    // both conversions always succeed.
    config.global.prefix =
        FileName::new(run.shm_prefix().as_bytes()).expect("run tag is a valid file name");
    let root = format!("{RUNS_ROOT}/{}/", run.file_tag());
    config
        .global
        .set_root_path(&Path::new(root.as_bytes()).expect("run root is a valid path"));
    config.global.service.cleanup_dead_nodes_on_open = false;
    config.global.creation_timeout = SERVICE_CREATION_TIMEOUT;
    config.global.node.cleanup_dead_nodes_on_destruction = false;
    config.global.node.cleanup_dead_nodes_on_creation = false;
    config
        .defaults
        .publish_subscribe
        .subscriber_expired_connection_buffer = 4;
    config
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_the_allowed_alphabet() {
        assert!(RunId::new("Run_01-abc").is_ok());
        assert!(RunId::new("a".repeat(40)).is_ok());
    }

    #[test]
    fn rejects_bad_ids_with_a_clear_message() {
        assert_eq!(RunId::new(""), Err(RunIdError::Empty));
        let e = RunId::new("a".repeat(41)).unwrap_err();
        assert!(e.to_string().contains("41 characters"), "{e}");
        let e = RunId::new("a/b").unwrap_err();
        assert!(e.to_string().contains("'/'"), "{e}");
        assert!(RunId::new("é").is_err());
        assert!(RunId::new("a b").is_err());
        // The children take `--run-id ID`: `--help` would be read as a flag.
        let e = RunId::new("--help").unwrap_err();
        assert!(matches!(e, RunIdError::LeadingDash { .. }), "{e}");
        assert!(RunId::new("-x").is_err());
        assert!(RunId::unique("-label").as_str().starts_with("run-label"));
    }

    #[test]
    fn unique_ids_are_valid_and_distinct() {
        let a = RunId::unique("some label with spaces and more than sixteen");
        let b = RunId::unique("some label with spaces and more than sixteen");
        assert_ne!(a, b);
        assert!(a.as_str().len() <= RUN_ID_MAX_LEN);
    }

    #[test]
    fn a_domain_moves_the_files_but_not_the_name() {
        let plain = RunId::without_domain("r1").unwrap();
        let a = plain.clone().in_domain("hostA").unwrap();
        let b = plain.clone().in_domain("hostB").unwrap();
        assert_eq!(a.to_string(), "r1");
        assert_eq!(a.as_str(), b.as_str());
        let tags = [plain.file_tag(), a.file_tag(), b.file_tag()];
        assert_ne!(tags[0], tags[1]);
        assert_ne!(tags[1], tags[2]);
        assert!(tags.iter().all(|t| t.len() == tags[0].len()));
        assert_ne!(a.root_path(), b.root_path());
        assert_ne!(a.shm_prefix(), b.shm_prefix());
        // The default domain's tag is what it was before domains existed.
        assert_eq!(tags[0], format!("r1-{:012x}", fnv1a_48(b"r1")));
        assert_eq!(a.in_default_domain().file_tag(), tags[0]);
        assert!(plain.clone().in_domain("").is_err());
        assert!(plain.clone().in_domain("a/b").is_err());
        assert!(plain.in_domain(&"x".repeat(17)).is_err());
    }

    #[test]
    fn file_tag_is_short_and_distinguishes_ids_with_equal_heads() {
        let a = RunId::new("a".repeat(40)).unwrap();
        let b = RunId::new(format!("{}b", "a".repeat(39))).unwrap();
        assert_ne!(a.file_tag(), b.file_tag());
        assert_eq!(a.file_tag().len(), 8 + 1 + 12);
        // root + "/" + prefix + 39-digit listener id + ".event" < 108
        let socket = format!(
            "{}/{}{}.event",
            a.root_path().display(),
            a.shm_prefix(),
            u128::MAX
        );
        assert!(socket.len() < 108, "{} bytes", socket.len());
    }
}
