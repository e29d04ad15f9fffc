//! `[links]`: faults on the peer links (states and requests between
//! agents), as the scenario, the command line and `swarm ctl` give them.
//! The decisions themselves are `agent::linkfault`'s; this is only what is
//! asked for, in scenario units (probabilities, ticks, seconds).
//!
//! Every link (sender → receiver) gets the top-level parameters and its
//! own, independent draws, so "30 % loss" means each message on each link
//! is lost with probability 0.3. [`LinkOverride`]s change the parameters
//! of some links (`from` → `to`) for a time window: a bad radio between two
//! robots, or the whole radio getting worse at t = 10 s. `swarm ctl RUN
//! links` adds overrides to a running swarm ([`LiveLinks`]).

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
    /// Other parameters for some links, some of the time; later entries
    /// win over earlier ones.
    #[serde(rename = "override", skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<LinkOverride>,
}

/// The parameters of one link at one tick: what a message on it meets.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkSettings {
    pub loss: f64,
    pub burst: Option<Burst>,
    pub delay: u32,
    pub jitter: u32,
    pub duplicate: f64,
    pub reorder: f64,
}

/// Parameters for the links from robots `from` to robots `to` (empty: any
/// robot) while the scenario time is in `start..end` (s); a parameter not
/// given keeps its value from the top level (or an earlier override).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkOverride {
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub from: Vec<AgentId>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub to: Vec<AgentId>,
    /// Scenario time (s) of the first message it applies to.
    pub start: f64,
    /// Scenario time (s) from which it no longer applies; None: never.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub end: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub loss: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub burst: Option<Burst>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delay: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jitter: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duplicate: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reorder: Option<f64>,
}

impl LinkOverride {
    /// Whether it applies to the message `from` sent `to` at `tick`.
    pub fn covers(&self, from: AgentId, to: AgentId, tick: u64, dt: f64) -> bool {
        let time = tick as f64 * dt;
        (self.from.is_empty() || self.from.contains(&from))
            && (self.to.is_empty() || self.to.contains(&to))
            && time >= self.start - dt / 2.0
            && self.end.is_none_or(|end| time < end - dt / 2.0)
    }

    /// `settings` with this override's parameters put in.
    pub fn apply(&self, settings: &mut LinkSettings) {
        let s = settings;
        s.loss = self.loss.unwrap_or(s.loss);
        s.burst = self.burst.or(s.burst);
        s.delay = self.delay.unwrap_or(s.delay);
        s.jitter = self.jitter.unwrap_or(s.jitter);
        s.duplicate = self.duplicate.unwrap_or(s.duplicate);
        s.reorder = self.reorder.unwrap_or(s.reorder);
    }

    /// Whether it sets no parameter (then it changes nothing).
    pub fn is_empty(&self) -> bool {
        self.loss.is_none()
            && self.burst.is_none()
            && self.delay.is_none()
            && self.jitter.is_none()
            && self.duplicate.is_none()
            && self.reorder.is_none()
    }

    /// Parses `swarm ctl`'s words: `[FROM->TO] KEY=VALUE...`, FROM and TO a
    /// robot id or `*`, keys `loss`, `burst` (ENTER,LEAVE[,LOSS_BAD]),
    /// `delay`, `jitter`, `duplicate`, `reorder`. Ranges are checked too.
    pub fn parse_words(words: &[&str]) -> Result<Self, String> {
        let mut out = Self::default();
        let mut rest = words;
        if let Some((first, tail)) = words.split_first()
            && let Some((from, to)) = first.split_once("->")
        {
            let end = |w: &str| -> Result<Vec<AgentId>, String> {
                match w.trim() {
                    "*" => Ok(Vec::new()),
                    id => id
                        .parse()
                        .map(|id| vec![id])
                        .map_err(|_| format!("`{id}` is not a robot id or `*`")),
                }
            };
            out.from = end(from)?;
            out.to = end(to)?;
            rest = tail;
        }
        for word in rest {
            let (key, value) = word
                .split_once('=')
                .ok_or_else(|| format!("`{word}`: expected KEY=VALUE"))?;
            let number = |v: &str| {
                v.parse::<f64>()
                    .map_err(|_| format!("`{word}`: `{v}` is not a number"))
            };
            let ticks = |v: &str| {
                v.parse::<u32>()
                    .map_err(|_| format!("`{word}`: `{v}` is not a number of ticks"))
            };
            match key {
                "loss" => out.loss = Some(number(value)?),
                "burst" => out.burst = Some(Burst::parse_flag(value)?),
                "delay" => out.delay = Some(ticks(value)?),
                "jitter" => out.jitter = Some(ticks(value)?),
                "duplicate" => out.duplicate = Some(number(value)?),
                "reorder" => out.reorder = Some(number(value)?),
                _ => {
                    return Err(format!(
                        "`{key}`: expected loss, burst, delay, jitter, duplicate or reorder"
                    ));
                }
            }
        }
        if out.is_empty() {
            return Err("no link parameter given (e.g. loss=0.3 delay=2)".into());
        }
        if let Some((key, message)) = out.problems(&LinkSettings::default()).first() {
            return Err(format!("{key} {message}"));
        }
        Ok(out)
    }

    /// Parses the command line's `[FROM->TO] KEY=VALUE...[@START-[END]]`,
    /// e.g. `2->* loss=1@3-6` (robot 2's links dead from 3 s to 6 s).
    pub fn parse_flag(text: &str) -> Result<Self, String> {
        let (words, window) = match text.rsplit_once('@') {
            Some((words, window)) => (words, Some(window)),
            None => (text, None),
        };
        let words: Vec<&str> = words.split_whitespace().collect();
        let mut out = Self::parse_words(&words).map_err(|e| format!("`{text}`: {e}"))?;
        if let Some(window) = window {
            let (start, end) = window
                .split_once('-')
                .ok_or_else(|| format!("`{text}`: `{window}` is not START-[END] in seconds"))?;
            let seconds = |s: &str| {
                s.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("`{text}`: `{s}` is not a number of seconds"))
            };
            out.start = seconds(start)?;
            out.end = (!end.trim().is_empty()).then(|| seconds(end)).transpose()?;
        }
        Ok(out)
    }

    /// The override as `swarm ctl` writes it (without the time window).
    pub fn describe(&self) -> String {
        let end = |ids: &[AgentId]| match ids {
            [] => "*".to_string(),
            ids => ids
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(","),
        };
        let mut words = Vec::new();
        if !(self.from.is_empty() && self.to.is_empty()) {
            words.push(format!("{}->{}", end(&self.from), end(&self.to)));
        }
        if let Some(v) = self.loss {
            words.push(format!("loss={v}"));
        }
        if let Some(b) = self.burst {
            words.push(format!(
                "burst={},{},{}",
                b.enter_bad, b.leave_bad, b.loss_bad
            ));
        }
        if let Some(v) = self.delay {
            words.push(format!("delay={v}"));
        }
        if let Some(v) = self.jitter {
            words.push(format!("jitter={v}"));
        }
        if let Some(v) = self.duplicate {
            words.push(format!("duplicate={v}"));
        }
        if let Some(v) = self.reorder {
            words.push(format!("reorder={v}"));
        }
        words.join(" ")
    }

    /// Range problems as (key, message), on top of `base` for what it
    /// does not set (the delay bound is on the sum).
    pub fn problems(&self, base: &LinkSettings) -> Vec<(String, String)> {
        let mut settings = *base;
        self.apply(&mut settings);
        let mut out = settings.problems();
        let ends_after_start = |end: f64| end > self.start;
        if self.end.is_some_and(|end| !ends_after_start(end)) || !self.start.is_finite() {
            out.push((
                "end".into(),
                format!("must be after start ({} s), got {:?}", self.start, self.end),
            ));
        }
        out
    }
}

/// The overrides `swarm ctl RUN links` added to a running swarm, newest
/// last, at most [`MAX_LIVE_LINKS`]; they apply to the messages sent from the
/// tick an agent learns of them, on top of the scenario's.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LiveLinks {
    pub overrides: Vec<LinkOverride>,
}

/// Most live overrides at a time: they travel with every sensor sample.
pub const MAX_LIVE_LINKS: usize = 8;

impl LiveLinks {
    /// Adds `o` last (so it wins), dropping an earlier one for the same
    /// links; refuses more than [`MAX_LIVE_LINKS`] and an override of more
    /// than one robot on a side (the wire carries one id or any).
    pub fn add(&mut self, o: LinkOverride) -> Result<(), String> {
        if o.from.len() > 1 || o.to.len() > 1 {
            return Err("a live override names one robot or `*` on each side".into());
        }
        if let Some(i) = self
            .overrides
            .iter()
            .position(|old| old.from == o.from && old.to == o.to)
        {
            self.overrides.remove(i);
        }
        if self.overrides.len() == MAX_LIVE_LINKS {
            return Err(format!(
                "at most {MAX_LIVE_LINKS} live link overrides; `links reset` clears them"
            ));
        }
        self.overrides.push(o);
        Ok(())
    }
}

/// Gilbert–Elliott loss: every link is in a good or a bad state, which
/// changes from tick to tick with the given probabilities; a message is
/// lost with the loss probability of its link's state at its tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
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
        self.base().any() || !self.partitions.is_empty() || !self.overrides.is_empty()
    }

    /// The top-level parameters, before overrides.
    pub fn base(&self) -> LinkSettings {
        LinkSettings {
            loss: self.loss,
            burst: self.burst,
            delay: self.delay,
            jitter: self.jitter,
            duplicate: self.duplicate,
            reorder: self.reorder,
        }
    }

    /// The parameters of the link `from` → `to` for a message sent at `tick`.
    pub fn settings(&self, from: AgentId, to: AgentId, tick: u64, dt: f64) -> LinkSettings {
        let mut s = self.base();
        for o in self
            .overrides
            .iter()
            .filter(|o| o.covers(from, to, tick, dt))
        {
            o.apply(&mut s);
        }
        s
    }

    /// Range problems as (dotted key below `links`, message), overrides
    /// aside ([`LinkOverride::problems`]); cross checks against the robots
    /// are the scenario's.
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut out = self.base().problems();
        if self.partitions.len() > MAX_PARTITIONS {
            out.push((
                "partitions".into(),
                format!("at most {MAX_PARTITIONS} partitions are allowed"),
            ));
        }
        // Only worth saying when each override alone is within the bound.
        let each_fine = (self.overrides.iter()).all(|o| o.problems(&self.base()).is_empty());
        if !self.overrides.is_empty()
            && each_fine
            && let Some(message) = stacked_delay_problem(&self.longest_hold(&[]))
        {
            out.push(("override".into(), message));
        }
        out
    }

    /// The longest delay and jitter any message may meet: the top level's
    /// and every override's (scenario and `live`), as if all stacked.
    pub fn longest_hold(&self, live: &[LinkOverride]) -> LinkSettings {
        let mut worst = self.base();
        for o in self.overrides.iter().chain(live) {
            worst.delay = worst.delay.max(o.delay.unwrap_or(0));
            worst.jitter = worst.jitter.max(o.jitter.unwrap_or(0));
        }
        worst
    }
}

/// Overlapping overrides (one setting the delay, another the jitter) can
/// add up past the bound that each alone keeps.
pub fn stacked_delay_problem(worst: &LinkSettings) -> Option<String> {
    let most = u64::from(worst.delay) + u64::from(worst.jitter) + 1;
    (most > u64::from(MAX_DELAY_TICKS)).then(|| {
        format!(
            "the largest delay ({}) and jitter ({}) of the top level and the overrides, together with reordering, may hold a message more than {MAX_DELAY_TICKS} ticks",
            worst.delay, worst.jitter
        )
    })
}

impl LinkSettings {
    /// Whether a message may meet any fault.
    pub fn any(&self) -> bool {
        self.loss > 0.0
            || self.burst.is_some()
            || self.delay > 0
            || self.jitter > 0
            || self.duplicate > 0.0
            || self.reorder > 0.0
    }

    /// Range problems as (key, message).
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

    #[test]
    fn ctl_words_parse_round_trip_and_refuse_nonsense() {
        let o =
            LinkOverride::parse_words(&["2->*", "loss=0.5", "delay=3", "burst=0.1,0.4"]).unwrap();
        assert_eq!((&o.from[..], &o.to[..]), (&[2][..], &[][..]));
        assert_eq!((o.loss, o.delay, o.jitter), (Some(0.5), Some(3), None));
        assert_eq!(o.burst.map(|b| b.leave_bad), Some(0.4));
        let words = o.describe();
        let again: Vec<&str> = words.split_whitespace().collect();
        assert_eq!(LinkOverride::parse_words(&again), Ok(o));
        let f = LinkOverride::parse_flag("2->3,4 loss=1 delay=2@3-6").unwrap_err();
        assert!(
            f.contains("robot id"),
            "one id per side on the command line too: {f}"
        );
        let f = LinkOverride::parse_flag("2->* loss=1@3-6").unwrap();
        assert_eq!((f.start, f.end, f.loss), (3.0, Some(6.0), Some(1.0)));
        let open = LinkOverride::parse_flag("delay=1@4-").unwrap();
        assert_eq!((open.start, open.end), (4.0, None));
        assert!(LinkOverride::parse_flag("loss=0.1@x-2").is_err());
        let all = LinkOverride::parse_words(&["reorder=0.2"]).unwrap();
        assert!(all.from.is_empty() && all.to.is_empty());
        for bad in [
            &["loss=1.5"][..],
            &["loss"],
            &["speed=3"],
            &["x->2", "loss=0.1"],
            &["2->3"],
            &["delay=200"],
            &[],
        ] {
            assert!(LinkOverride::parse_words(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn live_overrides_replace_their_own_links_and_are_bounded() {
        let mut live = LiveLinks::default();
        let o = |w: &[&str]| LinkOverride::parse_words(w).unwrap();
        live.add(o(&["loss=0.2"])).unwrap();
        live.add(o(&["1->2", "loss=1"])).unwrap();
        live.add(o(&["loss=0.4"])).unwrap();
        assert_eq!(
            live.overrides.len(),
            2,
            "the second global one replaced the first"
        );
        assert_eq!(
            live.overrides[1].loss,
            Some(0.4),
            "and comes last, so it wins"
        );
        assert_eq!(live.overrides[0].from, vec![1]);
        for i in 0..MAX_LIVE_LINKS as u32 - 2 {
            live.add(o(&[&format!("{}->*", i + 10), "loss=1"])).unwrap();
        }
        assert!(live.add(o(&["99->*", "loss=1"])).is_err(), "bounded");
        let wide = LinkOverride {
            from: vec![1, 2],
            loss: Some(0.1),
            ..LinkOverride::default()
        };
        assert!(LiveLinks::default().add(wide).is_err());
    }
}
