//! The built-in scenarios: the thesis experiment and the `--agents N` grid.

use super::ScenarioError;
use super::{Arena, Leader, RobotSpec, Scenario, THESIS_FIG56_NAME, THESIS_FIG56_TOML};
use crate::AgentId;
use crate::camera::CameraConfig;
use crate::robot_type::RobotKind;
use std::path::Path;

impl Scenario {
    /// The built-in default scenario (thesis Figures 56–59).
    pub fn thesis_fig56() -> Scenario {
        Scenario::from_toml_str(THESIS_FIG56_TOML, Path::new(THESIS_FIG56_NAME))
            .expect("the built-in scenario is valid")
    }

    /// `n` honest robots with ids 1..=n on a grid in an arena sized to fit,
    /// robot 1 the leader with a goal across the arena.
    pub fn grid(n: usize, seed: u64) -> Result<Scenario, ScenarioError> {
        let spacing = 0.45;
        let margin = 0.4;
        let cols = (n as f64).sqrt().ceil().max(1.0) as usize;
        let rows = n.div_ceil(cols.max(1)).max(1);
        let block_w = (cols - 1) as f64 * spacing;
        let block_h = (rows - 1) as f64 * spacing;
        // Room beyond the block for the leader's goal.
        let width = 2.0 * margin + block_w + 1.5;
        let height = 2.0 * margin + block_h + 1.0;
        let robots = (0..n)
            .map(|i| RobotSpec {
                id: i as AgentId + 1,
                kind: RobotKind::ALL[i % 3],
                start: [
                    margin + (i % cols) as f64 * spacing,
                    margin + (i / cols) as f64 * spacing,
                    std::f64::consts::FRAC_PI_4,
                ],
            })
            .collect();
        let mut camera = CameraConfig::default();
        camera.height = camera
            .height
            .max(camera_height_to_fit(&camera, width, height));
        let scenario = Scenario {
            name: format!("grid-{n}"),
            seed,
            arena: Arena { width, height },
            leader: Leader {
                id: Some(1),
                waypoints: vec![[width - margin, height - margin]],
            },
            robots,
            camera,
            ..Scenario::default()
        };
        scenario.validate(Path::new("--agents"), None)?;
        Ok(scenario)
    }
}

/// The camera height at which the whole arena is in view with a 5 % margin.
pub fn camera_height_to_fit(camera: &CameraConfig, width: f64, height: f64) -> f64 {
    let half_w = f64::from(camera.width_px) / 2.0 / camera.focal_px;
    let half_h = f64::from(camera.height_px) / 2.0 / camera.focal_px;
    camera.led_height + 1.05 * (width / 2.0 / half_w).max(height / 2.0 / half_h)
}
