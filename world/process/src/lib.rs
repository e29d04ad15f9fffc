//! The world process: each tick it publishes every robot's sensor packet and
//! a camera frame rendered in place into shared memory, announces the tick,
//! collects the agents' commands, and advances the physics.
//!
//! - `lockstep`: the tick advances when every live agent has sent its command
//!   for it and the localizer has finished its frame; an agent whose process
//!   is gone is not waited for (its robot stops by the command watchdog).
//!   Deterministic: the same ground truth as `swarm sim`, bit for bit.
//! - `realtime`: ticks follow the wall clock at 1/dt; a command that has not
//!   arrived by the next tick is a missed deadline and the last one holds,
//!   until the watchdog stops the robot.
//!
//! The world also keeps the run's statistics (the same [`Collector`] as
//! `swarm sim`) from the telemetry the agents send with their commands, and
//! writes them to `DIR/world-summary.json` for the launcher.

use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use swarm_common::camera::Camera;
use swarm_common::results::{AgentCounters, Collector, EventRecord, Messages, RetiredCounters};
use swarm_common::scenario::{EventKind, ProcessKind, Scenario, Target};
use swarm_common::snapshot::{FrameView, LiveStatus, RunInfo, TickSnapshot};
use swarm_common::{AgentId, Command, RobotState};
use swarm_recording::{RECORDING_FILE, RecordOptions, Recorder};
use transport::control::{ControlDir, ProcessRequest, WorldCommand};
use transport::{CommandReport, LOCALIZER_DONE, ModeControl, RunId, WorldPorts};
use world::World;
use world::render::FrameRenderer;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Lockstep,
    Realtime,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        }
    }
}

#[derive(Debug, clap::Parser)]
#[command(
    name = "world",
    about = "The world of a swarm (started by `swarm run`)"
)]
pub struct Args {
    #[arg(long)]
    pub run_id: String,
    #[arg(long)]
    pub scenario: PathBuf,
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: Mode,
    /// Where world-summary.json goes.
    #[arg(long)]
    pub out: PathBuf,
    /// How long to wait for every process to be ready (s).
    #[arg(long, default_value_t = 60.0)]
    pub startup_timeout: f64,
    /// Write OUT/recording.mcap.
    #[arg(long)]
    pub record: bool,
    /// Serve the live view on this address (its URL goes to OUT/view-url).
    #[arg(long, value_name = "ADDR")]
    pub view: Option<std::net::SocketAddr>,
}

/// In lockstep, how long to wait for a missing agent before asking whether
/// its process still exists.
const LIVENESS_CHECK: Duration = Duration::from_millis(500);

pub fn run(args: &Args) -> Result<()> {
    let stop = transport::stop_on_signals().context("install signal handlers")?;
    let scenario = Scenario::load(&args.scenario)?;
    let run_id = RunId::new(&args.run_id)?;
    let ids = scenario.agent_ids();
    let n = ids.len();
    let cam = &scenario.camera;
    let ports = WorldPorts::create(&run_id, &ids, cam.width_px, cam.height_px)?;
    let mut world = World::new(&scenario);
    let mut renderer = FrameRenderer::new(
        Camera::new(scenario.camera.clone(), scenario.arena.center()),
        scenario.seed,
    );
    wait_until_ready(
        &ports,
        n,
        Duration::from_secs_f64(args.startup_timeout),
        &stop,
    )?;
    // Tells the launcher the swarm is up: from now on an agent's death is
    // something the swarm survives, not a failed start.
    let ready_marker = args.out.join("world-ready");
    std::fs::write(&ready_marker, b"")
        .with_context(|| format!("write {}", ready_marker.display()))?;

    tracing::info!(
        run = run_id.as_str(),
        mode = args.mode.name(),
        agents = n,
        "swarm ready, ticking"
    );
    let hang_timeout = Duration::from_secs_f64(scenario.supervision.hang_timeout);
    let timeouts = Timeouts {
        hang: hang_timeout,
        first_answer: hang_timeout.max(Duration::from_secs_f64(args.startup_timeout)),
    };
    let info = RunInfo::new(run_id.as_str(), args.mode.name(), &scenario);
    let mut recorder = match args.record {
        true => Some(Recorder::create(
            &args.out.join(RECORDING_FILE),
            &info,
            RecordOptions::default(),
        )?),
        false => None,
    };
    let view = match args.view {
        Some(addr) => {
            let view = swarm_view::ViewServer::start(addr, &info)
                .with_context(|| format!("serve the live view on {addr}"))?;
            let url_file = args.out.join("view-url");
            std::fs::write(&url_file, view.url())
                .with_context(|| format!("write {}", url_file.display()))?;
            tracing::info!("live view at {}", view.url());
            Some(view)
        }
        None => None,
    };
    let shm_files_start = transport::run_file_count(&run_id);
    let mut s = Swarm {
        ctl: ControlDir::new(&args.out),
        run: run_id.clone(),
        stop: &stop,
        ids: ids.clone(),
        alive: vec![true; n],
        localizer_alive: true,
        controls: vec![ModeControl::Scenario; n],
        events: Vec::new(),
        counters: vec![AgentCounters::default(); n],
        retired: vec![RetiredCounters::default(); n],
        rejoining: vec![None; n],
        answered_once: vec![false; n],
        blocked: Duration::ZERO,
    };
    let started = Instant::now();
    let mut last_status = started;
    let mut last_live = started;
    let mut last_inbox_read = started;
    let mut collector = Collector::new(&scenario);
    collector.record_truth(world.states());
    let honest = collector.honest().to_vec();
    let mut commands = vec![Command::STOP; n];
    let mut last_command_tick: Vec<Option<u64>> = vec![None; n];
    let mut last_answer = vec![Instant::now(); n];
    // Across ticks: realtime judges silence over many short ticks.
    let mut last_check = Instant::now();
    let mut telemetry: Vec<Option<transport::Telemetry>> = vec![None; n];
    let mut reports: Vec<CommandReport> = Vec::new();
    let mut forged = 0u64;
    let mut invalid_telemetry = 0u64;
    let mut deadline_misses = 0u64;
    let mut rejoin_ticks: Vec<u64> = Vec::new();

    'ticks: for tick in 0..scenario.ticks() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let blocked_before = s.blocked;
        let events_before = s.events.len();
        for e in scenario
            .events
            .iter()
            .filter(|e| e.tick(scenario.dt) == tick)
        {
            let what = match e.kind {
                EventKind::Kill => WorldCommand::Kill(e.id),
                EventKind::Restart => WorldCommand::Restart(e.id),
            };
            match s.execute(&ports, what, tick) {
                Ok(()) => tracing::info!(tick, "{what} (scheduled)"),
                // The swarm goes on without it, as after any failure.
                Err(err) => {
                    tracing::error!(tick, "{what} (scheduled) failed: {err:#}");
                    s.events.push(EventRecord {
                        detail: Some(format!("{err:#}")),
                        ..EventRecord::new(tick, "failed", e.id)
                    });
                }
            }
        }
        // Asked-for commands are not scheduled, so looking for them a
        // hundred times a second is as good as every tick, and keeps a
        // directory read off the lockstep hot path.
        let asked = if last_inbox_read.elapsed() >= INBOX_EVERY {
            last_inbox_read = Instant::now();
            s.ctl.take_commands().context("read control commands")?
        } else {
            Vec::new()
        };
        for (seq, command) in asked {
            let result = match command {
                Ok(WorldCommand::Stop) => {
                    s.ctl.reply(seq, &Ok(format!("stopping at tick {tick}")))?;
                    tracing::info!(tick, "stop (asked)");
                    break 'ticks;
                }
                Ok(c) => {
                    tracing::info!(tick, "{c} (asked)");
                    s.execute(&ports, c, tick)
                        .map(|()| format!("{c}: done at tick {tick}"))
                        .map_err(|e| format!("{e:#}"))
                }
                Err(e) => Err(e),
            };
            s.ctl.reply(seq, &result)?;
        }
        if s.blocked > blocked_before {
            // Nobody could answer while the world itself was waiting.
            last_answer.iter_mut().for_each(|a| *a = Instant::now());
        }
        // Realtime: time spent waiting for restarts is not the swarm's lateness.
        let clock_start = started + s.blocked;
        let deadline = clock_start + Duration::from_secs_f64((tick + 1) as f64 * scenario.dt);
        let truth_now: Vec<RobotState> = world.states().to_vec();
        let sensors = world.sensors();
        ports.publish_sensors(tick, &sensors, &s.controls)?;
        let lit = (tick % n as u64) as usize;
        let led = world.states()[lit];
        let mut frame_recorded = Ok(());
        ports.publish_frame(tick, ids[lit], |pixels| {
            renderer.render(tick, ids[lit], Some((led.x, led.y)), pixels);
            if let Some(r) = recorder.as_mut().filter(|r| r.wants_frame(tick)) {
                frame_recorded = r.record_frame(&FrameView {
                    tick,
                    lit: ids[lit],
                    width: cam.width_px,
                    height: cam.height_px,
                    pixels,
                });
            }
        })?;
        frame_recorded?;
        ports.notify_tick(tick)?;

        let mut answered = vec![false; n];
        let mut localizer_done = !s.localizer_alive;
        let tick_started = Instant::now();
        loop {
            let remaining = match args.mode {
                Mode::Lockstep => LIVENESS_CHECK,
                Mode::Realtime => deadline.saturating_duration_since(Instant::now()),
            };
            let done = ports.wait_done(remaining.min(LIVENESS_CHECK))?;
            localizer_done |= done.contains(&LOCALIZER_DONE);
            reports.clear();
            ports.receive_commands(&mut reports)?;
            for r in reports.drain(..) {
                let Some(i) = ids.iter().position(|&id| id == r.agent) else {
                    continue;
                };
                if !r.authentic {
                    forged += 1;
                    continue;
                }
                if r.telemetry.validate(n).is_err() {
                    invalid_telemetry += 1;
                    continue;
                }
                if r.tick == tick {
                    if let Some(since) = s.rejoining[i]
                        && r.telemetry.counters.fixes_fused > 0
                    {
                        // Its first fix: it moves again.
                        s.rejoining[i] = None;
                        rejoin_ticks.push(tick - since);
                        s.events
                            .push(EventRecord::new(tick, "rejoin", Target::Agent(r.agent)));
                    }
                    answered[i] = true;
                    s.answered_once[i] = true;
                    last_answer[i] = Instant::now();
                    commands[i] = r.command;
                    last_command_tick[i] = Some(tick);
                    s.counters[i] = r.telemetry.counters;
                    telemetry[i] = Some(r.telemetry);
                }
            }
            let everyone = (0..n).all(|i| answered[i] || !s.alive[i]);
            if args.mode == Mode::Lockstep && everyone && localizer_done {
                break;
            }
            if stop.load(Ordering::Relaxed) {
                break;
            }
            if last_check.elapsed() >= LIVENESS_CHECK {
                last_check = Instant::now();
                // A process that is gone or hung must not stall the swarm.
                let waited = match args.mode {
                    Mode::Lockstep => tick_started.elapsed(),
                    Mode::Realtime => Duration::MAX, // silence since the last answer
                };
                let blocked = s.blocked;
                s.check_liveness(tick, &answered, &last_answer, waited, timeouts)?;
                if s.blocked > blocked {
                    // Killing a hung process took time nobody could answer in.
                    last_answer.iter_mut().for_each(|a| *a = Instant::now());
                }
                if !s.localizer_alive {
                    localizer_done = true;
                } else if !localizer_done && args.mode == Mode::Lockstep && waited >= timeouts.hang
                {
                    s.hung(Target::Process(ProcessKind::Localizer), tick)?;
                    localizer_done = true;
                }
            }
            if args.mode == Mode::Realtime && Instant::now() >= deadline {
                break;
            }
        }
        if args.mode == Mode::Realtime {
            deadline_misses += answered
                .iter()
                .zip(&s.alive)
                .filter(|(a, l)| !**a && **l)
                .count() as u64;
            // Realtime agents are judged by how long since their last
            // answer, across ticks.
            if last_check.elapsed() >= LIVENESS_CHECK {
                let blocked = s.blocked;
                s.check_liveness(tick, &answered, &last_answer, Duration::MAX, timeouts)?;
                if s.blocked > blocked {
                    last_answer.iter_mut().for_each(|a| *a = Instant::now());
                }
            }
        }
        world::apply_command_watchdog(tick, &last_command_tick, &mut commands);

        for (i, t) in telemetry.iter().enumerate() {
            if let Some(t) = t.as_ref().filter(|_| answered[i]) {
                let (d_in, d_out) = (t.asked.len(), t.sent_to.len());
                collector.record_agent(i, &t.trust, &t.estimate, &truth_now[i], d_in, d_out);
                collector.record_traffic(i, &s.counters[i], d_in, d_out);
            }
        }
        if last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            let elapsed = started.elapsed().saturating_sub(s.blocked).as_secs_f64();
            tracing::info!(
                "tick {}/{} ({:.1}x real time), deadline misses {deadline_misses}",
                tick + 1,
                scenario.ticks(),
                (tick + 1) as f64 * scenario.dt / elapsed.max(1e-9)
            );
        }
        if last_live.elapsed() >= LIVE_EVERY {
            last_live = Instant::now();
            let live = LiveStatus {
                tick,
                ticks: scenario.ticks(),
                localizer_alive: s.localizer_alive,
                alive: s.alive.clone(),
                agents: (0..n)
                    .map(|i| telemetry[i].clone().filter(|_| s.alive[i]))
                    .collect(),
                events: s.events.clone(),
            };
            swarm_common::results::write_json(
                &args.out.join(swarm_common::snapshot::LIVE_STATUS_FILE),
                &live,
            )?;
        }
        let report = world.step(&commands);
        if recorder.is_some() || view.is_some() {
            let snapshot = TickSnapshot {
                tick,
                time_s: tick as f64 * scenario.dt,
                truth: truth_now,
                agents: (0..n)
                    .map(|i| telemetry[i].clone().filter(|_| answered[i] && s.alive[i]))
                    .collect(),
                events: s.events[events_before..].to_vec(),
                contacts: report.new_contacts.clone(),
            };
            if let Some(r) = recorder.as_mut() {
                r.record(&snapshot)?;
            }
            if let Some(v) = &view {
                v.publish(&snapshot);
            }
        }
        collector.record_truth(world.states());
        collector.record_step(
            &report.new_contacts,
            world.pair_distance_min(&honest),
            world.states(),
        );
    }
    // Counted while every process is still up: what a long run accumulated.
    let shm_files_end = transport::run_file_count(&run_id);
    ports.notify_stop()?;
    tracing::info!(ticks = world.tick(), deadline_misses, forged, "done");

    let mut messages = Messages::default();
    for (c, r) in s.counters.iter().zip(&s.retired) {
        messages.add(c);
        messages.add(&r.counters());
    }
    let mut summary = collector.finish(
        run_id.as_str().to_string(),
        args.mode.name(),
        &scenario,
        messages,
        started.elapsed().as_secs_f64(),
    );
    summary.ticks = world.tick();
    summary.deadline_misses = deadline_misses;
    summary.forged_commands = forged;
    summary.invalid_telemetry = invalid_telemetry;
    summary.events = s.events;
    summary.rejoin_ticks = rejoin_ticks;
    summary.shm_files = [Some(shm_files_start), Some(shm_files_end)];
    if let Some(r) = recorder {
        r.finish()?;
    }
    if let Some(v) = view {
        v.shutdown();
    }
    swarm_common::results::write_json(&args.out.join("world-summary.json"), &summary)?;
    Ok(())
}

const LIVE_EVERY: Duration = Duration::from_millis(200);
/// How often the world looks for `swarm ctl` and supervisor commands.
const INBOX_EVERY: Duration = Duration::from_millis(10);

/// How long a live process may be silent before it counts as hung.
#[derive(Clone, Copy, Debug)]
struct Timeouts {
    hang: Duration,
    /// For an agent that has not answered since it (re)started.
    first_answer: Duration,
}

/// What the world knows and does about the swarm's processes.
struct Swarm<'a> {
    ctl: ControlDir,
    run: RunId,
    stop: &'a AtomicBool,
    ids: Vec<AgentId>,
    alive: Vec<bool>,
    localizer_alive: bool,
    controls: Vec<ModeControl>,
    events: Vec<EventRecord>,
    counters: Vec<AgentCounters>,
    retired: Vec<RetiredCounters>,
    /// Restart tick of agents that have not rejoined yet.
    rejoining: Vec<Option<u64>>,
    /// Whether each agent's current process has sent a command yet.
    answered_once: Vec<bool>,
    /// Wall time spent waiting for the launcher to kill and restart.
    blocked: Duration,
}

impl Swarm<'_> {
    fn index(&self, id: AgentId) -> Result<usize> {
        self.ids
            .iter()
            .position(|&x| x == id)
            .with_context(|| format!("robot {id} is not in this swarm (robots {:?})", self.ids))
    }

    /// Carries out `what` between ticks (before `tick`), as scheduled events
    /// and `swarm ctl` ask.
    fn execute(&mut self, ports: &WorldPorts, what: WorldCommand, tick: u64) -> Result<()> {
        let blocked_from = Instant::now();
        let record = |s: &mut Self, kind: &str, id: Target, detail: Option<String>| {
            s.events.push(EventRecord {
                detail,
                ..EventRecord::new(tick, kind, id)
            });
        };
        match what {
            WorldCommand::Kill(t) => {
                match t {
                    Target::Agent(id) => {
                        let i = self.index(id)?;
                        self.kill(ProcessRequest::Kill(t), &transport::names::agent_node(id))?;
                        self.alive[i] = false;
                    }
                    Target::Process(ProcessKind::Localizer) => {
                        self.kill(ProcessRequest::Kill(t), transport::names::LOCALIZER_NODE)?;
                        self.localizer_alive = false;
                    }
                }
                record(self, "kill", t, None);
            }
            WorldCommand::Restart(t) => {
                let (node, done_id) = match t {
                    Target::Agent(id) => (transport::names::agent_node(id), self.index(id)? + 1),
                    Target::Process(ProcessKind::Localizer) => {
                        (transport::names::LOCALIZER_NODE.to_string(), LOCALIZER_DONE)
                    }
                };
                let believed_alive = match t {
                    Target::Agent(_) => self.alive[done_id - 1],
                    Target::Process(_) => self.localizer_alive,
                };
                if believed_alive {
                    if live_nodes(&self.run)?.contains(&node) {
                        // Restarting a live process means replacing it.
                        self.kill(ProcessRequest::Kill(t), &node)?;
                    } else {
                        // It died before the liveness check noticed.
                        record(self, "lost", t, None);
                    }
                    self.set_alive(t, false);
                }
                self.restart(ports, t, done_id, tick)?;
                if let Target::Agent(_) = t {
                    let i = done_id - 1;
                    self.answered_once[i] = false;
                    self.retired[i].add(&self.counters[i]);
                    self.counters[i] = AgentCounters::default();
                    self.rejoining[i] = Some(tick);
                }
                self.set_alive(t, true);
                record(self, "restart", t, None);
            }
            WorldCommand::Misbehave(id, mode) => {
                let i = self.index(id)?;
                self.controls[i] = ModeControl::Misbehave(mode);
                record(self, "misbehave", Target::Agent(id), Some(mode.to_string()));
            }
            WorldCommand::Honest(id) => {
                let i = self.index(id)?;
                self.controls[i] = ModeControl::Honest;
                record(self, "honest", Target::Agent(id), None);
            }
            WorldCommand::Stop => {}
        }
        self.blocked += blocked_from.elapsed();
        Ok(())
    }

    /// Marks processes that are gone as lost and kills those alive but
    /// silent for `hang_timeout` (by `waited` this tick, or since their last
    /// answer when `waited` is `Duration::MAX`).
    fn check_liveness(
        &mut self,
        tick: u64,
        answered: &[bool],
        last_answer: &[Instant],
        waited: Duration,
        timeouts: Timeouts,
    ) -> Result<()> {
        let live = live_nodes(&self.run)?;
        let mut hung = Vec::new();
        for i in 0..self.ids.len() {
            let id = self.ids[i];
            if answered[i] || !self.alive[i] {
                continue;
            }
            let silent = if waited == Duration::MAX {
                last_answer[i].elapsed()
            } else {
                waited
            };
            // Before its first answer an agent may still be starting (its
            // first tick connects it to its peers): it gets longer.
            let limit = if self.answered_once[i] {
                timeouts.hang
            } else {
                timeouts.first_answer
            };
            let node_alive = live
                .iter()
                .any(|n| transport::names::agent_of_node(n) == Some(id));
            if !node_alive {
                self.alive[i] = false;
                self.events
                    .push(EventRecord::new(tick, "lost", Target::Agent(id)));
                tracing::warn!(
                    agent = id,
                    tick,
                    "agent process is gone; its robot stops, the swarm goes on"
                );
            } else if silent >= limit {
                hung.push(id);
            }
        }
        // Judged before any kill: waiting for one must not make others look silent.
        for id in hung {
            self.hung(Target::Agent(id), tick)?;
        }
        if self.localizer_alive && !live.iter().any(|n| n == transport::names::LOCALIZER_NODE) {
            self.localizer_alive = false;
            self.events.push(EventRecord::new(
                tick,
                "lost",
                Target::Process(ProcessKind::Localizer),
            ));
            tracing::warn!(
                tick,
                "the camera-localizer is gone; agents dead-reckon until it is back"
            );
        }
        Ok(())
    }

    fn set_alive(&mut self, t: Target, alive: bool) {
        match t {
            Target::Agent(id) => {
                if let Ok(i) = self.index(id) {
                    self.alive[i] = alive;
                }
            }
            Target::Process(ProcessKind::Localizer) => self.localizer_alive = alive,
        }
    }

    /// Has a hung process killed (the launcher counts it as failed).
    fn hung(&mut self, t: Target, tick: u64) -> Result<()> {
        tracing::warn!(tick, "{t} is alive but silent; killing it");
        let node = match t {
            Target::Agent(id) => transport::names::agent_node(id),
            Target::Process(ProcessKind::Localizer) => transport::names::LOCALIZER_NODE.into(),
        };
        let started = Instant::now();
        self.kill(ProcessRequest::Hung(t), &node)?;
        self.blocked += started.elapsed();
        match t {
            Target::Agent(id) => {
                let i = self.index(id)?;
                self.alive[i] = false;
            }
            Target::Process(ProcessKind::Localizer) => self.localizer_alive = false,
        }
        self.events.push(EventRecord::new(tick, "hung", t));
        Ok(())
    }

    /// Asks the launcher to SIGKILL a process and waits until it is gone, so
    /// the kill lands exactly between two ticks.
    fn kill(&self, request: ProcessRequest, node: &str) -> Result<()> {
        let path = self.ctl.request(request).context("write a kill request")?;
        let started = Instant::now();
        let mut warned_at = KILL_WARN_EVERY;
        while live_nodes(&self.run)?.iter().any(|n| n == node) || path.exists() {
            if self.stop.load(Ordering::Relaxed) {
                bail!("stopped while waiting for {node} to be killed");
            }
            // A slow launcher (an overloaded machine) is waited for: the
            // world dies with the launcher anyway (parent-death signal).
            if started.elapsed() > warned_at {
                tracing::warn!(
                    "{node} not killed after {:.0} s; still waiting for the launcher",
                    started.elapsed().as_secs_f64()
                );
                warned_at += KILL_WARN_EVERY;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(())
    }

    /// Asks the launcher to start a process again and waits for its ready
    /// (`done` id `done_id`), so it joins exactly at `tick`.
    fn restart(&self, ports: &WorldPorts, t: Target, done_id: usize, tick: u64) -> Result<()> {
        // A `done` the old process sent for the last tick may still be
        // queued; taken for the new process's ready, it would let the world
        // tick before the new process listens.
        while !ports.wait_done(Duration::ZERO)?.is_empty() {}
        self.ctl
            .clear_gone(t)
            .context("clear the control directory")?;
        self.ctl
            .request(ProcessRequest::Restart(t, tick))
            .context("write a restart request")?;
        let started = Instant::now();
        loop {
            if self.stop.load(Ordering::Relaxed) {
                bail!("stopped while waiting for {t} to restart");
            }
            if self.ctl.is_gone(t) {
                bail!("{t} exited before it was ready");
            }
            if started.elapsed() > RESTART_TIMEOUT {
                bail!(
                    "{t} did not come back within {} s",
                    RESTART_TIMEOUT.as_secs()
                );
            }
            if ports
                .wait_done(Duration::from_millis(50))?
                .contains(&done_id)
            {
                return Ok(());
            }
        }
    }
}

/// Waits for the localizer (done id 0) and every agent (done id index + 1)
/// to announce that their ports exist.
fn wait_until_ready(
    ports: &WorldPorts,
    n: usize,
    timeout: Duration,
    stop: &AtomicBool,
) -> Result<()> {
    let started = Instant::now();
    let mut ready = vec![false; n + 1];
    while !ready.iter().all(|r| *r) {
        if stop.load(Ordering::Relaxed) {
            bail!("stopped while waiting for the swarm to start");
        }
        if started.elapsed() > timeout {
            let missing: Vec<String> = ready
                .iter()
                .enumerate()
                .filter(|(_, r)| !**r)
                .map(|(i, _)| {
                    if i == 0 {
                        "camera-localizer".to_string()
                    } else {
                        format!("agent #{i}")
                    }
                })
                .collect();
            bail!(
                "not ready after {:.0} s: {}",
                timeout.as_secs_f64(),
                missing.join(", ")
            );
        }
        for id in ports.wait_done(Duration::from_millis(100))? {
            if let Some(r) = ready.get_mut(id) {
                *r = true;
            }
        }
    }
    Ok(())
}

/// Names of this run's nodes whose processes are alive (a process that exited
/// normally has removed its node; a killed one shows as dead).
fn live_nodes(run: &RunId) -> Result<Vec<String>> {
    Ok(transport::list_nodes(run)?
        .into_iter()
        .filter(|n| n.status == transport::NodeStatus::Alive)
        .map(|n| n.name)
        .collect())
}

/// How often the world says it is still waiting for a kill.
const KILL_WARN_EVERY: Duration = Duration::from_secs(10);

/// How long a restarted process may take to be up.
const RESTART_TIMEOUT: Duration = Duration::from_secs(30);
