//! Plots of a recorded run, as PNG and SVG: `write_report` turns a run's
//! [`RunInfo`] and its [`TickSnapshot`]s into one figure per quantity.
//!
//! Figures (each written as `NAME.png` and `NAME.svg`):
//!
//! - `trajectories`: every robot's true path in the arena (equal aspect, m),
//!   start ○, end ■, misbehaving robots thick red (thesis Figures 56–58);
//! - `trust-in-misbehaving`: each honest robot's trust in each misbehaving
//!   one over time (thesis Figure 59). Skipped when no robot misbehaves: a
//!   figure with nothing to show would only be mistaken for a broken one;
//! - `trust-honest`: min, mean and max trust over ordered honest pairs,
//!   its title counting the pairs whose trust went below 0 at some time
//!   (skipped with fewer than two honest robots);
//! - `min-distance`: closest centre distance over any pair, honest pairs and
//!   honest–misbehaving pairs, against the contact distance 2·r_robot
//!   (skipped with fewer than two robots);
//! - `links`: total in-links (requests, Σ asked) and out-links (states,
//!   Σ sent_to) over the live agents per tick;
//! - `ekf-error`: each honest robot's EKF position error (mm, log scale; exact
//!   zeros, e.g. at the known start, cannot be drawn on it and are left out).
//!
//! Time plots show gaps where an agent was dead or unreported, and mark
//! kills, restarts and other events (grey) and misbehaviour onsets (red).
//!
//! Text is drawn with DejaVu Sans, shipped in `fonts/` and embedded, so
//! rendering never depends on the fonts of the machine.

mod figures;
pub mod quad;
mod series;
#[cfg(test)]
mod tests;

use figures::Figure;
use plotters::prelude::*;
use series::RunSeries;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use swarm_common::snapshot::{RunInfo, TickSnapshot};

/// How the figures are rendered.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReportOptions {
    /// Size of every figure in pixels (PNG) and user units (SVG). Fonts and
    /// line widths scale with the height.
    pub width: u32,
    pub height: u32,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self {
            width: 1200,
            height: 800,
        }
    }
}

impl ReportOptions {
    /// Below this the text no longer fits; above it a figure is mostly memory.
    pub const MIN_SIZE: (u32, u32) = (320, 240);
    pub const MAX_SIZE: (u32, u32) = (8192, 8192);
}

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("no ticks to plot: the recording holds no tick snapshots")]
    NoTicks,
    #[error("tick {tick} has {found} robot states, but the scenario has {expected} robots")]
    RobotCountMismatch {
        tick: u64,
        expected: usize,
        found: usize,
    },
    #[error(
        "figure size {width}×{height} is outside {}×{} … {}×{}",
        ReportOptions::MIN_SIZE.0, ReportOptions::MIN_SIZE.1,
        ReportOptions::MAX_SIZE.0, ReportOptions::MAX_SIZE.1
    )]
    InvalidSize { width: u32, height: u32 },
    #[error("cannot create report directory {}: {source}", path.display())]
    CreateDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot render {}: {message}", path.display())]
    Render { path: PathBuf, message: String },
    #[error("cannot write {}: {source}", path.display())]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the embedded font could not be loaded")]
    Font,
}

/// Creates `dir` and writes every figure into it as NAME.png and NAME.svg;
/// returns the paths written, PNG before SVG, in the order of the module
/// documentation.
pub fn write_report(
    dir: &Path,
    info: &RunInfo,
    ticks: &[TickSnapshot],
    options: &ReportOptions,
) -> Result<Vec<PathBuf>, ReportError> {
    let (width, height) = (options.width, options.height);
    let (min, max) = (ReportOptions::MIN_SIZE, ReportOptions::MAX_SIZE);
    if !(min.0..=max.0).contains(&width) || !(min.1..=max.1).contains(&height) {
        return Err(ReportError::InvalidSize { width, height });
    }
    register_font()?;
    let series = RunSeries::new(info, ticks)?;
    std::fs::create_dir_all(dir).map_err(|source| ReportError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    for figure in Figure::ALL {
        if figure.applies_to(&series) {
            let run_figure = RunFigure {
                figure,
                series: &series,
                options,
            };
            written.extend(render(dir, figure.name(), &run_figure, options)?);
        }
    }
    Ok(written)
}

/// A figure of a sweep: one or more series of (x, mean, min, max) over the
/// runs at each x.
#[derive(Clone, Debug, PartialEq)]
pub struct SpreadPlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Names of the x positions 0, 1, … when the axis is not numeric.
    pub x_labels: Option<Vec<String>>,
    pub series: Vec<SpreadSeries>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct SpreadSeries {
    pub label: String,
    /// In increasing x.
    pub points: Vec<SpreadPoint>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpreadPoint {
    pub x: f64,
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

/// Writes `plot` as `dir/NAME.png` and `dir/NAME.svg` (the directory is
/// created); returns the two paths.
pub fn write_spread_plot(
    dir: &Path,
    name: &str,
    plot: &SpreadPlot,
    options: &ReportOptions,
) -> Result<[PathBuf; 2], ReportError> {
    write_figure(dir, name, &SweepFigure { plot, options }, options)
}

/// Draws `figure` into `dir/NAME.png` and `dir/NAME.svg`, creating `dir`.
fn write_figure(
    dir: &Path,
    name: &str,
    figure: &impl Draw,
    options: &ReportOptions,
) -> Result<[PathBuf; 2], ReportError> {
    register_font()?;
    std::fs::create_dir_all(dir).map_err(|source| ReportError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })?;
    render(dir, name, figure, options)
}

/// Something drawn the same way on the bitmap and the SVG backend.
trait Draw {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

struct RunFigure<'a> {
    figure: Figure,
    series: &'a RunSeries,
    options: &'a ReportOptions,
}

impl Draw for RunFigure<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        self.figure.draw(root, self.series, self.options)
    }
}

struct SweepFigure<'a> {
    plot: &'a SpreadPlot,
    options: &'a ReportOptions,
}

impl Draw for SweepFigure<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        figures::spread(root, self.plot, self.options)
    }
}

/// The font family name the figures ask for; the SVG files carry it too, so
/// a viewer without DejaVu substitutes its own sans-serif face.
const FONT_FAMILY: &str = "sans-serif";
const FONT_BYTES: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

fn register_font() -> Result<(), ReportError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok { Ok(()) } else { Err(ReportError::Font) }
}

fn render(
    dir: &Path,
    name: &str,
    figure: &impl Draw,
    options: &ReportOptions,
) -> Result<[PathBuf; 2], ReportError> {
    let size = (options.width, options.height);
    let png_path = dir.join(format!("{name}.png"));
    let svg_path = dir.join(format!("{name}.svg"));
    let render_error = |path: &Path| {
        let path = path.to_path_buf();
        move |e: &dyn std::fmt::Display| ReportError::Render {
            path,
            message: e.to_string(),
        }
    };

    // Both backends draw into memory; we write the files ourselves so that a
    // failed write is an error here rather than something swallowed on drop.
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        figure
            .draw(&root)
            .and_then(|()| root.present())
            .map_err(|e| render_error(&png_path)(&e))?;
    }
    let png = encode_png(&rgb, size).map_err(|e| render_error(&png_path)(&e))?;
    write_file(&png_path, &png)?;

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        figure
            .draw(&root)
            .and_then(|()| root.present())
            .map_err(|e| render_error(&svg_path)(&e))?;
    }
    write_file(&svg_path, svg.as_bytes())?;
    Ok([png_path, svg_path])
}

fn encode_png(rgb: &[u8], (width, height): (u32, u32)) -> Result<Vec<u8>, png::EncodingError> {
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(bytes)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    std::fs::write(path, bytes).map_err(|source| ReportError::Write {
        path: path.to_path_buf(),
        source,
    })
}
