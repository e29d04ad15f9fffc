//! Physical parameters of the simulated quadrotor.
//!
//! The thesis gives the structure of the model (ch. 3.2) but not the numbers
//! of its vehicle, so [`Params::f450_class`] describes a documented ~1 kg
//! "F450-class" quadrotor: 450 mm frame, 920 KV motors, 10 × 4.5 in
//! two-blade propellers on a 3S battery. Where each number comes from is
//! written next to it and in `quadrotor/README.md`.

use nalgebra::{Matrix3, Vector3};

/// Rotor geometry and blade-element coefficients (eqs 30–49).
#[derive(Debug, Clone, PartialEq)]
pub struct RotorParams {
    /// Rotor radius R (m).
    pub radius: f64,
    /// Number of blades b.
    pub blades: f64,
    /// Mean blade chord c (m).
    pub chord: f64,
    /// Linear lift-curve slope a0 (1/rad).
    pub lift_slope: f64,
    /// Blade pitch at the hub θ0 (rad), of the linear twist θ(r) = θ0 + θT·r/R.
    pub pitch_root: f64,
    /// Blade twist θT (rad) from hub to tip.
    pub twist: f64,
    /// Profile drag polar C_D = δ0 + δ1·C̄_L + δ2·C̄_L² (eq 33).
    pub drag_polar: [f64; 3],
    /// Spin-axis inertia of one rotor with the motor bell, b·I_flap (kg m²).
    pub inertia: f64,
}

/// Brushless motor as a DC machine (eq 25).
#[derive(Debug, Clone, PartialEq)]
pub struct MotorParams {
    /// Torque constant K_T (N m / A).
    pub torque_constant: f64,
    /// Speed constant K_V ((rad/s) / V).
    pub speed_constant: f64,
    /// Winding resistance R_mot (Ω).
    pub resistance: f64,
    /// Highest voltage the speed controller can apply (V): the battery.
    pub max_voltage: f64,
}

/// Everything the model needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Total mass m (kg).
    pub mass: f64,
    /// Body inertia tensor I_nb without the rotors' spin (kg m²).
    pub inertia: Matrix3<f64>,
    /// Rotor hub positions relative to the centre of mass, body axes (m):
    /// 1 front, 2 left, 3 back, 4 right, the layout eq (108) implies.
    pub rotor_positions: [Vector3<f64>; 4],
    pub rotor: RotorParams,
    pub motor: MotorParams,
    /// Air density ρ (kg/m³).
    pub air_density: f64,
    /// Gravitational acceleration g (m/s²).
    pub gravity: f64,
    /// Fuselage parasitic drag area C_D·A (m²), the F_FUSE of eq (23).
    pub fuselage_drag_area: f64,
}

/// Rotation sense of rotor `i` (0-based) about body +z (down): rotors 1 and
/// 3 (odd in the thesis's 1-based numbering) turn clockwise seen from above,
/// which is positive about +z in NED.
pub const SPIN: [f64; 4] = [1.0, -1.0, 1.0, -1.0];

impl Params {
    /// A ~1 kg quadrotor built from common hobby parts.
    pub fn f450_class() -> Self {
        // DJI F450 frame: 450 mm between diagonal motors, so 0.225 m arms.
        let arm = 0.225;
        // Lumped masses: four motors with speed controllers and propellers of
        // 70 g at the arm tips, and a 0.72 kg centre box (frame plate, 3S
        // 2200 mAh battery, autopilot) as a 0.12 × 0.12 × 0.06 m cuboid.
        let tip_mass = 0.07;
        let centre_mass = 0.72;
        let (a, b, h) = (0.12_f64, 0.12_f64, 0.06_f64);
        let i_box_xx = centre_mass * (b * b + h * h) / 12.0;
        let i_box_zz = centre_mass * (a * a + b * b) / 12.0;
        // Two tips lie on each horizontal axis: I_xx gets the two on y.
        let i_tips_xx = 2.0 * tip_mass * arm * arm;
        let i_tips_zz = 4.0 * tip_mass * arm * arm;
        let inertia = Matrix3::from_diagonal(&Vector3::new(
            i_box_xx + i_tips_xx,
            i_box_xx + i_tips_xx,
            i_box_zz + i_tips_zz,
        ));
        Self {
            mass: centre_mass + 4.0 * tip_mass,
            inertia,
            rotor_positions: [
                Vector3::new(arm, 0.0, 0.0),
                Vector3::new(0.0, -arm, 0.0),
                Vector3::new(-arm, 0.0, 0.0),
                Vector3::new(0.0, arm, 0.0),
            ],
            rotor: RotorParams {
                // 10 × 4.5 in propeller: R = 5 in.
                radius: 0.127,
                blades: 2.0,
                // Mean chord of a 10 in slow-flyer blade, about 22 mm.
                chord: 0.022,
                // Thin-airfoil 2π reduced for low Reynolds number.
                lift_slope: 5.7,
                // Linear fit of a constant 4.5 in (0.1143 m) geometric
                // pitch, θ(r) = atan(p / 2πr), between r = R/2 and R:
                // 16.0° there and 8.2° at the tip.
                pitch_root: 23.8_f64.to_radians(),
                twist: -15.6_f64.to_radians(),
                // Low-Reynolds-number profile drag, C_D ≈ 0.03 at hover.
                drag_polar: [0.02, 0.0, 0.03],
                // 12 g propeller as a 0.254 m rod, m L²/12 = 6.5e-5, plus
                // the motor bell's 1e-5.
                inertia: 7.5e-5,
            },
            motor: MotorParams {
                // 920 KV (rpm per volt) motor of the 2212 class:
                // K_V = 920 · 2π/60 rad/s per V, and K_T = 1/K_V in SI.
                speed_constant: 920.0 * std::f64::consts::TAU / 60.0,
                torque_constant: 60.0 / (920.0 * std::f64::consts::TAU),
                // Phase resistance of a 2212/920 KV motor with its ESC.
                resistance: 0.12,
                // 3S lithium-polymer pack, nominal.
                max_voltage: 11.1,
            },
            air_density: 1.225,
            gravity: 9.81,
            // Centre box frontal area 0.12 × 0.06 m with C_D ≈ 1, plus arms.
            fuselage_drag_area: 0.01,
        }
    }

    /// The same vehicle carrying an extra point mass `mass` (kg) at body
    /// (`x`, `y`, 0) m from the original centre of mass: the weight
    /// imbalance of ch. 5.9. Mass, inertia and the rotor positions relative
    /// to the new centre of mass change; the controller is not told.
    pub fn with_imbalance(&self, mass: f64, x: f64, y: f64) -> Self {
        let point = Vector3::new(x, y, 0.0);
        let total = self.mass + mass;
        let shift = point * (mass / total);
        let about = |m: f64, r: &Vector3<f64>| {
            (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * m
        };
        // Parallel axis theorem: add the point about the old centre, then
        // move the whole to the new one.
        let inertia = self.inertia + about(mass, &point) - about(total, &shift);
        let mut params = self.clone();
        params.mass = total;
        params.inertia = inertia;
        for r in &mut params.rotor_positions {
            *r -= shift;
        }
        params
    }

    /// Inverse of the body inertia tensor.
    pub fn inertia_inverse(&self) -> Matrix3<f64> {
        self.inertia
            .try_inverse()
            .expect("inertia tensor is positive definite")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_imbalance_moves_the_centre_of_mass_towards_it() {
        let base = Params::f450_class();
        let heavy = base.with_imbalance(0.2, 0.1, -0.05);
        assert!((heavy.mass - 1.2).abs() < 1e-12);
        // Rotors now sit further from the loaded side's opposite.
        let shift = Vector3::new(0.1, -0.05, 0.0) * (0.2 / 1.2);
        assert!((heavy.rotor_positions[0] - (base.rotor_positions[0] - shift)).norm() < 1e-12);
        // Mass-weighted rotor positions: the rotors' centre is now off the
        // centre of mass by −shift.
        let centre: Vector3<f64> = heavy.rotor_positions.iter().sum::<Vector3<f64>>() / 4.0;
        assert!((centre + shift).norm() < 1e-12);
        // Inertia grows about z by m·r² relative to the new centre, plus
        // the old body's shift.
        let r = Vector3::new(0.1, -0.05, 0.0) - shift;
        let expected_zz =
            base.inertia[(2, 2)] + 0.2 * r.norm_squared() + base.mass * shift.norm_squared();
        assert!((heavy.inertia[(2, 2)] - expected_zz).abs() < 1e-12);
        assert!(heavy.inertia[(0, 1)] != 0.0, "products of inertia appear");
    }
}
