//! `swarm ctl RUN_ID ...`: live control of a running swarm. The launcher
//! listens on a Unix socket beside its registry entry
//! (`RUN_ID.sock`, see [`crate::registry`]); a request is one line of text
//! (`status`, `kill ID|localizer|world`, `restart ID|localizer`,
//! `misbehave ID MODE`, `honest ID`, `stop`), the answer one line of JSON
//! ([`Reply`]). Faults go through the world, which carries them out between
//! two ticks, so the answer comes when they are done.

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};
use swarm_common::AgentId;
use swarm_common::results::{AgentCounters, EventRecord};
use transport::control::WorldCommand;

/// The answer to one request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reply {
    pub ok: bool,
    pub message: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<Status>,
}

impl Reply {
    pub fn ok(message: impl Into<String>) -> Self {
        Self {
            ok: true,
            message: message.into(),
            status: None,
        }
    }

    pub fn error(message: impl Into<String>) -> Self {
        Self {
            ok: false,
            message: message.into(),
            status: None,
        }
    }
}

/// `status`: the swarm as the launcher and the world see it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub run_id: String,
    pub mode: String,
    /// The world's last tick (None before it ticks).
    pub tick: Option<u64>,
    pub ticks: u64,
    /// The live view's URL, when the world serves one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub view: Option<String>,
    pub processes: Vec<ProcessStatus>,
    pub agents: Vec<AgentStatus>,
    /// The faults the world has recorded so far.
    #[serde(default)]
    pub events: Vec<EventRecord>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProcessStatus {
    pub name: String,
    pub pid: Option<u32>,
    pub alive: bool,
    pub restarts: u32,
    pub failed: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentStatus {
    pub id: AgentId,
    pub alive: bool,
    pub pid: Option<u32>,
    /// Its misbehaviour in force, "honest" otherwise; None before it reports.
    pub mode: Option<String>,
    /// Process starts after the first (scheduled, asked or supervised).
    pub restarts: u32,
    pub failed: bool,
    /// In-links (the peers it asked) and out-links (the peers it sent to)
    /// at its last report.
    pub asked: Vec<AgentId>,
    pub sent_to: Vec<AgentId>,
    /// Its trust in every agent (scenario order).
    pub trust: Vec<f64>,
    /// Its process's counters at its last report (reset by a restart).
    #[serde(default)]
    pub counters: Option<AgentCounters>,
}

/// A `swarm ctl` request, parsed from its line of text.
#[derive(Clone, Debug, PartialEq)]
pub enum CtlRequest {
    /// The swarm as the launcher and the world see it.
    Status,
    /// SIGKILL the world (the launcher does it; the world cannot).
    KillWorld,
    /// Work the world carries out between two ticks.
    World(WorldCommand),
}

impl std::str::FromStr for CtlRequest {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        let words: Vec<&str> = text.split_whitespace().collect();
        match words.as_slice() {
            ["status"] => Ok(CtlRequest::Status),
            ["kill", "world"] => Ok(CtlRequest::KillWorld),
            _ => text
                .parse()
                .map(CtlRequest::World)
                .map_err(|e| format!("{e} (or status, kill world)")),
        }
    }
}

/// Longest request line accepted (the longest real one is ~40 bytes).
pub const MAX_REQUEST_BYTES: usize = 1024;

/// How long a client may take to send its request line.
pub const REQUEST_DEADLINE: Duration = Duration::from_secs(2);

/// How long a client may take to read its answer.
const ANSWER_DEADLINE: Duration = Duration::from_secs(5);

/// Connections served at once; more are answered "busy" and closed.
pub const MAX_CONNECTIONS: usize = 16;

/// Where the answer to one request goes: the connection's own thread,
/// which writes it with a deadline. Dropping it unanswered closes the
/// connection.
pub struct Responder(mpsc::Sender<Reply>);

/// The launcher's end. Each connection is read and answered by a thread of
/// its own, under [`REQUEST_DEADLINE`], [`MAX_REQUEST_BYTES`] and
/// [`ANSWER_DEADLINE`]; the launcher's loop only ever takes complete,
/// parsed requests from its event queue, so no client can stall it, the
/// accept loop or shutdown.
pub struct Server {
    stop: Arc<AtomicBool>,
    acceptor: Option<std::thread::JoinHandle<()>>,
    path: PathBuf,
}

impl Server {
    /// Listens on `path` (in a registry directory the caller has checked)
    /// and hands each complete request to `deliver`, as `wrap` makes it.
    pub fn bind<E: Send + 'static>(
        path: &Path,
        deliver: mpsc::Sender<E>,
        wrap: fn(CtlRequest, Responder) -> E,
    ) -> Result<Self> {
        // A socket file left by a SIGKILLed launcher of the same run id: the
        // run id is registered to this launcher now.
        let _ = std::fs::remove_file(path);
        let listener =
            UnixListener::bind(path).with_context(|| format!("listen on {}", path.display()))?;
        let stop = Arc::new(AtomicBool::new(false));
        let acceptor = {
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("ctl-accept".into())
                .spawn(move || accept_loop(&listener, &deliver, wrap, &stop))?
        };
        Ok(Self {
            stop,
            acceptor: Some(acceptor),
            path: path.to_path_buf(),
        })
    }
}

/// Accepts (blocking) until `stop`; [`Server`]'s drop wakes it with a
/// connection of its own.
fn accept_loop<E: Send + 'static>(
    listener: &UnixListener,
    deliver: &mpsc::Sender<E>,
    wrap: fn(CtlRequest, Responder) -> E,
    stop: &AtomicBool,
) {
    let open = Arc::new(AtomicUsize::new(0));
    loop {
        let accepted = listener.accept();
        if stop.load(Ordering::Relaxed) {
            return;
        }
        let Ok((stream, _)) = accepted else {
            continue; // EINTR, or a client that hung up before accept
        };
        if open.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
            open.fetch_sub(1, Ordering::SeqCst);
            // Best effort, without waiting: the socket buffer takes it.
            let _ = stream.set_nonblocking(true);
            send_reply(&stream, &Reply::error("busy: too many ctl connections"));
            continue;
        }
        let (deliver, conn_open) = (deliver.clone(), Arc::clone(&open));
        let spawned = std::thread::Builder::new()
            .name("ctl-conn".into())
            .spawn(move || {
                serve(stream, &deliver, wrap);
                conn_open.fetch_sub(1, Ordering::SeqCst);
            });
        if spawned.is_err() {
            open.fetch_sub(1, Ordering::SeqCst);
        }
    }
}

/// One connection: read its line, hand it over, write the answer.
fn serve<E>(stream: UnixStream, deliver: &mpsc::Sender<E>, wrap: fn(CtlRequest, Responder) -> E) {
    if stream.set_nonblocking(false).is_err() {
        return;
    }
    let line = match read_request(&stream, Instant::now() + REQUEST_DEADLINE) {
        Ok(line) => line,
        Err(why) => return send_reply(&stream, &Reply::error(why)),
    };
    let request = match line.parse::<CtlRequest>() {
        Ok(r) => r,
        Err(e) => return send_reply(&stream, &Reply::error(e)),
    };
    let (reply_tx, reply_rx) = mpsc::channel();
    if deliver.send(wrap(request, Responder(reply_tx))).is_err() {
        return send_reply(&stream, &Reply::error("the run ended"));
    }
    // The launcher answers within its own deadline (see run.rs), or drops
    // the responder when the run ends.
    if let Ok(reply) = reply_rx.recv() {
        send_reply(&stream, &reply);
    }
}

/// Reads one request line of at most [`MAX_REQUEST_BYTES`] before `deadline`.
pub fn read_request(mut stream: &UnixStream, deadline: Instant) -> Result<String, String> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 256];
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(format!(
                "no complete request line within {:.0} s",
                REQUEST_DEADLINE.as_secs_f64()
            ));
        }
        stream
            .set_read_timeout(Some(left))
            .map_err(|e| e.to_string())?;
        match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(k) => buf.extend_from_slice(&chunk[..k]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue;
            }
            Err(e) => return Err(e.to_string()),
        }
        if let Some(end) = buf.iter().position(|&b| b == b'\n') {
            buf.truncate(end);
            break;
        }
        if buf.len() > MAX_REQUEST_BYTES {
            return Err(format!("request longer than {MAX_REQUEST_BYTES} bytes"));
        }
    }
    if buf.len() > MAX_REQUEST_BYTES {
        return Err(format!("request longer than {MAX_REQUEST_BYTES} bytes"));
    }
    String::from_utf8(buf)
        .map(|s| s.trim().to_string())
        .map_err(|_| "request is not UTF-8 text".to_string())
}

fn send_reply(mut stream: &UnixStream, reply: &Reply) {
    let Ok(mut text) = serde_json::to_string(reply) else {
        return;
    };
    text.push('\n');
    let _ = stream.set_write_timeout(Some(ANSWER_DEADLINE));
    let _ = stream.write_all(text.as_bytes());
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // The accept loop blocks in accept(2): a connection wakes it. If
        // none can be made the thread is left blocked; the process ends.
        if let (Some(a), Ok(_wake)) = (self.acceptor.take(), UnixStream::connect(&self.path)) {
            let _ = a.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Sends `reply` to the client (a client that went away is not an error).
pub fn answer(responder: Responder, reply: &Reply) {
    let _ = responder.0.send(reply.clone());
}

/// How long the client waits for an answer: a restart may wait for a
/// process to start and a checkpoint to load.
const CLIENT_TIMEOUT: Duration = Duration::from_secs(60);

/// The client: sends `request` to run `run_id` and returns the answer.
pub fn request(run_id: &str, request: &str) -> Result<Reply> {
    // Only a private registry is trusted: a socket in anyone else's
    // directory could answer for a run that is not there.
    let registry = crate::registry::Registry::open_existing()?;
    let known = registry.as_ref().map(|r| r.running()).unwrap_or_default();
    if !known.iter().any(|e| e.run_id == run_id) {
        let ids: Vec<&str> = known.iter().map(|e| e.run_id.as_str()).collect();
        if ids.is_empty() {
            bail!("no swarm `{run_id}` is running (no swarm is running at all)");
        }
        bail!(
            "no swarm `{run_id}` is running (running: {}; see `swarm ps`)",
            ids.join(", ")
        );
    }
    let path = registry
        .expect("a run was listed, so the registry exists")
        .socket_path(run_id);
    let mut stream = UnixStream::connect(&path).with_context(|| {
        format!(
            "swarm `{run_id}` does not answer on {} (it may be ending)",
            path.display()
        )
    })?;
    stream.set_read_timeout(Some(CLIENT_TIMEOUT))?;
    stream.write_all(format!("{request}\n").as_bytes())?;
    let started = Instant::now();
    let mut line = String::new();
    // An answer is bounded too: a status of 512 agents is a few MB.
    BufReader::new(&stream)
        .take(64 << 20)
        .read_line(&mut line)
        .with_context(|| format!("read the answer of swarm `{run_id}`"))?;
    if line.is_empty() {
        bail!(
            "swarm `{run_id}` closed the connection without an answer after {:.1} s (did it end?)",
            started.elapsed().as_secs_f64()
        );
    }
    serde_json::from_str(&line).with_context(|| format!("bad answer from swarm `{run_id}`"))
}

/// `status` as a table for people.
pub fn format_status(s: &Status) -> String {
    let mut out = format!(
        "run {} ({}), tick {} of {}\n",
        s.run_id,
        s.mode,
        s.tick.map_or("-".to_string(), |t| t.to_string()),
        s.ticks
    );
    out.push_str("PROCESS            PID      ALIVE  RESTARTS  FAILED\n");
    for p in &s.processes {
        out.push_str(&format!(
            "{:<18} {:<8} {:<6} {:<9} {}\n",
            p.name,
            p.pid.map_or("-".into(), |p| p.to_string()),
            yes_no(p.alive),
            p.restarts,
            yes_no(p.failed)
        ));
    }
    out.push_str("AGENT  PID      ALIVE  MODE          RESTARTS  FAILED  IN-LINKS      OUT-LINKS     TRUST\n");
    for a in &s.agents {
        let ids = |v: &[AgentId]| {
            if v.is_empty() {
                "-".to_string()
            } else {
                v.iter()
                    .map(|i| i.to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            }
        };
        let trust: Vec<String> = a.trust.iter().map(|t| format!("{t:+.2}")).collect();
        out.push_str(&format!(
            "{:<6} {:<8} {:<6} {:<13} {:<9} {:<7} {:<13} {:<13} {}\n",
            a.id,
            a.pid.map_or("-".into(), |p| p.to_string()),
            yes_no(a.alive),
            a.mode.as_deref().unwrap_or("-"),
            a.restarts,
            yes_no(a.failed),
            ids(&a.asked),
            ids(&a.sent_to),
            trust.join(" ")
        ));
    }
    out
}

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Scratch(PathBuf);
    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
    type Requests = mpsc::Receiver<(CtlRequest, Responder)>;

    fn server(name: &str) -> (Scratch, Server, Requests) {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let d =
            std::env::temp_dir().join(format!("swarm-ctl-{name}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let (tx, rx) = mpsc::channel();
        let server = Server::bind(&d.join("r.sock"), tx, |r, s| (r, s)).unwrap();
        (Scratch(d), server, rx)
    }

    /// The launcher loop's view: the next request within `within`.
    fn next(requests: &Requests, within: Duration) -> Option<(CtlRequest, Responder)> {
        requests.recv_timeout(within).ok()
    }

    fn reply_of(stream: &UnixStream) -> Reply {
        let mut line = String::new();
        stream
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        BufReader::new(stream).read_line(&mut line).unwrap();
        serde_json::from_str(&line).unwrap()
    }

    #[test]
    fn requests_parse_into_their_kinds() {
        assert_eq!("status".parse(), Ok(CtlRequest::Status));
        assert_eq!(" kill  world ".parse(), Ok(CtlRequest::KillWorld));
        assert_eq!("stop".parse(), Ok(CtlRequest::World(WorldCommand::Stop)));
        assert!("kill".parse::<CtlRequest>().is_err());
        assert!("status now".parse::<CtlRequest>().is_err());
    }

    #[test]
    fn a_trickling_client_never_holds_up_the_others() {
        let (_s, server, requests) = server("trickle");
        let path = server.path.clone();
        let trickler = std::thread::spawn(move || {
            let mut s = UnixStream::connect(&path).unwrap();
            // A byte every 100 ms, no newline, for longer than the deadline.
            for _ in 0..30 {
                if s.write_all(b"s").is_err() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            s
        });
        std::thread::sleep(Duration::from_millis(150));
        let t0 = Instant::now();
        let mut honest = UnixStream::connect(&server.path).unwrap();
        honest.write_all(b"status\n").unwrap();
        let (req, responder) = next(&requests, Duration::from_secs(1)).expect("honest request");
        assert!(
            t0.elapsed() < Duration::from_millis(500),
            "{:?}",
            t0.elapsed()
        );
        assert_eq!(req, CtlRequest::Status);
        answer(responder, &Reply::ok("fine"));
        assert_eq!(reply_of(&honest).message, "fine");
        let trickler = trickler.join().unwrap();
        let reply = reply_of(&trickler);
        assert!(
            !reply.ok && reply.message.contains("no complete request"),
            "{reply:?}"
        );
        assert!(
            requests.try_recv().is_err(),
            "the trickle never became a request"
        );
    }

    #[test]
    fn an_endless_line_is_cut_off_at_the_size_limit() {
        let (_s, server, requests) = server("endless");
        let mut s = UnixStream::connect(&server.path).unwrap();
        s.set_write_timeout(Some(Duration::from_secs(5))).unwrap();
        let chunk = vec![b'x'; 4096];
        let mut sent = 0usize;
        while sent < 1 << 20 {
            match s.write(&chunk) {
                Ok(k) => sent += k,
                Err(_) => break, // the server stopped reading and closed
            }
        }
        let reply = reply_of(&s);
        assert!(
            !reply.ok && reply.message.contains("longer than"),
            "{reply:?}"
        );
        assert!(requests.try_recv().is_err());
    }

    #[test]
    fn too_many_connections_are_turned_away_not_queued() {
        let (_s, server, _requests) = server("many");
        let idle: Vec<UnixStream> = (0..MAX_CONNECTIONS)
            .map(|_| UnixStream::connect(&server.path).unwrap())
            .collect();
        std::thread::sleep(Duration::from_millis(200));
        let extra = UnixStream::connect(&server.path).unwrap();
        let reply = reply_of(&extra);
        assert!(reply.message.contains("busy"), "{reply:?}");
        drop(idle);
    }

    #[test]
    fn dropping_the_server_ends_at_once_with_clients_pending() {
        let (_s, server, requests) = server("drop");
        let _idle = UnixStream::connect(&server.path).unwrap();
        let mut asked = UnixStream::connect(&server.path).unwrap();
        asked.write_all(b"stop\n").unwrap();
        let pending = next(&requests, Duration::from_secs(1)).expect("request");
        let t0 = Instant::now();
        drop(server);
        drop(pending);
        assert!(
            t0.elapsed() < Duration::from_millis(500),
            "{:?}",
            t0.elapsed()
        );
        // The unanswered client sees the connection close.
        let mut line = String::new();
        asked
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let n = BufReader::new(&asked).read_line(&mut line).unwrap();
        assert_eq!(n, 0);
    }
}

/// Property tests of the ctl protocol's parser: any line is a request or a
/// clear error, never a panic, and every request's own spelling parses back
/// to it.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;

    fn word() -> impl Strategy<Value = String> {
        prop_oneof![
            prop::sample::select(vec![
                "status",
                "kill",
                "restart",
                "misbehave",
                "honest",
                "stop",
                "world",
                "localizer",
                "liar",
                "flood",
                "silent",
                "forced-path",
                "trust-attack",
                "links",
                "reset",
                "loss=0.5",
                "delay=3",
                "burst=0.1,0.4",
                "2->*",
                "*->1",
                "0",
                "1",
                "3",
                "18446744073709551616",
                "-1",
            ])
            .prop_map(String::from),
            "\\PC{0,6}",
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn any_line_parses_or_is_refused_and_requests_round_trip(words in prop::collection::vec(word(), 0..5)) {
            let line = words.join(" ");
            if let Ok(request) = line.parse::<CtlRequest>() {
                let spelt = match &request {
                    CtlRequest::Status => "status".to_string(),
                    CtlRequest::KillWorld => "kill world".to_string(),
                    CtlRequest::World(c) => c.to_string(),
                };
                prop_assert_eq!(spelt.parse::<CtlRequest>(), Ok(request));
            }
        }
    }
}
