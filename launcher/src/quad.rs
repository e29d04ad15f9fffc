//! `swarm quad`: one quadrotor flight of the thesis's ch. 5.9 set-up (the
//! `quadrotor` crate), written as `summary.json`, `recording.mcap` (3D pose
//! for Foxglove) and `report/` (Figures 43–50 style plots).
//!
//! A flight is a pure function of its [`QuadFlight`], so the same settings
//! and seed give the same files.

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use quadrotor::controller::Adaptation;
use quadrotor::flight::{FlightConfig, FlightSummary, Trajectory, fly};
use serde::{Deserialize, Serialize};
use std::path::Path;
use swarm_recording::quad::{QuadRecorder, QuadSample};
use swarm_report::ReportOptions;
use swarm_report::quad::{Line, LinePlot, write_line_plot};

/// A weight imbalance: `mass` kg at (`x`, `y`) m in body axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Imbalance {
    pub mass: f64,
    pub x: f64,
    pub y: f64,
}

/// What to fly. Also the scenario file's keys (TOML, all optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QuadFlight {
    /// `square` (10 m, twice in 160 s) or `hover` (at 5 m).
    pub trajectory: String,
    /// Flight time (s).
    pub duration: f64,
    /// Wind (m/s) towards north and east.
    pub wind: [f64; 2],
    pub imbalance: Option<Imbalance>,
    /// Fly the adaptive actors (ch. 5); false is the plain PD.
    pub adapt: bool,
    /// Sensor noise seed.
    pub seed: u64,
}

impl Default for QuadFlight {
    fn default() -> Self {
        Self {
            trajectory: "square".into(),
            duration: 160.0,
            wind: [0.0, 0.0],
            imbalance: None,
            adapt: true,
            seed: 1,
        }
    }
}

impl QuadFlight {
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("bad quad scenario {}", path.display()))
    }

    fn validate(&self) -> Result<Trajectory> {
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 3600.0) {
            bail!("duration {} s is not in (0, 3600]", self.duration);
        }
        if self.wind.iter().any(|w| !w.is_finite() || w.abs() > 30.0) {
            bail!("wind {:?} m/s: each part must be within ±30", self.wind);
        }
        if let Some(i) = self.imbalance
            && !(i.mass.is_finite()
                && (0.0..=1.0).contains(&i.mass)
                && i.x.abs() <= 0.5
                && i.y.abs() <= 0.5)
        {
            bail!("imbalance {i:?}: mass must be in [0, 1] kg, x and y within ±0.5 m");
        }
        match self.trajectory.as_str() {
            "square" => Ok(Trajectory::thesis_square()),
            "hover" => Ok(Trajectory::Hover {
                position: Vector3::new(0.0, 0.0, -5.0),
            }),
            other => bail!("unknown trajectory {other:?} (square or hover)"),
        }
    }

    fn config(&self, trajectory: Trajectory) -> FlightConfig {
        let mut config = FlightConfig::new(trajectory, self.duration);
        config.seed = self.seed;
        config.wind_ned = Vector3::new(self.wind[0], self.wind[1], 0.0);
        if let Some(i) = self.imbalance {
            config.plant = config.plant.with_imbalance(i.mass, i.x, i.y);
        }
        if self.adapt {
            config.adaptation = Some(Adaptation::default());
        }
        config
    }
}

/// Parses `N,E` (m/s).
pub fn parse_wind(text: &str) -> Result<[f64; 2], String> {
    match parse_numbers(text)?.as_slice() {
        [n, e] => Ok([*n, *e]),
        other => Err(format!(
            "expected NORTH,EAST in m/s (e.g. 5,5), got {} number(s)",
            other.len()
        )),
    }
}

/// Parses `KG,X,Y`.
pub fn parse_imbalance(text: &str) -> Result<Imbalance, String> {
    match parse_numbers(text)?.as_slice() {
        [mass, x, y] => Ok(Imbalance {
            mass: *mass,
            x: *x,
            y: *y,
        }),
        other => Err(format!(
            "expected KG,X,Y (e.g. 0.1,0.1,0.1), got {} number(s)",
            other.len()
        )),
    }
}

fn parse_numbers(text: &str) -> Result<Vec<f64>, String> {
    text.split(',')
        .map(|part| {
            part.trim()
                .parse::<f64>()
                .map_err(|_| format!("{part:?} is not a number"))
        })
        .collect()
}

/// The figures of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QuadSummary {
    pub flight: QuadFlight,
    /// Distance to the reference (m).
    pub rms_error: f64,
    pub max_error: f64,
    pub max_tilt_deg: f64,
    pub rms_attitude_estimate_error_deg: f64,
    pub stable: bool,
    /// Flown time (s): shorter than the duration when the flight was lost.
    pub flown: f64,
    pub neurons_added: usize,
    pub neurons_removed: usize,
}

/// Flies `flight` and writes its files into `out` (claimed as `swarm sim`
/// claims its --out: `scenario.toml` holds the flight's settings, and an
/// earlier run's outputs are replaced only with `force`).
pub fn run(flight: &QuadFlight, out: &Path, force: bool) -> Result<QuadSummary> {
    let trajectory = flight.validate()?;
    let config = flight.config(trajectory);
    crate::out::prepare(out, force, &toml::to_string(flight)?)?;
    let s = fly(&config).context("the flight's trim failed")?;
    let summary = QuadSummary {
        flight: flight.clone(),
        rms_error: s.rms_error,
        max_error: s.max_error,
        max_tilt_deg: s.max_tilt.to_degrees(),
        rms_attitude_estimate_error_deg: s.rms_estimation_error.to_degrees(),
        stable: s.stable,
        flown: s.flown,
        neurons_added: s.neurons_added,
        neurons_removed: s.neurons_removed,
    };
    let json = serde_json::to_string_pretty(&summary)?;
    swarm_common::results::write_atomically(&out.join("summary.json"), (json + "\n").as_bytes())
        .context("cannot write summary.json")?;
    record(
        &s,
        &trajectory,
        flight.duration,
        &out.join(swarm_recording::RECORDING_FILE),
    )?;
    plots(&s, &out.join("report"))?;
    Ok(summary)
}

/// Every 5th control period (10 Hz) is plenty for a viewer.
const RECORD_EVERY: usize = 5;

fn record(s: &FlightSummary, trajectory: &Trajectory, duration: f64, path: &Path) -> Result<()> {
    let reference: Vec<[f64; 3]> = (0..=(duration.min(160.0) * 2.0) as usize)
        .map(|i| trajectory.reference(i as f64 * 0.5).position.into())
        .collect();
    let arm = quadrotor::params::Params::f450_class().rotor_positions[0].norm();
    let mut recorder = QuadRecorder::create(path, &reference, arm)?;
    for sample in s.samples.iter().step_by(RECORD_EVERY) {
        let q = sample.state.attitude.quaternion();
        recorder.record(&QuadSample {
            time: sample.time,
            position_ned: sample.state.position.into(),
            attitude_wxyz: [q.w, q.i, q.j, q.k],
            reference_ned: sample.reference.position.into(),
        })?;
    }
    recorder.finish()?;
    Ok(())
}

/// The plots `plots` may write, each as PNG and SVG.
const PLOTS: [&str; 4] = ["trajectory", "pitch", "attitude-actor", "translation-actor"];

fn plots(s: &FlightSummary, dir: &Path) -> Result<()> {
    // A flight without actors writes no actor plots: an earlier flight's
    // (replaced with --force) must not stay behind as if flown now.
    for name in PLOTS {
        for ext in ["png", "svg"] {
            match std::fs::remove_file(dir.join(format!("{name}.{ext}"))) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(e).with_context(|| format!("cannot replace {name}.{ext}"));
                }
                _ => {}
            }
        }
    }
    let options = ReportOptions::default();
    let line = |label: &str, points: Vec<(f64, f64)>, reference: bool| Line {
        label: label.into(),
        points,
        reference,
    };
    let flown = s
        .samples
        .iter()
        .map(|x| (x.state.position.y, x.state.position.x))
        .collect();
    let reference = s
        .samples
        .iter()
        .map(|x| (x.reference.position.y, x.reference.position.x))
        .collect();
    write_line_plot(
        dir,
        "trajectory",
        &LinePlot {
            title: "Trajectory (Figures 43-45, 48)".into(),
            x_label: "east (m)".into(),
            y_label: "north (m)".into(),
            lines: vec![
                line("flown", flown, false),
                line("reference", reference, true),
            ],
            equal_aspect: true,
        },
        &options,
    )?;
    let pitch = s
        .samples
        .iter()
        .map(|x| (x.time, x.state.attitude.euler_angles().1.to_degrees()))
        .collect();
    write_line_plot(
        dir,
        "pitch",
        &LinePlot {
            title: "Pitch angle (Figure 46)".into(),
            x_label: "time (s)".into(),
            y_label: "pitch (deg)".into(),
            lines: vec![line("pitch", pitch, false)],
            equal_aspect: false,
        },
        &options,
    )?;
    let a = &s.actors;
    if !a.attitude.is_empty() {
        write_line_plot(
            dir,
            "attitude-actor",
            &LinePlot {
                title: "Attitude actor: learned augmentation (Figure 47)".into(),
                x_label: "tilt error about body x (rad)".into(),
                y_label: "body x angular acceleration (rad/s²)".into(),
                lines: vec![line("learned", a.attitude.clone(), false)],
                equal_aspect: false,
            },
            &options,
        )?;
    }
    if !a.north.is_empty() {
        write_line_plot(
            dir,
            "translation-actor",
            &LinePlot {
                title: "Translation actor: learned augmentation (Figures 49-50)".into(),
                x_label: "velocity (m/s)".into(),
                y_label: "acceleration (m/s²)".into(),
                lines: vec![
                    line("north over north velocity", a.north.clone(), false),
                    line("east over east velocity", a.east.clone(), false),
                ],
                equal_aspect: false,
            },
            &options,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wind_and_imbalance_need_all_their_parts() {
        assert_eq!(parse_wind("5, -2.5"), Ok([5.0, -2.5]));
        assert!(parse_wind("5").unwrap_err().contains("NORTH,EAST"));
        assert!(parse_wind("5,x").unwrap_err().contains("not a number"));
        assert_eq!(parse_imbalance("0.1,0.1,0.1").map(|i| i.mass), Ok(0.1));
        assert!(parse_imbalance("0.1,0.1").unwrap_err().contains("KG,X,Y"));
    }

    #[test]
    fn out_of_range_settings_are_refused() {
        let bad = |f: QuadFlight| f.validate().unwrap_err().to_string();
        let base = QuadFlight::default();
        assert!(
            bad(QuadFlight {
                duration: -1.0,
                ..base.clone()
            })
            .contains("duration")
        );
        assert!(
            bad(QuadFlight {
                wind: [f64::NAN, 0.0],
                ..base.clone()
            })
            .contains("wind")
        );
        assert!(
            bad(QuadFlight {
                trajectory: "circle".into(),
                ..base.clone()
            })
            .contains("circle")
        );
        assert!(
            bad(QuadFlight {
                imbalance: Some(Imbalance {
                    mass: 2.0,
                    x: 0.0,
                    y: 0.0
                }),
                ..base
            })
            .contains("imbalance")
        );
    }

    #[test]
    fn a_scenario_file_rejects_unknown_keys() {
        let flight: QuadFlight = toml::from_str("duration = 4.0\nwind = [3.0, 1.0]").unwrap();
        assert_eq!((flight.duration, flight.wind), (4.0, [3.0, 1.0]));
        assert!(toml::from_str::<QuadFlight>("speed = 3").is_err());
    }
}
