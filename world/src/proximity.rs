//! On-board proximity sensing: what an infrared range-and-bearing board
//! (e-puck style) tells each robot about the robots around it — the range,
//! the bearing in its own frame and the id of every robot whose centre is
//! within `r_sense`, nearest first, at most `max_detections` of them.
//!
//! Not part of the thesis's experiment (ch. 6 localises peers only by radio);
//! ch. 2's control architecture has exteroceptive sensors for exactly this,
//! and issue 10 needs it so that collision avoidance sees where neighbours
//! are rather than where they were last heard to be. `World::sensors` puts
//! the detections, and the ids within radio reach ([`ProximityScan::reach`]),
//! in every sensor packet when `scaling.sensing` is on (docs/model.md,
//! "Beyond the thesis").
//!
//! Shape of the computation: a uniform grid of cells at least `r_sense`
//! wide, filled by a counting sort every call, so a robot looks only into the
//! 3 × 3 cells around its own: O(N · neighbours) instead of all pairs. The
//! grid spans the robots' bounding box (no arena needed) and its cell count
//! is capped at a few per robot, so robots spread over a huge area cost no
//! more memory than robots in a crowd. Every buffer is kept between calls:
//! nothing allocates once the first call has sized them for N robots.
//!
//! Dead or silent robots are still sensed (a body is an obstacle whether or
//! not its agent talks); robots with a non-finite pose neither sense nor are
//! sensed. Noise is drawn from one RNG per sensing robot (the caller names
//! the streams by seed and robot, as for every other sensor), two normal
//! draws per kept detection, nearest first, so one robot's readings never
//! shift another's.

use rand::Rng;
use rand_distr::StandardNormal;
pub use swarm_common::Detection;
use swarm_common::angle::wrap;
use swarm_common::{AgentId, RobotState};

/// The board's reach, resolution and noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProximityConfig {
    /// Robots whose centres are closer than this are detected (m).
    pub r_sense: f64,
    /// At most this many detections per robot per tick, nearest first (the
    /// fixed-size slot the transport carries).
    pub max_detections: usize,
    /// Standard deviation of the range (m).
    pub range_sigma: f64,
    /// Standard deviation of the bearing (rad).
    pub bearing_sigma: f64,
}

impl Default for ProximityConfig {
    /// 0.5 m reach, 8 detections (a hexagonal crowd has 6 nearest
    /// neighbours), 5 mm and 1° of noise: what infrared range-and-bearing
    /// boards of small robots report over half a metre.
    fn default() -> Self {
        Self {
            r_sense: 0.5,
            max_detections: 8,
            range_sigma: 0.005,
            bearing_sigma: 1f64.to_radians(),
        }
    }
}

/// The grid, the scratch lists and the latest detections of every robot.
#[derive(Clone, Debug, Default)]
pub struct ProximityScan {
    /// `cell_start[c]..cell_start[c + 1]` indexes `cell_items` for cell c.
    cell_start: Vec<u32>,
    /// Robot indices, grouped by cell.
    cell_items: Vec<u32>,
    /// Each robot's cell (`u32::MAX` for a robot with a non-finite pose).
    cell_of: Vec<u32>,
    /// Candidates of the robot being processed: (squared distance, index).
    candidates: Vec<(f64, u32)>,
    /// `max_detections` slots per robot.
    detections: Vec<Detection>,
    counts: Vec<u32>,
    max_detections: usize,
    /// Scratch of [`Self::reach`].
    reach_ids: Vec<AgentId>,
}

/// A robot not placed in the grid.
const NOT_PLACED: u32 = u32::MAX;

/// At most this many grid cells per robot: bounds memory when robots are
/// spread far apart (cells then grow beyond `r_sense`, still correct).
const CELLS_PER_ROBOT: usize = 4;

impl ProximityScan {
    /// An empty scan; the first [`Self::sense`] sizes its buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Senses every robot's neighbours in `states` (true poses; `ids[i]` is
    /// robot i's id), drawing robot i's noise from `rngs[i]`. Replaces the
    /// previous call's detections.
    ///
    /// # Panics
    /// If `ids` or `rngs` does not have one entry per state (a caller bug).
    pub fn sense<R: Rng>(
        &mut self,
        ids: &[AgentId],
        states: &[RobotState],
        config: &ProximityConfig,
        rngs: &mut [R],
    ) {
        let n = states.len();
        assert!(
            ids.len() == n && rngs.len() == n,
            "proximity sensing needs one id and one rng per robot ({n} robots, {} ids, {} rngs)",
            ids.len(),
            rngs.len()
        );
        self.max_detections = config.max_detections;
        let slot = Detection {
            id: 0,
            range: 0.0,
            bearing: 0.0,
        };
        self.detections.resize(n * config.max_detections, slot);
        self.counts.clear();
        self.counts.resize(n, 0);
        if n == 0 || config.max_detections == 0 || config.r_sense.is_nan() || config.r_sense <= 0.0
        {
            return;
        }
        let grid = self.fill_grid(states, config.r_sense);
        let r_sense_sq = config.r_sense * config.r_sense;
        for i in 0..n {
            if self.cell_of[i] == NOT_PLACED {
                continue;
            }
            let me = &states[i];
            self.gather(i, states, grid, r_sense_sq);
            let kept = self.candidates.len().min(config.max_detections);
            let base = i * config.max_detections;
            for (k, &(d_sq, j)) in self.candidates[..kept].iter().enumerate() {
                let other = &states[j as usize];
                let true_bearing = (other.y - me.y).atan2(other.x - me.x) - me.theta;
                let range_noise: f64 = rngs[i].sample(StandardNormal);
                let bearing_noise: f64 = rngs[i].sample(StandardNormal);
                self.detections[base + k] = Detection {
                    id: ids[j as usize],
                    range: (d_sq.sqrt() + config.range_sigma * range_noise).max(0.0),
                    bearing: wrap(true_bearing + config.bearing_sigma * bearing_noise),
                };
            }
            self.counts[i] = kept as u32;
        }
    }

    /// Lists, for every robot, the ids of the robots whose centres are
    /// within `radius` of its own (true distance, no noise: a radio's reach),
    /// nearest first, at most `max` of them; `found(i, ids)` is called for
    /// robot i in index order. Robots with a non-finite pose reach nobody.
    pub fn reach(
        &mut self,
        ids: &[AgentId],
        states: &[RobotState],
        radius: f64,
        max: usize,
        mut found: impl FnMut(usize, &[AgentId]),
    ) {
        let n = states.len();
        assert!(
            ids.len() == n,
            "one id per robot ({n} robots, {} ids)",
            ids.len()
        );
        if n == 0 || radius.is_nan() || radius <= 0.0 {
            (0..n).for_each(|i| found(i, &[]));
            return;
        }
        let grid = self.fill_grid(states, radius);
        let mut listed: Vec<AgentId> = std::mem::take(&mut self.reach_ids);
        for i in 0..n {
            listed.clear();
            if self.cell_of[i] != NOT_PLACED {
                self.gather(i, states, grid, radius * radius);
                listed.extend(
                    self.candidates
                        .iter()
                        .take(max)
                        .map(|&(_, j)| ids[j as usize]),
                );
            }
            found(i, &listed);
        }
        self.reach_ids = listed;
    }

    /// Fills `candidates` with the robots within √`r_sq` of robot i from
    /// the 3 × 3 cells around its own, nearest first; equal distances by the
    /// smaller index, so the result does not depend on the order of the cells.
    fn gather(&mut self, i: usize, states: &[RobotState], grid: Grid, r_sq: f64) {
        let cell = self.cell_of[i] as usize;
        let (cx, cy) = (cell % grid.columns, cell / grid.columns);
        let me = &states[i];
        self.candidates.clear();
        for ny in cy.saturating_sub(1)..=(cy + 1).min(grid.rows - 1) {
            for nx in cx.saturating_sub(1)..=(cx + 1).min(grid.columns - 1) {
                let c = ny * grid.columns + nx;
                let items = self.cell_start[c] as usize..self.cell_start[c + 1] as usize;
                for &j in &self.cell_items[items] {
                    let other = &states[j as usize];
                    let (dx, dy) = (other.x - me.x, other.y - me.y);
                    let d_sq = dx * dx + dy * dy;
                    if j as usize != i && d_sq < r_sq {
                        self.candidates.push((d_sq, j));
                    }
                }
            }
        }
        self.candidates
            .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    }

    /// Robot `index`'s detections from the last [`Self::sense`], nearest
    /// first (empty for an index out of range).
    pub fn detections(&self, index: usize) -> &[Detection] {
        let Some(&count) = self.counts.get(index) else {
            return &[];
        };
        let base = index * self.max_detections;
        &self.detections[base..base + count as usize]
    }

    /// Counting sort of the robots into cells at least `r_sense` wide.
    fn fill_grid(&mut self, states: &[RobotState], r_sense: f64) -> Grid {
        let finite = |s: &&RobotState| s.x.is_finite() && s.y.is_finite() && s.theta.is_finite();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for s in states.iter().filter(finite) {
            (x0, y0, x1, y1) = (x0.min(s.x), y0.min(s.y), x1.max(s.x), y1.max(s.y));
        }
        let max_cells = (CELLS_PER_ROBOT * states.len()).max(1) as f64;
        let mut cell = r_sense;
        let along = |extent: f64, cell: f64| (extent / cell).floor() + 1.0;
        if x0 <= x1 {
            while along(x1 - x0, cell) * along(y1 - y0, cell) > max_cells {
                cell *= 2.0;
            }
        }
        let grid = if x0 <= x1 {
            Grid {
                columns: along(x1 - x0, cell) as usize,
                rows: along(y1 - y0, cell) as usize,
            }
        } else {
            Grid {
                columns: 1,
                rows: 1,
            }
        };
        let cells = grid.columns * grid.rows;
        self.cell_start.clear();
        self.cell_start.resize(cells + 1, 0);
        self.cell_of.clear();
        for s in states {
            if finite(&s) {
                let cx = (((s.x - x0) / cell) as usize).min(grid.columns - 1);
                let cy = (((s.y - y0) / cell) as usize).min(grid.rows - 1);
                let c = cy * grid.columns + cx;
                self.cell_start[c + 1] += 1;
                self.cell_of.push(c as u32);
            } else {
                self.cell_of.push(NOT_PLACED);
            }
        }
        for c in 0..cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.cell_items.clear();
        self.cell_items.resize(self.cell_start[cells] as usize, 0);
        // Fill each cell from its end backwards, so that indices ascend
        // within a cell (scenario order) without a second array.
        for (i, &c) in self.cell_of.iter().enumerate().rev() {
            if c != NOT_PLACED {
                let end = &mut self.cell_start[c as usize + 1];
                *end -= 1;
                self.cell_items[*end as usize] = i as u32;
            }
        }
        // The decrements moved every end to its cell's start; shift back.
        self.cell_start.rotate_left(1);
        self.cell_start[cells] = self.cell_items.len() as u32;
        grid
    }
}

#[derive(Clone, Copy, Debug)]
struct Grid {
    columns: usize,
    rows: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn rngs(n: usize) -> Vec<ChaCha8Rng> {
        (0..n as u64).map(ChaCha8Rng::seed_from_u64).collect()
    }

    fn exact(r_sense: f64, max_detections: usize) -> ProximityConfig {
        ProximityConfig {
            r_sense,
            max_detections,
            range_sigma: 0.0,
            bearing_sigma: 0.0,
        }
    }

    fn at(x: f64, y: f64, theta: f64) -> RobotState {
        RobotState::at_rest(x, y, theta)
    }

    /// Every pair within reach, nearest first, ties by index: all pairs.
    fn brute_force(states: &[RobotState], config: &ProximityConfig, i: usize) -> Vec<(u32, f64)> {
        let me = &states[i];
        let mut found: Vec<(f64, usize)> = states
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(j, s)| ((s.x - me.x).powi(2) + (s.y - me.y).powi(2), j))
            .filter(|&(d_sq, _)| d_sq < config.r_sense * config.r_sense)
            .collect();
        found.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        found.truncate(config.max_detections);
        found
            .into_iter()
            .map(|(d_sq, j)| (j as u32 + 1, d_sq.sqrt()))
            .collect()
    }

    #[test]
    fn noiseless_range_and_bearing_are_exact_in_the_robots_frame() {
        // Robot 1 at (1, 1) heading +y; robot 2 straight ahead 0.3 m; robot 3
        // 0.4 m to its right (−x in the world); robot 4 out of reach.
        let states = [
            at(1.0, 1.0, FRAC_PI_2),
            at(1.0, 1.3, 0.0),
            at(1.4, 1.0, PI),
            at(1.0, 1.6, 0.0),
        ];
        let mut scan = ProximityScan::new();
        scan.sense(&[1, 2, 3, 4], &states, &exact(0.5, 8), &mut rngs(4));
        let d = scan.detections(0);
        assert_eq!(d.len(), 2, "{d:?}");
        assert_eq!(d[0].id, 2);
        assert!((d[0].range - 0.3).abs() < 1e-12 && d[0].bearing.abs() < 1e-12);
        assert_eq!(d[1].id, 3);
        assert!((d[1].range - 0.4).abs() < 1e-12);
        assert!((d[1].bearing + FRAC_PI_2).abs() < 1e-12, "{:?}", d[1]);
        let [ox, oy] = d[1].offset();
        assert!(ox.abs() < 1e-12 && (oy + 0.4).abs() < 1e-12);
        // Robot 3 heads −x, so robot 1 (at −x) is dead ahead of it, 0.4 m.
        let d3 = scan.detections(2);
        assert_eq!(d3[0].id, 1);
        assert!(d3[0].bearing.abs() < 1e-12 && (d3[0].range - 0.4).abs() < 1e-12);
        // Robot 4 is 0.3 m from robot 2 only (0.6 from robot 1: beyond reach).
        assert_eq!(
            scan.detections(3).iter().map(|d| d.id).collect::<Vec<_>>(),
            [2]
        );
        assert!(scan.detections(9).is_empty());
    }

    #[test]
    fn at_most_max_detections_nearest_first() {
        // A ring of 12 robots around robot 0 at radii 0.1, 0.12, …, 0.32.
        let mut states = vec![at(2.0, 2.0, 0.3)];
        for k in 0..12 {
            let r = 0.1 + 0.02 * f64::from(k);
            let a = f64::from(k) * 0.5;
            states.push(at(2.0 + r * a.cos(), 2.0 + r * a.sin(), 0.0));
        }
        let ids: Vec<AgentId> = (1..=13).collect();
        let mut scan = ProximityScan::new();
        scan.sense(&ids, &states, &exact(0.5, 5), &mut rngs(13));
        let d = scan.detections(0);
        assert_eq!(d.iter().map(|d| d.id).collect::<Vec<_>>(), [2, 3, 4, 5, 6]);
        assert!(d.windows(2).all(|w| w[0].range < w[1].range));
        for robot in 0..13 {
            assert!(scan.detections(robot).len() <= 5);
        }
    }

    #[test]
    fn dead_robots_are_sensed_and_broken_poses_are_not() {
        // Sensing is physical: whatever robot is there is seen. A NaN pose
        // (a bug elsewhere) neither senses nor is sensed nor breaks the grid.
        let states = [at(0.5, 0.5, 0.0), at(0.7, 0.5, 0.0), at(f64::NAN, 0.5, 0.0)];
        let mut scan = ProximityScan::new();
        scan.sense(&[1, 2, 3], &states, &exact(0.5, 8), &mut rngs(3));
        assert_eq!(
            scan.detections(0).iter().map(|d| d.id).collect::<Vec<_>>(),
            [2]
        );
        assert!(scan.detections(2).is_empty());
    }

    #[test]
    fn grid_equals_brute_force_on_random_layouts() {
        let mut layout_rng = ChaCha8Rng::seed_from_u64(0x9A1D);
        let mut scan = ProximityScan::new();
        for case in 0..300 {
            let n = layout_rng.random_range(0..=120);
            // Dense crowds, sparse fields, and far-flung outliers that force
            // the cell size up.
            let extent = [0.5, 3.0, 20.0][case % 3];
            let mut states: Vec<RobotState> = (0..n)
                .map(|_| {
                    at(
                        layout_rng.random_range(0.0..extent),
                        layout_rng.random_range(0.0..extent),
                        layout_rng.random_range(-PI..PI),
                    )
                })
                .collect();
            if case % 7 == 0 && n > 1 {
                states[0] = at(1e4, -3e3, 0.0);
            }
            let config = exact(
                layout_rng.random_range(0.05..1.0),
                layout_rng.random_range(1..=10),
            );
            let ids: Vec<AgentId> = (1..=n as u32).collect();
            scan.sense(&ids, &states, &config, &mut rngs(n));
            for i in 0..n {
                let got: Vec<(u32, f64)> =
                    scan.detections(i).iter().map(|d| (d.id, d.range)).collect();
                let want = brute_force(&states, &config, i);
                assert_eq!(got.len(), want.len(), "case {case} robot {i}");
                for (g, w) in got.iter().zip(&want) {
                    assert!(
                        g.0 == w.0 && (g.1 - w.1).abs() < 1e-12,
                        "case {case} robot {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn reach_lists_the_ids_within_the_radius_nearest_first_like_all_pairs() {
        let mut layout_rng = ChaCha8Rng::seed_from_u64(0x5EAC);
        let mut scan = ProximityScan::new();
        for case in 0..100 {
            let n = layout_rng.random_range(0..=80);
            let extent = [1.0, 4.0, 30.0][case % 3];
            let states: Vec<RobotState> = (0..n)
                .map(|_| {
                    at(
                        layout_rng.random_range(0.0..extent),
                        layout_rng.random_range(0.0..extent),
                        0.0,
                    )
                })
                .collect();
            let radius = layout_rng.random_range(0.1..2.0);
            let max = layout_rng.random_range(1..=40);
            let ids: Vec<AgentId> = (1..=n as u32).collect();
            // Noise-free reach is the noise-free board with that reach.
            let config = exact(radius, max);
            let mut seen = Vec::new();
            scan.reach(&ids, &states, radius, max, |i, found| {
                seen.push((i, found.to_vec()));
            });
            assert_eq!(seen.len(), n, "case {case}: one call per robot");
            for (i, found) in seen {
                let want: Vec<u32> = brute_force(&states, &config, i)
                    .into_iter()
                    .map(|(id, _)| id)
                    .collect();
                assert_eq!(found, want, "case {case} robot {i}");
            }
        }
    }

    #[test]
    fn noise_has_the_configured_spread_and_is_reproducible() {
        let states = [at(1.0, 1.0, 0.0), at(1.3, 1.0, 0.0)];
        let config = ProximityConfig::default();
        let mut scan = ProximityScan::new();
        let mut streams = rngs(2);
        let (mut ranges, mut bearings) = (Vec::new(), Vec::new());
        for _ in 0..4000 {
            scan.sense(&[1, 2], &states, &config, &mut streams);
            let d = scan.detections(0)[0];
            ranges.push(d.range - 0.3);
            bearings.push(d.bearing);
        }
        let spread = |v: &[f64]| {
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
            (mean, var.sqrt())
        };
        let (mean, sigma) = spread(&ranges);
        assert!(mean.abs() < 3e-4 && (sigma / config.range_sigma - 1.0).abs() < 0.06);
        let (mean, sigma) = spread(&bearings);
        assert!(mean.abs() < 1e-3 && (sigma / config.bearing_sigma - 1.0).abs() < 0.06);
        // Same streams, same readings; robot 2's readings come from its own
        // stream only, so changing robot 1's stream does not move them.
        let mut a = ProximityScan::new();
        let mut b = ProximityScan::new();
        a.sense(&[1, 2], &states, &config, &mut rngs(2));
        let mut other = vec![ChaCha8Rng::seed_from_u64(99), ChaCha8Rng::seed_from_u64(1)];
        b.sense(&[1, 2], &states, &config, &mut other);
        assert_eq!(a.detections(1), b.detections(1));
        assert_ne!(a.detections(0), b.detections(0));
    }
}
