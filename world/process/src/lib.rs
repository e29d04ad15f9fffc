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
use swarm_common::scenario::{EventKind, Scenario};
use swarm_common::{Command, RobotState};
use transport::{CommandReport, RunId, WorldPorts};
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
    let shm_files_start = transport::run_file_count(&run_id);
    let started = Instant::now();
    let mut last_status = started;
    let mut collector = Collector::new(&scenario);
    collector.record_truth(world.states());
    let honest = collector.honest().to_vec();
    let mut commands = vec![Command::STOP; n];
    let mut last_command_tick: Vec<Option<u64>> = vec![None; n];
    let mut telemetry: Vec<Option<transport::Telemetry>> = vec![None; n];
    let mut alive = vec![true; n];
    let mut reports: Vec<CommandReport> = Vec::new();
    let mut counters = vec![AgentCounters::default(); n];
    let mut forged = 0u64;
    let mut deadline_misses = 0u64;
    let mut events: Vec<EventRecord> = Vec::new();
    let mut retired = vec![RetiredCounters::default(); n];
    let mut rejoining: Vec<Option<u64>> = vec![None; n];
    let mut rejoin_ticks: Vec<u64> = Vec::new();

    for tick in 0..scenario.ticks() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        for e in scenario
            .events
            .iter()
            .filter(|e| e.tick(scenario.dt) == tick)
        {
            let i = scenario.index_of(e.id).expect("validated event");
            match e.kind {
                EventKind::Kill => {
                    kill_agent(&args.out, &run_id, e.id, &stop)?;
                    alive[i] = false;
                }
                EventKind::Restart => {
                    if alive[i] {
                        // Restarting a live agent means replacing its process.
                        kill_agent(&args.out, &run_id, e.id, &stop)?;
                    }
                    restart_agent(&ports, &args.out, e.id, i, tick, &stop)?;
                    retired[i].add(&counters[i]);
                    counters[i] = AgentCounters::default();
                    alive[i] = true;
                    rejoining[i] = Some(tick);
                }
            }
            tracing::info!(agent = e.id, tick, "{} (scheduled)", e.kind.name());
            events.push(EventRecord {
                tick,
                kind: e.kind.name().into(),
                id: e.id,
            });
        }
        let deadline = started + Duration::from_secs_f64((tick + 1) as f64 * scenario.dt);
        let sensors = world.sensors();
        ports.publish_sensors(tick, &sensors)?;
        let lit = (tick % n as u64) as usize;
        let led = world.states()[lit];
        ports.publish_frame(tick, ids[lit], |pixels| {
            renderer.render(tick, ids[lit], Some((led.x, led.y)), pixels);
        })?;
        ports.notify_tick(tick)?;

        let mut answered = vec![false; n];
        let mut localizer_done = false;
        let mut waiting_since = Instant::now();
        loop {
            let remaining = match args.mode {
                Mode::Lockstep => LIVENESS_CHECK,
                Mode::Realtime => deadline.saturating_duration_since(Instant::now()),
            };
            let done = ports.wait_done(remaining.min(LIVENESS_CHECK))?;
            localizer_done |= done.contains(&0);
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
                if r.tick == tick {
                    if let Some(since) = rejoining[i]
                        && r.telemetry.counters[6] > 0
                    {
                        // Its first fix (fixes_fused): it moves again.
                        rejoining[i] = None;
                        rejoin_ticks.push(tick - since);
                        events.push(EventRecord {
                            tick,
                            kind: "rejoin".into(),
                            id: r.agent,
                        });
                    }
                    answered[i] = true;
                    commands[i] = r.command;
                    last_command_tick[i] = Some(tick);
                    counters[i] = AgentCounters::from_array(r.telemetry.counters);
                    telemetry[i] = Some(r.telemetry);
                }
            }
            let everyone = (0..n).all(|i| answered[i] || !alive[i]);
            match args.mode {
                Mode::Lockstep if everyone && localizer_done => break,
                Mode::Lockstep => {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    if waiting_since.elapsed() >= LIVENESS_CHECK {
                        // A process that is gone must not stall the swarm.
                        let live = live_nodes(&run_id)?;
                        for (i, id) in ids.iter().enumerate() {
                            if !answered[i]
                                && alive[i]
                                && !live
                                    .iter()
                                    .any(|n| transport::names::agent_of_node(n) == Some(*id))
                            {
                                alive[i] = false;
                                tracing::warn!(
                                    agent = id,
                                    tick,
                                    "agent process is gone; its robot stops, the swarm goes on"
                                );
                            }
                        }
                        if !localizer_done
                            && !live.iter().any(|n| n == transport::names::LOCALIZER_NODE)
                        {
                            bail!("the camera-localizer process is gone (tick {tick})");
                        }
                        waiting_since = Instant::now();
                    }
                }
                Mode::Realtime => {
                    if Instant::now() >= deadline {
                        break;
                    }
                }
            }
        }
        if args.mode == Mode::Realtime {
            deadline_misses += answered
                .iter()
                .zip(&alive)
                .filter(|(a, l)| !**a && **l)
                .count() as u64;
        }
        world::apply_command_watchdog(tick, &last_command_tick, &mut commands);

        let truth: Vec<RobotState> = world.states().to_vec();
        for (i, t) in telemetry.iter().enumerate() {
            if let Some(t) = t.as_ref().filter(|_| answered[i]) {
                let (d_in, d_out) = (t.in_degree as usize, t.out_degree as usize);
                collector.record_agent(i, &t.trust, &t.estimate, &truth[i], d_in, d_out);
                collector.record_traffic(i, &counters[i], d_in, d_out);
            }
        }
        if last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            let elapsed = started.elapsed().as_secs_f64();
            tracing::info!(
                "tick {}/{} ({:.1}x real time), deadline misses {deadline_misses}",
                tick + 1,
                scenario.ticks(),
                (tick + 1) as f64 * scenario.dt / elapsed.max(1e-9)
            );
        }
        let report = world.step(&commands);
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
    for (c, r) in counters.iter().zip(&retired) {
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
    summary.deadline_misses = deadline_misses;
    summary.forged_commands = forged;
    summary.events = events;
    summary.rejoin_ticks = rejoin_ticks;
    summary.shm_files = [Some(shm_files_start), Some(shm_files_end)];
    swarm_common::results::write_json(&args.out.join("world-summary.json"), &summary)?;
    Ok(())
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

/// How long the launcher may take to carry out a kill.
const KILL_TIMEOUT: Duration = Duration::from_secs(10);

/// Asks the launcher to SIGKILL agent `id` (a request file in
/// `OUT/control/`, which the launcher polls) and waits until its process is
/// gone, so the kill lands exactly between two ticks.
fn kill_agent(
    out: &std::path::Path,
    run: &RunId,
    id: swarm_common::AgentId,
    stop: &AtomicBool,
) -> Result<()> {
    let dir = out.join("control");
    std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
    let request = dir.join(format!("kill-{id}"));
    std::fs::write(&request, b"").with_context(|| format!("write {}", request.display()))?;
    let node = transport::names::agent_node(id);
    let started = Instant::now();
    while live_nodes(run)?.contains(&node) || request.exists() {
        if stop.load(Ordering::Relaxed) {
            bail!("stopped while waiting for agent {id} to be killed");
        }
        if started.elapsed() > KILL_TIMEOUT {
            bail!(
                "agent {id} was not killed within {} s (is the launcher running?)",
                KILL_TIMEOUT.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// How long a restarted agent may take to be up.
const RESTART_TIMEOUT: Duration = Duration::from_secs(30);

/// Asks the launcher to start agent `id` again (a request file in
/// `OUT/control/` holding the tick) and waits for the new process's ready,
/// so it joins exactly at `tick`.
fn restart_agent(
    ports: &WorldPorts,
    out: &std::path::Path,
    id: swarm_common::AgentId,
    index: usize,
    tick: u64,
    stop: &AtomicBool,
) -> Result<()> {
    let dir = out.join("control");
    std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
    let request = dir.join(format!("restart-{id}"));
    let tmp = dir.join(format!(".restart-{id}"));
    std::fs::write(&tmp, tick.to_string()).with_context(|| format!("write {}", tmp.display()))?;
    std::fs::rename(&tmp, &request).with_context(|| format!("write {}", request.display()))?;
    let started = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) {
            bail!("stopped while waiting for agent {id} to restart");
        }
        if started.elapsed() > RESTART_TIMEOUT {
            bail!(
                "agent {id} did not come back within {} s",
                RESTART_TIMEOUT.as_secs()
            );
        }
        if ports
            .wait_done(Duration::from_millis(50))?
            .contains(&(index + 1))
        {
            return Ok(());
        }
    }
}
