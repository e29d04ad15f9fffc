//! First-hand evidence about peers for the robust trust layer (issue 11;
//! docs/model.md, "Robust trust"). Pure: positions, velocities and
//! thresholds in, verdicts out.
//!
//! Three checks, each against what this robot senses itself:
//!
//! * [`check_claim`]: a peer's claimed position against where the proximity
//!   board sees it (or, inside the board's reach, against not seeing it).
//! * [`endangers`]: a sensed peer closing in faster than a robot that runs
//!   the safety filter and keeps its half of the pair's barrier can: the
//!   field and the filter would never drive an honest robot so.
//! * [`vote_agreement`]: a voter's trust row against this robot's own
//!   verdicts on the peers it can judge first-hand.

/// What checking one claim against the sensing showed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Check {
    /// Nothing to check against: the claim and the peer are both beyond
    /// what the board can rule on.
    Unchecked,
    /// Sensed where it says it is.
    Held,
    /// Sensed elsewhere, or claimed inside the board's reach and not sensed.
    Lie,
}

/// Checks peer p's claimed position against this robot's sensing.
///
/// `claimed` is the peer's reported position moved on to this tick (eq 183),
/// `own` this robot's position, `sensed` where the board put p this tick
/// (own pose plus the rotated detection), and `horizon` the range within
/// which the board would have reported p had it been there: its reach when
/// it reported fewer detections than it can, else the farthest one's range
/// (it reports the nearest first). `tolerance` covers the sensing and
/// localisation noise and one tick of motion.
pub fn check_claim(
    claimed: [f64; 2],
    own: [f64; 2],
    sensed: Option<[f64; 2]>,
    horizon: f64,
    tolerance: f64,
) -> Check {
    let gap = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    if !claimed.iter().all(|v| v.is_finite()) {
        return Check::Lie;
    }
    match sensed {
        Some(at) if gap(at, claimed) > tolerance => Check::Lie,
        Some(_) => Check::Held,
        None if gap(claimed, own) < horizon - tolerance => Check::Lie,
        None => Check::Unchecked,
    }
}

/// The safety filter's barrier in the terms a neighbour can check: the
/// separation it keeps, its look-ahead and its rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Barrier {
    /// D_s: the centre distance kept (m).
    pub safe_distance: f64,
    /// l: the look-ahead of the controlled point (m).
    pub lookahead: f64,
    /// γ (1/s).
    pub gamma: f64,
}

impl Barrier {
    /// The fastest a robot keeping its half of the pair's barrier may move
    /// towards a neighbour at centre distance `d` (m/s). With h = d² −
    /// (D_s + l)², the filter's half is 2d·approach ≤ (γ/2)·h, so approach ≤
    /// γ·h / (4d); inside D_s + l it must move away (negative bound).
    pub fn half_speed(&self, d: f64) -> f64 {
        let reach = self.safe_distance + self.lookahead;
        let h = d * d - reach * reach;
        self.gamma * h / (4.0 * d.max(1e-3))
    }
}

/// Whether a sensed peer endangers this robot: it moves towards this robot
/// faster than a robot keeping its half of the barrier may, and the pair
/// closes faster than a robot taking the whole barrier allows, both by
/// more than `margin` (m/s). `offset` is the peer's position minus this
/// robot's, both velocities over the ground. Either test alone would blame
/// an honest robot: one that follows a neighbour moving away (fast towards
/// it, the pair not closing) or one that stands while the other comes.
pub fn endangers(
    offset: [f64; 2],
    peer_velocity: [f64; 2],
    own_velocity: [f64; 2],
    barrier: &Barrier,
    margin: f64,
) -> bool {
    let d = offset[0].hypot(offset[1]);
    if !(d.is_finite() && d > 0.0) {
        return false;
    }
    let towards_me = [-offset[0] / d, -offset[1] / d];
    let peer_approach = peer_velocity[0] * towards_me[0] + peer_velocity[1] * towards_me[1];
    let own_approach = -(own_velocity[0] * towards_me[0] + own_velocity[1] * towards_me[1]);
    let half = barrier.half_speed(d);
    peer_approach > half.max(0.0) + margin && peer_approach + own_approach > 2.0 * half + margin
}

/// Whether a sensed peer this robot is escaping from ([`crate::evasion`])
/// keeps coming at it faster than `share` (1 for its half, 2 for the
/// whole) of the pair's barrier allows, by more than `margin` (m/s): it
/// chases a robot that gets out of its way. The pair need not close, the
/// fleeing robot seeing to that, which is why [`endangers`] alone misses
/// it. A robot following a neighbour that moves on is not escaped from:
/// the escape starts only when the field's own command would let the peer
/// come too close.
pub fn chases(
    offset: [f64; 2],
    peer_velocity: [f64; 2],
    barrier: &Barrier,
    share: f64,
    margin: f64,
) -> bool {
    let d = offset[0].hypot(offset[1]);
    if !(d.is_finite() && d > 0.0) {
        return false;
    }
    approach_speed(offset, peer_velocity) > share * barrier.half_speed(d).max(0.0) + margin
}

/// How fast a peer at `offset` (its position minus this robot's) moving at
/// `velocity` comes towards this robot (m/s; negative: moving away). NaN at
/// zero offset.
pub fn approach_speed(offset: [f64; 2], velocity: [f64; 2]) -> f64 {
    -(offset[0] * velocity[0] + offset[1] * velocity[1]) / offset[0].hypot(offset[1])
}

/// Whether a robot at `runner` (velocity `runner_velocity`) flees one at
/// `chaser`: the chaser, within `range`, comes at it and it moves away or
/// across the chaser's path.
/// Such a robot may break the barrier with a third one without blame.
/// Being merely near a robot that is not counted on is no excuse: the
/// forced robot itself is always near the robots fleeing it.
pub fn flees(
    runner: [f64; 2],
    runner_velocity: [f64; 2],
    chaser: [f64; 2],
    chaser_velocity: [f64; 2],
    range: f64,
) -> bool {
    let away = [runner[0] - chaser[0], runner[1] - chaser[1]];
    let along = |v: [f64; 2]| v[0] * away[0] + v[1] * away[1];
    let distance = away[0].hypot(away[1]);
    let speed = runner_velocity[0].hypot(runner_velocity[1]);
    // Away from it or across its path (the escape's way), not at it:
    // within 120° of straight away.
    distance < range
        && along(chaser_velocity) > 0.0
        && speed > FLEEING_SPEED
        && along(runner_velocity) > -0.5 * speed * distance
}

/// Slower than this (m/s) a robot is not fleeing anything.
const FLEEING_SPEED: f64 = 0.02;

/// A peer's motion as the board follows it: its latest sensed positions,
/// with a velocity fitted through them, for a peer whose own claim did not
/// come this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    /// The latest sightings (tick, position), oldest first; `len` in use.
    sightings: [(u64, [f64; 2]); TRACK_LEN],
    len: usize,
    dt: f64,
}

/// Sightings a track keeps (0.4 s at 20 Hz). A least-squares slope over
/// them has about a sixth of the noise of one tick's difference: with the
/// board's 5 mm, about 0.015 m/s, against 0.14 m/s.
const TRACK_LEN: usize = 8;
/// Sightings before the velocity is believed.
const TRACK_SAMPLES: usize = 6;
/// A gap longer than this (ticks) starts the track afresh.
const TRACK_GAP: u64 = 3;

impl Track {
    /// The track after a sighting at `position` at `tick` (`dt` s per tick).
    pub fn follow(last: Option<Track>, tick: u64, position: [f64; 2], dt: f64) -> Track {
        match last {
            Some(mut t)
                if t.len > 0
                    && tick > t.sightings[t.len - 1].0
                    && tick - t.sightings[t.len - 1].0 <= TRACK_GAP =>
            {
                if t.len == TRACK_LEN {
                    t.sightings.copy_within(1.., 0);
                    t.len -= 1;
                }
                t.sightings[t.len] = (tick, position);
                t.len += 1;
                t
            }
            _ => {
                let mut sightings = [(0, [0.0; 2]); TRACK_LEN];
                sightings[0] = (tick, position);
                Track {
                    sightings,
                    len: 1,
                    dt,
                }
            }
        }
    }

    /// The least-squares velocity through the sightings, once enough are in.
    pub fn velocity(&self) -> Option<[f64; 2]> {
        if self.len < TRACK_SAMPLES {
            return None;
        }
        let seen = &self.sightings[..self.len];
        let n = self.len as f64;
        let t0 = seen[0].0;
        let time = |k: u64| (k - t0) as f64 * self.dt;
        let mean_t = seen.iter().map(|s| time(s.0)).sum::<f64>() / n;
        let mut velocity = [0.0; 2];
        let spread: f64 = seen.iter().map(|s| (time(s.0) - mean_t).powi(2)).sum();
        for (axis, v) in velocity.iter_mut().enumerate() {
            let mean = seen.iter().map(|s| s.1[axis]).sum::<f64>() / n;
            let covariance: f64 = seen
                .iter()
                .map(|s| (time(s.0) - mean_t) * (s.1[axis] - mean))
                .sum();
            *v = covariance / spread;
        }
        Some(velocity)
    }
}

/// This robot's first-hand verdict on a peer this tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Not judged first-hand (not sensed, or nothing checked lately).
    Unknown,
    /// Sensed, its claims held, trusted.
    Honest,
    /// Distrusted on this robot's own evidence.
    Bad,
}

/// The fraction of the peers this robot judges first-hand (`judged`: each
/// with its verdict, none [`Verdict::Unknown`]; `voter` and `me` left out)
/// on which `row`, the voter's reported trust, agrees: a positive entry for
/// an honest peer, a negative one for a bad one; None unless at least two
/// peers could be compared. Peers `near_voter` are left out: eq 179's
/// proximity term may rightly have lowered the voter's trust in them. Only
/// the judged are visited, not the whole row: a handful in a large swarm.
pub fn vote_agreement(
    row: &[f64],
    judged: &[(usize, Verdict)],
    voter: usize,
    me: usize,
    near_voter: impl Fn(usize) -> bool,
) -> Option<f64> {
    let (mut agree, mut compared) = (0u32, 0u32);
    for &(p, v) in judged {
        let Some(&t) = row.get(p) else { continue };
        if p == voter || p == me || near_voter(p) {
            continue;
        }
        let agrees = match v {
            Verdict::Unknown => continue,
            // Only a firm distrust contradicts: a voter's trust may dip
            // for reasons of its own (eq 179's proximity term).
            Verdict::Honest => t >= -0.5,
            // Another robot may not have seen what this one saw: a
            // positive entry for a bad peer is no disagreement.
            Verdict::Bad if t < 0.0 => true,
            Verdict::Bad => continue,
        };
        compared += 1;
        agree += u32::from(agrees);
    }
    // One peer is too little to call a row forged.
    (compared >= 2).then(|| f64::from(agree) / f64::from(compared))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const BARRIER: Barrier = Barrier {
        safe_distance: 0.2,
        lookahead: 0.03,
        gamma: 3.0,
    };

    #[test]
    fn a_claim_is_checked_against_the_sensed_position_and_the_empty_reach() {
        let own = [0.0, 0.0];
        // Sensed 3 cm from the claim: held; 50 cm: a lie.
        assert_eq!(
            check_claim([0.3, 0.0], own, Some([0.3, 0.03]), 0.5, 0.08),
            Check::Held
        );
        assert_eq!(
            check_claim([0.8, 0.0], own, Some([0.3, 0.0]), 0.5, 0.08),
            Check::Lie
        );
        // Claimed 0.3 m away, inside the 0.5 m reach, and not sensed: a lie.
        assert_eq!(check_claim([0.3, 0.0], own, None, 0.5, 0.08), Check::Lie);
        // Claimed at the edge of the reach or beyond: nothing to rule on.
        assert_eq!(
            check_claim([0.45, 0.0], own, None, 0.5, 0.08),
            Check::Unchecked
        );
        assert_eq!(
            check_claim([2.0, 0.0], own, None, 0.5, 0.08),
            Check::Unchecked
        );
        // A full board only vouches for the range of its farthest detection.
        assert_eq!(
            check_claim([0.3, 0.0], own, None, 0.25, 0.08),
            Check::Unchecked
        );
        assert_eq!(
            check_claim([f64::NAN, 0.0], own, None, 0.5, 0.08),
            Check::Lie
        );
    }

    #[test]
    fn the_half_barrier_speed_matches_the_filter() {
        // d = 0.3: h = 0.09 − 0.0529 = 0.0371; 3·0.0371/1.2 = 0.09275.
        assert!((BARRIER.half_speed(0.3) - 0.092_75).abs() < 1e-12);
        assert!(BARRIER.half_speed(0.2) < 0.0);
        assert!(
            BARRIER.half_speed(0.5) > 0.29,
            "no bound at the board's reach"
        );
    }

    #[test]
    fn a_robot_driving_into_this_one_endangers_it_a_follower_does_not() {
        // Peer 0.25 m ahead (+x), coming at 0.15 m/s: endangers.
        assert!(endangers(
            [0.25, 0.0],
            [-0.15, 0.0],
            [0.0, 0.0],
            &BARRIER,
            0.05
        ));
        // The same peer passing across (no approach): does not.
        assert!(!endangers(
            [0.25, 0.0],
            [0.0, 0.15],
            [0.0, 0.0],
            &BARRIER,
            0.05
        ));
        // This robot leads at 0.2 m/s, the peer follows at 0.2 m/s: the pair
        // does not close, no danger although the peer heads this way.
        assert!(!endangers(
            [-0.25, 0.0],
            [0.2, 0.0],
            [0.2, 0.0],
            &BARRIER,
            0.05
        ));
        // This robot drives at a standing peer: the peer is not to blame.
        assert!(!endangers(
            [0.25, 0.0],
            [0.0, 0.0],
            [0.2, 0.0],
            &BARRIER,
            0.05
        ));
        // Far away even a fast approach is within the barrier.
        assert!(!endangers(
            [0.5, 0.0],
            [-0.2, 0.0],
            [0.0, 0.0],
            &BARRIER,
            0.05
        ));
    }

    #[test]
    fn a_peer_coming_on_faster_than_its_share_of_the_barrier_chases() {
        let b = Barrier {
            safe_distance: 0.2,
            lookahead: 0.03,
            gamma: 3.0,
        };
        // 0.35 m ahead (+x), its half of the barrier about 0.15 m/s there.
        let half = b.half_speed(0.35);
        assert!(chases([0.35, 0.0], [-(half + 0.05), 0.0], &b, 1.0, 0.02));
        // Within the allowance.
        assert!(!chases([0.35, 0.0], [-(half + 0.01), 0.0], &b, 1.0, 0.02));
        // Taking the whole barrier, it may come at twice its half.
        assert!(!chases([0.35, 0.0], [-(half + 0.05), 0.0], &b, 2.0, 0.02));
        // Passing across, or driving away, is not chasing.
        assert!(!chases([0.35, 0.0], [0.0, 0.3], &b, 1.0, 0.02));
        assert!(!chases([0.35, 0.0], [0.2, 0.0], &b, 1.0, 0.02));
    }

    #[test]
    fn a_robot_is_fleeing_only_from_one_that_comes_at_it() {
        // The chaser 0.3 m behind (−x), coming at 0.2 m/s; the runner moving on.
        assert!(flees([0.0, 0.0], [0.1, 0.0], [-0.3, 0.0], [0.2, 0.0], 0.4));
        // The chaser itself is not fleeing the robot it drives at.
        assert!(!flees([-0.3, 0.0], [0.2, 0.0], [0.0, 0.0], [0.1, 0.0], 0.4));
        // Across its path is fleeing too; back at it is not.
        assert!(flees([0.0, 0.0], [0.0, 0.1], [-0.3, 0.0], [0.2, 0.0], 0.4));
        assert!(flees(
            [0.0, 0.0],
            [-0.04, 0.1],
            [-0.3, 0.0],
            [0.2, 0.0],
            0.4
        ));
        assert!(!flees(
            [0.0, 0.0],
            [-0.1, 0.05],
            [-0.3, 0.0],
            [0.2, 0.0],
            0.4
        ));
        // Standing still, or out of range, is not fleeing.
        assert!(!flees([0.0, 0.0], [0.0, 0.0], [-0.3, 0.0], [0.2, 0.0], 0.4));
        assert!(!flees([0.0, 0.0], [0.1, 0.0], [-0.5, 0.0], [0.2, 0.0], 0.4));
    }

    #[test]
    fn votes_agree_where_they_match_first_hand_verdicts() {
        use Verdict::*;
        let judged = |verdicts: &[Verdict]| -> Vec<(usize, Verdict)> {
            (verdicts.iter().copied().enumerate())
                .filter(|&(_, v)| v != Unknown)
                .collect()
        };
        let verdicts = judged(&[Unknown, Honest, Honest, Bad, Unknown]);
        // Me = 0, voter = 4. An honest row: agrees on 1, 2 and 3.
        assert_eq!(
            vote_agreement(&[1.0, 1.0, 0.9, -0.5, 1.0], &verdicts, 4, 0, |_| false),
            Some(1.0)
        );
        // A forged row (−1 for all but itself): agrees only on the bad one.
        assert_eq!(
            vote_agreement(&[-1.0, -1.0, -1.0, -1.0, 1.0], &verdicts, 4, 0, |_| false),
            Some(1.0 / 3.0)
        );
        // Not having seen the bad one is no disagreement.
        assert_eq!(
            vote_agreement(&[1.0, 1.0, 1.0, 1.0, 1.0], &verdicts, 4, 0, |_| false),
            Some(1.0)
        );
        assert_eq!(
            vote_agreement(&[1.0; 5], &judged(&[Unknown; 5]), 4, 0, |_| false),
            None
        );
        // A voter that distrusts the peer next to it is not judged on it…
        let honest = judged(&[Unknown, Honest, Honest, Honest, Unknown]);
        assert_eq!(
            vote_agreement(&[1.0, -1.0, 1.0, 1.0, 1.0], &honest, 4, 0, |p| p == 1),
            Some(1.0)
        );
        assert_eq!(
            vote_agreement(&[1.0, -1.0, 1.0, 1.0, 1.0], &honest, 4, 0, |_| false),
            Some(2.0 / 3.0)
        );
        // …and one peer to compare is too little to judge a row.
        assert_eq!(
            vote_agreement(&[1.0, -1.0, 1.0, 1.0, 1.0], &honest, 4, 0, |p| p != 2),
            None
        );
    }

    #[test]
    fn a_track_learns_a_steady_velocity_and_restarts_after_a_gap() {
        let mut t = Track::follow(None, 0, [0.0, 0.0], 0.05);
        assert_eq!(t.velocity(), None);
        for k in 1..30 {
            t = Track::follow(Some(t), k, [0.01 * k as f64, 0.0], 0.05);
        }
        let v = t.velocity().unwrap();
        assert!((v[0] - 0.2).abs() < 1e-9 && v[1].abs() < 1e-12, "{v:?}");
        let t = Track::follow(Some(t), 40, [1.0, 1.0], 0.05);
        assert_eq!(t.velocity(), None);
    }

    #[test]
    fn a_track_fits_through_sensing_noise_and_missed_ticks() {
        // 0.15 m/s along y, sightings ±5 mm off in x (the board's noise,
        // at its worst: alternating), one tick in four not sensed. One
        // tick's difference would read 0.2 m/s across; the fit reads
        // less than a sixth of that.
        let mut t = None;
        for k in (0..40u64).filter(|k| k % 4 != 3) {
            let noise = if k % 2 == 0 { 0.005 } else { -0.005 };
            t = Some(Track::follow(
                t,
                k,
                [1.0 + noise, 0.15 * 0.05 * k as f64],
                0.05,
            ));
        }
        let v = t.unwrap().velocity().unwrap();
        assert!(v[0].abs() < 0.03, "{v:?}");
        assert!((v[1] - 0.15).abs() < 1e-9, "{v:?}");
    }

    proptest! {
        #[test]
        fn an_honest_claim_within_the_noise_always_holds(
            x in -3.0f64..3.0, y in -3.0f64..3.0,
            ex in -0.05f64..0.05, ey in -0.05f64..0.05,
        ) {
            let sensed = [x + ex, y + ey];
            prop_assert_eq!(check_claim([x, y], [0.0, 0.0], Some(sensed), 0.5, 0.08), Check::Held);
        }

        #[test]
        fn two_robots_keeping_their_halves_never_endanger_each_other(
            d in 0.16f64..0.5, bearing in -3.2f64..3.2,
            own_frac in 0.0f64..1.0, peer_frac in 0.0f64..1.0,
            side_own in -0.3f64..0.3, side_peer in -0.3f64..0.3,
        ) {
            // Each approaches at most at its half speed, with any sideways part.
            let u = [bearing.cos(), bearing.sin()];
            let n = [-u[1], u[0]];
            let half = BARRIER.half_speed(d);
            let (a_own, a_peer) = (half.min(0.29) * own_frac, half.min(0.29) * peer_frac);
            let own_v = [a_own * u[0] + side_own * n[0], a_own * u[1] + side_own * n[1]];
            let peer_v = [-a_peer * u[0] + side_peer * n[0], -a_peer * u[1] + side_peer * n[1]];
            let offset = [d * u[0], d * u[1]];
            prop_assert!(!endangers(offset, peer_v, own_v, &BARRIER, 0.05));
        }
    }
}
