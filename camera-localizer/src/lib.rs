//! The camera localizer's algorithm (3.4–3.5: "a video camera is used for
//! absolute localization"): from one overhead frame with one robot's LED lit
//! to that robot's position fix. Pure: no IPC, no clock; the process loop
//! hands it each frame (a zero-copy loan) and publishes the result.
//!
//! [`detect`] finds the spots in pixel coordinates (local maxima, local
//! background, sub-pixel centroids); [`Localizer::locate`] undistorts and
//! back-projects them to the LED plane with the same pinhole model the
//! renderer projects with ([`swarm_common::camera`]), so the two agree by
//! construction.
//!
//! The localizer does not pick the LED: a reflection can be brighter than
//! it, and telling the two apart needs the robot's predicted position, which
//! only its agent has. So it reports up to [`FIX_CANDIDATES`] spots, brightest
//! first, and the agent fuses the one its EKF predicts (data association,
//! `agent::node`).

pub mod detect;

use swarm_common::camera::Camera;
use swarm_common::{FIX_CANDIDATES, Fix, FixCandidate, FrameHeader};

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

    /// The fix for the robot whose LED was lit in this frame: every spot
    /// whose background-subtracted peak (its quality) reaches
    /// `quality_threshold`, up to [`FIX_CANDIDATES`] by falling quality, each
    /// as its background-subtracted sub-pixel centroid undistorted and
    /// back-projected to the plane at `led_height`.
    ///
    /// `None` when no spot reaches the threshold (the LED is out of view or
    /// hidden and nothing else is lit), or when the frame does not fit this
    /// camera (its header's size differs from the camera's, or `pixels` is
    /// shorter than the header says): such a frame cannot be back-projected.
    pub fn locate(&self, header: &FrameHeader, pixels: &[u8]) -> Option<Fix> {
        let c = &self.camera.config;
        if (header.width, header.height) != (c.width_px, c.height_px) {
            return None;
        }
        // The contrast is at most the peak (the background is ≥ 0), so dimmer
        // peaks cannot pass the threshold.
        let min_peak = c.quality_threshold.clamp(0.0, 255.0).ceil() as u8;
        let mut spots = [detect::Spot::default(); FIX_CANDIDATES];
        let n = detect::find_spots(
            pixels,
            header.width as usize,
            header.height as usize,
            self.window,
            min_peak,
            &mut spots,
        );
        let mut candidates = [FixCandidate::default(); FIX_CANDIDATES];
        let mut len = 0;
        for spot in spots[..n]
            .iter()
            .filter(|s| s.contrast() >= c.quality_threshold)
        {
            let (x, y) = self.camera.back_project(spot.u, spot.v, c.led_height);
            candidates[len] = FixCandidate {
                x,
                y,
                quality: spot.contrast(),
            };
            len += 1;
        }
        candidates[..len].sort_by(|a, b| b.quality.total_cmp(&a.quality));
        Fix::new(header.tick, header.lit_robot, &candidates[..len])
    }
}
