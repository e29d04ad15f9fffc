//! What the launcher knows of the world and has asked it, and how it
//! acts on the world's messages.

use super::*;

/// How long a ticking world may go without progress beyond its own
/// deadlines: it waits up to `hang_timeout` for an answer before judging
/// the agent hung, then up to 20 s for the kill (world/process).
pub(super) const WORLD_STALL_GRACE: Duration = Duration::from_secs(30);

/// What the launcher knows of the world, from its channel.
pub(super) struct WorldSeen {
    /// Every process is up and the world ticks ([`FromWorld::Ready`]).
    pub(super) ticking: bool,
    /// When it said so first.
    pub(super) ready_at: Option<Instant>,
    /// Its last [`FromWorld::Status`].
    pub(super) status: Option<LiveStatus>,
    /// When it last showed progress (ready, or a status after a tick): the
    /// world sends its status 5 times a second, so a world silent for
    /// longer than any wait of its own has stopped (stopped by a signal,
    /// deadlocked, starved).
    pub(super) progressed_at: Instant,
    pub(super) stall_limit: Duration,
    pub(super) view_url: Option<String>,
    /// Its channel has ended (the world exited or died).
    pub(super) closed: bool,
    /// The run's results ([`FromWorld::Summary`]), sent before it exits.
    pub(super) summary: Option<Box<Summary>>,
}

impl WorldSeen {
    pub(super) fn new(scenario: &Scenario) -> Self {
        Self {
            ticking: false,
            ready_at: None,
            status: None,
            progressed_at: Instant::now(),
            stall_limit: WORLD_STALL_GRACE
                + Duration::from_secs_f64(2.0 * scenario.supervision.hang_timeout),
            view_url: None,
            closed: false,
            summary: None,
        }
    }

    /// True once a ticking world has made no progress for `stall_limit`.
    pub(super) fn stalled(&self, now: Instant) -> bool {
        self.ticking && now.duration_since(self.progressed_at) > self.stall_limit
    }

    /// "after tick K", or `otherwise` before its first status.
    pub(super) fn last_tick(&self, otherwise: &str) -> String {
        self.status
            .as_ref()
            .map_or(otherwise.to_string(), |l| format!("after tick {}", l.tick))
    }
}

/// A `swarm ctl` request waiting for the world's answer.
pub(super) struct PendingCtl {
    pub(super) stream: crate::ctl::Responder,
    pub(super) seq: u64,
    pub(super) deadline: Instant,
}

/// What the launcher has asked the world and waits to hear about.
#[derive(Default)]
pub(super) struct Asked {
    pub(super) ctl: Vec<PendingCtl>,
    /// The supervisor's restarts, by command seq.
    pub(super) restarts: Vec<(u64, Target)>,
    pub(super) next_seq: u64,
}

impl Asked {
    pub(super) fn send(
        &mut self,
        to_world: &Outbox<ToWorld>,
        command: WorldCommand,
    ) -> Result<u64, ChannelError> {
        self.next_seq += 1;
        let seq = self.next_seq;
        to_world.send(ToWorld::Command { seq, command })?;
        Ok(seq)
    }

    /// The world's answer to command `seq`.
    pub(super) fn answered(&mut self, seq: u64, result: Result<String, String>) {
        if let Some(k) = self.ctl.iter().position(|p| p.seq == seq) {
            let p = self.ctl.swap_remove(k);
            let reply = match result {
                Ok(m) => Reply::ok(m),
                Err(m) => Reply::error(m),
            };
            crate::ctl::answer(p.stream, &reply);
        } else if let Some(k) = self.restarts.iter().position(|(s, _)| *s == seq) {
            let (_, t) = self.restarts.swap_remove(k);
            if let Err(e) = result {
                tracing::warn!("supervised restart of {t} failed: {e}");
            }
        }
    }

    /// Answers every `swarm ctl` request still waiting with `why`.
    pub(super) fn fail_all(&mut self, why: &str) {
        for p in self.ctl.drain(..) {
            crate::ctl::answer(p.stream, &Reply::error(why));
        }
    }

    /// Answers the `swarm ctl` requests the world did not answer in time.
    pub(super) fn expire(&mut self, now: Instant) {
        let (late, waiting) = std::mem::take(&mut self.ctl)
            .into_iter()
            .partition(|p| now > p.deadline);
        self.ctl = waiting;
        for p in late {
            crate::ctl::answer(p.stream, &Reply::error("the world did not answer in time"));
        }
    }
}

/// Everything the world's messages act on.
pub(super) struct Launcher<'a> {
    pub(super) scenario: &'a Scenario,
    pub(super) options: &'a RunOptions,
    pub(super) to_world: Outbox<ToWorld>,
    pub(super) world: WorldSeen,
    pub(super) asked: Asked,
    pub(super) progress: crate::progress::Progress,
}

impl Launcher<'_> {
    pub(super) fn on_world(
        &mut self,
        message: Result<FromWorld, ChannelError>,
        swarm: &mut Swarm,
        cleaner: &mut Cleaner,
    ) {
        let now = Instant::now();
        match message {
            Ok(FromWorld::Ready) => {
                self.world.ticking = true;
                self.world.ready_at.get_or_insert(now);
                self.world.progressed_at = now;
            }
            Ok(FromWorld::ViewUrl(url)) => {
                if let Some(addr) = self.options.view {
                    eprintln!("live view: {}", crate::cli::view_announcement(&url, addr));
                }
                self.world.view_url = Some(url);
            }
            Ok(FromWorld::Status(live)) => {
                if self.options.mode == RunMode::Lockstep {
                    self.progress
                        .update(live.tick + 1, live.ticks, self.scenario.dt);
                }
                self.world.status = Some(*live);
                self.world.progressed_at = now;
            }
            Ok(FromWorld::Process { seq, request }) => {
                let result = carry_out(swarm, request, cleaner);
                if let Err(e) = &result {
                    tracing::warn!("{request} failed: {e}");
                }
                // A world that is gone needs no answer.
                let _ = self.to_world.send(ToWorld::Carried { seq, result });
            }
            Ok(FromWorld::Done { seq, result }) => self.asked.answered(seq, result),
            Ok(FromWorld::Summary(summary)) => self.world.summary = Some(summary),
            Err(e) if !e.is_fatal() => tracing::warn!("from the world: {e}"),
            Err(e) => {
                tracing::debug!("the world's channel ended: {e}");
                self.world.closed = true;
            }
        }
    }

    /// The realtime status line, once a second, from the world's status.
    pub(super) fn show_status_line(&self) {
        if let Some(l) = &self.world.status {
            eprint!(
                "\r\x1b[2K  tick {}/{} ({:.1}x real time), deadline misses {}",
                l.tick + 1,
                l.ticks,
                l.speed_x_realtime,
                l.deadline_misses
            );
            transport::logging::PROGRESS_LINE_SHOWN.store(true, Ordering::Relaxed);
        }
    }
}
