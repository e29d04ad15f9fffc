//! Validation of every field a receiver reads from a peer message.
//!
//! Peer messages come from other processes, some of which misbehave on
//! purpose (DESIGN.md, "Misbehaving agents"), and the wire types are plain
//! data that any bit pattern can fill. Before an agent uses a message it
//! passes it through a [`Validator`]; an invalid message is dropped and
//! counted (see [`RejectionCounts`]), never trusted, and never a panic.
//!
//! The checks are the ones the algorithms need to be well defined: a known
//! sender other than self (its index addresses the per-peer tables), the
//! right recipient, a finite state in a physically possible range (the arena
//! plus a 1 m margin, |V| ≤ 10 m/s, |ω| ≤ 50 rad/s, all far beyond what the
//! robot types can do, so honest messages always pass), a trust row of one
//! finite value in [−1, 1] per agent (eq 179 averages it), hops ≤ `hops_cap`
//! (eq 182) and an in-degree ≤ `d_max_in` (eq 196). Whether a message was
//! solicited is the caller's business (it knows whom it asked).
//!
//! Ids map to indices through a sorted `Vec` and binary search: no hashing,
//! so nothing depends on a hasher's seed or iteration order.

use std::fmt;
use swarm_common::types::{AgentId, AgentIndex, PeerState, Request};

/// Margin around the arena within which a reported position is plausible (m).
pub const ARENA_MARGIN: f64 = 1.0;
/// Largest plausible |V| (m/s).
pub const MAX_SPEED: f64 = 10.0;
/// Largest plausible |ω| (rad/s).
pub const MAX_YAW_RATE: f64 = 50.0;

/// Why a peer message was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Rejection {
    /// `from` is not one of the scenario's agent ids.
    UnknownSender,
    /// `from` is this agent's own id (a spoof or a loop).
    FromSelf,
    /// `to` is not this agent.
    WrongRecipient,
    /// A component of the state (x, y, θ, V, ω) is NaN or infinite.
    NonFiniteState,
    /// The position is outside the arena plus [`ARENA_MARGIN`], or |V| >
    /// [`MAX_SPEED`], or |ω| > [`MAX_YAW_RATE`].
    StateOutOfRange,
    /// The trust row does not have one entry per agent.
    TrustRowLength,
    /// A trust entry is non-finite or outside [−1, 1].
    TrustOutOfRange,
    /// Hops to the leader above `hops_cap`.
    HopsOutOfRange,
    /// In-degree above `d_max_in`.
    DegreeOutOfRange,
}

impl Rejection {
    /// Every variant, in declaration order (the order of [`Rejection::index`]).
    pub const ALL: [Rejection; 9] = [
        Rejection::UnknownSender,
        Rejection::FromSelf,
        Rejection::WrongRecipient,
        Rejection::NonFiniteState,
        Rejection::StateOutOfRange,
        Rejection::TrustRowLength,
        Rejection::TrustOutOfRange,
        Rejection::HopsOutOfRange,
        Rejection::DegreeOutOfRange,
    ];

    /// Position in [`Rejection::ALL`], for counter arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// A stable kebab-case name for telemetry and summaries.
    pub fn name(self) -> &'static str {
        match self {
            Rejection::UnknownSender => "unknown-sender",
            Rejection::FromSelf => "from-self",
            Rejection::WrongRecipient => "wrong-recipient",
            Rejection::NonFiniteState => "non-finite-state",
            Rejection::StateOutOfRange => "state-out-of-range",
            Rejection::TrustRowLength => "trust-row-length",
            Rejection::TrustOutOfRange => "trust-out-of-range",
            Rejection::HopsOutOfRange => "hops-out-of-range",
            Rejection::DegreeOutOfRange => "degree-out-of-range",
        }
    }
}

impl fmt::Display for Rejection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::error::Error for Rejection {}

/// How many messages were rejected, per reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectionCounts(pub [u64; Rejection::ALL.len()]);

impl RejectionCounts {
    pub fn record(&mut self, rejection: Rejection) {
        self.0[rejection.index()] += 1;
    }

    pub fn get(&self, rejection: Rejection) -> u64 {
        self.0[rejection.index()]
    }

    pub fn total(&self) -> u64 {
        self.0.iter().sum()
    }
}

/// Checks peer messages addressed to one agent.
#[derive(Debug, Clone)]
pub struct Validator {
    /// `(id, index)` sorted by id; the first occurrence of a duplicated id
    /// wins (scenario validation rejects duplicates anyway).
    ids: Vec<(AgentId, AgentIndex)>,
    agents: usize,
    self_id: AgentId,
    hops_cap: u32,
    d_max_in: u32,
    /// Plausible positions: `[x_min, x_max, y_min, y_max]`.
    bounds: [f64; 4],
}

impl Validator {
    /// `agent_ids` in scenario order (index = position), this agent's id,
    /// the limits, and the arena `[width, height]`.
    pub fn new(
        agent_ids: &[AgentId],
        self_id: AgentId,
        hops_cap: u32,
        d_max_in: u32,
        arena: [f64; 2],
    ) -> Self {
        let mut ids: Vec<(AgentId, AgentIndex)> = agent_ids.iter().copied().zip(0..).collect();
        ids.sort_by_key(|&(id, _)| id); // stable: first occurrence first
        ids.dedup_by_key(|&mut (id, _)| id);
        let [width, height] = arena;
        Self {
            ids,
            agents: agent_ids.len(),
            self_id,
            hops_cap,
            d_max_in,
            bounds: [
                -ARENA_MARGIN,
                width + ARENA_MARGIN,
                -ARENA_MARGIN,
                height + ARENA_MARGIN,
            ],
        }
    }

    /// The index of a known id.
    pub fn index_of(&self, id: AgentId) -> Option<AgentIndex> {
        self.ids
            .binary_search_by_key(&id, |&(id, _)| id)
            .ok()
            .map(|k| self.ids[k].1)
    }

    /// Number of agents (the expected trust-row length).
    pub fn agents(&self) -> usize {
        self.agents
    }

    fn check_addressing(&self, from: AgentId, to: AgentId) -> Result<AgentIndex, Rejection> {
        if from == self.self_id {
            return Err(Rejection::FromSelf);
        }
        let index = self.index_of(from).ok_or(Rejection::UnknownSender)?;
        if to != self.self_id {
            return Err(Rejection::WrongRecipient);
        }
        Ok(index)
    }

    fn check_degree(&self, in_degree: u32) -> Result<(), Rejection> {
        if in_degree > self.d_max_in {
            Err(Rejection::DegreeOutOfRange)
        } else {
            Ok(())
        }
    }

    /// Ok(sender index) if every field is valid; the first failed check
    /// otherwise, in the order of [`Rejection`]'s variants.
    pub fn check_state(&self, msg: &PeerState) -> Result<AgentIndex, Rejection> {
        let index = self.check_addressing(msg.from, msg.to)?;
        let s = &msg.state;
        if !s.is_finite() {
            return Err(Rejection::NonFiniteState);
        }
        let [x_min, x_max, y_min, y_max] = self.bounds;
        let in_arena = (x_min..=x_max).contains(&s.x) && (y_min..=y_max).contains(&s.y);
        if !in_arena || s.v.abs() > MAX_SPEED || s.omega.abs() > MAX_YAW_RATE {
            return Err(Rejection::StateOutOfRange);
        }
        if msg.trust.len() != self.agents {
            return Err(Rejection::TrustRowLength);
        }
        // `contains` is false for NaN; ±∞ are outside the range.
        if !msg.trust.iter().all(|t| (-1.0..=1.0).contains(t)) {
            return Err(Rejection::TrustOutOfRange);
        }
        if msg.hops > self.hops_cap {
            return Err(Rejection::HopsOutOfRange);
        }
        self.check_degree(msg.in_degree)?;
        Ok(index)
    }

    /// Ok(sender index) for a request from a known sender other than self,
    /// addressed to self, with an in-degree ≤ `d_max_in`.
    pub fn check_request(&self, msg: &Request) -> Result<AgentIndex, Rejection> {
        let index = self.check_addressing(msg.from, msg.to)?;
        self.check_degree(msg.in_degree)?;
        Ok(index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::types::RobotState;

    /// Agents 7, 3, 12 (indices 0, 1, 2); this is agent 3; hops_cap 64,
    /// d_max_in 2, arena 3 × 2.25 m.
    fn validator() -> Validator {
        Validator::new(&[7, 3, 12], 3, 64, 2, [3.0, 2.25])
    }

    fn valid_state() -> PeerState {
        PeerState {
            from: 12,
            to: 3,
            tick: 5,
            state: RobotState {
                x: 1.0,
                y: 2.0,
                theta: 0.5,
                v: 0.2,
                omega: -0.4,
            },
            trust: vec![1.0, -1.0, 0.3],
            hops: 2,
            in_degree: 2,
        }
    }

    fn valid_request() -> Request {
        Request {
            from: 7,
            to: 3,
            tick: 5,
            in_degree: 1,
        }
    }

    fn with(f: impl FnOnce(&mut PeerState)) -> Result<AgentIndex, Rejection> {
        let mut msg = valid_state();
        f(&mut msg);
        validator().check_state(&msg)
    }

    #[test]
    fn valid_messages_pass_with_the_sender_index() {
        assert_eq!(validator().check_state(&valid_state()), Ok(2));
        assert_eq!(validator().check_request(&valid_request()), Ok(0));
        // Edges of the plausible range pass.
        assert_eq!(
            with(|m| {
                m.state = RobotState {
                    x: -1.0,
                    y: 3.25,
                    theta: 100.0,
                    v: -10.0,
                    omega: 50.0,
                };
                m.hops = 64;
                m.in_degree = 0;
            }),
            Ok(2)
        );
        assert_eq!(validator().index_of(12), Some(2));
        assert_eq!(validator().index_of(4), None);
        assert_eq!(validator().agents(), 3);
    }

    #[test]
    fn unknown_sender() {
        assert_eq!(with(|m| m.from = 99), Err(Rejection::UnknownSender));
        assert_eq!(with(|m| m.from = 0), Err(Rejection::UnknownSender));
        let req = Request {
            from: 99,
            ..valid_request()
        };
        assert_eq!(
            validator().check_request(&req),
            Err(Rejection::UnknownSender)
        );
    }

    #[test]
    fn from_self() {
        assert_eq!(with(|m| m.from = 3), Err(Rejection::FromSelf));
        let req = Request {
            from: 3,
            ..valid_request()
        };
        assert_eq!(validator().check_request(&req), Err(Rejection::FromSelf));
    }

    #[test]
    fn wrong_recipient() {
        assert_eq!(with(|m| m.to = 7), Err(Rejection::WrongRecipient));
        let req = Request {
            to: 12,
            ..valid_request()
        };
        assert_eq!(
            validator().check_request(&req),
            Err(Rejection::WrongRecipient)
        );
    }

    #[test]
    fn non_finite_state() {
        assert_eq!(
            with(|m| m.state.x = f64::NAN),
            Err(Rejection::NonFiniteState)
        );
        assert_eq!(
            with(|m| m.state.y = f64::INFINITY),
            Err(Rejection::NonFiniteState)
        );
        assert_eq!(
            with(|m| m.state.theta = f64::NAN),
            Err(Rejection::NonFiniteState)
        );
        assert_eq!(
            with(|m| m.state.v = f64::NEG_INFINITY),
            Err(Rejection::NonFiniteState)
        );
        assert_eq!(
            with(|m| m.state.omega = f64::NAN),
            Err(Rejection::NonFiniteState)
        );
    }

    #[test]
    fn state_out_of_range() {
        assert_eq!(with(|m| m.state.x = -1.01), Err(Rejection::StateOutOfRange));
        assert_eq!(with(|m| m.state.x = 4.01), Err(Rejection::StateOutOfRange));
        assert_eq!(with(|m| m.state.y = 3.26), Err(Rejection::StateOutOfRange));
        assert_eq!(with(|m| m.state.y = -1.5), Err(Rejection::StateOutOfRange));
        assert_eq!(with(|m| m.state.v = 10.5), Err(Rejection::StateOutOfRange));
        assert_eq!(
            with(|m| m.state.omega = -51.0),
            Err(Rejection::StateOutOfRange)
        );
    }

    #[test]
    fn trust_row_length() {
        assert_eq!(
            with(|m| {
                m.trust.pop();
            }),
            Err(Rejection::TrustRowLength)
        );
        assert_eq!(with(|m| m.trust.push(1.0)), Err(Rejection::TrustRowLength));
        assert_eq!(with(|m| m.trust.clear()), Err(Rejection::TrustRowLength));
    }

    #[test]
    fn trust_out_of_range() {
        assert_eq!(
            with(|m| m.trust[1] = 1.0001),
            Err(Rejection::TrustOutOfRange)
        );
        assert_eq!(with(|m| m.trust[0] = -1.5), Err(Rejection::TrustOutOfRange));
        assert_eq!(
            with(|m| m.trust[2] = f64::NAN),
            Err(Rejection::TrustOutOfRange)
        );
        assert_eq!(
            with(|m| m.trust[2] = f64::INFINITY),
            Err(Rejection::TrustOutOfRange)
        );
    }

    #[test]
    fn hops_out_of_range() {
        assert_eq!(with(|m| m.hops = 65), Err(Rejection::HopsOutOfRange));
        assert_eq!(with(|m| m.hops = u32::MAX), Err(Rejection::HopsOutOfRange));
    }

    #[test]
    fn degree_out_of_range() {
        assert_eq!(with(|m| m.in_degree = 3), Err(Rejection::DegreeOutOfRange));
        let req = Request {
            in_degree: 3,
            ..valid_request()
        };
        assert_eq!(
            validator().check_request(&req),
            Err(Rejection::DegreeOutOfRange)
        );
    }

    #[test]
    fn rejections_are_counted_by_reason() {
        let mut counts = RejectionCounts::default();
        for r in Rejection::ALL {
            assert_eq!(Rejection::ALL[r.index()], r);
            counts.record(r);
        }
        counts.record(Rejection::FromSelf);
        assert_eq!(counts.get(Rejection::FromSelf), 2);
        assert_eq!(counts.get(Rejection::HopsOutOfRange), 1);
        assert_eq!(counts.total(), 10);
        assert_eq!(Rejection::TrustRowLength.to_string(), "trust-row-length");
    }

    #[test]
    fn duplicate_ids_keep_the_first_index() {
        let v = Validator::new(&[5, 9, 5], 9, 8, 2, [1.0, 1.0]);
        assert_eq!(v.index_of(5), Some(0));
        assert_eq!(v.agents(), 3);
    }
}
