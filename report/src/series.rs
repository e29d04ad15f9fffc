//! The quantities the figures show, extracted from the snapshots once, as
//! plain (x, y) polylines. A value that is missing at a tick (its agent dead
//! or unreported, or not finite) ends the current polyline, so the figures
//! show a gap instead of a misleading zero or a line bridging the outage.

use crate::ReportError;
use swarm_common::results::EventRecord;
use swarm_common::snapshot::{RunInfo, TickSnapshot};
use swarm_common::{AgentId, RobotState};

/// A curve made of separate polylines, one per stretch without gaps.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Track {
    pub segments: Vec<Vec<(f64, f64)>>,
    open: bool,
}

impl Track {
    /// Adds the value at `x`; `None` (or a non-finite value) breaks the curve.
    pub fn push(&mut self, x: f64, y: Option<f64>) {
        match y.filter(|v| v.is_finite()) {
            Some(y) => {
                if !self.open {
                    self.segments.push(Vec::new());
                    self.open = true;
                }
                self.segments
                    .last_mut()
                    .expect("a segment was just opened")
                    .push((x, y));
            }
            None => self.open = false,
        }
    }

    pub fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.segments.iter().flatten().copied()
    }

    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }

    /// Smallest and largest y, if there is any point.
    pub fn y_bounds(&self) -> Option<(f64, f64)> {
        bounds(self.points().map(|(_, y)| y))
    }
}

/// A band of (x, low, high) over stretches without gaps, plus the mean.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Band {
    pub segments: Vec<Vec<(f64, f64, f64)>>,
    pub mean: Track,
    open: bool,
}

impl Band {
    fn push(&mut self, x: f64, stats: Option<(f64, f64, f64)>) {
        match stats {
            Some((low, mean, high)) => {
                if !self.open {
                    self.segments.push(Vec::new());
                    self.open = true;
                }
                self.segments
                    .last_mut()
                    .expect("a segment was just opened")
                    .push((x, low, high));
                self.mean.push(x, Some(mean));
            }
            None => {
                self.open = false;
                self.mean.push(x, None);
            }
        }
    }

    pub fn low(&self) -> Track {
        self.track_of(|(x, low, _)| (x, low))
    }

    fn track_of(&self, pick: impl Fn((f64, f64, f64)) -> (f64, f64)) -> Track {
        Track {
            segments: self
                .segments
                .iter()
                .map(|s| s.iter().copied().map(&pick).collect())
                .collect(),
            open: false,
        }
    }
}

/// A robot and how the figures should present it.
#[derive(Clone, Debug, PartialEq)]
pub struct Robot {
    pub id: AgentId,
    /// Its misbehaviour mode name, None when honest.
    pub misbehaviour: Option<String>,
    pub is_leader: bool,
}

impl Robot {
    pub fn label(&self) -> String {
        match (&self.misbehaviour, self.is_leader) {
            (Some(mode), true) => format!("robot {} (leader, {mode})", self.id),
            (Some(mode), false) => format!("robot {} ({mode})", self.id),
            (None, true) => format!("robot {} (leader)", self.id),
            (None, false) => format!("robot {}", self.id),
        }
    }

    pub fn is_honest(&self) -> bool {
        self.misbehaviour.is_none()
    }
}

/// When a misbehaviour starts.
#[derive(Clone, Debug, PartialEq)]
pub struct Onset {
    pub robot: usize,
    pub time_s: f64,
}

/// A kill, restart or other event, as a vertical marker.
#[derive(Clone, Debug, PartialEq)]
pub struct Marker {
    pub time_s: f64,
    pub label: String,
}

/// Trust of one honest observer in one misbehaving target.
#[derive(Clone, Debug, PartialEq)]
pub struct TrustCurve {
    pub observer: usize,
    pub target: usize,
    pub track: Track,
}

impl TrustCurve {
    /// What the curve says in the summary's terms: when the observer first
    /// distrusted the target (caught, even if forgiven later) and whether
    /// it still did at the end; or, never below 0, when it first held the
    /// target at 0 (robust trust's unresponsive state: a silent or dead
    /// robot is held there, not distrusted).
    pub fn verdict(&self) -> String {
        let caught = self.track.points().find(|&(_, t)| t < 0.0).map(|(x, _)| x);
        let held = self.track.points().find(|&(_, t)| t <= 0.0).map(|(x, _)| x);
        let end = self.track.points().last().map(|(_, t)| t);
        match (caught, end) {
            (Some(at), Some(end)) if end < 0.0 => {
                format!("at {at:.1} s, kept")
            }
            (Some(at), _) => format!("at {at:.1} s, forgiven"),
            (None, _) => match held {
                Some(at) => format!("not caught, held at 0 from {at:.1} s"),
                None => "not caught".to_string(),
            },
        }
    }
}

/// Everything the figures draw.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSeries {
    pub run_id: String,
    pub robots: Vec<Robot>,
    pub arena: (f64, f64),
    pub contact_distance: f64,
    pub time_range: (f64, f64),
    /// True (x, y) per robot.
    pub paths: Vec<Vec<(f64, f64)>>,
    pub onsets: Vec<Onset>,
    pub markers: Vec<Marker>,
    pub trust_in_misbehaving: Vec<TrustCurve>,
    /// Over ordered honest pairs (observer alive): min, mean, max trust.
    pub trust_honest: Band,
    pub honest_pairs: usize,
    /// Ordered honest pairs whose trust went below 0 at some tick (an
    /// honest robot caught, forgiven later or not).
    pub honest_pairs_distrusted: usize,
    pub min_distance_any: Track,
    pub min_distance_honest: Track,
    pub min_distance_honest_misbehaving: Track,
    pub in_links: Track,
    pub out_links: Track,
    /// Messages the link faults lost or a partition cut since the tick
    /// before, summed over the receivers (all zero on a perfect radio).
    pub faulted_links: Track,
    /// Per robot: EKF position error (mm); only honest robots are filled.
    pub ekf_error_mm: Vec<Track>,
}

impl RunSeries {
    pub fn new(info: &RunInfo, ticks: &[TickSnapshot]) -> Result<Self, ReportError> {
        let first = ticks.first().ok_or(ReportError::NoTicks)?;
        let last = ticks.last().expect("not empty");
        let scenario = &info.scenario;
        let ids = scenario.agent_ids();
        let n = ids.len();
        let leader = scenario.leader_id();
        let robots: Vec<Robot> = ids
            .iter()
            .map(|&id| Robot {
                id,
                misbehaviour: scenario
                    .misbehaviour_of(id)
                    .map(|m| m.mode.name().to_string()),
                is_leader: id == leader,
            })
            .collect();
        let honest: Vec<usize> = (0..n).filter(|&i| robots[i].is_honest()).collect();
        let misbehaving: Vec<usize> = (0..n).filter(|&i| !robots[i].is_honest()).collect();

        let mut series = RunSeries {
            run_id: info.run_id.clone(),
            arena: (scenario.arena.width, scenario.arena.height),
            contact_distance: 2.0 * scenario.params.r_robot,
            time_range: (first.time_s, last.time_s),
            paths: vec![Vec::with_capacity(ticks.len()); n],
            onsets: scenario
                .misbehaving
                .iter()
                .filter_map(|m| {
                    Some(Onset {
                        robot: scenario.index_of(m.id)?,
                        time_s: m.from,
                    })
                })
                .collect(),
            markers: Vec::new(),
            trust_in_misbehaving: honest
                .iter()
                .flat_map(|&observer| {
                    misbehaving.iter().map(move |&target| TrustCurve {
                        observer,
                        target,
                        track: Track::default(),
                    })
                })
                .collect(),
            trust_honest: Band::default(),
            honest_pairs: honest.len() * honest.len().saturating_sub(1),
            honest_pairs_distrusted: 0,
            min_distance_any: Track::default(),
            min_distance_honest: Track::default(),
            min_distance_honest_misbehaving: Track::default(),
            in_links: Track::default(),
            out_links: Track::default(),
            faulted_links: Track::default(),
            ekf_error_mm: vec![Track::default(); n],
            robots,
        };

        // Each agent's cumulative lost + partitioned at its last report.
        let mut faulted_before = vec![0u64; n];
        let mut distrusted = vec![false; n * n];
        for snapshot in ticks {
            if snapshot.truth.len() != n {
                return Err(ReportError::RobotCountMismatch {
                    tick: snapshot.tick,
                    expected: n,
                    found: snapshot.truth.len(),
                });
            }
            let t = snapshot.time_s;
            let truth = &snapshot.truth;
            let agent = |i: usize| snapshot.agents.get(i).and_then(Option::as_ref);
            let trust = |observer: usize, target: usize| {
                agent(observer).and_then(|a| a.trust.get(target).copied())
            };

            for (path, state) in series.paths.iter_mut().zip(truth) {
                path.push((state.x, state.y));
            }

            for curve in &mut series.trust_in_misbehaving {
                curve.track.push(t, trust(curve.observer, curve.target));
            }

            let honest_trust: Vec<f64> = honest
                .iter()
                .flat_map(|&o| {
                    honest
                        .iter()
                        .filter(move |&&j| j != o)
                        .map(move |&j| (o, j))
                })
                .filter_map(|(o, j)| {
                    let value = trust(o, j)?;
                    distrusted[o * n + j] |= value < 0.0;
                    Some(value)
                })
                .filter(|v| v.is_finite())
                .collect();
            series.trust_honest.push(t, stats(&honest_trust));

            let all: Vec<usize> = (0..n).collect();
            series.min_distance_any.push(t, closest_within(truth, &all));
            if !misbehaving.is_empty() {
                series
                    .min_distance_honest
                    .push(t, closest_within(truth, &honest));
                series
                    .min_distance_honest_misbehaving
                    .push(t, closest_between(truth, &honest, &misbehaving));
            }

            let live: Vec<_> = (0..n).filter_map(agent).collect();
            let (asked, sent) = live.iter().fold((0usize, 0usize), |(a, s), snap| {
                (a + snap.asked.len(), s + snap.sent_to.len())
            });
            let any_live = (!live.is_empty()).then_some(());
            series.in_links.push(t, any_live.map(|()| asked as f64));
            series.out_links.push(t, any_live.map(|()| sent as f64));
            let mut faulted = 0;
            for (i, before) in faulted_before.iter_mut().enumerate() {
                if let Some(a) = agent(i) {
                    let now = a.counters.lost + a.counters.partitioned;
                    // A restarted process counts from 0 again.
                    faulted += if now >= *before { now - *before } else { now };
                    *before = now;
                }
            }
            series
                .faulted_links
                .push(t, any_live.map(|()| faulted as f64));

            for &i in &honest {
                let error = agent(i)
                    .map(|a| 1000.0 * (a.estimate.x - truth[i].x).hypot(a.estimate.y - truth[i].y));
                series.ekf_error_mm[i].push(t, error);
            }

            for event in &snapshot.events {
                series.markers.push(Marker {
                    time_s: t,
                    label: event_label(event),
                });
            }
        }
        series.honest_pairs_distrusted = distrusted.iter().filter(|&&d| d).count();
        Ok(series)
    }

    pub fn honest(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.robots.len()).filter(|&i| self.robots[i].is_honest())
    }

    pub fn has_misbehaving(&self) -> bool {
        self.robots.iter().any(|r| !r.is_honest())
    }
}

/// Short, for a label beside a vertical line: "kill 3", "misbehave 2 liar".
fn event_label(event: &EventRecord) -> String {
    let target = match event.id.agent() {
        Some(id) => id.to_string(),
        None => "localizer".to_string(),
    };
    match &event.detail {
        Some(detail) => format!("{} {target} {detail}", event.kind),
        None => format!("{} {target}", event.kind),
    }
}

/// Smallest centre distance over the pairs within one set of robots.
fn closest_within(truth: &[RobotState], set: &[usize]) -> Option<f64> {
    let pairs = set
        .iter()
        .enumerate()
        .flat_map(|(k, &i)| set[k + 1..].iter().map(move |&j| (i, j)));
    pairs
        .map(|(i, j)| truth[i].distance_to(&truth[j]))
        .reduce(f64::min)
}

/// Smallest centre distance between a robot of `a` and one of `b` (disjoint).
fn closest_between(truth: &[RobotState], a: &[usize], b: &[usize]) -> Option<f64> {
    a.iter()
        .flat_map(|&i| b.iter().map(move |&j| truth[i].distance_to(&truth[j])))
        .reduce(f64::min)
}

fn stats(values: &[f64]) -> Option<(f64, f64, f64)> {
    let (low, high) = bounds(values.iter().copied())?;
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    Some((low, mean, high))
}

fn bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_value_splits_the_track() {
        let mut track = Track::default();
        track.push(0.0, Some(1.0));
        track.push(1.0, Some(2.0));
        track.push(2.0, None);
        track.push(3.0, Some(f64::NAN));
        track.push(4.0, Some(3.0));
        assert_eq!(
            track.segments,
            vec![vec![(0.0, 1.0), (1.0, 2.0)], vec![(4.0, 3.0)]]
        );
        assert_eq!(track.y_bounds(), Some((1.0, 3.0)));
    }

    #[test]
    fn stats_are_min_mean_max() {
        assert_eq!(stats(&[1.0, -1.0, 0.5, 0.5]), Some((-1.0, 0.25, 1.0)));
        assert_eq!(stats(&[]), None);
    }
}
