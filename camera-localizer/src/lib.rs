//! The camera localizer's algorithm (3.4–3.5: "a video camera is used for
//! absolute localization"): from one overhead frame with one robot's LED lit
//! to that robot's position fix. Pure: no IPC, no clock; the process loop
//! hands it each frame (a zero-copy loan) and publishes the result.
//!
//! [`detect`] finds the spot in pixel coordinates (brightest pixel, local
//! background, sub-pixel centroid); [`Localizer::locate`] undistorts and
//! back-projects it to the LED plane with the same pinhole model the renderer
//! projects with ([`swarm_common::camera`]), so the two agree by construction.
//!
//! The localizer trusts the brightest spot. A reflection brighter than the LED
//! therefore gives a fix at the reflection, with a good quality: telling the
//! two apart needs the robot's predicted position, which only its agent has,
//! so the agent's EKF innovation gate is what rejects such fixes.

pub mod detect;

use swarm_common::camera::Camera;
use swarm_common::{Fix, FrameHeader};

/// Turns frames into fixes for one camera.
#[derive(Clone, Debug)]
pub struct Localizer {
    camera: Camera,
    /// Half-width of the centroid window (pixels): ±3σ of the LED's spot.
    window: usize,
}

impl Localizer {
    pub fn new(camera: Camera) -> Self {
        // ±3σ holds 99.7 % of the spot per axis; wider only adds noise.
        let window = (3.0 * camera.config.led_sigma_px).ceil().max(1.0) as usize;
        Self { camera, window }
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The fix for the robot whose LED was lit in this frame: the brightest
    /// spot's background-subtracted sub-pixel centroid, undistorted and
    /// back-projected to the plane at `led_height`, with the spot's
    /// background-subtracted peak as quality.
    ///
    /// `None` when the spot's quality is below `quality_threshold` (the LED is
    /// out of view or hidden), or when the frame does not fit this camera (its
    /// header's size differs from the camera's, or `pixels` is shorter than
    /// the header says): such a frame cannot be back-projected.
    pub fn locate(&self, header: &FrameHeader, pixels: &[u8]) -> Option<Fix> {
        let c = &self.camera.config;
        if (header.width, header.height) != (c.width_px, c.height_px) {
            return None;
        }
        let spot = detect::find_spot(
            pixels,
            header.width as usize,
            header.height as usize,
            self.window,
        )?;
        let quality = spot.contrast();
        if quality < c.quality_threshold {
            return None;
        }
        let (x, y) = self.camera.back_project(spot.u, spot.v, c.led_height);
        Some(Fix {
            tick: header.tick,
            robot: header.lit_robot,
            x,
            y,
            quality,
        })
    }
}
