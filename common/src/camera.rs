//! Pinhole model of the overhead camera (3.4: "a video camera is used for
//! absolute localization"), shared by the renderer in `world` and the
//! back-projection in `camera-localizer` so both agree by construction.
//!
//! The camera sits at `(center_x, center_y, height)` looking straight down.
//! Image column `u` grows with world `x`, image row `v` grows with world −y
//! (rows run downwards). Lens distortion is radial, on normalised image
//! coordinates: `r_d = r · (1 + k1 r² + k2 r⁴)`.

use serde::{Deserialize, Serialize};

/// Camera geometry and rendering parameters (the `[camera]` scenario table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Image width in pixels.
    pub width_px: u32,
    /// Image height in pixels.
    pub height_px: u32,
    /// Focal length in pixels.
    pub focal_px: f64,
    /// Camera height above the floor (m).
    pub height: f64,
    /// World point under the optical axis (m); defaults to the arena centre
    /// when not given.
    pub center: Option<[f64; 2]>,
    /// Height of the LEDs above the floor: the plane fixes are back-projected to (m).
    pub led_height: f64,
    /// Radial distortion coefficients.
    pub k1: f64,
    pub k2: f64,
    /// Mean grey level of the dark background.
    pub background_mean: f64,
    /// Standard deviation of the background's per-pixel noise (grey levels).
    pub background_noise: f64,
    /// Peak brightness the LED adds above the background (grey levels).
    pub led_peak: f64,
    /// Standard deviation of the LED's Gaussian spot (pixels).
    pub led_sigma_px: f64,
    /// Number of bright distractor spots (reflections) drawn per frame.
    pub distractors: u32,
    /// Peak of a distractor (grey levels above background).
    pub distractor_peak: f64,
    /// Minimum background-subtracted peak for a detection to count as a fix.
    pub quality_threshold: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width_px: 640,
            height_px: 480,
            focal_px: 560.0,
            height: 3.0,
            center: None,
            led_height: 0.08,
            k1: -0.02,
            k2: 0.0,
            background_mean: 12.0,
            background_noise: 3.0,
            led_peak: 220.0,
            led_sigma_px: 1.6,
            distractors: 0,
            distractor_peak: 200.0,
            quality_threshold: 60.0,
        }
    }
}

/// The resolved camera: a [`CameraConfig`] with its optical centre fixed.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub config: CameraConfig,
    pub center: [f64; 2],
}

impl Camera {
    pub fn new(config: CameraConfig, arena_center: [f64; 2]) -> Self {
        let center = config.center.unwrap_or(arena_center);
        Self { config, center }
    }

    fn principal_point(&self) -> (f64, f64) {
        (
            f64::from(self.config.width_px) / 2.0,
            f64::from(self.config.height_px) / 2.0,
        )
    }

    fn depth(&self, z: f64) -> f64 {
        self.config.height - z
    }

    /// Projects a world point at height `z` to pixel coordinates (distorted).
    pub fn project(&self, x: f64, y: f64, z: f64) -> (f64, f64) {
        let depth = self.depth(z);
        let xn = (x - self.center[0]) / depth;
        let yn = -(y - self.center[1]) / depth;
        let (xd, yd) = self.distort(xn, yn);
        let (cu, cv) = self.principal_point();
        (
            cu + self.config.focal_px * xd,
            cv + self.config.focal_px * yd,
        )
    }

    /// Back-projects a (distorted) pixel to the horizontal plane at height `z`.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> (f64, f64) {
        let (cu, cv) = self.principal_point();
        let xd = (u - cu) / self.config.focal_px;
        let yd = (v - cv) / self.config.focal_px;
        let (xn, yn) = self.undistort(xd, yd);
        let depth = self.depth(z);
        (self.center[0] + xn * depth, self.center[1] - yn * depth)
    }

    /// Whether a pixel position lies inside the image.
    pub fn in_image(&self, u: f64, v: f64) -> bool {
        u >= 0.0
            && v >= 0.0
            && u < f64::from(self.config.width_px)
            && v < f64::from(self.config.height_px)
    }

    fn distort(&self, xn: f64, yn: f64) -> (f64, f64) {
        let r2 = xn * xn + yn * yn;
        let s = 1.0 + self.config.k1 * r2 + self.config.k2 * r2 * r2;
        (xn * s, yn * s)
    }

    /// Inverts [`Self::distort`] by fixed-point iteration; converges for the
    /// mild distortion of a real lens (|k1 r²| well below 1).
    fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut xn, mut yn) = (xd, yd);
        for _ in 0..20 {
            let r2 = xn * xn + yn * yn;
            let s = 1.0 + self.config.k1 * r2 + self.config.k2 * r2 * r2;
            xn = xd / s;
            yn = yd / s;
        }
        (xn, yn)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn optical_axis_maps_to_principal_point() {
        let cam = Camera::new(CameraConfig::default(), [1.5, 1.0]);
        let (u, v) = cam.project(1.5, 1.0, 0.08);
        assert!((u - 320.0).abs() < 1e-12 && (v - 240.0).abs() < 1e-12);
    }

    #[test]
    fn image_axes_follow_world_axes() {
        let cam = Camera::new(
            CameraConfig {
                k1: 0.0,
                ..Default::default()
            },
            [0.0, 0.0],
        );
        // 0.292 m right of the axis at depth 2.92 m: normalised 0.1, 56 px.
        let (u, v) = cam.project(0.292, 0.0, 0.08);
        assert!((u - 376.0).abs() < 1e-9, "u = {u}");
        assert!((v - 240.0).abs() < 1e-9);
        let (_, v_up) = cam.project(0.0, 0.292, 0.08);
        assert!(
            (v_up - 184.0).abs() < 1e-9,
            "world +y is image up, v = {v_up}"
        );
    }

    #[test]
    fn back_projection_inverts_projection_with_distortion() {
        let cam = Camera::new(
            CameraConfig {
                k1: -0.05,
                k2: 0.01,
                ..Default::default()
            },
            [1.5, 1.1],
        );
        for &(x, y) in &[(0.1, 0.1), (2.9, 2.1), (1.5, 1.1), (0.4, 1.9)] {
            let (u, v) = cam.project(x, y, 0.08);
            let (bx, by) = cam.back_project(u, v, 0.08);
            assert!(
                (bx - x).abs() < 1e-9 && (by - y).abs() < 1e-9,
                "({x},{y}) -> ({bx},{by})"
            );
        }
    }
}
