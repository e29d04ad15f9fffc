//! The world's ports: it publishes sensors, frames and the clock, wakes
//! everyone with `tick`, waits for `done`, and drains every agent's commands
//! (and, to record what each agent was given, the localizer's fixes).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use swarm_common::linkfault::LiveLinks;
use swarm_common::{AgentId, Fix, SensorPacket};

use crate::answers::AnswerCount;
use crate::error::{
    CreateError, CreateErrorKind, ReceiveError, ReceiveErrorKind, SendError, SendErrorKind,
};
use crate::messages::{CommandReport, Done, HELLO_EVENT, ModeControl, STOP_EVENT, TICK_EVENT};
use crate::names;
use crate::services::{CommandService, Ctx, Ipc, PortService, Provenance, sensors_preallocation};
use crate::wire::{
    CommandHeader, FrameWireHeader, SensorsHeader, WIRE_VERSION, WireClock, WireFix, WirePeerRow,
    WireSensor,
};

struct CommandPort<S: PortService> {
    agent: AgentId,
    name: String,
    service: CommandService<S>,
    subscriber: Subscriber<S, [WirePeerRow], CommandHeader>,
    provenance: Provenance,
}

/// The world's end of every service. Create it, then announce nothing: the
/// world is the one who waits for the others' `done` ("ready") at start-up.
///
/// `S` is the iceoryx2 service variant: [`Ipc`] between processes,
/// [`crate::services::Local`] for threads of one process.
pub struct WorldPorts<S: PortService = Ipc> {
    ctx: Ctx<S>,
    width: u32,
    height: u32,
    sensors: Publisher<S, [WireSensor], SensorsHeader>,
    frame: Publisher<S, [u8], FrameWireHeader>,
    frame_ready: Notifier<S>,
    clock: Publisher<S, WireClock, ()>,
    tick: Notifier<S>,
    done: Listener<S>,
    /// The localizer's fixes, as the agents get them (for the recording).
    fix: Subscriber<S, WireFix, ()>,
    answers: AnswerCount,
    commands: Vec<CommandPort<S>>,
    last_tick: AtomicU64,
    dropped: AtomicU64,
    wakeups: AtomicU64,
}

impl WorldPorts {
    /// Creates the node `world` and its ports. `ids` is the scenario's agent
    /// list (its order is the order of sensor packets and trust rows).
    pub fn create(
        run: &crate::RunId,
        ids: &[AgentId],
        frame_width: u32,
        frame_height: u32,
    ) -> Result<Self, CreateError> {
        Self::create_with_service(run, ids, frame_width, frame_height)
    }
}

impl<S: PortService> WorldPorts<S> {
    /// [`WorldPorts::create`] over the service variant `S`.
    pub fn create_with_service(
        run: &crate::RunId,
        ids: &[AgentId],
        frame_width: u32,
        frame_height: u32,
    ) -> Result<Self, CreateError> {
        let ctx = Ctx::new(run, names::WORLD_NODE.to_string(), ids)?;
        let pixels = frame_width as usize * frame_height as usize;
        if pixels == 0 {
            return Err(ctx.invalid(format!(
                "frame size {frame_width}x{frame_height} has no pixels"
            )));
        }
        let sensors = ctx.slice_publisher(
            &ctx.sensors()?,
            &names::sensors(run),
            ctx.n(),
            sensors_preallocation(),
        )?;
        let frame = ctx.slice_publisher(&ctx.frame()?, &names::frame(run), pixels, None)?;
        let frame_ready = ctx.notifier(&ctx.frame_ready()?, &names::frame_ready(run))?;
        let clock = ctx.plain_publisher(&ctx.clock()?, &names::clock(run))?;
        let tick = ctx.notifier(&ctx.tick()?, &names::tick(run))?;
        let done = ctx.listener(&ctx.done()?, &names::done(run))?;
        let fix = ctx
            .fix()?
            .subscriber_builder()
            .create()
            .map_err(|e| ctx.err(&names::fix(run), CreateErrorKind::Subscriber(e)))?;
        // Before the hello: whoever answers a tick finds the count.
        let answers = AnswerCount::create::<S>(run).map_err(|m| CreateError {
            node: ctx.node_name.clone(),
            service: None,
            kind: CreateErrorKind::AnswerCount(m),
        })?;
        // Processes that announced "ready" before this listener existed
        // announce it again when they see the hello (see `tick.rs`).
        tick.notify_with_custom_event_id(EventId::new(HELLO_EVENT))
            .map_err(|e| CreateError {
                node: ctx.node_name.clone(),
                service: Some(names::tick(run)),
                kind: CreateErrorKind::Hello(e),
            })?;
        let mut commands = Vec::with_capacity(ids.len());
        for &agent in ids {
            let name = names::command(run, agent);
            let service = ctx.command(agent)?;
            let subscriber = service
                .subscriber_builder()
                .create()
                .map_err(|e| ctx.err(&name, CreateErrorKind::Subscriber(e)))?;
            commands.push(CommandPort {
                agent,
                name,
                service,
                subscriber,
                provenance: Provenance::default(),
            });
        }
        Ok(Self {
            ctx,
            width: frame_width,
            height: frame_height,
            sensors,
            frame,
            frame_ready,
            clock,
            tick,
            done,
            fix,
            answers,
            commands,
            last_tick: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            wakeups: AtomicU64::new(0),
        })
    }

    fn send_err(&self, service: String, kind: SendErrorKind) -> SendError {
        SendError {
            node: self.ctx.node_name.clone(),
            service,
            kind,
        }
    }

    /// Publishes every robot's sensor packet for `tick`, in scenario order
    /// (`packets[i].robot` must be `ids[i]`).
    /// `controls[i]` goes to agent i with its packet, `live_links` to all.
    pub fn publish_sensors(
        &self,
        tick: u64,
        packets: &[SensorPacket],
        controls: &[ModeControl],
        live_links: &LiveLinks,
    ) -> Result<(), SendError> {
        let name = || names::sensors(&self.ctx.run);
        let n = self.ctx.n();
        if packets.len() != n
            || controls.len() != n
            || packets
                .iter()
                .zip(&self.ctx.ids)
                .any(|(p, &id)| p.robot != id)
        {
            return Err(self.send_err(
                name(),
                SendErrorKind::Invalid(format!(
                    "expected {n} packets for robots {:?} in that order, got robots {:?}",
                    self.ctx.ids,
                    packets.iter().map(|p| p.robot).collect::<Vec<_>>()
                )),
            ));
        }
        // A restarted agent's subscriber may be new (issue #1641).
        self.sensors
            .update_connections()
            .map_err(|e| self.send_err(name(), SendErrorKind::Connection(e)))?;
        let mut sample = self
            .sensors
            .loan_slice_uninit(n)
            .map_err(|e| self.send_err(name(), SendErrorKind::Loan(e)))?;
        *sample.user_header_mut() = SensorsHeader::new(n, tick, live_links);
        let sample = sample.write_from_fn(|i| WireSensor {
            mode_control: controls[i].to_wire(),
            ..WireSensor::from(&packets[i])
        });
        sample
            .send()
            .map_err(|e| self.send_err(name(), SendErrorKind::Send(e)))?;
        Ok(())
    }

    /// Loans `width * height` bytes in shared memory, lets `render` draw the
    /// frame into them in place, and sends them: the pixels are never copied
    /// or serialised. The buffer is zeroed first, because handing out
    /// uninitialised memory as `&mut [u8]` would be undefined behaviour.
    /// Then wakes the localizer (`frame-ready`): the frame of a tick is
    /// published after the tick is announced, while the agents step.
    pub fn publish_frame(
        &self,
        tick: u64,
        lit_robot: AgentId,
        render: impl FnOnce(&mut [u8]),
    ) -> Result<(), SendError> {
        let name = || names::frame(&self.ctx.run);
        self.frame
            .update_connections()
            .map_err(|e| self.send_err(name(), SendErrorKind::Connection(e)))?;
        let len = self.width as usize * self.height as usize;
        let mut sample = self
            .frame
            .loan_slice(len)
            .map_err(|e| self.send_err(name(), SendErrorKind::Loan(e)))?;
        *sample.user_header_mut() = FrameWireHeader {
            version: WIRE_VERSION,
            lit_robot,
            tick,
            width: self.width,
            height: self.height,
        };
        render(sample.payload_mut());
        sample
            .send()
            .map_err(|e| self.send_err(name(), SendErrorKind::Send(e)))?;
        self.frame_ready.notify().map_err(|e| {
            self.send_err(names::frame_ready(&self.ctx.run), SendErrorKind::Notify(e))
        })?;
        Ok(())
    }

    fn publish_clock(&self, c: WireClock) -> Result<(), SendError> {
        let name = || names::clock(&self.ctx.run);
        self.clock
            .update_connections()
            .map_err(|e| self.send_err(name(), SendErrorKind::Connection(e)))?;
        self.clock
            .send_copy(c)
            .map_err(|e| self.send_err(name(), SendErrorKind::Send(e)))?;
        Ok(())
    }

    fn notify(&self, id: usize) -> Result<(), SendError> {
        self.tick
            .notify_with_custom_event_id(EventId::new(id))
            .map_err(|e| self.send_err(names::tick(&self.ctx.run), SendErrorKind::Notify(e)))?;
        Ok(())
    }

    /// Announces `tick`: publishes it on `clock`, then wakes every agent and
    /// the localizer. Every answer to it notifies `done`; see
    /// [`Self::notify_tick_awaiting`] for one wake-up per tick.
    pub fn notify_tick(&self, tick: u64) -> Result<(), SendError> {
        self.notify_tick_awaiting(tick, false, 0)
    }

    /// Announces `tick` as [`Self::notify_tick`] does, expecting answers
    /// from the localizer (if `localizer`) and `agents` agents: only the
    /// answer that completes the tick notifies `done` (answers beyond those
    /// expected notify too). Which agents answered is still the command
    /// samples' to say; whether the localizer did, [`Self::localizer_answered`].
    pub fn notify_tick_awaiting(
        &self,
        tick: u64,
        localizer: bool,
        agents: usize,
    ) -> Result<(), SendError> {
        self.answers.expect(tick, localizer, agents);
        self.publish_clock(WireClock {
            version: WIRE_VERSION,
            stop: 0,
            tick,
        })?;
        self.last_tick.store(tick, Ordering::Relaxed);
        self.notify(TICK_EVENT)
    }

    /// Drains the fix service: every valid fix the localizer published
    /// since the last call (for any robot), oldest first. In lockstep,
    /// called as a tick starts, these are the fixes the agents take at it.
    pub fn fixes(&self) -> Result<Vec<Fix>, ReceiveError> {
        self.ctx.drain_fixes(&self.fix, &self.dropped, |_| true)
    }

    /// Whether the localizer has answered `tick` announced with
    /// [`Self::notify_tick_awaiting`] (true if it was not expected).
    pub fn localizer_answered(&self, tick: u64) -> bool {
        self.answers.localizer_answered(tick)
    }

    /// How many times a `wait_done` was woken by notifications.
    pub fn wakeups(&self) -> u64 {
        self.wakeups.load(Ordering::Relaxed)
    }

    /// Tells everyone the run is over (their `wait_tick` returns
    /// [`crate::Wake::Stop`]).
    pub fn notify_stop(&self) -> Result<(), SendError> {
        self.publish_clock(WireClock {
            version: WIRE_VERSION,
            stop: 1,
            tick: self.last_tick.load(Ordering::Relaxed),
        })?;
        self.notify(STOP_EVENT)
    }

    /// Blocks until at least one `done` notification arrives or `timeout`
    /// passes; returns who sent them, sorted and without repeats. Empty on
    /// timeout, and when a
    /// signal interrupts the wait. A `done` carries no tick: it is a
    /// wake-up, the command sample says which tick an agent answered.
    pub fn wait_done(&self, timeout: Duration) -> Result<Vec<Done>, ReceiveError> {
        let deadline = Instant::now() + timeout;
        let mut ids = Vec::new();
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match crate::tick::wait_at_most(
                &self.done,
                |e| ids.push(Done::from_event_id(e.id.as_value())),
                left,
            ) {
                Ok(_) if !ids.is_empty() => {
                    self.wakeups.fetch_add(1, Ordering::Relaxed);
                }
                Ok(_) => {}
                Err(ListenerWaitError::InterruptSignal) => break,
                Err(e) => {
                    return Err(ReceiveError {
                        node: self.ctx.node_name.clone(),
                        service: names::done(&self.ctx.run),
                        kind: ReceiveErrorKind::Wait(e),
                    });
                }
            }
            if !ids.is_empty() || Instant::now() >= deadline {
                break;
            }
        }
        ids.sort_unstable();
        ids.dedup();
        Ok(ids)
    }

    /// Drains every agent's command service and appends what arrived to
    /// `out`, in scenario order of the agents (oldest sample first per
    /// agent). Samples that do not decode (wrong version, a trust row of the
    /// wrong length) are dropped and counted ([`Self::dropped`]); samples
    /// from a port that is not the agent's own come out with
    /// `authentic = false`.
    pub fn receive_commands(&self, out: &mut Vec<CommandReport>) -> Result<(), ReceiveError> {
        for port in &self.commands {
            loop {
                let sample = match port.subscriber.receive() {
                    Ok(Some(s)) => s,
                    Ok(None) => break,
                    Err(e) => {
                        return Err(ReceiveError {
                            node: self.ctx.node_name.clone(),
                            service: port.name.clone(),
                            kind: ReceiveErrorKind::Receive(e),
                        });
                    }
                };
                let h = sample.user_header();
                match h.decode(sample.payload(), &self.ctx.ids) {
                    Ok((command, telemetry)) => {
                        let sender = port.provenance.agent_of(&port.service, sample.origin());
                        out.push(CommandReport {
                            agent: port.agent,
                            tick: h.tick,
                            command,
                            telemetry,
                            authentic: sender == Some(port.agent) && h.agent == port.agent,
                        });
                    }
                    Err(_) => {
                        self.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }
        Ok(())
    }

    /// Received samples dropped because they did not decode.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    pub fn ids(&self) -> &[AgentId] {
        &self.ctx.ids
    }
}
