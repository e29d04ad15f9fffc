//! The figures, drawn on any plotters backend (the same code makes the PNG
//! and the SVG). Every figure has its title on top, the chart on the left and
//! the legend in a column on the right, so a legend never hides data.

use crate::ReportOptions;
use crate::series::{RunSeries, Track};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

type DrawError<DB> = DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>;
type DrawResult<DB> = Result<(), DrawError<DB>>;
type Area<DB> = DrawingArea<DB, Shift>;
type TimeChart<'a, DB, Y> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>;

/// Honest robots' colours: the tab10 palette without its red, which is kept
/// for the misbehaving robots so they stand out in every figure.
const HONEST_COLOURS: [RGBColor; 9] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const MISBEHAVING_COLOURS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(140, 0, 0),
    RGBColor(255, 105, 80),
];
/// The colour of the first misbehaving robot, and of lines about the
/// misbehaving robots as a group.
pub const HIGHLIGHT: RGBColor = MISBEHAVING_COLOURS[0];
const EVENT_COLOUR: RGBColor = RGBColor(110, 110, 110);
const GRID_BOLD: RGBColor = RGBColor(215, 215, 215);
const ARENA_FLOOR: RGBColor = RGBColor(248, 248, 244);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Figure {
    Trajectories,
    TrustInMisbehaving,
    TrustHonest,
    MinDistance,
    Links,
    EkfError,
}

impl Figure {
    pub const ALL: [Figure; 6] = [
        Figure::Trajectories,
        Figure::TrustInMisbehaving,
        Figure::TrustHonest,
        Figure::MinDistance,
        Figure::Links,
        Figure::EkfError,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Figure::Trajectories => "trajectories",
            Figure::TrustInMisbehaving => "trust-in-misbehaving",
            Figure::TrustHonest => "trust-honest",
            Figure::MinDistance => "min-distance",
            Figure::Links => "links",
            Figure::EkfError => "ekf-error",
        }
    }

    /// Whether the run has what the figure shows.
    pub fn applies_to(self, s: &RunSeries) -> bool {
        match self {
            Figure::TrustInMisbehaving => !s.trust_in_misbehaving.is_empty(),
            Figure::TrustHonest => s.honest_pairs > 0,
            Figure::MinDistance => s.robots.len() >= 2,
            Figure::EkfError => s.honest().next().is_some(),
            Figure::Trajectories | Figure::Links => true,
        }
    }

    pub fn draw<DB: DrawingBackend>(
        self,
        root: &Area<DB>,
        s: &RunSeries,
        options: &ReportOptions,
    ) -> DrawResult<DB> {
        let style = Style::new(options);
        match self {
            Figure::Trajectories => trajectories(root, s, &style),
            Figure::TrustInMisbehaving => trust_in_misbehaving(root, s, &style),
            Figure::TrustHonest => trust_honest(root, s, &style),
            Figure::MinDistance => min_distance(root, s, &style),
            Figure::Links => links(root, s, &style),
            Figure::EkfError => ekf_error(root, s, &style),
        }
    }
}

/// Sizes in pixels, scaled from the 1200×800 default.
struct Style {
    title: f64,
    text: f64,
    small: f64,
    line: u32,
    margin: u32,
    x_label_area: u32,
    y_label_area: u32,
    legend_width: u32,
}

impl Style {
    fn new(options: &ReportOptions) -> Self {
        let unit = (f64::from(options.height) / 800.0).min(f64::from(options.width) / 1200.0);
        let px = |v: f64| (v * unit).round().max(1.0) as u32;
        Self {
            title: 30.0 * unit,
            text: 24.0 * unit,
            small: 19.0 * unit,
            line: px(2.0),
            margin: px(18.0),
            x_label_area: px(62.0),
            y_label_area: px(84.0),
            legend_width: (f64::from(options.width) * 0.23).round() as u32,
        }
    }

    fn font(&self, size: f64) -> TextStyle<'static> {
        TextStyle::from((crate::FONT_FAMILY, size).into_font()).color(&BLACK)
    }
}

fn robot_colour(s: &RunSeries, index: usize) -> RGBColor {
    let honest = s.robots[index].is_honest();
    let rank = s.robots[..index]
        .iter()
        .filter(|r| r.is_honest() == honest)
        .count();
    if honest {
        HONEST_COLOURS[rank % HONEST_COLOURS.len()]
    } else {
        MISBEHAVING_COLOURS[rank % MISBEHAVING_COLOURS.len()]
    }
}

/// Splits the figure into its chart area and its legend column, under the title.
fn frame<DB: DrawingBackend>(
    root: &Area<DB>,
    title: &str,
    style: &Style,
) -> Result<(Area<DB>, Area<DB>), DrawError<DB>> {
    root.fill(&WHITE)?;
    let body = root
        .margin(style.margin / 2, 0, 0, 0)
        .titled(title, style.font(style.title))?;
    let width = body.dim_in_pixel().0;
    let (chart, legend) = body.split_horizontally(width.saturating_sub(style.legend_width));
    Ok((chart, legend))
}

enum Swatch {
    Line(RGBColor, u32),
    Dashed(RGBColor, u32),
    Band(RGBAColor),
    Start,
    End,
    Heading,
}

struct Entry {
    swatch: Swatch,
    label: String,
}

impl Entry {
    fn new(swatch: Swatch, label: impl Into<String>) -> Self {
        Self {
            swatch,
            label: label.into(),
        }
    }
}

/// Draws the legend column; rows that do not fit are summarised in a last row.
fn draw_legend<DB: DrawingBackend>(
    area: &Area<DB>,
    entries: &[Entry],
    style: &Style,
) -> DrawResult<DB> {
    let row = (style.small * 1.55).round() as i32;
    let pad = (style.small * 0.6).round() as i32;
    let swatch_w = (style.small * 2.0).round() as i32;
    let (width, height) = area.dim_in_pixel();
    let top = style.margin as i32;
    let fit = ((height as i32 - top - 2 * pad) / row).max(1) as usize;
    let shown = if entries.len() > fit {
        fit - 1
    } else {
        entries.len()
    };
    let rows = shown + usize::from(shown < entries.len());
    let right = width as i32 - style.margin as i32;
    area.draw(&Rectangle::new(
        [(0, top), (right, top + 2 * pad + row * rows as i32)],
        ShapeStyle::from(&BLACK.mix(0.35)).stroke_width(1),
    ))?;
    let font = style
        .font(style.small)
        .pos(Pos::new(HPos::Left, VPos::Center));
    let mut y = top + pad + row / 2;
    let x = pad;
    for entry in &entries[..shown] {
        let text_x = match entry.swatch {
            Swatch::Heading => x,
            _ => x + swatch_w + pad,
        };
        draw_swatch(area, &entry.swatch, (x, y), swatch_w, style)?;
        area.draw(&Text::new(entry.label.clone(), (text_x, y), font.clone()))?;
        y += row;
    }
    if shown < entries.len() {
        let more = format!("… and {} more", entries.len() - shown);
        area.draw(&Text::new(more, (x, y), font))?;
    }
    Ok(())
}

fn draw_swatch<DB: DrawingBackend>(
    area: &Area<DB>,
    swatch: &Swatch,
    (x, y): (i32, i32),
    width: i32,
    style: &Style,
) -> DrawResult<DB> {
    let mark = (style.small * 0.32).round() as i32;
    let middle = (x + width / 2, y);
    match *swatch {
        Swatch::Line(colour, w) => area.draw(&PathElement::new(
            vec![(x, y), (x + width, y)],
            colour.stroke_width(w),
        )),
        Swatch::Dashed(colour, w) => {
            let dash = width / 5;
            for k in [0, 2, 4] {
                area.draw(&PathElement::new(
                    vec![(x + k * dash, y), (x + (k + 1) * dash, y)],
                    colour.stroke_width(w),
                ))?;
            }
            Ok(())
        }
        Swatch::Band(colour) => area.draw(&Rectangle::new(
            [(x, y - mark), (x + width, y + mark)],
            colour.filled(),
        )),
        Swatch::Start => area.draw(&Circle::new(middle, mark, BLACK.stroke_width(style.line))),
        Swatch::End => area.draw(&Rectangle::new(
            [(middle.0 - mark, y - mark), (middle.0 + mark, y + mark)],
            BLACK.filled(),
        )),
        Swatch::Heading => Ok(()),
    }
}

// ---------------------------------------------------------------- trajectories

fn trajectories<DB: DrawingBackend>(
    root: &Area<DB>,
    s: &RunSeries,
    style: &Style,
) -> DrawResult<DB> {
    let (area, legend) = frame(
        root,
        &format!("Robot trajectories — run {}", s.run_id),
        style,
    )?;
    let (width, height) = s.arena;
    let (mut x0, mut x1, mut y0, mut y1) = (0.0f64, width, 0.0f64, height);
    for &(x, y) in s.paths.iter().flatten() {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let pad = 0.03 * (x1 - x0).max(y1 - y0);
    let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);

    let builder = || {
        let mut b = ChartBuilder::on(&area);
        b.margin(style.margin)
            .x_label_area_size(style.x_label_area)
            .y_label_area_size(style.y_label_area);
        b
    };
    // Equal aspect: measure the plotting area a chart would get, then widen
    // the shorter data range so one metre is as many pixels in x as in y.
    let (plot_w, plot_h) = builder()
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)?
        .plotting_area()
        .dim_in_pixel();
    let scale = (f64::from(plot_w) / (x1 - x0)).min(f64::from(plot_h) / (y1 - y0));
    let (half_w, half_h) = (
        f64::from(plot_w) / scale / 2.0,
        f64::from(plot_h) / scale / 2.0,
    );
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart =
        builder().build_cartesian_2d((cx - half_w)..(cx + half_w), (cy - half_h)..(cy + half_h))?;

    chart.draw_series(std::iter::once(Rectangle::new(
        [(0.0, 0.0), (width, height)],
        ARENA_FLOOR.filled(),
    )))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(TRANSPARENT)
        .bold_line_style(GRID_BOLD)
        .label_style(style.font(style.small))
        .axis_desc_style(style.font(style.text))
        .x_label_formatter(&|v| format_number(*v))
        .y_label_formatter(&|v| format_number(*v))
        .draw()?;
    chart.draw_series(std::iter::once(Rectangle::new(
        [(0.0, 0.0), (width, height)],
        BLACK.stroke_width(style.line),
    )))?;

    // Misbehaving robots last, so their paths lie on top.
    let mut order: Vec<usize> = s.honest().collect();
    order.extend((0..s.robots.len()).filter(|&i| !s.robots[i].is_honest()));
    let mark = (style.small * 0.4).round() as i32;
    let mut entries = Vec::new();
    for &i in &order {
        let colour = robot_colour(s, i);
        let robot = &s.robots[i];
        let line_width = if robot.is_honest() {
            style.line
        } else {
            3 * style.line
        };
        let path = &s.paths[i];
        chart.draw_series(LineSeries::new(
            path.iter().copied(),
            colour.stroke_width(line_width),
        ))?;
        if let (Some(&start), Some(&end)) = (path.first(), path.last()) {
            chart.draw_series([EmptyElement::at(start)
                + Circle::new((0, 0), mark, colour.filled())
                + Circle::new((0, 0), mark, BLACK.stroke_width(1))])?;
            chart.draw_series([EmptyElement::at(end)
                + Rectangle::new([(-mark, -mark), (mark, mark)], colour.filled())
                + Rectangle::new([(-mark, -mark), (mark, mark)], BLACK.stroke_width(1))
                + Text::new(
                    robot.id.to_string(),
                    (mark + 3, -mark - 3),
                    style
                        .font(style.small)
                        .pos(Pos::new(HPos::Left, VPos::Bottom)),
                )])?;
        }
        entries.push(Entry::new(Swatch::Line(colour, line_width), robot.label()));
    }
    // Misbehaving robots and the marker key first: with many robots the
    // legend is cut at the bottom, and those are what a reader needs.
    let honest_count = s.honest().count();
    entries.rotate_left(honest_count);
    let markers = [
        Entry::new(Swatch::Start, "start"),
        Entry::new(Swatch::End, "end"),
    ];
    let at = entries.len() - honest_count;
    entries.splice(at..at, markers);
    draw_legend(&legend, &entries, style)
}

// ------------------------------------------------------------------ time plots

/// A chart with time (s) on x over the run and `y` on the y axis, its mesh
/// drawn.
fn time_chart<'a, DB, Y>(
    area: &'a Area<DB>,
    s: &RunSeries,
    y: Y,
    y_desc: &str,
    style: &Style,
) -> Result<TimeChart<'a, DB, Y::CoordDescType>, DrawError<DB>>
where
    DB: DrawingBackend,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let (t0, t1) = s.time_range;
    let t1 = if t1 > t0 { t1 } else { t0 + 1.0 };
    let mut chart = ChartBuilder::on(area)
        .margin(style.margin)
        .x_label_area_size(style.x_label_area)
        .y_label_area_size(style.y_label_area)
        .build_cartesian_2d(t0..t1, y)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .light_line_style(TRANSPARENT)
        .bold_line_style(GRID_BOLD)
        .label_style(style.font(style.small))
        .axis_desc_style(style.font(style.text))
        .x_label_formatter(&|v| format_number(*v))
        .y_label_formatter(&|v| format_number(*v))
        .draw()?;
    Ok(chart)
}

/// Events as grey dashed verticals labelled at the top, misbehaviour onsets as
/// red dashed verticals; returns their legend entries.
fn draw_time_markers<DB, Y>(
    chart: &mut TimeChart<'_, DB, Y>,
    s: &RunSeries,
    (y_low, y_high): (f64, f64),
    onsets: bool,
    style: &Style,
) -> Result<Vec<Entry>, DrawError<DB>>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    let mut entries = Vec::new();
    let dash = (style.small * 0.5).round() as i32;
    let vertical = |t: f64| vec![(t, y_low), (t, y_high)];
    if onsets {
        for onset in &s.onsets {
            let colour = robot_colour(s, onset.robot);
            chart.draw_series(DashedLineSeries::new(
                vertical(onset.time_s),
                dash,
                dash,
                colour.stroke_width(style.line),
            ))?;
            entries.push(Entry::new(
                Swatch::Dashed(colour, style.line),
                format!("robot {} misbehaves", s.robots[onset.robot].id),
            ));
        }
    }
    for marker in &s.markers {
        chart.draw_series(DashedLineSeries::new(
            vertical(marker.time_s),
            dash,
            dash,
            EVENT_COLOUR.stroke_width(style.line),
        ))?;
        chart.draw_series([EmptyElement::at((marker.time_s, y_high))
            + Text::new(
                marker.label.clone(),
                (6, 4),
                style
                    .font(style.small * 0.85)
                    .color(&EVENT_COLOUR)
                    .pos(Pos::new(HPos::Left, VPos::Top)),
            )])?;
    }
    if !s.markers.is_empty() {
        entries.push(Entry::new(
            Swatch::Dashed(EVENT_COLOUR, style.line),
            "event (kill, restart, …)",
        ));
    }
    Ok(entries)
}

fn draw_track<DB, Y>(
    chart: &mut TimeChart<'_, DB, Y>,
    track: &Track,
    line: ShapeStyle,
) -> DrawResult<DB>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    for segment in &track.segments {
        chart.draw_series(LineSeries::new(segment.iter().copied(), line))?;
    }
    Ok(())
}

fn draw_dashed_track<DB, Y>(
    chart: &mut TimeChart<'_, DB, Y>,
    track: &Track,
    line: ShapeStyle,
    dash: i32,
) -> DrawResult<DB>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    for segment in &track.segments {
        chart.draw_series(DashedLineSeries::new(
            segment.iter().copied(),
            dash,
            dash,
            line,
        ))?;
    }
    Ok(())
}

fn draw_horizontal<DB, Y>(
    chart: &mut TimeChart<'_, DB, Y>,
    y: f64,
    line: ShapeStyle,
) -> DrawResult<DB>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    let x = chart.x_range();
    chart.draw_series(LineSeries::new([(x.start, y), (x.end, y)], line))?;
    Ok(())
}

const TRUST_RANGE: (f64, f64) = (-1.08, 1.08);

fn trust_in_misbehaving<DB: DrawingBackend>(
    root: &Area<DB>,
    s: &RunSeries,
    style: &Style,
) -> DrawResult<DB> {
    let targets: Vec<usize> = (0..s.robots.len())
        .filter(|&i| !s.robots[i].is_honest())
        .collect();
    let title = match targets.as_slice() {
        [only] => format!(
            "Trust of honest robots in robot {} ({})",
            s.robots[*only].id,
            s.robots[*only].misbehaviour.as_deref().unwrap_or_default()
        ),
        _ => "Trust of honest robots in the misbehaving robots".to_string(),
    };
    let (area, legend) = frame(root, &title, style)?;
    let mut chart = time_chart(&area, s, TRUST_RANGE.0..TRUST_RANGE.1, "trust", style)?;
    draw_horizontal(&mut chart, 0.0, BLACK.stroke_width(1))?;
    // Caught: trust below 0 at some time; kept: still below 0 at the end.
    let mut entries = vec![Entry::new(Swatch::Heading, "robot → robot: caught")];
    let dash = (style.small * 0.6).round() as i32;
    for curve in &s.trust_in_misbehaving {
        let colour = robot_colour(s, curve.observer);
        let line = colour.stroke_width(style.line);
        let first_target = curve.target == targets[0];
        if first_target {
            draw_track(&mut chart, &curve.track, line)?;
        } else {
            draw_dashed_track(&mut chart, &curve.track, line, dash)?;
        }
        let label = format!(
            "{} → {}: {}",
            s.robots[curve.observer].id,
            s.robots[curve.target].id,
            curve.verdict()
        );
        let swatch = if first_target {
            Swatch::Line(colour, style.line)
        } else {
            Swatch::Dashed(colour, style.line)
        };
        entries.push(Entry::new(swatch, label));
    }
    entries.extend(draw_time_markers(&mut chart, s, TRUST_RANGE, true, style)?);
    draw_legend(&legend, &entries, style)
}

fn trust_honest<DB: DrawingBackend>(
    root: &Area<DB>,
    s: &RunSeries,
    style: &Style,
) -> DrawResult<DB> {
    let title = format!(
        "Trust among honest robots ({} ordered pairs, {} below 0 at some time)",
        s.honest_pairs, s.honest_pairs_distrusted
    );
    let (area, legend) = frame(root, &title, style)?;
    let mut chart = time_chart(&area, s, TRUST_RANGE.0..TRUST_RANGE.1, "trust", style)?;
    draw_horizontal(&mut chart, 0.0, BLACK.stroke_width(1))?;
    let band_colour = HONEST_COLOURS[0].mix(0.22);
    let band = &s.trust_honest;
    for segment in &band.segments {
        let outline: Vec<(f64, f64)> = segment
            .iter()
            .map(|&(t, _, high)| (t, high))
            .chain(segment.iter().rev().map(|&(t, low, _)| (t, low)))
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(outline, band_colour.filled())))?;
    }
    let mean_colour = HONEST_COLOURS[0];
    let min_colour = RGBColor(10, 40, 100);
    draw_track(&mut chart, &band.mean, mean_colour.stroke_width(style.line))?;
    let dash = (style.small * 0.6).round() as i32;
    draw_dashed_track(
        &mut chart,
        &band.low(),
        min_colour.stroke_width(style.line),
        dash,
    )?;
    let mut entries = vec![
        Entry::new(Swatch::Band(band_colour), "min–max over pairs"),
        Entry::new(Swatch::Line(mean_colour, style.line), "mean"),
        Entry::new(Swatch::Dashed(min_colour, style.line), "minimum"),
    ];
    entries.extend(draw_time_markers(&mut chart, s, TRUST_RANGE, true, style)?);
    draw_legend(&legend, &entries, style)
}

fn min_distance<DB: DrawingBackend>(
    root: &Area<DB>,
    s: &RunSeries,
    style: &Style,
) -> DrawResult<DB> {
    let (area, legend) = frame(root, "Minimum distance between robots", style)?;
    let highest = [
        &s.min_distance_any,
        &s.min_distance_honest,
        &s.min_distance_honest_misbehaving,
    ]
    .iter()
    .filter_map(|t| t.y_bounds())
    .map(|(_, high)| high)
    .fold(0.0f64, f64::max);
    let y_high = (highest * 1.08).max(s.contact_distance * 1.6);
    let mut chart = time_chart(&area, s, 0.0..y_high, "centre distance (m)", style)?;

    let any_colour = RGBColor(175, 175, 175);
    draw_track(
        &mut chart,
        &s.min_distance_any,
        any_colour.stroke_width(4 * style.line),
    )?;
    let mut entries = vec![Entry::new(
        Swatch::Line(any_colour, 4 * style.line),
        "any pair",
    )];
    if s.has_misbehaving() {
        let honest_colour = HONEST_COLOURS[0];
        draw_track(
            &mut chart,
            &s.min_distance_honest,
            honest_colour.stroke_width(style.line),
        )?;
        draw_track(
            &mut chart,
            &s.min_distance_honest_misbehaving,
            HIGHLIGHT.stroke_width(style.line),
        )?;
        if !s.min_distance_honest.is_empty() {
            entries.push(Entry::new(
                Swatch::Line(honest_colour, style.line),
                "honest pairs",
            ));
        }
        entries.push(Entry::new(
            Swatch::Line(HIGHLIGHT, style.line),
            "honest–misbehaving",
        ));
    }

    let dash = (style.small * 0.6).round() as i32;
    let x = chart.x_range();
    chart.draw_series(DashedLineSeries::new(
        [(x.start, s.contact_distance), (x.end, s.contact_distance)],
        dash,
        dash,
        BLACK.stroke_width(style.line),
    ))?;
    chart.draw_series([EmptyElement::at((x.end, s.contact_distance))
        + Text::new(
            format!(
                "contact: 2·r_robot = {} m",
                format_number(s.contact_distance)
            ),
            (-6, -4),
            style
                .font(style.small)
                .pos(Pos::new(HPos::Right, VPos::Bottom)),
        )])?;
    entries.push(Entry::new(
        Swatch::Dashed(BLACK, style.line),
        "contact distance",
    ));
    entries.extend(draw_time_markers(
        &mut chart,
        s,
        (0.0, y_high),
        false,
        style,
    )?);
    draw_legend(&legend, &entries, style)
}

fn links<DB: DrawingBackend>(root: &Area<DB>, s: &RunSeries, style: &Style) -> DrawResult<DB> {
    let (area, legend) = frame(root, "Communication links per tick", style)?;
    let highest = [&s.in_links, &s.out_links, &s.faulted_links]
        .iter()
        .filter_map(|t| t.y_bounds())
        .map(|(_, high)| high)
        .fold(0.0f64, f64::max);
    let y_high = (highest * 1.1).max(1.0);
    let mut chart = time_chart(&area, s, 0.0..y_high, "links (sum over live agents)", style)?;
    let (in_colour, out_colour) = (HONEST_COLOURS[0], HONEST_COLOURS[1]);
    let mut entries = vec![Entry::new(
        Swatch::Heading,
        "thin: per tick; thick: 1 s mean",
    )];
    let faulted = s
        .faulted_links
        .y_bounds()
        .is_some_and(|(_, high)| high > 0.0);
    let fault_colour = HIGHLIGHT;
    let tracks = [
        (&s.in_links, in_colour, "in-links (Σ asked)"),
        (&s.out_links, out_colour, "out-links (Σ sent_to)"),
        (
            &s.faulted_links,
            fault_colour,
            "messages lost or cut (link faults)",
        ),
    ];
    let shown = if faulted { 3 } else { 2 };
    for &(track, colour, label) in &tracks[..shown] {
        draw_track(&mut chart, track, colour.mix(0.35).stroke_width(1))?;
        draw_track(
            &mut chart,
            &rolling_mean(track, 1.0),
            colour.stroke_width(2 * style.line),
        )?;
        entries.push(Entry::new(Swatch::Line(colour, 2 * style.line), label));
    }
    entries.extend(draw_time_markers(
        &mut chart,
        s,
        (0.0, y_high),
        true,
        style,
    )?);
    draw_legend(&legend, &entries, style)
}

fn ekf_error<DB: DrawingBackend>(root: &Area<DB>, s: &RunSeries, style: &Style) -> DrawResult<DB> {
    let (area, legend) = frame(root, "EKF position error of the honest robots", style)?;
    let positive: Vec<(usize, Track)> = s
        .honest()
        .map(|i| (i, positive_only(&s.ekf_error_mm[i])))
        .collect();
    let (low, high) = positive
        .iter()
        .filter_map(|(_, t)| t.y_bounds())
        .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
        .unwrap_or((0.1, 1.0));
    // Whole decades, so the log axis is labelled at powers of ten.
    let low = 10f64.powf(low.max(1e-6).log10().floor());
    let high = 10f64.powf(high.log10().ceil()).max(low * 10.0);
    let mut chart = time_chart(
        &area,
        s,
        (low..high).log_scale(),
        "position error (mm, log scale)",
        style,
    )?;
    let mut entries = Vec::new();
    for (i, track) in &positive {
        let colour = robot_colour(s, *i);
        draw_track(&mut chart, track, colour.stroke_width(style.line))?;
        entries.push(Entry::new(
            Swatch::Line(colour, style.line),
            s.robots[*i].label(),
        ));
    }
    entries.extend(draw_time_markers(&mut chart, s, (low, high), false, style)?);
    draw_legend(&legend, &entries, style)
}

/// Mean over the trailing `window_s` seconds, within each gap-free stretch.
fn rolling_mean(track: &Track, window_s: f64) -> Track {
    let mut out = Track::default();
    for segment in &track.segments {
        let (mut start, mut sum) = (0, 0.0);
        for (end, &(t, y)) in segment.iter().enumerate() {
            sum += y;
            while segment[start].0 <= t - window_s {
                sum -= segment[start].1;
                start += 1;
            }
            out.push(t, Some(sum / (end + 1 - start) as f64));
        }
        out.push(f64::NAN, None);
    }
    out
}

/// The track without its zero and negative values (gaps there).
fn positive_only(track: &Track) -> Track {
    let mut out = Track::default();
    for segment in &track.segments {
        for &(x, y) in segment {
            out.push(x, (y > 0.0).then_some(y));
        }
        out.push(f64::NAN, None);
    }
    out
}

/// Tick labels without float noise: 0.30000000000000004 → "0.3", 1e-3 → "0.001".
fn format_number(v: f64) -> String {
    // Axis steps accumulate rounding error: −2e-16 is the zero tick.
    if v.abs() < 1e-12 {
        return "0".into();
    }
    let magnitude = v.abs();
    let text = if (1e-4..1e6).contains(&magnitude) {
        let decimals = (3.0 - magnitude.log10().floor()).clamp(0.0, 8.0) as usize;
        format!("{v:.decimals$}")
    } else {
        return format!("{v:.0e}");
    };
    let text = if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    };
    text.replace('-', "−")
}

// ---------------------------------------------------------------- sweeps

/// A sweep figure: each series' mean over the points at each x, with its
/// min–max band.
pub fn spread<DB: DrawingBackend>(
    root: &Area<DB>,
    plot: &crate::SpreadPlot,
    options: &ReportOptions,
) -> DrawResult<DB> {
    let style = Style::new(options);
    let (area, legend) = frame(root, &plot.title, &style)?;
    let points = || plot.series.iter().flat_map(|s| &s.points);
    let (x0, x1) = bounds_or(points().map(|p| p.x), 0.0, 1.0);
    let (y0, y1) = bounds_or(points().flat_map(|p| [p.min, p.max]), 0.0, 1.0);
    let pad_x = ((x1 - x0) * 0.05).max(0.5 * f64::from(u8::from(plot.x_labels.is_some())));
    let pad_y = (y1 - y0) * 0.08;
    let mut chart = ChartBuilder::on(&area)
        .margin(style.margin)
        .x_label_area_size(style.x_label_area)
        .y_label_area_size(style.y_label_area)
        .build_cartesian_2d((x0 - pad_x)..(x1 + pad_x), (y0 - pad_y)..(y1 + pad_y))?;
    let labels = plot.x_labels.clone();
    let x_format = move |v: &f64| match &labels {
        Some(names) => {
            let i = v.round();
            let exact = (v - i).abs() < 1e-6 && i >= 0.0;
            names
                .get(i as usize)
                .filter(|_| exact)
                .cloned()
                .unwrap_or_default()
        }
        None => format_number(*v),
    };
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(plot.x_label.as_str())
        .y_desc(plot.y_label.as_str())
        .light_line_style(TRANSPARENT)
        .bold_line_style(GRID_BOLD)
        .label_style(style.font(style.small))
        .axis_desc_style(style.font(style.text))
        .x_label_formatter(&x_format)
        .y_label_formatter(&|v| format_number(*v));
    if let Some(names) = &plot.x_labels {
        mesh.x_labels(names.len() * 2 + 1);
    }
    mesh.draw()?;
    let mut entries = vec![Entry::new(Swatch::Heading, "line: mean; band: min–max")];
    for (k, series) in plot.series.iter().enumerate() {
        let colour = HONEST_COLOURS[k % HONEST_COLOURS.len()];
        let band: Vec<(f64, f64)> = series
            .points
            .iter()
            .map(|p| (p.x, p.max))
            .chain(series.points.iter().rev().map(|p| (p.x, p.min)))
            .collect();
        chart.draw_series(std::iter::once(Polygon::new(
            band,
            colour.mix(0.2).filled(),
        )))?;
        chart.draw_series(LineSeries::new(
            series.points.iter().map(|p| (p.x, p.mean)),
            colour.stroke_width(2 * style.line),
        ))?;
        chart.draw_series(
            series
                .points
                .iter()
                .map(|p| Circle::new((p.x, p.mean), 2 * style.line, colour.filled())),
        )?;
        entries.push(Entry::new(
            Swatch::Line(colour, 2 * style.line),
            series.label.clone(),
        ));
    }
    draw_legend(&legend, &entries, &style)
}

fn bounds_or(values: impl Iterator<Item = f64>, low: f64, high: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    match (lo.is_finite(), hi > lo) {
        (true, true) => (lo, hi),
        (true, false) => (lo - 0.5, lo + 0.5),
        (false, _) => (low, high),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_formatted_without_float_noise() {
        assert_eq!(format_number(0.30000000000000004), "0.3");
        assert_eq!(format_number(0.001), "0.001");
        assert_eq!(format_number(-0.5), "−0.5");
        assert_eq!(format_number(25.0), "25");
        assert_eq!(format_number(0.0), "0");
        assert_eq!(format_number(3e-7), "3e-7");
        assert_eq!(format_number(-2.2e-16), "0");
    }

    #[test]
    fn rolling_mean_averages_the_trailing_window_and_keeps_gaps() {
        let mut track = Track::default();
        for (t, y) in [(0.0, 2.0), (0.5, 4.0), (1.0, 6.0)] {
            track.push(t, Some(y));
        }
        track.push(1.5, None);
        track.push(2.0, Some(10.0));
        let mean = rolling_mean(&track, 1.0);
        assert_eq!(
            mean.segments,
            vec![vec![(0.0, 2.0), (0.5, 3.0), (1.0, 5.0)], vec![(2.0, 10.0)]]
        );
    }
}
