//! `swarm run`: the swarm as separate OS processes over iceoryx2. Starts the
//! world, the camera-localizer and one agent per robot, supervises them,
//! collects the summary and, whatever happens (success, Ctrl-C, a child's
//! failure), ends every child it started, by pid, and removes the run's
//! shared-memory files.

use crate::summary::{self, Summary};
use anyhow::{Context, Result, bail};
use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarm_common::scenario::Scenario;
use transport::RunId;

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
}

/// A child process of this run, with the name errors use for it.
struct Proc {
    name: String,
    child: Child,
    log: PathBuf,
    status: Option<ExitStatus>,
    /// Killed because the scenario said so (not a failure).
    killed_on_request: bool,
}

/// Everything the run started; dropping it ends what is still running and
/// removes the run's shared-memory files, also when the run fails.
struct Swarm {
    run_id: RunId,
    procs: Vec<Proc>,
    /// How to start an agent again: its program, the arguments all agents
    /// share, and where logs go.
    agent_program: PathBuf,
    agent_args: Vec<String>,
    logs: PathBuf,
}

impl Swarm {
    fn spawn(&mut self, name: String, program: &Path, args: &[String], logs: &Path) -> Result<()> {
        let log_name = name.clone();
        self.spawn_as(name, log_name, program, args, logs)
    }

    /// Like `spawn`, with a log file name of its own (a restarted agent keeps
    /// its earlier logs).
    fn spawn_as(
        &mut self,
        name: String,
        log_name: String,
        program: &Path,
        args: &[String],
        logs: &Path,
    ) -> Result<()> {
        let log = logs.join(format!("{log_name}.log"));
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
            child,
            log,
            status: None,
            killed_on_request: false,
        });
        Ok(())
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
            let _ = p.child.kill();
            p.status = p.child.wait().ok();
        }
    }

    /// Collects exit statuses; returns how many children have exited.
    fn reap(&mut self) -> usize {
        for p in self.procs.iter_mut().filter(|p| p.status.is_none()) {
            if let Ok(Some(s)) = p.child.try_wait() {
                p.status = Some(s);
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

/// Carries out the world's requests, files in `dir`: `kill-ID` (SIGKILL the
/// agent's process by pid, reap it, clean its iceoryx2 resources) and
/// `restart-ID` holding the tick (start the agent again from its
/// checkpoint). Removing the request tells the world it is done.
fn carry_out_requests(swarm: &mut Swarm, dir: &Path) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(id) = name.strip_prefix("restart-") {
            let tick = std::fs::read_to_string(entry.path()).unwrap_or_default();
            let proc_name = format!("agent-{id}");
            let restarts = swarm.procs.iter().filter(|p| p.name == proc_name).count();
            let mut args = swarm.agent_args.clone();
            args.extend([
                "--id".into(),
                id.to_string(),
                "--restart-tick".into(),
                tick.trim().to_string(),
            ]);
            let (program, logs) = (swarm.agent_program.clone(), swarm.logs.clone());
            swarm.spawn_as(
                proc_name,
                format!("agent-{id}.restart-{restarts}"),
                &program,
                &args,
                &logs,
            )?;
            std::fs::remove_file(entry.path())
                .with_context(|| format!("remove {}", entry.path().display()))?;
            continue;
        }
        let Some(id) = name.strip_prefix("kill-") else {
            continue;
        };
        let proc_name = format!("agent-{id}");
        if let Some(p) = swarm
            .procs
            .iter_mut()
            .find(|p| p.name == proc_name && p.status.is_none())
        {
            p.killed_on_request = true;
            let _ = p.child.kill();
            p.status = p.child.wait().ok();
        }
        transport::cleanup_dead_nodes(&swarm.run_id)
            .with_context(|| format!("clean up after killing {proc_name}"))?;
        std::fs::remove_file(entry.path())
            .with_context(|| format!("remove {}", entry.path().display()))?;
    }
    Ok(())
}

fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let all: Vec<&str> = text.lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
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
    let _ = std::fs::remove_file(options.out.join("world-ready"));
    let _ = std::fs::remove_dir_all(options.out.join("control"));

    let run_id = options.run_id.as_str().to_string();
    let scenario_arg = scenario_path.display().to_string();
    let common = [
        "--run-id".to_string(),
        run_id.clone(),
        "--scenario".to_string(),
        scenario_arg,
    ];
    let _registration = crate::registry::register(&crate::registry::Entry {
        run_id: options.run_id.as_str().to_string(),
        pid: std::process::id(),
        mode: options.mode.to_string(),
        agents: scenario.robots.len(),
        out: options.out.clone(),
        started: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    })
    .with_context(|| format!("register the run in {}", crate::registry::dir().display()))?;
    let checkpoints = options.out.join("checkpoints");
    let _ = std::fs::remove_dir_all(&checkpoints);
    let mut agent_args = common.to_vec();
    agent_args.extend(["--checkpoint-dir".into(), checkpoints.display().to_string()]);
    let mut swarm = Swarm {
        run_id: options.run_id.clone(),
        procs: Vec::new(),
        agent_program: options.binaries.agent.clone(),
        agent_args,
        logs: logs.clone(),
    };
    let mut world_args = common.to_vec();
    world_args.extend([
        "--mode".into(),
        options.mode.into(),
        "--out".into(),
        options.out.display().to_string(),
    ]);
    swarm.spawn("world".into(), &options.binaries.world, &world_args, &logs)?;
    swarm.spawn(
        "camera-localizer".into(),
        &options.binaries.localizer,
        &common,
        &logs,
    )?;
    for id in scenario.agent_ids() {
        let mut args = swarm.agent_args.clone();
        args.extend(["--id".into(), id.to_string()]);
        swarm.spawn(format!("agent-{id}"), &options.binaries.agent, &args, &logs)?;
    }

    let ready_marker = options.out.join("world-ready");
    let world_log = swarm.procs[0].log.clone();
    let mut last_status = Instant::now();
    let mut early_exit: Option<(String, Instant)> = None;
    let mut agent_failures: Vec<String> = Vec::new();

    loop {
        if interrupted.load(Ordering::Relaxed) {
            swarm.terminate(Duration::from_secs(3));
            bail!("interrupted; every process of run {run_id} was stopped");
        }
        swarm.reap();
        let world_ticking = ready_marker.exists();

        carry_out_requests(&mut swarm, &options.out.join("control"))?;
        for (k, p) in swarm.procs.iter().enumerate() {
            let Some(status) = p.status.filter(|s| !s.success()) else {
                continue;
            };
            let is_agent = k >= 2;
            if is_agent && p.killed_on_request {
                continue;
            }
            if is_agent && world_ticking {
                // A dead agent does not stop the swarm: the world stops its
                // robot (command watchdog) and the others carry on.
                let failure = format!("{} ({status})", p.name);
                if !agent_failures.contains(&failure) {
                    agent_failures.push(failure);
                }
                continue;
            }
            let (name, log) = (p.name.clone(), p.log.clone());
            swarm.terminate(Duration::from_secs(3));
            bail!(
                "{name} failed ({status}); its log ({}) ends with:\n{}",
                log.display(),
                tail(&log, 10)
            );
        }
        if swarm.procs[0].status.is_some() {
            break; // the world finished; the others stop on its stop event
        }
        // The localizer exits on the world's stop event, so it may be reaped
        // while the world is still writing its results; only a world that
        // does not follow soon means it quit early.
        if early_exit.is_none() && swarm.procs[1].status.is_some() {
            early_exit = Some((swarm.procs[1].name.clone(), Instant::now()));
        }
        if let Some((name, since)) = &early_exit
            && since.elapsed() > Duration::from_secs(5)
        {
            let name = name.clone();
            swarm.terminate(Duration::from_secs(3));
            bail!("{name} exited before the world finished");
        }
        if options.progress && last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            // The world logs its tick once a second; echo the newest line.
            let log = std::fs::read_to_string(&world_log).unwrap_or_default();
            if let Some(line) = log.lines().rev().find(|l| l.contains(" tick ")) {
                let status = line.split_once(" tick ").map_or(line, |(_, rest)| rest);
                eprint!("\r\x1b[2K  tick {status}");
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if options.progress {
        eprint!("\r\x1b[2K");
    }
    let until = Instant::now() + Duration::from_secs(5);
    while swarm.reap() < swarm.procs.len() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(swarm);

    let mut summary: Summary = summary::read_json(&world_summary)
        .with_context(|| format!("read the world's results {}", world_summary.display()))?;
    summary.agent_failures = agent_failures;

    summary.wall_time_s = started.elapsed().as_secs_f64();
    summary.speed_x_realtime = summary.ticks as f64 * summary.dt / summary.wall_time_s.max(1e-9);
    Ok(summary)
}
