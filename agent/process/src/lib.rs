//! The agent process: drains its subscribers into an [`AgentInput`], calls
//! the same [`Agent::step`] as `swarm sim`, and publishes what the step chose:
//! its state only to the peers on its out-links, its requests only to the
//! peers it asks, its command (with telemetry) to the world.
//!
//! Timing is the in-process reference's: at tick k the agent uses the fix of
//! frame k − 1 and the messages sent at k − 1. In lockstep everything of
//! k − 1 is in place before the world announces k; in realtime, whatever has
//! not arrived by then is late and dropped (counted by the world as a missed
//! deadline of its sender).

use agent::checkpoint::Checkpoint;
use agent::node::{Agent, AgentConfig};
use agent::runner::AgentRunner;
use anyhow::{Context, Result, bail};
use std::collections::HashSet;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;
use swarm_common::linkfault::LiveLinks;
use swarm_common::results::RewrittenFile;
use swarm_common::scenario::Scenario;
use swarm_common::{AgentId, PeerState, Request};
use transport::{AgentPorts, ModeControl, RunId, SendError, Wake};

#[derive(Debug, clap::Parser)]
#[command(
    name = "agent",
    about = "One robot of a swarm (started by `swarm run`)"
)]
pub struct Args {
    /// Run id: the prefix of every service of this swarm.
    #[arg(long)]
    pub run_id: String,
    /// This agent's robot id.
    #[arg(long)]
    pub id: AgentId,
    /// The resolved scenario (written by the launcher).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Where this agent writes its checkpoint (`agent-ID.bin`) every
    /// CHECKPOINT_EVERY ticks, and reads it back when restarted.
    #[arg(long)]
    pub checkpoint_dir: Option<PathBuf>,
    /// This process is a restart, joining at this tick.
    #[arg(long)]
    pub restart_tick: Option<u64>,
}

/// How long one wait for the world's tick lasts before the stop flag is checked.
const POLL: Duration = Duration::from_millis(100);

/// Silence from the world after which its process is looked for.
const WORLD_SILENCE: Duration = Duration::from_secs(1);

/// How long a (re)started agent waits for its command slot while the node of
/// a dead predecessor is being cleaned up; a live process holding the id
/// still makes this one fail, after this long.
const ROLE_WAIT: Duration = Duration::from_secs(3);

pub fn run(args: &Args) -> Result<()> {
    let stop = transport::stop_on_signals().context("install signal handlers")?;
    let scenario = Scenario::load(&args.scenario)?;
    let Some(config) = AgentConfig::from_scenario(&scenario, args.id) else {
        bail!("robot {} is not in {}", args.id, args.scenario.display());
    };
    let run_id = RunId::new(&args.run_id)?;
    let ids = scenario.agent_ids();
    let mut ports = AgentPorts::create_waiting_for_role(&run_id, args.id, &ids, ROLE_WAIT)?;
    // Peers within reach at the start are the likely first links: connect
    // to them before the first tick.
    let me = config.starts[config.index];
    for (j, start) in config.starts.iter().enumerate() {
        if j != config.index
            && start.distance_to(&me) < config.params.r_vis
            && let Err(e) = ports.connect_peer(ids[j])
        {
            // Not fatal: sends to it are counted as failures until it is reachable.
            tracing::warn!(agent = args.id, peer = ids[j], "cannot connect: {e}");
        }
    }
    let mut checkpoint_file = args
        .checkpoint_dir
        .as_ref()
        .map(|d| RewrittenFile::new(d.join(format!("agent-{}.bin", args.id))));
    let checkpoint_path = checkpoint_file.as_ref().map(|f| f.path().to_path_buf());
    let agent = match args.restart_tick {
        None => Agent::new(config),
        Some(tick) => {
            let checkpoint = checkpoint_path.as_ref().and_then(|path| {
                match std::fs::read(path)
                    .map_err(|e| e.to_string())
                    .and_then(|bytes| {
                        Checkpoint::decode(&bytes, run_id.as_str(), args.id)
                            .and_then(|cp| {
                                cp.validate(ids.len(), config.waypoints.len()).map(|()| cp)
                            })
                            .map_err(|e| e.to_string())
                    }) {
                    Ok(cp) => {
                        tracing::info!(
                            agent = args.id,
                            from_tick = cp.tick,
                            "restarting from checkpoint"
                        );
                        Some(cp)
                    }
                    Err(e) => {
                        tracing::warn!(
                            agent = args.id,
                            "cold start: no usable checkpoint at {}: {e}",
                            path.display()
                        );
                        None
                    }
                }
            });
            Agent::restarted(config, checkpoint.as_ref(), tick)
        }
    };
    ports.notify_done()?;
    tracing::info!(agent = args.id, run = run_id.as_str(), "ready");

    let mut runner = AgentRunner::new(agent, run_id.as_str());
    let mut states: Vec<PeerState> = Vec::new();
    let mut requests: Vec<Request> = Vec::new();
    let mut control = ModeControl::Scenario;
    let mut live_links = LiveLinks::default();
    let mut world_watch = transport::PeerWatch::new(WORLD_SILENCE);
    let mut sends = PeerSends::default();
    while !stop.load(Ordering::Relaxed) {
        match ports.wait_tick(POLL)? {
            Wake::Tick(_) => world_watch.heard(),
            Wake::Stop => break,
            Wake::Timeout => {
                if world_watch.is_gone(&run_id, transport::names::WORLD_NODE)? {
                    // Its robot's body lives in the world: without it there
                    // is nothing to steer. Stop cleanly, as on the stop event.
                    tracing::warn!(
                        agent = args.id,
                        last_tick = runner.last_tick(),
                        "the world is gone; stopping"
                    );
                    break;
                }
                continue;
            }
        }
        let Some(sample) = ports.sensors()? else {
            continue;
        };
        let (tick, sensors) = (sample.tick, sample.packet);
        let fresh = runner.last_tick().is_none_or(|t| tick > t);
        if fresh && sample.links != live_links {
            live_links = sample.links;
            tracing::info!(agent = args.id, tick, links = ?live_links.overrides, "live link overrides changed by the world");
            runner.set_live_links(&live_links.overrides, tick);
        }
        if sample.mode != control && fresh {
            control = sample.mode;
            let mode = match control {
                ModeControl::Scenario => scenario.misbehaviour_of(args.id).map(|m| m.mode),
                ModeControl::Honest => None,
                ModeControl::Misbehave(m) => Some(m),
            };
            tracing::info!(agent = args.id, tick, ?mode, "mode changed by the world");
            runner.agent_mut().set_mode(mode, tick);
        }
        for f in ports.fixes()? {
            runner.deliver_fix(f);
        }
        ports.inbox(&mut states, &mut requests)?;
        states.drain(..).for_each(|m| runner.deliver_state(m));
        requests.drain(..).for_each(|r| runner.deliver_request(r));
        let Some(mut stepped) = runner.step(tick, sensors) else {
            continue; // already answered
        };
        // One unreachable peer must not keep the others from hearing from us.
        for m in &stepped.output.states {
            sends.record(args.id, tick, m.to, ports.send_state(m));
        }
        for r in &stepped.output.requests {
            sends.record(args.id, tick, r.to, ports.send_request(r));
        }
        stepped.report.counters.send_failures = sends.failures;
        ports.send_command(tick, stepped.output.command, &stepped.report)?;
        if let Some(file) = checkpoint_file.as_mut()
            && let Some(checkpoint) = runner.due_checkpoint()
        {
            file.write(&checkpoint.encode())
                .with_context(|| format!("write checkpoint {}", file.path().display()))?;
        }
        ports.notify_done()?;
    }
    tracing::info!(
        agent = args.id,
        last_tick = runner.last_tick(),
        send_failures = sends.failures,
        "stopped"
    );
    Ok(())
}

/// What became of the sends to peers: failures are counted (the
/// `send_failures` counter) and logged when a peer becomes unreachable and
/// when it is reachable again, not on every tick in between.
#[derive(Default)]
struct PeerSends {
    failures: u64,
    unreachable: HashSet<AgentId>,
}

impl PeerSends {
    fn record(&mut self, me: AgentId, tick: u64, peer: AgentId, sent: Result<(), SendError>) {
        match sent {
            Ok(()) => {
                if self.unreachable.remove(&peer) {
                    tracing::info!(agent = me, tick, peer, "peer reachable again");
                }
            }
            Err(e) => {
                self.failures += 1;
                if self.unreachable.insert(peer) {
                    tracing::warn!(
                        agent = me,
                        tick,
                        peer,
                        "send failed (counted; the other peers are still served): {e}"
                    );
                }
            }
        }
    }
}
