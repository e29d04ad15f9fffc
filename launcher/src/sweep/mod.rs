//! `swarm sweep FILE`: one base scenario run over axes of seeds, sizes,
//! parameters and misbehaviours, the results as one table.
//!
//! Every point is a `swarm sim` of its own (a child process of the same
//! binary), so a point that crashes fails alone, points run in parallel on
//! the machine's cores, and a point's directory is exactly what `swarm sim`
//! leaves. A point whose directory already holds a summary of the same
//! scenario is not run again: an interrupted sweep resumes where it stopped.

pub mod spec;
pub mod table;

use anyhow::{Context, Result};
use serde_json::Value;
use spec::Spec;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use table::{Cell, Table};

pub const RESULTS_CSV: &str = "results.csv";
pub const RESULTS_PARQUET: &str = "results.parquet";
/// A point's scenario and its results, in `DIR/points/NAME/`.
pub const POINTS_DIR: &str = "points";
/// How often a worker looks whether its point has finished or the sweep was
/// interrupted (points take seconds; this is not on any tick's path).
const CHILD_POLL: Duration = Duration::from_millis(50);

pub struct SweepOptions {
    pub file: PathBuf,
    /// Default: `runs/sweep-NAME`.
    pub out: Option<PathBuf>,
    pub jobs: usize,
    /// The `swarm` binary that runs each point.
    pub swarm: PathBuf,
    /// Progress on stderr (a bar on a terminal, a line per point otherwise).
    pub progress: bool,
}

/// How a point ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Ran,
    /// Its summary from an earlier run of the sweep was kept.
    Reused,
    Failed(String),
    /// Not run: the sweep was interrupted first.
    NotRun,
}

pub struct SweepResult {
    pub out: PathBuf,
    pub names: Vec<String>,
    pub outcomes: Vec<Outcome>,
    pub interrupted: bool,
}

impl SweepResult {
    pub fn count(&self, f: impl Fn(&Outcome) -> bool) -> usize {
        self.outcomes.iter().filter(|o| f(o)).count()
    }
}

pub fn run(options: &SweepOptions, interrupted: &AtomicBool) -> Result<SweepResult> {
    let spec = Spec::load(&options.file)?;
    let out = options
        .out
        .clone()
        .unwrap_or_else(|| Path::new("runs").join(format!("sweep-{}", spec.name)));
    let points_dir = out.join(POINTS_DIR);
    std::fs::create_dir_all(&points_dir)
        .with_context(|| format!("cannot create output directory {}", points_dir.display()))?;
    // The sweep beside its results, so the table can be regenerated.
    std::fs::copy(&options.file, out.join("sweep.toml")).with_context(|| {
        format!(
            "cannot copy {} into {}",
            options.file.display(),
            out.display()
        )
    })?;

    let names: Vec<String> = (0..spec.points.len()).map(|i| spec.point_name(i)).collect();
    let mut outcomes = vec![Outcome::NotRun; names.len()];
    let mut todo = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let dir = points_dir.join(name);
        match spec.scenario(i) {
            Err(e) => outcomes[i] = Outcome::Failed(format!("scenario: {e}")),
            Ok(scenario) => {
                let text = toml::to_string(&scenario).context("serialise a point's scenario")?;
                if finished_before(&dir, &text) {
                    outcomes[i] = Outcome::Reused;
                } else {
                    todo.push((i, dir, text));
                }
            }
        }
    }

    let progress = Mutex::new(Progress::new(options.progress, names.len(), todo.len()));
    for (i, o) in outcomes.iter().enumerate() {
        if *o != Outcome::NotRun {
            progress.lock().unwrap().point_done(&names[i], o, false);
        }
    }
    let results: Mutex<Vec<(usize, Outcome)>> = Mutex::new(Vec::new());
    let next = AtomicUsize::new(0);
    let jobs = options.jobs.clamp(1, todo.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    if interrupted.load(Ordering::Relaxed) {
                        break;
                    }
                    let Some((i, dir, text)) = todo.get(next.fetch_add(1, Ordering::Relaxed))
                    else {
                        break;
                    };
                    let outcome =
                        match run_point(&options.swarm, dir, text, spec.record, interrupted) {
                            Ok(()) => Outcome::Ran,
                            // A child that died of the Ctrl-C the sweep got was not a failure.
                            Err(_) if interrupted.load(Ordering::Relaxed) => Outcome::NotRun,
                            Err(e) => Outcome::Failed(format!("{e:#}")),
                        };
                    progress
                        .lock()
                        .unwrap()
                        .point_done(&names[*i], &outcome, true);
                    results.lock().unwrap().push((*i, outcome));
                }
            });
        }
    });
    progress.lock().unwrap().clear();
    for (i, outcome) in results.into_inner().unwrap() {
        outcomes[i] = outcome;
    }

    let table = results_table(&spec, &names, &outcomes, &points_dir);
    table
        .write_csv(&out.join(RESULTS_CSV))
        .with_context(|| format!("cannot write {}", out.join(RESULTS_CSV).display()))?;
    table
        .write_parquet(&out.join(RESULTS_PARQUET))
        .with_context(|| format!("cannot write {}", out.join(RESULTS_PARQUET).display()))?;
    for plot in &spec.plots {
        let (name, figure) = spread_plot(&table, plot);
        if let Err(e) = swarm_report::write_spread_plot(
            &out.join(crate::cli::REPORT_DIR),
            &name,
            &figure,
            &Default::default(),
        ) {
            tracing::warn!("no plot of {} against {}: {e}", plot.figure, plot.against);
        }
    }
    Ok(SweepResult {
        out,
        names,
        outcomes,
        interrupted: interrupted.load(Ordering::Relaxed),
    })
}

/// Whether `dir` holds the results of a finished run of exactly `scenario`.
fn finished_before(dir: &Path, scenario: &str) -> bool {
    dir.join("summary.json").is_file()
        && std::fs::read_to_string(dir.join("scenario.toml")).is_ok_and(|t| t == scenario)
}

/// Runs one point as `swarm sim` into `dir`; its output goes to `dir/sweep.log`.
fn run_point(
    swarm: &Path,
    dir: &Path,
    scenario: &str,
    record: bool,
    interrupted: &AtomicBool,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    // A summary from a different scenario is not this point's result.
    match std::fs::remove_file(dir.join("summary.json")) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
            return Err(e).context("remove the point's old summary.json");
        }
        _ => {}
    }
    let input = dir.join("scenario.toml");
    std::fs::write(&input, scenario).with_context(|| format!("write {}", input.display()))?;
    let log_path = dir.join("sweep.log");
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("create {}", log_path.display()))?;
    let mut cmd = Command::new(swarm);
    cmd.arg("sim")
        .arg("--scenario")
        .arg(&input)
        .arg("--out")
        .arg(dir)
        // The point's directory is the sweep's own: its scenario.toml was
        // just written, and an earlier result of another scenario goes.
        .arg("--force")
        .arg("--quiet")
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    if !record {
        cmd.arg("--no-record");
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("cannot start {}", swarm.display()))?;
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if interrupted.load(Ordering::Relaxed) {
            // Ended by its pid; a point cut short leaves no summary, so it
            // runs again when the sweep resumes.
            let _ = child.kill();
            let _ = child.wait();
            anyhow::bail!("interrupted");
        }
        std::thread::sleep(CHILD_POLL);
    };
    if !status.success() {
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        let last = text
            .lines()
            .rev()
            .find(|l| !l.trim().is_empty())
            .unwrap_or("");
        anyhow::bail!("swarm sim {status}: {last}");
    }
    Ok(())
}

/// A row per point: `point`, `status`, `error`, the axes, then the figures.
fn results_table(spec: &Spec, names: &[String], outcomes: &[Outcome], points: &Path) -> Table {
    let mut table = Table::default();
    for (i, (name, outcome)) in names.iter().zip(outcomes).enumerate() {
        let (status, error) = match outcome {
            Outcome::Ran | Outcome::Reused => ("ok", None),
            Outcome::Failed(e) => ("failed", Some(e.clone())),
            Outcome::NotRun => ("not-run", None),
        };
        let mut cells = vec![
            ("point".to_string(), Cell::Text(name.clone())),
            ("status".into(), Cell::Text(status.into())),
            ("error".into(), error.map_or(Cell::Null, Cell::Text)),
        ];
        cells.extend(
            spec.axes
                .iter()
                .zip(&spec.points[i])
                .map(|(axis, v)| (axis.clone(), Cell::from_toml(v))),
        );
        if status == "ok" {
            let summary = std::fs::read_to_string(points.join(name).join("summary.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<Value>(&t).ok());
            match summary {
                Some(summary) => cells.extend(
                    table::figures(&summary)
                        .into_iter()
                        // An axis is its own column; the summary's copy
                        // (`seed`) would only repeat it.
                        .filter(|(n, _)| !spec.axes.contains(n)),
                ),
                None => {
                    cells[1].1 = Cell::Text("failed".into());
                    cells[2].1 = Cell::Text("its summary.json is missing or unreadable".into());
                }
            }
        }
        table.push(cells);
    }
    table
}

/// The figure of `plot` from the table: mean, min and max of the figure
/// over the points that share an x (and a `by`) value.
fn spread_plot(table: &Table, plot: &spec::PlotSpec) -> (String, swarm_report::SpreadPlot) {
    let get = |row: &[Cell], column: &str| table.column(column).map(|c| row[c].clone());
    let ok = |row: &&Vec<Cell>| get(row, "status") == Some(Cell::Text("ok".into()));
    let rows: Vec<&Vec<Cell>> = table.rows.iter().filter(ok).collect();
    let x_of = |row: &[Cell]| get(row, &plot.against).unwrap_or(Cell::Null);
    let numeric = rows.iter().all(|r| x_of(r).as_f64().is_some());
    let mut categories: Vec<String> = Vec::new();
    let mut groups: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for row in &rows {
        let Some(y) = get(row, &plot.figure).and_then(|c| c.as_f64()) else {
            continue;
        };
        let x = match numeric {
            true => x_of(row).as_f64().unwrap_or(0.0),
            false => {
                let label = cell_text(&x_of(row));
                let at = categories
                    .iter()
                    .position(|c| *c == label)
                    .unwrap_or_else(|| {
                        categories.push(label);
                        categories.len() - 1
                    });
                at as f64
            }
        };
        let label = match &plot.by {
            Some(by) => format!("{by} = {}", cell_text(&get(row, by).unwrap_or(Cell::Null))),
            None => plot.figure.clone(),
        };
        match groups.iter_mut().find(|(l, _)| *l == label) {
            Some((_, values)) => values.push((x, y)),
            None => groups.push((label, vec![(x, y)])),
        }
    }
    let series = groups
        .into_iter()
        .map(|(label, mut values)| {
            values.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut points: Vec<swarm_report::SpreadPoint> = Vec::new();
            for chunk in values.chunk_by(|a, b| a.0 == b.0) {
                let ys = chunk.iter().map(|v| v.1);
                points.push(swarm_report::SpreadPoint {
                    x: chunk[0].0,
                    mean: ys.clone().sum::<f64>() / chunk.len() as f64,
                    min: ys.clone().fold(f64::INFINITY, f64::min),
                    max: ys.fold(f64::NEG_INFINITY, f64::max),
                });
            }
            swarm_report::SpreadSeries { label, points }
        })
        .collect();
    let name = format!("{}-vs-{}", plot.figure, plot.against).replace(['.', '/', ' '], "-");
    let plot = swarm_report::SpreadPlot {
        title: format!("{} against {}", plot.figure, plot.against),
        x_label: plot.against.clone(),
        y_label: plot.figure.clone(),
        x_labels: (!numeric).then_some(categories),
        series,
    };
    (name, plot)
}

fn cell_text(cell: &Cell) -> String {
    match cell {
        Cell::Null => String::new(),
        Cell::Bool(b) => b.to_string(),
        Cell::Int(i) => i.to_string(),
        Cell::Float(f) => f.to_string(),
        Cell::Text(t) => t.clone(),
    }
}

/// Points done, failed and reused, with an ETA from the points run so far.
struct Progress {
    enabled: bool,
    terminal: bool,
    total: usize,
    to_run: usize,
    done: usize,
    ran: usize,
    failed: usize,
    started: Instant,
    shown: bool,
}

impl Progress {
    fn new(enabled: bool, total: usize, to_run: usize) -> Self {
        Self {
            enabled,
            terminal: std::io::stderr().is_terminal(),
            total,
            to_run,
            done: 0,
            ran: 0,
            failed: 0,
            started: Instant::now(),
            shown: false,
        }
    }

    /// `executed`: the point was run now (it counts towards the ETA).
    fn point_done(&mut self, name: &str, outcome: &Outcome, executed: bool) {
        self.done += 1;
        self.ran += usize::from(executed);
        self.failed += usize::from(matches!(outcome, Outcome::Failed(_)));
        if !self.enabled {
            return;
        }
        let elapsed = self.started.elapsed();
        let eta = match self.ran {
            0 => "?".to_string(),
            ran => {
                let left = self.to_run.saturating_sub(ran) as u32;
                format_duration(elapsed / ran as u32 * left)
            }
        };
        let mut err = std::io::stderr().lock();
        if self.terminal {
            if let Outcome::Failed(e) = outcome {
                let _ = writeln!(err, "\r\x1b[2Kpoint {name} failed: {e}");
            }
            let _ = write!(
                err,
                "\r\x1b[2Ksweep: {}/{} points  {} failed  ETA {eta}",
                self.done, self.total, self.failed
            );
            self.shown = true;
        } else {
            let what = match outcome {
                Outcome::Ran => "done".to_string(),
                Outcome::Reused => "reused".to_string(),
                Outcome::Failed(e) => format!("failed: {e}"),
                Outcome::NotRun => "not run".to_string(),
            };
            let _ = writeln!(
                err,
                "sweep: point {}/{} {name} {what} (ETA {eta})",
                self.done, self.total
            );
        }
        let _ = err.flush();
    }

    fn clear(&mut self) {
        if self.shown {
            eprintln!();
            self.shown = false;
        }
    }
}

fn format_duration(d: Duration) -> String {
    let s = d.as_secs();
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, s / 60 % 60),
    }
}

/// The swarm binary itself, to run the points with.
pub fn this_binary() -> Result<PathBuf> {
    std::env::current_exe().context("find the swarm binary to run the points with")
}

/// Registers Ctrl-C and SIGTERM: the sweep stops starting points.
pub fn interrupt_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag))?;
    }
    Ok(flag)
}
