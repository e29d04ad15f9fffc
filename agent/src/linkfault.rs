//! What the radio does to one message: lost, cut by a partition, or
//! delivered (late, twice). Decided by the receiver
//! ([`crate::runner::AgentRunner`]), once per message, from a hash of
//! (scenario seed, sender, receiver, the message's tick, its kind), so the
//! fate never depends on arrival order or the clock: `swarm sim` and a
//! lockstep `swarm run` see the same faults, and so does a restarted agent.
//!
//! Bursty loss follows a Gilbert–Elliott chain per directed link, evolved
//! tick by tick from the same hash, so its state at a tick is a pure
//! function of the seed and the link too (and of the parameters in force at
//! each tick: a live override covers the messages sent from the tick the
//! agent learnt of it to the tick it learnt of its end).
//!
//! The parameters of a message are the scenario's for its link and tick
//! (top level, then its `[[links.override]]`s), then the live overrides
//! of `swarm ctl RUN links` ([`LinkModel::set_live`]).
//!
//! Pure: no IPC, no clock.

use swarm_common::AgentId;
use swarm_common::linkfault::{LinkFaults, LinkOverride, LinkSettings};

/// Which message an outcome is for: states and requests on one link and
/// tick get independent draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum MessageKind {
    State = 1,
    Request = 2,
}

/// What happens to one message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    /// Cut by a partition in force at its tick.
    Partitioned,
    /// Lost (independent or bursty loss).
    Lost,
    /// Arrives `delay` ticks later than on a perfect link, once or twice.
    Delivered { delay: u32, duplicated: bool },
}

impl Fate {
    pub const ON_TIME: Fate = Fate::Delivered {
        delay: 0,
        duplicated: false,
    };
}

/// One independent draw per purpose, so turning on one fault never changes
/// the draws of another.
#[derive(Clone, Copy)]
#[repr(u64)]
enum Draw {
    Loss = 1,
    BurstLoss = 2,
    BurstStep = 3,
    Jitter = 4,
    Duplicate = 5,
    Reorder = 6,
}

/// A partition in ticks.
#[derive(Clone, Debug)]
struct Cut {
    partition: swarm_common::linkfault::Partition,
    from: u64,
    until: u64,
}

/// The link faults as one receiver applies them to what it receives.
#[derive(Clone, Debug)]
pub struct LinkModel {
    faults: LinkFaults,
    /// `swarm ctl`'s overrides, applied after the scenario's, with the
    /// windows they were in force (ended ones are kept for the ticks they
    /// covered).
    live: Vec<LinkOverride>,
    cuts: Vec<Cut>,
    seed: u64,
    me: AgentId,
    dt: f64,
    /// Per sender: the last tick its link's Gilbert–Elliott state was
    /// worked out for, and whether the link was bad then.
    chain: Vec<(AgentId, u64, bool)>,
}

impl LinkModel {
    /// The model of the links into agent `me`; None without any fault.
    pub fn new(faults: &LinkFaults, dt: f64, seed: u64, me: AgentId) -> Option<Self> {
        faults.any().then(|| Self::always(faults, dt, seed, me))
    }

    /// The model even on perfect links (for live overrides to come).
    pub fn always(faults: &LinkFaults, dt: f64, seed: u64, me: AgentId) -> Self {
        Self {
            cuts: faults
                .partitions
                .iter()
                .map(|p| {
                    let (from, until) = p.ticks(dt);
                    Cut {
                        partition: p.clone(),
                        from,
                        until,
                    }
                })
                .collect(),
            faults: faults.clone(),
            live: Vec::new(),
            seed,
            me,
            dt,
            chain: Vec::new(),
        }
    }

    pub fn faults(&self) -> &LinkFaults {
        &self.faults
    }

    /// Puts `live` in force for the messages sent from `tick` on: the
    /// overrides in force and not in `live` end at `tick`, those of `live`
    /// not yet in force start there (so each is the scenario override with
    /// `start` = `tick`·dt and `end` = the tick of its end ·dt).
    pub fn set_live(&mut self, live: &[LinkOverride], tick: u64) {
        let at = tick as f64 * self.dt;
        let unwindowed = |o: &LinkOverride| LinkOverride {
            start: 0.0,
            end: None,
            ..o.clone()
        };
        let same = |a: &LinkOverride, b: &LinkOverride| unwindowed(a) == unwindowed(b);
        for o in self.live.iter_mut().filter(|o| o.end.is_none()) {
            if !live.iter().any(|n| same(n, o)) {
                o.end = Some(at);
            }
        }
        for n in live {
            if !self.live.iter().any(|o| o.end.is_none() && same(n, o)) {
                self.live.push(LinkOverride {
                    start: at,
                    ..unwindowed(n)
                });
            }
        }
        // Ended at the tick it started: never in force.
        self.live.retain(|o| o.end.is_none_or(|end| end > o.start));
    }

    pub fn live(&self) -> &[LinkOverride] {
        &self.live
    }

    /// The parameters of the link from `from` for a message sent at `tick`.
    pub fn settings(&self, from: AgentId, tick: u64) -> LinkSettings {
        let mut s = self.faults.settings(from, self.me, tick, self.dt);
        for o in self
            .live
            .iter()
            .filter(|o| o.covers(from, self.me, tick, self.dt))
        {
            o.apply(&mut s);
        }
        s
    }

    /// The fate of the message of `kind` that `from` sent to this agent at `tick`.
    pub fn fate(&mut self, from: AgentId, tick: u64, kind: MessageKind) -> Fate {
        if self.partitioned(from, tick) {
            return Fate::Partitioned;
        }
        let (seed, me) = (self.seed, self.me);
        let draw = |what: Draw| unit(seed, from, me, tick, kind as u64, what as u64);
        let f = self.settings(from, tick);
        if draw(Draw::Loss) < f.loss {
            return Fate::Lost;
        }
        if let Some(b) = f.burst {
            let loss = if self.bad_at(from, tick) {
                b.loss_bad
            } else {
                b.loss_good
            };
            if draw(Draw::BurstLoss) < loss {
                return Fate::Lost;
            }
        }
        let jitter = if f.jitter > 0 {
            // floor(u · (jitter + 1)) is uniform on 0..=jitter; min guards u → 1.
            ((draw(Draw::Jitter) * f64::from(f.jitter + 1)) as u32).min(f.jitter)
        } else {
            0
        };
        let reordered = u32::from(draw(Draw::Reorder) < f.reorder);
        Fate::Delivered {
            delay: f.delay + jitter + reordered,
            duplicated: draw(Draw::Duplicate) < f.duplicate,
        }
    }

    /// Whether a partition cuts the link between `from` and this agent at `tick`.
    pub fn partitioned(&self, from: AgentId, tick: u64) -> bool {
        self.cuts
            .iter()
            .any(|c| (c.from..c.until).contains(&tick) && c.partition.separates(from, self.me))
    }

    /// Whether the link from `from` is in the bad state at `tick`. The chain
    /// starts good at tick 0 and steps once per tick; the state is kept per
    /// link, so asking for ticks in increasing order (as the runner does)
    /// costs one step per tick, and an earlier tick is worked out again
    /// from 0 (a restarted agent).
    pub fn bad_at(&mut self, from: AgentId, tick: u64) -> bool {
        let slot = match self.chain.iter().position(|c| c.0 == from) {
            Some(i) => i,
            None => {
                self.chain.push((from, 0, false));
                self.chain.len() - 1
            }
        };
        let (_, mut at, mut bad) = self.chain[slot];
        if tick < at {
            (at, bad) = (0, false);
        }
        while at < tick {
            at += 1;
            // Ticks without bursty loss leave the link good.
            let Some(b) = self.settings(from, at).burst else {
                bad = false;
                continue;
            };
            let u = unit(self.seed, from, self.me, at, 0, Draw::BurstStep as u64);
            bad = if bad {
                u >= b.leave_bad
            } else {
                u < b.enter_bad
            };
        }
        self.chain[slot] = (from, at, bad);
        bad
    }
}

/// A uniform number in [0, 1) from the hash of its arguments.
fn unit(seed: u64, from: AgentId, to: AgentId, tick: u64, kind: u64, what: u64) -> f64 {
    let mut z = mix(seed);
    for word in [u64::from(from), u64::from(to), tick, kind, what] {
        z = mix(z ^ mix(word));
    }
    // The top 53 bits: every value is an exact f64 below 1.
    (z >> 11) as f64 / (1u64 << 53) as f64
}

/// SplitMix64's step and finaliser.
fn mix(x: u64) -> u64 {
    use swarm_common::rng::{GOLDEN_GAMMA, splitmix64_finish};
    splitmix64_finish(x.wrapping_add(GOLDEN_GAMMA))
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::linkfault::{Burst, Partition};

    const DT: f64 = 0.05;
    const TICKS: u64 = 5000;

    fn model(faults: LinkFaults, me: AgentId) -> LinkModel {
        LinkModel::new(&faults, DT, 7, me).unwrap()
    }

    /// Fates of every message on links 2..=5 → 1 over TICKS ticks.
    fn fates(m: &mut LinkModel, kind: MessageKind) -> Vec<Fate> {
        (0..TICKS)
            .flat_map(|t| (2..=5).map(move |from| (from, t)))
            .map(|(from, t)| m.fate(from, t, kind))
            .collect()
    }

    /// Whether `hits` of `n` draws are within 5 standard deviations of p·n
    /// (a false failure about once in 3.5 million runs, and none with the
    /// fixed seed).
    fn binomial_ok(hits: usize, n: usize, p: f64) -> bool {
        let mean = p * n as f64;
        let sd = (n as f64 * p * (1.0 - p)).sqrt();
        (hits as f64 - mean).abs() <= 5.0 * sd.max(1.0)
    }

    #[test]
    fn no_fault_means_no_model() {
        assert!(LinkModel::new(&LinkFaults::default(), DT, 1, 1).is_none());
    }

    #[test]
    fn independent_loss_hits_its_rate_and_is_deterministic() {
        for p in [0.05, 0.3, 0.5] {
            let faults = LinkFaults {
                loss: p,
                ..LinkFaults::default()
            };
            let a = fates(&mut model(faults.clone(), 1), MessageKind::State);
            let lost = a.iter().filter(|f| **f == Fate::Lost).count();
            assert!(
                binomial_ok(lost, a.len(), p),
                "{lost} of {} at p = {p}",
                a.len()
            );
            assert!(
                a.iter()
                    .all(|f| matches!(f, Fate::Lost) || *f == Fate::ON_TIME)
            );
            assert_eq!(a, fates(&mut model(faults.clone(), 1), MessageKind::State));
            let requests = fates(&mut model(faults, 1), MessageKind::Request);
            assert_ne!(a, requests, "states and requests draw independently");
        }
    }

    #[test]
    fn fates_do_not_depend_on_the_order_they_are_asked_in() {
        let faults = LinkFaults {
            loss: 0.3,
            jitter: 3,
            duplicate: 0.2,
            burst: Some(Burst {
                enter_bad: 0.1,
                leave_bad: 0.3,
                loss_good: 0.0,
                loss_bad: 0.9,
            }),
            ..LinkFaults::default()
        };
        let mut forward = model(faults.clone(), 1);
        let mut backward = model(faults, 1);
        let ticks: Vec<u64> = (0..200).collect();
        let a: Vec<Fate> = ticks
            .iter()
            .map(|&t| forward.fate(3, t, MessageKind::State))
            .collect();
        let mut b: Vec<Fate> = ticks
            .iter()
            .rev()
            .map(|&t| backward.fate(3, t, MessageKind::State))
            .collect();
        b.reverse();
        assert_eq!(a, b);
        let other_seed = LinkModel::new(forward.faults(), DT, 8, 1).unwrap();
        let mut other_seed = other_seed;
        let c: Vec<Fate> = ticks
            .iter()
            .map(|&t| other_seed.fate(3, t, MessageKind::State))
            .collect();
        assert_ne!(a, c, "another seed, other faults");
    }

    #[test]
    fn bursty_loss_comes_in_bursts_at_the_stationary_rate() {
        let burst = Burst {
            enter_bad: 0.05,
            leave_bad: 0.25,
            loss_good: 0.0,
            loss_bad: 1.0,
        };
        let mean = burst.mean_loss();
        assert!((mean - 0.05 / 0.3).abs() < 1e-12);
        let mut m = model(
            LinkFaults {
                burst: Some(burst),
                ..LinkFaults::default()
            },
            1,
        );
        let n = 20_000u64;
        let lost: Vec<bool> = (0..n)
            .map(|t| m.fate(2, t, MessageKind::State) == Fate::Lost)
            .collect();
        let hits = lost.iter().filter(|l| **l).count();
        // Bursts make the count far more variable than a binomial one: the
        // bound is loose (runs of mean length 4 ticks, ~n/24 of them).
        let rate = hits as f64 / n as f64;
        assert!((rate - mean).abs() < 0.03, "rate {rate}, stationary {mean}");
        // P(lost | previous lost) is 1 − leave_bad = 0.75 in a burst,
        // against the 0.17 of independent loss at the same mean.
        let after_loss = lost.windows(2).filter(|w| w[0]).count();
        let both = lost.windows(2).filter(|w| w[0] && w[1]).count();
        let p = both as f64 / after_loss as f64;
        assert!((p - 0.75).abs() < 0.05, "P(lost | lost before) = {p}");
        // The chain is per link: another sender's link has its own bursts.
        let other: Vec<bool> = (0..n)
            .map(|t| m.fate(3, t, MessageKind::State) == Fate::Lost)
            .collect();
        assert_ne!(lost, other);
    }

    #[test]
    fn delay_and_jitter_add_ticks_within_their_range() {
        let mut m = model(
            LinkFaults {
                delay: 2,
                jitter: 3,
                ..LinkFaults::default()
            },
            1,
        );
        let all = fates(&mut m, MessageKind::State);
        let mut seen = [0usize; 4];
        for f in &all {
            let Fate::Delivered { delay, duplicated } = *f else {
                panic!("nothing is lost: {f:?}");
            };
            assert!(!duplicated);
            assert!((2..=5).contains(&delay), "delay {delay}");
            seen[(delay - 2) as usize] += 1;
        }
        for count in seen {
            assert!(binomial_ok(count, all.len(), 0.25), "{seen:?}");
        }
    }

    #[test]
    fn duplication_and_reordering_hit_their_rates() {
        let mut m = model(
            LinkFaults {
                duplicate: 0.1,
                reorder: 0.2,
                ..LinkFaults::default()
            },
            1,
        );
        let all = fates(&mut m, MessageKind::Request);
        let twice = all
            .iter()
            .filter(|f| {
                matches!(
                    f,
                    Fate::Delivered {
                        duplicated: true,
                        ..
                    }
                )
            })
            .count();
        let held = all
            .iter()
            .filter(|f| matches!(f, Fate::Delivered { delay: 1, .. }))
            .count();
        assert!(binomial_ok(twice, all.len(), 0.1), "{twice}");
        assert!(binomial_ok(held, all.len(), 0.2), "{held}");
        assert!(
            all.iter()
                .all(|f| matches!(f, Fate::Delivered { delay: 0 | 1, .. }))
        );
    }

    #[test]
    fn a_partition_cuts_both_directions_only_inside_its_window() {
        let faults = LinkFaults {
            partitions: vec![Partition {
                a: vec![1, 2],
                b: vec![3, 4],
                from: 1.0,
                until: 2.0,
            }],
            ..LinkFaults::default()
        };
        // Ticks 20..40 are cut.
        let mut into3 = model(faults.clone(), 3);
        let mut into1 = model(faults.clone(), 1);
        for t in 0..60 {
            let inside = (20..40).contains(&t);
            let cut = |f: Fate| f == Fate::Partitioned;
            assert_eq!(
                cut(into3.fate(1, t, MessageKind::State)),
                inside,
                "1 → 3 at {t}"
            );
            assert_eq!(
                cut(into1.fate(4, t, MessageKind::Request)),
                inside,
                "4 → 1 at {t}"
            );
            assert!(!cut(into1.fate(2, t, MessageKind::State)), "same side");
            assert!(!cut(into3.fate(4, t, MessageKind::State)), "same side");
            assert!(
                !cut(into1.fate(5, t, MessageKind::State)),
                "5 is on no side"
            );
        }
        // Without `b`, `a` is cut off from everyone else.
        let rest = LinkFaults {
            partitions: vec![Partition {
                b: Vec::new(),
                ..faults.partitions[0].clone()
            }],
            ..LinkFaults::default()
        };
        let mut into5 = model(rest, 5);
        assert_eq!(into5.fate(1, 25, MessageKind::State), Fate::Partitioned);
        assert_eq!(into5.fate(3, 25, MessageKind::State), Fate::ON_TIME);
    }

    #[test]
    fn overrides_change_only_their_links_and_window_and_live_ones_come_last() {
        use swarm_common::linkfault::LinkOverride;
        let faults = LinkFaults {
            loss: 0.2,
            overrides: vec![
                LinkOverride {
                    from: vec![2],
                    loss: Some(1.0),
                    ..LinkOverride::default()
                },
                LinkOverride {
                    start: 1.0,
                    end: Some(2.0),
                    delay: Some(4),
                    ..LinkOverride::default()
                },
            ],
            ..LinkFaults::default()
        };
        let mut m = model(faults.clone(), 1);
        let from2: Vec<Fate> = (0..400).map(|t| m.fate(2, t, MessageKind::State)).collect();
        assert!(from2.iter().all(|f| *f == Fate::Lost), "2 → 1 is dead");
        let from3: Vec<Fate> = (0..TICKS)
            .map(|t| m.fate(3, t, MessageKind::State))
            .collect();
        let lost = from3.iter().filter(|f| **f == Fate::Lost).count();
        assert!(
            binomial_ok(lost, from3.len(), 0.2),
            "3 → 1 has the base loss: {lost}"
        );
        for (t, f) in from3.iter().enumerate().take(60) {
            let expected = if (20..40).contains(&t) { 4 } else { 0 };
            if let Fate::Delivered { delay, .. } = f {
                assert_eq!(*delay, expected, "tick {t}");
            }
        }
        // The draws are the base model's where no override changes them.
        let mut plain = model(
            LinkFaults {
                loss: 0.2,
                ..LinkFaults::default()
            },
            1,
        );
        let plain4: Vec<Fate> = (0..TICKS)
            .map(|t| plain.fate(4, t, MessageKind::State))
            .collect();
        let m4: Vec<Fate> = (0..TICKS)
            .map(|t| m.fate(4, t, MessageKind::State))
            .collect();
        let outside = |v: &[Fate]| -> Vec<Fate> {
            v.iter()
                .enumerate()
                .filter(|(t, _)| !(20..40).contains(t))
                .map(|(_, f)| *f)
                .collect()
        };
        assert_eq!(outside(&plain4), outside(&m4));

        // Live from tick 100 to 200: every link from 3 loses everything, on
        // top of the scenario's; messages sent before and after are as before.
        let live = LinkOverride::parse_words(&["3->*", "loss=1"]).unwrap();
        m.set_live(std::slice::from_ref(&live), 100);
        assert!((100..300).all(|t| m.fate(3, t, MessageKind::Request) == Fate::Lost));
        assert_eq!(
            m.settings(2, 150).loss,
            1.0,
            "the scenario's override still holds"
        );
        m.set_live(&[], 200);
        let back: Vec<Fate> = (0..TICKS)
            .map(|t| m.fate(3, t, MessageKind::State))
            .collect();
        for (t, (b, f)) in back.iter().zip(&from3).enumerate() {
            if (100..200).contains(&t) {
                assert_eq!(*b, Fate::Lost, "tick {t}");
            } else {
                assert_eq!(b, f, "tick {t}: the scenario's fate");
            }
        }
        // The same as the scenario override with that window.
        let mut windowed = faults.clone();
        windowed.overrides.push(LinkOverride {
            start: 100.0 * DT,
            end: Some(200.0 * DT),
            ..live.clone()
        });
        let mut scenario_model = model(windowed, 1);
        let same: Vec<Fate> = (0..TICKS)
            .map(|t| scenario_model.fate(3, t, MessageKind::State))
            .collect();
        assert_eq!(same, back);
        // A perfect radio's model with a live override only.
        let mut perfect = LinkModel::always(&LinkFaults::default(), DT, 7, 1);
        assert_eq!(perfect.fate(2, 5, MessageKind::State), Fate::ON_TIME);
        perfect.set_live(&[LinkOverride::parse_words(&["delay=2"]).unwrap()], 5);
        assert_eq!(
            perfect.fate(2, 5, MessageKind::State),
            Fate::Delivered {
                delay: 2,
                duplicated: false
            }
        );
    }
}
