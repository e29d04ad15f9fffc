//! The attitude error of ch. 4.5 in body coordinates, split into tilt and
//! yaw (eqs 122–134), and the pilot-referenced command of ch. 4.7 (eqs
//! 140–142).

use nalgebra::{Quaternion, Unit, UnitQuaternion, Vector2, Vector3};

/// Attitude error resolved to the body: q̃_b = q_H ⊗ q_V (eq 127).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiltYawError {
    /// Tilt amount α_H (rad), 0 ≤ α_H < π (eq 129).
    pub tilt: f64,
    /// Tilt axis (r_x, r_y) in the body x–y plane, unit (eqs 131–132);
    /// (1, 0) when there is no tilt.
    pub tilt_axis: Vector2<f64>,
    /// Yaw error ψ about body z (rad), −π ≤ ψ < π (eq 130).
    pub yaw: f64,
}

impl TiltYawError {
    /// α_H·r: what the tilt controller of eq (135) multiplies by K_PH.
    pub fn tilt_vector(&self) -> Vector2<f64> {
        self.tilt_axis * self.tilt
    }

    /// β_H, direction of the tilt axis in the body x–y plane (eq 133).
    pub fn tilt_axis_direction(&self) -> f64 {
        self.tilt_axis.y.atan2(self.tilt_axis.x)
    }

    /// γ_H, direction of the tilt (eq 134).
    pub fn tilt_direction(&self) -> f64 {
        self.tilt_axis.x.atan2(-self.tilt_axis.y)
    }
}

/// Error from `current` to `desired` (both body-to-NED), eqs (123)–(134).
/// The shorter of the two equivalent rotations is taken.
pub fn body_error(desired: &UnitQuaternion<f64>, current: &UnitQuaternion<f64>) -> TiltYawError {
    // q̃_b = q* ⊗ q̃ ⊗ q with q̃ = q_d ⊗ q* (123, 125, 126) is q* ⊗ q_d.
    let mut q = (current.inverse() * desired).into_inner();
    if q.w < 0.0 {
        q = -q;
    }
    let yaw = 2.0 * q.k.atan2(q.w);
    let (half_sin, half_cos) = (yaw / 2.0).sin_cos();
    let tilt_sin_half = Vector2::new(
        half_cos * q.i - half_sin * q.j,
        half_sin * q.i + half_cos * q.j,
    );
    let tilt = (1.0 - 2.0 * (q.i * q.i + q.j * q.j))
        .clamp(-1.0, 1.0)
        .acos();
    let norm = tilt_sin_half.norm();
    let tilt_axis = if norm > 1e-12 {
        tilt_sin_half / norm
    } else {
        Vector2::new(1.0, 0.0)
    };
    TiltYawError {
        tilt,
        tilt_axis,
        yaw: wrap(yaw),
    }
}

/// Attitude from tilt and yaw errors: the inverse of [`body_error`],
/// `current ⊗ q_H ⊗ q_V`.
pub fn apply_error(current: &UnitQuaternion<f64>, error: &TiltYawError) -> UnitQuaternion<f64> {
    let axis = Unit::new_normalize(Vector3::new(error.tilt_axis.x, error.tilt_axis.y, 0.0));
    let tilt = UnitQuaternion::from_axis_angle(&axis, error.tilt);
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), error.yaw);
    current * tilt * yaw
}

fn wrap(angle: f64) -> f64 {
    let wrapped =
        (angle + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if wrapped >= std::f64::consts::PI {
        wrapped - std::f64::consts::TAU
    } else {
        wrapped
    }
}

/// Tilt amount α and tilt direction γ of an attitude relative to NED: the
/// rotation about a horizontal axis that takes down to the body z axis; γ
/// is the azimuth (from north towards east) the thrust leans to.
pub fn tilt_of(attitude: &UnitQuaternion<f64>) -> (f64, f64) {
    let body_z = attitude.transform_vector(&Vector3::z());
    let tilt = body_z.z.clamp(-1.0, 1.0).acos();
    // The thrust, −z_b, leans towards −(z_b horizontal).
    let direction = (-body_z.y).atan2(-body_z.x);
    (tilt, direction)
}

/// The pilot-referenced command of ch. 4.7: the remote control board's tilt
/// (α_rem, γ_rem) relative to NED becomes the vehicle's desired tilt in the
/// same NED direction, θ = asin(K_s·α_rem) (eqs 140–142), whatever either
/// heading is; `yaw` is the heading to hold.
pub fn pilot_command(
    remote: &UnitQuaternion<f64>,
    sensitivity: f64,
    yaw: f64,
) -> UnitQuaternion<f64> {
    let (alpha, gamma) = tilt_of(remote);
    let theta = (sensitivity * alpha).clamp(-1.0, 1.0).asin();
    let axis = Vector3::new(gamma.sin(), -gamma.cos(), 0.0);
    let (s, c) = (theta / 2.0).sin_cos();
    let tilt =
        UnitQuaternion::from_quaternion(Quaternion::new(c, s * axis.x, s * axis.y, s * axis.z));
    tilt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn yaw_q(psi: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi)
    }

    #[test]
    fn pure_yaw_error_has_no_tilt() {
        let current = UnitQuaternion::from_euler_angles(0.2, -0.1, 0.5);
        let desired = current * yaw_q(0.7);
        let e = body_error(&desired, &current);
        assert!(e.tilt.abs() < 1e-7, "{}", e.tilt);
        assert!((e.yaw - 0.7).abs() < 1e-12);
    }

    #[test]
    fn a_tilt_error_reads_the_same_at_any_heading() {
        // The same tilt relative to the body, from vehicles at different
        // headings and attitudes: the parameterization does not change
        // (the point of Figure 40).
        let relative =
            UnitQuaternion::from_axis_angle(&Unit::new_normalize(Vector3::new(0.6, 0.8, 0.0)), 0.3);
        let reference = body_error(&relative, &UnitQuaternion::identity());
        for psi in [-2.5, -1.0, 0.0, 0.8, 3.0] {
            let current = yaw_q(psi) * UnitQuaternion::from_euler_angles(0.1, 0.05, 0.0);
            let e = body_error(&(current * relative), &current);
            assert!((e.tilt - 0.3).abs() < 1e-12);
            assert!((e.tilt_axis - Vector2::new(0.6, 0.8)).norm() < 1e-12);
            assert!(e.yaw.abs() < 1e-12);
            assert!((e.tilt_axis_direction() - reference.tilt_axis_direction()).abs() < 1e-12);
        }
    }

    #[test]
    fn decomposition_recovers_tilt_direction_and_yaw() {
        let current = UnitQuaternion::from_euler_angles(-0.3, 0.2, 2.0);
        for (tilt, beta, yaw) in [(0.4, 0.3, -1.0), (1.2, -2.0, 2.5), (0.05, 3.0, 0.0)] {
            let e = TiltYawError {
                tilt,
                tilt_axis: Vector2::new(f64::cos(beta), f64::sin(beta)),
                yaw,
            };
            let desired = apply_error(&current, &e);
            let back = body_error(&desired, &current);
            assert!((back.tilt - tilt).abs() < 1e-9, "{back:?}");
            assert!((back.tilt_axis_direction() - beta).abs() < 1e-9);
            assert!((back.yaw - yaw).abs() < 1e-9);
            // γ_H is β_H + 90°: the vehicle leans perpendicular to the axis.
            let gamma = back.tilt_direction();
            assert!((wrap(gamma - beta) - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        }
    }

    #[test]
    fn pilot_commands_lean_the_vehicle_where_the_remote_leans() {
        // The remote tilted 10° towards north-east, held at some heading.
        let towards = 45_f64.to_radians();
        let lean = UnitQuaternion::from_axis_angle(
            &Unit::new_normalize(Vector3::new(towards.sin(), -towards.cos(), 0.0)),
            10_f64.to_radians(),
        );
        for remote_heading in [0.0, 2.0] {
            let remote = lean * yaw_q(remote_heading);
            for vehicle_yaw in [-2.0, 0.0, 1.0, 3.0] {
                let q_d = pilot_command(&remote, 1.5, vehicle_yaw);
                let (tilt, direction) = tilt_of(&q_d);
                assert!((tilt - (1.5 * 10_f64.to_radians()).asin()).abs() < 1e-12);
                assert!((direction - towards).abs() < 1e-12, "{direction}");
                // And it holds the heading asked for.
                let heading = q_d.transform_vector(&Vector3::x());
                let off_heading = body_error(&q_d, &(lean_removed(&q_d) * yaw_q(vehicle_yaw)));
                assert!(off_heading.yaw.abs() < 1e-9, "{heading:?}");
            }
        }
    }

    fn lean_removed(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
        let body_z = q.transform_vector(&Vector3::z());
        UnitQuaternion::rotation_between(&Vector3::z(), &body_z)
            .unwrap_or_else(UnitQuaternion::identity)
    }
}
