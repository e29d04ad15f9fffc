//! Every service and node name of a run, in one place.
//!
//! All service names are `swarm/{run_id}/...`, so two swarms (or two tests)
//! on one machine never open each other's services even if they shared an
//! iceoryx2 root; the per-run config ([`crate::run::iceoryx_config`]) separates
//! their files as well.
//!
//! | service               | pattern   | sender → receiver               |
//! |-----------------------|-----------|---------------------------------|
//! | `sensors`             | pub/sub   | world → agents                  |
//! | `frame`               | pub/sub   | world → camera-localizer        |
//! | `fix`                 | pub/sub   | camera-localizer → agents       |
//! | `clock`               | pub/sub   | world → agents, localizer       |
//! | `tick`                | event     | world → agents, localizer       |
//! | `done`                | event     | agents, localizer → world       |
//! | `agent/{id}/inbox`    | pub/sub   | any agent → agent `id`          |
//! | `agent/{id}/command`  | pub/sub   | agent `id` → world              |

use swarm_common::AgentId;

use crate::run::RunId;

pub fn sensors(run: &RunId) -> String {
    format!("swarm/{run}/sensors")
}

pub fn frame(run: &RunId) -> String {
    format!("swarm/{run}/frame")
}

/// Wakes the localizer once the frame of the tick just announced is in
/// shared memory: the world renders it while the agents step.
pub fn frame_ready(run: &RunId) -> String {
    format!("swarm/{run}/frame-ready")
}

pub fn fix(run: &RunId) -> String {
    format!("swarm/{run}/fix")
}

/// Carries the tick number that the `tick` event announces (see
/// [`crate::wire::WireClock`] for why the number is not the event id).
pub fn clock(run: &RunId) -> String {
    format!("swarm/{run}/clock")
}

pub fn tick(run: &RunId) -> String {
    format!("swarm/{run}/tick")
}

pub fn done(run: &RunId) -> String {
    format!("swarm/{run}/done")
}

pub fn inbox(run: &RunId, agent: AgentId) -> String {
    format!("swarm/{run}/agent/{agent}/inbox")
}

pub fn command(run: &RunId, agent: AgentId) -> String {
    format!("swarm/{run}/agent/{agent}/command")
}

/// Node names: they are what [`crate::health::list_nodes`] reports, and
/// every publisher port is named after its node, which is what the
/// provenance check of commands and inbox messages reads.
pub const WORLD_NODE: &str = "world";
pub const LOCALIZER_NODE: &str = "camera-localizer";

pub fn agent_node(agent: AgentId) -> String {
    format!("agent-{agent}")
}

/// The agent id in a node (or port) name made by [`agent_node`].
pub fn agent_of_node(name: &str) -> Option<AgentId> {
    name.strip_prefix("agent-")?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_is_prefixed_with_the_run() {
        let run = RunId::new("r1").unwrap();
        for name in [
            sensors(&run),
            frame(&run),
            fix(&run),
            clock(&run),
            tick(&run),
            done(&run),
            inbox(&run, 3),
            command(&run, 3),
        ] {
            assert!(name.starts_with("swarm/r1/"), "{name}");
        }
        assert_eq!(inbox(&run, 3), "swarm/r1/agent/3/inbox");
    }

    #[test]
    fn agent_node_names_round_trip() {
        assert_eq!(agent_of_node(&agent_node(42)), Some(42));
        assert_eq!(agent_of_node(WORLD_NODE), None);
        assert_eq!(agent_of_node("agent-x"), None);
    }
}
