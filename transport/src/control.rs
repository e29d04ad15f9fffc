//! The control channel between the launcher and the world of one run: one
//! Unix socket pair, made by the launcher before it starts the world, whose
//! world end the world inherits (its fd number is the world's
//! `--control-fd`). Each side writes typed messages, [`ToWorld`] and
//! [`FromWorld`], one JSON object per line.
//!
//! Why a socket pair: it exists only between these two processes (no
//! names, nothing left in `/dev/shm` or the run directory), the kernel keeps
//! messages in order, and when either process dies the other reads EOF at
//! once, so a dead world is noticed on its end, not after a timeout. Why
//! JSON lines: the traffic is a few messages per second, and the scenario
//! types in them use serde features (untagged ids, skipped fields) that a
//! compact binary format does not carry.
//!
//! Each side reads on a thread of its own ([`spawn_reader`]) that hands
//! whole messages to an `std::sync::mpsc` queue: the world looks at it
//! between two ticks with `try_recv` (so what it is asked lands on a tick
//! boundary, deterministic in lockstep), the launcher waits on it with
//! `recv_timeout` together with its other events. Writing goes through an
//! [`Outbox`], a thread of its own too, so a stopped peer can hold up
//! neither side's loop (status updates are dropped while it is behind).
//!
//! The conversation:
//!
//! - launcher → world: [`ToWorld::Command`] (from `swarm ctl` or the
//!   supervisor), answered by [`FromWorld::Done`] with a typed result once
//!   carried out between two ticks; [`ToWorld::Gone`] when a process of X
//!   ended unasked, so a world waiting for a restarted X stops waiting.
//! - world → launcher: [`FromWorld::Ready`] once every process is up,
//!   [`FromWorld::ViewUrl`], [`FromWorld::Status`] a few times a second,
//!   and [`FromWorld::Process`]: "X must be killed / restarted, at tick k",
//!   process work only the launcher can do, answered by
//!   [`ToWorld::Carried`]. The launcher owns the supervision decisions; the
//!   world only carries out what lands at a tick.

use std::fmt;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::net::UnixStream;
use std::str::FromStr;
use std::sync::mpsc;

use serde::{Deserialize, Serialize, de::DeserializeOwned};
use swarm_common::AgentId;
use swarm_common::linkfault::LinkOverride;
use swarm_common::results::Summary;
use swarm_common::scenario::{MisbehaviourMode, ProcessKind, Target};
use swarm_common::snapshot::LiveStatus;

/// What the world is asked to do before its next tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

/// How `swarm ctl` spells commands (parsed by [`FromStr`]).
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

/// A robot id, or `localizer`: how `swarm ctl` spells targets.
pub fn target_key(t: Target) -> String {
    match t {
        Target::Agent(id) => id.to_string(),
        Target::Process(ProcessKind::Localizer) => "localizer".into(),
    }
}

/// Process work the world asks of the launcher.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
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

/// Launcher → world.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ToWorld {
    /// Carry this out before the next tick; answered by [`FromWorld::Done`]
    /// with the same `seq`.
    Command { seq: u64, command: WorldCommand },
    /// The launcher's answer to [`FromWorld::Process`] `seq`: done, or why not.
    Carried {
        seq: u64,
        result: Result<(), String>,
    },
    /// A process of this target ended without being asked to.
    Gone(Target),
}

/// World → launcher.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum FromWorld {
    /// Every process is up; the world ticks from now on, so an agent's
    /// death is something the swarm survives, not a failed start.
    Ready,
    /// The live view serves on this URL.
    ViewUrl(String),
    /// The world's view of the swarm, sent a few times a second after a tick.
    Status(Box<LiveStatus>),
    /// Work only the launcher can do; answered by [`ToWorld::Carried`].
    Process { seq: u64, request: ProcessRequest },
    /// The answer to [`ToWorld::Command`] `seq`: what was done, or why not.
    Done {
        seq: u64,
        result: Result<String, String>,
    },
    /// The run's results, once, after the last tick (the world exits next).
    Summary(Box<Summary>),
}

/// Longest message accepted: a status of 512 agents (their trust tables)
/// is a few MB; the results of `MAX_AGENTS` = 1024 (two N × N trust tables
/// as JSON numbers of about 19 characters) some 40 MB.
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// What reading the channel can end in, besides a message.
#[derive(Debug, thiserror::Error)]
pub enum ChannelError {
    /// The peer closed its end (it exited, or died).
    #[error("the channel's peer closed it")]
    Closed,
    /// A line that is not a message of the expected type; it was skipped.
    #[error("refused a malformed control message ({0})")]
    Malformed(String),
    #[error("control channel: {0}")]
    Io(#[from] io::Error),
}

impl ChannelError {
    /// Whether reading may go on after this (a malformed line is skipped).
    pub fn is_fatal(&self) -> bool {
        !matches!(self, ChannelError::Malformed(_))
    }
}

/// Writes `message` as one line.
pub fn write_message<T: Serialize>(w: &mut impl Write, message: &T) -> io::Result<()> {
    let mut line = serde_json::to_vec(message).map_err(io::Error::other)?;
    line.push(b'\n');
    w.write_all(&line)?;
    w.flush()
}

/// Reads the next message. A line that does not parse, or is longer than
/// [`MAX_MESSAGE_BYTES`], is refused with what was wrong; the next call
/// reads the line after it.
pub fn read_message<T: DeserializeOwned>(r: &mut impl BufRead) -> Result<T, ChannelError> {
    let mut line = Vec::new();
    let read = r
        .by_ref()
        .take(MAX_MESSAGE_BYTES as u64 + 1)
        .read_until(b'\n', &mut line)?;
    if read == 0 {
        return Err(ChannelError::Closed);
    }
    if line.last() != Some(&b'\n') {
        if line.len() <= MAX_MESSAGE_BYTES {
            return Err(ChannelError::Closed); // cut off by the peer's end
        }
        // Skip the rest of the oversized line, so reading resumes after it.
        let mut rest = Vec::new();
        loop {
            rest.clear();
            let k = r.by_ref().take(1 << 20).read_until(b'\n', &mut rest)?;
            if k == 0 || rest.last() == Some(&b'\n') {
                break;
            }
        }
        return Err(ChannelError::Malformed(format!(
            "longer than {MAX_MESSAGE_BYTES} bytes"
        )));
    }
    serde_json::from_slice(&line).map_err(|e| {
        let shown = String::from_utf8_lossy(&line[..line.len().min(80)]).into_owned();
        ChannelError::Malformed(format!("{e}: `{}`", shown.trim_end()))
    })
}

/// Reads messages from `stream` on a thread of its own and hands each to
/// `deliver` (with `wrap`), until the peer closes, reading fails, or
/// `deliver`'s receiver is gone. The last thing delivered is the
/// [`ChannelError`] that ended it; malformed lines are delivered and
/// skipped.
pub fn spawn_reader<T, E>(
    stream: UnixStream,
    deliver: mpsc::Sender<E>,
    wrap: fn(Result<T, ChannelError>) -> E,
) -> io::Result<std::thread::JoinHandle<()>>
where
    T: DeserializeOwned + Send + 'static,
    E: Send + 'static,
{
    std::thread::Builder::new()
        .name("control-read".into())
        .spawn(move || {
            let mut reader = BufReader::new(stream);
            loop {
                let got = read_message::<T>(&mut reader);
                let fatal = got.as_ref().is_err_and(ChannelError::is_fatal);
                if deliver.send(wrap(got)).is_err() || fatal {
                    return;
                }
            }
        })
}

/// The writing half of one end: messages go out in order on a thread of
/// its own, so a peer that stopped reading holds up only that thread.
pub struct Outbox<T> {
    queue: Option<mpsc::SyncSender<T>>,
    /// Disconnected once the writer has ended.
    written: mpsc::Receiver<()>,
}

/// How many messages may wait for a peer that is behind.
const OUTBOX_DEPTH: usize = 256;

impl<T: Serialize + Send + 'static> Outbox<T> {
    pub fn new(stream: UnixStream) -> io::Result<Self> {
        let (queue, rx) = mpsc::sync_channel::<T>(OUTBOX_DEPTH);
        let (ended, written) = mpsc::channel::<()>();
        std::thread::Builder::new()
            .name("control-write".into())
            .spawn(move || {
                let _ended = ended;
                let mut stream = stream;
                for message in rx {
                    // A write fails once the peer closed its end; its
                    // reader reports that.
                    if write_message(&mut stream, &message).is_err() {
                        return;
                    }
                }
            })?;
        Ok(Self {
            queue: Some(queue),
            written,
        })
    }

    /// Sends `message`, waiting while the outbox is full. An error means the
    /// writer ended (the peer closed its end).
    pub fn send(&self, message: T) -> Result<(), ChannelError> {
        let queue = self.queue.as_ref().expect("taken only by drop");
        queue.send(message).map_err(|_| ChannelError::Closed)
    }

    /// Sends `message` unless the outbox is full (a peer that is behind, or
    /// stopped): for messages the next one supersedes. Returns whether it
    /// was queued.
    pub fn offer(&self, message: T) -> bool {
        let queue = self.queue.as_ref().expect("taken only by drop");
        queue.try_send(message).is_ok()
    }
}

/// How long dropping an [`Outbox`] waits for what is queued to be written.
const FLUSH_DEADLINE: std::time::Duration = std::time::Duration::from_secs(5);

impl<T> Drop for Outbox<T> {
    /// Writes what is queued (a process's last answer goes out before it
    /// exits), for at most [`FLUSH_DEADLINE`]: a stopped peer must not keep
    /// the process from ending.
    fn drop(&mut self) {
        drop(self.queue.take());
        let _ = self.written.recv_timeout(FLUSH_DEADLINE);
    }
}

/// Makes a socket pair for the channel: (the launcher's end, the world's
/// end). Both are close-on-exec; see [`inheritable`] for the world's.
pub fn pair() -> io::Result<(UnixStream, UnixStream)> {
    UnixStream::pair()
}

/// In a child between fork and exec (`CommandExt::pre_exec`): lets `fd`
/// survive the exec. Only async-signal-safe calls.
pub fn inheritable(fd: RawFd) -> io::Result<()> {
    // SAFETY: fcntl(2) on an fd of this process; async-signal-safe.
    if unsafe { libc::fcntl(fd, libc::F_SETFD, 0) } == -1 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// The world's end, from the fd number it was given. Refuses an fd that is
/// not open or not a Unix stream socket, so a wrong number cannot make the
/// world take over some other file.
pub fn inherited(fd: RawFd) -> io::Result<UnixStream> {
    // SAFETY: fstat(2) into a zeroed stat buffer, on any fd number.
    let mut stat: libc::stat = unsafe { std::mem::zeroed() };
    if unsafe { libc::fstat(fd, &mut stat) } == -1 {
        return Err(io::Error::new(
            io::ErrorKind::NotFound,
            format!(
                "control fd {fd}: {} (the world is started by `swarm run`)",
                io::Error::last_os_error()
            ),
        ));
    }
    if stat.st_mode & libc::S_IFMT != libc::S_IFSOCK {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("control fd {fd} is not a socket"),
        ));
    }
    // SAFETY: the fd is open (fstat succeeded), it was inherited for this
    // end alone, and nothing else in this process owns it.
    let owned = unsafe { OwnedFd::from_raw_fd(fd) };
    // Not inherited further by anything the world might start.
    // SAFETY: fcntl(2) on the fd just taken.
    unsafe { libc::fcntl(owned.as_raw_fd(), libc::F_SETFD, libc::FD_CLOEXEC) };
    Ok(UnixStream::from(owned))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;
    use swarm_common::results::{EventKind, EventRecord};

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

    fn status() -> LiveStatus {
        LiveStatus {
            tick: 41,
            ticks: 100,
            localizer_alive: false,
            alive: vec![true, false],
            agents: vec![None, None],
            events: vec![EventRecord::new(
                40,
                EventKind::Kill,
                Target::Process(ProcessKind::Localizer),
            )],
            speed_x_realtime: 1.5,
            deadline_misses: 3,
        }
    }

    #[test]
    fn every_message_passes_a_socket_pair_whole_and_in_order() {
        let (launcher, world) = pair().unwrap();
        let to_world = vec![
            ToWorld::Command {
                seq: 1,
                command: WorldCommand::Links(
                    LinkOverride::parse_words(&["1->2", "loss=0.25"]).unwrap(),
                ),
            },
            ToWorld::Carried {
                seq: 7,
                result: Err("no such process".into()),
            },
            ToWorld::Carried {
                seq: 8,
                result: Ok(()),
            },
            ToWorld::Gone(Target::Agent(4)),
        ];
        let from_world = vec![
            FromWorld::Ready,
            FromWorld::ViewUrl("http://127.0.0.1:8080/".into()),
            FromWorld::Status(Box::new(status())),
            FromWorld::Process {
                seq: 7,
                request: ProcessRequest::Restart(Target::Agent(2), 80),
            },
            FromWorld::Done {
                seq: 1,
                result: Ok("links 1->2 loss=0.25: done at tick 9".into()),
            },
        ];
        let (to_l, at_launcher) = mpsc::channel();
        let (to_w, at_world) = mpsc::channel();
        spawn_reader::<FromWorld, _>(launcher.try_clone().unwrap(), to_l, |m| m).unwrap();
        spawn_reader::<ToWorld, _>(world.try_clone().unwrap(), to_w, |m| m).unwrap();
        let launcher_out = Outbox::new(launcher).unwrap();
        let world_out = Outbox::new(world).unwrap();
        for m in &to_world {
            launcher_out.send(m.clone()).unwrap();
        }
        for m in &from_world {
            world_out.send(m.clone()).unwrap();
        }
        let wait = Duration::from_secs(10);
        for m in to_world {
            assert_eq!(at_world.recv_timeout(wait).unwrap().unwrap(), m);
        }
        for m in from_world {
            assert_eq!(at_launcher.recv_timeout(wait).unwrap().unwrap(), m);
        }
    }

    #[test]
    fn a_peer_that_closes_its_end_is_reported_as_closed() {
        let (launcher, world) = pair().unwrap();
        let (tx, rx) = mpsc::channel();
        spawn_reader::<FromWorld, _>(launcher, tx, |m| m).unwrap();
        let out = Outbox::new(world).unwrap();
        out.send(FromWorld::Ready).unwrap();
        drop(out); // the writer thread ends and closes the world's end
        let wait = Duration::from_secs(10);
        assert_eq!(rx.recv_timeout(wait).unwrap().unwrap(), FromWorld::Ready);
        let end = rx.recv_timeout(wait).unwrap();
        assert!(matches!(end, Err(ChannelError::Closed)), "{end:?}");
        // The reader is done: nothing after the end.
        assert!(rx.recv_timeout(wait).is_err());
    }

    #[test]
    fn a_dying_peer_process_is_reported_as_closed() {
        // The world's end, inherited by a child that is then SIGKILLed, as
        // a dying world would be.
        let (launcher, world) = pair().unwrap();
        let fd = world.as_raw_fd();
        let mut cmd = std::process::Command::new("sleep");
        cmd.arg("600");
        // SAFETY: only fcntl(2) between fork and exec.
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(&mut cmd, move || inheritable(fd));
        }
        let mut child = cmd.spawn().unwrap();
        drop(world);
        let (tx, rx) = mpsc::channel();
        spawn_reader::<FromWorld, _>(launcher, tx, |m| m).unwrap();
        assert!(
            rx.recv_timeout(Duration::from_millis(300)).is_err(),
            "open while the child lives"
        );
        child.kill().unwrap();
        child.wait().unwrap();
        let end = rx.recv_timeout(Duration::from_secs(10)).unwrap();
        assert!(matches!(end, Err(ChannelError::Closed)), "{end:?}");
    }

    #[test]
    fn a_malformed_line_is_refused_with_a_message_and_reading_goes_on() {
        let (launcher, mut world) = pair().unwrap();
        let (tx, rx) = mpsc::channel();
        spawn_reader::<ToWorld, _>(launcher, tx, |m| m).unwrap();
        world.write_all(b"{\"Command\":{\"seq\":1}}\n").unwrap();
        world.write_all(b"not json at all\n").unwrap();
        write_message(&mut world, &ToWorld::Gone(Target::Agent(1))).unwrap();
        let wait = Duration::from_secs(10);
        for expected in ["missing field `command`", "`not json at all`"] {
            match rx.recv_timeout(wait).unwrap() {
                Err(ChannelError::Malformed(why)) => {
                    assert!(why.contains(expected), "{why}")
                }
                other => panic!("expected a refusal, got {other:?}"),
            }
        }
        assert_eq!(
            rx.recv_timeout(wait).unwrap().unwrap(),
            ToWorld::Gone(Target::Agent(1)),
            "the next message after the refused ones"
        );
    }

    #[test]
    fn an_oversized_line_is_refused_and_skipped() {
        let mut input = vec![b'x'; MAX_MESSAGE_BYTES + 10];
        input.push(b'\n');
        input.extend_from_slice(b"\"Ready\"\n");
        let mut r = BufReader::new(&input[..]);
        let e = read_message::<FromWorld>(&mut r).unwrap_err();
        assert!(e.to_string().contains("longer than"), "{e}");
        assert_eq!(read_message::<FromWorld>(&mut r).unwrap(), FromWorld::Ready);
        assert!(matches!(
            read_message::<FromWorld>(&mut r),
            Err(ChannelError::Closed)
        ));
    }

    #[test]
    fn a_line_cut_off_by_the_peers_end_is_the_end() {
        let mut r = BufReader::new(&b"\"Rea"[..]);
        assert!(matches!(
            read_message::<FromWorld>(&mut r),
            Err(ChannelError::Closed)
        ));
    }

    #[test]
    fn an_fd_that_is_not_a_socket_is_refused() {
        let file = std::fs::File::open("/proc/self/status").unwrap();
        let e = inherited(file.as_raw_fd()).unwrap_err();
        assert!(e.to_string().contains("not a socket"), "{e}");
        assert!(inherited(987_654).is_err(), "not open");
    }
}
