//! What a restarted agent recovers: its trust table, peer estimates,
//! predictability, hops, last links and its own estimate, as of its last
//! checkpoint. Encoded with bincode 2 (serde), versioned and tagged with the
//! run id, so a checkpoint from another run or another format is refused
//! and the agent cold-starts instead. Writing the bytes to disk is the
//! agent process's job.

use serde::{Deserialize, Serialize};
use swarm_common::{AgentId, RobotState};

/// Bumped whenever the layout changes.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Largest checkpoint decoded: 1024 agents' trust tables are ~8 MB.
pub const MAX_CHECKPOINT_BYTES: usize = 16 << 20;

/// Ticks between an agent's checkpoints (deterministic ticks: see
/// [`checkpoint_due`]).
pub const CHECKPOINT_EVERY: u64 = 20;

/// Whether agent `index` checkpoints after its step of `tick`: every
/// [`CHECKPOINT_EVERY`] ticks, from a tick within the first period set by
/// its index. Staggered, so that a swarm's writes spread over the ticks: at
/// 200 agents all writing on one tick (the first among them), that tick's
/// answers came late in realtime.
pub fn checkpoint_due(tick: u64, index: usize) -> bool {
    let offset = index as u64 % CHECKPOINT_EVERY;
    (tick + offset).is_multiple_of(CHECKPOINT_EVERY)
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub version: u32,
    pub run_id: String,
    pub agent: AgentId,
    /// The tick after whose step it was taken.
    pub tick: u64,
    pub own: RobotState,
    pub estimates: Vec<RobotState>,
    pub reported_trust: Vec<Vec<f64>>,
    pub trust: Vec<f64>,
    pub predictability: Vec<f64>,
    pub hops: Vec<u32>,
    pub asked: [Vec<usize>; 2],
    pub sent_to: Vec<usize>,
    pub waypoint: usize,
}

/// Why a checkpoint was not used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CheckpointError {
    #[error("checkpoint is corrupt: {0}")]
    Corrupt(String),
    #[error("checkpoint has version {found}, this agent reads version {CHECKPOINT_VERSION}")]
    Version { found: u32 },
    #[error("checkpoint belongs to run `{found}` / agent {agent}, not to this one")]
    Foreign { found: String, agent: AgentId },
    #[error("checkpoint does not fit this swarm: {0}")]
    Invalid(String),
}

impl Checkpoint {
    pub fn encode(&self) -> Vec<u8> {
        bincode::serde::encode_to_vec(self, bincode::config::standard())
            .expect("checkpoints always encode")
    }

    /// Decodes and checks that the checkpoint is this run's and this agent's.
    pub fn decode(bytes: &[u8], run_id: &str, agent: AgentId) -> Result<Self, CheckpointError> {
        // A damaged length prefix must be an error, not an allocation of
        // exabytes that aborts the agent: no checkpoint is larger than its
        // file, and bincode then refuses lengths past the limit.
        let (cp, _): (Checkpoint, usize) = bincode::serde::decode_from_slice(
            bytes,
            bincode::config::standard().with_limit::<MAX_CHECKPOINT_BYTES>(),
        )
        .map_err(|e| CheckpointError::Corrupt(e.to_string()))?;
        if cp.version != CHECKPOINT_VERSION {
            return Err(CheckpointError::Version { found: cp.version });
        }
        if cp.run_id != run_id || cp.agent != agent {
            return Err(CheckpointError::Foreign {
                found: cp.run_id,
                agent: cp.agent,
            });
        }
        Ok(cp)
    }

    /// Checks that the checkpoint describes a swarm of `n_agents` following
    /// a leader with `n_waypoints` waypoints: every table has one entry per
    /// agent, every number is finite, trust lies in [-1, 1] and
    /// predictability in [-1, 1], and every link names an agent. A checkpoint
    /// that decodes but fails this would crash the agent or poison the
    /// world's results, so it means a cold start.
    pub fn validate(&self, n_agents: usize, n_waypoints: usize) -> Result<(), CheckpointError> {
        let bad = |what: String| Err(CheckpointError::Invalid(what));
        let lengths = [
            ("estimates", self.estimates.len()),
            ("reported_trust", self.reported_trust.len()),
            ("trust", self.trust.len()),
            ("predictability", self.predictability.len()),
            ("hops", self.hops.len()),
        ];
        for (name, len) in lengths {
            if len != n_agents {
                return bad(format!(
                    "{name} has {len} entries, the swarm {n_agents} agents"
                ));
            }
        }
        if let Some((i, row)) = self
            .reported_trust
            .iter()
            .enumerate()
            .find(|(_, r)| r.len() != n_agents)
        {
            return bad(format!(
                "reported_trust row {i} has {} entries, the swarm {n_agents} agents",
                row.len()
            ));
        }
        if !self.own.is_finite() {
            return bad("its own estimate is not finite".into());
        }
        if let Some(i) = self.estimates.iter().position(|s| !s.is_finite()) {
            return bad(format!("estimate {i} is not finite"));
        }
        let in_range = |v: f64, lo: f64, hi: f64| v.is_finite() && (lo..=hi).contains(&v);
        if let Some(i) = self.trust.iter().position(|&t| !in_range(t, -1.0, 1.0)) {
            return bad(format!("trust {i} is {}, not in [-1, 1]", self.trust[i]));
        }
        for (i, row) in self.reported_trust.iter().enumerate() {
            if let Some(j) = row.iter().position(|&t| !in_range(t, -1.0, 1.0)) {
                return bad(format!(
                    "reported_trust[{i}][{j}] is {}, not in [-1, 1]",
                    row[j]
                ));
            }
        }
        if let Some(i) = self
            .predictability
            .iter()
            .position(|&p| !in_range(p, -1.0, 1.0))
        {
            return bad(format!(
                "predictability {i} is {}, not in [-1, 1]",
                self.predictability[i]
            ));
        }
        let links = self.asked[0]
            .iter()
            .chain(&self.asked[1])
            .chain(&self.sent_to);
        if let Some(j) = links.copied().find(|&j| j >= n_agents) {
            return bad(format!("a link names agent index {j} of {n_agents}"));
        }
        if self.waypoint > n_waypoints {
            return bad(format!(
                "waypoint {} of a path of {n_waypoints}",
                self.waypoint
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::{Agent, AgentConfig};
    use swarm_common::scenario::Scenario;

    #[test]
    fn checkpoints_are_staggered_over_the_ticks_every_period_apart() {
        let agents = 200;
        for index in 0..agents {
            let ticks: Vec<u64> = (0..200).filter(|&t| checkpoint_due(t, index)).collect();
            assert!(ticks[0] < CHECKPOINT_EVERY, "agent #{index}: {ticks:?}");
            assert!(
                ticks.windows(2).all(|w| w[1] - w[0] == CHECKPOINT_EVERY),
                "agent #{index}: {ticks:?}"
            );
        }
        // Every tick's writers are a twentieth of the swarm.
        for tick in 0..CHECKPOINT_EVERY * 3 {
            let writers = (0..agents).filter(|&i| checkpoint_due(tick, i)).count();
            assert_eq!(writers, agents / CHECKPOINT_EVERY as usize, "tick {tick}");
        }
    }

    fn checkpoint() -> Checkpoint {
        let s = Scenario::grid(3, 1).unwrap();
        Agent::new(AgentConfig::from_scenario(&s, 2).unwrap()).checkpoint("run-a", 40)
    }

    #[test]
    fn a_checkpoint_round_trips() {
        let cp = checkpoint();
        assert_eq!(Checkpoint::decode(&cp.encode(), "run-a", 2), Ok(cp));
    }

    #[test]
    fn a_fitting_checkpoint_is_valid() {
        assert_eq!(checkpoint().validate(3, 1), Ok(()));
    }

    #[test]
    fn checkpoints_that_decode_but_do_not_fit_are_invalid() {
        let cp = checkpoint();
        let broken: Vec<(&str, Checkpoint)> = vec![
            ("short trust row", {
                let mut c = cp.clone();
                c.trust.pop();
                c
            }),
            ("short reported row", {
                let mut c = cp.clone();
                c.reported_trust[1].pop();
                c
            }),
            ("NaN trust", {
                let mut c = cp.clone();
                c.trust[0] = f64::NAN;
                c
            }),
            ("trust above 1", {
                let mut c = cp.clone();
                c.reported_trust[2][0] = 1.5;
                c
            }),
            ("infinite estimate", {
                let mut c = cp.clone();
                c.estimates[1].x = f64::INFINITY;
                c
            }),
            ("NaN own estimate", {
                let mut c = cp.clone();
                c.own.theta = f64::NAN;
                c
            }),
            ("predictability below -1", {
                let mut c = cp.clone();
                c.predictability[2] = -1.1;
                c
            }),
            ("link past the swarm", {
                let mut c = cp.clone();
                c.sent_to.push(3);
                c
            }),
            ("waypoint past the path", {
                let mut c = cp.clone();
                c.waypoint = 2;
                c
            }),
            ("wrong number of hops", {
                let mut c = cp.clone();
                c.hops.push(1);
                c
            }),
        ];
        for (what, c) in broken {
            let back = Checkpoint::decode(&c.encode(), "run-a", 2).unwrap();
            assert!(
                matches!(back.validate(3, 1), Err(CheckpointError::Invalid(_))),
                "{what}"
            );
        }
    }

    #[test]
    fn a_checkpoint_that_does_not_fit_means_a_cold_start() {
        let s = Scenario::grid(3, 1).unwrap();
        let config = AgentConfig::from_scenario(&s, 2).unwrap();
        let mut bad = checkpoint();
        bad.reported_trust[0].truncate(1);
        bad.trust[1] = f64::NAN;
        let cold = Agent::restarted(config.clone(), None, 40).checkpoint("run-a", 40);
        let restored = Agent::restarted(config, Some(&bad), 40).checkpoint("run-a", 40);
        assert_eq!(restored, cold);
    }

    #[test]
    fn corrupt_foreign_and_old_checkpoints_are_refused() {
        let cp = checkpoint();
        let bytes = cp.encode();
        assert!(matches!(
            Checkpoint::decode(&bytes[..bytes.len() / 2], "run-a", 2),
            Err(CheckpointError::Corrupt(_))
        ));
        assert!(matches!(
            Checkpoint::decode(&bytes, "run-b", 2),
            Err(CheckpointError::Foreign { .. })
        ));
        assert!(matches!(
            Checkpoint::decode(&bytes, "run-a", 3),
            Err(CheckpointError::Foreign { .. })
        ));
        let old = Checkpoint {
            version: CHECKPOINT_VERSION + 1,
            ..cp
        };
        assert_eq!(
            Checkpoint::decode(&old.encode(), "run-a", 2),
            Err(CheckpointError::Version {
                found: CHECKPOINT_VERSION + 1
            })
        );
    }
}

/// Property tests: whatever the bytes, decoding and validating a checkpoint
/// returns a usable checkpoint or an error, and an agent restarted from
/// whatever passed never panics.
#[cfg(test)]
mod properties {
    use super::*;
    use crate::node::{Agent, AgentConfig};
    use proptest::prelude::*;
    use swarm_common::scenario::Scenario;

    fn valid() -> (AgentConfig, Vec<u8>) {
        let s = Scenario::grid(3, 1).unwrap();
        let config = AgentConfig::from_scenario(&s, 2).unwrap();
        let bytes = Agent::new(config.clone()).checkpoint("run-a", 40).encode();
        (config, bytes)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn damaged_checkpoints_are_refused_or_restore_safely(
            flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
            cut in any::<prop::sample::Index>(),
            truncate in any::<bool>(),
        ) {
            let (config, mut bytes) = valid();
            for (at, value) in flips {
                let i = at.index(bytes.len());
                bytes[i] = value;
            }
            if truncate {
                bytes.truncate(cut.index(bytes.len()));
            }
            if let Ok(cp) = Checkpoint::decode(&bytes, "run-a", 2) {
                let n_waypoints = config.waypoints.len();
                if cp.validate(3, n_waypoints).is_ok() {
                    prop_assert!(cp.trust.iter().all(|t| t.is_finite()));
                    let agent = Agent::restarted(config, Some(&cp), 41);
                    prop_assert_eq!(agent.checkpoint("run-a", 41).trust, cp.trust);
                } else {
                    // Refused: a cold start, exactly as without a checkpoint.
                    let cold = Agent::restarted(config.clone(), None, 41).checkpoint("run-a", 41);
                    let restored = Agent::restarted(config, Some(&cp), 41).checkpoint("run-a", 41);
                    prop_assert_eq!(restored, cold);
                }
            }
        }
    }
}
