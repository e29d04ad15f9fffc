//! The world's side of one tick, written once for `swarm sim` and the world
//! process (DESIGN.md "Timing"): the scheduled faults, the LED round robin,
//! the agents' answers (and from them rejoins), the command watchdog,
//! [`World::step`], the tick snapshot and the run's statistics.
//!
//! Pure like the rest of this crate: no IPC and no clock. A driver moves
//! the messages and decides *when* (at once in `swarm sim`; when the
//! processes have answered, or a deadline passed, in `swarm run`) and calls
//! the host in this order every tick:
//!
//! 1. [`SwarmHost::begin_tick`], then carry out [`SwarmHost::scheduled`]
//!    faults and report them ([`SwarmHost::kill`], [`SwarmHost::restart`], ...);
//! 2. [`SwarmHost::sensors`] and [`SwarmHost::render_frame`] go out;
//! 3. every answer goes to [`SwarmHost::answer`];
//! 4. [`SwarmHost::end_tick`] applies the commands.
//!
//! Because both drivers share this code, `swarm sim` equal to a lockstep
//! `swarm run` bit for bit follows from the design rather than from two
//! copies kept in step.

use crate::World;
use crate::render::FrameRenderer;
use swarm_common::camera::Camera;
use swarm_common::results::{
    AgentCounters, Collector, EventKind, EventRecord, Messages, RetiredCounters, Summary,
};
use swarm_common::scenario::{EventKind as ScheduledKind, ProcessKind, Scenario, Target};
use swarm_common::snapshot::{AgentSnapshot, TickSnapshot};
use swarm_common::{AgentId, Command, Fix, FrameHeader, RobotState, SensorPacket};

/// An unknown robot id reached the host (a caller bug or a bad `swarm ctl` id).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("robot {0} is not in this swarm")]
pub struct UnknownRobot(pub AgentId);

/// The world side of a swarm, advanced one tick at a time by a driver.
pub struct SwarmHost {
    scenario: Scenario,
    ids: Vec<AgentId>,
    /// (id, index), sorted by id.
    by_id: Vec<(AgentId, usize)>,
    world: World,
    renderer: FrameRenderer,
    collector: Collector,
    honest: Vec<bool>,
    alive: Vec<bool>,
    localizer_alive: bool,
    /// The command each robot drives with (the last one that arrived).
    commands: Vec<Command>,
    last_command_tick: Vec<Option<u64>>,
    /// This tick's answers (what each agent reported after its step).
    answers: Vec<Option<AgentSnapshot>>,
    /// Each agent's newest answer of any tick.
    latest: Vec<Option<AgentSnapshot>>,
    /// With [`Self::recycle_reports`]: the answers `latest` no longer
    /// holds, for the agents to write their next ones into.
    recycled: Option<Vec<Option<AgentSnapshot>>>,
    /// The last counters each agent's current process reported.
    counters: Vec<AgentCounters>,
    /// Counters of processes replaced by a restart.
    retired: Vec<RetiredCounters>,
    /// Restart (or reconnection) tick of agents that have not rejoined
    /// yet, and the fixes their process had fused by then.
    rejoining: Vec<Option<(u64, u64)>>,
    /// Agents whose process was found gone unasked ([`Self::lost`]) and
    /// has not been killed, restarted or reconnected since.
    lost: Vec<bool>,
    rejoin_ticks: Vec<u64>,
    events: Vec<EventRecord>,
    /// Index into `events` of this tick's first event.
    tick_events_from: usize,
    /// True states at the start of the tick (what this tick's sensors saw).
    truth_now: Vec<RobotState>,
    /// The last ended tick's statistics, until [`Self::settle`] records them.
    unsettled: Unsettled,
    closest: crate::ClosestPair,
    tick: u64,
}

/// What an ended tick's statistics are made of, kept so that a driver can
/// record them while its agents step the next tick ([`SwarmHost::settle`]).
#[derive(Debug, Default)]
struct Unsettled {
    due: bool,
    /// The agents that answered, alive, at that tick (their answers are in
    /// `latest` until the next tick ends).
    answered: Vec<usize>,
    /// The truth that tick's sensors saw, and the world after its step.
    truth: Vec<RobotState>,
    after: Vec<RobotState>,
    new_contacts: Vec<(AgentId, AgentId)>,
}

impl SwarmHost {
    /// The swarm of `scenario` at tick 0, every process alive.
    pub fn new(scenario: &Scenario) -> Self {
        let ids = scenario.agent_ids();
        let n = ids.len();
        let world = World::new(scenario);
        let mut collector = Collector::new(scenario);
        collector.record_truth(world.states());
        Self {
            honest: collector.honest().to_vec(),
            collector,
            renderer: FrameRenderer::new(
                Camera::new(scenario.camera.clone(), scenario.arena.center()),
                scenario.seed,
            ),
            truth_now: world.states().to_vec(),
            unsettled: Unsettled::default(),
            world,
            alive: vec![true; n],
            localizer_alive: true,
            commands: vec![Command::STOP; n],
            last_command_tick: vec![None; n],
            answers: vec![None; n],
            latest: vec![None; n],
            recycled: None,
            counters: vec![AgentCounters::default(); n],
            retired: vec![RetiredCounters::default(); n],
            rejoining: vec![None; n],
            lost: vec![false; n],
            rejoin_ticks: Vec::new(),
            events: Vec::new(),
            tick_events_from: 0,
            closest: crate::ClosestPair::default(),
            tick: 0,
            by_id: {
                let mut by_id: Vec<(AgentId, usize)> =
                    ids.iter().enumerate().map(|(i, &id)| (id, i)).collect();
                by_id.sort_unstable();
                by_id
            },
            ids,
            scenario: scenario.clone(),
        }
    }

    /// The tick being run (or next to run, between `end_tick` and `begin_tick`).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    pub fn ids(&self) -> &[AgentId] {
        &self.ids
    }

    pub fn index_of(&self, id: AgentId) -> Result<usize, UnknownRobot> {
        // Once per message in `swarm sim`: a search, not a scan.
        self.by_id
            .binary_search_by_key(&id, |&(x, _)| x)
            .map(|k| self.by_id[k].1)
            .map_err(|_| UnknownRobot(id))
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Whether agent `i`'s process is believed alive.
    pub fn is_alive(&self, i: usize) -> bool {
        self.alive[i]
    }

    pub fn alive(&self) -> &[bool] {
        &self.alive
    }

    pub fn localizer_alive(&self) -> bool {
        self.localizer_alive
    }

    /// Whether `t` is believed alive.
    pub fn target_alive(&self, t: Target) -> Result<bool, UnknownRobot> {
        Ok(match t {
            Target::Agent(id) => self.alive[self.index_of(id)?],
            Target::Process(ProcessKind::Localizer) => self.localizer_alive,
        })
    }

    /// Every event so far.
    pub fn events(&self) -> &[EventRecord] {
        &self.events
    }

    /// Whether agent `i` has answered this tick.
    pub fn answered(&self, i: usize) -> bool {
        self.answers[i].is_some()
    }

    /// This tick's answers so far.
    pub fn answers(&self) -> &[Option<AgentSnapshot>] {
        &self.answers
    }

    /// Keeps the answers superseded in `latest` for
    /// [`Self::take_recycled`], instead of dropping them: an in-process
    /// driver hands them back to its agents, so that a large swarm's
    /// reports (N entries a table) are not allocated afresh every tick.
    pub fn recycle_reports(&mut self) {
        self.recycled = Some(vec![None; self.ids.len()]);
    }

    /// Agent `i`'s answer superseded at the last tick's end, if kept.
    pub fn take_recycled(&mut self, i: usize) -> Option<AgentSnapshot> {
        self.recycled.as_mut().and_then(|r| r[i].take())
    }

    /// Each agent's newest answer of an earlier tick (the live status).
    pub fn latest(&self) -> &[Option<AgentSnapshot>] {
        &self.latest
    }

    /// Whether every agent believed alive has answered this tick.
    pub fn everyone_answered(&self) -> bool {
        (0..self.ids.len()).all(|i| self.answers[i].is_some() || !self.alive[i])
    }

    /// Agents alive that have not answered this tick (in realtime, missed deadlines).
    pub fn unanswered(&self) -> usize {
        (0..self.ids.len())
            .filter(|&i| self.answers[i].is_none() && self.alive[i])
            .count()
    }

    /// Whether agent `i` restarted and has not fused a fix since.
    pub fn is_rejoining(&self, i: usize) -> bool {
        self.rejoining[i].is_some()
    }

    /// Starts the tick: what happens from here is this tick's.
    pub fn begin_tick(&mut self) {
        self.tick_events_from = self.events.len();
        self.answers.iter_mut().for_each(|a| *a = None);
        // Partitions act in the agents' link models; their edges are events
        // here, named by the first robot cut off.
        let dt = self.scenario.dt;
        let edges: Vec<(EventKind, Target, String)> = (self.scenario.links.partitions.iter())
            .flat_map(|p| {
                let (from, until) = p.ticks(dt);
                let id = Target::Agent(p.a[0]);
                [(from, EventKind::Partition), (until, EventKind::Heal)]
                    .into_iter()
                    .filter(|(t, _)| *t == self.tick)
                    .map(move |(_, kind)| (kind, id, p.describe()))
            })
            .collect();
        for (kind, id, detail) in edges {
            self.record(kind, id, Some(detail));
        }
        // Overrides that start or end during the run, likewise.
        let changes: Vec<(EventKind, String)> = (self.scenario.links.overrides.iter())
            .flat_map(|o| {
                let tick_of = |t: f64| (t / dt).round() as u64;
                let start = (o.start > 0.0).then(|| (tick_of(o.start), EventKind::Links));
                let end = o.end.map(|e| (tick_of(e), EventKind::LinksEnd));
                start
                    .into_iter()
                    .chain(end)
                    .filter(|(t, _)| *t == self.tick)
                    .map(|(_, kind)| (kind, o.describe()))
            })
            .collect();
        for (kind, detail) in changes {
            self.record_links(kind, &detail);
        }
    }

    /// The faults the scenario schedules for this tick, in scenario order.
    pub fn scheduled(&self) -> Vec<(ScheduledKind, Target)> {
        let dt = self.scenario.dt;
        self.scenario
            .events
            .iter()
            .filter(|e| e.tick(dt) == self.tick)
            .map(|e| (e.kind, e.id))
            .collect()
    }

    /// Records an event of this tick.
    pub fn record(&mut self, kind: EventKind, target: Target, detail: Option<String>) {
        self.events.push(EventRecord {
            detail,
            ..EventRecord::new(self.tick, kind, target)
        });
    }

    /// Records a change of the links (`detail` as `swarm ctl` writes it),
    /// named by the first robot it names, else the swarm's first robot.
    pub fn record_links(&mut self, kind: EventKind, detail: &str) {
        let named = detail
            .split_whitespace()
            .next()
            .and_then(|w| w.split_once("->"))
            .and_then(|(from, to)| from.parse().or_else(|_| to.parse()).ok());
        let id = Target::Agent(named.unwrap_or(self.ids[0]));
        let detail = (!detail.is_empty()).then(|| detail.to_string());
        self.record(kind, id, detail);
    }

    fn set_alive(&mut self, t: Target, alive: bool) -> Result<(), UnknownRobot> {
        match t {
            Target::Agent(id) => {
                let i = self.index_of(id)?;
                self.alive[i] = alive;
                self.lost[i] = false;
            }
            Target::Process(ProcessKind::Localizer) => self.localizer_alive = alive,
        }
        Ok(())
    }

    /// `t` was killed as asked (a scheduled fault or `swarm ctl kill`).
    pub fn kill(&mut self, t: Target) -> Result<(), UnknownRobot> {
        self.set_alive(t, false)?;
        self.record(EventKind::Kill, t, None);
        Ok(())
    }

    /// `t`'s process was ended to be replaced (a restart of a live process):
    /// down until [`Self::restart`], no event of its own.
    pub fn going_down(&mut self, t: Target) -> Result<(), UnknownRobot> {
        self.set_alive(t, false)
    }

    /// `t` died unasked (noticed by its driver).
    pub fn lost(&mut self, t: Target) -> Result<(), UnknownRobot> {
        self.set_alive(t, false)?;
        if let Target::Agent(id) = t {
            let i = self.index_of(id)?;
            self.lost[i] = true;
        }
        self.record(EventKind::Lost, t, None);
        Ok(())
    }

    /// Whether some agent was found gone unasked and is still down.
    pub fn any_lost(&self) -> bool {
        self.lost.contains(&true)
    }

    /// Whether agent `i` was found gone unasked and is still down.
    pub fn is_lost(&self, i: usize) -> bool {
        self.lost[i]
    }

    /// Lost agent `i` is reachable again and its process lived on (it was
    /// behind a link that came back): it drives again from its next command
    /// and rejoins at its next fused fix; its counters go on.
    pub fn reconnect(&mut self, i: usize) -> Result<(), UnknownRobot> {
        let t = Target::Agent(*self.ids.get(i).ok_or(UnknownRobot(i as AgentId))?);
        self.rejoining[i] = Some((self.tick, self.counters[i].fixes_fused));
        self.set_alive(t, true)?;
        self.record(EventKind::Reconnect, t, None);
        Ok(())
    }

    /// `t` was alive but silent and has been killed.
    pub fn hung(&mut self, t: Target) -> Result<(), UnknownRobot> {
        self.set_alive(t, false)?;
        self.record(EventKind::Hung, t, None);
        Ok(())
    }

    /// `t` is up again from this tick, a new process: an agent starts its
    /// counters afresh and rejoins at its first fused fix.
    pub fn restart(&mut self, t: Target) -> Result<(), UnknownRobot> {
        if let Target::Agent(id) = t {
            let i = self.index_of(id)?;
            let old = std::mem::take(&mut self.counters[i]);
            self.retired[i].add(&old);
            self.rejoining[i] = Some((self.tick, 0));
        }
        self.set_alive(t, true)?;
        self.record(EventKind::Restart, t, None);
        Ok(())
    }

    /// Keeps of `fixes` (the fixes that have come in since the last tick)
    /// those that an agent takes at this one: of the frame before (an agent
    /// takes no other), for a robot whose agent is alive and was not started
    /// again at this tick (a new process missed what came before).
    pub fn keep_fixes_taken(&self, fixes: &mut Vec<Fix>) {
        fixes.retain(|f| {
            f.tick + 1 == self.tick
                && self.index_of(f.robot).is_ok_and(|i| {
                    self.alive[i] && self.rejoining[i].is_none_or(|(since, _)| since != self.tick)
                })
        });
    }

    /// Every robot's sensor packet for this tick (noise drawn once per
    /// tick), and the truth they were taken from is kept for the statistics.
    pub fn sensors(&mut self) -> Vec<SensorPacket> {
        self.truth_now.clear();
        self.truth_now.extend_from_slice(self.world.states());
        self.world.sensors()
    }

    /// The robot whose LED is lit in this tick's frame (round robin).
    pub fn lit(&self) -> AgentId {
        self.ids[self.lit_index()]
    }

    fn lit_index(&self) -> usize {
        (self.tick % self.ids.len() as u64) as usize
    }

    /// Renders this tick's camera frame into `pixels` (one frame long).
    pub fn render_frame(&mut self, pixels: &mut [u8]) -> FrameHeader {
        let lit = self.lit_index();
        let led = self.world.states()[lit];
        self.renderer
            .render(self.tick, self.ids[lit], Some((led.x, led.y)), pixels)
    }

    /// Agent `i`'s answer for this tick: its command and what it reports of
    /// itself after its step.
    pub fn answer(&mut self, i: usize, command: Command, report: AgentSnapshot) {
        if let Some((since, fused_before)) = self.rejoining[i]
            && report.counters.fixes_fused > fused_before
        {
            // Its first fix: it moves again.
            self.rejoining[i] = None;
            self.rejoin_ticks.push(self.tick - since);
            self.record(EventKind::Rejoin, Target::Agent(self.ids[i]), None);
        }
        self.commands[i] = command;
        self.last_command_tick[i] = Some(self.tick);
        self.counters[i] = report.counters;
        self.answers[i] = Some(report);
    }

    /// Ends the tick: statistics from the answers, the watchdog, the world
    /// step over [k, k + 1). With `snapshot`, returns the tick's snapshot.
    pub fn end_tick(&mut self, snapshot: bool) -> Option<TickSnapshot> {
        let tick = self.tick;
        // The last tick's statistics before its answers are replaced.
        self.settle();
        let alive = &self.alive;
        self.unsettled.answered.clear();
        self.unsettled
            .answered
            .extend((0..self.answers.len()).filter(|&i| self.answers[i].is_some() && alive[i]));
        crate::apply_command_watchdog(tick, &self.last_command_tick, &mut self.commands);
        let report = self.world.step(&self.commands);
        self.unsettled.truth.clone_from(&self.truth_now);
        self.unsettled.after.clear();
        self.unsettled.after.extend_from_slice(self.world.states());
        self.unsettled.new_contacts.clone_from(&report.new_contacts);
        self.unsettled.due = true;
        let snapshot = snapshot.then(|| TickSnapshot {
            tick,
            time_s: tick as f64 * self.scenario.dt,
            truth: self.truth_now.clone(),
            agents: self
                .answers
                .iter()
                .zip(&self.alive)
                .map(|(a, alive)| a.clone().filter(|_| *alive))
                .collect(),
            events: self.events[self.tick_events_from..].to_vec(),
            contacts: report.new_contacts,
        });
        for (i, (latest, answer)) in self.latest.iter_mut().zip(&mut self.answers).enumerate() {
            if let Some(a) = answer.take() {
                let superseded = latest.replace(a);
                if let Some(r) = self.recycled.as_mut() {
                    r[i] = superseded;
                }
            }
        }
        self.tick += 1;
        snapshot
    }

    /// Records the statistics of the tick that ended last, if not yet done:
    /// the answers against the truth, the world after the step. Nothing the
    /// next tick does depends on them, so a driver may call this while the
    /// agents step; [`Self::end_tick`] and [`Self::finish`] call it anyway.
    pub fn settle(&mut self) {
        let pending = &mut self.unsettled;
        if !std::mem::take(&mut pending.due) {
            return;
        }
        for &i in &pending.answered {
            let r = self.latest[i]
                .as_ref()
                .expect("an answer kept until the next tick ends");
            let (d_in, d_out) = (r.asked.len(), r.sent_to.len());
            self.collector
                .record_agent(i, &r.trust, &r.estimate, &pending.truth[i], d_in, d_out);
            self.collector
                .record_peer_estimates(i, &r.peer_estimates, &pending.truth);
            self.collector.record_traffic(i, &r.counters, d_in, d_out);
            self.collector.record_links(i, &r.asked, &r.sent_to);
        }
        self.collector.record_truth(&pending.after);
        self.collector.record_step(
            &pending.new_contacts,
            self.closest.distance(&pending.after, &self.honest),
            &pending.after,
        );
    }

    /// The run's summary (`mode` "sim", "lockstep" or "realtime").
    pub fn finish(mut self, run_id: String, mode: &str, wall_time_s: f64) -> Summary {
        self.settle();
        let mut messages = Messages::default();
        let mut safety_interventions = 0;
        for (c, r) in self.counters.iter().zip(&self.retired) {
            messages.add(c);
            messages.add(&r.counters());
            safety_interventions += c.safety_interventions + r.counters().safety_interventions;
        }
        let mut summary = self.collector.finish(
            run_id,
            mode,
            &self.scenario,
            messages,
            self.world.states(),
            wall_time_s,
        );
        summary.ticks = self.world.tick();
        summary.events = self.events;
        summary.rejoin_ticks = self.rejoin_ticks;
        summary.safety_interventions = safety_interventions;
        summary
    }
}
