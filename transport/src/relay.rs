//! The two ends of a bridge between two iceoryx2 domains (two hosts), for
//! `swarm-bridge`, which carries what they produce over the network.
//!
//! - [`WorldSide`], on the world's host, stands in for the remote agents:
//!   it reads what the world, the localizer and the local agents send them
//!   (clock and tick, sensors, fixes, their inboxes) as a [`Downlink`], and
//!   replays an [`Uplink`] from them: their inbox messages to local agents,
//!   their commands and their answers. Each remote agent has a node of its
//!   own, `agent-{id}`, whose ports carry its traffic, so the world's and
//!   the local agents' provenance checks and the world's liveness check see
//!   the agent they expect.
//! - [`AgentSide`], on the remote agents' host, is their world (its node is
//!   named `world`): it replays the downlink (samples, then the tick) and
//!   reads the agents' commands, answers and inbox messages to the world
//!   host's agents into the uplink. What does not come from the agent it
//!   claims is dropped and counted ([`AgentSide::impostors`]), as the world
//!   does; local agents' messages to the world host's agents are published
//!   there from nodes named after their senders.
//!
//! Samples cross as the bytes of their wire types ([`crate::wire::Plain`]),
//! so numbers arrive bit for bit and the wire format is the one of
//! `wire.rs`. Order within one tick is kept because one tick's traffic in
//! each direction is one message.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use swarm_common::AgentId;

use crate::answers::{AnswerCount, Answerer, Counted};
use crate::error::{
    CreateError, CreateErrorKind, ReceiveError, ReceiveErrorKind, SendError, SendErrorKind,
};
use crate::messages::{Done, HELLO_EVENT, STOP_EVENT, TICK_EVENT};
use crate::names;
use crate::run::RunId;
use crate::services::{CommandService, Ctx, InboxService, Ipc, Provenance, sensors_preallocation};
use crate::wire::{
    CommandHeader, InboxHeader, Plain, SensorsHeader, WIRE_VERSION, WireClock, WireFix,
    WirePeerRow, WireSensor, plain_bytes, plain_from_bytes, plain_one,
};

/// The node name of a [`WorldSide`].
pub const BRIDGE_NODE: &str = "bridge";

/// A sample's user header and payload, as the bytes of their wire types.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RawSample {
    pub header: Vec<u8>,
    pub payload: Vec<u8>,
}

impl RawSample {
    fn of<H: Plain, T: Plain>(header: &H, payload: &[T]) -> Self {
        Self {
            header: plain_bytes(std::slice::from_ref(header)).to_vec(),
            payload: plain_bytes(payload).to_vec(),
        }
    }

    fn decode<H: Plain + Default, T: Plain + Default>(&self) -> Option<(H, Vec<T>)> {
        Some((plain_one(&self.header)?, plain_from_bytes(&self.payload)?))
    }
}

/// An inbox message on its way to `to`, from `from` (checked on the side
/// it was read).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InboxRelay {
    pub from: AgentId,
    pub to: AgentId,
    pub sample: RawSample,
}

/// World host → remote agents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Downlink {
    /// Everything the remote agents read in tick `tick`: its sensors, the
    /// fixes and inbox messages sent since the last tick. Replayed in this
    /// order, then the tick is announced.
    Tick {
        tick: u64,
        sensors: Option<RawSample>,
        fixes: Vec<Vec<u8>>,
        inbox: Vec<InboxRelay>,
    },
    /// The world stopped the run after tick `tick`.
    Stop { tick: u64 },
}

/// Remote agents → world host.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Uplink {
    /// Messages to the world host's agents, in the order they were read.
    pub inbox: Vec<InboxRelay>,
    /// Commands (with telemetry), by agent.
    pub commands: Vec<(AgentId, RawSample)>,
    /// Agents that announced `done` (ready, or the answer to the last tick),
    /// after the traffic above.
    pub done: Vec<AgentId>,
    /// In a heartbeat ([`AgentSide::heartbeat`]): the remote agents whose
    /// node is alive on their host, so that their stand-ins on the world's
    /// host live exactly as long as they do.
    pub alive: Option<Vec<AgentId>>,
    /// In a heartbeat: the newest tick the agents' host has replayed.
    pub last_tick: Option<u64>,
}

impl Uplink {
    pub fn is_empty(&self) -> bool {
        self.inbox.is_empty()
            && self.commands.is_empty()
            && self.done.is_empty()
            && self.alive.is_none()
            && self.last_tick.is_none()
    }
}

/// What a relay counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RelayCounts {
    /// Samples dropped because their publisher is not the agent they claim.
    pub impostors: u64,
    /// Samples dropped because they do not decode or are not addressed to
    /// an agent on the other side.
    pub dropped: u64,
}

#[derive(Default)]
struct Counters {
    impostors: AtomicU64,
    dropped: AtomicU64,
}

impl Counters {
    fn get(&self) -> RelayCounts {
        RelayCounts {
            impostors: self.impostors.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
        }
    }
    fn impostor(&self) {
        self.impostors.fetch_add(1, Ordering::Relaxed);
    }
    fn drop_one(&self) {
        self.dropped.fetch_add(1, Ordering::Relaxed);
    }
}

fn check_split(ctx_ids: &[AgentId], remote: &[AgentId]) -> Result<(), String> {
    if remote.is_empty() {
        return Err("no remote agents".into());
    }
    if let Some(a) = remote.iter().find(|a| !ctx_ids.contains(a)) {
        return Err(format!(
            "remote agent {a} is not in the agent list {ctx_ids:?}"
        ));
    }
    Ok(())
}

fn send_err(node: &str, service: String, kind: SendErrorKind) -> SendError {
    SendError {
        node: node.to_string(),
        service,
        kind,
    }
}

fn recv_err(node: &str, service: String, kind: ReceiveErrorKind) -> ReceiveError {
    ReceiveError {
        node: node.to_string(),
        service,
        kind,
    }
}

/// Publishes `sample` (an inbox message) with `publisher`.
fn publish_inbox(
    publisher: &Publisher<Ipc, [f64], InboxHeader>,
    header: InboxHeader,
    payload: &[f64],
) -> Result<(), SendErrorKind> {
    publisher
        .update_connections()
        .map_err(SendErrorKind::Connection)?;
    let mut s = publisher
        .loan_slice_uninit(payload.len())
        .map_err(SendErrorKind::Loan)?;
    *s.user_header_mut() = header;
    s.write_from_slice(payload)
        .send()
        .map_err(SendErrorKind::Send)?;
    Ok(())
}

/// An inbox subscriber of one agent, read on the other agent's behalf.
struct InboxTap {
    agent: AgentId,
    service: InboxService,
    subscriber: Subscriber<Ipc, [f64], InboxHeader>,
    provenance: Provenance,
}

impl InboxTap {
    fn open(ctx: &Ctx, agent: AgentId) -> Result<Self, CreateError> {
        let service = ctx.inbox(agent)?;
        let subscriber = service.subscriber_builder().create().map_err(|e| {
            ctx.err(
                &names::inbox(&ctx.run, agent),
                CreateErrorKind::Subscriber(e),
            )
        })?;
        Ok(Self {
            agent,
            service,
            subscriber,
            provenance: Provenance::default(),
        })
    }

    /// Drains the inbox into `out`, keeping messages whose publisher is
    /// the agent in their header and in `senders`.
    fn drain(
        &self,
        ctx: &Ctx,
        senders: &[AgentId],
        counters: &Counters,
        out: &mut Vec<InboxRelay>,
    ) -> Result<(), ReceiveError> {
        loop {
            let sample = match self.subscriber.receive() {
                Ok(Some(s)) => s,
                Ok(None) => return Ok(()),
                Err(e) => {
                    return Err(recv_err(
                        &ctx.node_name,
                        names::inbox(&ctx.run, self.agent),
                        ReceiveErrorKind::Receive(e),
                    ));
                }
            };
            let h = *sample.user_header();
            if h.version != WIRE_VERSION || h.to != self.agent {
                counters.drop_one();
                continue;
            }
            let sender = self.provenance.agent_of(&self.service, sample.origin());
            if sender != Some(h.from) || !senders.contains(&h.from) {
                counters.impostor();
                continue;
            }
            out.push(InboxRelay {
                from: h.from,
                to: self.agent,
                sample: RawSample::of(&h, sample.payload()),
            });
        }
    }
}

/// A node named after an agent of the other side, publishing into the
/// inboxes of this side's agents on its behalf.
struct Sender {
    ctx: Ctx,
    peers: HashMap<AgentId, Publisher<Ipc, [f64], InboxHeader>>,
}

impl Sender {
    fn new(run: &RunId, agent: AgentId, ids: &[AgentId]) -> Result<Self, CreateError> {
        Ok(Self {
            ctx: Ctx::new(run, names::agent_node(agent), ids)?,
            peers: HashMap::new(),
        })
    }

    fn send(&mut self, to: AgentId, header: InboxHeader, payload: &[f64]) -> Result<(), SendError> {
        let name = names::inbox(&self.ctx.run, to);
        if !self.peers.contains_key(&to) {
            let p = self
                .ctx
                .inbox(to)
                .and_then(|s| self.ctx.slice_publisher(&s, &name, self.ctx.n(), None))
                .map_err(|e| {
                    send_err(
                        &self.ctx.node_name,
                        name.clone(),
                        SendErrorKind::Setup(Box::new(e)),
                    )
                })?;
            self.peers.insert(to, p);
        }
        publish_inbox(&self.peers[&to], header, payload)
            .map_err(|kind| send_err(&self.ctx.node_name, name, kind))
    }
}

/// Replays inbox messages from the other side, each from its sender's node.
struct Senders {
    run: RunId,
    ids: Vec<AgentId>,
    /// The agents on the other side, who may send.
    from: Vec<AgentId>,
    /// The agents on this side, who may receive.
    to: Vec<AgentId>,
    nodes: HashMap<AgentId, Sender>,
}

impl Senders {
    fn replay(&mut self, inbox: &[InboxRelay], counters: &Counters) -> Result<(), SendError> {
        for m in inbox {
            let decoded = m.sample.decode::<InboxHeader, f64>();
            let Some((h, payload)) = decoded.filter(|(h, _)| {
                h.from == m.from
                    && h.to == m.to
                    && self.from.contains(&m.from)
                    && self.to.contains(&m.to)
            }) else {
                counters.drop_one();
                continue;
            };
            if !self.nodes.contains_key(&m.from) {
                let s = Sender::new(&self.run, m.from, &self.ids).map_err(|e| {
                    send_err(
                        &names::agent_node(m.from),
                        names::inbox(&self.run, m.to),
                        SendErrorKind::Setup(Box::new(e)),
                    )
                })?;
                self.nodes.insert(m.from, s);
            }
            let sender = self.nodes.get_mut(&m.from).expect("inserted above");
            sender.send(m.to, h, &payload)?;
        }
        Ok(())
    }
}

/// A remote agent's node on the world's host.
struct StandIn {
    ctx: Ctx,
    agent: AgentId,
    done_id: Done,
    done: Notifier<Ipc>,
    command: Publisher<Ipc, [WirePeerRow], CommandHeader>,
    peers: HashMap<AgentId, Publisher<Ipc, [f64], InboxHeader>>,
    /// Whether the agent said "ready" (then a hello is answered for it).
    ready: bool,
}

impl StandIn {
    /// The node and ports of remote agent `agent` on the world's host. A
    /// stand-in of a bridge that was killed may still hold the agent's
    /// command slot: dead nodes are cleaned up and the slot asked for again,
    /// as a restarted agent does.
    fn create(run: &RunId, agent: AgentId, ids: &[AgentId]) -> Result<Self, CreateError> {
        crate::agent::take_role(run, ROLE_WAIT, || {
            let c = Ctx::new(run, names::agent_node(agent), ids)?;
            let index = c.index_of(agent).expect("checked by check_split");
            let done = c.notifier(&c.done()?, &names::done(run))?;
            let command =
                c.slice_publisher(&c.command(agent)?, &names::command(run, agent), c.n(), None)?;
            Ok(StandIn {
                ctx: c,
                agent,
                done_id: Done::Agent(index),
                done,
                command,
                peers: HashMap::new(),
                ready: false,
            })
        })
    }
}

/// How long a stand-in waits for a dead node's command slot.
const ROLE_WAIT: Duration = Duration::from_secs(3);

/// What the world's side knows of the link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Link {
    /// Nothing heard yet (the other side is starting): silence is no loss.
    Unheard,
    Up,
    /// Fell silent. It is up again only once the other side has replayed
    /// a tick sent since (`first_tick_after`, `None` while none was sent):
    /// hearing it proves one direction only, and remote agents taken back
    /// before their ticks reach them would be judged hung.
    Lost {
        first_tick_after: Option<u64>,
    },
}

/// The world host's end of a bridge: see the module docs.
///
/// A remote agent's stand-in exists while the agent is known alive on its
/// host: it is made when a heartbeat lists the agent (or the agent speaks),
/// and dropped when a heartbeat no longer lists it or when the link has been
/// silent for a while ([`WorldSide::drop_if_silent`]). The world then finds
/// the agent's node gone, as it would find a dead agent's, and stops its
/// robot; it comes back when the stand-in does.
pub struct WorldSide {
    ctx: Ctx,
    ids: Vec<AgentId>,
    remote: Vec<AgentId>,
    local: Vec<AgentId>,
    tick: Listener<Ipc>,
    clock: Subscriber<Ipc, WireClock, ()>,
    sensors: Subscriber<Ipc, [WireSensor], SensorsHeader>,
    fix: Subscriber<Ipc, WireFix, ()>,
    inboxes: Vec<InboxTap>,
    stand_ins: Mutex<Vec<StandIn>>,
    /// When the other side was last heard (any uplink, heartbeats included).
    last_heard: Mutex<Instant>,
    /// The last tick's downlink, sent again when the other side says it
    /// missed it ([`WorldSide::missed`]).
    last_down: Mutex<Option<Downlink>>,
    /// The link's state, as this side knows it.
    link: Mutex<Link>,
    answers: Mutex<Option<AnswerCount>>,
    /// The tick of each remote agent's last command not yet followed by its
    /// `done`: the tick that `done` answers. A `done` without one is a
    /// "ready".
    unanswered: Mutex<HashMap<AgentId, u64>>,
    counters: Counters,
}

impl WorldSide {
    /// Creates the bridge's node (the remote agents' nodes come with their
    /// first sign of life). `ids` is the scenario's agent list, `remote`
    /// the agents behind the bridge.
    pub fn create(run: &RunId, ids: &[AgentId], remote: &[AgentId]) -> Result<Self, CreateError> {
        // A bridge started again finds its dead predecessor's ports still
        // counted against the services' limits (new nodes do not clean up
        // dead ones: see `iceoryx_config`). A failed clean-up shows as the
        // limit error below.
        let _ = crate::health::cleanup_dead_nodes(run);
        let ctx = Ctx::new(run, BRIDGE_NODE.to_string(), ids)?;
        check_split(ids, remote).map_err(|m| ctx.invalid(m))?;
        let clock = ctx
            .clock()?
            .subscriber_builder()
            .create()
            .map_err(|e| ctx.err(&names::clock(run), CreateErrorKind::Subscriber(e)))?;
        let tick = ctx.listener(&ctx.tick()?, &names::tick(run))?;
        let sensors = ctx
            .sensors()?
            .subscriber_builder()
            .create()
            .map_err(|e| ctx.err(&names::sensors(run), CreateErrorKind::Subscriber(e)))?;
        let fix = ctx
            .fix()?
            .subscriber_builder()
            .create()
            .map_err(|e| ctx.err(&names::fix(run), CreateErrorKind::Subscriber(e)))?;
        let inboxes = remote
            .iter()
            .map(|&a| InboxTap::open(&ctx, a))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            local: ids
                .iter()
                .copied()
                .filter(|a| !remote.contains(a))
                .collect(),
            ids: ids.to_vec(),
            remote: remote.to_vec(),
            ctx,
            tick,
            clock,
            sensors,
            fix,
            inboxes,
            stand_ins: Mutex::new(Vec::new()),
            last_heard: Mutex::new(Instant::now()),
            last_down: Mutex::new(None),
            link: Mutex::new(Link::Unheard),
            answers: Mutex::new(None),
            unanswered: Mutex::new(HashMap::new()),
            counters: Counters::default(),
        })
    }

    pub fn counts(&self) -> RelayCounts {
        self.counters.get()
    }

    /// Waits up to `timeout` for the world's next tick (or its stop) and
    /// returns what the remote agents read in it; `None` on timeout. A
    /// hello from the world (it has just started) is answered for every
    /// remote agent that is ready, as their own processes would.
    pub fn wait_world(&self, timeout: Duration) -> Result<Option<Downlink>, ReceiveError> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut hello = false;
            let mut stop = false;
            let waited = crate::tick::wait_at_most(
                &self.tick,
                |e: EventActivation| match e.id.as_value() {
                    HELLO_EVENT => hello = true,
                    STOP_EVENT => stop = true,
                    _ => {}
                },
                deadline.saturating_duration_since(Instant::now()),
            );
            match waited {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => {
                    return Err(recv_err(
                        &self.ctx.node_name,
                        names::tick(&self.ctx.run),
                        ReceiveErrorKind::Wait(e),
                    ));
                }
            }
            if hello {
                self.answer_hello();
            }
            let mut newest = None;
            loop {
                match self.clock.receive() {
                    Ok(Some(s)) => {
                        let c = *s.payload();
                        if c.version != WIRE_VERSION {
                            self.counters.drop_one();
                        } else if c.stop != 0 {
                            stop = true;
                            newest = Some(c.tick);
                        } else if !stop {
                            newest = Some(newest.map_or(c.tick, |t: u64| t.max(c.tick)));
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        return Err(recv_err(
                            &self.ctx.node_name,
                            names::clock(&self.ctx.run),
                            ReceiveErrorKind::Receive(e),
                        ));
                    }
                }
            }
            if stop {
                return Ok(Some(Downlink::Stop {
                    tick: newest.unwrap_or(0),
                }));
            }
            if let Some(tick) = newest {
                let down = self.collect_tick(tick)?;
                *self.last_down.lock().unwrap_or_else(|p| p.into_inner()) = Some(down.clone());
                if let Link::Lost {
                    first_tick_after: first @ None,
                } = &mut *self.link.lock().unwrap_or_else(|p| p.into_inner())
                {
                    *first = Some(tick);
                }
                return Ok(Some(down));
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    fn collect_tick(&self, tick: u64) -> Result<Downlink, ReceiveError> {
        let node = &self.ctx.node_name;
        let mut sensors = None;
        loop {
            match self.sensors.receive() {
                Ok(Some(s)) => sensors = Some(RawSample::of(s.user_header(), s.payload())),
                Ok(None) => break,
                Err(e) => {
                    return Err(recv_err(
                        node,
                        names::sensors(&self.ctx.run),
                        ReceiveErrorKind::Receive(e),
                    ));
                }
            }
        }
        let mut fixes = Vec::new();
        loop {
            match self.fix.receive() {
                Ok(Some(s)) => {
                    if self.remote.contains(&s.payload().robot) {
                        fixes.push(plain_bytes(std::slice::from_ref(s.payload())).to_vec());
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    return Err(recv_err(
                        node,
                        names::fix(&self.ctx.run),
                        ReceiveErrorKind::Receive(e),
                    ));
                }
            }
        }
        let mut inbox = Vec::new();
        for tap in &self.inboxes {
            tap.drain(&self.ctx, &self.local, &self.counters, &mut inbox)?;
        }
        Ok(Downlink::Tick {
            tick,
            sensors,
            fixes,
            inbox,
        })
    }

    fn answer_hello(&self) {
        let stand_ins = self.stand_ins.lock().unwrap_or_else(|p| p.into_inner());
        for s in stand_ins.iter().filter(|s| s.ready) {
            // Best effort, as an agent's own re-announcement.
            let _ = s
                .done
                .notify_with_custom_event_id(EventId::new(s.done_id.event_id()));
        }
    }

    /// Replays what the remote agents sent: inbox messages to local agents
    /// from their senders' nodes, commands from their agents' nodes, then
    /// their `done`s, counted as the agents' own would be.
    pub fn apply_uplink(&self, up: &Uplink) -> Result<(), SendError> {
        *self.last_heard.lock().unwrap_or_else(|p| p.into_inner()) = Instant::now();
        if !self.link_proven(up) {
            // Answers to ticks long gone and stale peer messages: the
            // remote agents come back with the link, not before.
            return Ok(());
        }
        let mut stand_ins = self.stand_ins.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(alive) = &up.alive {
            stand_ins.retain(|s| alive.contains(&s.agent));
            self.forget_unanswered(|a| !alive.contains(&a));
        }
        // An agent that speaks is alive.
        let speaking = (up.alive.iter().flatten())
            .chain(up.inbox.iter().map(|m| &m.from))
            .chain(up.commands.iter().map(|(a, _)| a))
            .chain(&up.done);
        for &agent in speaking {
            if self.remote.contains(&agent) && !stand_ins.iter().any(|s| s.agent == agent) {
                let s = StandIn::create(&self.ctx.run, agent, &self.ids).map_err(|e| {
                    send_err(
                        &names::agent_node(agent),
                        names::command(&self.ctx.run, agent),
                        SendErrorKind::Setup(Box::new(e)),
                    )
                })?;
                stand_ins.push(s);
            }
        }
        // Making stand-ins may take a while (a dead one's slot): that time
        // was not the other side's silence.
        *self.last_heard.lock().unwrap_or_else(|p| p.into_inner()) = Instant::now();
        for m in &up.inbox {
            let decoded = m.sample.decode::<InboxHeader, f64>();
            let stand_in = stand_ins.iter_mut().find(|s| s.agent == m.from);
            let (Some((h, payload)), Some(s)) = (decoded, stand_in) else {
                self.counters.drop_one();
                continue;
            };
            if h.from != m.from || h.to != m.to || !self.local.contains(&m.to) {
                self.counters.drop_one();
                continue;
            }
            let name = names::inbox(&self.ctx.run, m.to);
            if !s.peers.contains_key(&m.to) {
                let p = s
                    .ctx
                    .inbox(m.to)
                    .and_then(|svc| s.ctx.slice_publisher(&svc, &name, s.ctx.n(), None))
                    .map_err(|e| {
                        send_err(
                            &s.ctx.node_name,
                            name.clone(),
                            SendErrorKind::Setup(Box::new(e)),
                        )
                    })?;
                s.peers.insert(m.to, p);
            }
            publish_inbox(&s.peers[&m.to], h, &payload)
                .map_err(|kind| send_err(&s.ctx.node_name, name, kind))?;
        }
        for (agent, sample) in &up.commands {
            let decoded = sample.decode::<CommandHeader, WirePeerRow>();
            let stand_in = stand_ins.iter().find(|s| s.agent == *agent);
            let (Some((h, rows)), Some(s)) = (decoded, stand_in) else {
                self.counters.drop_one();
                continue;
            };
            if h.agent != *agent {
                self.counters.impostor();
                continue;
            }
            let name = || names::command(&self.ctx.run, *agent);
            let node = &s.ctx.node_name;
            s.command
                .update_connections()
                .map_err(|e| send_err(node, name(), SendErrorKind::Connection(e)))?;
            let mut out = s
                .command
                .loan_slice_uninit(rows.len())
                .map_err(|e| send_err(node, name(), SendErrorKind::Loan(e)))?;
            *out.user_header_mut() = h;
            out.write_from_slice(&rows)
                .send()
                .map_err(|e| send_err(node, name(), SendErrorKind::Send(e)))?;
            self.unanswered
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .insert(*agent, h.tick);
        }
        for agent in &up.done {
            let Some(s) = stand_ins.iter_mut().find(|s| s.agent == *agent) else {
                self.counters.drop_one();
                continue;
            };
            let tick = self
                .unanswered
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .remove(agent);
            let notify = match tick {
                None => {
                    s.ready = true;
                    true
                }
                // Only the answer that completes the tick wakes the world,
                // as in `TickWaiter::notify_done`.
                Some(tick) => self.answer(tick) == Counted::Last,
            };
            if notify {
                s.done
                    .notify_with_custom_event_id(EventId::new(s.done_id.event_id()))
                    .map_err(|e| {
                        send_err(
                            &s.ctx.node_name,
                            names::done(&self.ctx.run),
                            SendErrorKind::Notify(e),
                        )
                    })?;
            }
        }
        Ok(())
    }

    /// Whether the link is up, given `up` just heard: a lost link is up
    /// again when a heartbeat shows that a tick sent since got through (or
    /// no tick was ever sent).
    fn link_proven(&self, up: &Uplink) -> bool {
        let mut link = self.link.lock().unwrap_or_else(|p| p.into_inner());
        let proven = match *link {
            Link::Unheard | Link::Up => true,
            Link::Lost { first_tick_after } => {
                let last_sent = match self
                    .last_down
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .as_ref()
                {
                    Some(Downlink::Tick { tick, .. }) => Some(*tick),
                    _ => None,
                };
                match first_tick_after.or(last_sent) {
                    None => up.alive.is_some(),
                    Some(needed) => up.alive.is_some() && up.last_tick.is_some_and(|t| t >= needed),
                }
            }
        };
        if proven {
            *link = Link::Up;
        }
        proven
    }

    /// Whether the link counts as up (heard, and not silent since).
    pub fn link_up(&self) -> bool {
        *self.link.lock().unwrap_or_else(|p| p.into_inner()) == Link::Up
    }

    /// Drops every stand-in when nothing came from the other side for
    /// `silence` (the link or the other bridge is down): the world finds
    /// the remote agents gone. Returns the agents dropped.
    pub fn drop_if_silent(&self, silence: Duration) -> Vec<AgentId> {
        let heard = *self.last_heard.lock().unwrap_or_else(|p| p.into_inner());
        if heard.elapsed() < silence {
            return Vec::new();
        }
        {
            let mut link = self.link.lock().unwrap_or_else(|p| p.into_inner());
            match *link {
                // Still starting: nothing to lose yet.
                Link::Unheard => return Vec::new(),
                Link::Up => {
                    *link = Link::Lost {
                        first_tick_after: None,
                    }
                }
                Link::Lost { .. } => {}
            }
        }
        let mut stand_ins = self.stand_ins.lock().unwrap_or_else(|p| p.into_inner());
        let dropped: Vec<AgentId> = stand_ins.drain(..).map(|s| s.agent).collect();
        self.forget_unanswered(|_| true);
        dropped
    }

    /// The last tick's downlink if `heartbeat` says the other side has not
    /// replayed it (it was sent while the link was down and lost with it).
    pub fn missed(&self, heartbeat: &Uplink) -> Option<Downlink> {
        let last = self.last_down.lock().unwrap_or_else(|p| p.into_inner());
        match last.as_ref()? {
            d @ Downlink::Tick { tick, .. }
                if heartbeat.alive.is_some() && heartbeat.last_tick.is_none_or(|t| t < *tick) =>
            {
                Some(d.clone())
            }
            _ => None,
        }
    }

    /// The remote agents that have a stand-in now.
    pub fn present(&self) -> Vec<AgentId> {
        let stand_ins = self.stand_ins.lock().unwrap_or_else(|p| p.into_inner());
        stand_ins.iter().map(|s| s.agent).collect()
    }

    fn forget_unanswered(&self, gone: impl Fn(AgentId) -> bool) {
        self.unanswered
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .retain(|&a, _| !gone(a));
    }

    /// Takes one agent off `tick`'s answer count; without the count (the
    /// world has not created it) every answer notifies.
    fn answer(&self, tick: u64) -> Counted {
        let mut answers = self.answers.lock().unwrap_or_else(|p| p.into_inner());
        if answers.is_none() {
            *answers = AnswerCount::open::<Ipc>(&self.ctx.run);
        }
        answers
            .as_ref()
            .map_or(Counted::Last, |a| a.answer(tick, Answerer::Agent))
    }
}

/// Where a remote agent's command is read on its host.
struct CommandTap {
    agent: AgentId,
    service: CommandService,
    subscriber: Subscriber<Ipc, [WirePeerRow], CommandHeader>,
    provenance: Provenance,
}

/// The remote agents' host's end of a bridge: see the module docs.
pub struct AgentSide {
    ctx: Ctx,
    remote: Vec<AgentId>,
    sensors: Publisher<Ipc, [WireSensor], SensorsHeader>,
    fix: Publisher<Ipc, WireFix, ()>,
    clock: Publisher<Ipc, WireClock, ()>,
    tick: Notifier<Ipc>,
    done: Listener<Ipc>,
    answers: AnswerCount,
    commands: Vec<CommandTap>,
    /// The world host's agents' inboxes, which this host's agents send to.
    inboxes: Vec<InboxTap>,
    senders: Mutex<Senders>,
    /// The newest tick replayed, plus one (0: none yet).
    replayed: AtomicU64,
    stopped: AtomicBool,
    counters: Counters,
}

impl AgentSide {
    /// Creates the node `world` of this host and its ports; `remote` are
    /// the agents on this host.
    pub fn create(run: &RunId, ids: &[AgentId], remote: &[AgentId]) -> Result<Self, CreateError> {
        // A bridge started again takes the world's single-writer ports
        // (sensors, fix, clock, tick), which its dead predecessor's node
        // still holds until it is cleaned up (new nodes do not clean up dead
        // ones: see `iceoryx_config`), by us between attempts or by anyone.
        crate::agent::take_role(run, ROLE_WAIT, || Self::create_once(run, ids, remote))
    }

    fn create_once(run: &RunId, ids: &[AgentId], remote: &[AgentId]) -> Result<Self, CreateError> {
        let ctx = Ctx::new(run, names::WORLD_NODE.to_string(), ids)?;
        check_split(ids, remote).map_err(|m| ctx.invalid(m))?;
        let sensors = ctx.slice_publisher(
            &ctx.sensors()?,
            &names::sensors(run),
            ctx.n(),
            sensors_preallocation(),
        )?;
        let fix = ctx.plain_publisher(&ctx.fix()?, &names::fix(run))?;
        let clock = ctx.plain_publisher(&ctx.clock()?, &names::clock(run))?;
        let tick = ctx.notifier(&ctx.tick()?, &names::tick(run))?;
        let done = ctx.listener(&ctx.done()?, &names::done(run))?;
        let answers = AnswerCount::create::<Ipc>(run).map_err(|m| CreateError {
            node: ctx.node_name.clone(),
            service: None,
            kind: CreateErrorKind::AnswerCount(m),
        })?;
        let mut commands = Vec::with_capacity(remote.len());
        for &agent in remote {
            let name = names::command(run, agent);
            let service = ctx.command(agent)?;
            let subscriber = service
                .subscriber_builder()
                .create()
                .map_err(|e| ctx.err(&name, CreateErrorKind::Subscriber(e)))?;
            commands.push(CommandTap {
                agent,
                service,
                subscriber,
                provenance: Provenance::default(),
            });
        }
        let world_host: Vec<AgentId> = ids
            .iter()
            .copied()
            .filter(|a| !remote.contains(a))
            .collect();
        let inboxes = world_host
            .iter()
            .map(|&a| InboxTap::open(&ctx, a))
            .collect::<Result<Vec<_>, _>>()?;
        tick.notify_with_custom_event_id(EventId::new(HELLO_EVENT))
            .map_err(|e| CreateError {
                node: ctx.node_name.clone(),
                service: Some(names::tick(run)),
                kind: CreateErrorKind::Hello(e),
            })?;
        Ok(Self {
            senders: Mutex::new(Senders {
                run: run.clone(),
                ids: ids.to_vec(),
                from: world_host,
                to: remote.to_vec(),
                nodes: HashMap::new(),
            }),
            remote: remote.to_vec(),
            ctx,
            sensors,
            fix,
            clock,
            tick,
            done,
            answers,
            commands,
            inboxes,
            replayed: AtomicU64::new(0),
            stopped: AtomicBool::new(false),
            counters: Counters::default(),
        })
    }

    pub fn counts(&self) -> RelayCounts {
        self.counters.get()
    }

    /// The newest tick replayed here.
    pub fn replayed_tick(&self) -> Option<u64> {
        self.replayed.load(Ordering::Relaxed).checked_sub(1)
    }

    /// Whether a [`Downlink::Stop`] was replayed.
    pub fn stopped(&self) -> bool {
        self.stopped.load(Ordering::Relaxed)
    }

    fn send_err(&self, service: String, kind: SendErrorKind) -> SendError {
        send_err(&self.ctx.node_name, service, kind)
    }

    fn publish_clock(&self, c: WireClock, event: usize) -> Result<(), SendError> {
        let run = &self.ctx.run;
        self.clock
            .update_connections()
            .map_err(|e| self.send_err(names::clock(run), SendErrorKind::Connection(e)))?;
        self.clock
            .send_copy(c)
            .map_err(|e| self.send_err(names::clock(run), SendErrorKind::Send(e)))?;
        self.tick
            .notify_with_custom_event_id(EventId::new(event))
            .map_err(|e| self.send_err(names::tick(run), SendErrorKind::Notify(e)))?;
        Ok(())
    }

    /// Replays what the world's host sent for a tick, then announces it
    /// (every answer to it notifies: the bridge forwards each as it comes).
    pub fn apply_downlink(&self, down: &Downlink) -> Result<(), SendError> {
        let run = &self.ctx.run;
        match down {
            Downlink::Stop { tick } => {
                self.stopped.store(true, Ordering::Relaxed);
                self.publish_clock(
                    WireClock {
                        version: WIRE_VERSION,
                        stop: 1,
                        tick: *tick,
                    },
                    STOP_EVENT,
                )
            }
            Downlink::Tick {
                tick,
                sensors,
                fixes,
                inbox,
            } => {
                // A tick sent again after the link came back, which got
                // here the first time after all: its inbox messages must
                // not reach the agents twice.
                if self.replayed_tick().is_some_and(|t| t >= *tick) {
                    return Ok(());
                }
                if let Some(s) = sensors {
                    match s.decode::<SensorsHeader, WireSensor>() {
                        Some((h, packets)) if packets.len() == self.ctx.n() => {
                            self.sensors.update_connections().map_err(|e| {
                                self.send_err(names::sensors(run), SendErrorKind::Connection(e))
                            })?;
                            let mut out =
                                self.sensors.loan_slice_uninit(packets.len()).map_err(|e| {
                                    self.send_err(names::sensors(run), SendErrorKind::Loan(e))
                                })?;
                            *out.user_header_mut() = h;
                            out.write_from_slice(&packets).send().map_err(|e| {
                                self.send_err(names::sensors(run), SendErrorKind::Send(e))
                            })?;
                        }
                        _ => self.counters.drop_one(),
                    }
                }
                if !fixes.is_empty() {
                    self.fix.update_connections().map_err(|e| {
                        self.send_err(names::fix(run), SendErrorKind::Connection(e))
                    })?;
                }
                for f in fixes {
                    match plain_one::<WireFix>(f) {
                        Some(fix) => {
                            self.fix.send_copy(fix).map_err(|e| {
                                self.send_err(names::fix(run), SendErrorKind::Send(e))
                            })?;
                        }
                        None => self.counters.drop_one(),
                    }
                }
                self.senders
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .replay(inbox, &self.counters)?;
                // Expecting no answers: each one is surplus and notifies.
                self.answers.expect(*tick, false, 0);
                self.replayed.store(tick + 1, Ordering::Relaxed);
                self.publish_clock(
                    WireClock {
                        version: WIRE_VERSION,
                        stop: 0,
                        tick: *tick,
                    },
                    TICK_EVENT,
                )
            }
        }
    }

    /// The uplink that tells the world's host which of this host's agents
    /// are alive; the bridge sends one every so often, also when the
    /// agents are silent, so that the other side can tell a silent link.
    pub fn heartbeat(&self) -> Result<Uplink, ReceiveError> {
        let nodes = crate::list_nodes(&self.ctx.run).map_err(|e| {
            recv_err(
                &self.ctx.node_name,
                "node list".into(),
                ReceiveErrorKind::Health(e),
            )
        })?;
        let mut alive: Vec<AgentId> = nodes
            .iter()
            .filter(|n| n.status == crate::NodeStatus::Alive)
            .filter_map(|n| names::agent_of_node(&n.name))
            .filter(|a| self.remote.contains(a))
            .collect();
        alive.sort_unstable();
        alive.dedup();
        Ok(Uplink {
            alive: Some(alive),
            last_tick: self.replayed_tick(),
            ..Uplink::default()
        })
    }

    /// Waits up to `timeout` for a `done` of this host's agents and returns
    /// what they sent since the last call (inbox messages to the world's
    /// host, commands, then the `done`s); `None` if nothing came.
    pub fn wait_agents(&self, timeout: Duration) -> Result<Option<Uplink>, ReceiveError> {
        let node = &self.ctx.node_name;
        let run = &self.ctx.run;
        let mut done = Vec::new();
        match crate::tick::wait_at_most(
            &self.done,
            |e| {
                if let Done::Agent(i) = Done::from_event_id(e.id.as_value())
                    && let Some(&a) = self.ctx.ids.get(i)
                {
                    done.push(a);
                }
            },
            timeout,
        ) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => return Err(recv_err(node, names::done(run), ReceiveErrorKind::Wait(e))),
        }
        let mut up = Uplink::default();
        for tap in &self.inboxes {
            tap.drain(&self.ctx, &self.remote, &self.counters, &mut up.inbox)?;
        }
        for tap in &self.commands {
            loop {
                let sample = match tap.subscriber.receive() {
                    Ok(Some(s)) => s,
                    Ok(None) => break,
                    Err(e) => {
                        return Err(recv_err(
                            node,
                            names::command(run, tap.agent),
                            ReceiveErrorKind::Receive(e),
                        ));
                    }
                };
                let h = *sample.user_header();
                if h.version != WIRE_VERSION || sample.payload().len() != self.ctx.n() {
                    self.counters.drop_one();
                    continue;
                }
                let sender = tap.provenance.agent_of(&tap.service, sample.origin());
                if sender != Some(tap.agent) || h.agent != tap.agent {
                    self.counters.impostor();
                    continue;
                }
                up.commands
                    .push((tap.agent, RawSample::of(&h, sample.payload())));
            }
        }
        done.retain(|a| self.remote.contains(a));
        done.sort_unstable();
        done.dedup();
        up.done = done;
        Ok((!up.is_empty()).then_some(up))
    }
}
