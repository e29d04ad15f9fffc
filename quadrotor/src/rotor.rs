//! Rotor aerodynamics of one rigid propeller (eqs 30–49, 54, 56).
//!
//! What is kept from the thesis and what is not, and why:
//! - thrust C_z (43), H-force C_x|WM (41), advancing-blade rolling moment
//!   C_mx|WM (46) and torque C_q (48) with their μ and λ dependence, resolved
//!   through the wind-mast axes (37, 50–53);
//! - the self-induced inflow λ_w is the steady state of (44), found by local
//!   Newton iteration as the thesis suggests for normal modelling, with the
//!   tip loss B_T (30) and the drag polar (32–34) iterated around it;
//! - the body-rate terms p̂, q̂ (40) are left out: their signs in (41)–(48)
//!   are not consistent between the odd and the even rotors once mirrored,
//!   and the hub velocity ω × r used here already gives the rotors' main
//!   rate damping (a rising rotor loses thrust);
//! - the in-plane induced velocity (56, x and y) is left out, it is tiny next
//!   to the vertical one.
//!
//! The iteration counts are fixed, not tolerance driven, so the loads are a
//! smooth function of the inputs: the numerical Jacobian of the model
//! inversion (eq 74) relies on that.

use crate::params::Params;
use nalgebra::Vector3;
use std::f64::consts::PI;

/// Aerodynamic loads of one rotor, body axes, about its hub.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RotorLoads {
    /// Force on the hub (N); z negative is thrust upwards.
    pub force: Vector3<f64>,
    /// Aerodynamic moment about the hub (N m), without R × F.
    pub moment: Vector3<f64>,
    /// Aerodynamic drag torque τ_rot (N m), positive opposing the spin.
    pub torque: f64,
    /// Self-induced inflow ratio λ_w.
    pub inflow: f64,
}

/// Below this blade tip speed (m/s) the rotor is considered stopped: the
/// non-dimensional velocities of (39) are undefined at zero speed and the
/// loads there are below 1e-6 N.
const STOPPED_TIP_SPEED: f64 = 1e-3;

/// Blade-element expansions like (41)–(48) hold for small advance ratios
/// with no reverse flow on the retreating blade, μ below about 0.5; the
/// flights here stay below 0.15 (7 m/s of wind at 65 m/s tip speed).
const MAX_ADVANCE_RATIO: f64 = 0.5;

/// Axial flow beyond half the tip speed is a windmilling or stopped rotor,
/// outside the momentum theory of (44).
const MAX_AXIAL_RATIO: f64 = 0.5;

/// Loads of one rotor spinning with sense `spin` (+1 about body +z) at
/// `speed_air` (rad/s, relative to the air mass's rotation, i.e. including
/// the body yaw rate), with its hub moving at `hub_velocity` relative to the
/// air (body axes, m/s).
pub fn rotor_loads(
    params: &Params,
    spin: f64,
    hub_velocity: &Vector3<f64>,
    speed_air: f64,
) -> RotorLoads {
    let rotor = &params.rotor;
    let tip_speed = speed_air * rotor.radius;
    if tip_speed < STOPPED_TIP_SPEED || params.air_density == 0.0 {
        return RotorLoads::default();
    }
    let solidity = rotor.blades * rotor.chord / (PI * rotor.radius);
    let k = solidity * rotor.lift_slope / 2.0;
    let (theta0, theta_t) = (rotor.pitch_root, rotor.twist);

    let in_plane = hub_velocity.x.hypot(hub_velocity.y);
    // Held inside the range the expansion is valid in, so that loads stay
    // bounded and vanish with the rotor speed instead of growing as 1/Ω.
    let mu = (in_plane / tip_speed).min(MAX_ADVANCE_RATIO);
    let lambda_i = (hub_velocity.z / tip_speed).clamp(-MAX_AXIAL_RATIO, MAX_AXIAL_RATIO);

    // Start at the hover tip loss and drag; the outer loop refines them.
    let mut tip_loss = 0.95;
    let mut eps0 = rotor.drag_polar[0] / rotor.lift_slope;
    let mut lambda_w = 0.05;
    let mut cz = 0.0;
    for outer in 0..4 {
        let b2 = tip_loss * tip_loss;
        let b3 = b2 * tip_loss;
        let b4 = b3 * tip_loss;
        let pitch_term = (b3 / 3.0 + mu * mu * tip_loss / 2.0) * theta0
            + (b4 / 4.0 + mu * mu * b2 / 4.0) * theta_t;
        let inflow_gain = (b2 / 2.0 + mu * mu / 4.0) * (1.0 + eps0);
        // Steady state of (44): 2·sqrt(μ² + λa²)·λw + C_z(λa) = 0.
        let newton_steps = if outer == 0 { 8 } else { 3 };
        for _ in 0..newton_steps {
            let lambda_a = lambda_i - lambda_w;
            let speed = (mu * mu + lambda_a * lambda_a).sqrt().max(1e-9);
            let residual = 2.0 * speed * lambda_w - k * (pitch_term + inflow_gain * lambda_a);
            let slope = 2.0 * speed - 2.0 * lambda_w * lambda_a / speed + k * inflow_gain;
            lambda_w -= residual / slope;
        }
        let lambda_a = lambda_i - lambda_w;
        cz = -k * (pitch_term + inflow_gain * lambda_a);
        tip_loss = 1.0 - (2.0 * cz.abs()).sqrt() / rotor.blades;
        let mean_lift = -6.0 * cz / solidity;
        let [d0, d1, d2] = rotor.drag_polar;
        eps0 = (d0 + d1 * mean_lift + d2 * mean_lift * mean_lift) / rotor.lift_slope;
    }

    let b2 = tip_loss * tip_loss;
    let b3 = b2 * tip_loss;
    let b4 = b3 * tip_loss;
    let lambda_a = lambda_i - lambda_w;
    let cx_wm = k
        * (-(b2 * mu / 2.0) * eps0
            + (tip_loss * mu * lambda_a / 2.0) * theta0
            + (b2 * mu * lambda_a / 4.0) * theta_t);
    let cmx_wm =
        k * (-(b3 * mu / 3.0) * theta0 - (b4 * mu / 4.0) * theta_t - (b2 * mu / 4.0) * lambda_a);
    let cq = k
        * ((b4 / 4.0 + b2 * mu * mu / 4.0) * eps0
            - ((b3 / 3.0) * theta0 + (b4 / 4.0) * theta_t + (b2 / 2.0) * lambda_a) * lambda_a);

    let force_scale = params.air_density * PI * rotor.radius.powi(2) * tip_speed * tip_speed;
    let moment_scale = force_scale * rotor.radius;
    // Wind-mast x axis (37) in body axes; undefined, and not needed, at μ = 0.
    let (cos_wm, sin_wm) = if in_plane > 1e-12 {
        (hub_velocity.x / in_plane, hub_velocity.y / in_plane)
    } else {
        (1.0, 0.0)
    };
    // The advancing blade is on the side where the blade moves into the
    // relative wind; for a rotor turning about +z that lifts the left side
    // when flying along +x, a positive moment about the wind-mast x axis.
    let rolling = -spin * moment_scale * cmx_wm;
    RotorLoads {
        force: Vector3::new(
            force_scale * cx_wm * cos_wm,
            force_scale * cx_wm * sin_wm,
            force_scale * cz,
        ),
        moment: Vector3::new(rolling * cos_wm, rolling * sin_wm, 0.0),
        torque: moment_scale * cq,
        inflow: lambda_w,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Params {
        Params::f450_class()
    }

    #[test]
    fn hover_inflow_matches_momentum_theory() {
        // In hover the steady state of (44) is λw = sqrt(-C_z/2).
        let p = params();
        let speed = 520.0;
        let loads = rotor_loads(&p, 1.0, &Vector3::zeros(), speed);
        let tip = speed * p.rotor.radius;
        let cz = loads.force.z / (p.air_density * PI * p.rotor.radius.powi(2) * tip * tip);
        assert!(cz < 0.0, "thrust points up");
        assert!((loads.inflow - (-cz / 2.0).sqrt()).abs() < 1e-10);
        // A ~1 kg quadrotor hovers near 5000 rpm on 10 in propellers.
        let hover = p.mass * p.gravity / 4.0;
        assert!((loads.force.z + hover).abs() < 0.4, "{}", loads.force.z);
        assert!(loads.torque > 0.0);
        assert_eq!(loads.force.x, 0.0);
        assert_eq!(loads.moment, Vector3::zeros());
    }

    #[test]
    fn climbing_reduces_and_descending_increases_thrust() {
        let p = params();
        let hover = rotor_loads(&p, 1.0, &Vector3::zeros(), 520.0).force.z;
        let climbing = rotor_loads(&p, 1.0, &Vector3::new(0.0, 0.0, -2.0), 520.0)
            .force
            .z;
        let descending = rotor_loads(&p, 1.0, &Vector3::new(0.0, 0.0, 1.0), 520.0)
            .force
            .z;
        assert!(climbing > hover, "less upward thrust when climbing");
        assert!(descending < hover, "more upward thrust when descending");
    }

    #[test]
    fn edgewise_flow_gives_drag_and_an_advancing_blade_moment() {
        let p = params();
        let v = Vector3::new(5.0, 0.0, 0.0);
        let cw = rotor_loads(&p, 1.0, &v, 520.0);
        let ccw = rotor_loads(&p, -1.0, &v, 520.0);
        assert!(cw.force.x < 0.0, "H-force opposes the relative wind");
        assert!(cw.force.y.abs() < 1e-12);
        // Opposite rotation senses roll opposite ways, equally.
        assert!(cw.moment.x > 0.0);
        assert!((cw.moment.x + ccw.moment.x).abs() < 1e-12);
        // Rotating the relative wind rotates the in-plane loads with it.
        let side = rotor_loads(&p, 1.0, &Vector3::new(0.0, 5.0, 0.0), 520.0);
        assert!((side.force.y - cw.force.x).abs() < 1e-12);
        assert!((side.moment.y - cw.moment.x).abs() < 1e-12);
        assert!((side.force.z - cw.force.z).abs() < 1e-12);
    }

    #[test]
    fn inflow_iteration_converges_across_the_flight_envelope() {
        let p = params();
        for speed in [200.0, 520.0, 900.0] {
            for v in [
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(8.0, -3.0, 0.0),
                Vector3::new(2.0, 2.0, -3.0),
                Vector3::new(0.0, 0.0, 0.5),
            ] {
                let loads = rotor_loads(&p, 1.0, &v, speed);
                // Re-evaluate (44) with the returned inflow and thrust.
                let tip = speed * p.rotor.radius;
                let cz = loads.force.z / (p.air_density * PI * p.rotor.radius.powi(2) * tip * tip);
                let mu = v.x.hypot(v.y) / tip;
                let lambda_a = v.z / tip - loads.inflow;
                let residual = 2.0 * (mu * mu + lambda_a * lambda_a).sqrt() * loads.inflow + cz;
                assert!(residual.abs() < 1e-9, "speed {speed} v {v:?}: {residual}");
            }
        }
    }

    #[test]
    fn no_air_no_loads() {
        let mut p = params();
        p.air_density = 0.0;
        assert_eq!(
            rotor_loads(&p, 1.0, &Vector3::new(1.0, 2.0, 3.0), 500.0),
            RotorLoads::default()
        );
    }
}
