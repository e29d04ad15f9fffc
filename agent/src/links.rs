//! The network-formation game, thesis eqs 190–196, solved exactly.
//!
//! Every tick node i makes two choices (eqs 190–191):
//!
//! * **IN** (b_i*): whom to ask for data, among the visible nodes V_i
//!   (eq 177, [`visible`]), maximising eq 193
//!   `U^b(S) = −C(|S|) + Σ_{j∈S} [α|t_ij| − γ·δ(t_ij)·t_ij·p_ij − ρ·h_j]`.
//!   α prefers nodes that are strongly trusted *or* strongly distrusted (the
//!   latter must be watched closely to avoid collisions), γ discounts nodes
//!   that are trusted and predictable (their state is already well estimated
//!   locally), ρ prefers nodes close to the leader (short graphs).
//! * **OUT** (a_i*): whom to send data to, among the nodes that asked (R_i),
//!   maximising eq 192 `U^a(S) = −C^o(|S|) + β·Σ_{j∈S} E(d_j)`, where E
//!   (eq 196) favours askers with few inputs so no node is left without any.
//!
//! Both utilities are a cost that depends only on the degree |S| plus a sum
//! of per-candidate scores. For a fixed degree d the best set is therefore
//! the d highest scores, and the optimum is the best over d of
//! `prefix_sum(d) − C(d)`: sort once, scan d = 0..=min(d_max, n). That is
//! O(n log n) and exact; subsets are never enumerated (the property test
//! checks it against enumeration). Ties are broken deterministically: equal
//! scores by the smaller index, equal utilities by the smaller degree.
//!
//! **Deviation from the printed eqs 194–195**: the barrier
//! `C(d) = −c·log(1 − (d/d_max)²)` is infinite at d = d_max, so only
//! d_max − 1 links would ever be chosen. We shift the denominator to
//! d_max + 1, `C(d) = −c·log(1 − (d/(d_max + 1))²)`, so the configured d_max
//! is the largest degree users actually get; degrees above d_max are
//! infeasible (cost +∞). eq 196 already has d_max + 1 in its denominator and
//! is used as printed, with d_j clamped to [0, d_max].

use swarm_common::scenario::Params;

/// The degree barrier of eqs 194–195 with the shifted denominator:
/// `C(d) = −cost·ln(1 − (d/(d_max + 1))²)`; `+∞` for `degree > d_max`.
pub fn degree_cost(cost: f64, degree: usize, d_max: u32) -> f64 {
    if degree > d_max as usize {
        return f64::INFINITY;
    }
    if degree == 0 {
        return 0.0;
    }
    let x = degree as f64 / (f64::from(d_max) + 1.0);
    -cost * (1.0 - x * x).ln()
}

/// One candidate's term in eq 193:
/// `α|t_ij| − γ·δ(t_ij)·t_ij·p_ij − ρ·h_j` (δ the Heaviside step, t > 0).
pub fn in_score(params: &Params, trust: f64, predictability: f64, hops: u32) -> f64 {
    let trusted = if trust > 0.0 {
        trust * predictability
    } else {
        0.0
    };
    params.alpha * trust.abs() - params.gamma * trusted - params.rho * f64::from(hops)
}

/// Which IN utility (eq 193) a node uses.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum LinkUtility {
    /// Eq 193 as in the thesis ([`in_score`]): distance plays no part.
    #[default]
    Thesis,
    /// Eq 193 plus a term for nearness and approach ([`neighbour_term`]).
    Neighbours(NeighbourLinks),
}

/// The neighbour term added to eq 193 (issue 10; docs/model.md, "Beyond the
/// thesis"; switched by `scaling.neighbour_links`). With d_max links a tick and a
/// utility that ignores distance, a near neighbour in a crowd of 50 is heard
/// about every 1.3 s, so its estimate drifts by about the whole clearance;
/// this term asks first the peers that are near now, or soon will be:
///
/// `κ·exp(−d_τ/d₀)`, d_τ = max(0, d − τ·max(0, closing speed)),
///
/// the distance the peer would be at after τ seconds at its current closing
/// speed. Nearer and faster-approaching peers score higher; a receding peer
/// scores as if it stood still (it is still near); far peers fall to 0 and
/// the thesis's terms rank them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NeighbourLinks {
    /// κ: the term's weight at distance 0 (comparable with α = 1.1).
    pub weight: f64,
    /// d₀: the length over which it falls by e (m).
    pub length: f64,
    /// τ: how far ahead an approach is projected (s).
    pub horizon: f64,
}

impl Default for NeighbourLinks {
    /// κ = 1, d₀ = 0.3 m (about twice the contact distance), τ = 1 s.
    fn default() -> Self {
        Self {
            weight: 1.0,
            length: 0.3,
            horizon: 1.0,
        }
    }
}

/// The neighbour term for a peer at `distance` (m) closing at
/// `closing_speed` (m/s, positive when approaching). A non-finite distance
/// (a peer never heard of) scores 0.
pub fn neighbour_term(links: &NeighbourLinks, distance: f64, closing_speed: f64) -> f64 {
    if !distance.is_finite() {
        return 0.0;
    }
    let approach = if closing_speed > 0.0 {
        closing_speed
    } else {
        0.0
    };
    let projected = (distance - links.horizon * approach).max(0.0);
    links.weight * (-projected / links.length).exp()
}

/// How fast two nodes close in on each other (m/s, positive when
/// approaching), from the relative position `offset` (peer minus self) and
/// relative velocity `relative_velocity` (peer minus self); 0 for
/// coincident nodes.
pub fn closing_speed(offset: [f64; 2], relative_velocity: [f64; 2]) -> f64 {
    let distance = offset[0].hypot(offset[1]);
    if distance < 1e-9 || !distance.is_finite() {
        return 0.0;
    }
    -(offset[0] * relative_velocity[0] + offset[1] * relative_velocity[1]) / distance
}

/// A candidate's IN score under `utility`: [`in_score`] for the thesis,
/// plus [`neighbour_term`] for [`LinkUtility::Neighbours`].
pub fn in_score_with(
    params: &Params,
    utility: &LinkUtility,
    trust: f64,
    predictability: f64,
    hops: u32,
    distance: f64,
    closing: f64,
) -> f64 {
    let thesis = in_score(params, trust, predictability, hops);
    match utility {
        LinkUtility::Thesis => thesis,
        LinkUtility::Neighbours(links) => thesis + neighbour_term(links, distance, closing),
    }
}

/// One asker's term in eq 192: `β·E(d_j)` with eq 196
/// `E(d_j) = −c_e·ln(1 − ((d_max_in − d_j)/(d_max_in + 1))²)`, d_j (the
/// asker's in-degree, sent with its request) clamped to [0, d_max_in].
pub fn out_score(params: &Params, asker_in_degree: u32) -> f64 {
    let d_max = f64::from(params.d_max_in);
    let d = f64::from(asker_in_degree.min(params.d_max_in));
    let x = (d_max - d) / (d_max + 1.0);
    params.beta * -params.c_e * (1.0 - x * x).ln()
}

/// The exact optimum of `−C(|S|) + Σ_{j∈S} score_j` over subsets S of the
/// candidates with |S| ≤ d_max, C = [`degree_cost`]`(cost, ·, d_max)`.
///
/// `candidates` are `(index, score)`. Returns the chosen indices sorted
/// ascending, and the utility (0 for the empty set). Candidates with a
/// non-finite score are never chosen.
pub fn choose(candidates: &[(usize, f64)], cost: f64, d_max: u32) -> (Vec<usize>, f64) {
    let mut chosen = Vec::new();
    let utility = choose_into(candidates, cost, d_max, &mut Vec::new(), &mut chosen);
    (chosen, utility)
}

/// [`choose`] into `chosen` (cleared first), `ranked` being scratch: no
/// allocation once both have grown to the candidates' count.
pub fn choose_into(
    candidates: &[(usize, f64)],
    cost: f64,
    d_max: u32,
    ranked: &mut Vec<(usize, f64)>,
    chosen: &mut Vec<usize>,
) -> f64 {
    ranked.clear();
    ranked.extend(candidates.iter().copied().filter(|(_, s)| s.is_finite()));
    // Highest score first; equal scores by the smaller index.
    ranked.sort_unstable_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let max_degree = ranked.len().min(d_max as usize);
    let (mut best_degree, mut best_utility) = (0, 0.0);
    let mut prefix = 0.0;
    for (d, &(_, score)) in ranked.iter().enumerate().take(max_degree) {
        prefix += score;
        let utility = prefix - degree_cost(cost, d + 1, d_max);
        // Strictly better only: equal utilities keep the smaller degree.
        if utility > best_utility {
            best_degree = d + 1;
            best_utility = utility;
        }
    }
    chosen.clear();
    chosen.extend(ranked[..best_degree].iter().map(|&(j, _)| j));
    chosen.sort_unstable();
    best_utility
}

/// Scratch for the link choices' `_into` forms, kept between ticks.
#[derive(Clone, Debug, Default)]
pub struct ChoiceScratch {
    scored: Vec<(usize, f64)>,
    ranked: Vec<(usize, f64)>,
    turns: Vec<(usize, u64, f64)>,
    degree: Vec<usize>,
}

impl ChoiceScratch {
    /// Scratch for choices among up to `n` nodes, which never grows.
    pub fn for_nodes(n: usize) -> Self {
        Self {
            scored: Vec::with_capacity(n),
            ranked: Vec::with_capacity(n),
            turns: Vec::with_capacity(n),
            degree: Vec::with_capacity(n),
        }
    }
}

/// IN choice (b_i*): candidates `(index, in_score)` from [`in_score`], cost
/// `c`, limit `d_max_in`. Returns the indices to ask, ascending.
pub fn choose_in(params: &Params, candidates: &[(usize, f64)]) -> Vec<usize> {
    choose(candidates, params.c, params.d_max_in).0
}

/// [`choose_in`] into `chosen`, without allocating once the scratch has grown.
pub fn choose_in_into(
    params: &Params,
    candidates: &[(usize, f64)],
    scratch: &mut ChoiceScratch,
    chosen: &mut Vec<usize>,
) {
    choose_into(
        candidates,
        params.c,
        params.d_max_in,
        &mut scratch.ranked,
        chosen,
    );
}

/// OUT choice (a_i*): askers `(index, asker in-degree)`, scored by
/// [`out_score`], cost `c_out`, limit `d_max_out`. Returns the indices to
/// send to, ascending.
pub fn choose_out(params: &Params, askers: &[(usize, u32)]) -> Vec<usize> {
    let mut chosen = Vec::new();
    choose_out_into(params, askers, &mut ChoiceScratch::default(), &mut chosen);
    chosen
}

/// [`choose_out`] into `chosen`, without allocating once the scratch has grown.
pub fn choose_out_into(
    params: &Params,
    askers: &[(usize, u32)],
    scratch: &mut ChoiceScratch,
    chosen: &mut Vec<usize>,
) {
    let ChoiceScratch { scored, ranked, .. } = scratch;
    scored.clear();
    scored.extend(askers.iter().map(|&(j, d)| (j, out_score(params, d))));
    choose_into(scored, params.c_out, params.d_max_out, ranked, chosen);
}

/// The OUT choice with turns (robust trust): as many askers as
/// [`choose_out`] answers, the same ones, except that an asker this node
/// has left waiting `patience` ticks or more since it first asked
/// (`waited`) goes first, the longest waiting first. Eq 192 alone declines the same asker
/// tick after tick when more ask than it serves (equal in-degrees tie to
/// the smaller index), so a live peer looked silent to it; with turns no
/// asker waits much beyond `patience` + ⌈A / d_max_out⌉ ticks (A askers
/// waiting as long). Returns the indices ascending.
pub fn choose_out_in_turn(
    params: &Params,
    askers: &[(usize, u32)],
    waited: &[u64],
    patience: u64,
) -> Vec<usize> {
    let mut chosen = Vec::new();
    choose_out_in_turn_into(
        params,
        askers,
        waited,
        patience,
        &mut ChoiceScratch::default(),
        &mut chosen,
    );
    chosen
}

/// [`choose_out_in_turn`] into `chosen`, without allocating once the
/// scratch has grown.
pub fn choose_out_in_turn_into(
    params: &Params,
    askers: &[(usize, u32)],
    waited: &[u64],
    patience: u64,
    scratch: &mut ChoiceScratch,
    chosen: &mut Vec<usize>,
) {
    let mut degree = std::mem::take(&mut scratch.degree);
    choose_out_into(params, askers, scratch, &mut degree);
    let turns = &mut scratch.turns;
    turns.clear();
    turns.extend(
        askers
            .iter()
            .zip(waited)
            .map(|(&(j, d), &w)| (j, if w >= patience { w } else { 0 }, out_score(params, d))),
    );
    turns.sort_unstable_by(|a, b| b.1.cmp(&a.1).then(b.2.total_cmp(&a.2)).then(a.0.cmp(&b.0)));
    chosen.clear();
    chosen.extend(turns.iter().take(degree.len()).map(|&(j, _, _)| j));
    chosen.sort_unstable();
    scratch.degree = degree;
}

/// eq 177: the indices j ≠ i with ‖x_i − x_j‖ < r_vis, ascending. Nodes with
/// a non-finite position are never visible.
pub fn visible(positions: &[[f64; 2]], i: usize, r_vis: f64) -> Vec<usize> {
    let Some(&[xi, yi]) = positions.get(i) else {
        return Vec::new();
    };
    positions
        .iter()
        .enumerate()
        .filter(|&(j, &[xj, yj])| j != i && (xi - xj).hypot(yi - yj) < r_vis)
        .map(|(j, _)| j)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::seq::SliceRandom;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn an_asker_declined_too_long_is_answered_first() {
        let p = Params::default();
        // Four askers with equal in-degrees: eq 192 alone answers the two
        // smallest indices, every tick.
        let askers = [(1, 2), (3, 2), (5, 2), (7, 2)];
        let degree = choose_out(&p, &askers).len();
        assert!(degree >= 1 && degree < askers.len(), "{degree}");
        // Nobody kept waiting: eq 192's choice.
        assert_eq!(
            choose_out_in_turn(&p, &askers, &[0, 3, 9, 9], 10),
            choose_out(&p, &askers)
        );
        // With turns, each asker is answered within patience + ⌈4 / degree⌉ ticks.
        let patience = 10;
        let mut waited = [0u64; 4];
        let mut last_answered = [0u64; 4];
        for tick in 1..60u64 {
            let chosen = choose_out_in_turn(&p, &askers, &waited, patience);
            assert_eq!(chosen.len(), degree);
            for (k, &(j, _)) in askers.iter().enumerate() {
                if chosen.contains(&j) {
                    assert!(
                        tick - last_answered[k] <= patience + 4u64.div_ceil(degree as u64),
                        "{j} waited since {}",
                        last_answered[k]
                    );
                    last_answered[k] = tick;
                    waited[k] = 0;
                } else {
                    waited[k] += 1;
                }
            }
        }
        assert!(last_answered.iter().all(|&t| t > 40), "{last_answered:?}");
        // Among askers not kept waiting, eq 196 decides: in-degree 3 last.
        let mixed = [(1, 3), (2, 0), (4, 1), (6, 2)];
        assert_eq!(
            choose_out_in_turn(&p, &mixed, &[5; 4], 10),
            choose_out(&p, &mixed)
        );
        assert!(!choose_out(&p, &mixed).contains(&1));
        assert!(choose_out_in_turn(&p, &mixed, &[12, 0, 0, 0], 10).contains(&1));
    }

    #[test]
    fn barrier_values_by_hand() {
        // d_max = 2 ⇒ denominator 3.
        assert_eq!(degree_cost(0.2, 0, 2), 0.0);
        // d = 1: −0.2·ln(1 − 1/9) = 0.2·ln(9/8) = 0.2·0.1177830 = 0.0235566.
        assert!(close(degree_cost(0.2, 1, 2), 0.2 * (9.0f64 / 8.0).ln()));
        assert!((degree_cost(0.2, 1, 2) - 0.023_556_607).abs() < 1e-9);
        // d = 2 = d_max is finite: 0.2·ln(9/5) = 0.2·0.5877867 = 0.1175573.
        assert!(close(degree_cost(0.2, 2, 2), 0.2 * (9.0f64 / 5.0).ln()));
        assert!((degree_cost(0.2, 2, 2) - 0.117_557_333).abs() < 1e-9);
        // Beyond d_max: infeasible.
        assert_eq!(degree_cost(0.2, 3, 2), f64::INFINITY);
        // E (eq 196) with c_e = β = 1, d_max_in = 2: ln(9/5), ln(9/8), 0, and
        // in-degrees above d_max_in clamp to 0.
        let p = Params {
            c_e: 1.0,
            beta: 1.0,
            d_max_in: 2,
            ..Params::default()
        };
        assert!(close(out_score(&p, 0), (9.0f64 / 5.0).ln()));
        assert!(close(out_score(&p, 1), (9.0f64 / 8.0).ln()));
        assert_eq!(out_score(&p, 2), 0.0);
        assert_eq!(out_score(&p, 7), 0.0);
        // β scales it.
        let p = Params { beta: 0.5, ..p };
        assert!(close(out_score(&p, 1), 0.5 * (9.0f64 / 8.0).ln()));
    }

    #[test]
    fn in_score_by_hand() {
        let p = Params {
            alpha: 1.0,
            gamma: 0.8,
            rho: 0.05,
            ..Params::default()
        };
        // 1·0.9 − 0.8·0.9·0.5 − 0.05·3 = 0.9 − 0.36 − 0.15 = 0.39.
        assert!(close(in_score(&p, 0.9, 0.5, 3), 0.39));
        // Distrusted: no γ term even with negative predictability: 0.6 − 0.05.
        assert!(close(in_score(&p, -0.6, -1.0, 1), 0.55));
    }

    #[test]
    fn configured_d_max_is_reachable_and_never_exceeded() {
        for d_max in 1..=5 {
            let candidates: Vec<(usize, f64)> = (0..10).map(|j| (j, 100.0)).collect();
            let (chosen, utility) = choose(&candidates, 1.0, d_max);
            assert_eq!(chosen.len(), d_max as usize);
            // Ties by the smaller index.
            assert_eq!(chosen, (0..d_max as usize).collect::<Vec<_>>());
            assert!(utility.is_finite() && utility > 0.0);
        }
        // Fewer candidates than d_max: all of them.
        assert_eq!(choose(&[(4, 1.0), (2, 1.0)], 0.1, 5).0, [2, 4]);
    }

    #[test]
    fn unattractive_candidates_are_not_chosen() {
        assert_eq!(choose(&[], 0.2, 3), (vec![], 0.0));
        assert_eq!(choose(&[(0, -0.1), (1, 0.0)], 0.2, 3), (vec![], 0.0));
        // A score below the marginal barrier cost is not worth a link:
        // C(1) = 0.2·ln(9/8) = 0.0236 > 0.02.
        assert!(choose(&[(3, 0.02)], 0.2, 2).0.is_empty());
        assert_eq!(choose(&[(3, 0.03)], 0.2, 2).0, [3]);
        assert!(
            choose(&[(3, f64::NAN), (4, f64::INFINITY)], 0.2, 2)
                .0
                .is_empty()
        );
        // Highest scores win, returned ascending.
        let (chosen, u) = choose(&[(9, 0.5), (1, 0.1), (5, 0.9), (2, 0.7)], 0.0, 2);
        assert_eq!(chosen, [2, 5]);
        assert!(close(u, 1.6));
    }

    /// Best utility over every subset of size ≤ d_max, by enumeration.
    fn brute_force(candidates: &[(usize, f64)], cost: f64, d_max: u32) -> f64 {
        let n = candidates.len();
        let mut best = f64::NEG_INFINITY;
        for mask in 0u32..(1 << n) {
            let size = mask.count_ones() as usize;
            if size > d_max as usize {
                continue;
            }
            let sum: f64 = (0..n)
                .filter(|k| mask & (1 << k) != 0)
                .map(|k| candidates[k].1)
                .sum();
            best = best.max(sum - degree_cost(cost, size, d_max));
        }
        best
    }

    #[test]
    fn sorting_matches_subset_enumeration_on_random_instances() {
        let mut rng = ChaCha8Rng::seed_from_u64(0x5EED_0193);
        let mut pool: Vec<usize> = (0..32).collect();
        for case in 0..5000 {
            let n = rng.random_range(0..=8);
            pool.shuffle(&mut rng);
            let ties = rng.random_bool(0.3);
            let candidates: Vec<(usize, f64)> = pool[..n]
                .iter()
                .map(|&j| {
                    let score = if ties {
                        f64::from(rng.random_range(-2..=2)) * 0.25
                    } else {
                        rng.random_range(-1.5..1.5)
                    };
                    (j, score)
                })
                .collect();
            let cost = rng.random_range(0.0..2.0);
            let d_max = rng.random_range(1..=5);
            let (chosen, utility) = choose(&candidates, cost, d_max);
            let best = brute_force(&candidates, cost, d_max);
            assert!(
                (utility - best).abs() < 1e-12,
                "case {case}: {utility} vs {best} for {candidates:?}, c={cost}, d_max={d_max}"
            );
            assert!(chosen.len() <= d_max as usize, "case {case}");
            assert!(
                chosen.windows(2).all(|w| w[0] < w[1]),
                "case {case}: {chosen:?}"
            );
            // The returned utility is the chosen set's.
            let sum: f64 = chosen
                .iter()
                .map(|j| candidates.iter().find(|c| c.0 == *j).unwrap().1)
                .sum();
            assert!(
                (sum - degree_cost(cost, chosen.len(), d_max) - utility).abs() < 1e-12,
                "case {case}"
            );
        }
    }

    #[test]
    fn distrusted_peers_are_asked_more_than_trusted_predictable_ones() {
        // Thesis Figure 59: with α > 0 and a large γ, a distrusted node
        // (t = −0.8) outranks a trusted, predictable one (t = p = 0.9):
        // 0.8 vs 0.9 − 0.8·0.81 = 0.252.
        let p = Params {
            alpha: 1.0,
            gamma: 0.8,
            rho: 0.0,
            ..Params::default()
        };
        let distrusted = in_score(&p, -0.8, 0.0, 2);
        let trusted = in_score(&p, 0.9, 0.9, 2);
        assert!(
            close(distrusted, 0.8) && close(trusted, 0.252),
            "{distrusted} {trusted}"
        );
        // With one link to give, the distrusted node (index 4) gets it.
        let one = Params {
            d_max_in: 1,
            c: 0.1,
            ..p.clone()
        };
        assert_eq!(choose_in(&one, &[(3, trusted), (4, distrusted)]), [4]);
        // Without the γ discount the trusted node would win.
        let no_gamma = Params { gamma: 0.0, ..one };
        let trusted = in_score(&no_gamma, 0.9, 0.9, 2);
        assert_eq!(
            choose_in(
                &no_gamma,
                &[(3, trusted), (4, in_score(&no_gamma, -0.8, 0.0, 2))]
            ),
            [3]
        );
    }

    #[test]
    fn hops_penalty_prefers_nodes_near_the_leader() {
        let p = Params {
            alpha: 1.0,
            gamma: 0.0,
            rho: 0.05,
            d_max_in: 1,
            c: 0.1,
            ..Params::default()
        };
        let near = in_score(&p, 1.0, 0.0, 1);
        let far = in_score(&p, 1.0, 0.0, 5);
        assert_eq!(choose_in(&p, &[(0, far), (1, near)]), [1]);
    }

    #[test]
    fn out_choice_feeds_askers_with_few_inputs() {
        let p = Params {
            beta: 1.0,
            c_e: 1.0,
            c_out: 0.1,
            d_max_in: 3,
            d_max_out: 2,
            ..Params::default()
        };
        // In-degrees 3 (full: E = 0), 1, 2, 1: the two with one input win.
        assert_eq!(choose_out(&p, &[(0, 3), (1, 1), (2, 2), (3, 1)]), [1, 3]);
        assert!(choose_out(&p, &[(0, 3)]).is_empty());
        assert!(choose_out(&p, &[]).is_empty());
    }

    #[test]
    fn the_thesis_utility_stays_the_default_and_ignores_distance() {
        assert_eq!(LinkUtility::default(), LinkUtility::Thesis);
        let p = Params::default();
        for (t, pr, h, d, c) in [(0.9, 0.5, 3, 0.1, 0.3), (-0.6, -1.0, 1, 5.0, -0.2)] {
            let with = in_score_with(&p, &LinkUtility::Thesis, t, pr, h, d, c);
            assert_eq!(with, in_score(&p, t, pr, h));
        }
    }

    #[test]
    fn neighbour_term_by_hand() {
        let links = NeighbourLinks::default();
        // At 0.3 m, standing: e⁻¹. Closing at 0.1 m/s: as if at 0.2 m.
        assert!(close(neighbour_term(&links, 0.3, 0.0), (-1.0f64).exp()));
        assert!(close(
            neighbour_term(&links, 0.3, 0.1),
            (-2.0f64 / 3.0).exp()
        ));
        // Receding counts as standing; arriving within τ counts as touching.
        assert_eq!(
            neighbour_term(&links, 0.3, -0.2),
            neighbour_term(&links, 0.3, 0.0)
        );
        assert!(close(neighbour_term(&links, 0.3, 0.5), 1.0));
        assert_eq!(neighbour_term(&links, f64::INFINITY, 0.0), 0.0);
        assert_eq!(neighbour_term(&links, f64::NAN, 0.0), 0.0);
        // Closing speed: a peer 1 m ahead coming back at 0.2 m/s closes at
        // 0.2; one moving sideways does not close.
        assert!(close(closing_speed([1.0, 0.0], [-0.2, 0.0]), 0.2));
        assert!(close(closing_speed([0.0, 2.0], [0.3, 0.0]), 0.0));
        assert!(close(closing_speed([0.6, 0.8], [0.6, 0.8]), -1.0));
        assert_eq!(closing_speed([0.0, 0.0], [1.0, 0.0]), 0.0);
    }

    #[test]
    fn nearer_and_faster_approaching_peers_are_asked_first() {
        let p = Params::default();
        let utility = LinkUtility::Neighbours(NeighbourLinks::default());
        // 30 equally trusted, equally predictable peers at one hop (thesis
        // score 0.55 − 0.16 − 0.04 = 0.35), at 0.2 m, 0.3 m, …: with
        // d_max = 3 the three nearest are asked.
        let candidates: Vec<(usize, f64)> = (0..30)
            .map(|j| {
                let distance = 3.1 - 0.1 * j as f64;
                (j, in_score_with(&p, &utility, 0.5, 0.2, 1, distance, 0.0))
            })
            .collect();
        assert_eq!(choose_in(&p, &candidates), [27, 28, 29]);
        // The thesis asks by index among equals: distance is invisible to it.
        let thesis: Vec<(usize, f64)> = (0..30)
            .map(|j| {
                (
                    j,
                    in_score_with(
                        &p,
                        &LinkUtility::Thesis,
                        0.5,
                        0.2,
                        1,
                        3.1 - 0.1 * j as f64,
                        0.0,
                    ),
                )
            })
            .collect();
        assert_eq!(choose_in(&p, &thesis), [0, 1, 2]);
        // At equal distance, the peer approaching faster comes first.
        let at_half_metre = |closing| in_score_with(&p, &utility, 0.5, 0.2, 1, 0.5, closing);
        let one = Params {
            d_max_in: 1,
            ..p.clone()
        };
        let pair = [(4, at_half_metre(0.05)), (7, at_half_metre(0.25))];
        assert_eq!(choose_in(&one, &pair), [7]);
        assert!(
            at_half_metre(0.25) > at_half_metre(0.05) && at_half_metre(0.05) > at_half_metre(0.0)
        );
    }

    #[test]
    fn visibility_is_strict_and_excludes_self() {
        let positions = [
            [0.0, 0.0],
            [1.0, 0.0],
            [0.0, 0.5],
            [3.0, 4.0],
            [f64::NAN, 0.0],
        ];
        assert_eq!(visible(&positions, 0, 1.0), [2]);
        assert_eq!(visible(&positions, 0, 1.0 + 1e-9), [1, 2]);
        assert_eq!(visible(&positions, 0, 5.5), [1, 2, 3]);
        assert_eq!(visible(&positions, 3, 0.1), Vec::<usize>::new());
        assert!(visible(&positions, 9, 10.0).is_empty());
    }
}
