//! Hops to the formation leader, thesis eq 182.
//!
//! `h_i = 1 + min_{j∈N_i} h_j`, the leader has 0. The count feeds the IN
//! utility's ρ term (eq 193): asking nodes close to the leader keeps the
//! graph shallow, so the leader's motion propagates with little delay.
//!
//! Two choices the thesis leaves open:
//! * when nobody was heard this tick, a node keeps its previous count
//!   (links switch every tick, so one silent tick says nothing about the
//!   graph), and
//! * counts saturate at `hops_cap`, which is also the value of a node never
//!   heard from ("unknown"), so a cut-off group does not count up forever.
//!
//! The initial counts follow the thesis's initial state ("all nodes start
//! connected in a tree structure with the formation leader at the root"): a
//! breadth-first search over the visibility graph (eq 177) of the start
//! positions.
//!
//! **Bound.** Eq 182 alone runs away: the nodes heard change every tick, and
//! two nodes that hear only each other count each other up by one per tick.
//! And a node whose known count reaches α/ρ is never asked again (its IN
//! score is ≤ 0), so a node that starts unreachable stays locked out. So
//! every tick a node also runs the same breadth-first search over its own
//! estimates of everyone's positions ([`graph_hops`]): its own count is
//! `h_i = min(eq 182, d̂_i)`, and a node it holds as unknown (`hops_cap`)
//! gets `d̂_j`. Counts then never exceed the graph distance in the node's
//! map, which is the true one up to the peer-estimate errors near the r_vis
//! boundary; eq 182 still lowers a count faster when a short path is heard.
//!
//! **Bound from the radio's reach** ([`reach_bound`]). With the proximity
//! additions on, the world tells each robot whom its radio reaches (true
//! distance < r_vis), and that is the visibility graph's edge set at this
//! node: a node in reach is one hop away, so `h_i ≤ 1 + h_j` for every j in
//! reach, with h_j the count j last reported (or the start graph's count).
//! The bound is then over the neighbourhood, not the map: O(neighbours)
//! instead of a search over the node's estimates of everyone, whose far
//! entries are guesses (they are not predicted with the field then, see
//! `node.rs`). The same edge bounds the other way: a node in reach still
//! held as unknown gets `h_i + 1`, so that it is asked.

use crate::field::PeerGrid;
use std::collections::VecDeque;

/// Leader: 0. Otherwise 1 + min of the hops reported by the nodes heard from
/// this tick; when none was heard this tick, keep `previous`. Saturates at
/// `hops_cap` (a node never heard from has `hops_cap`).
pub fn update_hops(is_leader: bool, previous: u32, heard_hops: &[u32], hops_cap: u32) -> u32 {
    if is_leader {
        return 0;
    }
    match heard_hops.iter().min() {
        Some(&h) => h.saturating_add(1).min(hops_cap),
        None => previous.min(hops_cap),
    }
}

/// The hop bound over the radio's reach: `1 + min_{j ∈ in_reach} known[j]`,
/// saturating at `hops_cap` (also with nobody in reach). `known[j]` is the
/// count j last reported; `in_reach` the indices of the nodes the radio
/// reaches (not this node).
pub fn reach_bound(known: &[u32], in_reach: &[usize], hops_cap: u32) -> u32 {
    in_reach
        .iter()
        .map(|&j| known[j].saturating_add(1))
        .min()
        .unwrap_or(hops_cap)
        .min(hops_cap)
}

/// Graph distances to the leader: BFS over the graph of `positions` within
/// `r_vis` of each other (eq 177, strict), rooted at the leader; unreachable
/// nodes (and every node, if `leader` is out of range) get `hops_cap`. The
/// initial counts (start positions); each tick's bound uses [`HopSearch`]
/// directly, keeping its buffers.
pub fn graph_hops(positions: &[[f64; 2]], leader: usize, r_vis: f64, hops_cap: u32) -> Vec<u32> {
    HopSearch::default()
        .run(positions, leader, r_vis, hops_cap)
        .to_vec()
}

/// The breadth-first search behind [`graph_hops`]: each node's neighbours
/// come from a grid of cell `r_vis` (O(N·neighbours)
/// instead of O(N²)), and the buffers are kept between calls.
#[derive(Clone, Debug, Default)]
pub struct HopSearch {
    grid: PeerGrid,
    seen: Vec<bool>,
    queue: VecDeque<(usize, u32)>,
    hops: Vec<u32>,
}

impl HopSearch {
    /// Sized for `n` nodes, so that no later call allocates (the grid's
    /// cells included, however far the nodes spread).
    pub fn for_nodes(n: usize) -> Self {
        Self {
            grid: PeerGrid::for_nodes(n),
            seen: Vec::with_capacity(n),
            queue: VecDeque::with_capacity(n),
            hops: Vec::with_capacity(n),
        }
    }

    /// Hops to `leader` for every node (breadth-first distances do not
    /// depend on the order in which neighbours are visited).
    pub fn run(
        &mut self,
        positions: &[[f64; 2]],
        leader: usize,
        r_vis: f64,
        hops_cap: u32,
    ) -> &[u32] {
        let n = positions.len();
        self.hops.clear();
        self.hops.resize(n, hops_cap);
        if leader >= n {
            return &self.hops;
        }
        self.grid.rebuild(positions, r_vis);
        self.seen.clear();
        self.seen.resize(n, false);
        self.queue.clear();
        // Each node is queued at most once: sized for all, it never grows.
        self.queue.reserve(n);
        self.seen[leader] = true;
        self.hops[leader] = 0;
        self.queue.push_back((leader, 0));
        let Self {
            grid,
            seen,
            queue,
            hops,
        } = self;
        while let Some((i, h)) = queue.pop_front() {
            let [xi, yi] = positions[i];
            grid.for_each_near(positions[i], r_vis, |j| {
                if seen[j] || !visible(positions[j], [xi, yi], r_vis) {
                    return;
                }
                seen[j] = true;
                let hj = h.saturating_add(1);
                hops[j] = hj.min(hops_cap);
                queue.push_back((j, hj));
            });
        }
        &self.hops
    }
}

/// Eq 177's strict test `‖a − b‖ < r`, as `hypot` decides it: the squared
/// distance settles every pair but those within a few ulps of the edge, and
/// only those pay for `hypot` (the search's cost).
fn visible(a: [f64; 2], b: [f64; 2], r: f64) -> bool {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    let d_sq = dx * dx + dy * dy;
    let r_sq = r * r;
    if d_sq < r_sq * (1.0 - 1e-9) {
        true
    } else if d_sq > r_sq * (1.0 + 1e-9) || d_sq.is_nan() {
        false
    } else {
        dx.hypot(dy) < r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leader_is_zero_whatever_it_hears() {
        assert_eq!(update_hops(true, 5, &[3, 1], 64), 0);
        assert_eq!(update_hops(true, 5, &[], 64), 0);
    }

    #[test]
    fn one_more_than_the_nearest_heard_node() {
        assert_eq!(update_hops(false, 64, &[4, 2, 7], 64), 3);
        assert_eq!(update_hops(false, 1, &[0], 64), 1);
    }

    #[test]
    fn keeps_previous_when_nobody_was_heard() {
        assert_eq!(update_hops(false, 3, &[], 64), 3);
        assert_eq!(update_hops(false, 64, &[], 64), 64);
    }

    #[test]
    fn saturates_at_the_cap() {
        assert_eq!(update_hops(false, 2, &[64], 64), 64);
        assert_eq!(update_hops(false, 2, &[u32::MAX], 64), 64);
        assert_eq!(update_hops(false, 100, &[], 64), 64);
    }

    /// The reference: the same search over all pairs.
    fn all_pairs_hops(
        positions: &[[f64; 2]],
        leader: usize,
        r_vis: f64,
        hops_cap: u32,
    ) -> Vec<u32> {
        let n = positions.len();
        let mut hops = vec![hops_cap; n];
        if leader >= n {
            return hops;
        }
        let mut seen = vec![false; n];
        let mut queue = VecDeque::with_capacity(n);
        seen[leader] = true;
        hops[leader] = 0;
        queue.push_back((leader, 0u32));
        while let Some((i, h)) = queue.pop_front() {
            let [xi, yi] = positions[i];
            for (j, &[xj, yj]) in positions.iter().enumerate() {
                let near = (xi - xj).hypot(yi - yj) < r_vis;
                if seen[j] || !near {
                    continue;
                }
                seen[j] = true;
                let hj = h.saturating_add(1);
                hops[j] = hj.min(hops_cap);
                queue.push_back((j, hj));
            }
        }
        hops
    }

    /// The squared-distance test decides as `hypot` does, also within an
    /// ulp or two of the edge, where the two could round differently.
    #[test]
    fn visibility_decides_as_hypot_at_the_edge() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(177);
        for _ in 0..100_000 {
            let r: f64 = rng.random_range(0.1..3.0);
            let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let ulps: i64 = rng.random_range(-4..=4);
            let d = f64::from_bits((r.to_bits() as i64 + ulps) as u64);
            let origin = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
            let b = [origin[0] + d * angle.cos(), origin[1] + d * angle.sin()];
            let by_hypot = (origin[0] - b[0]).hypot(origin[1] - b[1]) < r;
            assert_eq!(visible(origin, b, r), by_hypot, "{origin:?} {b:?} {r}");
        }
        assert!(!visible([0.0, 0.0], [f64::NAN, 0.0], 1.0));
        assert!(!visible([0.0, 0.0], [f64::INFINITY, 0.0], 1.0));
        assert!(visible([0.0, 0.0], [0.5, 0.5], 1.0));
    }

    /// The grid search equals the all-pairs one on random layouts, sparse
    /// and dense, with the leader anywhere and a non-finite position.
    #[test]
    fn the_grid_search_equals_the_all_pairs_search() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut search = HopSearch::default();
        for case in 0..200 {
            let n = rng.random_range(1..80);
            let side = rng.random_range(0.5..20.0);
            let mut positions: Vec<[f64; 2]> = (0..n)
                .map(|_| [rng.random_range(0.0..side), rng.random_range(0.0..side)])
                .collect();
            if case % 10 == 0 {
                positions[n - 1] = [f64::NAN, 1.0];
            }
            let r_vis = rng.random_range(0.2..3.0);
            let leader = rng.random_range(0..n + 1);
            let expected = all_pairs_hops(&positions, leader, r_vis, 64);
            assert_eq!(
                search.run(&positions, leader, r_vis, 64),
                expected.as_slice(),
                "case {case}"
            );
        }
    }

    #[test]
    fn the_reach_bound_is_one_more_than_the_nearest_count_in_reach() {
        let known = [0, 3, 5, 64, 2];
        assert_eq!(reach_bound(&known, &[1, 2], 64), 4);
        assert_eq!(
            reach_bound(&known, &[0, 2, 3], 64),
            1,
            "the leader in reach"
        );
        assert_eq!(reach_bound(&known, &[3], 64), 64, "only unknown nodes");
        assert_eq!(reach_bound(&known, &[], 64), 64, "nobody in reach");
        assert_eq!(reach_bound(&[u32::MAX], &[0], 64), 64);
    }

    #[test]
    fn graph_hops_is_a_bfs_on_a_chain() {
        // 0 — 1 — 2 — 3 one metre apart, r_vis = 1.5; node 4 far away.
        let chain = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [10.0, 0.0]];
        assert_eq!(graph_hops(&chain, 0, 1.5, 64), [0, 1, 2, 3, 64]);
        assert_eq!(graph_hops(&chain, 2, 1.5, 64), [2, 1, 0, 1, 64]);
        // A shortcut: with r_vis = 2.5 node 2 is one hop from node 0.
        assert_eq!(graph_hops(&chain, 0, 2.5, 64), [0, 1, 1, 2, 64]);
        // Visibility is strict (eq 177): exactly r_vis apart is not linked.
        assert_eq!(graph_hops(&chain, 0, 1.0, 64), [0, 64, 64, 64, 64]);
        // Deep trees saturate at the cap; a bad leader index gives "unknown".
        assert_eq!(graph_hops(&chain, 0, 1.5, 2), [0, 1, 2, 2, 2]);
        assert_eq!(graph_hops(&chain, 9, 1.5, 64), [64; 5]);
    }
}
