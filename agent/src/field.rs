//! Trust-weighted potential-field formation control, thesis eqs 185–189.
//!
//! The force on node p from every other node j (positions as estimated by
//! the node doing the computing) is
//!
//! ```text
//! F_p = Σ_{j≠p} [ ½(t_pj + 1)·K2·(x_j − x_p)
//!               + K3·(x_p − x_j)/r_pj · exp(−r_pj² / (2(r_robot + K4(1 − t_pj))²)) ]
//! ```
//!
//! a spring towards j whose stiffness grows with trust, plus a Gaussian
//! repulsive bump whose width grows as trust falls. A trusted peer attracts,
//! every peer repels at short range, and complete distrust (t = −1) removes
//! the attraction and widens the repulsion from `r_robot` to
//! `r_robot + 2·K4`: "nodes stay away from un-trusted elements and can get
//! closer to the ones that are trusted".
//!
//! **Deviation from the printed eqs 185–186** (DESIGN.md): as printed, the
//! spring term is `K2·(x̂_ip − x̂_ij)` (pointing from j to p, i.e. away from
//! j) and the bump term is `−K3·(x̂_ip − x̂_ij)/r` (pointing towards j), so the
//! "attraction" repels and the "repulsion" attracts. We implement the stated
//! intent, with both signs flipped. The trust in the spring term is written
//! `t_ij` in the thesis and `t_pj` in the bump; we use the row of the node
//! whose force it is (`t_pj`) for both: for i's own control that is i's
//! row, and for predicting peer p (eqs 183–184) it is the row p last reported.
//!
//! The leader adds an attraction to its current waypoint (the pilot's
//! low-bandwidth command), `k_goal·(g − x_p)/max(1, ‖g − x_p‖)`: linear
//! within 1 m, constant magnitude beyond, so a far goal does not swamp the
//! formation.
//!
//! eqs 188–189 turn the force into a command: heading α = atan2(F_y, F_x),
//! speed K_V·‖F‖ and yaw rate K_ω·(α − θ), saturated, with the refinement
//! documented on [`control_from_force`].
//!
//! [`field_force`] is O(N) with one `exp` per peer and no allocation; it runs
//! O(N) times per agent per tick (own control plus one prediction per peer).

use swarm_common::Command;
use swarm_common::angle::wrap;
use swarm_common::scenario::{Params, Scaling};

/// Pairs closer than this have no defined direction and are skipped.
pub const COINCIDENT: f64 = 1e-9;

/// The field force on node `p`.
///
/// `positions[j]` is the estimated `[x, y]` of every node (including p itself
/// at index p); `trust_row` is t_p· (for i's own control: i's trust row; for
/// predicting peer p: p's last reported row) and has one entry per node.
/// `goal`, for the leader, is its current waypoint. Peers with
/// `r_pj < 1e-9` (coincident) or a non-finite position are skipped. Returns
/// zero if `p` is out of range.
pub fn field_force(
    params: &Params,
    p: usize,
    positions: &[[f64; 2]],
    trust_row: &[f64],
    goal: Option<[f64; 2]>,
) -> [f64; 2] {
    debug_assert_eq!(positions.len(), trust_row.len(), "one trust value per node");
    let Some(&[xp, yp]) = positions.get(p) else {
        return [0.0, 0.0];
    };
    let half_k2 = 0.5 * params.k2;
    let (mut fx, mut fy) = (0.0, 0.0);
    for (j, (&[xj, yj], &t)) in positions.iter().zip(trust_row).enumerate() {
        let (dx, dy) = (xj - xp, yj - yp);
        let r_sq = dx * dx + dy * dy;
        let r = r_sq.sqrt();
        // `!(r >= ..)` also skips NaN; `j == p` has r = 0.
        if !(r >= COINCIDENT && r.is_finite()) || j == p {
            continue;
        }
        let attraction = half_k2 * (t + 1.0);
        let width = params.r_robot + params.k4 * (1.0 - t);
        // Repulsion along (x_p − x_j)/r = −(dx, dy)/r.
        let repulsion = params.k3 * (-r_sq / (2.0 * width * width)).exp() / r;
        let k = attraction - repulsion;
        fx += k * dx;
        fy += k * dy;
    }
    if let Some([gx, gy]) = goal {
        let (dx, dy) = (gx - xp, gy - yp);
        let scale = params.k_goal / dx.hypot(dy).max(1.0);
        fx += scale * dx;
        fy += scale * dy;
    }
    [fx, fy]
}

/// Which form of eq 185 a node uses.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum FieldVariant {
    /// As in the thesis ([`field_force`]): a sum over every node, the goal
    /// for the leader only.
    #[default]
    Thesis,
    /// Over the neighbourhood only, with the attraction normalised and a
    /// migration term for every follower ([`local_field_force`]).
    Local(LocalField),
}

/// The field that does not grow with N (issue 10; docs/model.md, "Beyond
/// the thesis"). Switched by `scaling.local_field`.
///
/// * **Attraction normalised with the neighbourhood.** Eq 185 sums the
///   spring over all M nodes, so the pull on a node grows with M and packs a
///   large crowd. Here it sums over the peers within `attraction_radius`
///   (a radio's reach) and is scaled by `reference_peers / count`: a node
///   with four neighbours feels what a node of the thesis's five-robot
///   formation feels, and a node with forty feels no more.
/// * **Repulsion cut off where it falls below resolution.** The Gaussian
///   bump is below `resolution` beyond
///   `r_cut = w_max·√(2 ln(K3/resolution))`, w_max = r_robot + 2·K4 (the
///   widest, complete distrust): summing beyond it changes nothing a
///   command can show.
/// * **Migration.** Every follower is drawn to the
///   leader's current waypoint (as the hop messages would carry it) with
///   the leader's saturating law at gain `k_migrate`, so one leader does not
///   have to drag a crowd of hundreds through the springs.
/// * **Migration queues.** A follower's migration pull fades from whole to
///   nothing as the nearest peer ahead of it (within 60° of its way to the
///   waypoint) closes from `queue_free` to `queue_stop`: the crowd gathers
///   at the goal without pressing on it, as a queue does.
/// * **The leader's lane.** Followers within `lane_width` of the segment
///   from the leader to `lane_length` ahead of it, towards the waypoint,
///   are pushed out of it with `k_lane·(1 − d/lane_width)`: the crowd that
///   reached the goal first makes way, and at the goal the lane is a ring
///   around the leader.
/// * **The leader is not held back by the springs.** Migration keeps the
///   followers with the leader, which is the springs' job on the leader in
///   eq 185; kept, they hold a leader whose goal is at the formation's edge
///   short of it (8 cm at N = 20 on the grid, goal in a corner).
///
/// Without the last three the leader ends 0.7 m (N = 20) to 4.4 m (N = 200)
/// from its goal; README.md, "The formation's goal", has the figures.
///
/// Both sums together need only the peers within [`LocalField::reach`]:
/// with a [`PeerGrid`] the cost per call is O(neighbours), not O(N).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalField {
    /// Peers within this distance attract (m).
    pub attraction_radius: f64,
    /// The attraction is scaled to what this many peers would give.
    pub reference_peers: f64,
    /// Repulsion below this (field units) is dropped.
    pub resolution: f64,
    /// Gain of the migration term towards the leader's waypoint.
    pub k_migrate: f64,
    /// A peer ahead nearer than this stops a follower's migration (m).
    pub queue_stop: f64,
    /// A peer ahead farther than this leaves it whole (m); not above
    /// `queue_stop` turns queueing off.
    pub queue_free: f64,
    /// Gain of the push out of the leader's lane (0 turns the lane off).
    pub k_lane: f64,
    /// Half the lane's width (m).
    pub lane_width: f64,
    /// How far ahead of the leader the lane reaches (m).
    pub lane_length: f64,
    /// Whether the leader feels the springs of the attraction.
    pub leader_springs: bool,
    /// With sensing, whether the peers out of radio reach (and not heard
    /// lately) are predicted with this field too; if not they coast
    /// (`node.rs`, `select_predicted`), which makes a step cost what the
    /// neighbourhood holds. Off by default (the scenario key
    /// `scaling.predict_out_of_reach`; docs/model.md has the figures).
    pub predict_out_of_reach: bool,
}

impl Default for LocalField {
    /// The radio's reach (r_vis = 1.2 m), the thesis's 4 peers, 10⁻⁶ and
    /// half the leader's goal gain. The queue stops where two robots'
    /// repulsion is still small (0.3 m, under the grid's 0.45 m spacing and
    /// over the 0.26 m a pressed crowd keeps); the lane is about a robot's
    /// width (2 r_robot) wider than that.
    fn default() -> Self {
        Self {
            attraction_radius: 1.2,
            reference_peers: 4.0,
            resolution: 1e-6,
            k_migrate: 0.3,
            queue_stop: 0.3,
            queue_free: 0.5,
            k_lane: 1.0,
            lane_width: 0.45,
            lane_length: 1.0,
            leader_springs: false,
            // One default, the scenario key's.
            predict_out_of_reach: Scaling::default().predict_out_of_reach,
        }
    }
}

impl LocalField {
    /// Beyond this distance the repulsion is below `resolution` whatever
    /// the trust (m); 0 when there is no repulsion to speak of.
    pub fn repulsion_cutoff(&self, params: &Params) -> f64 {
        let widest = params.r_robot + 2.0 * params.k4;
        let ratio = params.k3 / self.resolution;
        if ratio > 1.0 {
            widest * (2.0 * ratio.ln()).sqrt()
        } else {
            0.0
        }
    }

    /// The distance beyond which a peer contributes nothing (m).
    pub fn reach(&self, params: &Params) -> f64 {
        self.attraction_radius.max(self.repulsion_cutoff(params))
    }
}

/// Where the formation is going, as a follower hears it: the leader's
/// waypoint and the leader's position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Migration {
    /// The leader's current waypoint.
    pub waypoint: [f64; 2],
    /// Where this agent places the leader (its estimate).
    pub leader: [f64; 2],
}

impl Migration {
    /// The leader's lane, the same for every node pushed out of it.
    fn lane(&self, local: &LocalField) -> Lane {
        let [ax, ay] = self.leader;
        let (gx, gy) = (self.waypoint[0] - ax, self.waypoint[1] - ay);
        let to_goal = gx.hypot(gy);
        Lane {
            leader: self.leader,
            length: local.lane_length.min(to_goal),
            along: if to_goal > COINCIDENT {
                [gx / to_goal, gy / to_goal]
            } else {
                [0.0; 2]
            },
        }
    }
}

/// The segment from the leader towards its waypoint, `lane_length` long
/// at most, that followers are pushed out of.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Lane {
    leader: [f64; 2],
    length: f64,
    /// Unit vector along it (zero when the leader is at its waypoint).
    along: [f64; 2],
}

impl Lane {
    /// The push out of the lane on a node at `own`.
    fn push(&self, local: &LocalField, own: [f64; 2]) -> [f64; 2] {
        if local.k_lane <= 0.0 {
            return [0.0; 2];
        }
        let ([ax, ay], [ux, uy]) = (self.leader, self.along);
        let (px, py) = (own[0] - ax, own[1] - ay);
        let along = (px * ux + py * uy).clamp(0.0, self.length);
        let (dx, dy) = (px - along * ux, py - along * uy);
        // Surely beyond the lane's width by the squares (rounding allowed
        // for): no root needed. NaN goes on to the test below.
        if dx * dx + dy * dy >= local.lane_width * local.lane_width * (1.0 + 1e-9) {
            return [0.0; 2];
        }
        let d = dx.hypot(dy);
        // An unknown (NaN) leader pushes nothing.
        if d.is_nan() || d >= local.lane_width || d < COINCIDENT {
            return [0.0; 2];
        }
        let k = local.k_lane * (1.0 - d / local.lane_width) / d;
        [k * dx, k * dy]
    }
}

/// The saturating pull towards `target`: `k·(g − x)/max(1, ‖g − x‖)`.
fn pull(k: f64, from: [f64; 2], target: [f64; 2]) -> [f64; 2] {
    let offset = [target[0] - from[0], target[1] - from[1]];
    pull_over(k, offset, offset[0].hypot(offset[1]))
}

/// [`pull`] along `offset`, whose length `distance` is known.
fn pull_over(k: f64, [dx, dy]: [f64; 2], distance: f64) -> [f64; 2] {
    let scale = k / distance.max(1.0);
    [scale * dx, scale * dy]
}

/// The [`LocalField`] force on a node at `own` from `peers` (position,
/// trust t_p·), which may include nodes beyond reach (they are skipped);
/// `goal` is the leader's own waypoint (leader only, gain k_goal),
/// `migration` where the formation goes as heard (everyone else: gain
/// k_migrate, queueing, the leader's lane). Coincident or non-finite peers
/// are skipped as in [`field_force`].
pub fn local_field_force(
    params: &Params,
    local: &LocalField,
    own: [f64; 2],
    peers: impl IntoIterator<Item = ([f64; 2], f64)>,
    goal: Option<[f64; 2]>,
    migration: Option<Migration>,
) -> [f64; 2] {
    let radii = Radii::new(params, local);
    let mut sums = LocalSums::new(own, migration);
    for (position, trust) in peers {
        sums.add(&radii, params, position, trust);
    }
    sums.force(params, local, goal, migration.map(|m| (m, m.lane(local))))
}

/// The distances a [`LocalField`] term depends on, shared by every node's
/// sums and by both ends of a pair.
#[derive(Clone, Copy, Debug)]
struct Radii {
    attraction_sq: f64,
    cutoff_sq: f64,
}

impl Radii {
    fn new(params: &Params, local: &LocalField) -> Self {
        let cutoff = local.repulsion_cutoff(params);
        Self {
            attraction_sq: local.attraction_radius * local.attraction_radius,
            cutoff_sq: cutoff * cutoff,
        }
    }

    /// The distance of a peer at offset `(dx, dy)` when it adds a term:
    /// within either radius, not coincident, finite.
    fn within(&self, dx: f64, dy: f64) -> Option<(f64, f64)> {
        let r_sq = dx * dx + dy * dy;
        // Beyond both radii a peer adds nothing: skip the square root.
        if r_sq >= self.attraction_sq && r_sq >= self.cutoff_sq {
            return None;
        }
        let r = r_sq.sqrt();
        (r >= COINCIDENT && r.is_finite()).then_some((r_sq, r))
    }

    /// The repulsion's coefficient k (the push is −k·offset) from a peer at
    /// distance r trusted `t`; 0 beyond the cut-off.
    fn push(&self, params: &Params, r_sq: f64, r: f64, t: f64) -> f64 {
        if r_sq >= self.cutoff_sq {
            return 0.0;
        }
        let width = params.r_robot + params.k4 * (1.0 - t);
        params.k3 * (-r_sq / (2.0 * width * width)).exp() / r
    }
}

/// The running sums of [`local_field_force`] for one node.
#[derive(Clone, Copy, Debug)]
struct LocalSums {
    own: [f64; 2],
    attraction: [f64; 2],
    count: u32,
    repulsion: [f64; 2],
    /// Unit vector towards the migration waypoint (zero without one), and
    /// the distance to the nearest peer within 60° of it.
    heading: [f64; 2],
    ahead: f64,
    /// The distance to the migration waypoint (NaN without one).
    to_waypoint: f64,
}

impl LocalSums {
    fn new(own: [f64; 2], migration: Option<Migration>) -> Self {
        let (mut heading, mut to_waypoint) = ([0.0; 2], f64::NAN);
        if let Some(m) = migration {
            let (dx, dy) = (m.waypoint[0] - own[0], m.waypoint[1] - own[1]);
            to_waypoint = dx.hypot(dy);
            if to_waypoint > COINCIDENT {
                heading = [dx / to_waypoint, dy / to_waypoint];
            }
        }
        Self {
            to_waypoint,
            heading,
            ahead: f64::INFINITY,
            own,
            attraction: [0.0; 2],
            count: 0,
            repulsion: [0.0; 2],
        }
    }

    fn add(&mut self, radii: &Radii, params: &Params, [xj, yj]: [f64; 2], t: f64) {
        let (dx, dy) = (xj - self.own[0], yj - self.own[1]);
        if let Some((r_sq, r)) = radii.within(dx, dy) {
            let push = radii.push(params, r_sq, r, t);
            self.take(radii, params, [dx, dy], r_sq, r, t, push);
        }
    }

    /// The terms of a peer at `offset` (distance r), trusted `t`, whose
    /// repulsion coefficient is `push`.
    #[allow(clippy::too_many_arguments)] // one term's parts, computed once per pair
    fn take(
        &mut self,
        radii: &Radii,
        params: &Params,
        [dx, dy]: [f64; 2],
        r_sq: f64,
        r: f64,
        t: f64,
        push: f64,
    ) {
        // cos 60° = 0.5.
        if dx * self.heading[0] + dy * self.heading[1] > 0.5 * r {
            self.ahead = self.ahead.min(r);
        }
        if r_sq < radii.attraction_sq {
            let k = 0.5 * params.k2 * (t + 1.0);
            self.attraction[0] += k * dx;
            self.attraction[1] += k * dy;
            self.count += 1;
        }
        if push != 0.0 {
            self.repulsion[0] -= push * dx;
            self.repulsion[1] -= push * dy;
        }
    }

    /// The force from the sums; `lane` is `migration`'s.
    fn force(
        &self,
        params: &Params,
        local: &LocalField,
        goal: Option<[f64; 2]>,
        migration: Option<(Migration, Lane)>,
    ) -> [f64; 2] {
        let norm = if goal.is_some() && !local.leader_springs {
            0.0
        } else if self.count > 0 {
            local.reference_peers / f64::from(self.count)
        } else {
            0.0
        };
        let mut f = [
            norm * self.attraction[0] + self.repulsion[0],
            norm * self.attraction[1] + self.repulsion[1],
        ];
        if let Some(goal) = goal {
            let [gx, gy] = pull(params.k_goal, self.own, goal);
            f[0] += gx;
            f[1] += gy;
        }
        if let Some((m, lane)) = migration {
            let free = if local.queue_free > local.queue_stop {
                ((self.ahead - local.queue_stop) / (local.queue_free - local.queue_stop))
                    .clamp(0.0, 1.0)
            } else {
                1.0
            };
            let offset = [m.waypoint[0] - self.own[0], m.waypoint[1] - self.own[1]];
            let [gx, gy] = pull_over(free * local.k_migrate, offset, self.to_waypoint);
            let [lx, ly] = lane.push(local, self.own);
            f[0] += gx + lx;
            f[1] += gy + ly;
        }
        f
    }
}

/// A uniform grid over nodes' (estimated) positions, so that the peers
/// within reach of a point are found in O(neighbours). Rebuilt once per tick
/// (O(N), a counting sort); no allocation once sized.
#[derive(Clone, Debug, Default)]
pub struct PeerGrid {
    cell: f64,
    origin: [f64; 2],
    columns: usize,
    rows: usize,
    /// `cell_start[c]..cell_start[c + 1]` indexes `items` for cell c.
    cell_start: Vec<u32>,
    items: Vec<u32>,
    /// Each item's place in `members`.
    item_slots: Vec<u32>,
    /// The nodes filed (indices into the positions), and each one's cell.
    members: Vec<u32>,
    cell_of: Vec<u32>,
}

/// At most this many cells per node (bounds memory for far-flung nodes).
const CELLS_PER_NODE: usize = 4;

impl PeerGrid {
    pub fn new() -> Self {
        Self::default()
    }

    /// A grid with room for `n` nodes, which never allocates for up to that
    /// many.
    pub fn for_nodes(n: usize) -> Self {
        Self {
            cell_start: Vec::with_capacity(CELLS_PER_NODE * n.max(1) + 1),
            items: Vec::with_capacity(n),
            item_slots: Vec::with_capacity(n),
            members: Vec::with_capacity(n),
            cell_of: Vec::with_capacity(n),
            ..Self::default()
        }
    }

    /// Files every finite position into cells at least `cell` wide.
    pub fn rebuild(&mut self, positions: &[[f64; 2]], cell: f64) {
        self.members.clear();
        self.members.extend(0..positions.len() as u32);
        self.file_members(positions, cell);
    }

    /// Files only the nodes in `members` (indices into `positions`,
    /// ascending), so that a query near one robot costs what its
    /// neighbourhood holds, not what the swarm does.
    pub fn rebuild_over(&mut self, positions: &[[f64; 2]], members: &[u32], cell: f64) {
        self.members.clear();
        self.members.extend_from_slice(members);
        self.file_members(positions, cell);
    }

    fn file_members(&mut self, positions: &[[f64; 2]], cell: f64) {
        let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for p in self.members.iter().map(|&m| &positions[m as usize]) {
            if finite(p) {
                (x0, y0, x1, y1) = (x0.min(p[0]), y0.min(p[1]), x1.max(p[0]), y1.max(p[1]));
            }
        }
        if x0 > x1 {
            (x0, y0, x1, y1) = (0.0, 0.0, 0.0, 0.0);
        }
        let along = |extent: f64, cell: f64| (extent / cell).floor() + 1.0;
        let max_cells = (CELLS_PER_NODE * self.members.len()).max(1) as f64;
        let mut size = if cell > 0.0 { cell } else { 1.0 };
        while along(x1 - x0, size) * along(y1 - y0, size) > max_cells {
            size *= 2.0;
        }
        self.cell = size;
        self.origin = [x0, y0];
        self.columns = along(x1 - x0, size) as usize;
        self.rows = along(y1 - y0, size) as usize;
        let cells = self.columns * self.rows;
        self.cell_start.clear();
        self.cell_start.resize(cells + 1, 0);
        self.cell_of.clear();
        for &m in &self.members {
            let p = positions[m as usize];
            let c = if finite(&p) {
                let (cx, cy) = self.coordinates(p);
                let c = cy * self.columns + cx;
                self.cell_start[c + 1] += 1;
                c as u32
            } else {
                u32::MAX
            };
            self.cell_of.push(c);
        }
        for c in 0..cells {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.items.clear();
        self.items.resize(self.cell_start[cells] as usize, 0);
        self.item_slots.clear();
        self.item_slots.resize(self.items.len(), 0);
        // Backwards from each cell's end: ascending indices within a cell.
        for (slot, (&m, &c)) in self.members.iter().zip(&self.cell_of).enumerate().rev() {
            if c != u32::MAX {
                let end = &mut self.cell_start[c as usize + 1];
                *end -= 1;
                self.items[*end as usize] = m;
                self.item_slots[*end as usize] = slot as u32;
            }
        }
        self.cell_start.rotate_left(1);
        self.cell_start[cells] = self.items.len() as u32;
    }

    fn coordinates(&self, p: [f64; 2]) -> (usize, usize) {
        let cx = ((p[0] - self.origin[0]) / self.cell).max(0.0) as usize;
        let cy = ((p[1] - self.origin[1]) / self.cell).max(0.0) as usize;
        (cx.min(self.columns - 1), cy.min(self.rows - 1))
    }

    /// Calls `f(j)` for every node j whose cell is within `radius` of
    /// `point`'s cell: a superset of the nodes within `radius` (callers
    /// filter by distance), each once.
    pub fn for_each_near(&self, point: [f64; 2], radius: f64, mut f: impl FnMut(usize)) {
        if self.columns == 0 || !(point[0].is_finite() && point[1].is_finite()) {
            return;
        }
        let span = (radius / self.cell).ceil().max(0.0) as usize;
        let (cx, cy) = self.coordinates(point);
        for y in cy.saturating_sub(span)..=(cy + span).min(self.rows - 1) {
            for x in cx.saturating_sub(span)..=(cx + span).min(self.columns - 1) {
                let c = y * self.columns + x;
                for &j in &self.items[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
                {
                    f(j as usize);
                }
            }
        }
    }
}

impl PeerGrid {
    /// The nodes filed, in the order given (a pair's slots index this).
    pub fn members(&self) -> &[u32] {
        &self.members
    }

    /// Calls `f(a, b)` once for every pair of filed nodes whose cells are
    /// within `radius` of each other (a superset of the pairs within
    /// `radius`; callers filter by distance), a and b their places in
    /// [`PeerGrid::members`]: each pair once, where a query per node would
    /// meet it from both ends.
    pub fn for_each_pair(&self, radius: f64, mut f: impl FnMut(usize, usize)) {
        if self.columns == 0 {
            return;
        }
        let span = (radius / self.cell).ceil().max(0.0) as usize;
        let slots = |c: usize| {
            &self.item_slots[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
        };
        for cy in 0..self.rows {
            for cx in 0..self.columns {
                let here = slots(cy * self.columns + cx);
                if here.is_empty() {
                    continue;
                }
                for (k, &a) in here.iter().enumerate() {
                    for &b in &here[k + 1..] {
                        f(a as usize, b as usize);
                    }
                }
                // The cells after this one in the row, then the rows above:
                // half of the neighbourhood, so each pair of cells once.
                let right = (cx + 1)..=(cx + span).min(self.columns - 1);
                let above = (cy + 1)..=(cy + span).min(self.rows - 1);
                let row_cells = right.map(|x| (x, cy));
                let above_cells = above.flat_map(|y| {
                    (cx.saturating_sub(span)..=(cx + span).min(self.columns - 1))
                        .map(move |x| (x, y))
                });
                for (x, y) in row_cells.chain(above_cells) {
                    let there = slots(y * self.columns + x);
                    for &a in here {
                        for &b in there {
                            f(a as usize, b as usize);
                        }
                    }
                }
            }
        }
    }
}

/// The [`LocalField`] force on every node of a [`PeerGrid`] at once, from
/// the others filed with it: what [`local_field_force_near`] gives for each,
/// up to the order of the sums, at half the cost, since a pair's distance
/// and (for equal trust both ways) its repulsion are computed once for both
/// ends. Keeps its room: no allocation once sized.
#[derive(Clone, Debug, Default)]
pub struct FieldPass {
    sums: Vec<LocalSums>,
    /// Whether each member's trust row has an entry below 1 (else it is
    /// not read).
    distrusting: Vec<bool>,
    forces: Vec<[f64; 2]>,
}

impl FieldPass {
    /// A pass with room for `n` nodes, which never allocates for up to that
    /// many.
    pub fn for_nodes(n: usize) -> Self {
        Self {
            sums: Vec::with_capacity(n),
            distrusting: Vec::with_capacity(n),
            forces: Vec::with_capacity(n),
        }
    }

    /// The forces on `grid`'s members (built over `positions`), member `q`
    /// weighing its peers with `trust_row(q)` (`None`: every one at 1) and
    /// pulled as `terms(q)` (goal, migration) says. [`FieldPass::forces`]
    /// then holds them in the members' order.
    pub fn run<'a>(
        &mut self,
        params: &Params,
        local: &LocalField,
        grid: &PeerGrid,
        positions: &[[f64; 2]],
        trust_row: impl Fn(usize) -> Option<&'a [f64]>,
        terms: impl Fn(usize) -> (Option<[f64; 2]>, Option<Migration>),
    ) {
        let radii = Radii::new(params, local);
        let members = grid.members();
        self.sums.clear();
        self.sums.extend(
            members
                .iter()
                .map(|&q| LocalSums::new(positions[q as usize], terms(q as usize).1)),
        );
        // The rows are read only where they hold something: an N-entry row
        // per member, read at scattered entries, is most of what a pass
        // waits on in a large swarm.
        self.distrusting.clear();
        self.distrusting
            .extend(members.iter().map(|&q| trust_row(q as usize).is_some()));
        let (sums, distrusting) = (&mut self.sums, &self.distrusting);
        let trust = |a: usize, p: usize, q: usize| {
            if distrusting[a] {
                trust_row(p).map_or(1.0, |row| row[q])
            } else {
                1.0
            }
        };
        grid.for_each_pair(local.reach(params), |a, b| {
            let (p, q) = (members[a] as usize, members[b] as usize);
            let (own, peer) = (sums[a].own, sums[b].own);
            let offset = [peer[0] - own[0], peer[1] - own[1]];
            let Some((r_sq, r)) = radii.within(offset[0], offset[1]) else {
                return;
            };
            let (t_pq, t_qp) = (trust(a, p, q), trust(b, q, p));
            let push_pq = radii.push(params, r_sq, r, t_pq);
            let push_qp = if t_qp == t_pq {
                push_pq
            } else {
                radii.push(params, r_sq, r, t_qp)
            };
            sums[a].take(&radii, params, offset, r_sq, r, t_pq, push_pq);
            sums[b].take(
                &radii,
                params,
                [-offset[0], -offset[1]],
                r_sq,
                r,
                t_qp,
                push_qp,
            );
        });
        self.forces.clear();
        // Every follower hears of the same migration, as a rule: its lane
        // once.
        let mut lane: Option<(Migration, Lane)> = None;
        self.forces
            .extend(members.iter().zip(&self.sums).map(|(&q, sums)| {
                let (goal, migration) = terms(q as usize);
                let migration = migration.map(|m| match lane {
                    Some((known, l)) if known == m => (m, l),
                    _ => *lane.insert((m, m.lane(local))),
                });
                sums.force(params, local, goal, migration)
            }));
    }

    /// The last run's forces, in the order of the grid's members.
    pub fn forces(&self) -> &[[f64; 2]] {
        &self.forces
    }
}

/// [`local_field_force`] on node `p` of `positions` (trust row as in
/// [`field_force`]), visiting only the peers `grid` (built over
/// `positions`) finds near reach: O(neighbours).
#[allow(clippy::too_many_arguments)] // the thesis field's inputs plus the grid
pub fn local_field_force_near(
    params: &Params,
    local: &LocalField,
    grid: &PeerGrid,
    p: usize,
    positions: &[[f64; 2]],
    trust_row: &[f64],
    goal: Option<[f64; 2]>,
    migration: Option<Migration>,
) -> [f64; 2] {
    let Some(&own) = positions.get(p) else {
        return [0.0, 0.0];
    };
    let radii = Radii::new(params, local);
    let mut sums = LocalSums::new(own, migration);
    grid.for_each_near(own, local.reach(params), |j| {
        if j != p {
            sums.add(&radii, params, positions[j], trust_row[j]);
        }
    });
    sums.force(params, local, goal, migration.map(|m| (m, m.lane(local))))
}

/// eqs 188–189: α = atan2(F_y, F_x), V = min(K_V·‖F‖, v_max),
/// ω = clamp(K_ω·wrap(α − θ), ±omega_max).
///
/// **Refinement** (not in the thesis): V is further scaled by
/// `max(0, cos(α − θ))`, so a robot turns before it drives and never drives
/// away from the force (the printed law would drive a robot facing away from
/// the force at full speed in the wrong direction while it turns). The
/// heading error is wrapped to (−π, π] so the robot turns the short way. A
/// zero or non-finite force, or a non-finite heading, gives
/// [`Command::STOP`].
pub fn control_from_force(params: &Params, force: [f64; 2], theta: f64) -> Command {
    let [fx, fy] = force;
    let magnitude = fx.hypot(fy);
    if !(magnitude > 0.0 && magnitude.is_finite() && theta.is_finite()) {
        return Command::STOP;
    }
    let error = wrap(fy.atan2(fx) - theta);
    let speed = (params.k_v * magnitude).min(params.v_max);
    Command {
        v_ref: speed * error.cos().max(0.0),
        omega_ref: (params.k_omega * error).clamp(-params.omega_max, params.omega_max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_3, PI};

    /// Test values, not the defaults: K2 = 0.3, K3 = 3, K4 = 0.15, r_robot = 0.08, k_goal = 0.6.
    fn params() -> Params {
        Params {
            k2: 0.3,
            k3: 3.0,
            k4: 0.15,
            r_robot: 0.08,
            k_goal: 0.6,
            ..Params::default()
        }
    }

    /// Force on node 0 at the origin from one peer at `[x, 0]` with trust `t`.
    fn fx_from(params: &Params, x: f64, t: f64) -> f64 {
        let f = field_force(params, 0, &[[0.0, 0.0], [x, 0.0]], &[1.0, t], None);
        assert!(f[1].abs() < 1e-15, "{f:?}");
        f[0]
    }

    #[test]
    fn trusted_far_peer_attracts() {
        // r = 1: 0.3·1 − 3·exp(−1/0.0128) ≈ 0.3, towards the peer (+x).
        let fx = fx_from(&params(), 1.0, 1.0);
        assert!((fx - 0.3).abs() < 1e-12, "{fx}");
        // Also in 2-D: a peer up and to the left pulls up and to the left.
        let f = field_force(&params(), 0, &[[1.0, 1.0], [0.0, 2.0]], &[1.0, 1.0], None);
        assert!(
            f[0] < 0.0 && f[1] > 0.0 && (f[0] + f[1]).abs() < 1e-12,
            "{f:?}"
        );
    }

    #[test]
    fn near_peer_repels_even_when_trusted() {
        // r = 0.1: 0.3·0.1 − 3·exp(−0.01/0.0128) = 0.03 − 1.3735 < 0: away (−x).
        let fx = fx_from(&params(), 0.1, 1.0);
        assert!(
            (fx - (0.03 - 3.0 * (-0.78125f64).exp())).abs() < 1e-12,
            "{fx}"
        );
        assert!(fx < -1.0, "{fx}");
        // And from the other side it pushes the other way.
        assert!(fx_from(&params(), -0.1, 1.0) > 1.0);
    }

    #[test]
    fn distrusted_peer_only_repels_and_reaches_farther() {
        let params = params();
        // At r = 0.3 a trusted peer's net force attracts (0.0873) while a
        // distrusted one's repels (width 0.38: −3·exp(−0.09/0.2888) = −2.197).
        let trusted = fx_from(&params, 0.3, 1.0);
        let distrusted = fx_from(&params, 0.3, -1.0);
        assert!((trusted - 0.087_348_521_079).abs() < 1e-9, "{trusted}");
        assert!(
            (distrusted + 2.196_747_680_769).abs() < 1e-9,
            "{distrusted}"
        );
        // With t = −1 there is no attraction at any distance.
        for k in 1..=500 {
            let r = 0.01 * f64::from(k);
            assert!(fx_from(&params, r, -1.0) <= 0.0, "r = {r}");
        }
        // Partial distrust sits in between.
        let partial = fx_from(&params, 0.3, 0.0);
        assert!(distrusted < partial && partial < trusted, "{partial}");
    }

    #[test]
    fn one_term_against_a_hand_value() {
        // K2 = K3 = 1, r_robot = 0.5, K4 = 0.5, t = 0 ⇒ width 1; peer at
        // distance 1 along (0.6, 0.8): ½·1·1 − 1·exp(−1/2) = 0.5 − 0.60653066
        // = −0.10653066 along the unit vector to the peer.
        let params = Params {
            k2: 1.0,
            k3: 1.0,
            r_robot: 0.5,
            k4: 0.5,
            ..params()
        };
        let f = field_force(&params, 1, &[[2.6, 3.8], [2.0, 3.0]], &[0.0, 1.0], None);
        let k = 0.5 - (-0.5f64).exp();
        assert!((k + 0.106_530_659_712_633).abs() < 1e-12);
        assert!(
            (f[0] - 0.6 * k).abs() < 1e-12 && (f[1] - 0.8 * k).abs() < 1e-12,
            "{f:?}"
        );
    }

    #[test]
    fn goal_term_is_linear_within_a_metre_and_saturates_beyond() {
        let params = params();
        let alone = [[1.0, 1.0]];
        // 0.5 m away: 0.6·0.5 = 0.3.
        let f = field_force(&params, 0, &alone, &[1.0], Some([1.5, 1.0]));
        assert!((f[0] - 0.3).abs() < 1e-12 && f[1].abs() < 1e-12, "{f:?}");
        // 5 m away along (3, 4): magnitude k_goal = 0.6 ⇒ (0.36, 0.48).
        let f = field_force(&params, 0, &alone, &[1.0], Some([4.0, 5.0]));
        assert!(
            (f[0] - 0.36).abs() < 1e-12 && (f[1] - 0.48).abs() < 1e-12,
            "{f:?}"
        );
        // 100 m away: still 0.6.
        let f = field_force(&params, 0, &alone, &[1.0], Some([101.0, 1.0]));
        assert!((f[0] - 0.6).abs() < 1e-12, "{f:?}");
        // The goal adds to the formation force.
        let pair = [[0.0, 0.0], [1.0, 0.0]];
        let with = field_force(&params, 0, &pair, &[1.0, 1.0], Some([0.0, 0.5]));
        let without = field_force(&params, 0, &pair, &[1.0, 1.0], None);
        assert!((with[0] - without[0]).abs() < 1e-15 && (with[1] - 0.3).abs() < 1e-12);
    }

    #[test]
    fn coincident_and_unknown_peers_contribute_nothing() {
        let positions = [[1.0, 1.0], [1.0, 1.0], [f64::NAN, 0.0], [3.0, 1.0]];
        let f = field_force(&params(), 0, &positions, &[1.0; 4], None);
        let only_far = field_force(&params(), 0, &[[1.0, 1.0], [3.0, 1.0]], &[1.0; 2], None);
        assert_eq!(f, only_far);
        assert_eq!(
            field_force(&params(), 7, &positions, &[1.0; 4], None),
            [0.0, 0.0]
        );
    }

    /// `n` peers 0.5 m to the right of a node at the origin, spread over
    /// ±0.2 m vertically, all fully trusted; the node is index 0.
    fn cluster(n: usize) -> Vec<[f64; 2]> {
        let mut positions = vec![[0.0, 0.0]];
        for k in 0..n {
            let y = if n > 1 {
                -0.2 + 0.4 * k as f64 / (n - 1) as f64
            } else {
                0.0
            };
            positions.push([0.9, y]);
        }
        positions
    }

    /// `n` positions spread uniformly over an `extent`-wide square.
    fn scatter(rng: &mut rand_chacha::ChaCha8Rng, n: usize, extent: f64) -> Vec<[f64; 2]> {
        use rand::Rng;
        (0..n)
            .map(|_| [rng.random_range(0.0..extent), rng.random_range(0.0..extent)])
            .collect()
    }

    fn defaults() -> (Params, LocalField) {
        (Params::default(), LocalField::default())
    }

    #[test]
    fn the_thesis_field_stays_the_default() {
        assert_eq!(FieldVariant::default(), FieldVariant::Thesis);
    }

    #[test]
    fn the_local_field_is_the_thesis_field_for_the_thesis_formation() {
        // Five robots within reach of each other: four peers, normalised by
        // 4/4, the same force as eq 185 (up to summation order), once the
        // springs on a node with a goal are kept as eq 185 keeps them.
        let (params, local) = defaults();
        let local = LocalField {
            leader_springs: true,
            ..local
        };
        let positions = [[1.0, 1.0], [1.3, 1.1], [0.8, 1.4], [1.2, 0.6], [0.7, 0.9]];
        let trust = [1.0, 0.8, -0.3, 0.5, 1.0];
        for p in 0..5 {
            let thesis = field_force(&params, p, &positions, &trust, Some([2.0, 2.0]));
            let peers = (0..5).filter(|&j| j != p).map(|j| (positions[j], trust[j]));
            let local =
                local_field_force(&params, &local, positions[p], peers, Some([2.0, 2.0]), None);
            assert!(
                (thesis[0] - local[0]).abs() < 1e-12 && (thesis[1] - local[1]).abs() < 1e-12,
                "{p}: {thesis:?} vs {local:?}"
            );
        }
    }

    #[test]
    fn the_attraction_does_not_grow_with_the_number_of_peers() {
        let (params, local) = defaults();
        let force = |n: usize| {
            let positions = cluster(n);
            let trust = vec![1.0; n + 1];
            let thesis = field_force(&params, 0, &positions, &trust, None)[0];
            let peers = positions[1..].iter().map(|&q| (q, 1.0));
            let local = local_field_force(&params, &local, [0.0, 0.0], peers, None, None)[0];
            (thesis, local)
        };
        let (thesis_4, local_4) = force(4);
        let (thesis_40, local_40) = force(40);
        // Eq 185 pulls ten times as hard with ten times the peers…
        assert!(
            (thesis_40 / thesis_4 - 10.0).abs() < 0.05,
            "{thesis_4} {thesis_40}"
        );
        // …the normalised field as hard as four peers at the same place:
        // 4·K2·0.9 = 0.09.
        assert!((local_4 - 0.09).abs() < 1e-9 && (local_40 - 0.09).abs() < 1e-9);
        assert!((thesis_4 - local_4).abs() < 1e-9);
    }

    #[test]
    fn peers_beyond_reach_contribute_nothing_and_the_cut_off_is_below_resolution() {
        let (params, local) = defaults();
        let reach = local.reach(&params);
        assert!((local.attraction_radius - 1.2).abs() < 1e-15 && reach >= 1.2);
        let cutoff = local.repulsion_cutoff(&params);
        // (0.08 + 0.04)·√(2 ln(145·10⁶)) = 0.7357 m.
        assert!((cutoff - 0.12 * (2.0 * (145e6f64).ln()).sqrt()).abs() < 1e-12);
        assert!((cutoff - 0.7357).abs() < 1e-4, "{cutoff}");
        // A distrusted peer just beyond the cut-off: eq 185's bump there is
        // below the resolution, and the local field leaves it out.
        let repulsion_only = Params {
            k2: 0.0,
            ..params.clone()
        };
        let at = [[0.0, 0.0], [cutoff + 1e-3, 0.0]];
        let full = field_force(&repulsion_only, 0, &at, &[1.0, -1.0], None);
        assert!(
            full[0] < 0.0 && full[0].abs() < local.resolution,
            "{full:?}"
        );
        let cut = local_field_force(&repulsion_only, &local, at[0], [(at[1], -1.0)], None, None);
        assert_eq!(cut, [0.0, 0.0]);
        // Beyond both radii nothing at all, while eq 185 still attracts.
        let far = [(([reach + 0.5, 0.0]), 1.0)];
        assert_eq!(
            local_field_force(&params, &local, [0.0, 0.0], far, None, None),
            [0.0, 0.0]
        );
        let thesis = field_force(
            &params,
            0,
            &[[0.0, 0.0], [reach + 0.5, 0.0]],
            &[1.0; 2],
            None,
        );
        assert!(thesis[0] > 0.0);
    }

    #[test]
    fn every_node_migrates_towards_the_leaders_waypoint() {
        let (params, local) = defaults();
        let alone = std::iter::empty();
        // 0.5 m from the waypoint: k_migrate·0.5; 5 m: saturated at k_migrate.
        let near = local_field_force(
            &params,
            &local,
            [1.0, 1.0],
            alone,
            None,
            towards([1.5, 1.0]),
        );
        assert!((near[0] - 0.5 * local.k_migrate).abs() < 1e-12 && near[1] == 0.0);
        let far = local_field_force(&params, &local, [0.0, 0.0], [], None, towards([3.0, 4.0]));
        assert!((far[0].hypot(far[1]) - local.k_migrate).abs() < 1e-12);
        // The leader adds its own goal term on top.
        let leader = local_field_force(
            &params,
            &local,
            [0.0, 0.0],
            [],
            Some([3.0, 4.0]),
            towards([3.0, 4.0]),
        );
        assert!((leader[0].hypot(leader[1]) - local.k_migrate - params.k_goal).abs() < 1e-12);
    }

    /// Migration towards `waypoint` with the leader far from everything.
    fn towards(waypoint: [f64; 2]) -> Option<Migration> {
        Some(Migration {
            waypoint,
            leader: [100.0, 100.0],
        })
    }

    /// The defaults with neither springs (K2) nor repulsion (K3): what is
    /// left of a follower's force is migration and the lane.
    fn migration_only() -> (Params, LocalField) {
        let (params, local) = defaults();
        let params = Params {
            k2: 0.0,
            k3: 0.0,
            ..params
        };
        (params, local)
    }

    #[test]
    fn a_follower_queues_behind_a_peer_ahead_and_not_behind_one_behind() {
        let (params, local) = migration_only();
        let pull_with = |peer: [f64; 2]| {
            local_field_force(
                &params,
                &local,
                [0.0, 0.0],
                [(peer, 1.0)],
                None,
                towards([5.0, 0.0]),
            )
        };
        let whole = local.k_migrate;
        // A peer straight ahead at the stop distance or nearer: no pull.
        assert_eq!(pull_with([local.queue_stop, 0.0]), [0.0, 0.0]);
        assert_eq!(pull_with([0.2, 0.1]), [0.0, 0.0]);
        // Halfway between stop and free: half the pull.
        let half = pull_with([0.5 * (local.queue_stop + local.queue_free), 0.0]);
        assert!((half[0] - 0.5 * whole).abs() < 1e-12 && half[1] == 0.0);
        // Free beyond `queue_free`, beside (more than 60° off) or behind.
        for peer in [[local.queue_free, 0.0], [0.1, 0.2], [-0.2, 0.0]] {
            let f = pull_with(peer);
            assert!(
                (f[0] - whole).abs() < 1e-12 && f[1] == 0.0,
                "{peer:?}: {f:?}"
            );
        }
        // Queueing off: the pull is whole whatever is ahead.
        let off = LocalField {
            queue_stop: 0.5,
            queue_free: 0.5,
            ..local
        };
        let f = local_field_force(
            &params,
            &off,
            [0.0; 2],
            [([0.2, 0.0], 1.0)],
            None,
            towards([5.0, 0.0]),
        );
        assert!((f[0] - whole).abs() < 1e-12);
    }

    #[test]
    fn followers_make_way_out_of_the_leaders_lane() {
        let (params, local) = migration_only();
        // The leader at the origin, bound for (5, 0): its lane runs along x
        // from 0 to lane_length. Migration off (k_migrate 0) leaves the push.
        let local = LocalField {
            k_migrate: 0.0,
            ..local
        };
        let migration = Some(Migration {
            waypoint: [5.0, 0.0],
            leader: [0.0, 0.0],
        });
        let push = |at: [f64; 2]| local_field_force(&params, &local, at, [], None, migration);
        // 0.1 m left of the lane, halfway along: pushed further left with
        // k_lane·(1 − 0.1/width).
        let f = push([0.5, 0.1]);
        let want = local.k_lane * (1.0 - 0.1 / local.lane_width);
        assert!(f[0].abs() < 1e-12 && (f[1] - want).abs() < 1e-12, "{f:?}");
        // Right of it: pushed right.
        assert!(push([0.5, -0.1])[1] < 0.0);
        // Beyond the lane's end, the push is away from the end point.
        let end = push([local.lane_length + 0.1, 0.0]);
        assert!(end[0] > 0.0 && end[1].abs() < 1e-12);
        // Out of reach: wider than the lane, behind the leader's start beyond
        // its width, or past the end beyond its width.
        for at in [
            [0.5, local.lane_width],
            [-local.lane_width - 0.01, 0.0],
            [local.lane_length + local.lane_width + 0.01, 0.0],
        ] {
            assert_eq!(push(at), [0.0, 0.0], "{at:?}");
        }
        // At the goal the lane is a ring around the leader.
        let arrived = Some(Migration {
            waypoint: [0.0, 0.0],
            leader: [0.0, 0.0],
        });
        let ring = local_field_force(&params, &local, [0.0, 0.2], [], None, arrived);
        assert!(ring[0].abs() < 1e-12 && ring[1] > 0.0);
        // An unknown leader pushes nothing; k_lane 0 turns the lane off.
        let unknown = Some(Migration {
            waypoint: [5.0, 0.0],
            leader: [f64::NAN, 0.0],
        });
        assert_eq!(
            local_field_force(&params, &local, [0.5, 0.1], [], None, unknown),
            [0.0; 2]
        );
        let off = LocalField {
            k_lane: 0.0,
            ..local
        };
        assert_eq!(
            local_field_force(&params, &off, [0.5, 0.1], [], None, migration),
            [0.0; 2]
        );
    }

    #[test]
    fn the_leader_is_not_held_back_by_the_springs_unless_asked() {
        let (params, local) = defaults();
        let params = Params { k3: 0.0, ..params };
        // A crowd behind the leader (at the origin), its goal ahead.
        let crowd = [([-0.5, 0.0], 1.0), ([-0.5, 0.3], 1.0), ([-0.5, -0.3], 1.0)];
        let goal = Some([0.05, 0.0]);
        let free = local_field_force(&params, &local, [0.0; 2], crowd, goal, None);
        assert!((free[0] - params.k_goal * 0.05).abs() < 1e-12 && free[1].abs() < 1e-12);
        let held = LocalField {
            leader_springs: true,
            ..local
        };
        let springs = local_field_force(&params, &held, [0.0; 2], crowd, goal, None);
        assert!(springs[0] < free[0]);
        // A follower (no goal) keeps its springs.
        let follower = local_field_force(&params, &local, [0.0; 2], crowd, None, None);
        assert!(follower[0] < 0.0);
    }

    #[test]
    fn the_grid_finds_exactly_what_the_full_sum_finds() {
        use rand::{Rng, SeedableRng};
        let (params, local) = defaults();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0xF1E1D);
        let mut grid = PeerGrid::new();
        for case in 0..100 {
            let n = rng.random_range(1..200);
            let extent = [1.0, 5.0, 40.0][case % 3];
            let mut positions = scatter(&mut rng, n, extent);
            if case % 5 == 0 {
                positions[0] = [f64::NAN, 1.0];
            }
            let trust: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..=1.0)).collect();
            grid.rebuild(&positions, local.reach(&params));
            // The queue and the lane depend on which peers are near too.
            let migration = Some(Migration {
                waypoint: [2.0, 2.0],
                leader: positions[n / 2],
            });
            for p in 0..n {
                let all = (0..n).filter(|&j| j != p).map(|j| (positions[j], trust[j]));
                let want = local_field_force(&params, &local, positions[p], all, None, migration);
                let got = local_field_force_near(
                    &params, &local, &grid, p, &positions, &trust, None, migration,
                );
                let ok = |a: f64, b: f64| {
                    (a - b).abs() <= 1e-12 * (1.0 + a.abs()) || (a.is_nan() && b.is_nan())
                };
                assert!(
                    ok(want[0], got[0]) && ok(want[1], got[1]),
                    "case {case}, node {p}: {want:?} vs {got:?}"
                );
            }
        }
    }

    /// A query visits every node within its radius, once.
    #[test]
    fn a_query_visits_every_node_within_its_radius_once() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0xC0);
        let mut grid = PeerGrid::new();
        for _ in 0..200 {
            let n = rng.random_range(1..300);
            let extent = rng.random_range(0.5..20.0);
            let positions = scatter(&mut rng, n, extent);
            let radius = rng.random_range(0.05..3.0);
            grid.rebuild(&positions, rng.random_range(0.1..1.5) * radius);
            let point = positions[rng.random_range(0..n)];
            let mut visited = Vec::new();
            grid.for_each_near(point, radius, |j| visited.push(j));
            let mut unique = visited.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(unique.len(), visited.len(), "each node once");
            for (j, p) in positions.iter().enumerate() {
                let d = (p[0] - point[0]).hypot(p[1] - point[1]);
                if d <= radius {
                    assert!(visited.contains(&j), "node {j} at {d} within {radius}");
                }
            }
        }
    }

    /// The lane's push, the squares' shortcut taken, is the push by `hypot`
    /// to the bit, on both sides of the lane's edge.
    #[test]
    fn the_lane_push_by_the_squares_is_the_push_by_the_distance() {
        use rand::{Rng, SeedableRng};
        let local = LocalField::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x1A9E);
        let by_distance = |lane: &Lane, own: [f64; 2]| {
            let ([ax, ay], [ux, uy]) = (lane.leader, lane.along);
            let (px, py) = (own[0] - ax, own[1] - ay);
            let along = (px * ux + py * uy).clamp(0.0, lane.length);
            let (dx, dy) = (px - along * ux, py - along * uy);
            let d = dx.hypot(dy);
            if d.is_nan() || d >= local.lane_width || d < COINCIDENT {
                return [0.0; 2];
            }
            let k = local.k_lane * (1.0 - d / local.lane_width) / d;
            [k * dx, k * dy]
        };
        for _ in 0..5000 {
            let m = Migration {
                waypoint: [rng.random_range(0.0..3.0), rng.random_range(0.0..3.0)],
                leader: [rng.random_range(0.0..3.0), rng.random_range(0.0..3.0)],
            };
            let lane = m.lane(&local);
            // Across the edge: within a few ulps of the width, and far.
            let angle: f64 = rng.random_range(0.0..6.3);
            let d = local.lane_width
                * (1.0 + rng.random_range(-4.0..4.0) * f64::EPSILON)
                * if rng.random_bool(0.3) {
                    rng.random_range(0.0..3.0)
                } else {
                    1.0
                };
            let own = [m.leader[0] + d * angle.cos(), m.leader[1] + d * angle.sin()];
            let (want, got) = (by_distance(&lane, own), lane.push(&local, own));
            assert_eq!(
                want.map(f64::to_bits),
                got.map(f64::to_bits),
                "{m:?} {own:?}"
            );
        }
    }

    /// Pairs of cells within the radius: every pair of nodes within it met
    /// once, from one end, and never a node with itself.
    #[test]
    fn a_pair_pass_meets_every_pair_within_its_radius_once() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x9A1);
        let mut grid = PeerGrid::new();
        for _ in 0..200 {
            let n = rng.random_range(1..120);
            let extent = rng.random_range(0.5..20.0);
            let positions = scatter(&mut rng, n, extent);
            let members: Vec<u32> = (0..n as u32).filter(|_| rng.random_bool(0.7)).collect();
            let radius = rng.random_range(0.05..3.0);
            grid.rebuild_over(&positions, &members, rng.random_range(0.1..1.5) * radius);
            let mut met = Vec::new();
            grid.for_each_pair(radius, |a, b| {
                assert_ne!(a, b, "a node with itself");
                met.push((a.min(b), a.max(b)));
            });
            let count = met.len();
            met.sort_unstable();
            met.dedup();
            assert_eq!(met.len(), count, "each pair once");
            for a in 0..members.len() {
                for b in a + 1..members.len() {
                    let (p, q) = (
                        positions[members[a] as usize],
                        positions[members[b] as usize],
                    );
                    if (p[0] - q[0]).hypot(p[1] - q[1]) <= radius {
                        assert!(
                            met.binary_search(&(a, b)).is_ok(),
                            "{a}, {b} within {radius}"
                        );
                    }
                }
            }
        }
    }

    /// The pass gives every member the force a query from it gives, to the
    /// bit: it adds the same terms in the same order (cells in rows, nodes
    /// ascending in a cell), whatever the trust rows, goals and migration.
    #[test]
    fn the_pair_pass_gives_each_member_what_its_own_query_gives() {
        use rand::{Rng, SeedableRng};
        let (params, local) = defaults();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x9A55);
        let mut grid = PeerGrid::new();
        let mut pass = FieldPass::default();
        for case in 0..60 {
            let n = rng.random_range(2..150);
            let extent = [2.0, 6.0, 30.0][case % 3];
            let mut positions = scatter(&mut rng, n, extent);
            if case % 7 == 0 {
                positions[0] = [f64::NAN, 1.0];
            }
            let members: Vec<u32> = (0..n as u32).filter(|_| rng.random_bool(0.6)).collect();
            // Some rows trust everyone (passed as None), some do not.
            let rows: Vec<Option<Vec<f64>>> = (0..n)
                .map(|_| {
                    rng.random_bool(0.5).then(|| {
                        (0..n)
                            .map(|_| {
                                if rng.random_bool(0.7) {
                                    1.0
                                } else {
                                    rng.random_range(-1.0..=1.0)
                                }
                            })
                            .collect()
                    })
                })
                .collect();
            let ones = vec![1.0; n];
            let leader = n / 2;
            let waypoint = [extent / 2.0, extent / 3.0];
            let terms = |q: usize| {
                if q == leader {
                    (Some(waypoint), None)
                } else {
                    let leader = positions[leader];
                    (None, Some(Migration { waypoint, leader }))
                }
            };
            grid.rebuild_over(&positions, &members, 0.5 * local.reach(&params));
            pass.run(
                &params,
                &local,
                &grid,
                &positions,
                |q| rows[q].as_deref(),
                terms,
            );
            assert_eq!(pass.forces().len(), members.len());
            for (&q, got) in members.iter().zip(pass.forces()) {
                let q = q as usize;
                let row = rows[q].as_deref().unwrap_or(&ones);
                let (goal, migration) = terms(q);
                let want = local_field_force_near(
                    &params, &local, &grid, q, &positions, row, goal, migration,
                );
                let same =
                    |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
                assert!(
                    same(want[0], got[0]) && same(want[1], got[1]),
                    "case {case}, node {q}: {want:?} vs {got:?}"
                );
            }
        }
    }

    /// A grid over some of the nodes (cells of half the reach, as the agent
    /// builds it) finds, for each member, exactly what the sum over the
    /// members finds, and never a node that is not a member.
    #[test]
    fn a_grid_over_members_sums_exactly_the_members() {
        use rand::{Rng, SeedableRng};
        let (params, local) = defaults();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5EB);
        let mut grid = PeerGrid::new();
        for case in 0..60 {
            let n = rng.random_range(2..150);
            let extent = [2.0, 6.0, 30.0][case % 3];
            let positions = scatter(&mut rng, n, extent);
            let members: Vec<u32> = (0..n as u32).filter(|_| rng.random_bool(0.5)).collect();
            let trust: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..=1.0)).collect();
            grid.rebuild_over(&positions, &members, 0.5 * local.reach(&params));
            let mut visited = Vec::new();
            grid.for_each_near([extent / 2.0; 2], 2.0 * extent, |j| visited.push(j as u32));
            visited.sort_unstable();
            assert_eq!(
                visited, members,
                "case {case}: every member once, nothing else"
            );
            for &p in &members {
                let p = p as usize;
                let others = members
                    .iter()
                    .map(|&j| j as usize)
                    .filter(|&j| j != p)
                    .map(|j| (positions[j], trust[j]));
                let want = local_field_force(&params, &local, positions[p], others, None, None);
                let got = local_field_force_near(
                    &params, &local, &grid, p, &positions, &trust, None, None,
                );
                let ok = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + a.abs());
                assert!(
                    ok(want[0], got[0]) && ok(want[1], got[1]),
                    "case {case}, node {p}: {want:?} vs {got:?}"
                );
            }
        }
    }

    fn control_params() -> Params {
        Params {
            k_v: 1.0,
            v_max: 0.25,
            k_omega: 3.0,
            omega_max: 3.0,
            ..Params::default()
        }
    }

    #[test]
    fn control_heads_along_the_force_and_saturates_speed() {
        let params = control_params();
        // Facing the force: no turn, V = K_V·‖F‖ = 0.1.
        let c = control_from_force(&params, [0.0, 0.1], FRAC_PI_2);
        assert!(
            (c.v_ref - 0.1).abs() < 1e-12 && c.omega_ref.abs() < 1e-12,
            "{c:?}"
        );
        // A strong force saturates V at v_max.
        let c = control_from_force(&params, [0.0, 5.0], FRAC_PI_2);
        assert!((c.v_ref - 0.25).abs() < 1e-12, "{c:?}");
        // 60° to the left: ω = 3·π/3 = π → clamped to 3; V = 0.25·cos 60° = 0.125.
        let c = control_from_force(&params, [FRAC_PI_3.cos(), FRAC_PI_3.sin()], 0.0);
        assert!((c.omega_ref - 3.0).abs() < 1e-12, "{c:?}");
        assert!((c.v_ref - 0.125).abs() < 1e-12, "{c:?}");
        // A small error is unsaturated: 0.1 rad to the right ⇒ ω = −0.3.
        let c = control_from_force(&params, [(-0.1f64).cos(), (-0.1f64).sin()], 0.0);
        assert!((c.omega_ref + 0.3).abs() < 1e-12, "{c:?}");
    }

    #[test]
    fn control_turns_before_it_drives_and_takes_the_short_way() {
        let params = control_params();
        // Force behind the robot: turn at full rate, do not drive.
        let c = control_from_force(&params, [-1.0, 0.0], 0.0);
        assert_eq!(c.v_ref, 0.0);
        assert!((c.omega_ref.abs() - 3.0).abs() < 1e-12, "{c:?}");
        // Force to the right (−y) of a robot heading +x: turn right, ~no speed.
        let c = control_from_force(&params, [0.0, -1.0], 0.0);
        assert!(c.v_ref.abs() < 1e-12 && c.omega_ref == -3.0, "{c:?}");
        // Heading 170°, force at −170°: 20° to the left via ±π, not 340° right.
        let c = control_from_force(
            &params,
            [(-170f64).to_radians().cos(), (-170f64).to_radians().sin()],
            170f64.to_radians(),
        );
        assert!(
            (c.omega_ref - 3.0 * 20f64.to_radians()).abs() < 1e-9,
            "{c:?}"
        );
        // Never a negative speed, whatever the heading.
        for k in 0..64 {
            let theta = -PI + f64::from(k) * PI / 32.0;
            assert!(control_from_force(&params, [1.0, 0.0], theta).v_ref >= 0.0);
        }
    }

    #[test]
    fn zero_or_broken_force_stops() {
        let params = control_params();
        assert_eq!(control_from_force(&params, [0.0, 0.0], 1.0), Command::STOP);
        assert_eq!(
            control_from_force(&params, [f64::NAN, 0.0], 1.0),
            Command::STOP
        );
        assert_eq!(
            control_from_force(&params, [1.0, 0.0], f64::INFINITY),
            Command::STOP
        );
    }
}
