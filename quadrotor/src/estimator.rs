//! Attitude estimation of ch. 4.4 (Figure 26): the gyros integrated with a
//! unit-norm exponential step (eq 120), corrected slowly towards the
//! absolute but noisy attitude from the accelerometer and magnetometer
//! (eqs 112–119).
//!
//! The absolute attitude solves Wahba's problem for the two vector pairs
//! (gravity, magnetic field). The thesis uses QUEST [28], a fast
//! approximation of the optimal solution; here the optimal solution itself
//! is computed by the SVD method, which is cheap for 3 × 3.

use crate::sensors::magnetic_field_ned;
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Attitude (body-to-NED) that best maps the NED reference directions onto
/// the body measurements: `accelerometer` against up (the specific force of
/// a vehicle at rest points up) and `magnetometer` against `field_ned`.
/// `None` when a measurement vanishes.
pub fn absolute_attitude(
    accelerometer: &Vector3<f64>,
    magnetometer: &Vector3<f64>,
    field_ned: &Vector3<f64>,
) -> Option<UnitQuaternion<f64>> {
    let up = Vector3::new(0.0, 0.0, -1.0);
    let b1 = accelerometer.try_normalize(1e-9)?;
    let b2 = magnetometer.try_normalize(1e-9)?;
    let r2 = field_ned.try_normalize(1e-9)?;
    // Gravity is the better-known direction: it fixes the tilt, the
    // field mostly the heading.
    let b: Matrix3<f64> = b1 * up.transpose() * 0.7 + b2 * r2.transpose() * 0.3;
    let svd = b.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let d = (u.determinant() * v_t.determinant()).signum();
    // A maps NED vectors into the body; the attitude is its transpose.
    let a = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
    Some(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(a.transpose()),
    ))
}

/// The complementary filter of Figure 26.
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeEstimator {
    estimate: UnitQuaternion<f64>,
    /// K_e of eq (117) (1/s): the rate at which the estimate converges on
    /// the absolute attitude.
    gain: f64,
    field_ned: Vector3<f64>,
}

impl AttitudeEstimator {
    pub fn new(initial: UnitQuaternion<f64>, gain: f64) -> Self {
        Self {
            estimate: initial,
            gain,
            field_ned: magnetic_field_ned(),
        }
    }

    pub fn estimate(&self) -> UnitQuaternion<f64> {
        self.estimate
    }

    /// One sample period `dt`: eq (119) integrated by eq (120) with the
    /// body rate held over the period.
    pub fn update(
        &mut self,
        gyro: &Vector3<f64>,
        accelerometer: &Vector3<f64>,
        magnetometer: &Vector3<f64>,
        dt: f64,
    ) -> UnitQuaternion<f64> {
        let correction = match absolute_attitude(accelerometer, magnetometer, &self.field_ned) {
            Some(measured) => {
                // q̃ = q_QUEST ⊗ q̂* (112), resolved to the body (115): q̂* ⊗ q_QUEST.
                let mut error = (self.estimate.inverse() * measured).into_inner();
                if error.w < 0.0 {
                    error = -error;
                }
                // K_e·α·r_b ≈ 2·K_e·(q̃_1, q̃_2, q̃_3) in body axes (116, 117).
                error.imag() * (2.0 * self.gain)
            }
            None => Vector3::zeros(),
        };
        let rate = gyro + correction;
        self.estimate *= UnitQuaternion::from_scaled_axis(rate * dt);
        self.estimate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_attitude_is_exact_without_noise() {
        let truth = UnitQuaternion::from_euler_angles(0.3, -0.4, 2.2);
        let field = magnetic_field_ned();
        let accel = truth.inverse_transform_vector(&Vector3::new(0.0, 0.0, -9.81));
        let mag = truth.inverse_transform_vector(&field);
        let q = absolute_attitude(&accel, &mag, &field).unwrap();
        assert!(q.angle_to(&truth) < 1e-9, "{}", q.angle_to(&truth));
    }

    #[test]
    fn the_filter_removes_a_gyro_bias_drift() {
        // Level and still, gyro biased by 0.02 rad/s about x: integration
        // alone drifts 1 rad in 50 s, the corrected estimate stays within
        // bias / K_e.
        let truth = UnitQuaternion::identity();
        let field = magnetic_field_ned();
        let accel = Vector3::new(0.0, 0.0, -9.81);
        let bias = Vector3::new(0.02, 0.0, 0.0);
        let mut filter = AttitudeEstimator::new(truth, 0.5);
        for _ in 0..2500 {
            filter.update(&bias, &accel, &field, 0.02);
        }
        let error = filter.estimate().angle_to(&truth);
        assert!(error < 0.02 / 0.5 * 1.1, "{error}");
        assert!(error > 0.0);
    }

    #[test]
    fn the_filter_converges_from_a_wrong_start() {
        let truth = UnitQuaternion::from_euler_angles(0.1, 0.2, -1.0);
        let field = magnetic_field_ned();
        let accel = truth.inverse_transform_vector(&Vector3::new(0.0, 0.0, -9.81));
        let mag = truth.inverse_transform_vector(&field);
        let mut filter = AttitudeEstimator::new(UnitQuaternion::identity(), 0.5);
        let start = filter.estimate().angle_to(&truth);
        // Five time constants.
        for _ in 0..500 {
            filter.update(&Vector3::zeros(), &accel, &mag, 0.02);
        }
        let error = filter.estimate().angle_to(&truth);
        assert!(error < start * (-4.5_f64).exp(), "{start} → {error}");
    }
}
