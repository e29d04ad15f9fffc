//! `swarm run`: the swarm as separate OS processes over iceoryx2. Starts the
//! world, the camera-localizer and one agent per robot, supervises them,
//! collects the summary and, whatever happens (success, Ctrl-C, a child's
//! failure), ends every child it started, by pid, and removes the run's
//! shared-memory files.

use crate::ctl::{AgentStatus, CtlRequest, ProcessStatus, Reply, Status};
use crate::summary::{self, Summary};
use crate::supervise::{Decision, Supervisor};
use anyhow::{Context, Result, bail};
use std::fs::File;
use std::os::fd::{AsRawFd, RawFd};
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
    /// Have the world serve the live view on this address.
    pub view: Option<std::net::SocketAddr>,
    /// Have the world serve the recording's channels to Foxglove here.
    pub foxglove: Option<std::net::SocketAddr>,
    /// Where to listen for `swarm ctl` (in the checked registry directory;
    /// the caller has registered the run).
    pub ctl_socket: PathBuf,
}

/// A child process of this run, with the name errors use for it.
struct Proc {
    name: String,
    /// What events and `swarm ctl` call it; None for the world.
    target: Option<Target>,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
    /// Killed because the scenario or `swarm ctl` said so (not a failure).
    killed_on_request: bool,
    /// Killed by the world because it was alive but silent (a failure).
    hung: bool,
    /// Its end has been looked at by the supervisor.
    handled: bool,
    /// The world has been told it ended ([`ToWorld::Gone`]).
    gone_reported: bool,
    exited_at: Option<Instant>,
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

/// Everything the run started; dropping it ends what is still running and
/// removes the run's shared-memory files, also when the run fails.
struct Swarm {
    run_id: RunId,
    procs: Vec<Proc>,
    /// The loop's queue; a thread per child sends its exit here.
    events: mpsc::Receiver<Event>,
    events_tx: mpsc::Sender<Event>,
    /// How to start an agent or the localizer again: its program, the
    /// arguments all share, and where logs go.
    agent_program: PathBuf,
    agent_args: Vec<String>,
    localizer_program: PathBuf,
    localizer_args: Vec<String>,
    logs: PathBuf,
}

impl Swarm {
    /// Starts a process (keeping `inherit` open across its exec); a process
    /// started again under the same name keeps its earlier logs
    /// (`NAME.restart-K.log`).
    fn spawn(
        &mut self,
        name: String,
        target: Option<Target>,
        program: &Path,
        args: &[String],
        inherit: Option<RawFd>,
    ) -> Result<()> {
        let starts = self.procs.iter().filter(|p| p.name == name).count();
        let log_name = match starts {
            0 => name.clone(),
            k => format!("{name}.restart-{k}"),
        };
        let log = self.logs.join(format!("{log_name}.log"));
        let out = File::create(&log).with_context(|| format!("create {}", log.display()))?;
        let err = out.try_clone()?;
        let mut cmd = Command::new(program);
        cmd.args(args)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            // Own process group: a Ctrl-C at the terminal reaches the launcher
            // only, which then ends the children in order.
            .process_group(0);
        // SAFETY: prctl is async-signal-safe; it only asks the kernel to
        // SIGKILL the child when the launcher dies, so nothing outlives it.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                match inherit {
                    Some(fd) => transport::control::inheritable(fd),
                    None => Ok(()),
                }
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("start {name} ({})", program.display()))?;
        watch_exit(child.id(), self.events_tx.clone())?;
        self.procs.push(Proc {
            name,
            target,
            child,
            log,
            status: None,
            killed_on_request: false,
            hung: false,
            handled: false,
            gone_reported: false,
            exited_at: None,
        });
        Ok(())
    }

    fn spawn_target(&mut self, t: Target, restart_tick: Option<u64>) -> Result<()> {
        match t {
            Target::Agent(id) => {
                let mut args = self.agent_args.clone();
                args.extend(["--id".into(), id.to_string()]);
                if let Some(tick) = restart_tick {
                    args.extend(["--restart-tick".into(), tick.to_string()]);
                }
                let program = self.agent_program.clone();
                self.spawn(format!("agent-{id}"), Some(t), &program, &args, None)
            }
            Target::Process(ProcessKind::Localizer) => {
                let (program, args) = (self.localizer_program.clone(), self.localizer_args.clone());
                self.spawn("camera-localizer".into(), Some(t), &program, &args, None)
            }
        }
    }

    /// The running process of `t`, if any.
    fn live(&mut self, t: Target) -> Option<&mut Proc> {
        self.procs
            .iter_mut()
            .find(|p| p.target == Some(t) && p.status.is_none())
    }

    /// SIGKILLs a child by pid and reaps it.
    fn kill(p: &mut Proc) {
        let _ = p.child.kill();
        p.status = p.child.wait().ok();
        p.exited_at = Some(Instant::now());
    }

    /// SIGTERM to every child still running, then SIGKILL after `grace`.
    fn terminate(&mut self, grace: Duration) {
        for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
            // SAFETY: kill(2) on the pid of a child we started and have not reaped.
            unsafe { libc::kill(p.child.id() as libc::pid_t, libc::SIGTERM) };
        }
        self.wait_exits(Instant::now() + grace);
        for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
            Self::kill(p);
        }
    }

    /// Waits until every child has exited, or `until`. What else arrives
    /// meanwhile is dropped: only the end of a run waits like this.
    fn wait_exits(&mut self, until: Instant) {
        while self.reap() < self.procs.len() {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return;
            }
            let _ = self.events.recv_timeout(left);
        }
    }

    /// Collects exit statuses; returns how many children have exited.
    fn reap(&mut self) -> usize {
        for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
            if let Ok(Some(s)) = p.child.try_wait() {
                p.status = Some(s);
                p.exited_at = Some(Instant::now());
            }
        }
        self.procs.iter().filter(|p| p.status.is_some()).count()
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        self.terminate(Duration::from_secs(3));
        let _ = transport::remove_run_files(&self.run_id);
    }
}

/// Carries out one of the world's requests ([`ProcessRequest`]): kill
/// (SIGKILL by pid, reap), hung (the same, as a failure), restart (start it
/// again, joining at a tick). The answer tells the world it is done; for a
/// kill that is as soon as the process is reaped. Cleaning up the dead node
/// (it reads every node of the run and every service the dead one used:
/// seconds at 60 agents on a loaded machine, and the world, which waits
/// between two ticks, used to wait for it too) is left to `cleaner`'s
/// thread.
fn carry_out(
    swarm: &mut Swarm,
    request: ProcessRequest,
    cleaner: &mut Cleaner,
) -> Result<(), String> {
    let started = Instant::now();
    match request {
        ProcessRequest::Kill(t) | ProcessRequest::Hung(t) => {
            let pid = swarm.live(t).map(|p| {
                p.killed_on_request = matches!(request, ProcessRequest::Kill(_));
                p.hung = matches!(request, ProcessRequest::Hung(_));
                Swarm::kill(p);
                p.child.id()
            });
            tracing::info!(
                "{request}: pid {pid:?} killed in {:.0} ms",
                started.elapsed().as_secs_f64() * 1e3
            );
            cleaner.start();
            Ok(())
        }
        // A new node cleans dead nodes as it is created (iceoryx2's
        // default), so the restart need not wait for `cleaner`.
        ProcessRequest::Restart(t, tick) => swarm
            .spawn_target(t, Some(tick))
            .map_err(|e| format!("{e:#}")),
    }
}

/// Sends [`Event::Exited`] when child process `pid` exits. It
/// waits with `WNOWAIT`, so the child stays a zombie until the loop reaps
/// it through its [`Child`]: its pid is not reused while the launcher may
/// still signal it.
fn watch_exit(pid: u32, events: mpsc::Sender<Event>) -> Result<()> {
    std::thread::Builder::new()
        .name("exit-watch".into())
        .stack_size(64 << 10)
        .spawn(move || {
            loop {
                // SAFETY: waitid(2) into a zeroed siginfo; it only reads
                // the child's state (WNOWAIT leaves it to be reaped).
                let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
                let r = unsafe {
                    libc::waitid(
                        libc::P_PID,
                        pid as libc::id_t,
                        &mut info,
                        libc::WEXITED | libc::WNOWAIT,
                    )
                };
                if r == 0
                    || std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted
                {
                    break; // exited, or already reaped by the loop
                }
            }
            let _ = events.send(Event::Exited);
        })
        .context("start a thread watching a child")?;
    Ok(())
}

/// Removes what killed processes left in the run's shared memory, on a
/// thread of its own so the launcher's loop never waits for it.
struct Cleaner {
    run: RunId,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Set at the end of the run: the run's files are removed whole anyway.
    cancel: std::sync::Arc<AtomicBool>,
    /// A kill happened while a cleanup was already running.
    again: bool,
}

impl Cleaner {
    fn new(run: &RunId) -> Self {
        Self {
            run: run.clone(),
            thread: None,
            cancel: Default::default(),
            again: false,
        }
    }

    /// Cleans up now, or after the cleanup that is running.
    fn start(&mut self) {
        if self.thread.as_ref().is_some_and(|t| !t.is_finished()) {
            self.again = true;
            return;
        }
        self.finish();
        let run = self.run.clone();
        let cancel = self.cancel.clone();
        let spawned = std::thread::Builder::new()
            .name("cleanup".into())
            .spawn(move || {
                let started = Instant::now();
                match transport::health::cleanup_dead_nodes_unless(&run, &cancel) {
                    Ok(report) => {
                        for (node, why) in &report.failed {
                            tracing::warn!("cannot clean up dead node {}: {why}", node.name);
                        }
                        tracing::info!(
                            "{} dead nodes cleaned in {:.0} ms",
                            report.cleaned,
                            started.elapsed().as_secs_f64() * 1e3
                        );
                    }
                    Err(e) => tracing::warn!("cleaning up dead nodes: {e}"),
                }
            });
        match spawned {
            Ok(t) => self.thread = Some(t),
            Err(e) => tracing::warn!("cannot start the cleanup thread: {e}"),
        }
    }

    /// Starts the cleanup a kill asked for while another was running.
    fn poll(&mut self) {
        if self.again && self.thread.as_ref().is_none_or(|t| t.is_finished()) {
            self.again = false;
            self.start();
        }
    }

    /// Waits for the running cleanup, if any.
    fn finish(&mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Stops the running cleanup after the node it is at, and waits for it.
    fn cancel(&mut self) {
        self.again = false;
        self.cancel.store(true, Ordering::Relaxed);
        self.finish();
    }
}

impl Drop for Cleaner {
    /// Declared after the [`Swarm`], it is dropped first, also on an early
    /// return: the run's files are removed only once no cleanup runs.
    fn drop(&mut self) {
        self.cancel();
    }
}

/// How long a ticking world may go without progress beyond its own
/// deadlines: it waits up to `hang_timeout` for an answer before judging
/// the agent hung, then up to 20 s for the kill (world/process).
const WORLD_STALL_GRACE: Duration = Duration::from_secs(30);

/// What the launcher knows of the world, from its channel.
struct WorldSeen {
    /// Every process is up and the world ticks ([`FromWorld::Ready`]).
    ticking: bool,
    /// Its last [`FromWorld::Status`].
    status: Option<LiveStatus>,
    /// When it last showed progress (ready, or a status after a tick): the
    /// world sends its status 5 times a second, so a world silent for
    /// longer than any wait of its own has stopped (stopped by a signal,
    /// deadlocked, starved).
    progressed_at: Instant,
    stall_limit: Duration,
    view_url: Option<String>,
    /// Its channel has ended (the world exited or died).
    closed: bool,
}

impl WorldSeen {
    fn new(scenario: &Scenario) -> Self {
        Self {
            ticking: false,
            status: None,
            progressed_at: Instant::now(),
            stall_limit: WORLD_STALL_GRACE
                + Duration::from_secs_f64(2.0 * scenario.supervision.hang_timeout),
            view_url: None,
            closed: false,
        }
    }

    /// True once a ticking world has made no progress for `stall_limit`.
    fn stalled(&self, now: Instant) -> bool {
        self.ticking && now.duration_since(self.progressed_at) > self.stall_limit
    }

    /// "after tick K", or `otherwise` before its first status.
    fn last_tick(&self, otherwise: &str) -> String {
        self.status
            .as_ref()
            .map_or(otherwise.to_string(), |l| format!("after tick {}", l.tick))
    }
}

fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// A `swarm ctl` request waiting for the world's answer.
struct PendingCtl {
    stream: crate::ctl::Responder,
    seq: u64,
    deadline: Instant,
}

/// What the launcher has asked the world and waits to hear about.
#[derive(Default)]
struct Asked {
    ctl: Vec<PendingCtl>,
    /// The supervisor's restarts, by command seq.
    restarts: Vec<(u64, Target)>,
    next_seq: u64,
}

impl Asked {
    fn send(
        &mut self,
        to_world: &Outbox<ToWorld>,
        command: WorldCommand,
    ) -> Result<u64, ChannelError> {
        self.next_seq += 1;
        let seq = self.next_seq;
        to_world.send(ToWorld::Command { seq, command })?;
        Ok(seq)
    }

    /// The world's answer to command `seq`.
    fn answered(&mut self, seq: u64, result: Result<String, String>) {
        if let Some(k) = self.ctl.iter().position(|p| p.seq == seq) {
            let p = self.ctl.swap_remove(k);
            let reply = match result {
                Ok(m) => Reply::ok(m),
                Err(m) => Reply::error(m),
            };
            crate::ctl::answer(p.stream, &reply);
        } else if let Some(k) = self.restarts.iter().position(|(s, _)| *s == seq) {
            let (_, t) = self.restarts.swap_remove(k);
            if let Err(e) = result {
                tracing::warn!("supervised restart of {t} failed: {e}");
            }
        }
    }

    /// Answers every `swarm ctl` request still waiting with `why`.
    fn fail_all(&mut self, why: &str) {
        for p in self.ctl.drain(..) {
            crate::ctl::answer(p.stream, &Reply::error(why));
        }
    }

    /// Answers the `swarm ctl` requests the world did not answer in time.
    fn expire(&mut self, now: Instant) {
        let (late, waiting) = std::mem::take(&mut self.ctl)
            .into_iter()
            .partition(|p| now > p.deadline);
        self.ctl = waiting;
        for p in late {
            crate::ctl::answer(p.stream, &Reply::error("the world did not answer in time"));
        }
    }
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

/// Everything the world's messages act on.
struct Launcher<'a> {
    scenario: &'a Scenario,
    options: &'a RunOptions,
    to_world: Outbox<ToWorld>,
    world: WorldSeen,
    asked: Asked,
    progress: crate::progress::Progress,
}

impl Launcher<'_> {
    fn on_world(
        &mut self,
        message: Result<FromWorld, ChannelError>,
        swarm: &mut Swarm,
        cleaner: &mut Cleaner,
    ) {
        let now = Instant::now();
        match message {
            Ok(FromWorld::Ready) => {
                self.world.ticking = true;
                self.world.progressed_at = now;
            }
            Ok(FromWorld::ViewUrl(url)) => {
                if let Some(addr) = self.options.view {
                    eprintln!("live view: {}", crate::cli::view_announcement(&url, addr));
                }
                self.world.view_url = Some(url);
            }
            Ok(FromWorld::Status(live)) => {
                if self.options.mode == RunMode::Lockstep {
                    self.progress
                        .update(live.tick + 1, live.ticks, self.scenario.dt);
                }
                self.world.status = Some(*live);
                self.world.progressed_at = now;
            }
            Ok(FromWorld::Process { seq, request }) => {
                let result = carry_out(swarm, request, cleaner);
                if let Err(e) = &result {
                    tracing::warn!("{request} failed: {e}");
                }
                // A world that is gone needs no answer.
                let _ = self.to_world.send(ToWorld::Carried { seq, result });
            }
            Ok(FromWorld::Done { seq, result }) => self.asked.answered(seq, result),
            Err(e) if !e.is_fatal() => tracing::warn!("from the world: {e}"),
            Err(e) => {
                tracing::debug!("the world's channel ended: {e}");
                self.world.closed = true;
            }
        }
    }

    /// The realtime status line, once a second, from the world's status.
    fn show_status_line(&self) {
        if let Some(l) = &self.world.status {
            eprint!(
                "\r\x1b[2K  tick {}/{} ({:.1}x real time), deadline misses {}",
                l.tick + 1,
                l.ticks,
                l.speed_x_realtime,
                l.deadline_misses
            );
            transport::logging::PROGRESS_LINE_SHOWN.store(true, Ordering::Relaxed);
        }
    }
}

/// Runs `scenario` as separate processes and returns its summary.
pub fn run(scenario: &Scenario, options: &RunOptions, interrupted: &AtomicBool) -> Result<Summary> {
    let started = Instant::now();
    let logs = options.out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("create {}", logs.display()))?;
    let scenario_path = options.out.join("scenario.toml");
    let text = toml::to_string(scenario).context("serialise the scenario")?;
    std::fs::write(&scenario_path, text)
        .with_context(|| format!("write {}", scenario_path.display()))?;
    let world_summary = options.out.join("world-summary.json");
    let _ = std::fs::remove_file(&world_summary);

    let run_id = options.run_id.as_str().to_string();
    let scenario_arg = scenario_path.display().to_string();
    let common = [
        "--run-id".to_string(),
        run_id.clone(),
        "--scenario".to_string(),
        scenario_arg,
    ];
    let (events_tx, events) = mpsc::channel();
    let server = crate::ctl::Server::bind(&options.ctl_socket, events_tx.clone(), Event::Ctl)?;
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
    for id in scenario.agent_ids() {
        swarm.spawn_target(Target::Agent(id), None)?;
    }

    let mut l = Launcher {
        scenario,
        options,
        to_world: Outbox::new(launcher_end).context("start the control channel's writer")?,
        world: WorldSeen::new(scenario),
        asked: Asked::default(),
        progress: crate::progress::Progress::new(options.progress),
    };
    let mut last_line = Instant::now();
    let mut agent_failures: Vec<String> = Vec::new();
    let mut supervisor = Supervisor::new(&scenario.supervision);
    let mut restart_queue: Vec<(Target, Instant)> = Vec::new();
    let mut cleaner = Cleaner::new(&options.run_id);

    loop {
        if interrupted.load(Ordering::Relaxed) {
            swarm.terminate(Duration::from_secs(3));
            bail!("interrupted; every process of run {run_id} was stopped");
        }
        match swarm.events.recv_timeout(LOOP_WAKE) {
            Ok(Event::World(message)) => l.on_world(message, &mut swarm, &mut cleaner),
            Ok(Event::Ctl(request, stream)) => {
                match handle_ctl(&request, &l, &mut swarm, &supervisor) {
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

        let world_done = swarm.procs[0].status;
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
        for k in 1..swarm.procs.len() {
            let p = &swarm.procs[k];
            let Some(status) = p.status.filter(|_| !p.handled) else {
                continue;
            };
            if p.killed_on_request {
                swarm.procs[k].handled = true;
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
            let failure = p.hung || !status.success();
            // Every process exits cleanly when the run ends, a little before
            // the world does: a clean exit is judged after a grace period.
            if !failure && p.exited_at.is_some_and(|at| now - at < CLEAN_EXIT_GRACE) {
                continue;
            }
            let how = if p.hung {
                "hung: killed for silence".to_string()
            } else {
                status.to_string()
            };
            let failure_note = format!(
                "{} ({how}) at {:.1} s",
                p.name,
                started.elapsed().as_secs_f64()
            );
            let target = p.target.expect("only the world has no target");
            swarm.procs[k].handled = true;
            if world_done.is_some() {
                continue;
            }
            if failure && !agent_failures.contains(&failure_note) {
                agent_failures.push(failure_note.clone());
            }
            if superseded {
                tracing::warn!("{failure_note}; already replaced by a restart");
                continue;
            }
            let at = started.elapsed().as_secs_f64();
            match supervisor.ended(target, at, failure) {
                Decision::RestartAt(when) => {
                    tracing::warn!("{failure_note}; restarting it in {:.2} s", when - at);
                    restart_queue.push((target, started + Duration::from_secs_f64(when)));
                }
                Decision::GiveUp => tracing::warn!(
                    "{failure_note}; past its restart intensity ({} in {} s): left down as failed",
                    scenario.supervision.max_restarts,
                    scenario.supervision.window
                ),
                Decision::LeaveDown => tracing::warn!("{failure_note}; left down"),
            }
        }
        if world_done.is_some() {
            break; // the world finished; the others stop on its stop event
        }
        // Due restarts go through the world, which joins them between ticks.
        let (due, later): (Vec<_>, Vec<_>) =
            restart_queue.drain(..).partition(|(_, at)| *at <= now);
        restart_queue = later;
        for (t, _) in due {
            match l.asked.send(&l.to_world, WorldCommand::Restart(t)) {
                Ok(seq) => l.asked.restarts.push((seq, t)),
                Err(e) => tracing::warn!("supervised restart of {t}: {e}"),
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
    drop(server);
    swarm.wait_exits(Instant::now() + Duration::from_secs(5));
    // Before the run's files go: it may be removing some of them.
    cleaner.cancel();
    drop(swarm);

    let mut summary: Summary = summary::read_json(&world_summary)
        .with_context(|| format!("read the world's results {}", world_summary.display()))?;
    summary.agent_failures = agent_failures;
    summary.supervision = supervisor.records().to_vec();

    summary.wall_time_s = started.elapsed().as_secs_f64();
    summary.speed_x_realtime = summary.ticks as f64 * summary.dt / summary.wall_time_s.max(1e-9);
    Ok(summary)
}

/// What to do with a `swarm ctl` request.
enum CtlAction {
    Reply(Reply),
    /// Hand it to the world and answer with the world's answer.
    Forward(WorldCommand),
}

fn handle_ctl(
    request: &CtlRequest,
    l: &Launcher,
    swarm: &mut Swarm,
    supervisor: &Supervisor,
) -> CtlAction {
    let scenario = l.scenario;
    let command = match request {
        CtlRequest::Status => {
            let mut reply = Reply::ok("status");
            reply.status = Some(status(l, swarm, supervisor));
            return CtlAction::Reply(reply);
        }
        CtlRequest::KillWorld => {
            let world = &mut swarm.procs[0];
            if world.status.is_some() {
                return CtlAction::Reply(Reply::error("the world is not running"));
            }
            world.killed_on_request = true;
            Swarm::kill(world);
            return CtlAction::Reply(Reply::ok("world killed; the agents stop on their own"));
        }
        CtlRequest::World(c) => c.clone(),
    };
    let named: Vec<AgentId> = match &command {
        WorldCommand::Kill(t) | WorldCommand::Restart(t) => t.agent().into_iter().collect(),
        WorldCommand::Misbehave(id, _) | WorldCommand::Honest(id) => vec![*id],
        WorldCommand::Links(o) => o.from.iter().chain(&o.to).copied().collect(),
        WorldCommand::LinksReset | WorldCommand::Stop => Vec::new(),
    };
    if let Some(id) = named
        .into_iter()
        .find(|id| scenario.index_of(*id).is_none())
    {
        return CtlAction::Reply(Reply::error(format!(
            "robot {id} is not in this swarm (robots {:?})",
            scenario.agent_ids()
        )));
    }
    if !l.world.ticking {
        return CtlAction::Reply(Reply::error("the swarm is still starting; try again"));
    }
    CtlAction::Forward(command)
}

fn status(l: &Launcher, swarm: &Swarm, supervisor: &Supervisor) -> Status {
    let (scenario, options) = (l.scenario, l.options);
    let live = l.world.status.as_ref();
    let starts = |name: &str| swarm.procs.iter().filter(|p| p.name == name).count() as u32;
    let running = |name: &str| {
        swarm
            .procs
            .iter()
            .rev()
            .find(|p| p.name == name)
            .filter(|p| p.status.is_none())
            .map(|p| p.child.id())
    };
    let failed = |t: Target| supervisor.records().iter().any(|r| r.id == t && r.failed);
    let loc = Target::Process(ProcessKind::Localizer);
    let processes = ["world", "camera-localizer"]
        .into_iter()
        .map(|name| ProcessStatus {
            name: name.into(),
            pid: running(name),
            alive: running(name).is_some(),
            restarts: starts(name).saturating_sub(1),
            failed: name == "camera-localizer" && failed(loc),
        })
        .collect();
    let agents = scenario
        .agent_ids()
        .into_iter()
        .enumerate()
        .map(|(i, id)| {
            let name = format!("agent-{id}");
            let report = live.and_then(|l| l.agents.get(i).cloned().flatten());
            AgentStatus {
                id,
                alive: running(&name).is_some(),
                pid: running(&name),
                mode: report
                    .as_ref()
                    .map(|r| r.mode.clone().unwrap_or_else(|| "honest".into())),
                restarts: starts(&name).saturating_sub(1),
                failed: failed(Target::Agent(id)),
                asked: report.as_ref().map(|r| r.asked.clone()).unwrap_or_default(),
                sent_to: report
                    .as_ref()
                    .map(|r| r.sent_to.clone())
                    .unwrap_or_default(),
                counters: report.as_ref().map(|r| r.counters),
                trust: report.map(|r| r.trust).unwrap_or_default(),
            }
        })
        .collect();
    Status {
        run_id: options.run_id.as_str().to_string(),
        mode: options.mode.to_string(),
        tick: live.map(|l| l.tick),
        ticks: scenario.ticks(),
        view: l.world.view_url.clone(),
        processes,
        agents,
        events: live.map(|l| l.events.clone()).unwrap_or_default(),
    }
}

/// The world ended abnormally (noticed at once: its exit and the end of
/// its channel): give the others a moment to notice and stop on their own
/// (they must), then say what happened.
fn world_died(swarm: &mut Swarm, status: ExitStatus, world: &WorldSeen) -> anyhow::Error {
    let tick = world.last_tick("before it ticked");
    let asked = swarm.procs[0].killed_on_request;
    swarm.wait_exits(Instant::now() + Duration::from_secs(5));
    let others: Vec<&Proc> = swarm.procs[1..].iter().filter(|p| !p.handled).collect();
    let stopped = others
        .iter()
        .filter(|p| p.status.is_some_and(|s| s.success()))
        .count();
    let total = others.len();
    let log = swarm.procs[0].log.clone();
    swarm.terminate(Duration::from_secs(3));
    anyhow::anyhow!(
        "the world {} ({status}) {tick}; {stopped} of {total} other processes stopped on their own; no summary was written. The world's log ({}) ends with:\n{}",
        if asked {
            "was killed on request"
        } else {
            "died"
        },
        log.display(),
        tail(&log, 5)
    )
}
