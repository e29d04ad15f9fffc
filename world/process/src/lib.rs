//! The world process: each tick it publishes every robot's sensor packet,
//! announces the tick, renders the camera frame in place into shared memory
//! while the agents step (and wakes the localizer for it), collects the
//! agents' commands, and advances the physics.
//!
//! - `lockstep`: the tick advances when every live agent has sent its command
//!   for it and the localizer has finished its frame; an agent whose process
//!   is gone is not waited for (its robot stops by the command watchdog).
//!   Deterministic: the same ground truth as `swarm sim`, bit for bit.
//! - `realtime`: ticks follow the wall clock at 1/dt; a command that has not
//!   arrived by the next tick is a missed deadline and the last one holds,
//!   until the watchdog stops the robot.
//!
//! What a tick means is the [`SwarmHost`]'s, the same as in `swarm sim`;
//! this loop only feeds it from the ports and the wall clock (its statistics
//! come from the telemetry the agents send with their commands) and sends
//! the summary to the launcher over the control channel.

use anyhow::{Context, Result, bail};
use std::collections::{HashSet, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use swarm_common::AgentId;
use swarm_common::linkfault::LiveLinks;
use swarm_common::results::EventKind;
use swarm_common::scenario::{EventKind as ScheduledKind, ProcessKind, Scenario, Target};
use swarm_common::snapshot::{FrameView, LiveAgent, LiveStatus, RunInfo, RunMode};
use swarm_recording::{Outputs, RECORDING_FILE, RecordOptions, Recorder};
use transport::control::{ChannelError, FromWorld, Outbox, ProcessRequest, ToWorld, WorldCommand};
use transport::{CommandReport, Done, ModeControl, RunId, WorldPorts};
use world::host::SwarmHost;

/// `--mode`: lockstep or realtime (a world never runs as `sim`).
fn parse_mode(text: &str) -> Result<RunMode, String> {
    match text.parse()? {
        RunMode::Sim => {
            Err("the world runs lockstep or realtime; `swarm sim` is one process".into())
        }
        m => Ok(m),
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
    #[arg(long, value_parser = parse_mode, default_value = "lockstep")]
    pub mode: RunMode,
    /// The run's directory (the recording goes there).
    #[arg(long)]
    pub out: PathBuf,
    /// How long to wait for every process to be ready (s).
    #[arg(long, default_value_t = 60.0)]
    pub startup_timeout: f64,
    /// Write OUT/recording.mcap.
    #[arg(long)]
    pub record: bool,
    /// With --record: every agent's sensor packet and camera fix too.
    #[arg(long, requires = "record")]
    pub record_sensors: bool,
    /// Serve the live view on this address (its URL goes to the launcher).
    #[arg(long, value_name = "ADDR")]
    pub view: Option<std::net::SocketAddr>,
    /// Serve the recording's channels live (Foxglove WebSocket) on this address.
    #[arg(long, value_name = "ADDR")]
    pub foxglove: Option<std::net::SocketAddr>,
    /// The inherited fd of the world's end of the launcher's control
    /// channel (`transport::control`).
    #[arg(long, value_name = "FD")]
    pub control_fd: std::os::fd::RawFd,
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
    let channel = Channel::open(args.control_fd)?;
    let cam = &scenario.camera;
    // A run id used again after its launcher was killed: the dead world's
    // node still holds the single-writer ports (sensors, frame, clock,
    // tick), and new nodes do not clean up dead ones (`iceoryx_config`).
    if let Err(e) = transport::cleanup_dead_nodes(&run_id) {
        tracing::warn!("cannot clean up the run's dead nodes: {e}");
    }
    let ports = WorldPorts::create(&run_id, &ids, cam.width_px, cam.height_px)?;
    wait_until_ready(
        &ports,
        &ids,
        Duration::from_secs_f64(args.startup_timeout),
        &stop,
    )?;
    // From now on an agent's death is something the swarm survives, not a
    // failed start.
    channel.send(FromWorld::Ready)?;

    tracing::info!(
        run = run_id.as_str(),
        mode = args.mode.as_str(),
        agents = n,
        "swarm ready, ticking"
    );
    let hang_timeout = Duration::from_secs_f64(scenario.supervision.hang_timeout);
    let info = RunInfo::new(run_id.as_str(), args.mode, &scenario);
    let outputs = Outputs {
        file: args.record.then(|| args.out.join(RECORDING_FILE)),
        foxglove: args.foxglove,
    };
    let record_options = RecordOptions {
        sensors: args.record_sensors,
        ..RecordOptions::default()
    };
    let recorder = Recorder::open(&outputs, &info, record_options)?;
    if let Some(addr) = recorder.as_ref().and_then(Recorder::foxglove_addr) {
        tracing::info!("foxglove: ws://{addr}");
    }
    let view = match args.view {
        Some(addr) => {
            let view = swarm_view::ViewServer::start(addr, &info)
                .with_context(|| format!("serve the live view on {addr}"))?;
            channel.send(FromWorld::ViewUrl(view.url()))?;
            tracing::info!("live view at {}", view.url());
            Some(view)
        }
        None => None,
    };
    let shm_files_start = transport::run_file_count(&run_id);
    let now = Instant::now();
    let mut d = Driver {
        args,
        ports,
        host: SwarmHost::new(&scenario),
        s: Swarm {
            channel,
            run: run_id.clone(),
            stop: &stop,
            controls: vec![ModeControl::Scenario; n],
            live_links: LiveLinks::default(),
            answered_once: vec![false; n],
            blocked: Duration::ZERO,
        },
        recorder,
        view,
        timeouts: Timeouts {
            hang: hang_timeout,
            first_answer: hang_timeout.max(Duration::from_secs_f64(args.startup_timeout)),
        },
        started: now,
        last_status: now,
        last_live: now,
        last_answer: vec![now; n],
        answered_since_publish: vec![false; n],
        last_check: now,
        reports: Vec::new(),
        forged: 0,
        invalid_telemetry: 0,
        deadline_misses: 0,
        lost_only_listings: 0,
    };
    for _ in 0..scenario.ticks() {
        if stop.load(Ordering::Relaxed) || d.tick()? == Flow::Stop {
            break;
        }
    }
    // Counted while every process is still up: what a long run accumulated.
    let shm_files_end = transport::run_file_count(&run_id);
    d.ports.notify_stop()?;
    let (deadline_misses, forged) = (d.deadline_misses, d.forged);
    tracing::info!(ticks = d.host.tick(), deadline_misses, forged, "done");
    let mut summary = d.host.finish(
        run_id.as_str().to_string(),
        args.mode.as_str(),
        d.started.elapsed().as_secs_f64(),
    );
    summary.deadline_misses = deadline_misses;
    summary.forged_commands = forged;
    summary.invalid_telemetry = d.invalid_telemetry;
    summary.shm_files = [Some(shm_files_start), Some(shm_files_end)];
    summary.world_wakeups = Some(d.ports.wakeups());
    summary.lost_only_node_listings = Some(d.lost_only_listings);
    summary.ticking_wall_time_s = Some(summary.wall_time_s);
    if let Some(r) = d.recorder {
        r.finish()?;
    }
    if let Some(v) = d.view {
        v.shutdown();
    }
    d.s.channel.send(FromWorld::Summary(Box::new(summary)))?;
    Ok(())
}

const LIVE_EVERY: Duration = Duration::from_millis(200);

/// Whether the run goes on after a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Flow {
    Continue,
    Stop,
}

/// The world process's loop: the [`SwarmHost`] driven by the ports and the
/// wall clock.
struct Driver<'a> {
    args: &'a Args,
    ports: WorldPorts,
    host: SwarmHost,
    s: Swarm<'a>,
    recorder: Option<Recorder>,
    view: Option<swarm_view::ViewServer>,
    timeouts: Timeouts,
    started: Instant,
    last_status: Instant,
    last_live: Instant,
    /// Per agent: since when the world has been waiting for its answer
    /// (realtime judges silence by it, across ticks).
    last_answer: Vec<Instant>,
    /// Per agent: it answered after the last tick was announced, so its
    /// silence starts with the next announcement, not with its answer: an
    /// overloaded world that is slow to announce a tick must not take the
    /// agents waiting for it for hung ones.
    answered_since_publish: Vec<bool>,
    /// Across ticks: realtime judges silence over many short ticks.
    last_check: Instant,
    reports: Vec<CommandReport>,
    forged: u64,
    /// Answers whose telemetry failed validation (dropped, like forged ones).
    invalid_telemetry: u64,
    deadline_misses: u64,
    /// Node listings made only to see whether a lost agent was back.
    lost_only_listings: u64,
}

impl Driver<'_> {
    fn tick(&mut self) -> Result<Flow> {
        let tick = self.host.tick();
        let blocked_before = self.s.blocked;
        self.host.begin_tick();
        self.scheduled_faults();
        if self.asked_commands()? == Flow::Stop {
            return Ok(Flow::Stop);
        }
        if self.s.blocked > blocked_before {
            // Nobody could answer while the world itself was waiting.
            self.last_answer
                .iter_mut()
                .for_each(|a| *a = Instant::now());
        }
        // Realtime: time spent waiting for restarts is not the swarm's lateness.
        let dt = self.host.scenario().dt;
        let deadline =
            self.started + self.s.blocked + Duration::from_secs_f64((tick + 1) as f64 * dt);
        self.publish()?;
        self.collect_answers(deadline)?;
        if self.args.mode == RunMode::Realtime {
            self.deadline_misses += self.host.unanswered() as u64;
            // Realtime agents are judged by how long since their last
            // answer, across ticks.
            if self.last_check.elapsed() >= LIVENESS_CHECK {
                self.check_liveness(Duration::MAX)?;
            }
        }
        self.status(tick)?;
        let snapshot = self
            .host
            .end_tick(self.recorder.is_some() || self.view.is_some());
        if let Some(snapshot) = snapshot {
            if let Some(r) = self.recorder.as_mut() {
                r.record(&snapshot)?;
            }
            if let Some(v) = &self.view {
                v.publish(&snapshot);
            }
        }
        Ok(Flow::Continue)
    }

    fn scheduled_faults(&mut self) {
        let tick = self.host.tick();
        for (kind, target) in self.host.scheduled() {
            let what = match kind {
                ScheduledKind::Kill => WorldCommand::Kill(target),
                ScheduledKind::Restart => WorldCommand::Restart(target),
            };
            match self.s.execute(&mut self.host, &self.ports, what.clone()) {
                Ok(()) => tracing::info!(tick, "{what} (scheduled)"),
                // The swarm goes on without it, as after any failure.
                Err(err) => {
                    tracing::error!(tick, "{what} (scheduled) failed: {err:#}");
                    self.host
                        .record(EventKind::Failed, target, Some(format!("{err:#}")));
                }
            }
        }
    }

    /// Carries out what `swarm ctl` and the supervisor asked for (taken
    /// between two ticks, so it lands on a tick boundary).
    fn asked_commands(&mut self) -> Result<Flow> {
        let tick = self.host.tick();
        while let Some((seq, command)) = self.s.channel.next_command()? {
            let result = match command {
                WorldCommand::Stop => {
                    self.s.channel.send(FromWorld::Done {
                        seq,
                        result: Ok(format!("stopping at tick {tick}")),
                    })?;
                    tracing::info!(tick, "stop (asked)");
                    return Ok(Flow::Stop);
                }
                c => {
                    tracing::info!(tick, "{c} (asked)");
                    let done = format!("{c}: done at tick {tick}");
                    self.s
                        .execute(&mut self.host, &self.ports, c)
                        .map(|()| done)
                        .map_err(|e| format!("{e:#}"))
                }
            };
            self.s.channel.send(FromWorld::Done { seq, result })?;
        }
        Ok(Flow::Continue)
    }

    /// Publishes this tick's sensors, announces the tick, then renders and
    /// publishes its frame.
    fn publish(&mut self) -> Result<()> {
        let tick = self.host.tick();
        let sensors = self.host.sensors();
        self.ports
            .publish_sensors(tick, &sensors, &self.s.controls, &self.s.live_links)?;
        // The fixes of the last frame, taken before this tick's can come in:
        // in lockstep all are in, as the localizer answered the last tick;
        // the agents take them now. (Realtime: those that have reached the
        // world by now.)
        let records_sensors = self
            .recorder
            .as_ref()
            .is_some_and(Recorder::records_sensors);
        let mut fixes = Vec::new();
        if records_sensors {
            fixes = self.ports.fixes()?;
            self.host.keep_fixes_taken(&mut fixes);
        }
        // Only the answer that completes the tick wakes the world.
        let agents = (0..self.host.ids().len())
            .filter(|&i| self.host.is_alive(i))
            .count();
        self.ports
            .notify_tick_awaiting(tick, self.host.localizer_alive(), agents)?;
        let announced = Instant::now();
        // Rendered while the agents step (their fixes are of the frame
        // before); the localizer waits for it. Before the announcement, it
        // held up every agent for about a third of a millisecond a tick.
        let lit = self.host.lit();
        let cam = &self.host.scenario().camera;
        let (width, height) = (cam.width_px, cam.height_px);
        let (host, recorder) = (&mut self.host, &mut self.recorder);
        let mut frame_recorded = Ok(());
        self.ports.publish_frame(tick, lit, |pixels| {
            host.render_frame(pixels);
            if let Some(r) = recorder.as_mut().filter(|r| r.wants_frame(tick)) {
                frame_recorded = r.record_frame(&FrameView {
                    tick,
                    lit,
                    width,
                    height,
                    pixels,
                });
            }
        })?;
        frame_recorded?;
        // The last tick's statistics, also while the agents step.
        self.host.settle();
        for (since, answered) in self
            .last_answer
            .iter_mut()
            .zip(self.answered_since_publish.iter_mut())
        {
            if std::mem::take(answered) {
                *since = announced;
            }
        }
        // Written while the agents step.
        if let Some(r) = self.recorder.as_mut().filter(|_| records_sensors) {
            r.record_sensors(tick, &sensors, &fixes, self.host.alive())?;
        }
        Ok(())
    }

    /// Takes the agents' answers until everyone alive has answered
    /// (lockstep) or the tick's deadline passed (realtime).
    fn collect_answers(&mut self, deadline: Instant) -> Result<()> {
        let lockstep = self.args.mode == RunMode::Lockstep;
        let mut localizer_done = !self.host.localizer_alive();
        let tick_started = Instant::now();
        loop {
            let remaining = match lockstep {
                true => LIVENESS_CHECK,
                false => deadline.saturating_duration_since(Instant::now()),
            };
            // A wake-up only: a `done` carries no tick. The localizer's
            // "ready" sent again on the hello can arrive in the first ticks,
            // and taken for an answer it ended a tick before its fix was out.
            self.ports.wait_done(remaining.min(LIVENESS_CHECK))?;
            // Its answer notifies only if it completes the tick: the count
            // says whether it answered this tick.
            localizer_done |= self.ports.localizer_answered(self.host.tick());
            self.take_answers()?;
            // Lockstep does not wait for a lost agent, so a tick rarely
            // lasts until the liveness check below: look for lost agents
            // that are back (behind a bridge) at its pace all the same.
            if lockstep && self.host.any_lost() && self.last_check.elapsed() >= LIVENESS_CHECK {
                self.check_liveness(tick_started.elapsed())?;
            }
            if lockstep && self.host.everyone_answered() && localizer_done {
                break;
            }
            if self.s.stop.load(Ordering::Relaxed) {
                break;
            }
            if self.last_check.elapsed() >= LIVENESS_CHECK {
                // A process that is gone or hung must not stall the swarm.
                let waited = match lockstep {
                    true => tick_started.elapsed(),
                    false => Duration::MAX, // silence since the last answer
                };
                self.check_liveness(waited)?;
                if !self.host.localizer_alive() {
                    localizer_done = true;
                } else if !localizer_done && lockstep && waited >= self.timeouts.hang {
                    self.s
                        .hung(&mut self.host, &[Target::Process(ProcessKind::Localizer)])?;
                    localizer_done = true;
                }
            }
            if !lockstep && Instant::now() >= deadline {
                break;
            }
        }
        Ok(())
    }

    /// Hands this tick's commands to the host; counts forged ones and those
    /// whose telemetry is invalid.
    fn take_answers(&mut self) -> Result<()> {
        let tick = self.host.tick();
        self.reports.clear();
        self.ports.receive_commands(&mut self.reports)?;
        for r in self.reports.drain(..) {
            let Ok(i) = self.host.index_of(r.agent) else {
                continue;
            };
            if !r.authentic {
                self.forged += 1;
                continue;
            }
            if r.telemetry.validate(self.last_answer.len()).is_err() {
                self.invalid_telemetry += 1;
                continue;
            }
            // Any answer, even one too late for its tick, shows the process
            // alive and working: an overloaded agent that always answers
            // late is slow, not hung.
            self.s.answered_once[i] = true;
            self.last_answer[i] = Instant::now();
            self.answered_since_publish[i] = true;
            if r.tick == tick {
                self.host.answer(i, r.command, r.telemetry);
            }
        }
        Ok(())
    }

    fn check_liveness(&mut self, waited: Duration) -> Result<()> {
        self.last_check = Instant::now();
        // Listing the nodes took 25 ms at 200 agents, every half second
        // (realtime ticks were missed in bursts after it). It judges only
        // the silent and the lost that may come back: with none, it would
        // change nothing.
        let localizer_heard =
            !self.host.localizer_alive() || self.ports.localizer_answered(self.host.tick());
        let everyone_heard = self.host.everyone_answered() && localizer_heard;
        if everyone_heard {
            if !self.may_come_back()? {
                return Ok(());
            }
            self.lost_only_listings += 1;
        }
        let blocked = self.s.blocked;
        self.s
            .check_liveness(&mut self.host, &mut self.last_answer, waited, self.timeouts)?;
        if self.s.blocked > blocked {
            // Killing a hung process took time nobody could answer in.
            self.last_answer
                .iter_mut()
                .for_each(|a| *a = Instant::now());
        }
        Ok(())
    }

    /// Whether a lost agent may be reachable again without a restart: its
    /// process may live on (behind a bridge, or the launcher has not said
    /// it ended). One that crashed and stays down is no reason to list the
    /// nodes every half second.
    fn may_come_back(&mut self) -> Result<bool> {
        // Whatever has come is passed over as between ticks.
        self.s.channel.take_waiting()?;
        let (host, channel) = (&self.host, &self.s.channel);
        Ok((host.ids().iter().enumerate())
            .any(|(i, &id)| host.is_lost(i) && !channel.ended(Target::Agent(id))))
    }

    /// Scenario time over wall time after `tick`, the waits for the
    /// launcher not counted.
    fn speed(&self, tick: u64) -> f64 {
        let elapsed = self
            .started
            .elapsed()
            .saturating_sub(self.s.blocked)
            .as_secs_f64();
        (tick + 1) as f64 * self.host.scenario().dt / elapsed.max(1e-9)
    }

    /// The status line once a second, and the live status for the launcher.
    fn status(&mut self, tick: u64) -> Result<()> {
        let ticks = self.host.scenario().ticks();
        if self.last_status.elapsed() >= Duration::from_secs(1) {
            self.last_status = Instant::now();
            tracing::info!(
                "tick {}/{} ({:.1}x real time), deadline misses {}",
                tick + 1,
                ticks,
                self.speed(tick),
                self.deadline_misses
            );
        }
        if self.last_live.elapsed() >= LIVE_EVERY {
            self.last_live = Instant::now();
            let h = &self.host;
            let live = LiveStatus {
                tick,
                ticks,
                localizer_alive: h.localizer_alive(),
                alive: h.alive().to_vec(),
                agents: (0..h.ids().len())
                    .map(|i| {
                        h.answers()[i]
                            .as_ref()
                            .or(h.latest()[i].as_ref())
                            .filter(|_| h.is_alive(i))
                            .map(LiveAgent::from)
                    })
                    .collect(),
                events: h.events().to_vec(),
                speed_x_realtime: self.speed(tick),
                deadline_misses: self.deadline_misses,
            };
            // Superseded by the next one: dropped while the launcher is behind.
            self.s.channel.offer(FromWorld::Status(Box::new(live)));
        }
        Ok(())
    }
}

/// How long a live process may be silent before it counts as hung.
#[derive(Clone, Copy, Debug)]
struct Timeouts {
    hang: Duration,
    /// For an agent that has not answered since it (re)started.
    first_answer: Duration,
}

/// What the world does about the swarm's processes (through the launcher);
/// what it believes about them is the host's.
struct Swarm<'a> {
    channel: Channel,
    run: RunId,
    stop: &'a AtomicBool,
    controls: Vec<ModeControl>,
    /// `swarm ctl RUN links`' overrides, sent with every sensor sample.
    live_links: LiveLinks,
    /// Whether each agent's current process has sent a command yet.
    answered_once: Vec<bool>,
    /// Wall time spent waiting for the launcher to kill and restart.
    blocked: Duration,
}

impl Swarm<'_> {
    /// Carries out `what` between ticks (before the host's tick), as
    /// scheduled events and `swarm ctl` ask.
    fn execute(
        &mut self,
        host: &mut SwarmHost,
        ports: &WorldPorts,
        what: WorldCommand,
    ) -> Result<()> {
        let blocked_from = Instant::now();
        match what {
            WorldCommand::Kill(t) => {
                host.target_alive(t)?; // an id of this swarm
                self.kill(ProcessRequest::Kill(t))?;
                host.kill(t)?;
            }
            WorldCommand::Restart(t) => {
                let done = match t {
                    Target::Agent(id) => Done::Agent(host.index_of(id)?),
                    Target::Process(ProcessKind::Localizer) => Done::Localizer,
                };
                let node = node_of(t);
                if host.target_alive(t)? {
                    if live_nodes(&self.run)?.contains(&node) {
                        // Restarting a live process means replacing it.
                        self.kill(ProcessRequest::Kill(t))?;
                        host.going_down(t)?;
                    } else {
                        // It died before the liveness check noticed.
                        host.lost(t)?;
                    }
                }
                // From here its node is a new process's: should the restart
                // fail and that process come up late, it is not the lost one
                // reconnecting.
                host.going_down(t)?;
                self.channel.ended.remove(&t);
                self.restart(ports, t, done, host.tick())?;
                if let Done::Agent(i) = done {
                    self.answered_once[i] = false;
                }
                host.restart(t)?;
            }
            WorldCommand::Misbehave(id, mode) => {
                let i = host.index_of(id)?;
                self.controls[i] = ModeControl::Misbehave(mode);
                host.record(
                    EventKind::Misbehave,
                    Target::Agent(id),
                    Some(mode.to_string()),
                );
            }
            WorldCommand::Honest(id) => {
                let i = host.index_of(id)?;
                self.controls[i] = ModeControl::Honest;
                host.record(EventKind::Honest, Target::Agent(id), None);
            }
            WorldCommand::Links(o) => {
                for id in o.from.iter().chain(&o.to) {
                    host.index_of(*id)?;
                }
                let detail = o.describe();
                let mut live = self.live_links.clone();
                live.add(o).map_err(anyhow::Error::msg)?;
                let worst = host.scenario().links.longest_hold(&live.overrides);
                if let Some(problem) = swarm_common::linkfault::stacked_delay_problem(&worst) {
                    anyhow::bail!("{problem}");
                }
                self.live_links = live;
                host.record_links(EventKind::Links, &detail);
            }
            WorldCommand::LinksReset => {
                self.live_links = LiveLinks::default();
                host.record_links(EventKind::LinksReset, "");
            }
            WorldCommand::Stop => {}
        }
        self.blocked += blocked_from.elapsed();
        Ok(())
    }

    /// Marks processes that are gone as lost, takes back lost agents whose
    /// node is back without a restart (their process lived on behind a
    /// link that came back), and kills those alive but silent for
    /// `hang_timeout` (by `waited` this tick, or, when `waited` is
    /// `Duration::MAX`, since the first tick announced after their last
    /// answer).
    fn check_liveness(
        &mut self,
        host: &mut SwarmHost,
        last_answer: &mut [Instant],
        waited: Duration,
        timeouts: Timeouts,
    ) -> Result<()> {
        let tick = host.tick();
        // Silence up to now: listing the nodes may take a while on a loaded
        // machine, and answers that come meanwhile are not read yet.
        let now = Instant::now();
        let live = live_nodes(&self.run)?;
        let mut hung = Vec::new();
        for (i, last_answer) in last_answer.iter_mut().enumerate() {
            let id = host.ids()[i];
            let node_alive = live
                .iter()
                .any(|n| transport::names::agent_of_node(n) == Some(id));
            if host.is_lost(i) && node_alive {
                host.reconnect(i)?;
                *last_answer = now;
                tracing::info!(
                    agent = id,
                    tick,
                    "agent is reachable again (its process lived on); its robot drives again"
                );
                continue;
            }
            if host.answered(i) || !host.is_alive(i) {
                continue;
            }
            let silent = if waited == Duration::MAX {
                now.saturating_duration_since(*last_answer)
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
            if !node_alive {
                host.lost(Target::Agent(id))?;
                tracing::warn!(
                    agent = id,
                    tick,
                    "agent process is gone (or out of reach); its robot stops, the swarm goes on"
                );
            } else if silent >= limit {
                hung.push(id);
            }
        }
        // Judged before any kill: waiting for one must not make others look silent.
        if !hung.is_empty() {
            let targets: Vec<Target> = hung.into_iter().map(Target::Agent).collect();
            self.hung(host, &targets)?;
        }
        if host.localizer_alive() && !live.iter().any(|n| n == transport::names::LOCALIZER_NODE) {
            host.lost(Target::Process(ProcessKind::Localizer))?;
            tracing::warn!(
                tick,
                "the camera-localizer is gone; agents dead-reckon until it is back"
            );
        }
        Ok(())
    }

    /// Has hung processes killed (the launcher counts them as failed), all
    /// asked for at once. A process whose kill the launcher does not confirm
    /// in time is given up on all the same: it is silent, and the swarm must
    /// not wait for it.
    fn hung(&mut self, host: &mut SwarmHost, targets: &[Target]) -> Result<()> {
        for t in targets {
            tracing::warn!(tick = host.tick(), "{t} is alive but silent; killing it");
        }
        let started = Instant::now();
        let requests: Vec<_> = targets.iter().map(|&t| ProcessRequest::Hung(t)).collect();
        let killed = self.kill_all(&requests);
        self.blocked += started.elapsed();
        for (&t, killed) in targets.iter().zip(killed) {
            host.hung(t)?;
            if let Err(e) = killed {
                if self.stop.load(Ordering::Relaxed) {
                    return Err(e);
                }
                tracing::error!(
                    tick = host.tick(),
                    "{e:#}; {t} is no longer waited for, the swarm goes on"
                );
                host.record(EventKind::Failed, t, Some(format!("{e:#}")));
            }
        }
        Ok(())
    }

    fn kill(&mut self, request: ProcessRequest) -> Result<()> {
        self.kill_all(&[request])
            .pop()
            .expect("one answer per request")
    }

    /// Asks the launcher to SIGKILL processes and waits until it says it is
    /// done with each (it answers once it has killed and reaped the process,
    /// or found it already gone), so the kills land exactly between two
    /// ticks. Gives up on what is not done after [`KILL_TIMEOUT`].
    fn kill_all(&mut self, requests: &[ProcessRequest]) -> Vec<Result<()>> {
        let mut waiting: Vec<(usize, u64)> = Vec::new();
        let mut results: Vec<Result<()>> = requests.iter().map(|_| Ok(())).collect();
        for (i, &request) in requests.iter().enumerate() {
            match self.channel.ask(request) {
                Ok(seq) => waiting.push((i, seq)),
                Err(e) => results[i] = Err(e.context("ask the launcher for a kill")),
            }
        }
        let started = Instant::now();
        let mut warned_at = KILL_WARN_EVERY;
        while !waiting.is_empty() {
            let stopped = self.stop.load(Ordering::Relaxed);
            if stopped || started.elapsed() > KILL_TIMEOUT {
                for (i, _) in waiting.drain(..) {
                    results[i] = Err(match stopped {
                        true => anyhow::anyhow!(
                            "stopped while waiting for the launcher to carry out {}",
                            requests[i]
                        ),
                        false => anyhow::anyhow!(
                            "the launcher did not carry out {} within {} s",
                            requests[i],
                            KILL_TIMEOUT.as_secs()
                        ),
                    });
                }
                break;
            }
            if started.elapsed() > warned_at {
                for (i, _) in &waiting {
                    tracing::warn!(
                        "{} not carried out after {:.0} s; still waiting for the launcher",
                        requests[*i],
                        started.elapsed().as_secs_f64()
                    );
                }
                warned_at += KILL_WARN_EVERY;
            }
            match self.channel.wait(STOP_CHECK) {
                Ok(Some(ToWorld::Carried { seq, result })) => {
                    if let Some(k) = waiting.iter().position(|(_, s)| *s == seq) {
                        let (i, _) = waiting.swap_remove(k);
                        results[i] = result.map_err(|e| anyhow::anyhow!("{}: {e}", requests[i]));
                    }
                }
                Ok(_) => {} // a `gone` is of no use to a kill
                Err(e) => {
                    for (i, _) in waiting.drain(..) {
                        results[i] = Err(anyhow::anyhow!("{}: {e:#}", requests[i]));
                    }
                }
            }
        }
        results
    }

    /// Asks the launcher to start a process again and waits for its ready
    /// (its `done`), so it joins exactly at `tick`.
    fn restart(&mut self, ports: &WorldPorts, t: Target, done: Done, tick: u64) -> Result<()> {
        // A `done` the old process sent for the last tick may still be
        // queued; taken for the new process's ready, it would let the world
        // tick before the new process listens.
        while !ports.wait_done(Duration::ZERO)?.is_empty() {}
        let request = ProcessRequest::Restart(t, tick);
        let seq = self.channel.ask(request)?;
        let started = Instant::now();
        // The launcher's answer first: a `gone` of `t` before it is of the
        // old process (the channel keeps the order).
        loop {
            if self.stop.load(Ordering::Relaxed) {
                bail!("stopped while waiting for the launcher to restart {t}");
            }
            if started.elapsed() > RESTART_TIMEOUT {
                bail!(
                    "the launcher did not carry out {request} within {} s",
                    RESTART_TIMEOUT.as_secs()
                );
            }
            if let Some(ToWorld::Carried { seq: s, result }) = self.channel.wait(STOP_CHECK)?
                && s == seq
            {
                result.map_err(|e| anyhow::anyhow!("{request}: {e}"))?;
                break;
            }
        }
        loop {
            if self.stop.load(Ordering::Relaxed) {
                bail!("stopped while waiting for {t} to restart");
            }
            if self.channel.gone_since_last_look(t)? {
                bail!("{t} exited before it was ready");
            }
            if started.elapsed() > RESTART_TIMEOUT {
                bail!(
                    "{t} did not come back within {} s",
                    RESTART_TIMEOUT.as_secs()
                );
            }
            if ports.wait_done(Duration::from_millis(50))?.contains(&done) {
                return Ok(());
            }
        }
    }
}

/// The world's end of the control channel (`transport::control`): commands
/// that arrive while the world waits for the launcher keep their order for
/// the next tick.
struct Channel {
    outbox: Outbox<FromWorld>,
    inbox: mpsc::Receiver<Result<ToWorld, ChannelError>>,
    /// Commands that came while the world waited for something else.
    deferred: VecDeque<(u64, WorldCommand)>,
    next_seq: u64,
    /// The processes the launcher said ended, since their last restart:
    /// such a process cannot come back without one.
    ended: HashSet<Target>,
}

/// How often a wait for the launcher looks at the stop flag.
const STOP_CHECK: Duration = Duration::from_millis(100);

impl Channel {
    fn open(fd: std::os::fd::RawFd) -> Result<Self> {
        let stream = transport::control::inherited(fd).context("open the control channel")?;
        let (tx, inbox) = mpsc::channel();
        transport::control::spawn_reader(stream.try_clone()?, tx, |m| m)
            .context("start the control channel's reader")?;
        Ok(Self {
            outbox: Outbox::new(stream).context("start the control channel's writer")?,
            inbox,
            deferred: VecDeque::new(),
            next_seq: 1,
            ended: HashSet::new(),
        })
    }

    fn send(&self, message: FromWorld) -> Result<()> {
        self.outbox
            .send(message)
            .context("the launcher's control channel is closed")
    }

    fn offer(&self, message: FromWorld) {
        self.outbox.offer(message);
    }

    /// Sends `request`; returns the `seq` of its answer.
    fn ask(&mut self, request: ProcessRequest) -> Result<u64> {
        let seq = self.next_seq;
        self.next_seq += 1;
        self.send(FromWorld::Process { seq, request })?;
        Ok(seq)
    }

    /// The next message that is not a command (commands are kept for
    /// [`Self::next_command`]), waiting up to `timeout`. The launcher gone
    /// is an error: nobody could carry out what the world waits for.
    fn wait(&mut self, timeout: Duration) -> Result<Option<ToWorld>> {
        match self.inbox.recv_timeout(timeout) {
            Ok(m) => self.take(m),
            Err(mpsc::RecvTimeoutError::Timeout) => Ok(None),
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                bail!("the launcher's control channel is closed")
            }
        }
    }

    fn take(&mut self, message: Result<ToWorld, ChannelError>) -> Result<Option<ToWorld>> {
        match message {
            Ok(ToWorld::Command { seq, command }) => {
                self.deferred.push_back((seq, command));
                Ok(None)
            }
            Ok(ToWorld::Gone(t)) => {
                self.ended.insert(t);
                Ok(Some(ToWorld::Gone(t)))
            }
            Ok(m) => Ok(Some(m)),
            Err(e) if !e.is_fatal() => {
                tracing::warn!("{e}");
                Ok(None)
            }
            Err(e) => Err(anyhow::Error::new(e).context("the launcher's control channel")),
        }
    }

    /// The next command asked for, oldest first, without waiting. Answers
    /// to requests the world gave up on, and `gone`s nobody waits for, are
    /// passed over.
    fn next_command(&mut self) -> Result<Option<(u64, WorldCommand)>> {
        if self.deferred.is_empty() {
            for late in self.take_waiting()? {
                tracing::debug!("passed over {late:?}");
            }
        }
        Ok(self.deferred.pop_front())
    }

    /// Whether the launcher has said that the process of `t` ended since
    /// its last restart, as far as [`Self::take_waiting`] has read.
    fn ended(&self, t: Target) -> bool {
        self.ended.contains(&t)
    }

    /// Whether the launcher has said, since the last look, that the process
    /// of `t` ended (without waiting).
    fn gone_since_last_look(&mut self, t: Target) -> Result<bool> {
        Ok(self.take_waiting()?.contains(&ToWorld::Gone(t)))
    }

    /// Reads what has come, without waiting: commands are kept for
    /// [`Self::next_command`], the rest is returned.
    fn take_waiting(&mut self) -> Result<Vec<ToWorld>> {
        let mut taken = Vec::new();
        loop {
            match self.inbox.try_recv() {
                Ok(m) => taken.extend(self.take(m)?),
                Err(mpsc::TryRecvError::Empty) => return Ok(taken),
                Err(mpsc::TryRecvError::Disconnected) => {
                    bail!("the launcher's control channel is closed")
                }
            }
        }
    }
}

/// The transport node of `t`'s process.
fn node_of(t: Target) -> String {
    match t {
        Target::Agent(id) => transport::names::agent_node(id),
        Target::Process(ProcessKind::Localizer) => transport::names::LOCALIZER_NODE.into(),
    }
}

/// Waits for the localizer and every agent (of `ids`) to announce that
/// their ports exist.
fn wait_until_ready(
    ports: &WorldPorts,
    ids: &[AgentId],
    timeout: Duration,
    stop: &AtomicBool,
) -> Result<()> {
    let started = Instant::now();
    let mut waiting: Vec<Done> = std::iter::once(Done::Localizer)
        .chain((0..ids.len()).map(Done::Agent))
        .collect();
    while !waiting.is_empty() {
        if stop.load(Ordering::Relaxed) {
            bail!("stopped while waiting for the swarm to start");
        }
        if started.elapsed() > timeout {
            let missing: Vec<String> = waiting
                .iter()
                .map(|d| match d {
                    Done::Localizer => "camera-localizer".to_string(),
                    Done::Agent(i) => format!("agent {}", ids[*i]),
                })
                .collect();
            bail!(
                "not ready after {:.0} s: {}",
                timeout.as_secs_f64(),
                missing.join(", ")
            );
        }
        let done = ports.wait_done(Duration::from_millis(100))?;
        waiting.retain(|d| !done.contains(d));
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
const KILL_WARN_EVERY: Duration = Duration::from_secs(5);

/// How long the launcher may take to kill a process before the world gives
/// up waiting (the launcher kills and reaps by pid, normally in
/// milliseconds).
const KILL_TIMEOUT: Duration = Duration::from_secs(20);

/// How long a restarted process may take to be up.
const RESTART_TIMEOUT: Duration = Duration::from_secs(30);
