//! One agent between its transport and [`Agent::step`], written once for
//! `swarm sim` and the agent process: what arrived is kept until its tick
//! (DESIGN.md "Timing": at tick k the fix of frame k − 1 and the messages
//! sent at k − 1 are read, in sender-id order), late ones are dropped, and
//! the checkpoint falls due on the agent's own ticks ([`checkpoint_due`]).
//!
//! Link faults (`[links]`) are applied here, on the receiving side, as the
//! messages of a tick are taken: the one place both drivers share. A
//! delayed message is held and handed to the agent at its later tick.
//!
//! Pure: the driver delivers what it received and asks for a step.
//! Whether a state was solicited is the agent's own business ([`Agent::step`]).

use crate::checkpoint::{Checkpoint, checkpoint_due};
use crate::linkfault::{Fate, LinkModel, MessageKind};
use crate::node::{Agent, AgentInput, AgentOutput};
use swarm_common::linkfault::LinkOverride;
use swarm_common::snapshot::AgentSnapshot;
use swarm_common::{AgentId, Fix, PeerState, Request, SensorPacket};

/// Ticks ahead of the one being stepped that a message may claim and still
/// be kept: a peer one tick ahead is normal (it has stepped k and this
/// agent not yet), and in realtime a lagging agent may see a peer two ahead.
const TICKS_AHEAD: u64 = 2;

/// What one step produced.
#[derive(Clone, Debug)]
pub struct Stepped {
    pub output: AgentOutput,
    /// What the agent reports of itself after the step (telemetry).
    pub report: AgentSnapshot,
}

/// An [`Agent`] with its pending messages.
pub struct AgentRunner {
    agent: Agent,
    me: AgentId,
    run_id: String,
    /// Most messages of one kind kept pending: each peer sends at most one
    /// of each kind per tick, for at most `TICKS_AHEAD + 1` ticks in flight.
    max_pending: usize,
    pending_states: Vec<PeerState>,
    pending_requests: Vec<Request>,
    pending_fixes: Vec<Fix>,
    states: Vec<PeerState>,
    requests: Vec<Request>,
    last_tick: Option<u64>,
    /// Messages refused: over the pending bound, or claiming a tick too far ahead.
    refused: u64,
    /// Messages sent before the tick before the one stepped (an agent that
    /// fell behind in realtime): stale, dropped.
    stale: u64,
    /// The link faults into this agent; None on perfect links.
    links: Option<LinkModel>,
    /// Delayed messages with the tick they are released at.
    held_states: Vec<(u64, PeerState)>,
    held_requests: Vec<(u64, Request)>,
    faults: LinkCounts,
    /// A report done with, whose room the next one reuses.
    spare_report: Option<AgentSnapshot>,
}

/// What the link faults did to the messages into one agent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounts {
    pub lost: u64,
    pub delayed: u64,
    pub duplicated: u64,
    pub partitioned: u64,
}

impl AgentRunner {
    /// `run_id` goes into the checkpoints.
    pub fn new(agent: Agent, run_id: &str) -> Self {
        let config = agent.config();
        let me = config.id;
        let peers = config.agent_ids.len().saturating_sub(1).max(1);
        let links = LinkModel::new(&config.links, config.dt, config.seed, me);
        Self {
            agent,
            me,
            run_id: run_id.to_string(),
            max_pending: peers * (TICKS_AHEAD as usize + 1),
            pending_states: Vec::new(),
            pending_requests: Vec::new(),
            pending_fixes: Vec::new(),
            states: Vec::new(),
            requests: Vec::new(),
            last_tick: None,
            refused: 0,
            stale: 0,
            links,
            held_states: Vec::new(),
            held_requests: Vec::new(),
            faults: LinkCounts::default(),
            spare_report: None,
        }
    }

    /// Puts `swarm ctl`'s link overrides in force for the messages sent from
    /// `tick` on (an empty list: the scenario's links again), `tick` being
    /// the one about to be stepped.
    pub fn set_live_links(&mut self, live: &[LinkOverride], tick: u64) {
        let config = self.agent.config();
        let model = self.links.get_or_insert_with(|| {
            LinkModel::always(&config.links, config.dt, config.seed, self.me)
        });
        model.set_live(live, tick);
    }

    /// What the link faults did so far.
    pub fn link_counts(&self) -> LinkCounts {
        self.faults
    }

    pub fn agent(&self) -> &Agent {
        &self.agent
    }

    pub fn agent_mut(&mut self) -> &mut Agent {
        &mut self.agent
    }

    /// The last tick stepped.
    pub fn last_tick(&self) -> Option<u64> {
        self.last_tick
    }

    /// Messages refused so far (also counted as `rejected_invalid` in the report).
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// Messages waiting for their tick (states, requests, fixes).
    pub fn pending(&self) -> (usize, usize, usize) {
        (
            self.pending_states.len(),
            self.pending_requests.len(),
            self.pending_fixes.len(),
        )
    }

    /// A state that arrived for this agent.
    pub fn deliver_state(&mut self, m: PeerState) {
        if m.to == self.me && self.pending_states.len() < self.max_pending {
            self.pending_states.push(m);
        } else {
            self.refused += 1;
        }
    }

    /// A request that arrived for this agent.
    pub fn deliver_request(&mut self, r: Request) {
        if r.to == self.me && self.pending_requests.len() < self.max_pending {
            self.pending_requests.push(r);
        } else {
            self.refused += 1;
        }
    }

    /// A camera fix; fixes of other robots are ignored.
    pub fn deliver_fix(&mut self, f: Fix) {
        if f.robot != self.me {
            return;
        }
        if self.pending_fixes.len() < TICKS_AHEAD as usize + 1 {
            self.pending_fixes.push(f);
        } else {
            self.refused += 1;
        }
    }

    /// Steps the agent at `tick` with what was sent at `tick − 1`; None if
    /// `tick` is not newer than the last one stepped (already answered).
    pub fn step(&mut self, tick: u64, sensors: SensorPacket) -> Option<Stepped> {
        if self.last_tick.is_some_and(|t| tick <= t) {
            return None;
        }
        // States sent since the last step are news: an agent that fell
        // behind in realtime catches up on those of the ticks it skipped
        // (`Agent::step` places each at the tick it carries). A request is
        // only worth answering at the tick after it was sent.
        let states_from = self.last_tick.unwrap_or(tick.saturating_sub(1));
        let requests_from = tick.saturating_sub(1);
        self.last_tick = Some(tick);
        // Several fixes of frame k − 1 (a restarted localizer): the newest.
        let fix = self
            .pending_fixes
            .iter()
            .rev()
            .find(|f| Due::of(f.tick, tick.saturating_sub(1), tick) == Due::Now)
            .copied();
        self.pending_fixes
            .retain(|f| matches!(Due::of(f.tick, tick.saturating_sub(1), tick), Due::Later));
        for (refused, stale) in [
            take_for_tick(
                &mut self.pending_states,
                &mut self.states,
                states_from,
                tick,
                |m| m.tick,
            ),
            take_for_tick(
                &mut self.pending_requests,
                &mut self.requests,
                requests_from,
                tick,
                |r| r.tick,
            ),
        ] {
            self.refused += refused;
            self.stale += stale;
        }
        if let Some(model) = self.links.as_mut() {
            let counts = &mut self.faults;
            let kind = MessageKind::State;
            apply_faults(
                model,
                counts,
                kind,
                tick,
                &mut self.states,
                &mut self.held_states,
                |m| (m.from, m.tick),
            );
            let kind = MessageKind::Request;
            apply_faults(
                model,
                counts,
                kind,
                tick,
                &mut self.requests,
                &mut self.held_requests,
                |r| (r.from, r.tick),
            );
        }
        // Arrival order in shared memory is not deterministic; sender-id order is.
        self.states.sort_by_key(|m| m.from);
        self.requests.sort_by_key(|r| r.from);
        let output = self.agent.step(&AgentInput {
            tick,
            sensors,
            fix,
            states: &self.states,
            requests: &self.requests,
        });
        let mut report = self.spare_report.take().unwrap_or_default();
        self.agent.snapshot_into(tick, &mut report);
        report.counters.rejected_invalid += self.refused;
        report.counters.dropped_stale += self.stale;
        report.counters.lost += self.faults.lost;
        report.counters.delayed += self.faults.delayed;
        report.counters.duplicated += self.faults.duplicated;
        report.counters.partitioned += self.faults.partitioned;
        Some(Stepped { output, report })
    }

    /// Hands back a report done with: the next step writes into its room.
    pub fn recycle(&mut self, report: AgentSnapshot) {
        self.spare_report = Some(report);
    }

    /// The checkpoint due after the last step, if its tick is one of this
    /// agent's checkpoint ticks.
    pub fn due_checkpoint(&self) -> Option<Checkpoint> {
        let index = self.agent.config().index;
        self.last_tick
            .filter(|&t| checkpoint_due(t, index))
            .map(|t| self.agent.checkpoint(&self.run_id, t))
    }
}

/// Puts the messages of `now` (sent at `tick` − 1, arrival order) through
/// the link faults: cut and lost ones go, delayed ones (and their copies)
/// are held, and the held ones due at `tick` join, after the fresh ones in
/// the order they were held (deterministic: decided tick by tick).
fn apply_faults<T: Clone>(
    model: &mut LinkModel,
    counts: &mut LinkCounts,
    kind: MessageKind,
    tick: u64,
    now: &mut Vec<T>,
    held: &mut Vec<(u64, T)>,
    link_of: impl Fn(&T) -> (AgentId, u64),
) {
    let mut passed = Vec::with_capacity(now.len());
    for m in now.drain(..) {
        let (from, sent) = link_of(&m);
        match model.fate(from, sent, kind) {
            Fate::Partitioned => counts.partitioned += 1,
            Fate::Lost => counts.lost += 1,
            Fate::Delivered { delay, duplicated } => {
                let copies = if duplicated {
                    counts.duplicated += 1;
                    2
                } else {
                    1
                };
                if delay == 0 {
                    passed.extend(std::iter::repeat_n(m, copies));
                } else {
                    counts.delayed += 1;
                    let due = tick.saturating_add(u64::from(delay));
                    held.extend(std::iter::repeat_n((due, m), copies));
                }
            }
        }
    }
    // `<=`: a realtime agent may skip a tick; what fell due then comes now.
    let mut i = 0;
    while i < held.len() {
        if held[i].0 <= tick {
            passed.push(held.remove(i).1);
        } else {
            i += 1;
        }
    }
    *now = passed;
}

/// When a message sent at some tick is read, seen from the tick stepped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Due {
    /// Sent before the first tick read now: late.
    Late,
    /// Sent from the first tick read now (k − 1 unless the agent skipped
    /// ticks) to k − 1.
    Now,
    /// Sent at k .. k + TICKS_AHEAD: kept for its tick.
    Later,
    /// Claims a tick no peer can have reached yet.
    TooFarAhead,
}

impl Due {
    /// Seen from `tick`, reading what was sent from `from` (< `tick`) on.
    /// Written without `sent + 1`, so no tick overflows.
    fn of(sent: u64, from: u64, tick: u64) -> Self {
        if sent >= tick {
            if sent - tick <= TICKS_AHEAD {
                Due::Later
            } else {
                Due::TooFarAhead
            }
        } else if sent >= from {
            Due::Now
        } else {
            Due::Late
        }
    }
}

/// Moves the messages sent from `from` to `tick − 1` from `pending` into
/// `now` (cleared first, arrival order kept), drops older ones, keeps those
/// of the next ticks pending and removes those claiming a tick too far
/// ahead; returns how many were removed that way and how many older ones
/// were dropped.
fn take_for_tick<T>(
    pending: &mut Vec<T>,
    now: &mut Vec<T>,
    from: u64,
    tick: u64,
    sent_at: impl Fn(&T) -> u64,
) -> (u64, u64) {
    now.clear();
    let (mut refused, mut stale) = (0, 0);
    let mut kept = Vec::with_capacity(pending.len());
    for m in pending.drain(..) {
        match Due::of(sent_at(&m), from, tick) {
            Due::Now => now.push(m),
            Due::Later => kept.push(m),
            Due::Late => stale += 1,
            Due::TooFarAhead => refused += 1,
        }
    }
    *pending = kept;
    (refused, stale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::CHECKPOINT_EVERY;
    use crate::node::AgentConfig;
    use swarm_common::FixCandidate;
    use swarm_common::scenario::Scenario;

    fn runner(scenario: &Scenario, id: AgentId) -> AgentRunner {
        let config = AgentConfig::from_scenario(scenario, id).unwrap();
        AgentRunner::new(Agent::new(config), "test-run")
    }

    fn sensors(tick: u64, robot: AgentId) -> SensorPacket {
        SensorPacket {
            tick,
            robot,
            ..Default::default()
        }
    }

    fn request(from: AgentId, to: AgentId, tick: u64) -> Request {
        Request {
            from,
            to,
            tick,
            in_degree: 1,
        }
    }

    #[test]
    fn a_request_is_read_at_the_tick_after_it_was_sent() {
        let s = Scenario::grid(4, 1).unwrap();
        let mut r = runner(&s, 1);
        // A faster peer's request of tick 0 arrives before this agent's step 0.
        r.deliver_request(request(2, 1, 0));
        let at0 = r.step(0, sensors(0, 1)).unwrap();
        assert_eq!(at0.report.counters.requests_received, 0, "not read at 0");
        assert_eq!(r.pending().1, 1, "kept for tick 1");
        let at1 = r.step(1, sensors(1, 1)).unwrap();
        assert_eq!(at1.report.counters.requests_received, 1, "read at 1");
        assert_eq!(r.pending().1, 0);
        assert!(
            r.step(1, sensors(1, 1)).is_none(),
            "a tick is answered once"
        );
    }

    #[test]
    fn far_future_and_excess_messages_are_refused_and_reported() {
        let s = Scenario::grid(4, 1).unwrap();
        let mut r = runner(&s, 1);
        // Three peers, three ticks in flight: nine requests at most.
        for _ in 0..9 {
            r.deliver_request(request(2, 1, 1));
        }
        r.deliver_request(request(3, 1, 1));
        assert_eq!(r.refused(), 1, "the tenth is over the bound");
        r.deliver_request(request(2, 1, u64::MAX)); // also over the bound
        assert_eq!(r.pending().1, 9);
        let out = r.step(0, sensors(0, 1)).unwrap();
        assert_eq!(r.refused(), 2);
        assert_eq!(out.report.counters.rejected_invalid, 2);

        let mut r = runner(&s, 1);
        r.deliver_request(request(2, 1, 3)); // step 0 reads tick 0 + 2 ahead at most
        r.deliver_request(request(2, 1, 2));
        r.deliver_request(request(2, 7, 0)); // not addressed to it
        let out = r.step(0, sensors(0, 1)).unwrap();
        assert_eq!(out.report.counters.rejected_invalid, 2);
        assert_eq!(r.pending().1, 1, "tick 2 is kept");
    }

    #[test]
    fn fixes_of_other_robots_are_ignored_and_the_checkpoint_falls_due() {
        let s = Scenario::grid(3, 1).unwrap();
        let mut r = runner(&s, 1);
        let spot = FixCandidate {
            x: 0.0,
            y: 0.0,
            quality: 100.0,
        };
        let fix = |robot, tick| Fix::new(tick, robot, &[spot]).unwrap();
        r.deliver_fix(fix(2, 0));
        assert_eq!(r.pending().2, 0);
        r.deliver_fix(fix(1, 0));
        assert_eq!(r.pending().2, 1);
        r.step(0, sensors(0, 1)).unwrap();
        assert_eq!(r.due_checkpoint().map(|c| c.tick), Some(0));
        r.step(1, sensors(1, 1)).unwrap();
        assert_eq!(r.pending().2, 0, "the fix of frame 0 was taken at tick 1");
        assert!(r.due_checkpoint().is_none());
        r.step(CHECKPOINT_EVERY, sensors(CHECKPOINT_EVERY, 1))
            .unwrap();
        let cp = r.due_checkpoint().unwrap();
        assert_eq!(
            (cp.tick, cp.run_id.as_str()),
            (CHECKPOINT_EVERY, "test-run")
        );
        // Robot 3 (index 2) checkpoints two ticks earlier in each period.
        let mut third = runner(&s, 3);
        third.step(0, sensors(0, 3)).unwrap();
        assert!(third.due_checkpoint().is_none());
        third
            .step(CHECKPOINT_EVERY - 2, sensors(CHECKPOINT_EVERY - 2, 3))
            .unwrap();
        assert_eq!(
            third.due_checkpoint().map(|c| c.tick),
            Some(CHECKPOINT_EVERY - 2)
        );
        third
            .step(CHECKPOINT_EVERY, sensors(CHECKPOINT_EVERY, 3))
            .unwrap();
        assert!(third.due_checkpoint().is_none());
    }

    fn faulty_runner(links: swarm_common::linkfault::LinkFaults, id: AgentId) -> AgentRunner {
        let mut s = Scenario::grid(4, 1).unwrap();
        s.links = links;
        runner(&s, id)
    }

    #[test]
    fn live_link_overrides_cover_the_messages_sent_from_their_tick() {
        use swarm_common::linkfault::LinkOverride;
        let mut r = runner(&Scenario::grid(4, 1).unwrap(), 1);
        let counts = |s: &Stepped| (s.report.counters.requests_received, s.report.counters.lost);
        r.step(0, sensors(0, 1)).unwrap();
        r.set_live_links(
            &[LinkOverride::parse_words(&["2->1", "loss=1"]).unwrap()],
            1,
        );
        r.deliver_request(request(2, 1, 0));
        let out = r.step(1, sensors(1, 1)).unwrap();
        assert_eq!(counts(&out), (1, 0), "sent at 0, before the override");
        r.deliver_request(request(2, 1, 1));
        r.deliver_request(request(3, 1, 1));
        let out = r.step(2, sensors(2, 1)).unwrap();
        assert_eq!(counts(&out), (2, 1), "2 → 1 cut, 3 → 1 not");
        r.set_live_links(&[], 3);
        r.deliver_request(request(2, 1, 2));
        r.step(3, sensors(3, 1)).unwrap();
        r.deliver_request(request(2, 1, 3));
        let out = r.step(4, sensors(4, 1)).unwrap();
        assert_eq!(
            counts(&out),
            (3, 2),
            "sent at 2: still cut; sent at 3: through"
        );
    }

    #[test]
    fn link_faults_lose_hold_and_copy_messages_at_the_receiver() {
        use swarm_common::linkfault::{LinkFaults, Partition};
        let mut r = faulty_runner(
            LinkFaults {
                loss: 1.0,
                ..LinkFaults::default()
            },
            1,
        );
        r.deliver_request(request(2, 1, 0));
        r.deliver_request(request(3, 1, 0));
        r.step(0, sensors(0, 1)).unwrap();
        let out = r.step(1, sensors(1, 1)).unwrap();
        assert_eq!(out.report.counters.requests_received, 0);
        assert_eq!(out.report.counters.lost, 2);

        // Delayed by 2: sent at 0, due at 1, handed over at 3, where the
        // agent judges it stale.
        let mut r = faulty_runner(
            LinkFaults {
                delay: 2,
                ..LinkFaults::default()
            },
            1,
        );
        r.deliver_request(request(2, 1, 0));
        for t in 0..3 {
            let out = r.step(t, sensors(t, 1)).unwrap();
            assert_eq!(out.report.counters.dropped_stale, 0, "held at {t}");
        }
        assert_eq!(r.link_counts().delayed, 1);
        let out = r.step(3, sensors(3, 1)).unwrap();
        assert_eq!(out.report.counters.dropped_stale, 1, "released at 3, stale");
        assert_eq!(out.report.counters.requests_received, 0);

        let mut r = faulty_runner(
            LinkFaults {
                duplicate: 1.0,
                ..LinkFaults::default()
            },
            1,
        );
        r.deliver_request(request(2, 1, 0));
        r.step(0, sensors(0, 1)).unwrap();
        let out = r.step(1, sensors(1, 1)).unwrap();
        assert_eq!(out.report.counters.duplicated, 1);
        assert_eq!(out.report.counters.requests_received, 2, "read twice");

        // Robot 1 cut off from the rest for ticks 20..40.
        let mut r = faulty_runner(
            LinkFaults {
                partitions: vec![Partition {
                    a: vec![1],
                    b: vec![],
                    from: 1.0,
                    until: 2.0,
                }],
                ..LinkFaults::default()
            },
            1,
        );
        // (tick sent, messages cut so far): the window is [from, until).
        for (t, cut) in [(19u64, 0), (20, 1), (39, 2), (40, 2)] {
            r.deliver_request(request(2, 1, t));
            let out = r.step(t + 1, sensors(t + 1, 1)).unwrap();
            assert_eq!(out.report.counters.partitioned, cut, "sent at {t}");
        }
        assert_eq!(r.link_counts().partitioned, 2);
    }

    #[test]
    fn messages_wait_for_their_tick_and_late_ones_are_dropped() {
        let mut pending = vec![(1u64, 'a'), (3, 'b'), (2, 'c'), (3, 'd'), (4, 'e')];
        let mut now = Vec::new();
        let (refused, stale) = take_for_tick(&mut pending, &mut now, 3, 4, |m| m.0);
        assert_eq!(
            now,
            vec![(3, 'b'), (3, 'd')],
            "sent at k − 1, in arrival order"
        );
        assert_eq!(pending, vec![(4, 'e')], "older dropped, newer kept");
        assert_eq!((refused, stale), (0, 2), "the two older ones counted stale");
    }

    #[test]
    fn after_skipped_ticks_the_states_of_those_ticks_are_read() {
        let mut pending = vec![(6u64, 'a'), (8, 'b'), (9, 'c'), (10, 'd'), (5, 'e')];
        let mut now = Vec::new();
        // Last stepped at 6, now at 10: what was sent at 6..=9 is news.
        let (refused, stale) = take_for_tick(&mut pending, &mut now, 6, 10, |m| m.0);
        assert_eq!(now, vec![(6, 'a'), (8, 'b'), (9, 'c')]);
        assert_eq!(pending, vec![(10, 'd')]);
        assert_eq!((refused, stale), (0, 1));
    }

    #[test]
    fn messages_claiming_a_tick_too_far_ahead_are_refused() {
        let mut pending = vec![(5u64, 'a'), (6, 'b'), (7, 'c'), (u64::MAX, 'd')];
        let mut now = Vec::new();
        let (refused, stale) = take_for_tick(&mut pending, &mut now, 4, 5, |m| m.0);
        assert!(now.is_empty());
        assert_eq!(pending, vec![(5, 'a'), (6, 'b'), (7, 'c')]);
        assert_eq!(refused, 1, "u64::MAX is refused, and does not overflow");
        assert_eq!(stale, 0);
    }

    #[test]
    fn due_does_not_overflow_at_the_ends_of_the_tick_range() {
        assert_eq!(Due::of(u64::MAX, u64::MAX - 1, u64::MAX), Due::Later);
        assert_eq!(Due::of(u64::MAX - 1, u64::MAX - 1, u64::MAX), Due::Now);
        assert_eq!(Due::of(0, u64::MAX - 1, u64::MAX), Due::Late);
        assert_eq!(Due::of(u64::MAX, 0, 0), Due::TooFarAhead);
        assert_eq!(Due::of(0, 0, 0), Due::Later);
    }
}
