//! The control channel between the launcher and the world of one run: small
//! files in `OUT/control/`, each written to a temporary name and renamed, so
//! the reader sees a whole file or none.
//!
//! Why files: both sides already share the run directory, a request must
//! survive the moment between two polls, and the world only looks between
//! two ticks, so faults land exactly on a tick boundary (deterministic in
//! lockstep). The traffic is a few messages per run, polled at the tick rate.
//!
//! - `inbox/SEQ` (launcher → world): a [`WorldCommand`] from `swarm ctl` or
//!   the supervisor; the world carries it out before its next tick and
//!   answers in `outbox/SEQ` ("ok: ..." or "error: ...").
//! - `kill-X`, `hung-X`, `restart-X` (world → launcher, X a robot id or
//!   `localizer`): process work only the launcher can do. `restart-X` holds
//!   the tick the new process joins at. The launcher removes the file when
//!   done.
//! - `gone/X` (launcher → world): a process of X ended unasked, so a world
//!   waiting for a restarted X to be ready stops waiting.

use std::fmt;
use std::io;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use swarm_common::AgentId;
use swarm_common::linkfault::LinkOverride;
use swarm_common::results::write_atomically;
use swarm_common::scenario::{MisbehaviourMode, ProcessKind, Target};

/// What the world is asked to do before its next tick.
#[derive(Clone, Debug, PartialEq)]
pub enum WorldCommand {
    Kill(Target),
    Restart(Target),
    Misbehave(AgentId, MisbehaviourMode),
    Honest(AgentId),
    /// Add a live link override (replacing one for the same links).
    Links(LinkOverride),
    /// Drop every live link override: the scenario's links again.
    LinksReset,
    /// End the run now, with results.
    Stop,
}

impl fmt::Display for WorldCommand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WorldCommand::Kill(t) => write!(f, "kill {}", target_key(*t)),
            WorldCommand::Restart(t) => write!(f, "restart {}", target_key(*t)),
            WorldCommand::Misbehave(id, m) => write!(f, "misbehave {id} {m}"),
            WorldCommand::Honest(id) => write!(f, "honest {id}"),
            WorldCommand::Links(o) => write!(f, "links {}", o.describe()),
            WorldCommand::LinksReset => f.write_str("links reset"),
            WorldCommand::Stop => f.write_str("stop"),
        }
    }
}

impl FromStr for WorldCommand {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let words: Vec<&str> = s.split_whitespace().collect();
        let id = |w: &str| -> Result<AgentId, String> {
            w.parse().map_err(|_| format!("`{w}` is not a robot id"))
        };
        match words.as_slice() {
            ["kill", t] => Ok(WorldCommand::Kill(t.parse()?)),
            ["restart", t] => Ok(WorldCommand::Restart(t.parse()?)),
            ["misbehave", i, m] => Ok(WorldCommand::Misbehave(id(i)?, m.parse()?)),
            ["honest", i] => Ok(WorldCommand::Honest(id(i)?)),
            ["links", "reset"] => Ok(WorldCommand::LinksReset),
            ["links", words @ ..] => Ok(WorldCommand::Links(LinkOverride::parse_words(words)?)),
            ["stop"] => Ok(WorldCommand::Stop),
            _ => Err(format!(
                "`{s}`: expected kill|restart ID|localizer, misbehave ID MODE, honest ID, links [FROM->TO] KEY=VALUE..., links reset or stop"
            )),
        }
    }
}

/// A robot id, or `localizer`: how targets are spelt in file names.
pub fn target_key(t: Target) -> String {
    match t {
        Target::Agent(id) => id.to_string(),
        Target::Process(ProcessKind::Localizer) => "localizer".into(),
    }
}

/// Process work the world asks of the launcher.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProcessRequest {
    /// SIGKILL it (a scheduled or asked-for fault, not a failure).
    Kill(Target),
    /// SIGKILL it because it is alive but silent: a failure.
    Hung(Target),
    /// Start it again, joining at this tick.
    Restart(Target, u64),
}

impl fmt::Display for ProcessRequest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ProcessRequest::Kill(t) => write!(f, "the kill of {t}"),
            ProcessRequest::Hung(t) => write!(f, "the kill of hung {t}"),
            ProcessRequest::Restart(t, tick) => write!(f, "the restart of {t} at tick {tick}"),
        }
    }
}

impl ProcessRequest {
    fn file_name(self) -> String {
        match self {
            ProcessRequest::Kill(t) => format!("kill-{}", target_key(t)),
            ProcessRequest::Hung(t) => format!("hung-{}", target_key(t)),
            ProcessRequest::Restart(t, _) => format!("restart-{}", target_key(t)),
        }
    }
}

/// `OUT/control/` of one run.
#[derive(Clone, Debug)]
pub struct ControlDir {
    root: PathBuf,
}

impl ControlDir {
    pub fn new(out: &Path) -> Self {
        Self {
            root: out.join("control"),
        }
    }

    pub fn path(&self) -> &Path {
        &self.root
    }

    /// Removes what an earlier run in the same directory left.
    pub fn reset(&self) -> io::Result<()> {
        match std::fs::remove_dir_all(&self.root) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
        std::fs::create_dir_all(self.root.join("inbox"))?;
        std::fs::create_dir_all(self.root.join("outbox"))
    }

    /// Launcher: a process of `t` ended without being asked to.
    pub fn report_gone(&self, t: Target) -> io::Result<()> {
        write_atomically(&self.root.join("gone").join(target_key(t)), b"")
    }

    /// World: whether a process of `t` ended unasked since the last
    /// [`Self::clear_gone`].
    pub fn is_gone(&self, t: Target) -> bool {
        self.root.join("gone").join(target_key(t)).exists()
    }

    /// World: forgets earlier ends of `t` (before starting it again).
    pub fn clear_gone(&self, t: Target) -> io::Result<()> {
        match std::fs::remove_file(self.root.join("gone").join(target_key(t))) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// Launcher: queues command `seq` for the world.
    pub fn send_command(&self, seq: u64, command: WorldCommand) -> io::Result<()> {
        write_atomically(
            &self.root.join("inbox").join(seq.to_string()),
            command.to_string().as_bytes(),
        )
    }

    /// World: takes every queued command, oldest first. A command that does
    /// not parse comes back as its error, so it can be answered.
    pub fn take_commands(&self) -> io::Result<Vec<(u64, Result<WorldCommand, String>)>> {
        let mut out = Vec::new();
        let dir = self.root.join("inbox");
        let entries = match std::fs::read_dir(&dir) {
            Ok(e) => e,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(out),
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let Some(seq) = entry
                .file_name()
                .to_str()
                .and_then(|n| n.parse::<u64>().ok())
            else {
                continue; // a temporary file being written
            };
            let text = std::fs::read_to_string(entry.path())?;
            std::fs::remove_file(entry.path())?;
            out.push((seq, text.trim().parse()));
        }
        out.sort_by_key(|(seq, _)| *seq);
        Ok(out)
    }

    /// World: answers command `seq`.
    pub fn reply(&self, seq: u64, result: &Result<String, String>) -> io::Result<()> {
        let text = match result {
            Ok(m) => format!("ok: {m}"),
            Err(m) => format!("error: {m}"),
        };
        write_atomically(
            &self.root.join("outbox").join(seq.to_string()),
            text.as_bytes(),
        )
    }

    /// Launcher: the world's answer to command `seq`, once it is there.
    pub fn take_reply(&self, seq: u64) -> io::Result<Option<Result<String, String>>> {
        let path = self.root.join("outbox").join(seq.to_string());
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                std::fs::remove_file(&path)?;
                Ok(Some(match text.strip_prefix("error: ") {
                    Some(e) => Err(e.to_string()),
                    None => Ok(text.strip_prefix("ok: ").unwrap_or(&text).to_string()),
                }))
            }
            Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// World: asks the launcher for `request`; returns the file whose
    /// disappearance means it is done.
    pub fn request(&self, request: ProcessRequest) -> io::Result<PathBuf> {
        let path = self.root.join(request.file_name());
        let body = match request {
            ProcessRequest::Restart(_, tick) => tick.to_string(),
            _ => String::new(),
        };
        write_atomically(&path, body.as_bytes())?;
        Ok(path)
    }

    /// Launcher: the world's pending requests, with the file to remove when
    /// each is done.
    pub fn pending_requests(&self) -> io::Result<Vec<(ProcessRequest, PathBuf)>> {
        let mut out = Vec::new();
        let entries = match std::fs::read_dir(&self.root) {
            Ok(e) => e,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(out),
            Err(e) => return Err(e),
        };
        for entry in entries {
            let entry = entry?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some((verb, key)) = name.split_once('-') else {
                continue;
            };
            let Ok(target) = key.parse::<Target>() else {
                continue;
            };
            let request = match verb {
                "kill" => ProcessRequest::Kill(target),
                "hung" => ProcessRequest::Hung(target),
                "restart" => {
                    let tick = std::fs::read_to_string(entry.path())?;
                    match tick.trim().parse() {
                        Ok(tick) => ProcessRequest::Restart(target, tick),
                        Err(_) => continue,
                    }
                }
                _ => continue,
            };
            out.push((request, entry.path()));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_round_trip_through_their_text() {
        for c in [
            WorldCommand::Kill(Target::Agent(3)),
            WorldCommand::Restart(Target::Process(ProcessKind::Localizer)),
            WorldCommand::Misbehave(2, MisbehaviourMode::TrustAttack),
            WorldCommand::Honest(2),
            WorldCommand::Links(
                LinkOverride::parse_words(&["3->*", "loss=0.5", "delay=2"]).unwrap(),
            ),
            WorldCommand::LinksReset,
            WorldCommand::Stop,
        ] {
            assert_eq!(c.to_string().parse::<WorldCommand>(), Ok(c.clone()));
        }
        assert!(
            "misbehave 2 evil"
                .parse::<WorldCommand>()
                .unwrap_err()
                .contains("unknown misbehaviour `evil`")
        );
        assert!("jump".parse::<WorldCommand>().is_err());
    }

    #[test]
    fn commands_and_replies_pass_in_order_and_requests_are_listed() {
        let dir = std::env::temp_dir().join(format!("swarm-control-{}", std::process::id()));
        let c = ControlDir::new(&dir);
        c.reset().unwrap();
        c.send_command(2, WorldCommand::Honest(1)).unwrap();
        c.send_command(1, WorldCommand::Stop).unwrap();
        let got = c.take_commands().unwrap();
        assert_eq!(
            got,
            vec![
                (1, Ok(WorldCommand::Stop)),
                (2, Ok(WorldCommand::Honest(1)))
            ]
        );
        assert!(c.take_commands().unwrap().is_empty(), "taken once");
        assert_eq!(c.take_reply(1).unwrap(), None);
        c.reply(1, &Err("no such robot".into())).unwrap();
        assert_eq!(c.take_reply(1).unwrap(), Some(Err("no such robot".into())));
        let r = ProcessRequest::Restart(Target::Process(ProcessKind::Localizer), 40);
        let path = c.request(r).unwrap();
        c.request(ProcessRequest::Hung(Target::Agent(4))).unwrap();
        let mut pending = c.pending_requests().unwrap();
        pending.sort_by_key(|(r, _)| format!("{r:?}"));
        assert_eq!(
            pending.iter().map(|(r, _)| *r).collect::<Vec<_>>(),
            vec![ProcessRequest::Hung(Target::Agent(4)), r]
        );
        assert!(pending.iter().any(|(_, p)| *p == path));
        let loc = Target::Process(ProcessKind::Localizer);
        assert!(!c.is_gone(loc));
        c.report_gone(loc).unwrap();
        assert!(c.is_gone(loc) && !c.is_gone(Target::Agent(4)));
        assert_eq!(c.pending_requests().unwrap().len(), 2, "not a request");
        c.clear_gone(loc).unwrap();
        assert!(!c.is_gone(loc));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
