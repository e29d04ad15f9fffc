//! The compact JSON the page receives on `/events`.
//!
//! A full `TickSnapshot` carries every agent's estimate of every robot (N²
//! poses plus counters), which the page never shows at once. A frame carries
//! what is drawn for everyone (true poses, links, modes, the mean trust each
//! robot receives) and the full detail of one agent only: the one the page
//! has selected (`/events?focus=ID`). Positions are rounded to 0.1 mm,
//! angles to 1 mrad and trust to 0.001, far below what a canvas can show.

use serde::Serialize;
use swarm_common::results::AgentCounters;
use swarm_common::scenario::Target;
use swarm_common::snapshot::{AgentSnapshot, TickSnapshot};
use swarm_common::{AgentId, RobotState};

/// Something that happened, numbered so a page that reconnects can drop the
/// entries it already has.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogEntry {
    pub seq: u64,
    pub tick: u64,
    /// The snapshot's event kinds (kill, restart, rejoin, ...) or "contact".
    pub kind: String,
    /// A robot id, or a process name such as "localizer".
    pub id: Target,
    /// The other robot of a contact.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub other: Option<AgentId>,
    /// The event's extra words, e.g. a misbehaviour mode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
}

#[derive(Serialize)]
pub struct Frame<'a> {
    pub tick: u64,
    pub t: f64,
    /// How many snapshots were published so far; the page sees ticks that
    /// the server skipped for it as a gap.
    pub published: u64,
    /// `[x, y, θ]` per robot, in `scenario.agent_ids()` order.
    pub truth: Vec<[f64; 3]>,
    pub agents: Vec<Option<AgentLinks<'a>>>,
    /// Mean trust the other reporting agents have in each robot; None when
    /// no other agent reported.
    pub trust_in: Vec<Option<f64>>,
    pub contacts: &'a [(AgentId, AgentId)],
    /// Log entries this client has not been sent yet.
    pub events: &'a [LogEntry],
    pub focus: Option<Focus<'a>>,
}

#[derive(Serialize)]
pub struct AgentLinks<'a> {
    pub mode: Option<&'a str>,
    pub hops: u32,
    pub asked: &'a [AgentId],
    pub sent: &'a [AgentId],
}

/// Everything one agent reported, for the selected robot.
#[derive(Serialize)]
pub struct Focus<'a> {
    pub id: AgentId,
    pub trust: Vec<f64>,
    pub pred: Vec<f64>,
    /// Its estimate of every robot's `[x, y, θ]`.
    pub est: Vec<[f64; 3]>,
    pub counters: &'a AgentCounters,
}

/// Rounds to `per_unit`ths; dividing (not multiplying by a step) gives the
/// f64 nearest the decimal, so it prints short.
fn round_to(value: f64, per_unit: f64) -> f64 {
    (value * per_unit).round() / per_unit
}

fn pose(state: &RobotState) -> [f64; 3] {
    [
        round_to(state.x, 1e4),
        round_to(state.y, 1e4),
        round_to(state.theta, 1e3),
    ]
}

fn trust_in_each(agents: &[Option<AgentSnapshot>], robots: usize) -> Vec<Option<f64>> {
    (0..robots)
        .map(|target| {
            let (sum, count) = agents
                .iter()
                .enumerate()
                .filter(|(observer, _)| *observer != target)
                .filter_map(|(_, agent)| agent.as_ref()?.trust.get(target))
                .fold((0.0, 0usize), |(sum, count), t| (sum + t, count + 1));
            (count > 0).then(|| round_to(sum / count as f64, 1e3))
        })
        .collect()
}

/// Encodes one frame for a client that selected `focus` (an agent id).
pub fn encode(
    snap: &TickSnapshot,
    ids: &[AgentId],
    published: u64,
    events: &[LogEntry],
    focus: Option<AgentId>,
) -> String {
    let focus = focus.and_then(|id| {
        let index = ids.iter().position(|&other| other == id)?;
        let agent = snap.agents.get(index)?.as_ref()?;
        Some(Focus {
            id,
            trust: agent.trust.iter().map(|t| round_to(*t, 1e3)).collect(),
            pred: agent
                .predictability
                .iter()
                .map(|p| round_to(*p, 1e3))
                .collect(),
            est: agent.peer_estimates.iter().map(pose).collect(),
            counters: &agent.counters,
        })
    });
    let frame = Frame {
        tick: snap.tick,
        t: round_to(snap.time_s, 1e4),
        published,
        truth: snap.truth.iter().map(pose).collect(),
        agents: snap
            .agents
            .iter()
            .map(|agent| {
                agent.as_ref().map(|a| AgentLinks {
                    mode: a.mode.as_deref(),
                    hops: a.hops,
                    asked: &a.asked,
                    sent: &a.sent_to,
                })
            })
            .collect(),
        trust_in: trust_in_each(&snap.agents, snap.truth.len()),
        contacts: &snap.contacts,
        events,
        focus,
    };
    serde_json::to_string(&frame).expect("a frame of plain numbers and strings always encodes")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agent(trust: Vec<f64>) -> AgentSnapshot {
        let n = trust.len();
        AgentSnapshot {
            mode: None,
            estimate: RobotState::default(),
            hops: 1,
            trust,
            predictability: vec![0.5; n],
            peer_estimates: vec![
                RobotState {
                    x: 1.234_567_89,
                    ..RobotState::default()
                };
                n
            ],
            asked: vec![2],
            sent_to: vec![3],
            counters: AgentCounters::default(),
        }
    }

    #[test]
    fn trust_in_averages_the_other_reporting_agents_only() {
        let agents = vec![
            Some(agent(vec![1.0, -0.5, 1.0])),
            Some(agent(vec![0.0, 1.0, 0.5])),
            None,
        ];
        let means = trust_in_each(&agents, 3);
        // Robot 0: only agent 1 counts (agent 0 is itself, agent 2 is dead).
        assert_eq!(means, vec![Some(0.0), Some(-0.5), Some(0.75)]);
        assert_eq!(trust_in_each(&[Some(agent(vec![1.0]))], 1), vec![None]);
    }

    #[test]
    fn focus_carries_the_selected_agent_and_rounds() {
        let snap = TickSnapshot {
            tick: 7,
            time_s: 0.35,
            truth: vec![RobotState::default(); 2],
            agents: vec![Some(agent(vec![1.0, -0.123_456])), None],
            events: vec![],
            contacts: vec![(1, 2)],
        };
        let json: serde_json::Value =
            serde_json::from_str(&encode(&snap, &[1, 2], 8, &[], Some(1))).unwrap();
        assert_eq!(json["tick"], 7);
        assert_eq!(json["focus"]["id"], 1);
        assert_eq!(json["focus"]["trust"][1].as_f64().unwrap(), -0.123);
        assert_eq!(json["focus"]["est"][0][0].as_f64().unwrap(), 1.2346);
        assert_eq!(json["agents"][0]["sent"][0], 3);
        assert!(json["agents"][1].is_null());
        assert_eq!(json["contacts"][0], serde_json::json!([1, 2]));
        // A dead agent cannot be the focus: the frame says so with null.
        let dead: serde_json::Value =
            serde_json::from_str(&encode(&snap, &[1, 2], 8, &[], Some(2))).unwrap();
        assert!(dead["focus"].is_null());
    }
}
