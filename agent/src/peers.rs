//! The model f_p an agent uses to predict a peer between messages
//! (eqs 183–184): unicycle kinematics (eq 81) whose speed and yaw rate follow
//! the commanded (V, ω) with a first-order lag, the behaviour of the robots'
//! on-board speed loops seen from outside.

use swarm_common::{Command, RobotState};

/// Sub-steps per tick of the peer model; two keep the midpoint rule accurate
/// at 20 Hz for the speeds of these robots.
const SUBSTEPS: u32 = 2;

/// Propagates a peer's state over `dt` under command `u` (eq 183/184's
/// `x + T f_p(x, u)`).
pub fn propagate(state: &RobotState, u: Command, tau: f64, dt: f64) -> RobotState {
    let h = dt / f64::from(SUBSTEPS);
    let blend = 1.0 - (-h / tau).exp();
    let mut s = *state;
    for _ in 0..SUBSTEPS {
        let v0 = s.v;
        let w0 = s.omega;
        s.v += (u.v_ref - s.v) * blend;
        s.omega += (u.omega_ref - s.omega) * blend;
        let v_mid = 0.5 * (v0 + s.v);
        let w_mid = 0.5 * (w0 + s.omega);
        let theta_mid = s.theta + 0.5 * w_mid * h;
        s.x += v_mid * theta_mid.cos() * h;
        s.y += v_mid * theta_mid.sin() * h;
        s.theta = swarm_common::angle::wrap(s.theta + w_mid * h);
    }
    s
}

/// The trust row each peer last reported, kept only for the peers heard
/// from lately: a peer never heard from, or not since room was needed, has
/// the initial, all-trusting row. N rows of N entries per agent would be
/// O(N³) memory for the swarm (8 GB at N = 1000); an agent hears from its
/// neighbourhood only, so rows are kept for the [`ROWS_KEPT`] peers heard
/// from most recently (the radio reaches no more peers at once), in room sized
/// once: the step never allocates for them. The agent's own row is one of
/// them, so 31 peers keep theirs; a peer predicted without one (heard over
/// 2 s, out of reach) is predicted with the initial row.
#[derive(Clone, Debug)]
pub struct ReportedRows {
    /// Where peer q's row is (its slot), or `NEVER_HEARD`.
    slot: Vec<u32>,
    /// Each slot's peer and when it was last set (a running count).
    owner: Vec<u32>,
    stamp: Vec<u64>,
    /// Each slot's row is the initial one (every entry 1): such a row is
    /// neither copied in nor read, which is most rows of an honest swarm.
    trusting: Vec<bool>,
    clock: u64,
    rows: Vec<f64>,
    initial: Vec<f64>,
}

/// Rows kept per agent, at most (fewer in a smaller swarm).
pub const ROWS_KEPT: usize = swarm_common::MAX_IN_REACH;

const NEVER_HEARD: u32 = u32::MAX;

impl ReportedRows {
    /// `n` peers, none heard from yet.
    pub fn new(n: usize) -> Self {
        let kept = n.min(ROWS_KEPT);
        Self {
            slot: vec![NEVER_HEARD; n],
            owner: Vec::with_capacity(kept),
            stamp: Vec::with_capacity(kept),
            trusting: Vec::with_capacity(kept),
            clock: 0,
            rows: Vec::with_capacity(kept * n),
            initial: vec![1.0; n],
        }
    }

    /// Peer q's last reported row (the initial one if not kept).
    pub fn row(&self, q: usize) -> &[f64] {
        self.distrusting_row(q).unwrap_or(&self.initial)
    }

    /// Peer q's last reported row, or `None` when every entry is 1.
    pub fn distrusting_row(&self, q: usize) -> Option<&[f64]> {
        match self.slot[q] {
            NEVER_HEARD => None,
            k if self.trusting[k as usize] => None,
            k => {
                let n = self.initial.len();
                Some(&self.rows[k as usize * n..(k as usize + 1) * n])
            }
        }
    }

    /// Peer q reported `row` (as long as the swarm: validated before). With
    /// no room left, the row heard from longest ago is dropped for it.
    pub fn set(&mut self, q: usize, row: &[f64]) {
        let n = self.initial.len();
        if self.slot[q] == NEVER_HEARD {
            let k = if self.owner.len() < n.min(ROWS_KEPT) {
                self.owner.push(q as u32);
                self.stamp.push(0);
                self.trusting.push(true);
                self.rows.extend_from_slice(&self.initial);
                self.owner.len() - 1
            } else {
                let (k, _) = self
                    .stamp
                    .iter()
                    .enumerate()
                    .min_by_key(|&(_, &t)| t)
                    .expect("full room has slots");
                self.slot[self.owner[k] as usize] = NEVER_HEARD;
                self.owner[k] = q as u32;
                k
            };
            self.slot[q] = k as u32;
        }
        let k = self.slot[q] as usize;
        self.clock += 1;
        self.stamp[k] = self.clock;
        self.trusting[k] = row.iter().all(|&t| t == 1.0);
        if !self.trusting[k] {
            self.rows[k * n..(k + 1) * n].copy_from_slice(row);
        }
    }

    /// Every row, dense (a checkpoint's form).
    pub fn to_dense(&self) -> Vec<Vec<f64>> {
        (0..self.slot.len()).map(|q| self.row(q).to_vec()).collect()
    }

    /// From dense rows; rows equal to the initial one take no room. Which
    /// was heard most recently is not in a checkpoint: beyond
    /// [`ROWS_KEPT`] rows the higher indices are kept.
    pub fn from_dense(dense: &[Vec<f64>]) -> Self {
        let mut rows = Self::new(dense.len());
        for (q, row) in dense.iter().enumerate() {
            if row.as_slice() != rows.initial.as_slice() {
                rows.set(q, row);
            }
        }
        rows
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_command_drives_straight_at_that_speed() {
        let mut s = RobotState {
            v: 0.2,
            ..Default::default()
        };
        for _ in 0..20 {
            s = propagate(
                &s,
                Command {
                    v_ref: 0.2,
                    omega_ref: 0.0,
                },
                0.1,
                0.05,
            );
        }
        assert!((s.x - 0.2).abs() < 1e-9, "1 s at 0.2 m/s: x = {}", s.x);
        assert!(s.y.abs() < 1e-12);
    }

    #[test]
    fn speed_lags_the_command_with_the_time_constant() {
        let mut s = RobotState::default();
        // After one time constant the speed reaches 1 − 1/e of the command.
        for _ in 0..2 {
            s = propagate(
                &s,
                Command {
                    v_ref: 1.0,
                    omega_ref: 0.0,
                },
                0.1,
                0.05,
            );
        }
        assert!((s.v - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "v = {}", s.v);
    }

    #[test]
    fn positive_yaw_rate_turns_counter_clockwise() {
        let mut s = RobotState {
            v: 0.1,
            omega: 1.0,
            ..Default::default()
        };
        s = propagate(
            &s,
            Command {
                v_ref: 0.1,
                omega_ref: 1.0,
            },
            0.1,
            0.05,
        );
        assert!(s.theta > 0.0 && s.y > 0.0);
    }

    #[test]
    fn rows_never_heard_are_the_initial_ones_and_a_set_row_is_kept() {
        let mut rows = ReportedRows::new(3);
        assert_eq!(rows.row(2), [1.0, 1.0, 1.0]);
        rows.set(2, &[0.5, -1.0, 1.0]);
        rows.set(0, &[0.1, 0.2, 0.3]);
        rows.set(2, &[0.4, -0.5, 1.0]);
        assert_eq!(rows.row(0), [0.1, 0.2, 0.3]);
        assert_eq!(rows.row(1), [1.0, 1.0, 1.0]);
        assert_eq!(rows.row(2), [0.4, -0.5, 1.0]);
        assert_eq!(rows.rows.len(), 6, "room for the two peers heard only");
        let dense = rows.to_dense();
        let back = ReportedRows::from_dense(&dense);
        assert_eq!(back.to_dense(), dense);
        assert_eq!(back.rows.len(), 6);
    }

    /// A row trusting everyone reads as the initial row, and as no row to
    /// look into, whatever was reported before it; a row distrusting anyone
    /// reads as sent.
    #[test]
    fn a_row_trusting_everyone_is_known_as_such() {
        let mut rows = ReportedRows::new(3);
        assert_eq!(rows.distrusting_row(1), None, "never heard");
        rows.set(1, &[1.0, 1.0, 1.0]);
        assert_eq!(rows.distrusting_row(1), None);
        rows.set(1, &[1.0, 0.5, 1.0]);
        assert_eq!(rows.distrusting_row(1), Some(&[1.0, 0.5, 1.0][..]));
        assert_eq!(rows.row(1), [1.0, 0.5, 1.0]);
        rows.set(1, &[1.0, 1.0, 1.0]);
        assert_eq!(rows.distrusting_row(1), None);
        assert_eq!(rows.row(1), [1.0, 1.0, 1.0], "the older row does not show");
        rows.set(1, &[-1.0, 1.0, 1.0]);
        assert_eq!(rows.row(1), [-1.0, 1.0, 1.0]);
        // NaN is not full trust.
        rows.set(2, &[1.0, f64::NAN, 1.0]);
        assert!(rows.distrusting_row(2).is_some_and(|r| r[1].is_nan()));
    }

    #[test]
    fn beyond_the_rows_kept_the_row_heard_longest_ago_gives_way() {
        let n = ROWS_KEPT + 2;
        let mut rows = ReportedRows::new(n);
        let row = |v: f64| vec![v; n];
        for q in 0..ROWS_KEPT {
            rows.set(q, &row(0.5));
        }
        // Peer 0 heard again: peer 1 is now the one heard longest ago.
        rows.set(0, &row(0.25));
        let capacity = rows.rows.capacity();
        rows.set(ROWS_KEPT, &row(-0.5));
        assert_eq!(rows.row(ROWS_KEPT), row(-0.5));
        assert_eq!(rows.row(1), row(1.0), "dropped: the initial row again");
        assert_eq!(rows.row(0), row(0.25));
        assert_eq!(rows.row(2), row(0.5));
        // Peer 1 comes back in peer 2's place; the room never grew.
        rows.set(1, &row(0.75));
        assert_eq!((rows.row(1), rows.row(2)), (&row(0.75)[..], &row(1.0)[..]));
        assert_eq!(rows.rows.len(), ROWS_KEPT * n);
        assert_eq!(rows.rows.capacity(), capacity);
    }
}
