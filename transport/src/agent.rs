//! An agent's ports: its tick, its sensors and fixes, its inbox, lazily
//! created publishers into the inboxes of the peers it talks to, and its
//! command to the world.
//!
//! Inbox model: one service per *receiving* agent that chosen senders
//! publish into, rather than one per directed link (measured at N = 100 full
//! mesh: 19,901 vs 29,701 shm files, ~10 vs ~54 MiB RSS per process). A
//! sender creates its publisher into a peer's inbox on the first message to
//! that peer and keeps it, so an agent pays only for the peers it actually
//! talks to.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use swarm_common::{AgentId, Command, Fix, PeerState, Request};

use crate::answers::Answerer;
use crate::error::{
    CreateError, CreateErrorKind, ReceiveError, ReceiveErrorKind, SendError, SendErrorKind,
};
use crate::messages::{Done, SensorSample, Telemetry, Wake};
use crate::names;
use crate::services::{Ctx, InboxService, Ipc, PortService, Provenance};
use crate::tick::TickWaiter;
use crate::wire::{
    CommandHeader, InboxHeader, InboxMessage, SensorsHeader, WireFix, WirePeerRow, WireSensor,
    decode_sensors, peer_rows,
};

/// How long sends to a peer whose inbox publisher could not be created fail
/// without trying again.
pub const PEER_RETRY: Duration = Duration::from_secs(1);

/// One agent's end of every service it uses.
///
/// After `create`, announce readiness with [`Self::notify_done`]: a sample
/// published before the subscriber exists is lost, so the world waits for
/// every process's "ready" before the first tick.
///
/// `S` as for [`crate::WorldPorts`].
pub struct AgentPorts<S: PortService = Ipc> {
    ctx: Ctx<S>,
    me: AgentId,
    index: usize,
    tick: TickWaiter<S>,
    sensors: Subscriber<S, [WireSensor], SensorsHeader>,
    fix: Subscriber<S, WireFix, ()>,
    inbox_service: InboxService<S>,
    inbox: Subscriber<S, [f64], InboxHeader>,
    inbox_provenance: Provenance,
    /// Publishers into peers' inboxes, created on the first send to a peer.
    peers: HashMap<AgentId, Publisher<S, [f64], InboxHeader>>,
    /// Peers whose publisher could not be created, and when to try again:
    /// creating one costs a millisecond or more, too much to repeat on
    /// every send while a peer's inbox stays unreachable (e.g. its slots
    /// taken).
    unreachable: HashMap<AgentId, Instant>,
    command: Publisher<S, [WirePeerRow], CommandHeader>,
    dropped: AtomicU64,
    impostors: AtomicU64,
}

impl AgentPorts {
    /// Creates the node `agent-{me}` and its ports. Fails if another live
    /// process already holds `me`'s command publisher (a second process
    /// claiming the same id).
    pub fn create(run: &crate::RunId, me: AgentId, ids: &[AgentId]) -> Result<Self, CreateError> {
        Self::create_with_service(run, me, ids)
    }

    /// [`AgentPorts::create`], trying again for up to `wait` while `me`'s
    /// command slot is taken. A restarted agent can start while its dead
    /// predecessor's node is still being cleaned up (by the launcher's
    /// cleaner, which runs after the kill, not before the restart), and the
    /// slot is free a moment later. Dead nodes are cleaned between attempts;
    /// a live holder keeps the slot, so a second live process claiming `me`
    /// still fails, after `wait`.
    pub fn create_waiting_for_role(
        run: &crate::RunId,
        me: AgentId,
        ids: &[AgentId],
        wait: Duration,
    ) -> Result<Self, CreateError> {
        take_role(run, wait, || Self::create(run, me, ids))
    }
}

/// Pause between two attempts to take a role: creating the ports costs a few
/// milliseconds, a node's clean-up tens.
const ROLE_RETRY_PAUSE: Duration = Duration::from_millis(50);

/// [`retry_while_role_taken`] for a process taking a role in `run`: dead
/// nodes are cleaned up between attempts (a failed clean-up shows as the
/// role still taken).
pub(crate) fn take_role<T>(
    run: &crate::RunId,
    wait: Duration,
    create: impl FnMut() -> Result<T, CreateError>,
) -> Result<T, CreateError> {
    retry_while_role_taken(wait, create, || {
        drop(crate::health::cleanup_dead_nodes(run))
    })
}

pub(crate) fn retry_while_role_taken<T>(
    wait: Duration,
    mut create: impl FnMut() -> Result<T, CreateError>,
    mut between_attempts: impl FnMut(),
) -> Result<T, CreateError> {
    let start = Instant::now();
    loop {
        match create() {
            Err(e) if e.is_role_taken() && start.elapsed() < wait => {
                between_attempts();
                std::thread::sleep(ROLE_RETRY_PAUSE);
            }
            done => return done,
        }
    }
}

impl<S: PortService> AgentPorts<S> {
    /// [`AgentPorts::create`] over the service variant `S`.
    pub fn create_with_service(
        run: &crate::RunId,
        me: AgentId,
        ids: &[AgentId],
    ) -> Result<Self, CreateError> {
        let ctx = Ctx::new(run, names::agent_node(me), ids)?;
        let index = ctx
            .index_of(me)
            .ok_or_else(|| ctx.invalid(format!("agent {me} is not in the agent list {ids:?}")))?;
        let tick = TickWaiter::new(&ctx, Done::Agent(index), Answerer::Agent)?;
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
        let inbox_service = ctx.inbox(me)?;
        let inbox = inbox_service
            .subscriber_builder()
            .create()
            .map_err(|e| ctx.err(&names::inbox(run, me), CreateErrorKind::Subscriber(e)))?;
        let command =
            ctx.slice_publisher(&ctx.command(me)?, &names::command(run, me), ctx.n(), None)?;
        Ok(Self {
            ctx,
            me,
            index,
            tick,
            sensors,
            fix,
            inbox_service,
            inbox,
            inbox_provenance: Provenance::default(),
            peers: HashMap::new(),
            unreachable: HashMap::new(),
            command,
            dropped: AtomicU64::new(0),
            impostors: AtomicU64::new(0),
        })
    }

    pub fn me(&self) -> AgentId {
        self.me
    }

    /// This agent's position in the agent list.
    pub fn index(&self) -> usize {
        self.index
    }

    fn recv_err(&self, service: String, kind: ReceiveErrorKind) -> ReceiveError {
        ReceiveError {
            node: self.ctx.node_name.clone(),
            service,
            kind,
        }
    }

    fn send_err(&self, service: String, kind: SendErrorKind) -> SendError {
        SendError {
            node: self.ctx.node_name.clone(),
            service,
            kind,
        }
    }

    /// Waits for the next tick: returns the newest tick announced since the
    /// last call (older pending ones are skipped), `Stop` if the world
    /// stopped the run (Stop wins over pending ticks), or `Timeout`.
    pub fn wait_tick(&self, timeout: Duration) -> Result<Wake, ReceiveError> {
        self.tick.wait(timeout, &self.dropped)
    }

    /// The newest sensor sample: its tick, this agent's packet and what the
    /// world says about its mode and the links. `None` if nothing arrived
    /// since the last call.
    pub fn sensors(&self) -> Result<Option<SensorSample>, ReceiveError> {
        let mut newest = None;
        loop {
            let sample = match self.sensors.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    return Err(
                        self.recv_err(names::sensors(&self.ctx.run), ReceiveErrorKind::Receive(e))
                    );
                }
            };
            match decode_sensors(
                sample.user_header(),
                sample.payload(),
                self.index,
                self.me,
                self.ctx.n(),
            ) {
                Ok(v) => newest = Some(v),
                Err(_) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        Ok(newest)
    }

    /// Drains the fix service and returns the valid fixes for this agent
    /// (oldest first; `tick` is the frame's tick). Fixes for other robots
    /// and "no fix" answers are skipped.
    pub fn fixes(&self) -> Result<Vec<Fix>, ReceiveError> {
        self.ctx
            .drain_fixes(&self.fix, &self.dropped, |robot| robot == self.me)
    }

    /// Drains this agent's inbox, appending states and requests (oldest
    /// first per sender) to the vectors. No filtering by tick: the caller
    /// decides what is current. Dropped and counted: samples that do not
    /// decode ([`Self::dropped`]) and samples whose publisher port does not
    /// belong to the node of the agent named in `from` ([`Self::impostors`]).
    pub fn inbox(
        &self,
        states: &mut Vec<PeerState>,
        requests: &mut Vec<Request>,
    ) -> Result<(), ReceiveError> {
        let n = self.ctx.n();
        loop {
            let sample = match self.inbox.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    return Err(self.recv_err(
                        names::inbox(&self.ctx.run, self.me),
                        ReceiveErrorKind::Receive(e),
                    ));
                }
            };
            let msg = match InboxMessage::decode(sample.user_header(), sample.payload(), self.me, n)
            {
                Ok(m) => m,
                Err(_) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                    continue;
                }
            };
            let sender = self
                .inbox_provenance
                .agent_of(&self.inbox_service, sample.origin());
            if sender != Some(msg.from()) {
                self.impostors.fetch_add(1, Ordering::Relaxed);
                continue;
            }
            match msg {
                InboxMessage::State(s) => states.push(s),
                InboxMessage::Request(r) => requests.push(r),
            }
        }
        Ok(())
    }

    /// Opens the publisher into `to`'s inbox now rather than on the first
    /// send (opening costs 1–3 ms; done before the run starts for the
    /// peers an agent is likely to talk to, it does not cost a deadline).
    pub fn connect_peer(&mut self, to: AgentId) -> Result<(), SendError> {
        self.peer(to).map(|_| ())
    }

    /// The publisher into `to`'s inbox, created on first use. After a
    /// failed creation, sends to `to` fail fast ([`SendErrorKind::Backoff`])
    /// for [`PEER_RETRY`] before creation is tried again.
    fn peer(&mut self, to: AgentId) -> Result<&Publisher<S, [f64], InboxHeader>, SendError> {
        if !self.peers.contains_key(&to) {
            let name = names::inbox(&self.ctx.run, to);
            if let Some(&retry_at) = self.unreachable.get(&to) {
                let wait = retry_at.saturating_duration_since(Instant::now());
                if !wait.is_zero() {
                    return Err(self.send_err(name, SendErrorKind::Backoff(wait)));
                }
            }
            let publisher = self
                .ctx
                .inbox(to)
                .and_then(|s| self.ctx.slice_publisher(&s, &name, self.ctx.n(), None));
            match publisher {
                Ok(p) => {
                    self.unreachable.remove(&to);
                    self.peers.insert(to, p);
                }
                Err(e) => {
                    self.unreachable.insert(to, Instant::now() + PEER_RETRY);
                    return Err(self.send_err(name, SendErrorKind::Setup(Box::new(e))));
                }
            }
        }
        Ok(&self.peers[&to])
    }

    fn check_route(&self, from: AgentId, to: AgentId) -> Result<(), SendError> {
        let name = || names::inbox(&self.ctx.run, to);
        if from != self.me {
            return Err(self.send_err(
                name(),
                SendErrorKind::Invalid(format!(
                    "message claims to be from agent {from}, this is agent {}",
                    self.me
                )),
            ));
        }
        if self.ctx.index_of(to).is_none() {
            return Err(self.send_err(
                name(),
                SendErrorKind::Invalid(format!("agent {to} is not in the agent list")),
            ));
        }
        Ok(())
    }

    fn send_inbox(
        &mut self,
        to: AgentId,
        header: InboxHeader,
        trust: &[f64],
    ) -> Result<(), SendError> {
        let publisher = self.peer(to)?;
        // The peer may have restarted since the last send: connect to its
        // new subscriber now (issue #1641).
        let result = publisher
            .update_connections()
            .map_err(SendErrorKind::Connection)
            .and_then(|()| {
                publisher
                    .loan_slice_uninit(trust.len())
                    .map_err(SendErrorKind::Loan)
            })
            .and_then(|mut s| {
                *s.user_header_mut() = header;
                s.write_from_slice(trust)
                    .send()
                    .map_err(SendErrorKind::Send)
            });
        result
            .map(|_| ())
            .map_err(|kind| self.send_err(names::inbox(&self.ctx.run, to), kind))
    }

    /// Sends this agent's state to `msg.to`'s inbox. `msg.from` must be this
    /// agent and `msg.trust` must have one entry per agent.
    pub fn send_state(&mut self, msg: &PeerState) -> Result<(), SendError> {
        self.check_route(msg.from, msg.to)?;
        if msg.trust.len() != self.ctx.n() {
            return Err(self.send_err(
                names::inbox(&self.ctx.run, msg.to),
                SendErrorKind::Invalid(format!(
                    "trust row has {} entries, the swarm has {} agents",
                    msg.trust.len(),
                    self.ctx.n()
                )),
            ));
        }
        self.send_inbox(msg.to, InboxHeader::for_state(msg), &msg.trust)
    }

    /// Sends a request for data to `msg.to`'s inbox.
    pub fn send_request(&mut self, msg: &Request) -> Result<(), SendError> {
        self.check_route(msg.from, msg.to)?;
        self.send_inbox(msg.to, InboxHeader::for_request(msg), &[])
    }

    /// Drops the cached publisher into `peer`'s inbox (its shared memory is
    /// released). The next send to `peer` creates a new one.
    pub fn forget_peer(&mut self, peer: AgentId) {
        self.peers.remove(&peer);
    }

    /// Sends this agent's command for `tick` and its telemetry to the world.
    pub fn send_command(
        &self,
        tick: u64,
        command: Command,
        telemetry: &Telemetry,
    ) -> Result<(), SendError> {
        let name = || names::command(&self.ctx.run, self.me);
        let n = self.ctx.n();
        if telemetry.trust.len() != n {
            return Err(self.send_err(
                name(),
                SendErrorKind::Invalid(format!(
                    "trust row has {} entries, the swarm has {n} agents",
                    telemetry.trust.len()
                )),
            ));
        }
        self.command
            .update_connections()
            .map_err(|e| self.send_err(name(), SendErrorKind::Connection(e)))?;
        let mut sample = self
            .command
            .loan_slice_uninit(n)
            .map_err(|e| self.send_err(name(), SendErrorKind::Loan(e)))?;
        *sample.user_header_mut() = CommandHeader::new(self.me, tick, command, telemetry);
        let mut rows = peer_rows(telemetry, &self.ctx.ids);
        sample
            .write_from_fn(|_| rows.next().expect("one row per agent"))
            .send()
            .map_err(|e| self.send_err(name(), SendErrorKind::Send(e)))?;
        Ok(())
    }

    /// Tells the world this agent is done with the current tick (or, right
    /// after `create`, that it is ready).
    pub fn notify_done(&self) -> Result<(), SendError> {
        self.tick.notify_done()
    }

    /// Received samples dropped because they did not decode.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Inbox samples dropped because their sender is not who they claim.
    pub fn impostors(&self) -> u64 {
        self.impostors.load(Ordering::Relaxed)
    }

    /// Number of peers this agent holds an inbox publisher for.
    pub fn peer_publishers(&self) -> usize {
        self.peers.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::CreateErrorKind;
    use iceoryx2::port::publisher::PublisherCreateError;

    fn failure(kind: CreateErrorKind) -> CreateError {
        CreateError {
            node: "agent-2".into(),
            service: Some("swarm/r/agent/2/command".into()),
            kind,
        }
    }

    fn role_taken() -> CreateError {
        failure(CreateErrorKind::Publisher(
            PublisherCreateError::ExceedsMaxSupportedPublishers,
        ))
    }

    #[test]
    fn a_role_freed_during_the_wait_is_taken() {
        let (mut attempts, mut cleanups) = (0, 0);
        let got = retry_while_role_taken(
            Duration::from_secs(5),
            || {
                attempts += 1;
                if attempts < 3 {
                    Err(role_taken())
                } else {
                    Ok(attempts)
                }
            },
            || cleanups += 1,
        );
        assert_eq!(got.unwrap(), 3);
        assert_eq!(
            cleanups, 2,
            "dead nodes are cleaned before each new attempt"
        );
    }

    #[test]
    fn a_role_still_taken_after_the_wait_fails_with_that_reason() {
        let wait = Duration::from_millis(200);
        let start = Instant::now();
        let got = retry_while_role_taken(wait, || Err::<(), _>(role_taken()), || {});
        assert!(got.unwrap_err().is_role_taken());
        assert!(start.elapsed() >= wait);
    }

    #[test]
    fn other_failures_are_not_retried() {
        let mut attempts = 0;
        let got = retry_while_role_taken(
            Duration::from_secs(5),
            || {
                attempts += 1;
                Err::<(), _>(failure(CreateErrorKind::Invalid(
                    "agent 9 is not listed".into(),
                )))
            },
            || {},
        );
        assert!(!got.unwrap_err().is_role_taken());
        assert_eq!(attempts, 1);
    }
}
