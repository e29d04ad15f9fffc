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
use swarm_common::scenario::Params;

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
