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

use agent::checkpoint::{CHECKPOINT_EVERY, Checkpoint};
use agent::node::{Agent, AgentConfig, AgentInput};
use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;
use swarm_common::scenario::Scenario;
use swarm_common::{AgentId, Fix, PeerState, Request};
use transport::{AgentPorts, ModeControl, RunId, Wake};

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

pub fn run(args: &Args) -> Result<()> {
    let stop = transport::stop_on_signals().context("install signal handlers")?;
    let scenario = Scenario::load(&args.scenario)?;
    let Some(config) = AgentConfig::from_scenario(&scenario, args.id) else {
        bail!("robot {} is not in {}", args.id, args.scenario.display());
    };
    let run_id = RunId::new(&args.run_id)?;
    let ids = scenario.agent_ids();
    let mut ports = AgentPorts::create(&run_id, args.id, &ids)?;
    // Peers within reach at the start are the likely first links: connect
    // to them before the first tick.
    let me = config.starts[config.index];
    for (j, start) in config.starts.iter().enumerate() {
        if j != config.index && start.distance_to(&me) < config.params.r_vis {
            ports.connect_peer(ids[j])?;
        }
    }
    let checkpoint_path = args
        .checkpoint_dir
        .as_ref()
        .map(|d| d.join(format!("agent-{}.bin", args.id)));
    let mut agent = match args.restart_tick {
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

    // Messages and fixes arrive while this agent is still on the tick before
    // (faster peers, the localizer on the current frame): keep them until
    // their tick comes.
    let mut pending_states: Vec<PeerState> = Vec::new();
    let mut pending_requests: Vec<Request> = Vec::new();
    let mut pending_fixes: Vec<Fix> = Vec::new();
    let mut states: Vec<PeerState> = Vec::new();
    let mut requests: Vec<Request> = Vec::new();
    let mut last_tick = None;
    let mut control = ModeControl::Scenario;
    let mut world_watch = transport::PeerWatch::new(WORLD_SILENCE);
    while !stop.load(Ordering::Relaxed) {
        match ports.wait_tick(POLL)? {
            Wake::Tick(_) => world_watch.heard(),
            Wake::Stop => break,
            Wake::Timeout => {
                if world_watch.is_gone(&run_id, transport::names::WORLD_NODE)? {
                    // Its robot's body lives in the world: without it there
                    // is nothing to steer. Stop cleanly, as on the stop event.
                    tracing::warn!(agent = args.id, last_tick, "the world is gone; stopping");
                    break;
                }
                continue;
            }
        }
        let Some((tick, sensors, new_control)) = ports.sensors()? else {
            continue;
        };
        if last_tick.is_some_and(|t| tick <= t) {
            continue; // already answered
        }
        last_tick = Some(tick);
        if new_control != control {
            control = new_control;
            let mode = match control {
                ModeControl::Scenario => scenario.misbehaviour_of(args.id).map(|m| m.mode),
                ModeControl::Honest => None,
                ModeControl::Misbehave(m) => Some(m),
            };
            tracing::info!(agent = args.id, tick, ?mode, "mode changed by the world");
            agent.set_mode(mode, tick);
        }
        pending_fixes.extend(ports.fixes()?);
        ports.inbox(&mut pending_states, &mut pending_requests)?;
        // What was sent at k − 1 is read at k; anything older is late.
        let fix = pending_fixes
            .iter()
            .rev()
            .find(|f| f.tick + 1 == tick)
            .copied();
        pending_fixes.retain(|f| f.tick >= tick);
        take_for_tick(&mut pending_states, &mut states, tick, |m| m.tick);
        take_for_tick(&mut pending_requests, &mut requests, tick, |r| r.tick);
        states.sort_by_key(|m| m.from);
        requests.sort_by_key(|r| r.from);
        let input = AgentInput {
            tick,
            sensors,
            fix,
            states: &states,
            requests: &requests,
        };
        let out = agent.step(&input);
        for m in &out.states {
            ports.send_state(m)?;
        }
        for r in &out.requests {
            ports.send_request(r)?;
        }
        ports.send_command(tick, out.command, &agent.snapshot(tick))?;
        if let Some(path) = checkpoint_path
            .as_ref()
            .filter(|_| tick.is_multiple_of(CHECKPOINT_EVERY))
        {
            write_atomically(path, &agent.checkpoint(run_id.as_str(), tick).encode())
                .with_context(|| format!("write checkpoint {}", path.display()))?;
        }
        ports.notify_done()?;
    }
    tracing::info!(agent = args.id, last_tick, "stopped");
    Ok(())
}

/// Writes `bytes` to a temporary file beside `path`, then renames it: a
/// reader (a restarted agent) sees the old checkpoint or the new one, never
/// half of one.
fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let tmp = path.with_extension("bin.tmp");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// Moves the messages sent at `tick − 1` from `pending` into `now` (cleared
/// first), drops older ones and keeps newer ones pending.
fn take_for_tick<T>(
    pending: &mut Vec<T>,
    now: &mut Vec<T>,
    tick: u64,
    sent_at: impl Fn(&T) -> u64,
) {
    now.clear();
    let mut i = 0;
    while i < pending.len() {
        let t = sent_at(&pending[i]);
        if t + 1 == tick {
            now.push(pending.remove(i));
        } else if t + 1 < tick {
            pending.remove(i);
        } else {
            i += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_wait_for_their_tick_and_late_ones_are_dropped() {
        let mut pending = vec![(1u64, 'a'), (3, 'b'), (2, 'c'), (3, 'd'), (4, 'e')];
        let mut now = Vec::new();
        take_for_tick(&mut pending, &mut now, 4, |m| m.0);
        assert_eq!(
            now,
            vec![(3, 'b'), (3, 'd')],
            "sent at k − 1, in arrival order"
        );
        assert_eq!(pending, vec![(4, 'e')], "older dropped, newer kept");
    }
}
