//! Following the world's tick, and answering it with `done`.
//!
//! The `tick` event wakes the process, the `clock` sample says which tick it
//! is (see [`crate::wire::WireClock`]). The world publishes the clock sample
//! *before* it notifies, so a woken waiter always finds the sample. The
//! reverse can happen: the waiter reads a sample whose notification has not
//! arrived yet. That notification would wake the next wait for nothing, so
//! each wait first consumes pending notifications without blocking (one
//! cheap syscall) and only then reads the clock; a stale wake-up that still
//! slips through finds no sample and waits again. Net effect: one blocking
//! wake-up per tick.
//!
//! Start-up in any order: a `done` ("ready") sent before the world's
//! listener exists is lost. So the world, once its listener exists, sends
//! [`HELLO_EVENT`] on `tick`, and every waiter that sees it sends its `done`
//! again. Either the waiter's listener existed when the world said hello (it
//! answers), or it was created later, and then its own first `done` comes
//! after the world's listener was created (it arrives).
//!
//! After a tick, `done` is an answer: it is counted in the run's
//! [`AnswerCount`], and only the answer that completes the tick notifies,
//! so the world is woken once per tick (see `answers.rs`).

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::answers::{AnswerCount, Answerer, Counted};
use crate::error::{
    CreateError, CreateErrorKind, ReceiveError, ReceiveErrorKind, SendError, SendErrorKind,
};
use crate::messages::{Done, HELLO_EVENT, STOP_EVENT, Wake};
use crate::names;
use crate::run::RunId;
use crate::services::{Ctx, Ipc, PortService};
use crate::wire::{WIRE_VERSION, WireClock};

/// [`TickWaiter::unanswered`] when there is nothing to answer.
const NO_TICK: u64 = u64::MAX;

pub(crate) struct TickWaiter<S: PortService = Ipc> {
    listener: Listener<S>,
    clock: Subscriber<S, WireClock, ()>,
    done: Notifier<S>,
    done_id: Done,
    answerer: Answerer,
    run: RunId,
    /// Opened on the first answer: the world creates it, and processes
    /// start in any order.
    answers: OnceLock<AnswerCount>,
    /// The tick the last wait returned and nobody answered yet, or [`NO_TICK`].
    unanswered: AtomicU64,
    node_name: String,
    tick_name: String,
    clock_name: String,
    done_name: String,
}

impl<S: PortService> TickWaiter<S> {
    /// Creates the tick listener *before* the done notifier, which the
    /// hello handshake above relies on.
    pub fn new(ctx: &Ctx<S>, done_id: Done, answerer: Answerer) -> Result<Self, CreateError> {
        let tick_name = names::tick(&ctx.run);
        let clock_name = names::clock(&ctx.run);
        let done_name = names::done(&ctx.run);
        let clock = ctx
            .clock()?
            .subscriber_builder()
            .create()
            .map_err(|e| ctx.err(&clock_name, CreateErrorKind::Subscriber(e)))?;
        let listener = ctx.listener(&ctx.tick()?, &tick_name)?;
        let done = ctx.notifier(&ctx.done()?, &done_name)?;
        Ok(Self {
            listener,
            clock,
            done,
            done_id,
            answerer,
            run: ctx.run.clone(),
            answers: OnceLock::new(),
            unanswered: AtomicU64::new(NO_TICK),
            node_name: ctx.node_name.clone(),
            tick_name,
            clock_name,
            done_name,
        })
    }

    /// "Ready" before the first tick; after a tick, the answer to it, which
    /// notifies only if it completes the tick. An agent without the answer
    /// count (unusable) notifies every answer, as a plain `done`: its
    /// command sample says which tick it answered. The localizer's answer
    /// is in the count only, so without it the answer is an error.
    pub fn notify_done(&self) -> Result<(), SendError> {
        let tick = self.unanswered.swap(NO_TICK, Ordering::Relaxed);
        if tick != NO_TICK {
            match self.answer_count() {
                Some(answers) if answers.answer(tick, self.answerer) != Counted::Last => {
                    return Ok(());
                }
                None if self.answerer == Answerer::Localizer => {
                    return Err(SendError {
                        node: self.node_name.clone(),
                        service: self.done_name.clone(),
                        kind: SendErrorKind::NoAnswerCount,
                    });
                }
                _ => {}
            }
        }
        self.notify_ready()
    }

    fn answer_count(&self) -> Option<&AnswerCount> {
        if let Some(a) = self.answers.get() {
            return Some(a);
        }
        let opened = AnswerCount::open::<S>(&self.run)?;
        Some(self.answers.get_or_init(|| opened))
    }

    fn notify_ready(&self) -> Result<(), SendError> {
        self.done
            .notify_with_custom_event_id(EventId::new(self.done_id.event_id()))
            .map_err(|e| SendError {
                node: self.node_name.clone(),
                service: self.done_name.clone(),
                kind: SendErrorKind::Notify(e),
            })?;
        Ok(())
    }

    fn recv_err(&self, service: &str, kind: ReceiveErrorKind) -> ReceiveError {
        ReceiveError {
            node: self.node_name.clone(),
            service: service.to_string(),
            kind,
        }
    }

    pub fn wait(&self, timeout: Duration, dropped: &AtomicU64) -> Result<Wake, ReceiveError> {
        let deadline = Instant::now() + timeout;
        let mut stop = false;
        let mut first = true;
        loop {
            let mut hello = false;
            let on_event = |e: EventActivation| match e.id.as_value() {
                STOP_EVENT => stop = true,
                HELLO_EVENT => hello = true,
                _ => {}
            };
            let waited = if first {
                self.listener.try_wait(on_event)
            } else {
                wait_at_most(
                    &self.listener,
                    on_event,
                    deadline.saturating_duration_since(Instant::now()),
                )
            };
            match waited {
                Ok(_) => {}
                // A signal for the process (SIGTERM, SIGINT): let the caller
                // look at its own flag.
                Err(ListenerWaitError::InterruptSignal) => return Ok(Wake::Timeout),
                Err(e) => return Err(self.recv_err(&self.tick_name, ReceiveErrorKind::Wait(e))),
            }
            first = false;
            if hello {
                // Best effort: a failed re-announcement shows up as the
                // world's start-up timeout, which names the missing process.
                let _ = self.notify_ready();
            }

            let mut newest = None;
            loop {
                match self.clock.receive() {
                    Ok(Some(s)) => {
                        let c = *s.payload();
                        if c.version != WIRE_VERSION {
                            dropped.fetch_add(1, Ordering::Relaxed);
                        } else if c.stop != 0 {
                            stop = true;
                        } else {
                            newest = Some(newest.map_or(c.tick, |t: u64| t.max(c.tick)));
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        return Err(self.recv_err(&self.clock_name, ReceiveErrorKind::Receive(e)));
                    }
                }
            }
            if stop {
                return Ok(Wake::Stop);
            }
            if let Some(t) = newest {
                self.unanswered.store(t, Ordering::Relaxed);
                return Ok(Wake::Tick(t));
            }
            if Instant::now() >= deadline {
                return Ok(Wake::Timeout);
            }
        }
    }
}

/// `timed_wait` for at most `left`, or a `try_wait` when almost nothing is
/// left: iceoryx2 0.10's socket-based event waits with a receive timeout,
/// and a timeout that rounds to zero means "block for ever" to the kernel.
pub(crate) fn wait_at_most<S: PortService, F: FnMut(EventActivation)>(
    listener: &Listener<S>,
    on_event: F,
    left: Duration,
) -> Result<u64, ListenerWaitError> {
    if left < Duration::from_millis(1) {
        listener.try_wait(on_event)
    } else {
        listener.timed_wait(on_event, left)
    }
}
