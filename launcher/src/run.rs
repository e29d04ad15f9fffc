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
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarm_common::AgentId;
use swarm_common::scenario::{ProcessKind, Scenario, Target};
use swarm_common::snapshot::{LIVE_STATUS_FILE, LiveStatus};
use transport::RunId;
use transport::control::{ControlDir, ProcessRequest, WorldCommand};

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
    pub mode: &'static str,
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
    /// The world has been told it ended (see `ControlDir::report_gone`).
    gone_reported: bool,
    exited_at: Option<Instant>,
}

/// Everything the run started; dropping it ends what is still running and
/// removes the run's shared-memory files, also when the run fails.
struct Swarm {
    run_id: RunId,
    procs: Vec<Proc>,
    /// How to start an agent or the localizer again: its program, the
    /// arguments all share, and where logs go.
    agent_program: PathBuf,
    agent_args: Vec<String>,
    localizer_program: PathBuf,
    localizer_args: Vec<String>,
    logs: PathBuf,
}

impl Swarm {
    /// Starts a process; a process started again under the same name keeps
    /// its earlier logs (`NAME.restart-K.log`).
    fn spawn(
        &mut self,
        name: String,
        target: Option<Target>,
        program: &Path,
        args: &[String],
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
            cmd.pre_exec(|| {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("start {name} ({})", program.display()))?;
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
                self.spawn(format!("agent-{id}"), Some(t), &program, &args)
            }
            Target::Process(ProcessKind::Localizer) => {
                let (program, args) = (self.localizer_program.clone(), self.localizer_args.clone());
                self.spawn("camera-localizer".into(), Some(t), &program, &args)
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
        let until = Instant::now() + grace;
        while Instant::now() < until && self.reap() < self.procs.len() {
            std::thread::sleep(Duration::from_millis(20));
        }
        for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
            Self::kill(p);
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

/// Carries out the world's requests (see [`transport::control`]): kill
/// (SIGKILL by pid, reap), hung (the same, as a failure), restart (start it
/// again, joining at a tick). Removing the request tells the world it is
/// done; for a kill that is as soon as the process is reaped. Cleaning up
/// the dead node (it reads every node of the run and every service the dead
/// one used: seconds at 60 agents on a loaded machine, and the world, which
/// waits between two ticks, used to wait for it too) is left to
/// `cleaner`'s thread.
fn carry_out_requests(swarm: &mut Swarm, ctl: &ControlDir, cleaner: &mut Cleaner) -> Result<()> {
    for (request, path) in ctl
        .pending_requests()
        .context("read the world's requests")?
    {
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
            }
            ProcessRequest::Restart(t, tick) => {
                // `gone/X` speaks of the newest process of X only.
                ctl.clear_gone(t)?;
                // A new node cleans dead nodes as it is created (iceoryx2's
                // default), so the restart need not wait for `cleaner`.
                swarm.spawn_target(t, Some(tick))?;
            }
        }
        std::fs::remove_file(&path).with_context(|| format!("remove {}", path.display()))?;
    }
    cleaner.poll();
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

/// The world's progress as the launcher sees it: the world rewrites
/// `live.json` after its ticks (5 times a second), so a file that stops
/// changing for longer than any wait of the world's is a world that stopped
/// (stopped by a signal, deadlocked, starved). Only the file's modification
/// time is read, never its contents.
struct WorldWatch {
    path: PathBuf,
    modified: Option<std::time::SystemTime>,
    since: Instant,
    limit: Duration,
}

impl WorldWatch {
    fn new(out: &Path, scenario: &Scenario) -> Self {
        Self {
            path: out.join(LIVE_STATUS_FILE),
            modified: None,
            since: Instant::now(),
            limit: WORLD_STALL_GRACE
                + Duration::from_secs_f64(2.0 * scenario.supervision.hang_timeout),
        }
    }

    /// True once the world has made no progress for longer than `limit`.
    fn stalled(&mut self, now: Instant) -> bool {
        let modified = std::fs::metadata(&self.path)
            .and_then(|m| m.modified())
            .ok();
        if modified != self.modified {
            self.modified = modified;
            self.since = now;
        }
        now.duration_since(self.since) > self.limit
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

/// How long the world may take to answer a forwarded `swarm ctl` request.
const CTL_TIMEOUT: Duration = Duration::from_secs(45);

/// A clean exit this long before the world's end is the end of the run,
/// not a process quitting early.
const CLEAN_EXIT_GRACE: Duration = Duration::from_secs(2);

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
    let _ = std::fs::remove_file(options.out.join("world-ready"));
    let _ = std::fs::remove_file(options.out.join(LIVE_STATUS_FILE));
    let ctl = ControlDir::new(&options.out);
    ctl.reset()
        .with_context(|| format!("create {}", ctl.path().display()))?;

    let run_id = options.run_id.as_str().to_string();
    let scenario_arg = scenario_path.display().to_string();
    let common = [
        "--run-id".to_string(),
        run_id.clone(),
        "--scenario".to_string(),
        scenario_arg,
    ];
    let server = crate::ctl::Server::bind(&options.ctl_socket)?;
    // `crate::out::prepare` has made sure it holds only what a run writes.
    let checkpoints = options.out.join("checkpoints");
    let _ = std::fs::remove_dir_all(&checkpoints);
    let mut agent_args = common.to_vec();
    agent_args.extend(["--checkpoint-dir".into(), checkpoints.display().to_string()]);
    let mut swarm = Swarm {
        run_id: options.run_id.clone(),
        procs: Vec::new(),
        agent_program: options.binaries.agent.clone(),
        agent_args,
        localizer_program: options.binaries.localizer.clone(),
        localizer_args: common.to_vec(),
        logs: logs.clone(),
    };
    let mut world_args = common.to_vec();
    world_args.extend([
        "--mode".into(),
        options.mode.into(),
        "--out".into(),
        options.out.display().to_string(),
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
    swarm.spawn("world".into(), None, &options.binaries.world, &world_args)?;
    swarm.spawn_target(Target::Process(ProcessKind::Localizer), None)?;
    for id in scenario.agent_ids() {
        swarm.spawn_target(Target::Agent(id), None)?;
    }

    let ready_marker = options.out.join("world-ready");
    let world_log = swarm.procs[0].log.clone();
    let mut last_status = Instant::now();
    let mut progress = crate::progress::Progress::new(options.progress);
    let mut view_url: Option<String> = None;
    let mut agent_failures: Vec<String> = Vec::new();
    let mut supervisor = Supervisor::new(&scenario.supervision);
    let mut restart_queue: Vec<(Target, Instant)> = Vec::new();
    let mut pending_ctl: Vec<PendingCtl> = Vec::new();
    // (request seq, target) of the supervisor's restarts the world has not answered.
    let mut supervised_restarts: Vec<(u64, Target)> = Vec::new();
    let mut next_seq = 1u64;
    let mut cleaner = Cleaner::new(&options.run_id);
    let mut world_watch = WorldWatch::new(&options.out, scenario);

    loop {
        if interrupted.load(Ordering::Relaxed) {
            swarm.terminate(Duration::from_secs(3));
            bail!("interrupted; every process of run {run_id} was stopped");
        }
        swarm.reap();
        let world_ticking = ready_marker.exists();
        carry_out_requests(&mut swarm, &ctl, &mut cleaner)?;

        let world_done = swarm.procs[0].status;
        if let Some(status) = world_done.filter(|s| !s.success()) {
            return Err(world_died(&mut swarm, status, &options.out));
        }
        let now = Instant::now();
        if !world_ticking {
            world_watch.since = now;
        } else if world_done.is_none() && world_watch.stalled(now) {
            let tick = summary::read_json::<LiveStatus>(&options.out.join(LIVE_STATUS_FILE))
                .map(|l| format!("after tick {}", l.tick))
                .unwrap_or_else(|_| "before its first tick".into());
            let log = swarm.procs[0].log.clone();
            swarm.terminate(Duration::from_secs(3));
            bail!(
                "the world made no progress for {:.0} s ({tick}): it and every other process of run {run_id} were stopped; no summary was written. The world's log ({}) ends with:\n{}",
                world_watch.limit.as_secs_f64(),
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
                ctl.report_gone(t)?;
                swarm.procs[k].gone_reported = true;
            }
            let p = &swarm.procs[k];
            if !world_ticking {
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
            ctl.send_command(next_seq, WorldCommand::Restart(t))?;
            supervised_restarts.push((next_seq, t));
            next_seq += 1;
        }
        supervised_restarts.retain(|&(seq, t)| match ctl.take_reply(seq) {
            Ok(None) => true,
            Ok(Some(Ok(_))) => false,
            Ok(Some(Err(e))) => {
                tracing::warn!("supervised restart of {t} failed: {e}");
                false
            }
            Err(e) => {
                tracing::warn!("supervised restart of {t}: cannot read the answer: {e}");
                false
            }
        });
        while let Some((request, stream)) = server.accept() {
            match handle_ctl(&request, scenario, options, &mut swarm, &supervisor) {
                CtlAction::Reply(reply) => crate::ctl::answer(stream, &reply),
                CtlAction::Forward(command) => {
                    ctl.send_command(next_seq, command)?;
                    pending_ctl.push(PendingCtl {
                        stream,
                        seq: next_seq,
                        deadline: Instant::now() + CTL_TIMEOUT,
                    });
                    next_seq += 1;
                }
            }
        }
        let mut still_pending = Vec::new();
        for p in pending_ctl.drain(..) {
            match ctl.take_reply(p.seq)? {
                Some(Ok(m)) => crate::ctl::answer(p.stream, &Reply::ok(m)),
                Some(Err(m)) => crate::ctl::answer(p.stream, &Reply::error(m)),
                None if Instant::now() > p.deadline => {
                    crate::ctl::answer(p.stream, &Reply::error("the world did not answer in time"))
                }
                None => still_pending.push(p),
            }
        }
        pending_ctl = still_pending;
        if view_url.is_none() && options.view.is_some() {
            view_url = std::fs::read_to_string(options.out.join("view-url")).ok();
            if let (Some(url), Some(addr)) = (&view_url, options.view) {
                eprintln!("live view: {}", crate::cli::view_announcement(url, addr));
            }
        }
        if options.progress && options.mode == "lockstep" {
            // A bar from the world's live status, read as often as the world
            // writes it (5 times a second), not on every pass of this loop.
            if last_status.elapsed() >= Duration::from_millis(200) {
                last_status = Instant::now();
                if let Ok(live) =
                    summary::read_json::<LiveStatus>(&options.out.join(LIVE_STATUS_FILE))
                {
                    progress.update(live.tick + 1, live.ticks, scenario.dt);
                }
            }
        } else if options.progress && last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            // Realtime: the world logs its tick once a second; echo the newest line.
            let log = std::fs::read_to_string(&world_log).unwrap_or_default();
            if let Some(line) = log.lines().rev().find(|l| l.contains(" tick ")) {
                let status = line.split_once(" tick ").map_or(line, |(_, rest)| rest);
                eprint!("\r\x1b[2K  tick {status}");
                transport::logging::PROGRESS_LINE_SHOWN.store(true, Ordering::Relaxed);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    progress.clear();
    if options.progress && transport::logging::PROGRESS_LINE_SHOWN.swap(false, Ordering::Relaxed) {
        eprint!("\r\x1b[2K");
    }
    for p in pending_ctl {
        // `stop` is answered just before the world exits.
        let reply = match ctl.take_reply(p.seq).ok().flatten() {
            Some(Ok(m)) => Reply::ok(m),
            Some(Err(m)) => Reply::error(m),
            None => Reply::error("the run ended"),
        };
        crate::ctl::answer(p.stream, &reply);
    }
    let until = Instant::now() + Duration::from_secs(5);
    while swarm.reap() < swarm.procs.len() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    // Before the run's files go: it may be removing some of them.
    cleaner.cancel();
    drop(swarm);
    // What only the running swarm needed.
    let _ = std::fs::remove_dir_all(ctl.path());
    let _ = std::fs::remove_file(&ready_marker);
    let _ = std::fs::remove_file(options.out.join(LIVE_STATUS_FILE));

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
    scenario: &Scenario,
    options: &RunOptions,
    swarm: &mut Swarm,
    supervisor: &Supervisor,
) -> CtlAction {
    let command = match request {
        CtlRequest::Status => {
            let mut reply = Reply::ok("status");
            reply.status = Some(status(scenario, options, swarm, supervisor));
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
    if !options.out.join("world-ready").exists() {
        return CtlAction::Reply(Reply::error("the swarm is still starting; try again"));
    }
    CtlAction::Forward(command)
}

fn status(
    scenario: &Scenario,
    options: &RunOptions,
    swarm: &Swarm,
    supervisor: &Supervisor,
) -> Status {
    let live: Option<LiveStatus> = summary::read_json(&options.out.join(LIVE_STATUS_FILE)).ok();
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
            let report = live
                .as_ref()
                .and_then(|l| l.agents.get(i).cloned().flatten());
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
                trust: report.map(|r| r.trust).unwrap_or_default(),
            }
        })
        .collect();
    Status {
        run_id: options.run_id.as_str().to_string(),
        mode: options.mode.to_string(),
        tick: live.as_ref().map(|l| l.tick),
        ticks: scenario.ticks(),
        processes,
        agents,
    }
}

/// The world ended abnormally: give the others a moment to notice and stop
/// on their own (they must), then say what happened.
fn world_died(swarm: &mut Swarm, status: ExitStatus, out: &Path) -> anyhow::Error {
    let tick = summary::read_json::<LiveStatus>(&out.join(LIVE_STATUS_FILE))
        .map(|l| format!("after tick {}", l.tick))
        .unwrap_or_else(|_| "before it ticked".into());
    let asked = swarm.procs[0].killed_on_request;
    let until = Instant::now() + Duration::from_secs(5);
    while swarm.reap() < swarm.procs.len() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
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
