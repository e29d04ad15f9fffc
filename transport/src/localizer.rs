//! The camera-localizer's ports: it reads frames in place, publishes one fix
//! (or "no fix") per frame, and follows the world's tick.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use swarm_common::{AgentId, Fix, FrameHeader};

use crate::answers::Answerer;
use crate::error::{
    CreateError, CreateErrorKind, ReceiveError, ReceiveErrorKind, SendError, SendErrorKind,
};
use crate::messages::{Done, Wake};
use crate::names;
use crate::services::{Ctx, Ipc, PortService};
use crate::tick::TickWaiter;
use crate::wire::{FrameWireHeader, WireFix, decode_frame};

/// The camera-localizer's end of every service it uses. Announce readiness
/// with [`Self::notify_done`] after `create`.
/// `S` as for [`crate::WorldPorts`].
pub struct LocalizerPorts<S: PortService = Ipc> {
    ctx: Ctx<S>,
    width: u32,
    height: u32,
    tick: TickWaiter<S>,
    frame: Subscriber<S, [u8], FrameWireHeader>,
    frame_ready: Listener<S>,
    fix: Publisher<S, WireFix, ()>,
    dropped: AtomicU64,
}

impl LocalizerPorts {
    /// Creates the node `camera-localizer` and its ports. Frames whose size
    /// is not `frame_width` x `frame_height` are dropped and counted.
    pub fn create(
        run: &crate::RunId,
        ids: &[AgentId],
        frame_width: u32,
        frame_height: u32,
    ) -> Result<Self, CreateError> {
        Self::create_with_service(run, ids, frame_width, frame_height)
    }

    /// [`LocalizerPorts::create`], trying again for up to `wait` while the
    /// fix publisher's single slot is taken: a restarted localizer can start
    /// before its dead predecessor's node is cleaned up (dead nodes are
    /// cleaned between attempts; a live holder keeps the slot).
    pub fn create_waiting_for_role(
        run: &crate::RunId,
        ids: &[AgentId],
        frame_width: u32,
        frame_height: u32,
        wait: std::time::Duration,
    ) -> Result<Self, CreateError> {
        crate::agent::take_role(run, wait, || {
            Self::create(run, ids, frame_width, frame_height)
        })
    }
}

impl<S: PortService> LocalizerPorts<S> {
    /// [`LocalizerPorts::create`] over the service variant `S`.
    pub fn create_with_service(
        run: &crate::RunId,
        ids: &[AgentId],
        frame_width: u32,
        frame_height: u32,
    ) -> Result<Self, CreateError> {
        let ctx = Ctx::new(run, names::LOCALIZER_NODE.to_string(), ids)?;
        if frame_width as usize * frame_height as usize == 0 {
            return Err(ctx.invalid(format!(
                "frame size {frame_width}x{frame_height} has no pixels"
            )));
        }
        let tick = TickWaiter::new(&ctx, Done::Localizer, Answerer::Localizer)?;
        let frame = ctx
            .frame()?
            .subscriber_builder()
            .create()
            .map_err(|e| ctx.err(&names::frame(run), CreateErrorKind::Subscriber(e)))?;
        let frame_ready = ctx.listener(&ctx.frame_ready()?, &names::frame_ready(run))?;
        let fix = ctx.plain_publisher(&ctx.fix()?, &names::fix(run))?;
        Ok(Self {
            ctx,
            width: frame_width,
            height: frame_height,
            tick,
            frame,
            frame_ready,
            fix,
            dropped: AtomicU64::new(0),
        })
    }

    /// See [`crate::AgentPorts::wait_tick`].
    pub fn wait_tick(&self, timeout: Duration) -> Result<Wake, ReceiveError> {
        self.tick.wait(timeout, &self.dropped)
    }

    /// Waits up to `timeout` for the world's word that a frame is in (the
    /// world publishes a tick's frame after announcing the tick); then
    /// [`Self::with_frame`] finds it. False if no word came.
    pub fn wait_frame(&self, timeout: Duration) -> Result<bool, ReceiveError> {
        let mut woken = false;
        match crate::tick::wait_at_most(&self.frame_ready, |_| woken = true, timeout) {
            // A signal for the process: the caller looks at its own flag.
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(woken),
            Err(e) => Err(ReceiveError {
                node: self.ctx.node_name.clone(),
                service: names::frame_ready(&self.ctx.run),
                kind: ReceiveErrorKind::Wait(e),
            }),
        }
    }

    /// Takes the newest frame (older unread ones are released) and hands its
    /// header and pixels to `f` while they are still in shared memory: no
    /// copy. `None` if no frame arrived since the last call.
    pub fn with_frame<R>(
        &self,
        f: impl FnOnce(&FrameHeader, &[u8]) -> R,
    ) -> Result<Option<R>, ReceiveError> {
        let mut newest = None;
        loop {
            match self.frame.receive() {
                // Replacing `newest` releases the older sample (two are
                // borrowed for a moment, the service allows two).
                Ok(Some(s)) => newest = Some(s),
                Ok(None) => break,
                Err(e) => {
                    return Err(ReceiveError {
                        node: self.ctx.node_name.clone(),
                        service: names::frame(&self.ctx.run),
                        kind: ReceiveErrorKind::Receive(e),
                    });
                }
            }
        }
        let Some(sample) = newest else {
            return Ok(None);
        };
        match decode_frame(sample.user_header(), sample.payload()) {
            Ok(h) if h.width == self.width && h.height == self.height => {
                Ok(Some(f(&h, sample.payload())))
            }
            _ => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                Ok(None)
            }
        }
    }

    /// Publishes the answer for frame `tick`, in which `robot`'s LED was lit:
    /// its position, or "no fix" for `None`. `tick` and `robot` are what the
    /// agents see; `fix.tick` and `fix.robot` are not read.
    pub fn publish_fix(
        &self,
        tick: u64,
        robot: AgentId,
        fix: Option<Fix>,
    ) -> Result<(), SendError> {
        let err = |kind| SendError {
            node: self.ctx.node_name.clone(),
            service: names::fix(&self.ctx.run),
            kind,
        };
        // A restarted agent's subscriber may be new (issue #1641).
        self.fix
            .update_connections()
            .map_err(|e| err(SendErrorKind::Connection(e)))?;
        self.fix
            .send_copy(WireFix::new(tick, robot, fix.as_ref()))
            .map_err(|e| err(SendErrorKind::Send(e)))?;
        Ok(())
    }

    /// Tells the world the localizer is done with the current frame (or,
    /// right after `create`, that it is ready).
    pub fn notify_done(&self) -> Result<(), SendError> {
        self.tick.notify_done()
    }

    /// Received samples dropped because they did not decode.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}
