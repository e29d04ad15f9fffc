//! The live view of a run: a small HTTP server on std::net that serves one
//! page (plain HTML + JS + canvas, embedded) and streams the run to it as
//! server-sent events.
//!
//! The simulation calls [`ViewServer::publish`] every tick. Publishing only
//! swaps the latest snapshot and appends the tick's events to a log, so it
//! never waits on a client: each `/events` client has its own thread that
//! sends the latest snapshot at most [`SEND_INTERVAL`] apart (ticks in
//! between are skipped for that client) together with every log entry it has
//! not seen, so kills, restarts and contacts are never dropped.

mod http;
pub mod wire;

use std::collections::{HashMap, VecDeque};
use std::io::{self, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use swarm_common::AgentId;
use swarm_common::scenario::Target;
use swarm_common::snapshot::{RunInfo, TickSnapshot};
use wire::LogEntry;

/// The page, served at `/`.
pub const PAGE: &str = include_str!("page.html");

/// Shortest time between two frames to one client: 20 Hz, the thesis
/// testbed's tick rate, is as fast as anyone can read the page.
pub const SEND_INTERVAL: Duration = Duration::from_millis(50);

/// Connections served at once; more are answered 503 so a misbehaving
/// client cannot exhaust threads.
pub const MAX_CONNECTIONS: usize = 32;

/// Log entries kept for clients that are behind or reconnect; far more than
/// a run produces between two frames.
const LOG_CAPACITY: usize = 4096;

/// Log entries a newly connected client receives, so a page that reconnects
/// (for instance after selecting a robot) still lists what happened.
const LOG_REPLAY: usize = 64;

/// With nothing new to send, a comment line this often finds clients that
/// went away.
const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(2);

/// How long a connection may stall a write, or take to send its whole
/// request, before it is dropped.
const IO_TIMEOUT: Duration = Duration::from_secs(5);

/// How long a connection refused for overload may take to send its request.
const OVERLOAD_READ_TIMEOUT: Duration = Duration::from_millis(100);

/// Refused connections waiting for their 503; beyond this they are closed
/// at once.
const OVERLOAD_QUEUE: usize = 64;

/// How often the accept loop looks at the stop flag.
const ACCEPT_POLL: Duration = Duration::from_millis(20);

pub struct ViewServer {
    shared: Arc<Shared>,
    addr: SocketAddr,
    acceptor: Option<JoinHandle<()>>,
}

struct Shared {
    info_json: String,
    ids: Vec<AgentId>,
    latest: Mutex<Latest>,
    changed: Condvar,
    stopping: AtomicBool,
    connections: Mutex<Connections>,
}

#[derive(Default)]
struct Latest {
    /// Snapshots published so far; a client compares it with what it sent.
    published: u64,
    snapshot: Option<Arc<TickSnapshot>>,
    log: VecDeque<LogEntry>,
    next_log_seq: u64,
    previous_contacts: Vec<(AgentId, AgentId)>,
}

#[derive(Default)]
struct Connections {
    next_id: u64,
    /// A clone of each open connection's socket, to close it on shutdown.
    open: HashMap<u64, TcpStream>,
    threads: Vec<JoinHandle<()>>,
}

impl Shared {
    fn latest(&self) -> MutexGuard<'_, Latest> {
        // A panicking client thread must not take the view down with it.
        self.latest.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn connections(&self) -> MutexGuard<'_, Connections> {
        self.connections.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn stopping(&self) -> bool {
        self.stopping.load(Ordering::SeqCst)
    }
}

impl ViewServer {
    /// Binds `addr` (127.0.0.1:0 for an ephemeral port) and serves in
    /// background threads until [`ViewServer::shutdown`] or drop.
    pub fn start(addr: SocketAddr, info: &RunInfo) -> io::Result<ViewServer> {
        let listener = TcpListener::bind(addr)?;
        let addr = listener.local_addr()?;
        // Non-blocking so the accept loop can notice shutdown without a
        // connection to wake it.
        listener.set_nonblocking(true)?;
        let shared = Arc::new(Shared {
            info_json: serde_json::to_string(info).map_err(io::Error::other)?,
            ids: info.scenario.agent_ids(),
            latest: Mutex::new(Latest::default()),
            changed: Condvar::new(),
            stopping: AtomicBool::new(false),
            connections: Mutex::new(Connections::default()),
        });
        let acceptor = {
            let shared = Arc::clone(&shared);
            thread::Builder::new()
                .name("view-accept".into())
                .spawn(move || accept_loop(listener, shared))?
        };
        Ok(ViewServer {
            shared,
            addr,
            acceptor: Some(acceptor),
        })
    }

    /// The page's address, e.g. `http://127.0.0.1:8123/`.
    pub fn url(&self) -> String {
        let host = if self.addr.ip().is_unspecified() {
            "127.0.0.1".to_string()
        } else {
            self.addr.ip().to_string()
        };
        match self.addr {
            SocketAddr::V6(_) if host != "127.0.0.1" => {
                format!("http://[{host}]:{}/", self.addr.port())
            }
            _ => format!("http://{host}:{}/", self.addr.port()),
        }
    }

    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Connections being served now (page loads and event streams).
    pub fn open_connections(&self) -> usize {
        self.shared.connections().open.len()
    }

    /// Makes `snap` the latest snapshot and logs its events; never blocks on
    /// clients (only on the short critical section they share).
    pub fn publish(&self, snap: &TickSnapshot) {
        let snapshot = Arc::new(snap.clone());
        let mut latest = self.shared.latest();
        latest.published += 1;
        for event in &snap.events {
            latest.push_log(LogEntry {
                seq: 0,
                tick: event.tick,
                kind: event.kind.to_string(),
                id: event.id,
                other: None,
                detail: event.detail.clone(),
            });
        }
        // A contact is logged when it starts, not on every tick it lasts.
        for &(a, b) in &snap.contacts {
            let ongoing = latest
                .previous_contacts
                .iter()
                .any(|&(x, y)| (x, y) == (a, b) || (x, y) == (b, a));
            if !ongoing {
                latest.push_log(LogEntry {
                    seq: 0,
                    tick: snap.tick,
                    kind: "contact".into(),
                    id: Target::Agent(a),
                    other: Some(b),
                    detail: None,
                });
            }
        }
        latest.previous_contacts.clone_from(&snap.contacts);
        latest.snapshot = Some(snapshot);
        drop(latest);
        self.shared.changed.notify_all();
    }

    /// Stops every thread, closes every connection and frees the port.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        let Some(acceptor) = self.acceptor.take() else {
            return;
        };
        self.shared.stopping.store(true, Ordering::SeqCst);
        // Taking the lock orders the flag before any waiter's next check.
        drop(self.shared.latest());
        self.shared.changed.notify_all();
        let _ = acceptor.join();
        let threads = {
            let mut connections = self.shared.connections();
            for stream in connections.open.values() {
                // Wakes a thread blocked reading a request or writing to a
                // client that stopped reading.
                let _ = stream.shutdown(Shutdown::Both);
            }
            std::mem::take(&mut connections.threads)
        };
        for thread in threads {
            let _ = thread.join();
        }
    }
}

impl Drop for ViewServer {
    fn drop(&mut self) {
        self.stop();
    }
}

impl Latest {
    /// Appends `entry`, numbering it.
    fn push_log(&mut self, entry: LogEntry) {
        if self.log.len() == LOG_CAPACITY {
            self.log.pop_front();
        }
        self.log.push_back(LogEntry {
            seq: self.next_log_seq,
            ..entry
        });
        self.next_log_seq += 1;
    }

    /// Log entries from sequence number `from` on.
    fn log_since(&self, from: u64) -> Vec<LogEntry> {
        let first = self.log.front().map_or(self.next_log_seq, |e| e.seq);
        let skip = from.saturating_sub(first) as usize;
        self.log.iter().skip(skip).cloned().collect()
    }
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    // Refusals are answered off the accept thread, so a client trickling
    // its request into the overload path cannot hold up accepting (or
    // shutdown) for more than one poll.
    let (refuse, refused) = std::sync::mpsc::sync_channel::<TcpStream>(OVERLOAD_QUEUE);
    let rejecter = {
        let shared = Arc::clone(&shared);
        thread::Builder::new()
            .name("view-refuse".into())
            .spawn(move || {
                for mut stream in refused {
                    if shared.stopping() {
                        continue;
                    }
                    let _ = refuse_overloaded(&mut stream);
                }
            })
    };
    while !shared.stopping() {
        match listener.accept() {
            Ok((stream, _)) => {
                if let Err(e) = spawn_connection(stream, &shared, &refuse) {
                    eprintln!("swarm-view: cannot serve a connection: {e}");
                }
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => thread::sleep(ACCEPT_POLL),
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => {
                // Out of file descriptors and the like: back off, keep serving.
                eprintln!("swarm-view: accept failed: {e}");
                thread::sleep(ACCEPT_POLL * 5);
            }
        }
    }
    drop(refuse);
    if let Ok(rejecter) = rejecter {
        let _ = rejecter.join();
    }
}

/// Answers 503 to a connection beyond [`MAX_CONNECTIONS`].
fn refuse_overloaded(stream: &mut TcpStream) -> io::Result<()> {
    // Read the request first: closing a socket with unread input resets it,
    // and the client would see the reset instead of the 503.
    let _ = http::read_request(stream, Instant::now() + OVERLOAD_READ_TIMEOUT);
    stream.set_write_timeout(Some(OVERLOAD_READ_TIMEOUT))?;
    http::respond(stream, 503, "text/plain", b"too many connections\n")
}

fn spawn_connection(
    stream: TcpStream,
    shared: &Arc<Shared>,
    refuse: &std::sync::mpsc::SyncSender<TcpStream>,
) -> io::Result<()> {
    // Accepted sockets inherit non-blocking mode on some platforms.
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(IO_TIMEOUT))?;
    stream.set_write_timeout(Some(IO_TIMEOUT))?;
    stream.set_nodelay(true)?;
    let mut connections = shared.connections();
    connections.threads.retain(|t| !t.is_finished());
    if connections.open.len() >= MAX_CONNECTIONS {
        drop(connections);
        // A full queue: closed unanswered rather than waited for.
        let _ = refuse.try_send(stream);
        return Ok(());
    }
    let id = connections.next_id;
    connections.next_id += 1;
    connections.open.insert(id, stream.try_clone()?);
    let thread_shared = Arc::clone(shared);
    let spawned = thread::Builder::new()
        .name("view-conn".into())
        .spawn(move || {
            let mut stream = stream;
            // Errors here are a client going away or sending garbage;
            // either way the connection is over and the server goes on.
            let _ = serve(&mut stream, &thread_shared);
            let _ = stream.shutdown(Shutdown::Both);
            thread_shared.connections().open.remove(&id);
        });
    match spawned {
        Ok(thread) => {
            connections.threads.push(thread);
            Ok(())
        }
        Err(e) => {
            connections.open.remove(&id);
            Err(e)
        }
    }
}

fn serve(stream: &mut TcpStream, shared: &Shared) -> io::Result<()> {
    let request = match http::read_request(stream, Instant::now() + IO_TIMEOUT) {
        Ok(request) => request,
        Err(e) if e.kind() == io::ErrorKind::InvalidData => {
            return http::respond(stream, 400, "text/plain", b"bad request\n");
        }
        Err(e) => return Err(e),
    };
    if request.method != "GET" {
        return http::respond(stream, 405, "text/plain", b"only GET is served\n");
    }
    match request.path.as_str() {
        "/" | "/index.html" => {
            http::respond(stream, 200, "text/html; charset=utf-8", PAGE.as_bytes())
        }
        "/info" => http::respond(stream, 200, "application/json", shared.info_json.as_bytes()),
        "/events" => {
            let focus = request.query("focus").and_then(|v| v.parse().ok());
            stream_events(stream, shared, focus)
        }
        _ => http::respond(stream, 404, "text/plain", b"not found\n"),
    }
}

/// Sends frames until the client goes away or the server stops.
fn stream_events(
    stream: &mut TcpStream,
    shared: &Shared,
    focus: Option<AgentId>,
) -> io::Result<()> {
    http::start_event_stream(stream)?;
    let mut sent_published = 0;
    let mut next_log_seq = {
        let latest = shared.latest();
        latest.next_log_seq.saturating_sub(LOG_REPLAY as u64)
    };
    let mut last_send: Option<Instant> = None;
    loop {
        if let Some(sent_at) = last_send {
            let since = sent_at.elapsed();
            if since < SEND_INTERVAL {
                thread::sleep(SEND_INTERVAL - since);
            }
        }
        let next = {
            let latest = shared.latest();
            let (latest, _) = shared
                .changed
                .wait_timeout_while(latest, KEEPALIVE_INTERVAL, |l| {
                    l.published == sent_published && !shared.stopping()
                })
                .unwrap_or_else(|e| e.into_inner());
            if shared.stopping() {
                return Ok(());
            }
            match &latest.snapshot {
                Some(snapshot) if latest.published != sent_published => Some((
                    Arc::clone(snapshot),
                    latest.published,
                    latest.log_since(next_log_seq),
                )),
                _ => None,
            }
        };
        match next {
            Some((snapshot, published, events)) => {
                if let Some(last) = events.last() {
                    next_log_seq = last.seq + 1;
                }
                let json = wire::encode(&snapshot, &shared.ids, published, &events, focus);
                write!(stream, "data: {json}\n\n")?;
                stream.flush()?;
                sent_published = published;
                last_send = Some(Instant::now());
            }
            None => {
                stream.write_all(b": keepalive\n\n")?;
                stream.flush()?;
            }
        }
    }
}
