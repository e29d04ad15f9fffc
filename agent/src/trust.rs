//! Trust propagation, thesis eq 179, plus DESIGN.md's predictability term.
//!
//! Node i keeps a trust value `t_ip ∈ [−1, 1]` for every agent p (−1: complete
//! distrust, +1: complete trust; everyone starts at 1). Each tick the new row
//! is a trust-weighted vote over the nodes i accepted data from (`N_i`), plus
//! slow growth and a penalty for proximity incidents:
//!
//! ```text
//! t_ip ← sat[ (t_ip + Σ_{j∈N_i} δ(t_ij) t_ij t_jp) / (1 + Σ_{j∈N_i} δ(t_ij) t_ij)
//!             + λ1 − λ2·exp(−r_ip² / (2 r_min²)) − λ6·max(0, −p_ip) ]
//! ```
//!
//! * Only positively trusted nodes vote (δ is the Heaviside step), and their
//!   votes are weighted by how much i trusts them, so a distrusted node's
//!   forged row (the `trust-attack` misbehaviour) carries no weight.
//! * The weights are i's trust values *before* this tick's update: the whole
//!   new row is computed from the old one, never sequentially in place (which
//!   would make the result depend on the order of the agents).
//! * **Deviation from the printed eq 179** (DESIGN.md): the thesis text says a
//!   negative predictability "decreases the trust in that node until trust
//!   becomes strongly negative", but the printed equation has no such term.
//!   We add `−λ6·max(0, −p_ip)`; `λ6 = 0` reproduces the printed equation.
//! * `t_ii` is held at 1, and with `trust_enabled = false` (the no-trust
//!   baseline) every entry is held at 1.
//!
//! The update is O(N·|N_i|) and allocation-free for up to
//! [`INLINE_VOTERS`] voters (the in-degree is small by construction).

use crate::evidence::Check;
use swarm_common::scenario::{Params, TrustConfig};

/// Voters whose weights are kept on the stack; more than this (never with a
/// sane `d_max_in`) costs one small allocation.
pub const INLINE_VOTERS: usize = 32;

/// Clips to [−1, 1]; a NaN (from non-finite inputs that validation should
/// have excluded) keeps `old` rather than poisoning the row.
fn sat(x: f64, old: f64) -> f64 {
    if x.is_nan() { old } else { x.clamp(-1.0, 1.0) }
}

/// Updates node i's trust row in place for every p ≠ `self_index`:
/// t_ip ← sat[ (t_ip + Σ_{j∈N_i} δ(t_ij) t_ij t_jp) / (1 + Σ_{j∈N_i} δ(t_ij) t_ij) + λ1 − λ2·exp(−r_ip²/(2 r_min²)) − λ6·max(0, −p_ip) ]
///
/// `heard` is N_i: `(j, j's reported trust row)` for the nodes whose data i
/// accepted this tick. Entries with `j == self_index`, `j` out of range or a
/// row whose length differs from `trust` are ignored (the validator rejects
/// such messages before they get here). `distances[p]` is r_ip (i's
/// estimate; `f64::INFINITY` for "far away"), `predictability[p]` is p_ip.
/// `t_ii` stays 1. If `!params.trust_enabled` every entry is held at 1.
///
/// `ticks` is how many ticks the step covers (1 normally; more when a
/// realtime agent fell behind). The λ1, λ2 and λ6 terms are per tick: the
/// `ticks − 1` ticks without data each apply them (a vote over nobody is
/// the old value), then the tick of the data applies the whole update.
/// Distances and predictability are held at this step's values.
pub fn update_trust(
    params: &Params,
    self_index: usize,
    trust: &mut [f64],
    heard: &[(usize, &[f64])],
    distances: &[f64],
    predictability: &[f64],
    ticks: u64,
) {
    if !params.trust_enabled {
        trust.fill(1.0);
        return;
    }
    let n = trust.len();
    debug_assert_eq!(distances.len(), n, "one distance per agent");
    debug_assert_eq!(predictability.len(), n, "one predictability per agent");
    // The proximity and unpredictability penalties of entry p.
    let penalties = |p: usize| {
        (
            proximity_penalty(params, distances, p),
            unpredictability_penalty(params, predictability, p),
        )
    };
    let quiet = ticks.saturating_sub(1) as f64;
    if quiet > 0.0 {
        // The drift of one entry has one sign over these ticks: clamping
        // once equals clamping every tick.
        for p in (0..n).filter(|&p| p != self_index) {
            let (proximity, unpredictable) = penalties(p);
            let drift = params.lambda1 - proximity - unpredictable;
            trust[p] = sat(trust[p] + quiet * drift, trust[p]);
        }
    }

    // Weights δ(t_ij)·t_ij from the OLD row, fixed before any entry changes.
    let (mut inline, mut spilled) = ([0.0; INLINE_VOTERS], Vec::new());
    let weights = scratch(&mut inline, &mut spilled, heard.len());
    vote_weights(self_index, trust, heard, None, weights);
    let norm = 1.0 / (1.0 + weights.iter().sum::<f64>());

    for p in 0..n {
        if p == self_index {
            trust[p] = 1.0;
            continue;
        }
        let old = trust[p];
        let mut vote = old;
        for (&w, &(_, row)) in weights.iter().zip(heard) {
            if w > 0.0 {
                vote += w * row[p];
            }
        }
        let (proximity, unpredictable) = penalties(p);
        trust[p] = sat(
            vote * norm + params.lambda1 - proximity - unpredictable,
            old,
        );
    }
}

/// What this robot's own sensing said about one peer this tick (see
/// [`crate::evidence`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PeerEvidence {
    /// Sensed this tick: first-hand knowledge, the vote is not asked.
    pub observed: bool,
    /// This tick's claim against the sensing (`Unchecked` if none came).
    pub check: Check,
    /// Closing in faster than a robot keeping the safety barrier can.
    pub endangering: bool,
    /// Coming on, faster than a robot keeping its half of the barrier may,
    /// at this robot while it escapes from it ([`crate::evidence::chases`]).
    pub chasing: bool,
    /// Its reported trust row contradicts what this robot senses.
    pub vote_lie: bool,
    /// A near miss: sensed closer than 3·r_robot while breaking, or having
    /// broken within the last second, the safety barrier. Honest robots
    /// crowd that close too (the filter keeps 0.2 m), but keep the barrier.
    pub near_miss: bool,
    /// What made it a suspect still stands, whether or not it spoke this
    /// tick: its last checked claim was a lie, or its rows are still judged
    /// forged. A suspect is cleared only once this is false.
    pub standing: bool,
    /// Vouched for first-hand: its claims held against the board within
    /// the last second, and it neither endangered nor chased this robot in
    /// that time. The vote cannot lower it: what this robot senses
    /// outranks what it hears, both ways.
    pub vouched: bool,
}

impl PeerEvidence {
    /// No first-hand evidence at all.
    pub const NONE: Self = Self {
        observed: false,
        check: Check::Unchecked,
        endangering: false,
        chasing: false,
        vote_lie: false,
        near_miss: false,
        standing: false,
        vouched: false,
    };

    /// Whether this tick's evidence is an incident against the peer.
    pub fn incident(&self) -> bool {
        self.check == Check::Lie || self.endangering || self.chasing || self.vote_lie
    }
}

/// The robust form of eq 179 (docs/model.md, "Robust trust"), for every
/// p ≠ `self_index`:
///
/// ```text
/// t_ip ← sat[ V_ip + λ1·g_ip − λ2·exp(−r_ip²/(2 r_min²))·[near miss or danger] − π_danger·[danger] − π_chase·[chase] − π_lie·[lie] − π_vote·[vote lie] − λ6·max(0, −p_ip) ]
/// ```
///
/// * V_ip is the W-MSR vote over t_ip and the rows `heard`: the `cfg.f` highest of the votes above t_ip and the `f` lowest
///   below it are dropped (all of them when there are fewer), and the rest
///   are averaged with weights δ(t_ij)·t_ij·a_ij, a_ij = `agreement[j]`
///   (how well j's rows match this robot's own verdicts), t_ip weighing 1.
/// * A *suspect* peer (one this robot caught itself lying or forging
///   votes, until its trust is back at 0 and the cause no longer stands:
///   its last checked claim held and its rows agree again) is never raised
///   by the vote (V_ip = min(t_ip, vote)) and regains trust, λ1 per tick,
///   only on ticks in which its claim was checked against the sensing and
///   held (g_ip = 1 then, else 0). Any other peer grows by λ1 every tick.
/// * Nor does the vote raise a peer this tick's evidence has endangering
///   this robot or in a near miss: first-hand evidence outranks hearsay.
///
/// The quiet ticks of a step over `ticks` ticks apply only the growth and
/// the λ6 term (unlike [`update_trust`], no proximity term: the proximity
/// evidence belongs to this tick, as all evidence does).
#[allow(clippy::too_many_arguments)]
pub fn update_trust_robust(
    params: &Params,
    cfg: &TrustConfig,
    self_index: usize,
    trust: &mut [f64],
    suspect: &mut [bool],
    heard: &[(usize, &[f64])],
    agreement: &[f64],
    evidence: &[PeerEvidence],
    distances: &[f64],
    predictability: &[f64],
    ticks: u64,
) {
    if !params.trust_enabled {
        trust.fill(1.0);
        return;
    }
    let n = trust.len();
    debug_assert_eq!(suspect.len(), n, "one suspect flag per agent");
    debug_assert_eq!(evidence.len(), n, "one evidence per agent");
    // Eq 179's proximity term is charged only to a peer breaking the
    // barrier, or within 3·r_robot of this robot within a second of
    // breaking it: honest robots crowd to 0.2–0.26 m, and charging them
    // there (first below r_min, then anywhere within 3·r_robot) turned
    // honest pairs against each other in packed grids.
    let proximity = |p: usize| proximity_penalty(params, distances, p);
    let unpredictable = |p: usize| unpredictability_penalty(params, predictability, p);
    let quiet = ticks.saturating_sub(1) as f64;
    if quiet > 0.0 {
        for p in (0..n).filter(|&p| p != self_index) {
            let growth = if suspect[p] { 0.0 } else { params.lambda1 };
            trust[p] = sat(trust[p] + quiet * (growth - unpredictable(p)), trust[p]);
        }
    }

    // Weights from the OLD row, fixed before any entry changes.
    let (mut inline, mut spilled) = ([0.0; INLINE_VOTERS], Vec::new());
    let weights = scratch(&mut inline, &mut spilled, heard.len());
    vote_weights(self_index, trust, heard, Some(agreement), weights);
    let (mut kept_inline, mut kept_spilled) = ([false; INLINE_VOTERS], Vec::new());
    let kept = scratch(&mut kept_inline, &mut kept_spilled, heard.len());

    // Growth cannot lower full trust.
    let grows = params.lambda1 >= 0.0;
    for p in 0..n {
        if p == self_index {
            trust[p] = 1.0;
            suspect[p] = false;
            continue;
        }
        let old = trust[p];
        let e = evidence[p];
        // A peer at full trust, not suspect, with no incident or near miss,
        // no unpredictability and every vote at 1 stays at 1 (the vote is 1,
        // the penalties 0 and the growth saturates): so are most peers of a
        // large swarm, which this skips.
        if grows
            && !suspect[p]
            && !(e.incident() || e.near_miss)
            && unpredictable(p) == 0.0
            && unanimous_at_full_trust(old, p, heard, weights)
        {
            continue;
        }
        let v = trimmed_vote(old, p, heard, weights, kept, cfg.f);
        // What this robot senses outranks what it hears: the vote cannot
        // raise a suspect, nor a peer endangering it right now, nor lower
        // a peer it vouches for. With more forgers than F trimmed, honest
        // neighbours turned against each other through the rows the
        // forgers fooled; letting the vote lower a vouched peer to 0 only
        // (wary, not distrustful) did not stop that: its trust hovered at 0
        // and fell as soon as its checks lapsed.
        let firsthand = suspect[p] || e.endangering || e.chasing || e.near_miss;
        let vote = if firsthand {
            v.min(old)
        } else if e.vouched {
            v.max(old)
        } else {
            v
        };
        let growth = if !suspect[p] || e.check == Check::Held {
            params.lambda1
        } else {
            0.0
        };
        // The exponential only where it counts (a NaN distance still
        // poisons the sum, as the product with 0 did).
        let near = match distances.get(p) {
            _ if e.near_miss || e.endangering => proximity(p),
            Some(r) if r.is_nan() => f64::NAN,
            _ => 0.0,
        };
        let penalty = cfg.lie_penalty * f64::from(u8::from(e.check == Check::Lie))
            + near
            + cfg.danger_penalty * f64::from(u8::from(e.endangering))
            + cfg.chase_penalty * f64::from(u8::from(e.chasing))
            + cfg.vote_penalty * f64::from(u8::from(e.vote_lie))
            + unpredictable(p);
        trust[p] = sat(vote + growth - penalty, old);
        // Lies and forged votes are intent: only first-hand checks forgive
        // them. The suspicion lasts while its cause stands, not only on the
        // ticks the suspect speaks: between its messages the vote of robots
        // that never heard it would lift it again.
        if e.check == Check::Lie || e.vote_lie {
            suspect[p] = true;
        } else if trust[p] >= 0.0 && !e.standing {
            suspect[p] = false;
        }
    }
}

/// One slot per voter: on the stack up to [`INLINE_VOTERS`], else in `spilled`.
fn scratch<'a, T: Copy + Default>(
    inline: &'a mut [T; INLINE_VOTERS],
    spilled: &'a mut Vec<T>,
    voters: usize,
) -> &'a mut [T] {
    if voters <= INLINE_VOTERS {
        &mut inline[..voters]
    } else {
        spilled.resize(voters, T::default());
        spilled
    }
}

/// The weight of each voter in `heard`: δ(t_ij)·t_ij from the old row
/// (only positively trusted nodes vote), times its agreement a_ij in [0, 1]
/// when given; 0 for an entry that cannot vote (itself, out of range, a row
/// of the wrong length).
fn vote_weights(
    self_index: usize,
    trust: &[f64],
    heard: &[(usize, &[f64])],
    agreement: Option<&[f64]>,
    weights: &mut [f64],
) {
    let n = trust.len();
    for (w, &(j, row)) in weights.iter_mut().zip(heard) {
        let votes = j != self_index && j < n && row.len() == n;
        let t_ij = if votes { trust[j] } else { 0.0 };
        let a_ij = agreement.map_or(1.0, |a| a.get(j).copied().unwrap_or(1.0).clamp(0.0, 1.0));
        *w = if t_ij > 0.0 { t_ij * a_ij } else { 0.0 };
    }
}

/// Eq 179's proximity penalty for entry p: λ2·exp(−r_ip²/(2 r_min²)).
fn proximity_penalty(params: &Params, distances: &[f64], p: usize) -> f64 {
    let r = distances.get(p).copied().unwrap_or(f64::INFINITY);
    params.lambda2 * (-(r * r) / (2.0 * params.r_min * params.r_min)).exp()
}

/// The unpredictability penalty for entry p: λ6·max(0, −p_ip).
fn unpredictability_penalty(params: &Params, predictability: &[f64], p: usize) -> f64 {
    params.lambda6 * (-predictability.get(p).copied().unwrap_or(0.0)).max(0.0)
}

/// Whether `own` and every weighed vote on entry p are 1: then nothing is
/// trimmed and [`trimmed_vote`]'s mean adds w·1 = w to both of its sums in
/// the same order, so the vote is 1 exactly.
fn unanimous_at_full_trust(own: f64, p: usize, heard: &[(usize, &[f64])], weights: &[f64]) -> bool {
    own == 1.0
        && heard
            .iter()
            .zip(weights)
            .filter(|&(_, &w)| w > 0.0)
            .all(|(&(_, row), _)| row[p] == 1.0)
}

/// W-MSR over entry p: of the votes `row[p]` (weights `weights`, zero
/// weight = no vote) drops the `f` largest above `own` and the `f` smallest
/// below it (all of them if fewer), and returns the weighted mean of `own`
/// (weight 1) and the rest. `kept` is scratch, one slot per voter.
fn trimmed_vote(
    own: f64,
    p: usize,
    heard: &[(usize, &[f64])],
    weights: &[f64],
    kept: &mut [bool],
    f: usize,
) -> f64 {
    for (k, w) in kept.iter_mut().zip(weights) {
        *k = *w > 0.0;
    }
    let value = |i: usize| heard[i].1[p];
    for _ in 0..f {
        let above = (0..heard.len())
            .filter(|&i| kept[i] && value(i) > own)
            .max_by(|&a, &b| value(a).total_cmp(&value(b)));
        let below = (0..heard.len())
            .filter(|&i| kept[i] && value(i) < own)
            .min_by(|&a, &b| value(a).total_cmp(&value(b)));
        for i in [above, below].into_iter().flatten() {
            kept[i] = false;
        }
    }
    let (mut sum, mut weight) = (own, 1.0);
    for i in (0..heard.len()).filter(|&i| kept[i]) {
        sum += weights[i] * value(i);
        weight += weights[i];
    }
    sum / weight
}

#[cfg(test)]
mod tests {
    use super::*;

    /// λ1 = 0.01, λ2 = 0.2, r_min = 0.1, λ6 = 0.1.
    fn params() -> Params {
        Params {
            lambda1: 0.01,
            lambda2: 0.2,
            r_min: 0.1,
            lambda6: 0.1,
            trust_enabled: true,
            ..Params::default()
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn hand_computed_three_node_example() {
        // Node 0 updates its row t_0· = [1, 0.5, 0.2], hearing node 1 (row
        // [0.4, 1.0, 0.6]) and node 2 (row [0.9, −0.2, 1.0]). Both are
        // trusted, so both vote with weights 0.5 and 0.2: 1 + Σ = 1.7.
        // r_01 = 0.1 ⇒ exp(−0.01/0.02) = exp(−0.5) = 0.60653066;
        // r_02 = 1.0 ⇒ exp(−50) ≈ 2e−22 (negligible). Predictability ≥ 0, so
        // the λ6 term is 0.
        // p = 1: (0.5 + 0.5·1.0 + 0.2·(−0.2)) / 1.7 = 0.96/1.7 = 0.56470588
        //        + 0.01 − 0.2·0.60653066 = 0.56470588 + 0.01 − 0.12130613
        //        = 0.45339975
        // p = 2: (0.2 + 0.5·0.6 + 0.2·1.0) / 1.7 = 0.7/1.7 = 0.41176471
        //        + 0.01 = 0.42176471
        let mut trust = [1.0, 0.5, 0.2];
        let row1 = [0.4, 1.0, 0.6];
        let row2 = [0.9, -0.2, 1.0];
        let heard: [(usize, &[f64]); 2] = [(1, &row1), (2, &row2)];
        update_trust(
            &params(),
            0,
            &mut trust,
            &heard,
            &[0.0, 0.1, 1.0],
            &[0.0, 0.3, 0.0],
            1,
        );
        assert_eq!(trust[0], 1.0);
        let p1 = 0.96 / 1.7 + 0.01 - 0.2 * (-0.5f64).exp();
        assert!(close(trust[1], p1), "{}", trust[1]);
        assert!((trust[1] - 0.453_399_750).abs() < 1e-9, "{}", trust[1]);
        assert!(close(trust[2], 0.7 / 1.7 + 0.01), "{}", trust[2]);
        assert!((trust[2] - 0.421_764_706).abs() < 1e-9, "{}", trust[2]);
    }

    #[test]
    fn only_positively_trusted_nodes_vote() {
        // Node 1 is distrusted (−0.5) and node 2 neutral (0): neither votes,
        // so node 1's claim that node 3 is −1 changes nothing: t_03 = 0.2 + λ1.
        let mut trust = [1.0, -0.5, 0.0, 0.2];
        let row = [1.0, 1.0, 1.0, -1.0];
        let heard: [(usize, &[f64]); 2] = [(1, &row), (2, &row)];
        let far = [f64::INFINITY; 4];
        update_trust(&params(), 0, &mut trust, &heard, &far, &[0.0; 4], 1);
        assert!(close(trust[3], 0.21), "{}", trust[3]);
        // …nor does it vouch for itself: t_01 only grows by λ1.
        assert!(close(trust[1], -0.49), "{}", trust[1]);
        // The same row from a trusted node (t = 1) halves node 3's trust:
        // (0.2 + 1·(−1)) / 2 + 0.01 = −0.39.
        let mut trust = [1.0, 1.0, 0.0, 0.2];
        let heard: [(usize, &[f64]); 1] = [(1, &row)];
        update_trust(&params(), 0, &mut trust, &heard, &far, &[0.0; 4], 1);
        assert!(close(trust[3], -0.39), "{}", trust[3]);
    }

    #[test]
    fn weights_are_the_old_trust_values() {
        // Node 1 says node 2 is +1 and node 2 says node 1 is −1. Whatever the
        // order, each vote is weighted by the trust held before this tick.
        let mut trust = [1.0, 0.8, 0.6];
        let row1 = [1.0, 1.0, 1.0];
        let row2 = [1.0, -1.0, 1.0];
        let heard: [(usize, &[f64]); 2] = [(1, &row1), (2, &row2)];
        let far = [f64::INFINITY; 3];
        update_trust(&params(), 0, &mut trust, &heard, &far, &[0.0; 3], 1);
        // p = 1: (0.8 + 0.8·1 + 0.6·(−1)) / 2.4 + 0.01
        // p = 2: (0.6 + 0.8·1 + 0.6·1) / 2.4 + 0.01
        assert!(close(trust[1], 1.0 / 2.4 + 0.01), "{}", trust[1]);
        assert!(close(trust[2], 2.0 / 2.4 + 0.01), "{}", trust[2]);
    }

    #[test]
    fn closer_peers_lose_more_trust() {
        let at = |r: f64| {
            let mut trust = [1.0, 0.5];
            update_trust(&params(), 0, &mut trust, &[], &[0.0, r], &[0.0, 0.0], 1);
            trust[1]
        };
        let (touching, near, far) = (at(0.0), at(0.1), at(1.0));
        // r = 0: 0.5 + 0.01 − 0.2 = 0.31; r = 0.1: 0.51 − 0.2·exp(−0.5).
        assert!(close(touching, 0.31), "{touching}");
        assert!(close(near, 0.51 - 0.2 * (-0.5f64).exp()), "{near}");
        assert!(touching < near && near < far, "{touching} {near} {far}");
        assert!(close(far, 0.51), "{far}");
    }

    #[test]
    fn negative_predictability_lowers_trust_and_lambda6_zero_is_the_printed_equation() {
        let run = |lambda6: f64, p_ip: f64| {
            let mut trust = [1.0, 0.5];
            let params = Params {
                lambda6,
                ..params()
            };
            update_trust(
                &params,
                0,
                &mut trust,
                &[],
                &[0.0, f64::INFINITY],
                &[0.0, p_ip],
                1,
            );
            trust[1]
        };
        // λ6 = 0.1, p = −0.5: 0.5 + 0.01 − 0.1·0.5 = 0.46.
        assert!(close(run(0.1, -0.5), 0.46));
        // Positive predictability never raises trust through this term.
        assert!(close(run(0.1, 0.7), 0.51));
        // λ6 = 0: the printed eq 179, whatever the predictability.
        assert!(close(run(0.0, -0.5), 0.51));
        assert!(close(run(0.0, -1.0), run(0.0, 1.0)));
    }

    #[test]
    fn saturates_at_plus_and_minus_one() {
        let growth = Params {
            lambda1: 0.5,
            ..params()
        };
        let mut trust = [1.0, 0.9];
        update_trust(
            &growth,
            0,
            &mut trust,
            &[],
            &[0.0, f64::INFINITY],
            &[0.0; 2],
            1,
        );
        assert_eq!(trust[1], 1.0);
        let crash = Params {
            lambda2: 5.0,
            ..params()
        };
        let mut trust = [1.0, -0.9];
        update_trust(&crash, 0, &mut trust, &[], &[0.0, 0.0], &[0.0; 2], 1);
        assert_eq!(trust[1], -1.0);
    }

    #[test]
    fn self_trust_stays_one_and_disabled_trust_holds_one() {
        let mut trust = [0.3, -0.4, 0.2];
        let crash = Params {
            lambda2: 5.0,
            ..params()
        };
        update_trust(&crash, 1, &mut trust, &[], &[0.0; 3], &[-1.0; 3], 1);
        assert_eq!(trust[1], 1.0);
        assert_eq!(trust[0], -1.0);
        let off = Params {
            trust_enabled: false,
            ..crash
        };
        update_trust(&off, 1, &mut trust, &[], &[0.0; 3], &[-1.0; 3], 1);
        assert_eq!(trust, [1.0; 3]);
    }

    #[test]
    fn malformed_voters_are_ignored_and_many_voters_work() {
        let mut trust = [1.0, 1.0, 0.2];
        let short = [1.0];
        let row = [1.0, 1.0, -1.0];
        // A short row, a vote from self and an out-of-range index: no effect.
        let heard: [(usize, &[f64]); 3] = [(1, &short), (0, &row), (7, &row)];
        let far = [f64::INFINITY; 3];
        update_trust(&params(), 0, &mut trust, &heard, &far, &[0.0; 3], 1);
        assert!(close(trust[2], 0.21), "{}", trust[2]);
        // More voters than fit inline (all duplicates of node 1, weight 1):
        // (0.2 − 40) / 41 + 0.01.
        let mut trust = [1.0, 1.0, 0.2];
        let heard: Vec<(usize, &[f64])> = (0..40).map(|_| (1, &row[..])).collect();
        update_trust(&params(), 0, &mut trust, &heard, &far, &[0.0; 3], 1);
        assert!(close(trust[2], (0.2 - 40.0) / 41.0 + 0.01), "{}", trust[2]);
    }

    #[test]
    fn a_step_over_several_ticks_equals_the_quiet_ticks_then_the_vote() {
        let heard_row = [0.2, 1.0, -0.4];
        let heard = [(1, &heard_row[..])];
        // Robot 2 close (proximity penalty), robot 1 far; 2 unpredictable.
        let distances = [0.0, 5.0, 0.12];
        let predictability = [0.0, 0.3, -0.5];
        for start in [[1.0, 0.6, 0.1], [1.0, 0.995, -0.98]] {
            let mut at_once = start;
            update_trust(
                &params(),
                0,
                &mut at_once,
                &heard,
                &distances,
                &predictability,
                3,
            );
            let mut by_tick = start;
            for _ in 0..2 {
                update_trust(
                    &params(),
                    0,
                    &mut by_tick,
                    &[],
                    &distances,
                    &predictability,
                    1,
                );
            }
            update_trust(
                &params(),
                0,
                &mut by_tick,
                &heard,
                &distances,
                &predictability,
                1,
            );
            for (a, b) in at_once.iter().zip(&by_tick) {
                assert!(close(*a, *b), "{at_once:?} vs {by_tick:?}");
            }
        }
        // Three quiet ticks from 0.5 with nothing near: 0.5 + 3·λ1.
        let mut trust = [1.0, 0.5];
        update_trust(&params(), 0, &mut trust, &[], &[0.0, 5.0], &[0.0; 2], 3);
        assert!(close(trust[1], 0.53), "{trust:?}");
    }

    fn robust(
        trust: &mut [f64],
        suspect: &mut [bool],
        heard: &[(usize, &[f64])],
        evidence: &[PeerEvidence],
    ) {
        let n = trust.len();
        update_trust_robust(
            &params(),
            &TrustConfig::default(),
            0,
            trust,
            suspect,
            heard,
            &vec![1.0; n],
            evidence,
            &vec![f64::INFINITY; n],
            &vec![0.0; n],
            1,
        );
    }

    #[test]
    fn the_trimmed_vote_drops_one_forged_row_and_keeps_the_honest_ones() {
        // Node 0 trusts 1, 2, 3 fully; 3 reports −1 for 4. F = 1 drops the
        // one vote below t_04 = 1: node 4 stays trusted.
        let mut trust = [1.0, 1.0, 1.0, 1.0, 1.0];
        let honest = [1.0; 5];
        let forged = [-1.0, -1.0, -1.0, 1.0, -1.0];
        let heard: [(usize, &[f64]); 3] = [(1, &honest), (2, &honest), (3, &forged)];
        let mut suspect = [false; 5];
        robust(&mut trust, &mut suspect, &heard, &[PeerEvidence::NONE; 5]);
        assert_eq!(trust[4], 1.0, "{trust:?}");
        // The thesis's average lets it through: (1 + 1 + 1 − 1)/4 + λ1.
        let mut thesis = [1.0; 5];
        update_trust(
            &params(),
            0,
            &mut thesis,
            &heard,
            &[f64::INFINITY; 5],
            &[0.0; 5],
            1,
        );
        assert!(close(thesis[4], 0.5 + 0.01), "{thesis:?}");
    }

    #[test]
    fn the_vote_cannot_turn_a_robot_against_a_peer_it_vouches_for() {
        // Two forged rows against node 4 among three voters: F = 1 trims
        // one, the other pulls t_04 down, unless node 0 vouches for 4
        // (its claims held against the board lately, no danger from it).
        let honest = [1.0; 5];
        let forged = [-1.0, -1.0, -1.0, 1.0, -1.0];
        let heard: [(usize, &[f64]); 3] = [(1, &honest), (2, &forged), (3, &forged)];
        let run = |e: PeerEvidence| {
            let mut trust = [1.0, 1.0, 1.0, 1.0, 0.6];
            let mut evidence = [PeerEvidence::NONE; 5];
            evidence[4] = e;
            robust(&mut trust, &mut [false; 5], &heard, &evidence);
            trust[4]
        };
        // (0.6 − 1)/2 + λ1.
        assert!(
            close(run(PeerEvidence::NONE), -0.19),
            "{}",
            run(PeerEvidence::NONE)
        );
        let vouched = PeerEvidence {
            observed: true,
            check: Check::Held,
            vouched: true,
            ..PeerEvidence::NONE
        };
        // The vote held at its own 0.6, and λ1 on top.
        assert!(close(run(vouched), 0.6 + 0.01), "{}", run(vouched));
        // Honest votes above it still raise it.
        let mut trust = [1.0, 1.0, 1.0, 1.0, 0.6];
        let mut evidence = [PeerEvidence::NONE; 5];
        evidence[4] = vouched;
        let praise: [(usize, &[f64]); 2] = [(1, &honest), (2, &honest)];
        robust(&mut trust, &mut [false; 5], &praise, &evidence);
        assert!(trust[4] > 0.6 + 0.01, "{trust:?}");
    }

    #[test]
    fn the_trimmed_vote_is_a_weighted_mean_of_the_rest() {
        // Own 0.2; votes 1.0 (w 1), 0.6 (w 0.5), −0.4 (w 1): F = 1 drops
        // 1.0 (highest above) and −0.4 (lowest below), leaving 0.6:
        // (0.2 + 0.5·0.6)/1.5 + λ1.
        let mut trust = [1.0, 1.0, 0.5, 1.0, 0.2];
        let (a, b, c) = ([1.0; 5], [0.6; 5], [-0.4; 5]);
        let heard: [(usize, &[f64]); 3] = [(1, &a), (2, &b), (3, &c)];
        let mut suspect = [false; 5];
        robust(&mut trust, &mut suspect, &heard, &[PeerEvidence::NONE; 5]);
        assert!(close(trust[4], 0.5 / 1.5 + 0.01), "{trust:?}");
    }

    #[test]
    fn a_caught_liar_is_forgiven_only_by_checks_that_hold() {
        let lie = PeerEvidence {
            observed: true,
            check: Check::Lie,
            ..PeerEvidence::NONE
        };
        let held = PeerEvidence {
            check: Check::Held,
            ..lie
        };
        let mut trust = [1.0, 1.0];
        let mut suspect = [false; 2];
        for _ in 0..3 {
            robust(&mut trust, &mut suspect, &[], &[PeerEvidence::NONE, lie]);
        }
        // 1 − 3·0.5 + λ1 = −0.49: caught after three lies, growing only
        // at the first (not yet suspect then).
        assert!(close(trust[1], -0.49), "{trust:?}");
        assert!(suspect[1]);
        // Trusted voters vouching for it cannot raise it…
        let vouch = [1.0, 1.0];
        let heard: [(usize, &[f64]); 1] = [(0, &vouch)];
        robust(&mut trust, &mut suspect, &heard, &[PeerEvidence::NONE; 2]);
        assert!(close(trust[1], -0.49), "{trust:?}");
        // …nor do ticks without a check; a held check gives λ1.
        robust(&mut trust, &mut suspect, &[], &[PeerEvidence::NONE, held]);
        assert!(close(trust[1], -0.48), "{trust:?}");
        // Back at 0 it is no longer suspect and grows like anyone.
        for _ in 0..48 {
            robust(&mut trust, &mut suspect, &[], &[PeerEvidence::NONE, held]);
        }
        assert!(trust[1] >= 0.0 && !suspect[1], "{trust:?} {suspect:?}");
        let before = trust[1];
        robust(&mut trust, &mut suspect, &[], &[PeerEvidence::NONE; 2]);
        assert!(close(trust[1], before + 0.01), "{trust:?}");
    }

    #[test]
    fn a_vote_forger_stays_suspect_between_its_messages_while_its_rows_are_judged_forged() {
        // Node 1 forged rows (vote lie); trusted voters 2 and 3 vouch for it
        // on every tick, it speaks one tick in five.
        let forged = PeerEvidence {
            vote_lie: true,
            standing: true,
            ..PeerEvidence::NONE
        };
        let silent_between = PeerEvidence {
            standing: true,
            ..PeerEvidence::NONE
        };
        let vouch = [1.0; 4];
        let heard: [(usize, &[f64]); 2] = [(2, &vouch), (3, &vouch)];
        let mut trust = [1.0; 4];
        let mut suspect = [false; 4];
        for k in 0..40 {
            let e = if k % 5 == 0 { forged } else { silent_between };
            robust(
                &mut trust,
                &mut suspect,
                &heard,
                &[
                    PeerEvidence::NONE,
                    e,
                    PeerEvidence::NONE,
                    PeerEvidence::NONE,
                ],
            );
            assert!(suspect[1], "tick {k}: {trust:?}");
        }
        // 8 messages at −0.2 each, never lifted in between: caught.
        assert!(trust[1] < 0.0, "{trust:?}");
        // Once its rows agree again (the cause no longer stands) and its
        // trust is back at 0 it is cleared, and the vote lifts it again.
        let mut trust = [1.0, 0.0, 1.0, 1.0];
        let mut suspect = [false, true, false, false];
        robust(&mut trust, &mut suspect, &heard, &[PeerEvidence::NONE; 4]);
        assert!(!suspect[1]);
        robust(&mut trust, &mut suspect, &heard, &[PeerEvidence::NONE; 4]);
        assert!(trust[1] > 0.5, "{trust:?}");
    }

    #[test]
    fn the_vote_cannot_lift_a_peer_in_a_near_miss_and_honest_crowding_costs_nothing() {
        let p = Params {
            lambda2: 8.0,
            r_min: 0.08,
            ..params()
        };
        let vouch = [1.0; 3];
        let heard: [(usize, &[f64]); 1] = [(2, &vouch)];
        let run = |e: PeerEvidence| {
            let mut trust = [1.0, 0.5, 1.0];
            update_trust_robust(
                &p,
                &TrustConfig::default(),
                0,
                &mut trust,
                &mut [false; 3],
                &heard,
                &[1.0; 3],
                &[PeerEvidence::NONE, e, PeerEvidence::NONE],
                &[0.0, 0.22, 1.0],
                &[0.0; 3],
                1,
            );
            trust[1]
        };
        let crowding = PeerEvidence {
            observed: true,
            ..PeerEvidence::NONE
        };
        let near_miss = PeerEvidence {
            near_miss: true,
            ..crowding
        };
        // Crowding at 0.22 m by a robot that keeps the barrier: the vote
        // (F = 1 drops the one vote above) and λ1, no proximity charge.
        assert!(close(run(crowding), 0.5 + 0.01), "{}", run(crowding));
        // The same distance in a near miss: charged, and not lifted.
        let charged = 0.5 + 0.01 - 8.0 * (-(0.22f64 * 0.22) / (2.0 * 0.08 * 0.08)).exp();
        assert!(close(run(near_miss), charged), "{}", run(near_miss));
        // Breaking the barrier: also the danger penalty.
        let danger = PeerEvidence {
            endangering: true,
            ..crowding
        };
        let cfg = TrustConfig::default();
        assert!(
            close(run(danger), charged - cfg.danger_penalty),
            "{}",
            run(danger)
        );
        // Chasing a robot that escapes it: the chase penalty, and the vote
        // cannot lift it (no proximity charge: no near miss).
        let chase = PeerEvidence {
            chasing: true,
            ..crowding
        };
        assert!(cfg.chase_penalty > 0.0);
        assert!(
            close(run(chase), 0.5 + 0.01 - cfg.chase_penalty),
            "{}",
            run(chase)
        );
    }

    #[test]
    fn a_voter_that_disagrees_with_what_is_sensed_loses_its_weight() {
        // Same votes as the first test but two forged rows, F = 1: with
        // full agreement one forged vote gets through; with the forgers'
        // agreement at 0 neither counts.
        let honest = [1.0; 5];
        let forged = [-1.0, -1.0, -1.0, -1.0, -1.0];
        let heard: [(usize, &[f64]); 3] = [(1, &honest), (2, &forged), (3, &forged)];
        let run = |agreement: [f64; 5]| {
            let mut trust = [1.0; 5];
            update_trust_robust(
                &params(),
                &TrustConfig::default(),
                0,
                &mut trust,
                &mut [false; 5],
                &heard,
                &agreement,
                &[PeerEvidence::NONE; 5],
                &[f64::INFINITY; 5],
                &[0.0; 5],
                1,
            );
            trust[4]
        };
        assert!(run([1.0; 5]) < 0.5);
        assert_eq!(run([1.0, 1.0, 0.0, 0.0, 1.0]), 1.0);
    }

    proptest::proptest! {
        /// W-MSR's guarantee: with at most F forged votes, the new value
        /// (before growth and penalties) lies within the range of the
        /// observer's own value and the honest votes.
        #[test]
        fn f_forged_votes_cannot_move_trust_outside_the_honest_range(
            own in -1.0f64..1.0,
            honest in proptest::collection::vec(-1.0f64..1.0, 2..6),
            forged in proptest::collection::vec(-1.0f64..1.0, 0..2),
            weights in proptest::collection::vec(0.05f64..1.0, 8),
        ) {
            let n = honest.len() + forged.len() + 2;
            let target = n - 1;
            let rows: Vec<Vec<f64>> = honest.iter().chain(&forged)
                .map(|&v| { let mut r = vec![1.0; n]; r[target] = v; r })
                .collect();
            let heard: Vec<(usize, &[f64])> = rows.iter().enumerate()
                .map(|(k, r)| (k + 1, r.as_slice())).collect();
            let mut trust = vec![1.0; n];
            for (k, w) in weights.iter().enumerate().take(rows.len()) {
                trust[k + 1] = *w;
            }
            trust[target] = own;
            let no_growth = Params { lambda1: 0.0, lambda2: 0.0, lambda6: 0.0, ..params() };
            update_trust_robust(
                &no_growth,
                &TrustConfig::default(),
                0,
                &mut trust,
                &mut vec![false; n],
                &heard,
                &vec![1.0; n],
                &vec![PeerEvidence::NONE; n],
                &vec![f64::INFINITY; n],
                &vec![0.0; n],
                1,
            );
            let lo = honest.iter().copied().fold(own, f64::min);
            let hi = honest.iter().copied().fold(own, f64::max);
            proptest::prop_assert!(trust[target] >= lo - 1e-12 && trust[target] <= hi + 1e-12,
                "{} outside [{lo}, {hi}]", trust[target]);
        }

        /// What robust trust's skip of an entry at full trust rests on: with
        /// `own` and every weighed vote at 1, the vote is 1 to the bit,
        /// whatever the weights, the trim and the rows that do not vote.
        #[test]
        fn a_unanimous_full_trust_vote_is_one_to_the_bit(
            weights in proptest::collection::vec(
                proptest::prop_oneof![proptest::strategy::Just(0.0f64), 0.0f64..=1.0], 0..12),
            silent in proptest::collection::vec(-1.0f64..1.0, 12),
            f in 0usize..3,
        ) {
            let rows: Vec<[f64; 2]> = weights.iter().zip(&silent)
                .map(|(&w, &s)| [0.5, if w > 0.0 { 1.0 } else { s }])
                .collect();
            let heard: Vec<(usize, &[f64])> = rows.iter().enumerate()
                .map(|(k, r)| (k, r.as_slice())).collect();
            proptest::prop_assert!(unanimous_at_full_trust(1.0, 1, &heard, &weights));
            let mut kept = vec![false; heard.len()];
            let vote = trimmed_vote(1.0, 1, &heard, &weights, &mut kept, f);
            proptest::prop_assert_eq!(vote.to_bits(), 1.0f64.to_bits());
        }
    }

    /// Unanimity at full trust counts only the weighed votes and needs the
    /// robot's own entry at 1.
    #[test]
    fn unanimity_at_full_trust_counts_the_weighed_votes_and_the_own_entry() {
        let (full, dipped) = ([1.0, 1.0], [1.0, 0.0]);
        let heard: [(usize, &[f64]); 2] = [(1, &full), (2, &dipped)];
        assert!(!unanimous_at_full_trust(1.0, 1, &heard, &[1.0, 1.0]));
        let mut kept = [false; 2];
        assert_eq!(
            trimmed_vote(1.0, 1, &heard, &[1.0, 1.0], &mut kept, 0),
            2.0 / 3.0
        );
        // The dipped row does not vote: unanimous again.
        assert!(unanimous_at_full_trust(1.0, 1, &heard, &[1.0, 0.0]));
        // Own trust below 1: not unanimous at full trust.
        assert!(!unanimous_at_full_trust(0.5, 1, &heard[..1], &[1.0]));
    }
}
