//! `[links]`: faults on the peer links (states and requests between
//! agents), as the scenario, the command line and `swarm ctl` give them.
//! The decisions themselves are `agent::linkfault`'s; this is only what is
//! asked for, in scenario units (probabilities, ticks, seconds).
//!
//! Every link (sender → receiver) gets the same parameters and its own,
//! independent draws, so "30 % loss" means each message on each link is
//! lost with probability 0.3.

use crate::AgentId;
use serde::{Deserialize, Serialize};

/// Longest delay plus jitter a message may get (ticks): a held message
/// stays bounded, and past a few ticks a state is stale anyway.
pub const MAX_DELAY_TICKS: u32 = 100;

/// Most partitions in one scenario.
pub const MAX_PARTITIONS: usize = 64;

/// The link faults of a run; the default is a perfect radio.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkFaults {
    /// Probability that a message is lost, independently of every other.
    pub loss: f64,
    /// Bursty loss (Gilbert–Elliott), on top of `loss`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub burst: Option<Burst>,
    /// Ticks every message arrives later than it would (0: on time, read
    /// the tick after it was sent).
    pub delay: u32,
    /// Further ticks of delay, drawn uniformly from 0..=jitter per message.
    pub jitter: u32,
    /// Probability that a message arrives twice.
    pub duplicate: f64,
    /// Probability that a message is held one tick more, so that it arrives
    /// together with (after) the next one on its link.
    pub reorder: f64,
    /// Sets of robots cut off from each other for a time.
    pub partitions: Vec<Partition>,
}

/// Gilbert–Elliott loss: every link is in a good or a bad state, which
/// changes from tick to tick with the given probabilities; a message is
/// lost with the loss probability of its link's state at its tick.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Burst {
    /// P(good → bad) per tick.
    pub enter_bad: f64,
    /// P(bad → good) per tick; the mean burst lasts 1 / leave_bad ticks.
    pub leave_bad: f64,
    /// Loss probability in the good state.
    #[serde(default)]
    pub loss_good: f64,
    /// Loss probability in the bad state.
    #[serde(default = "one")]
    pub loss_bad: f64,
}

fn one() -> f64 {
    1.0
}

impl Burst {
    /// Parses the command line's `ENTER,LEAVE[,LOSS_BAD]` (loss in the
    /// good state 0, in the bad one 1 unless given).
    pub fn parse_flag(text: &str) -> Result<Self, String> {
        let numbers: Vec<f64> = text
            .split(',')
            .map(|p| {
                p.trim()
                    .parse()
                    .map_err(|_| format!("`{text}`: `{p}` is not a probability"))
            })
            .collect::<Result<_, _>>()?;
        match numbers[..] {
            [enter_bad, leave_bad] | [enter_bad, leave_bad, _] => Ok(Self {
                enter_bad,
                leave_bad,
                loss_good: 0.0,
                loss_bad: numbers.get(2).copied().unwrap_or(1.0),
            }),
            _ => Err(format!("`{text}`: expected ENTER,LEAVE[,LOSS_BAD]")),
        }
    }

    /// The long-run fraction of messages lost: the stationary share of the
    /// bad state times its loss, plus the good state's.
    pub fn mean_loss(&self) -> f64 {
        let total = self.enter_bad + self.leave_bad;
        let bad = if total > 0.0 {
            self.enter_bad / total
        } else {
            0.0
        };
        bad * self.loss_bad + (1.0 - bad) * self.loss_good
    }
}

/// Robots `a` cut off from robots `b` (both directions, states and
/// requests) for the messages sent from `from` until `until` (s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Partition {
    pub a: Vec<AgentId>,
    /// Empty: every robot not in `a`.
    #[serde(default)]
    pub b: Vec<AgentId>,
    /// Scenario time (s) of the first message cut.
    pub from: f64,
    /// Scenario time (s) from which messages pass again.
    pub until: f64,
}

impl Partition {
    /// The first tick cut and the first tick healed again.
    pub fn ticks(&self, dt: f64) -> (u64, u64) {
        (
            (self.from / dt).round() as u64,
            (self.until / dt).round() as u64,
        )
    }

    /// Whether the link between `x` and `y` (either direction) crosses the cut.
    pub fn separates(&self, x: AgentId, y: AgentId) -> bool {
        let in_b = |id: AgentId| {
            if self.b.is_empty() {
                !self.a.contains(&id)
            } else {
                self.b.contains(&id)
            }
        };
        (self.a.contains(&x) && in_b(y)) || (self.a.contains(&y) && in_b(x))
    }

    /// Parses the command line's `A|B@FROM-UNTIL` (`1,2|3,4@5-10`) or
    /// `A@FROM-UNTIL` (A cut off from every other robot).
    pub fn parse_flag(text: &str) -> Result<Self, String> {
        let (sets, window) = text
            .split_once('@')
            .ok_or_else(|| format!("`{text}`: expected A|B@FROM-UNTIL, e.g. 1,2|3,4@5-10"))?;
        let ids = |list: &str| -> Result<Vec<AgentId>, String> {
            list.split(',')
                .map(|id| {
                    id.trim()
                        .parse()
                        .map_err(|_| format!("`{text}`: `{id}` is not a robot id"))
                })
                .collect()
        };
        let (a, b) = match sets.split_once('|') {
            Some((a, b)) => (ids(a)?, ids(b)?),
            None => (ids(sets)?, Vec::new()),
        };
        let (from, until) = window
            .split_once('-')
            .ok_or_else(|| format!("`{text}`: `{window}` is not FROM-UNTIL in seconds"))?;
        let seconds = |s: &str| {
            s.trim()
                .parse::<f64>()
                .map_err(|_| format!("`{text}`: `{s}` is not a number of seconds"))
        };
        Ok(Self {
            a,
            b,
            from: seconds(from)?,
            until: seconds(until)?,
        })
    }

    /// The partition as the command line writes it.
    pub fn describe(&self) -> String {
        let list = |ids: &[AgentId]| {
            ids.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(",")
        };
        if self.b.is_empty() {
            format!("{}@{}-{}", list(&self.a), self.from, self.until)
        } else {
            format!(
                "{}|{}@{}-{}",
                list(&self.a),
                list(&self.b),
                self.from,
                self.until
            )
        }
    }
}

impl LinkFaults {
    /// Whether any fault is configured (without, links are perfect and the
    /// run is bit for bit what it was before link faults existed).
    pub fn any(&self) -> bool {
        self.loss > 0.0
            || self.burst.is_some()
            || self.delay > 0
            || self.jitter > 0
            || self.duplicate > 0.0
            || self.reorder > 0.0
            || !self.partitions.is_empty()
    }

    /// Range problems as (dotted key below `links`, message); cross checks
    /// against the robots are the scenario's.
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        let mut probability = |key: &str, p: f64| {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                out.push((
                    key.to_string(),
                    format!("must be a probability, 0 ≤ p ≤ 1 (got {p})"),
                ));
            }
        };
        probability("loss", self.loss);
        probability("duplicate", self.duplicate);
        probability("reorder", self.reorder);
        if let Some(b) = &self.burst {
            probability("burst.enter_bad", b.enter_bad);
            probability("burst.leave_bad", b.leave_bad);
            probability("burst.loss_good", b.loss_good);
            probability("burst.loss_bad", b.loss_bad);
        }
        let most = u64::from(self.delay) + u64::from(self.jitter) + 1;
        if most > u64::from(MAX_DELAY_TICKS) {
            out.push((
                "delay".into(),
                format!(
                    "delay + jitter + reordering may hold a message at most {MAX_DELAY_TICKS} ticks (got {} + {} + 1)",
                    self.delay, self.jitter
                ),
            ));
        }
        if self.partitions.len() > MAX_PARTITIONS {
            out.push((
                "partitions".into(),
                format!("at most {MAX_PARTITIONS} partitions are allowed"),
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_flags_parse_and_refuse_nonsense() {
        let p = Partition::parse_flag("1,2|3,4,5@5-10").unwrap();
        assert_eq!(
            (&p.a[..], &p.b[..], p.from, p.until),
            (&[1, 2][..], &[3, 4, 5][..], 5.0, 10.0)
        );
        assert_eq!(Partition::parse_flag(&p.describe()), Ok(p));
        let p = Partition::parse_flag("7@0.5-2.5").unwrap();
        assert_eq!(Partition::parse_flag(&p.describe()), Ok(p.clone()));
        assert_eq!((p.a, p.b, p.from, p.until), (vec![7], vec![], 0.5, 2.5));
        for bad in ["1,2|3", "1,x|3@1-2", "1|2@1", "1|2@a-2"] {
            assert!(Partition::parse_flag(bad).is_err(), "{bad}");
        }
        let b = Burst::parse_flag("0.1,0.4").unwrap();
        assert_eq!(
            (b.enter_bad, b.leave_bad, b.loss_good, b.loss_bad),
            (0.1, 0.4, 0.0, 1.0)
        );
        assert_eq!(Burst::parse_flag("0.1, 0.4, 0.5").unwrap().loss_bad, 0.5);
        assert!((b.mean_loss() - 0.2).abs() < 1e-12);
        for bad in ["0.1", "0.1,x", "1,2,3,4"] {
            assert!(Burst::parse_flag(bad).is_err(), "{bad}");
        }
    }
}
