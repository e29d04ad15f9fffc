//! The simulated testbed (thesis 3.4–3.5): differential-drive robots in a
//! walled arena with on-board speed loops, their sensors, and the overhead
//! camera's frames. Pure: no IPC, no clock; time advances only by
//! [`World::step`], and every random draw comes from a stream named by the
//! scenario seed, the robot and the noise source.
//!
//! One tick of the design's timing (DESIGN.md "Timing"): at tick k the world
//! publishes [`World::sensors`] (and a camera frame, [`render`]); the agents
//! answer with commands; [`World::step`] holds them over [k, k+1) while the
//! on-board loops and the body dynamics (eq 81) run at `substeps` per tick,
//! with walls and contacts resolved after every sub-step.

pub mod host;
pub mod physics;
pub mod proximity;
pub mod render;
pub mod sensors;

use physics::{Contacts, DriveTrain, Walls};
use proximity::{ProximityConfig, ProximityScan};
use rand_chacha::ChaCha8Rng;
use sensors::SensorModel;
use swarm_common::rng::{Stream, stream};
use swarm_common::scenario::Scenario;
use swarm_common::{
    AgentId, Command, InReach, MAX_DETECTIONS, MAX_IN_REACH, Proximity, RobotState, SensorPacket,
};

/// Ticks without a fresh command after which a robot's body is stopped (the
/// world-side command watchdog: a dead agent's robot does not drive on).
pub const WATCHDOG_TICKS: u64 = 3;

/// Stops every robot whose last command is [`WATCHDOG_TICKS`] or more ticks
/// old at `tick`; `last_command_tick[i]` is the tick robot i's command was
/// last refreshed (None: never).
pub fn apply_command_watchdog(
    tick: u64,
    last_command_tick: &[Option<u64>],
    commands: &mut [Command],
) {
    for (c, last) in commands.iter_mut().zip(last_command_tick) {
        let silent_for = last.map_or(tick + 1, |t| tick - t);
        if silent_for >= WATCHDOG_TICKS {
            *c = Command::STOP;
        }
    }
}

/// What happened during one [`World::step`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct StepReport {
    /// The tick reached after stepping.
    pub tick: u64,
    /// Pairs that came into contact (centres closer than 2·r_robot) during
    /// the step, smaller id first, ascending, each pair at most once per step.
    pub new_contacts: Vec<(AgentId, AgentId)>,
}

/// All robots' true states, wheels, controllers and sensors.
#[derive(Clone, Debug)]
pub struct World {
    ids: Vec<AgentId>,
    /// True states, scenario order.
    states: Vec<RobotState>,
    drives: Vec<DriveTrain>,
    sensors: Vec<SensorModel>,
    walls: Walls,
    contacts: Contacts,
    min_distance: f64,
    dt: f64,
    substeps: u32,
    tick: u64,
    /// This tick's readings, once sampled (so noise is drawn exactly once per tick).
    readings: Vec<SensorPacket>,
    readings_tick: Option<u64>,
    on_wall: Vec<bool>,
    wall_contacts: Vec<u64>,
    /// Scratch: index pairs that entered contact during the current step.
    entered: Vec<(u32, u32)>,
    /// The proximity boards and the radio's reach (issue 10), if sensing is on.
    proximity: Option<ProximitySensing>,
}

/// What the world needs to fill the packets' proximity and reach slots.
#[derive(Clone, Debug)]
struct ProximitySensing {
    config: ProximityConfig,
    r_vis: f64,
    /// One noise stream per sensing robot, scenario order.
    rngs: Vec<ChaCha8Rng>,
    scan: ProximityScan,
}

impl World {
    /// The robots of `scenario` at their start poses, at rest, at tick 0.
    pub fn new(scenario: &Scenario) -> World {
        let states: Vec<RobotState> = scenario
            .robots
            .iter()
            .map(|r| RobotState::at_rest(r.start[0], r.start[1], r.start[2]))
            .collect();
        let drives: Vec<DriveTrain> = scenario
            .robots
            .iter()
            .zip(&states)
            .map(|(r, s)| DriveTrain::new(r.kind.params(), s))
            .collect();
        let sensors = scenario
            .robots
            .iter()
            .zip(states.iter().zip(&drives))
            .map(|(r, (s, d))| {
                SensorModel::new(scenario.seed, r.id, scenario.noise.sensor_scale, s, d)
            })
            .collect();
        let r_robot = scenario.params.r_robot;
        let walls = Walls::new(scenario.arena.width, scenario.arena.height, r_robot);
        let n = states.len();
        World {
            ids: scenario.agent_ids(),
            on_wall: states.iter().map(|s| walls.touching(s)).collect(),
            states,
            drives,
            sensors,
            walls,
            contacts: Contacts::new(n),
            min_distance: 2.0 * r_robot,
            dt: scenario.dt,
            substeps: scenario.substeps.max(1),
            tick: 0,
            readings: Vec::with_capacity(n),
            readings_tick: None,
            wall_contacts: vec![0; n],
            entered: Vec::new(),
            proximity: scenario.scaling.sensing.then(|| ProximitySensing {
                config: ProximityConfig {
                    r_sense: scenario.scaling.r_sense,
                    max_detections: MAX_DETECTIONS,
                    range_sigma: scenario.scaling.range_sigma,
                    bearing_sigma: scenario.scaling.bearing_sigma_deg.to_radians(),
                },
                r_vis: scenario.params.r_vis,
                rngs: scenario
                    .robots
                    .iter()
                    .map(|r| stream(scenario.seed, r.id, Stream::Proximity))
                    .collect(),
                scan: ProximityScan::new(),
            }),
        }
    }

    /// The current tick (0 at the start).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Robot ids, scenario order.
    pub fn robot_ids(&self) -> &[AgentId] {
        &self.ids
    }

    /// True states at the current tick, scenario order.
    pub fn states(&self) -> &[RobotState] {
        &self.states
    }

    /// Every robot's sensor readings for the current tick, scenario order. At
    /// tick 0 the true acceleration and wheel speeds are 0 (noise aside).
    /// The readings are sampled once per tick, here or by [`Self::step`] if
    /// nobody asked, so calling this twice, or not at all, never shifts
    /// anyone's noise.
    pub fn sensors(&mut self) -> Vec<SensorPacket> {
        self.sample();
        self.readings.clone()
    }

    fn sample(&mut self) {
        if self.readings_tick == Some(self.tick) {
            return;
        }
        self.readings.clear();
        for ((s, d), m) in self.states.iter().zip(&self.drives).zip(&mut self.sensors) {
            self.readings.push(m.read(self.tick, s, d, self.dt));
        }
        if let Some(p) = self.proximity.as_mut() {
            // Every body is sensed and reached, whether or not its agent lives.
            p.scan
                .sense(&self.ids, &self.states, &p.config, &mut p.rngs);
            for (i, reading) in self.readings.iter_mut().enumerate() {
                reading.proximity = Proximity::new(p.scan.detections(i));
            }
            let readings = &mut self.readings;
            p.scan
                .reach(&self.ids, &self.states, p.r_vis, MAX_IN_REACH, |i, ids| {
                    readings[i].in_reach = InReach::new(ids.iter().copied());
                });
        }
        self.readings_tick = Some(self.tick);
    }

    /// Holds `commands` (scenario order) over [k, k+1) and advances to tick
    /// k+1. A non-finite reference is taken as 0, so one broken agent cannot
    /// put NaN into everyone's physics.
    ///
    /// # Panics
    /// If there is not exactly one command per robot (a caller bug).
    pub fn step(&mut self, commands: &[Command]) -> StepReport {
        let n = self.states.len();
        assert_eq!(
            commands.len(),
            n,
            "World::step at tick {} needs one command per robot",
            self.tick
        );
        self.sample();
        for ((s, d), m) in self.states.iter().zip(&self.drives).zip(&mut self.sensors) {
            m.latch(s, d);
        }

        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let h = self.dt / f64::from(self.substeps);
        self.entered.clear();
        for _ in 0..self.substeps {
            for ((s, d), c) in self.states.iter_mut().zip(&mut self.drives).zip(commands) {
                let c = Command {
                    v_ref: finite(c.v_ref),
                    omega_ref: finite(c.omega_ref),
                };
                d.substep(s, c, h);
                self.walls.clamp(s);
            }
            self.contacts.resolve(
                &mut self.states,
                self.min_distance,
                &self.walls,
                &mut self.entered,
            );
            for ((s, on), count) in self
                .states
                .iter()
                .zip(&mut self.on_wall)
                .zip(&mut self.wall_contacts)
            {
                let touching = self.walls.touching(s);
                if touching && !*on {
                    *count += 1;
                }
                *on = touching;
            }
        }
        self.tick += 1;

        let mut new_contacts: Vec<(AgentId, AgentId)> = self
            .entered
            .iter()
            .map(|&(i, j)| {
                let (a, b) = (self.ids[i as usize], self.ids[j as usize]);
                (a.min(b), a.max(b))
            })
            .collect();
        new_contacts.sort_unstable();
        new_contacts.dedup();
        StepReport {
            tick: self.tick,
            new_contacts,
        }
    }

    /// The smallest centre distance among robots `i < j` with `include[i]`
    /// and `include[j]` at the current tick; `f64::INFINITY` with fewer than
    /// two included.
    ///
    /// # Panics
    /// If `include` has fewer entries than there are robots.
    pub fn pair_distance_min(&self, include: &[bool]) -> f64 {
        physics::pair_distance_min(&self.states, include)
    }

    /// Index pairs (scenario order, i < j) in contact at the end of the last step.
    pub fn in_contact(&self) -> &[(u32, u32)] {
        self.contacts.in_contact()
    }

    /// How many times each robot has come up against a wall, scenario order.
    pub fn wall_contacts(&self) -> &[u64] {
        &self.wall_contacts
    }

    /// True wheel speeds (Ω_L, Ω_R) of robot `index` (rad/s).
    pub fn wheel_speeds(&self, index: usize) -> [f64; 2] {
        self.drives[index].wheel_speeds()
    }

    /// Puts robot `index` in `state`, its wheels turning at the state's (V, ω)
    /// and its controllers reset (for tests and scripted set-ups). Readings
    /// already sampled for this tick are kept.
    pub fn set_state(&mut self, index: usize, state: RobotState) {
        self.states[index] = state;
        self.drives[index].set_speeds(&state);
        self.on_wall[index] = self.walls.touching(&state);
    }
}

/// [`World::pair_distance_min`] by a sweep along x (O(N log N) rather than
/// all pairs, the host's per-tick statistic), with its scratch kept: the
/// same distance to the bit, since both take the minimum of the same
/// squared distances.
#[derive(Clone, Debug, Default)]
pub struct ClosestPair {
    order: Vec<u32>,
}

impl ClosestPair {
    /// The smallest centre distance among the robots with `include[i]`;
    /// `f64::INFINITY` with fewer than two.
    pub fn distance(&mut self, states: &[RobotState], include: &[bool]) -> f64 {
        self.order.clear();
        self.order.extend(
            (0..states.len() as u32)
                .filter(|&i| include[i as usize] && states[i as usize].x.is_finite()),
        );
        // Nearly sorted from the last tick's order? Filled afresh: the sort
        // is a small part of the sweep.
        self.order
            .sort_unstable_by(|&a, &b| states[a as usize].x.total_cmp(&states[b as usize].x));
        let mut best2 = f64::INFINITY;
        for (k, &a) in self.order.iter().enumerate() {
            let sa = &states[a as usize];
            for &b in &self.order[k + 1..] {
                let sb = &states[b as usize];
                let dx = sb.x - sa.x;
                if dx * dx >= best2 {
                    break;
                }
                let dy = sb.y - sa.y;
                best2 = best2.min(dx * dx + dy * dy);
            }
        }
        best2.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The sweep equals the all-pairs minimum bit for bit, masks included.
    #[test]
    fn the_sweep_finds_the_all_pairs_closest_distance() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut sweep = ClosestPair::default();
        for case in 0..300 {
            let n = rng.random_range(0..60);
            let side = rng.random_range(0.2..10.0);
            // Now and then a robot whose state is not finite (a diverged
            // report): the sweep leaves out what all pairs cannot use.
            let coordinate = |rng: &mut rand_chacha::ChaCha8Rng| match rng.random_range(0..40) {
                0 => f64::NAN,
                1 => f64::INFINITY,
                2 => f64::NEG_INFINITY,
                _ => rng.random_range(0.0..side),
            };
            let states: Vec<RobotState> = (0..n)
                .map(|_| {
                    let x = coordinate(&mut rng);
                    let y = coordinate(&mut rng);
                    RobotState::at_rest(x, y, 0.0)
                })
                .collect();
            let include: Vec<bool> = (0..n).map(|_| rng.random_bool(0.8)).collect();
            let expected = physics::pair_distance_min(&states, &include);
            let got = sweep.distance(&states, &include);
            assert_eq!(
                got.to_bits(),
                expected.to_bits(),
                "case {case}: {got} {expected}"
            );
        }
    }
}
