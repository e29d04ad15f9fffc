//! What a run looks like tick by tick, for the recording, the report and the
//! live view. `swarm sim` and the world process both produce these, from the
//! same quantities, so a recording does not depend on how the run was made.

use crate::results::{AgentCounters, EventRecord};
use crate::scenario::Scenario;
use crate::{AgentId, RobotState};
use serde::{Deserialize, Serialize};

/// How a run was made; written as its lowercase name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunMode {
    /// `swarm sim`: one process.
    Sim,
    /// `swarm run`, a tick when every live process has answered.
    Lockstep,
    /// `swarm run` on the wall clock.
    Realtime,
}

impl RunMode {
    pub fn as_str(self) -> &'static str {
        match self {
            RunMode::Sim => "sim",
            RunMode::Lockstep => "lockstep",
            RunMode::Realtime => "realtime",
        }
    }
}

impl std::fmt::Display for RunMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for RunMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [RunMode::Sim, RunMode::Lockstep, RunMode::Realtime]
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| format!("`{s}` is not a run mode (sim, lockstep or realtime)"))
    }
}

/// Facts about a run that do not change tick by tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub run_id: String,
    pub mode: RunMode,
    /// The resolved scenario (every command-line override folded in): enough
    /// to reproduce the run.
    pub scenario: Scenario,
    /// Version of the swarm tool that made the run.
    pub version: String,
}

impl RunInfo {
    pub fn new(run_id: &str, mode: RunMode, scenario: &Scenario) -> Self {
        Self {
            run_id: run_id.into(),
            mode,
            scenario: scenario.clone(),
            version: env!("CARGO_PKG_VERSION").into(),
        }
    }
}

/// One tick of a run. Robots and agents are in `scenario.agent_ids()` order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TickSnapshot {
    pub tick: u64,
    /// tick · dt (s).
    pub time_s: f64,
    /// Every robot's true state at the start of the tick (time_s), the state
    /// its agent's sensors of this tick were taken from.
    pub truth: Vec<RobotState>,
    /// What each agent reported after its step at this tick; None when its
    /// process is dead or its report did not arrive this tick.
    pub agents: Vec<Option<AgentSnapshot>>,
    /// Kills, restarts, rejoins and misbehaviour changes at this tick.
    pub events: Vec<EventRecord>,
    /// Pairs of robots that came into contact during this tick's world step.
    pub contacts: Vec<(AgentId, AgentId)>,
}

/// One agent's state after its step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentSnapshot {
    /// Its misbehaviour mode in force at this tick (DESIGN.md names), or None
    /// when honest.
    pub mode: Option<String>,
    /// Its own EKF estimate.
    pub estimate: RobotState,
    /// Hop count to the leader.
    pub hops: u32,
    /// Its trust in every agent, in [-1, 1] (its own entry is 1).
    pub trust: Vec<f64>,
    /// Its predictability of every agent, in [-1, 1].
    pub predictability: Vec<f64>,
    /// Its estimate of every robot's pose (its own entry is its EKF estimate).
    pub peer_estimates: Vec<RobotState>,
    /// The agents it asked for data at this tick (in-links).
    pub asked: Vec<AgentId>,
    /// The agents it sent its state to at this tick (out-links).
    pub sent_to: Vec<AgentId>,
    /// Cumulative counters of this process (reset by a restart).
    pub counters: AgentCounters,
}

/// Why the world drops an agent's report.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("invalid telemetry: {0}")]
pub struct InvalidTelemetry(pub String);

impl AgentSnapshot {
    /// Checks what an agent reports for a swarm of `n_agents`: one entry per
    /// agent in every table, finite estimates, trust in [-1, 1] and
    /// predictability in [-1, 1]. The world drops (and counts) a report that
    /// fails, so one agent's NaN cannot turn the run's results into `null`s.
    pub fn validate(&self, n_agents: usize) -> Result<(), InvalidTelemetry> {
        let bad = |what: String| Err(InvalidTelemetry(what));
        for (name, len) in [
            ("trust", self.trust.len()),
            ("predictability", self.predictability.len()),
            ("peer_estimates", self.peer_estimates.len()),
        ] {
            if len != n_agents {
                return bad(format!(
                    "{name} has {len} entries, the swarm {n_agents} agents"
                ));
            }
        }
        if !self.estimate.is_finite() {
            return bad("its estimate is not finite".into());
        }
        if let Some(i) = self.peer_estimates.iter().position(|s| !s.is_finite()) {
            return bad(format!("peer estimate {i} is not finite"));
        }
        if let Some(&t) = self.trust.iter().find(|t| !(-1.0..=1.0).contains(*t)) {
            return bad(format!("trust {t} is not in [-1, 1]"));
        }
        if let Some(&p) = self
            .predictability
            .iter()
            .find(|p| !(-1.0..=1.0).contains(*p))
        {
            return bad(format!("predictability {p} is not in [-1, 1]"));
        }
        Ok(())
    }
}

/// A camera frame as rendered (mono8, row-major).
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    pub tick: u64,
    /// The robot whose LED is lit.
    pub lit: AgentId,
    pub width: u32,
    pub height: u32,
    pub pixels: &'a [u8],
}

/// The part of an agent's last report that `swarm ctl status` shows: its
/// links, trust row and counters. Its predictability and estimates of every
/// peer stay with the world: at 200 agents they made each status about
/// 10 MB of JSON, and writing and reading them took 8 % of the machine.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LiveAgent {
    /// Its misbehaviour mode in force, or None when honest.
    pub mode: Option<String>,
    /// Its trust in every agent.
    pub trust: Vec<f64>,
    pub asked: Vec<AgentId>,
    pub sent_to: Vec<AgentId>,
    pub counters: AgentCounters,
}

impl From<&AgentSnapshot> for LiveAgent {
    fn from(a: &AgentSnapshot) -> Self {
        Self {
            mode: a.mode.clone(),
            trust: a.trust.clone(),
            asked: a.asked.clone(),
            sent_to: a.sent_to.clone(),
            counters: a.counters,
        }
    }
}

/// The world's view of a running swarm, sent to the launcher a few times a
/// second (for `swarm ctl status`, the progress line and the stall watch).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiveStatus {
    pub tick: u64,
    pub ticks: u64,
    pub localizer_alive: bool,
    pub alive: Vec<bool>,
    /// What each live agent last reported, as `swarm ctl status` shows it.
    pub agents: Vec<Option<LiveAgent>>,
    pub events: Vec<EventRecord>,
    /// Scenario time over wall time so far, the world's waits for kills and
    /// restarts not counted.
    #[serde(default)]
    pub speed_x_realtime: f64,
    #[serde(default)]
    pub deadline_misses: u64,
}

#[cfg(test)]
mod run_mode_tests {
    use super::*;

    #[test]
    fn run_modes_are_written_and_parsed_as_their_names() {
        for m in [RunMode::Sim, RunMode::Lockstep, RunMode::Realtime] {
            assert_eq!(serde_json::to_string(&m).unwrap(), format!("\"{m}\""));
            assert_eq!(m.as_str().parse::<RunMode>(), Ok(m));
        }
        assert!("Lockstep".parse::<RunMode>().is_err());
    }
}

#[cfg(test)]
mod telemetry_tests {
    use super::*;

    fn report(n: usize) -> AgentSnapshot {
        AgentSnapshot {
            trust: vec![1.0; n],
            predictability: vec![0.5; n],
            peer_estimates: vec![RobotState::at_rest(1.0, 1.0, 0.0); n],
            ..Default::default()
        }
    }

    #[test]
    fn a_sound_report_is_valid() {
        assert_eq!(report(3).validate(3), Ok(()));
    }

    #[test]
    fn wrong_lengths_non_finite_and_out_of_range_reports_are_invalid() {
        let cases: Vec<(&str, AgentSnapshot)> = vec![
            (
                "short trust",
                AgentSnapshot {
                    trust: vec![1.0; 2],
                    ..report(3)
                },
            ),
            (
                "NaN trust",
                AgentSnapshot {
                    trust: vec![1.0, f64::NAN, 1.0],
                    ..report(3)
                },
            ),
            (
                "trust -2",
                AgentSnapshot {
                    trust: vec![1.0, -2.0, 1.0],
                    ..report(3)
                },
            ),
            (
                "predictability 1.5",
                AgentSnapshot {
                    predictability: vec![0.0, 1.5, 0.0],
                    ..report(3)
                },
            ),
            (
                "infinite estimate",
                AgentSnapshot {
                    estimate: RobotState::at_rest(f64::INFINITY, 0.0, 0.0),
                    ..report(3)
                },
            ),
            ("NaN peer", {
                let mut r = report(3);
                r.peer_estimates[2].v = f64::NAN;
                r
            }),
        ];
        for (what, r) in cases {
            assert!(r.validate(3).is_err(), "{what}");
        }
    }
}

/// Property tests of the telemetry check: it never panics, and whatever it
/// accepts is safe to write into results (finite, in range, right length).
#[cfg(test)]
mod telemetry_properties {
    use super::*;
    use proptest::prelude::*;

    fn number() -> impl Strategy<Value = f64> {
        prop_oneof![
            -2.0..2.0f64,
            any::<f64>(),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(1.0),
            Just(-1.0),
            Just(0.0)
        ]
    }

    fn state() -> impl Strategy<Value = RobotState> {
        (number(), number(), number(), number(), number()).prop_map(|(x, y, theta, v, omega)| {
            RobotState {
                x,
                y,
                theta,
                v,
                omega,
            }
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn accepted_telemetry_is_finite_in_range_and_fits(
            n in 1usize..6,
            trust in prop::collection::vec(number(), 0..7),
            predictability in prop::collection::vec(number(), 0..7),
            peers in prop::collection::vec(state(), 0..7),
            estimate in state(),
        ) {
            let report = AgentSnapshot { trust, predictability, peer_estimates: peers, estimate, ..Default::default() };
            if report.validate(n).is_ok() {
                prop_assert_eq!(report.trust.len(), n);
                prop_assert!(report.trust.iter().all(|t| (-1.0..=1.0).contains(t)));
                prop_assert!(report.predictability.iter().all(|p| (-1.0..=1.0).contains(p)));
                // A non-finite number would be written as null; `mode` is
                // null for an honest agent, which is not a number.
                let mut json = serde_json::to_value(&report).unwrap();
                json["mode"] = serde_json::Value::Bool(false);
                prop_assert!(!json.to_string().contains("null"), "{}", json);
            }
        }
    }
}
