//! `swarm run`: the swarm as separate OS processes over iceoryx2. Starts the
//! world, the camera-localizer and one agent per robot, supervises them,
//! collects the summary and, whatever happens (success, Ctrl-C, a child's
//! failure), ends every child it started, by pid, and removes the run's
//! shared-memory files.
//!
//! `procs` starts, kills, reaps and watches the children; `world` is what
//! the launcher knows of the world and how it acts on its messages;
//! `ctl_bridge` answers `swarm ctl` or forwards a request to the world.

use crate::ctl::{AgentStatus, CtlRequest, ProcessStatus, Reply, Status};
use crate::summary::Summary;
use crate::supervise::{Decision, Supervisor};
use anyhow::{Context, Result, bail};
use std::fs::File;
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::net::UnixStream;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarm_common::AgentId;
use swarm_common::scenario::{ProcessKind, Scenario, Target};
use swarm_common::snapshot::{LiveStatus, RunMode};
use transport::RunId;
use transport::control::{ChannelError, FromWorld, Outbox, ProcessRequest, ToWorld, WorldCommand};

mod ctl_bridge;
mod procs;
mod world;

use ctl_bridge::{CtlAction, handle_ctl};
use procs::{Cleaner, Killed, Swarm, carry_out, tail, world_died};
use world::{Asked, Launcher, PendingCtl, WorldSeen};

/// The three binaries a swarm is made of.
#[derive(Clone, Debug)]
pub struct Binaries {
    pub world: PathBuf,
    pub localizer: PathBuf,
    pub agent: PathBuf,
}

impl Binaries {
    /// The binaries in `dir`, or next to the running `swarm` executable.
    pub fn find(dir: Option<&Path>) -> Result<Self> {
        let dir = match dir {
            Some(d) => d.to_path_buf(),
            None => std::env::current_exe()
                .context("locate the swarm executable")?
                .parent()
                .context("the swarm executable has no directory")?
                .to_path_buf(),
        };
        let found = Self {
            world: dir.join("world"),
            localizer: dir.join("camera-localizer"),
            agent: dir.join("agent"),
        };
        for path in [&found.world, &found.localizer, &found.agent] {
            if !path.is_file() {
                bail!(
                    "{} not found (build the workspace: `cargo build --release --workspace`, or point --bin-dir at the binaries)",
                    path.display()
                );
            }
        }
        Ok(found)
    }

    /// `swarm-bridge`, beside the world's binary (only runs with remote
    /// agents need it).
    pub fn bridge(&self) -> Result<PathBuf> {
        let path = self.world.with_file_name("swarm-bridge");
        if !path.is_file() {
            bail!(
                "{} not found (build it: `cargo build --release -p swarm-bridge`, or point --bin-dir at it)",
                path.display()
            );
        }
        Ok(path)
    }
}

/// What to run and how.
#[derive(Clone, Debug)]
pub struct RunOptions {
    pub run_id: RunId,
    pub mode: RunMode,
    pub out: PathBuf,
    pub binaries: Binaries,
    /// Echo the world's once-a-second status line on the terminal.
    pub progress: bool,
    /// Have the world write `OUT/recording.mcap`.
    pub record: bool,
    /// With `record`: the agents' sensor channels too.
    pub record_sensors: bool,
    /// Have the world serve the live view on this address.
    pub view: Option<std::net::SocketAddr>,
    /// Have the world serve the recording's channels to Foxglove here.
    pub foxglove: Option<std::net::SocketAddr>,
    /// Where to listen for `swarm ctl` (in the checked registry directory;
    /// the caller has registered the run).
    pub ctl_socket: PathBuf,
    /// Agents on another host, behind a pair of `swarm-bridge`s.
    pub remote: Option<RemoteAgents>,
}

/// The iceoryx2 domain that remote processes get unless told otherwise.
pub const DEFAULT_REMOTE_DOMAIN: &str = "remote";

/// Agents that run on another host than the world, each side of the link
/// with its own iceoryx2 domain and a `swarm-bridge` joining the two.
#[derive(Clone, Debug)]
pub struct RemoteAgents {
    pub ids: Vec<AgentId>,
    /// The command prefix that runs a program on the remote host (`ip netns
    /// exec NS`, `ssh HOST`); the binaries, the scenario and the run
    /// directory must be at the same paths there.
    pub exec: Vec<String>,
    /// The remote host's iceoryx2 domain.
    pub domain: String,
    /// The Zenoh endpoint the world host's bridge listens on and the remote
    /// one connects to.
    pub endpoint: String,
    pub bridge: PathBuf,
}

/// Why `--remote-agents` and its companions cannot be used.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RemoteError {
    #[error("--remote-agents: agent {0} is not in the scenario (its agents are {1:?})")]
    UnknownAgent(AgentId, Vec<AgentId>),
    #[error("--remote-agents: agent {0} is given twice")]
    Duplicate(AgentId),
    #[error(
        "--remote-agents needs --remote-exec PREFIX: the command that starts a program on the \
         other host, e.g. 'ip netns exec NS' or 'ssh HOST'"
    )]
    MissingExec,
    #[error("--remote-domain {0:?}: use 1 to 16 characters from A-Z a-z 0-9 - _")]
    BadDomain(String),
    #[error(
        "--remote-domain {0:?} is this host's own iceoryx2 domain: the two sides of the \
         bridge must not share their files"
    )]
    SameDomain(String),
}

impl RemoteAgents {
    /// Checks the remote agents against the scenario's and splits the prefix
    /// on whitespace.
    pub fn new(
        ids: &[AgentId],
        scenario_ids: &[AgentId],
        exec: Option<&str>,
        domain: &str,
        endpoint: String,
        bridge: PathBuf,
    ) -> Result<Self, RemoteError> {
        for (k, id) in ids.iter().enumerate() {
            if !scenario_ids.contains(id) {
                return Err(RemoteError::UnknownAgent(*id, scenario_ids.to_vec()));
            }
            if ids[..k].contains(id) {
                return Err(RemoteError::Duplicate(*id));
            }
        }
        let exec: Vec<String> = exec
            .unwrap_or_default()
            .split_whitespace()
            .map(str::to_string)
            .collect();
        if exec.is_empty() {
            return Err(RemoteError::MissingExec);
        }
        if !transport::run::valid_domain(domain) {
            return Err(RemoteError::BadDomain(domain.to_string()));
        }
        if std::env::var(transport::run::DOMAIN_ENV).ok().as_deref() == Some(domain) {
            return Err(RemoteError::SameDomain(domain.to_string()));
        }
        Ok(Self {
            ids: ids.to_vec(),
            exec,
            domain: domain.to_string(),
            endpoint,
            bridge,
        })
    }

    /// `program args` as started on the remote host, in its domain.
    fn command(&self, program: &Path, args: &[String]) -> (PathBuf, Vec<String>) {
        let mut all: Vec<String> = self.exec[1..].to_vec();
        all.extend([
            "env".to_string(),
            format!("{}={}", transport::run::DOMAIN_ENV, self.domain),
            program.display().to_string(),
        ]);
        all.extend(args.iter().cloned());
        (PathBuf::from(&self.exec[0]), all)
    }

    /// The arguments both bridges share.
    fn bridge_args(&self, run: &RunId, scenario_ids: &[AgentId]) -> Vec<String> {
        let list = |ids: &[AgentId]| {
            ids.iter()
                .map(|a| a.to_string())
                .collect::<Vec<_>>()
                .join(",")
        };
        vec![
            "--run-id".into(),
            run.as_str().into(),
            "--agents".into(),
            list(scenario_ids),
            "--remote".into(),
            list(&self.ids),
        ]
    }
}

/// What the launcher's loop waits for, all on one queue.
enum Event {
    /// A message from the world, or the end of its channel.
    World(Result<FromWorld, ChannelError>),
    /// A child exited (not reaped yet: [`Swarm::reap`] does).
    Exited,
    /// A `swarm ctl` request.
    Ctl(CtlRequest, crate::ctl::Responder),
}

/// How long the world may take to answer a forwarded `swarm ctl` request.
const CTL_TIMEOUT: Duration = Duration::from_secs(45);

/// A clean exit this long before the world's end is the end of the run,
/// not a process quitting early.
const CLEAN_EXIT_GRACE: Duration = Duration::from_secs(2);

/// Longest wait of the loop for an event: the timers (restarts due, ctl
/// deadlines, the stall watch, the clean-exit grace) and Ctrl-C are
/// looked at at least this often.
const LOOP_WAKE: Duration = Duration::from_millis(100);

/// Writes the run's scenario, starts the world (with its end of the
/// control channel), the localizer and every agent; returns them and the
/// launcher's end of the channel.
fn start(
    scenario: &Scenario,
    options: &RunOptions,
    events: mpsc::Receiver<Event>,
    events_tx: mpsc::Sender<Event>,
) -> Result<(Swarm, UnixStream)> {
    let logs = options.out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("create {}", logs.display()))?;
    let scenario_path = options.out.join("scenario.toml");
    let text = toml::to_string(scenario).context("serialise the scenario")?;
    std::fs::write(&scenario_path, text)
        .with_context(|| format!("write {}", scenario_path.display()))?;

    let run_id = options.run_id.as_str().to_string();
    let scenario_arg = scenario_path.display().to_string();
    let common = [
        "--run-id".to_string(),
        run_id.clone(),
        "--scenario".to_string(),
        scenario_arg,
    ];
    // `crate::out::prepare` has made sure it holds only what a run writes.
    let checkpoints = options.out.join("checkpoints");
    let _ = std::fs::remove_dir_all(&checkpoints);
    let mut agent_args = common.to_vec();
    agent_args.extend(["--checkpoint-dir".into(), checkpoints.display().to_string()]);
    let mut swarm = Swarm {
        run_id: options.run_id.clone(),
        procs: Vec::new(),
        events,
        events_tx: events_tx.clone(),
        agent_program: options.binaries.agent.clone(),
        agent_args,
        localizer_program: options.binaries.localizer.clone(),
        localizer_args: common.to_vec(),
        logs: logs.clone(),
        remote: options.remote.clone(),
        bridges: Vec::new(),
    };
    let (launcher_end, world_end) =
        transport::control::pair().context("make the world's control channel")?;
    transport::control::spawn_reader(
        launcher_end
            .try_clone()
            .context("clone the control channel")?,
        events_tx,
        Event::World,
    )
    .context("start the control channel's reader")?;
    let mut world_args = common.to_vec();
    world_args.extend([
        "--mode".into(),
        options.mode.as_str().into(),
        "--out".into(),
        options.out.display().to_string(),
        "--control-fd".into(),
        world_end.as_raw_fd().to_string(),
    ]);
    if options.record {
        world_args.push("--record".into());
        if options.record_sensors {
            world_args.push("--record-sensors".into());
        }
    }
    if let Some(addr) = options.view {
        world_args.extend(["--view".into(), addr.to_string()]);
    }
    if let Some(addr) = options.foxglove {
        world_args.extend(["--foxglove".into(), addr.to_string()]);
    }
    let world_fd = Some(world_end.as_raw_fd());
    swarm.spawn(
        "world".into(),
        None,
        &options.binaries.world,
        &world_args,
        world_fd,
    )?;
    // Only the world holds its end now, so its exit ends the channel.
    drop(world_end);
    swarm.spawn_target(Target::Process(ProcessKind::Localizer), None)?;
    if let Some(remote) = &options.remote {
        spawn_bridges(&mut swarm, remote, &options.run_id, &scenario.agent_ids())?;
    }
    for id in scenario.agent_ids() {
        swarm.spawn_target(Target::Agent(id), None)?;
    }
    Ok((swarm, launcher_end))
}

/// Starts the bridge on this host (it listens) and the one on the remote
/// host (it connects); neither is a robot, so neither has a target.
fn spawn_bridges(
    swarm: &mut Swarm,
    remote: &RemoteAgents,
    run: &RunId,
    scenario_ids: &[AgentId],
) -> Result<()> {
    let mut here = remote.bridge_args(run, scenario_ids);
    here.extend([
        "--side".into(),
        "world".into(),
        "--listen".into(),
        remote.endpoint.clone(),
    ]);
    let mut there = remote.bridge_args(run, scenario_ids);
    there.extend([
        "--side".into(),
        "agents".into(),
        "--connect".into(),
        remote.endpoint.clone(),
    ]);
    let (program, args) = remote.command(&remote.bridge, &there);
    swarm.bridges = vec![
        BridgeCommand {
            name: "bridge-world".into(),
            program: remote.bridge.clone(),
            args: here,
        },
        BridgeCommand {
            name: AGENTS_BRIDGE.into(),
            program,
            args,
        },
    ];
    for b in swarm.bridges.clone() {
        swarm.spawn(b.name, None, &b.program, &b.args, None)?;
    }
    Ok(())
}

/// How a bridge is started (again).
#[derive(Clone, Debug)]
pub(super) struct BridgeCommand {
    pub(super) name: String,
    pub(super) program: PathBuf,
    pub(super) args: Vec<String>,
}

/// A bridge that failed mid-run is started again after this (its first
/// failure after running well), doubled for each quick failure in a row up
/// to [`BRIDGE_BACKOFF_MAX`]: the link it serves may come back at any
/// time, so it is never given up on.
const BRIDGE_BACKOFF: Duration = Duration::from_millis(500);
const BRIDGE_BACKOFF_MAX: Duration = Duration::from_secs(8);
/// The remote host's bridge is started again no sooner than this: twice
/// the silence after which an agent looks for its world (1 s).
const AGENTS_BRIDGE_MIN_DELAY: Duration = Duration::from_secs(2);
const AGENTS_BRIDGE: &str = "bridge-agents";
/// A remote agent that stops cleanly within this of its host's bridge
/// ending stopped with it, and is started again after
/// [`REMOTE_AGENT_RESTART`] (by then the bridge is back) whatever the
/// agents' restart policy; otherwise the supervisor decides.
const REMOTE_AGENT_STOPS_WITHIN: Duration = Duration::from_secs(10);
const REMOTE_AGENT_RESTART: Duration = Duration::from_secs(2);
/// A bridge that ran this long before it failed is not failing quickly:
/// its backoff starts again from [`BRIDGE_BACKOFF`].
const BRIDGE_RAN_WELL: Duration = Duration::from_secs(10);

/// What the supervision of ended processes keeps between two looks.
struct Ends {
    supervisor: Supervisor,
    /// Supervised restarts and when they are due.
    restart_queue: Vec<(Target, Instant)>,
    /// Bridges to start again (by name) and when; the quick failures in a
    /// row of each, for its backoff.
    bridge_restarts: Vec<(String, Instant)>,
    bridge_failures: std::collections::HashMap<String, u32>,
    /// When the remote host's bridge last ended.
    agents_bridge_ended: Option<Instant>,
    agent_failures: Vec<String>,
    started: Instant,
}

/// Looks at every child that has ended since the last look: a kill that
/// was asked for is no failure, a world waiting for it is told it is gone,
/// and the supervisor decides whether it comes back. A process failing
/// before the swarm ticks ends the run.
fn judge_ended(
    l: &Launcher,
    swarm: &mut Swarm,
    ends: &mut Ends,
    now: Instant,
    world_done: bool,
) -> Result<()> {
    for k in 1..swarm.procs.len() {
        let p = &swarm.procs[k];
        let Some((status, exited_at)) = p.unjudged() else {
            continue;
        };
        if p.killed == Killed::OnRequest {
            swarm.procs[k].judge();
            continue;
        }
        // A process that a restart has already replaced.
        let superseded = swarm.procs[k + 1..].iter().any(|q| q.target == p.target);
        if !p.gone_reported
            && !superseded
            && let Some(t) = p.target
        {
            // A world waiting for this process to be ready stops waiting.
            let _ = l.to_world.send(ToWorld::Gone(t));
            swarm.procs[k].gone_reported = true;
        }
        let p = &swarm.procs[k];
        if !l.world.ticking {
            let (name, log) = (p.name.clone(), p.log.clone());
            swarm.terminate(Duration::from_secs(3));
            bail!(
                "{name} failed ({status}); its log ({}) ends with:\n{}",
                log.display(),
                tail(&log, 10)
            );
        }
        let hung = p.killed == Killed::Hung;
        let failure = hung || !status.success();
        // Every process exits cleanly when the run ends, a little before
        // the world does: a clean exit is judged after a grace period.
        if !failure && now - exited_at < CLEAN_EXIT_GRACE {
            continue;
        }
        // A remote agent stops cleanly when it loses its host's bridge (its
        // world there). That is not its failure: it comes back once the
        // bridge does, whatever the agents' restart policy.
        let remote = p
            .target
            .and_then(Target::agent)
            .is_some_and(|id| swarm.remote.as_ref().is_some_and(|r| r.ids.contains(&id)));
        let with_its_bridge = ends
            .agents_bridge_ended
            .is_some_and(|at| exited_at.saturating_duration_since(at) < REMOTE_AGENT_STOPS_WITHIN);
        if remote && with_its_bridge && !failure && !world_done && !superseded {
            let (name, target) = (p.name.clone(), p.target.expect("an agent"));
            swarm.procs[k].judge();
            tracing::warn!(
                "{name} stopped: it lost its host's bridge; starting it again in {:.1} s",
                REMOTE_AGENT_RESTART.as_secs_f64()
            );
            ends.restart_queue
                .push((target, now + REMOTE_AGENT_RESTART));
            continue;
        }
        let how = if hung {
            "hung: killed for silence".to_string()
        } else {
            status.to_string()
        };
        let failure_note = format!(
            "{} ({how}) at {:.1} s",
            p.name,
            ends.started.elapsed().as_secs_f64()
        );
        let Some(target) = p.target else {
            // A bridge: while it is down the world finds its remote agents
            // lost (their robots stop); they come back with it.
            let name = p.name.clone();
            let ran = exited_at.saturating_duration_since(p.started);
            swarm.procs[k].judge();
            if name == AGENTS_BRIDGE {
                ends.agents_bridge_ended = Some(exited_at);
            }
            // A clean exit is the end of the run: the bridge carried the stop.
            if failure && !world_done && !superseded_bridge(swarm, k) {
                let quick = ends.bridge_failures.entry(name.clone()).or_default();
                *quick = if ran >= BRIDGE_RAN_WELL {
                    0
                } else {
                    *quick + 1
                };
                let mut delay = BRIDGE_BACKOFF
                    .saturating_mul(1 << (*quick).min(8))
                    .min(BRIDGE_BACKOFF_MAX);
                if name == AGENTS_BRIDGE {
                    // Its agents must have found their world gone and
                    // stopped first: a process that lived on would talk to
                    // the new bridge's services through the old one's
                    // answer count.
                    delay = delay.max(AGENTS_BRIDGE_MIN_DELAY);
                }
                tracing::warn!(
                    "{failure_note}; its remote agents cannot be reached until it is back: starting it again in {:.1} s",
                    delay.as_secs_f64()
                );
                ends.bridge_restarts.push((name, now + delay));
            }
            continue;
        };
        swarm.procs[k].judge();
        if world_done {
            continue;
        }
        if failure && !ends.agent_failures.contains(&failure_note) {
            ends.agent_failures.push(failure_note.clone());
        }
        if superseded {
            tracing::warn!("{failure_note}; already replaced by a restart");
            continue;
        }
        let at = ends.started.elapsed().as_secs_f64();
        match ends.supervisor.ended(target, at, failure) {
            Decision::RestartAt(when) => {
                tracing::warn!("{failure_note}; restarting it in {:.2} s", when - at);
                ends.restart_queue
                    .push((target, ends.started + Duration::from_secs_f64(when)));
            }
            Decision::GiveUp => tracing::warn!(
                "{failure_note}; past its restart intensity ({} in {} s): left down as failed",
                l.scenario.supervision.max_restarts,
                l.scenario.supervision.window
            ),
            Decision::LeaveDown => tracing::warn!("{failure_note}; left down"),
        }
    }
    Ok(())
}

/// Whether bridge `k` has been started again since it ended.
fn superseded_bridge(swarm: &Swarm, k: usize) -> bool {
    swarm.procs[k + 1..]
        .iter()
        .any(|q| q.name == swarm.procs[k].name)
}

/// After the world's end: reads what it still said, answers the `swarm
/// ctl` requests still waiting, and waits for the other processes to exit
/// before their files go. Returns the world's results, if it sent them.
fn wind_down(
    mut l: Launcher,
    mut swarm: Swarm,
    mut cleaner: Cleaner,
    ctl_server: crate::ctl::Server,
    options: &RunOptions,
    started: Instant,
) -> Option<Box<Summary>> {
    l.progress.clear();
    if options.progress && transport::logging::PROGRESS_LINE_SHOWN.swap(false, Ordering::Relaxed) {
        eprint!("\r\x1b[2K");
    }
    // The world's last answers (`stop`'s) are in its channel before its
    // end: read up to the end.
    let until = Instant::now() + Duration::from_secs(5);
    while !l.world.closed {
        let left = until.saturating_duration_since(Instant::now());
        match swarm.events.recv_timeout(left) {
            Ok(Event::World(message)) => l.on_world(message, &mut swarm, &mut cleaner),
            Ok(Event::Ctl(_, stream)) => {
                crate::ctl::answer(stream, &Reply::error("the run is ending"))
            }
            Ok(Event::Exited) => {}
            Err(_) => break,
        }
    }
    l.asked.fail_all("the run ended");
    drop(ctl_server);
    swarm.wait_exits(Instant::now() + Duration::from_secs(5));
    // Before the run's files go: it may be removing some of them.
    cleaner.cancel();
    drop(swarm);
    let mut summary = l.world.summary?;
    // Read here: a `Ready` can still have been queued above.
    summary.startup_wall_time_s = l.world.ready_at.map(|t| (t - started).as_secs_f64());
    Some(summary)
}

/// Runs `scenario` as separate processes and returns its summary.
pub fn run(scenario: &Scenario, options: &RunOptions, interrupted: &AtomicBool) -> Result<Summary> {
    let started = Instant::now();
    let (events_tx, events) = mpsc::channel();
    let server = crate::ctl::Server::bind(&options.ctl_socket, events_tx.clone(), Event::Ctl)?;
    let (mut swarm, launcher_end) = start(scenario, options, events, events_tx)?;
    let run_id = options.run_id.as_str();
    let mut l = Launcher {
        scenario,
        options,
        to_world: Outbox::new(launcher_end).context("start the control channel's writer")?,
        world: WorldSeen::new(scenario),
        asked: Asked::default(),
        progress: crate::progress::Progress::new(options.progress),
    };
    let mut last_line = Instant::now();
    let mut ends = Ends {
        supervisor: Supervisor::new(&scenario.supervision),
        restart_queue: Vec::new(),
        bridge_restarts: Vec::new(),
        bridge_failures: Default::default(),
        agents_bridge_ended: None,
        agent_failures: Vec::new(),
        started,
    };
    let mut cleaner = Cleaner::new(&options.run_id);

    loop {
        if interrupted.load(Ordering::Relaxed) {
            swarm.terminate(Duration::from_secs(3));
            bail!("interrupted; every process of run {run_id} was stopped");
        }
        match swarm.events.recv_timeout(LOOP_WAKE) {
            Ok(Event::World(message)) => l.on_world(message, &mut swarm, &mut cleaner),
            Ok(Event::Ctl(request, stream)) => {
                match handle_ctl(&request, &l, &mut swarm, &ends.supervisor) {
                    CtlAction::Reply(reply) => crate::ctl::answer(stream, &reply),
                    CtlAction::Forward(command) => match l.asked.send(&l.to_world, command) {
                        Ok(seq) => l.asked.ctl.push(PendingCtl {
                            stream,
                            seq,
                            deadline: Instant::now() + CTL_TIMEOUT,
                        }),
                        Err(_) => {
                            crate::ctl::answer(stream, &Reply::error("the world is not running"))
                        }
                    },
                }
            }
            // Exits are reaped below; a timeout only lets the timers run.
            Ok(Event::Exited) | Err(_) => {}
        }
        cleaner.poll();
        swarm.reap();

        let world_done = swarm.procs[0].status();
        if let Some(status) = world_done.filter(|s| !s.success()) {
            l.asked.fail_all("the world ended before it answered");
            return Err(world_died(&mut swarm, status, &l.world));
        }
        let now = Instant::now();
        if world_done.is_none() && l.world.stalled(now) {
            let tick = l.world.last_tick("before its first tick");
            let log = swarm.procs[0].log.clone();
            swarm.terminate(Duration::from_secs(3));
            bail!(
                "the world made no progress for {:.0} s ({tick}): it and every other process of run {run_id} were stopped; no summary was written. The world's log ({}) ends with:\n{}",
                l.world.stall_limit.as_secs_f64(),
                log.display(),
                tail(&log, 5)
            );
        }
        judge_ended(&l, &mut swarm, &mut ends, now, world_done.is_some())?;
        if world_done.is_some() {
            break; // the world finished; the others stop on its stop event
        }
        // Due restarts go through the world, which joins them between ticks.
        let (due, later): (Vec<_>, Vec<_>) =
            ends.restart_queue.drain(..).partition(|(_, at)| *at <= now);
        ends.restart_queue = later;
        for (t, _) in due {
            match l.asked.send(&l.to_world, WorldCommand::Restart(t)) {
                Ok(seq) => l.asked.restarts.push((seq, t)),
                Err(e) => tracing::warn!("supervised restart of {t}: {e}"),
            }
        }
        let (due, later): (Vec<_>, Vec<_>) = ends
            .bridge_restarts
            .drain(..)
            .partition(|(_, at)| *at <= now);
        ends.bridge_restarts = later;
        for (name, _) in due {
            let b = swarm.bridges.iter().find(|b| b.name == name).cloned();
            if let Some(b) = b
                && let Err(e) = swarm.spawn(b.name, None, &b.program, &b.args, None)
            {
                tracing::error!("{name} cannot be started again: {e:#}");
            }
        }
        l.asked.expire(now);
        if options.progress
            && options.mode != RunMode::Lockstep
            && last_line.elapsed() >= Duration::from_secs(1)
        {
            last_line = Instant::now();
            l.show_status_line();
        }
    }
    let Some(mut summary) = wind_down(l, swarm, cleaner, server, options, started) else {
        bail!(
            "the world ended without sending the run's results (its log is in {})",
            options.out.join("logs").display()
        );
    };
    summary.agent_failures = ends.agent_failures;
    summary.supervision = ends.supervisor.records().to_vec();

    summary.wall_time_s = started.elapsed().as_secs_f64();
    summary.speed_x_realtime = summary.ticks as f64 * summary.dt / summary.wall_time_s.max(1e-9);
    Ok(*summary)
}
