//! `swarm-bridge`: carries one run between the iceoryx2 domains of two
//! hosts over Zenoh, so that some agents run on another host than the world.
//!
//! One bridge runs on each side of the link:
//!
//! - `--side world`, on the world's host, stands in for the remote agents
//!   ([`transport::relay::WorldSide`]): each has a node `agent-{id}` there,
//!   which publishes its commands, its inbox messages and its answers, so
//!   the world and the local agents check it as they check any agent;
//! - `--side agents`, on the remote agents' host, is their world
//!   ([`transport::relay::AgentSide`]), and checks that what they send comes
//!   from the agent it claims before it crosses.
//!
//! On Zenoh a run is two key expressions, `swarm/{run_id}/bridge/down`
//! (world host → agents, one message per tick: its sensors, fixes and inbox
//! messages, then the tick) and `swarm/{run_id}/bridge/up` (agents → world
//! host: inbox messages, commands, answers), so two runs never see each
//! other's traffic. Messages are reliable, never dropped under congestion
//! (lockstep needs every one) and sent at once (express), not batched.
//! Scouting is off: a bridge listens or connects only on the endpoints it
//! is given.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use swarm_common::AgentId;
use transport::RunId;
use transport::relay::{AgentSide, Downlink, Uplink, WorldSide};
use zenoh::Wait;
use zenoh::qos::CongestionControl;

/// How long one wait of a loop lasts before it looks at the stop flag.
const POLL: Duration = Duration::from_millis(100);

/// How often the agents' side says which of its agents are alive, also
/// when they are silent.
const HEARTBEAT: Duration = Duration::from_millis(200);

/// Silence of the agents' side after which the world's side takes its
/// agents for gone (the link or the other bridge is down): five heartbeats,
/// well below the world's hang timeout, so that the world sees them lost
/// rather than hung.
const LINK_SILENCE: Duration = Duration::from_secs(1);

/// How long the agents' side waits for its agents to exit after the stop
/// (their node must outlive the stop sample they read).
const AGENTS_EXIT_WAIT: Duration = Duration::from_secs(10);

/// Which host this bridge is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Side {
    /// The world's host: stands in for the remote agents.
    World,
    /// The remote agents' host: is their world.
    Agents,
}

#[derive(Parser, Debug, Clone)]
#[command(version, about = "Carries one swarm run between two hosts over Zenoh")]
pub struct Args {
    #[arg(long)]
    pub run_id: RunId,
    #[arg(long, value_enum)]
    pub side: Side,
    /// The scenario's agent ids, in scenario order (comma-separated).
    #[arg(long, value_delimiter = ',', required = true)]
    pub agents: Vec<AgentId>,
    /// The agents on the other host than the world's (comma-separated).
    #[arg(long, value_delimiter = ',', required = true)]
    pub remote: Vec<AgentId>,
    /// This host's iceoryx2 domain (default: `SWARM_IPC_DOMAIN`, else the
    /// default domain).
    #[arg(long)]
    pub domain: Option<String>,
    /// Zenoh endpoints to listen on, e.g. `tcp/10.0.0.1:7447`.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (retried until they answer).
    #[arg(long)]
    pub connect: Vec<String>,
}

/// Why a bridge stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("invalid arguments: {0}")]
    Args(String),
    #[error(transparent)]
    RunId(#[from] transport::RunIdError),
    #[error(transparent)]
    Create(#[from] transport::CreateError),
    #[error(transparent)]
    Send(#[from] transport::SendError),
    #[error(transparent)]
    Receive(#[from] transport::ReceiveError),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("a bridge message does not decode: {0}")]
    Decode(String),
    #[error("cannot install the signal handlers: {0}")]
    Signals(std::io::Error),
}

fn zenoh_err(e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Zenoh(e.to_string())
}

/// The Zenoh key of the world host → agents direction of `run`.
pub fn down_key(run: &RunId) -> String {
    format!("swarm/{run}/bridge/down")
}

/// The Zenoh key of the agents → world host direction of `run`.
pub fn up_key(run: &RunId) -> String {
    format!("swarm/{run}/bridge/up")
}

pub fn encode<T: serde::Serialize>(msg: &T) -> Vec<u8> {
    bincode::serde::encode_to_vec(msg, bincode::config::standard())
        .expect("bridge messages always encode")
}

pub fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, BridgeError> {
    bincode::serde::decode_from_slice(bytes, bincode::config::standard())
        .map(|(m, _)| m)
        .map_err(|e| BridgeError::Decode(e.to_string()))
}

/// A peer-mode Zenoh configuration that listens and connects only on the
/// given endpoints (no multicast or gossip scouting).
pub fn zenoh_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, BridgeError> {
    let mut c = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"peer\"".to_string()),
        ("listen/endpoints", json_list(listen)),
        ("connect/endpoints", json_list(connect)),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
    ] {
        c.insert_json5(key, &value).map_err(zenoh_err)?;
    }
    Ok(c)
}

/// `v` as a JSON5 list of strings (endpoints hold no quotes or escapes).
fn json_list(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", items.join(","))
}

fn check(args: &Args) -> Result<RunId, BridgeError> {
    if args.listen.is_empty() && args.connect.is_empty() {
        return Err(BridgeError::Args(
            "give at least one --listen or --connect endpoint".into(),
        ));
    }
    if let Some(a) = args.remote.iter().find(|a| !args.agents.contains(a)) {
        return Err(BridgeError::Args(format!(
            "remote agent {a} is not in --agents {:?}",
            args.agents
        )));
    }
    Ok(match &args.domain {
        Some(d) => args.run_id.clone().in_domain(d)?,
        None => args.run_id.clone(),
    })
}

/// Runs one side of the bridge until the run stops (or SIGTERM/SIGINT).
pub fn run(args: &Args) -> Result<(), BridgeError> {
    let run = check(args)?;
    let stop = transport::stop_on_signals().map_err(BridgeError::Signals)?;
    let session = zenoh::open(zenoh_config(&args.listen, &args.connect)?)
        .wait()
        .map_err(zenoh_err)?;
    tracing::info!(
        listen = ?args.listen,
        connect = ?args.connect,
        domain = run.domain().unwrap_or("default"),
        "zenoh session open"
    );
    let result = serve(args.side, &session, &run, &args.agents, &args.remote, &stop);
    let _ = session.close().wait();
    result
}

/// Runs one side of the bridge on an open Zenoh session until the run
/// stops or `stop` is set. `agents` is the scenario's agent list, `remote`
/// the agents on the other host than the world's.
pub fn serve(
    side: Side,
    session: &zenoh::Session,
    run: &RunId,
    agents: &[AgentId],
    remote: &[AgentId],
    stop: &AtomicBool,
) -> Result<(), BridgeError> {
    match side {
        Side::World => run_world_side(session, run, agents, remote, stop),
        Side::Agents => run_agent_side(session, run, agents, remote, stop),
    }
}

/// The next message on `subscriber` within [`POLL`]; `None` on a timeout
/// or a message that does not decode (warned, dropped).
fn receive<T: serde::de::DeserializeOwned>(
    subscriber: &zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>,
) -> Result<Option<T>, BridgeError> {
    let Some(sample) = subscriber.recv_timeout(POLL).map_err(zenoh_err)? else {
        return Ok(None);
    };
    match decode(&sample.payload().to_bytes()) {
        Ok(m) => Ok(Some(m)),
        Err(e) => {
            tracing::warn!("{e}");
            Ok(None)
        }
    }
}

fn publisher<'a>(
    session: &'a zenoh::Session,
    key: String,
) -> Result<zenoh::pubsub::Publisher<'a>, BridgeError> {
    session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(zenoh_err)
}

fn run_world_side(
    session: &zenoh::Session,
    run: &RunId,
    agents: &[AgentId],
    remote: &[AgentId],
    stop: &AtomicBool,
) -> Result<(), BridgeError> {
    let side = WorldSide::create(run, agents, remote)?;
    let up = session
        .declare_subscriber(up_key(run))
        .wait()
        .map_err(zenoh_err)?;
    let down = publisher(session, down_key(run))?;
    tracing::info!(run = %run, ?remote, "bridge (world side) up");
    let stopped = AtomicBool::new(false);
    std::thread::scope(|s| {
        let forward_down = s.spawn(|| -> Result<(), BridgeError> {
            while !stop.load(Ordering::Relaxed) && !stopped.load(Ordering::Relaxed) {
                let Some(msg) = side.wait_world(POLL)? else {
                    continue;
                };
                down.put(encode(&msg)).wait().map_err(zenoh_err)?;
                if matches!(msg, Downlink::Stop { .. }) {
                    stopped.store(true, Ordering::Relaxed);
                }
            }
            Ok(())
        });
        let mut result = Ok(());
        let mut link_lost = false;
        let mut last_resend = None;
        while !stop.load(Ordering::Relaxed)
            && !stopped.load(Ordering::Relaxed)
            && !forward_down.is_finished()
        {
            match receive::<Uplink>(&up) {
                Ok(Some(msg)) => {
                    if let Err(e) = side.apply_uplink(&msg) {
                        result = Err(e.into());
                        break;
                    }
                    if link_lost && side.link_up() {
                        link_lost = false;
                        tracing::info!(present = ?side.present(), "the link is back both ways: the remote agents are back");
                    } else if link_lost
                        && msg.alive.is_some()
                        && last_resend.is_none_or(|t: Instant| t.elapsed() >= LINK_SILENCE)
                    {
                        last_resend = Some(Instant::now());
                        // Heard, but the other side has not replayed a tick
                        // sent since: send the last one again (it drops it
                        // if it has it); the stand-ins wait for the proof.
                        if let Some(missed) = side.missed(&msg)
                            && let Err(e) = down.put(encode(&missed)).wait()
                        {
                            result = Err(zenoh_err(e));
                            break;
                        }
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
            let dropped = side.drop_if_silent(LINK_SILENCE);
            if !dropped.is_empty() {
                link_lost = true;
                tracing::warn!(
                    agents = ?dropped,
                    "nothing heard from the agents' host for {LINK_SILENCE:?}: its agents are gone for the world until it is heard again"
                );
            }
        }
        // Ends the forwarding thread too.
        stopped.store(true, Ordering::Relaxed);
        let down_result = forward_down
            .join()
            .expect("the forwarding thread does not panic");
        log_counts("world", side.counts());
        result.and(down_result)
    })
}

fn run_agent_side(
    session: &zenoh::Session,
    run: &RunId,
    agents: &[AgentId],
    remote: &[AgentId],
    stop: &AtomicBool,
) -> Result<(), BridgeError> {
    let down = session
        .declare_subscriber(down_key(run))
        .wait()
        .map_err(zenoh_err)?;
    let up = publisher(session, up_key(run))?;
    // An answer published before the world's side subscribes is lost, and
    // a lost "ready" would hold the world's start for ever: the agents'
    // world (and its hello, to which they answer) only starts once the
    // other side listens.
    while !up.matching_status().wait().map_err(zenoh_err)?.matching() {
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let side = AgentSide::create(run, agents, remote)?;
    tracing::info!(run = %run, ?remote, "bridge (agents side) up");
    let done = AtomicBool::new(false);
    std::thread::scope(|s| {
        let forward_up = s.spawn(|| -> Result<(), BridgeError> {
            let mut last_beat: Option<Instant> = None;
            while !stop.load(Ordering::Relaxed) && !done.load(Ordering::Relaxed) {
                if last_beat.is_none_or(|t| t.elapsed() >= HEARTBEAT) {
                    last_beat = Some(Instant::now());
                    // A node list that fails once costs one heartbeat; the
                    // other side waits five before it gives up on us.
                    match side.heartbeat() {
                        Ok(beat) => up.put(encode(&beat)).wait().map_err(zenoh_err)?,
                        Err(e) => tracing::warn!("heartbeat skipped: {e}"),
                    }
                }
                if let Some(msg) = side.wait_agents(POLL.min(HEARTBEAT))? {
                    up.put(encode(&msg)).wait().map_err(zenoh_err)?;
                }
            }
            Ok(())
        });
        let mut result = Ok(());
        while !stop.load(Ordering::Relaxed) && !side.stopped() && !forward_up.is_finished() {
            match receive::<Downlink>(&down) {
                Ok(Some(msg)) => {
                    if let Err(e) = side.apply_downlink(&msg) {
                        result = Err(e.into());
                        break;
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    result = Err(e);
                    break;
                }
            }
        }
        if side.stopped() {
            wait_for_agents_to_exit(run, remote, stop);
        }
        done.store(true, Ordering::Relaxed);
        let up_result = forward_up
            .join()
            .expect("the forwarding thread does not panic");
        log_counts("agents", side.counts());
        result.and(up_result)
    })
}

/// After the stop: waits until none of `agents` has a live node (or
/// [`AGENTS_EXIT_WAIT`]), so that this node, the world they read the stop
/// from, outlives them.
fn wait_for_agents_to_exit(run: &RunId, agents: &[AgentId], stop: &AtomicBool) {
    let started = Instant::now();
    let names: Vec<String> = agents
        .iter()
        .map(|&a| transport::names::agent_node(a))
        .collect();
    while started.elapsed() < AGENTS_EXIT_WAIT && !stop.load(Ordering::Relaxed) {
        let alive = transport::list_nodes(run).map(|nodes| {
            nodes
                .iter()
                .any(|n| n.status == transport::NodeStatus::Alive && names.contains(&n.name))
        });
        if !matches!(alive, Ok(true)) {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn log_counts(side: &str, c: transport::relay::RelayCounts) {
    if c.impostors > 0 || c.dropped > 0 {
        tracing::warn!(
            side,
            impostors = c.impostors,
            dropped = c.dropped,
            "bridge dropped samples"
        );
    } else {
        tracing::info!(side, "bridge: nothing dropped");
    }
}
