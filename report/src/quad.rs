//! Line plots for a quadrotor flight (`swarm quad`), in the manner of the
//! thesis's Figures 43–50: trajectory against reference (equal aspect),
//! pitch angle over time, actor weights over their input. Drawn by the
//! same renderer and font as the run figures.

use crate::{Draw, ReportError, ReportOptions, write_figure};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// One curve.
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Dashed grey instead of a colour (references).
    pub reference: bool,
}

/// A figure of curves.
#[derive(Clone, Debug, PartialEq)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    /// Same scale on both axes (trajectories).
    pub equal_aspect: bool,
}

const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// Writes `plot` as `dir/NAME.png` and `dir/NAME.svg`.
pub fn write_line_plot(
    dir: &Path,
    name: &str,
    plot: &LinePlot,
    options: &ReportOptions,
) -> Result<[PathBuf; 2], ReportError> {
    write_figure(dir, name, &LineFigure { plot, options }, options)
}

struct LineFigure<'a> {
    plot: &'a LinePlot,
    options: &'a ReportOptions,
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
}

impl Draw for LineFigure<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let plot = self.plot;
        let unit =
            (f64::from(self.options.height) / 800.0).min(f64::from(self.options.width) / 1200.0);
        let font = |size: f64| (crate::FONT_FAMILY, size * unit).into_font();
        root.fill(&WHITE)?;
        let all = || plot.lines.iter().flat_map(|l| l.points.iter());
        let (mut x0, mut x1) = range(all().map(|p| p.0));
        let (mut y0, mut y1) = range(all().map(|p| p.1));
        if plot.equal_aspect {
            let (w, h) = root.dim_in_pixel();
            let per_pixel = ((x1 - x0) / f64::from(w)).max((y1 - y0) / f64::from(h));
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            let (hw, hh) = (
                per_pixel * f64::from(w) / 2.0,
                per_pixel * f64::from(h) / 2.0,
            );
            (x0, x1, y0, y1) = (cx - hw, cx + hw, cy - hh, cy + hh);
        }
        let mut chart = ChartBuilder::on(root)
            .caption(&plot.title, font(30.0))
            .margin((18.0 * unit) as u32)
            .x_label_area_size((62.0 * unit) as u32)
            .y_label_area_size((84.0 * unit) as u32)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(&plot.x_label)
            .y_desc(&plot.y_label)
            .label_style(font(19.0))
            .axis_desc_style(font(24.0))
            .draw()?;
        let width = (2.0 * unit).round().max(1.0) as u32;
        let mut colour = 0;
        for line in &plot.lines {
            let style = if line.reference {
                RGBColor(120, 120, 120).stroke_width(width)
            } else {
                colour += 1;
                COLOURS[(colour - 1) % COLOURS.len()].stroke_width(width)
            };
            let legend_style = style;
            chart
                .draw_series(LineSeries::new(line.points.iter().copied(), style))?
                .label(line.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], legend_style));
        }
        chart
            .configure_series_labels()
            .label_font(font(19.0))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_png_and_svg_with_the_labels() {
        let dir = std::env::temp_dir().join(format!("quad-plot-{}", std::process::id()));
        let plot = LinePlot {
            title: "Trajectory".into(),
            x_label: "east (m)".into(),
            y_label: "north (m)".into(),
            lines: vec![
                Line {
                    label: "flown".into(),
                    points: vec![(0.0, 0.0), (1.0, 0.5), (2.0, 2.0)],
                    reference: false,
                },
                Line {
                    label: "reference".into(),
                    points: vec![(0.0, 0.0), (2.0, 2.0)],
                    reference: true,
                },
            ],
            equal_aspect: true,
        };
        let [png, svg] =
            write_line_plot(&dir, "trajectory", &plot, &ReportOptions::default()).unwrap();
        let svg_text = std::fs::read_to_string(&svg).unwrap();
        let png_bytes = std::fs::read(&png).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(svg_text.contains("east (m)") && svg_text.contains("reference"));
        assert_eq!(&png_bytes[1..4], b"PNG");
    }
}
