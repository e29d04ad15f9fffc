//! The run's child processes: starting, killing, reaping and watching
//! them, and cleaning up what the dead leave in shared memory.

use super::*;

/// A child process of this run, with the name errors use for it.
pub(super) struct Proc {
    pub(super) name: String,
    /// What events and `swarm ctl` call it; None for the world.
    pub(super) target: Option<Target>,
    pub(super) child: Child,
    pub(super) log: PathBuf,
    pub(super) state: ProcState,
    pub(super) killed: Killed,
    /// The world has been told it ended ([`ToWorld::Gone`]).
    pub(super) gone_reported: bool,
    pub(super) started: Instant,
}

/// Where a child process is in its life.
#[derive(Clone, Copy, Debug)]
pub(super) enum ProcState {
    Running,
    /// Exited and reaped, at `at`; the supervision has not looked yet.
    Ended {
        status: ExitStatus,
        at: Instant,
    },
    /// Its end has been looked at by the supervision.
    Judged {
        status: ExitStatus,
    },
}

/// Whether, and why, the launcher killed a child.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Killed {
    No,
    /// Because the scenario or `swarm ctl` said so (not a failure).
    OnRequest,
    /// By the world's judgement: alive but silent (a failure).
    Hung,
}

impl Proc {
    pub(super) fn running(&self) -> bool {
        matches!(self.state, ProcState::Running)
    }

    /// Its exit status, once it has ended.
    pub(super) fn status(&self) -> Option<ExitStatus> {
        match self.state {
            ProcState::Running => None,
            ProcState::Ended { status, .. } | ProcState::Judged { status } => Some(status),
        }
    }

    /// Its exit status and time, if it has ended and is not judged yet.
    pub(super) fn unjudged(&self) -> Option<(ExitStatus, Instant)> {
        match self.state {
            ProcState::Ended { status, at } => Some((status, at)),
            _ => None,
        }
    }

    pub(super) fn is_judged(&self) -> bool {
        matches!(self.state, ProcState::Judged { .. })
    }

    fn end(&mut self, status: ExitStatus) {
        self.state = ProcState::Ended {
            status,
            at: Instant::now(),
        };
    }

    /// The supervision has looked at its end.
    pub(super) fn judge(&mut self) {
        if let Some(status) = self.status() {
            self.state = ProcState::Judged { status };
        }
    }
}

/// Everything the run started; dropping it ends what is still running and
/// removes the run's shared-memory files, also when the run fails.
pub(super) struct Swarm {
    pub(super) run_id: RunId,
    pub(super) procs: Vec<Proc>,
    /// The loop's queue; a thread per child sends its exit here.
    pub(super) events: mpsc::Receiver<Event>,
    pub(super) events_tx: mpsc::Sender<Event>,
    /// How to start an agent or the localizer again: its program, the
    /// arguments all share, and where logs go.
    pub(super) agent_program: PathBuf,
    pub(super) agent_args: Vec<String>,
    pub(super) localizer_program: PathBuf,
    pub(super) localizer_args: Vec<String>,
    pub(super) logs: PathBuf,
    /// Agents started on another host, through a prefix.
    pub(super) remote: Option<RemoteAgents>,
    /// The bridges to them, if any.
    pub(super) bridges: Vec<super::BridgeCommand>,
}

impl Swarm {
    /// Starts a process (keeping `inherit` open across its exec); a process
    /// started again under the same name keeps its earlier logs
    /// (`NAME.restart-K.log`).
    pub(super) fn spawn(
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
            state: ProcState::Running,
            killed: Killed::No,
            gone_reported: false,
            started: Instant::now(),
        });
        Ok(())
    }

    pub(super) fn spawn_target(&mut self, t: Target, restart_tick: Option<u64>) -> Result<()> {
        match t {
            Target::Agent(id) => {
                let mut args = self.agent_args.clone();
                args.extend(["--id".into(), id.to_string()]);
                if let Some(tick) = restart_tick {
                    args.extend(["--restart-tick".into(), tick.to_string()]);
                }
                let (program, args) = match &self.remote {
                    Some(r) if r.ids.contains(&id) => r.command(&self.agent_program, &args),
                    _ => (self.agent_program.clone(), args),
                };
                self.spawn(format!("agent-{id}"), Some(t), &program, &args, None)
            }
            Target::Process(ProcessKind::Localizer) => {
                let (program, args) = (self.localizer_program.clone(), self.localizer_args.clone());
                self.spawn("camera-localizer".into(), Some(t), &program, &args, None)
            }
        }
    }

    /// The running process of `t`, if any.
    pub(super) fn live(&mut self, t: Target) -> Option<&mut Proc> {
        self.procs
            .iter_mut()
            .find(|p| p.target == Some(t) && p.running())
    }

    /// SIGKILLs a child by pid and reaps it.
    pub(super) fn kill(p: &mut Proc) {
        let _ = p.child.kill();
        if let Ok(status) = p.child.wait() {
            p.end(status);
        }
    }

    /// SIGTERM to every child still running, then SIGKILL after `grace`.
    pub(super) fn terminate(&mut self, grace: Duration) {
        for p in self.procs.iter_mut().filter(|p| p.running()) {
            // SAFETY: kill(2) on the pid of a child we started and have not reaped.
            unsafe { libc::kill(p.child.id() as libc::pid_t, libc::SIGTERM) };
        }
        self.wait_exits(Instant::now() + grace);
        for p in self.procs.iter_mut().filter(|p| p.running()) {
            Self::kill(p);
        }
    }

    /// Waits until every child has exited, or `until`. What else arrives
    /// meanwhile is dropped: only the end of a run waits like this.
    pub(super) fn wait_exits(&mut self, until: Instant) {
        while self.reap() < self.procs.len() {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return;
            }
            let _ = self.events.recv_timeout(left);
        }
    }

    /// Collects exit statuses; returns how many children have exited.
    pub(super) fn reap(&mut self) -> usize {
        for p in self.procs.iter_mut().filter(|p| p.running()) {
            if let Ok(Some(s)) = p.child.try_wait() {
                p.end(s);
            }
        }
        self.procs.iter().filter(|p| !p.running()).count()
    }
}

impl Drop for Swarm {
    fn drop(&mut self) {
        self.terminate(Duration::from_secs(3));
        let _ = transport::remove_run_files(&self.run_id);
        // The remote domain's files, when its host is this machine (another
        // network namespace); on another machine there are none here.
        if let Some(r) = &self.remote
            && let Ok(remote) = self.run_id.clone().in_domain(&r.domain)
        {
            let _ = transport::remove_run_files(&remote);
        }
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
pub(super) fn carry_out(
    swarm: &mut Swarm,
    request: ProcessRequest,
    cleaner: &mut Cleaner,
) -> Result<(), String> {
    let started = Instant::now();
    match request {
        ProcessRequest::Kill(t) | ProcessRequest::Hung(t) => {
            let pid = swarm.live(t).map(|p| {
                p.killed = match request {
                    ProcessRequest::Hung(_) => Killed::Hung,
                    _ => Killed::OnRequest,
                };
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
        ProcessRequest::Restart(t, tick) => {
            // A restart replaces: never two processes of one robot. The
            // world kills a live process first, but judges "live" from the
            // node list, which can miss a node for a moment; the second
            // process would then fail to claim the robot's single-writer
            // command service. Reaped first, so a process that has just
            // crashed is judged as the failure it is, not killed.
            swarm.reap();
            if let Some(p) = swarm.live(t) {
                let pid = p.child.id();
                tracing::warn!("{request}: pid {pid} still running, killed first");
                p.killed = Killed::OnRequest;
                Swarm::kill(p);
                if swarm.live(t).is_some() {
                    return Err(format!("pid {pid} of {t} could not be killed"));
                }
            }
            swarm
                .spawn_target(t, Some(tick))
                .map_err(|e| format!("{e:#}"))
        }
    }
}

/// Sends [`Event::Exited`] when child process `pid` exits. It
/// waits with `WNOWAIT`, so the child stays a zombie until the loop reaps
/// it through its [`Child`]: its pid is not reused while the launcher may
/// still signal it.
pub(super) fn watch_exit(pid: u32, events: mpsc::Sender<Event>) -> Result<()> {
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
pub(super) struct Cleaner {
    pub(super) run: RunId,
    pub(super) thread: Option<std::thread::JoinHandle<()>>,
    /// Set at the end of the run: the run's files are removed whole anyway.
    pub(super) cancel: std::sync::Arc<AtomicBool>,
    /// A kill happened while a cleanup was already running.
    pub(super) again: bool,
}

impl Cleaner {
    pub(super) fn new(run: &RunId) -> Self {
        Self {
            run: run.clone(),
            thread: None,
            cancel: Default::default(),
            again: false,
        }
    }

    /// Cleans up now, or after the cleanup that is running.
    pub(super) fn start(&mut self) {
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
    pub(super) fn poll(&mut self) {
        if self.again && self.thread.as_ref().is_none_or(|t| t.is_finished()) {
            self.again = false;
            self.start();
        }
    }

    /// Waits for the running cleanup, if any.
    pub(super) fn finish(&mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Stops the running cleanup after the node it is at, and waits for it.
    pub(super) fn cancel(&mut self) {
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

pub(super) fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// The world ended abnormally (noticed at once: its exit and the end of
/// its channel): give the others a moment to notice and stop on their own
/// (they must), then say what happened.
pub(super) fn world_died(
    swarm: &mut Swarm,
    status: ExitStatus,
    world: &WorldSeen,
) -> anyhow::Error {
    let tick = world.last_tick("before it ticked");
    let asked = swarm.procs[0].killed == Killed::OnRequest;
    swarm.wait_exits(Instant::now() + Duration::from_secs(5));
    let others: Vec<&Proc> = swarm.procs[1..].iter().filter(|p| !p.is_judged()).collect();
    let stopped = others
        .iter()
        .filter(|p| p.status().is_some_and(|s| s.success()))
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
