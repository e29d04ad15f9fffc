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

/// Ticks between checkpoints (deterministic ticks: k % EVERY == 0).
pub const CHECKPOINT_EVERY: u64 = 20;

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
}

impl Checkpoint {
    pub fn encode(&self) -> Vec<u8> {
        bincode::serde::encode_to_vec(self, bincode::config::standard())
            .expect("checkpoints always encode")
    }

    /// Decodes and checks that the checkpoint is this run's and this agent's.
    pub fn decode(bytes: &[u8], run_id: &str, agent: AgentId) -> Result<Self, CheckpointError> {
        let (cp, _): (Checkpoint, usize) =
            bincode::serde::decode_from_slice(bytes, bincode::config::standard())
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::{Agent, AgentConfig};
    use swarm_common::scenario::Scenario;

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
