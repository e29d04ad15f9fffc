//! `swarm ctl RUN_ID ...`: live control of a running swarm. The launcher
//! listens on a Unix socket beside its registry entry
//! (`/tmp/swarm-runs/RUN_ID.sock`); a request is one line of text
//! (`status`, `kill ID|localizer|world`, `restart ID|localizer`,
//! `misbehave ID MODE`, `honest ID`, `stop`), the answer one line of JSON
//! ([`Reply`]). Faults go through the world, which carries them out between
//! two ticks, so the answer comes when they are done.

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarm_common::AgentId;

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
    pub processes: Vec<ProcessStatus>,
    pub agents: Vec<AgentStatus>,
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
}

/// The socket of run `run_id`.
pub fn socket_path(run_id: &str) -> PathBuf {
    crate::registry::dir().join(format!("{run_id}.sock"))
}

/// The launcher's end: accepts requests without blocking its loop.
pub struct Server {
    listener: UnixListener,
    path: PathBuf,
}

impl Server {
    pub fn bind(run_id: &str) -> Result<Self> {
        let path = socket_path(run_id);
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
        }
        // A socket file left by a SIGKILLed launcher of the same run id.
        let _ = std::fs::remove_file(&path);
        let listener =
            UnixListener::bind(&path).with_context(|| format!("listen on {}", path.display()))?;
        listener.set_nonblocking(true)?;
        Ok(Self { listener, path })
    }

    /// The next waiting request, if any: its text and the connection to
    /// answer on.
    pub fn accept(&self) -> Option<(String, UnixStream)> {
        let (stream, _) = self.listener.accept().ok()?;
        stream.set_nonblocking(false).ok()?;
        // Clients write their line at once; a slow one must not hold up
        // the launcher's loop (and the world waiting on it) for long.
        stream
            .set_read_timeout(Some(Duration::from_millis(200)))
            .ok()?;
        let mut line = String::new();
        BufReader::new(&stream).read_line(&mut line).ok()?;
        Some((line.trim().to_string(), stream))
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Sends `reply` on `stream` (a client that went away is not an error).
pub fn answer(mut stream: UnixStream, reply: &Reply) {
    let Ok(mut text) = serde_json::to_string(reply) else {
        return;
    };
    text.push('\n');
    let _ = stream.write_all(text.as_bytes());
}

/// How long the client waits for an answer: a restart may wait for a
/// process to start and a checkpoint to load.
const CLIENT_TIMEOUT: Duration = Duration::from_secs(60);

/// The client: sends `request` to run `run_id` and returns the answer.
pub fn request(run_id: &str, request: &str) -> Result<Reply> {
    let path = socket_path(run_id);
    let known = crate::registry::running();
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
    BufReader::new(&stream)
        .read_line(&mut line)
        .with_context(|| format!("read the answer of swarm `{run_id}`"))?;
    if line.is_empty() {
        bail!(
            "swarm `{run_id}` closed the connection without an answer after {:.1} s (did it end?)",
            started.elapsed().as_secs_f64()
        );
    }
    serde_json::from_str(&line).with_context(|| format!("bad answer from swarm `{run_id}`: {line}"))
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
