//! The sweep file: a base scenario, the axes (or listed points) and the plots,
//! and how one point's scenario is made from them.
//!
//! Every axis value is applied to the base scenario's TOML form, by the key
//! a scenario file uses (`seed`, `duration`, `params.k2`,
//! `camera.distractors`), so any scenario key can be swept and a value is
//! validated exactly as it would be in a scenario file. A few axes are
//! shorthands: `agents` (a grid of N robots, as `swarm sim --agents N`),
//! `trust` (`params.trust_enabled`), `misbehave` (a `--misbehave` flag, or
//! `"none"`), the pair `mode` + `misbehaver` (one misbehaving robot) and
//! `thesis_only` (true: every part beyond the thesis off, as `--thesis-only`).

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use swarm_common::scenario::{Misbehaviour, Scenario};

/// The largest sweep one file may describe: past it, a typo in a range is
/// more likely than intent.
pub const MAX_POINTS: usize = 100_000;

#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    #[error("cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Invalid { message: String, path: PathBuf },
}

/// A parsed sweep file.
#[derive(Debug, Clone)]
pub struct Spec {
    pub name: String,
    pub base: Base,
    /// Keys set on every point (dotted scenario keys).
    pub set: Vec<(String, toml::Value)>,
    /// Axis names in the order the file gives them: the table's columns.
    pub axes: Vec<String>,
    /// Every point: its axis values, in `axes` order.
    pub points: Vec<Vec<toml::Value>>,
    /// Write each point's recording.mcap and report/ (default: no).
    pub record: bool,
    pub plots: Vec<PlotSpec>,
}

/// Where the points start from.
#[derive(Debug, Clone, PartialEq)]
pub enum Base {
    /// The built-in default scenario.
    Builtin,
    /// A scenario file.
    File(PathBuf),
    /// A grid of N robots (`swarm sim --agents N`).
    Grid(usize),
}

/// A figure of the results against an axis, spread over the other axes.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlotSpec {
    /// A column of results.csv (e.g. `collisions`, `messages.fixes_rejected`).
    pub figure: String,
    /// The axis on the horizontal axis.
    pub against: String,
    /// One line per value of this axis (optional).
    #[serde(default)]
    pub by: Option<String>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpec {
    name: Option<String>,
    #[serde(default)]
    base: RawBase,
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    axes: toml::Table,
    #[serde(default)]
    points: Vec<toml::Table>,
    #[serde(default)]
    record: bool,
    #[serde(default)]
    plot: Vec<PlotSpec>,
}

#[derive(Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBase {
    scenario: Option<PathBuf>,
    agents: Option<usize>,
}

impl Spec {
    pub fn load(path: &Path) -> Result<Spec, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|source| SpecError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Spec::parse(&text, path)
    }

    /// Parses a sweep file's text; `path` names it in errors and anchors a
    /// relative base scenario.
    pub fn parse(text: &str, path: &Path) -> Result<Spec, SpecError> {
        let raw: RawSpec = toml::from_str(text).map_err(|e| SpecError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let invalid = |message: String| SpecError::Invalid {
            message,
            path: path.to_path_buf(),
        };
        let base = match (raw.base.scenario, raw.base.agents) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "[base]: give `scenario` or `agents`, not both".into(),
                ));
            }
            (Some(file), None) if file.as_os_str() == "builtin" => Base::Builtin,
            (Some(file), None) => Base::File(match file.is_relative() {
                true => path.parent().unwrap_or(Path::new(".")).join(file),
                false => file,
            }),
            (None, Some(0)) => return Err(invalid("[base] agents must be at least 1".into())),
            (None, Some(n)) => Base::Grid(n),
            (None, None) => Base::Builtin,
        };
        let name = raw.name.unwrap_or_else(|| {
            path.file_stem()
                .map_or("sweep".into(), |s| s.to_string_lossy().into_owned())
        });
        let set = flatten_keys(&raw.set);
        let (axes, points) = match (raw.axes.is_empty(), raw.points.is_empty()) {
            (false, false) => {
                return Err(invalid(
                    "give [axes] (every combination) or [[points]] (listed points), not both"
                        .into(),
                ));
            }
            (true, true) => (Vec::new(), vec![Vec::new()]),
            (false, true) => product(&raw.axes).map_err(invalid)?,
            (true, false) => listed(&raw.points).map_err(invalid)?,
        };
        if points.len() > MAX_POINTS {
            return Err(invalid(format!(
                "{} points: at most {MAX_POINTS} in one sweep",
                points.len()
            )));
        }
        if axes.iter().any(|a| a == "agents") && matches!(base, Base::File(_)) {
            return Err(invalid(
                "the `agents` axis makes a grid of N robots: it cannot be combined with [base] scenario"
                    .into(),
            ));
        }
        if axes.iter().any(|a| a == "mode") != axes.iter().any(|a| a == "misbehaver") {
            return Err(invalid(
                "the `mode` and `misbehaver` axes go together (which robot misbehaves, and how)"
                    .into(),
            ));
        }
        for plot in &raw.plot {
            for axis in std::iter::once(&plot.against).chain(&plot.by) {
                if !axes.contains(axis) {
                    return Err(invalid(format!(
                        "[[plot]] of `{}`: `{axis}` is not an axis (axes: {})",
                        plot.figure,
                        axes.join(", ")
                    )));
                }
            }
        }
        Ok(Spec {
            name,
            base,
            set,
            axes,
            points,
            record: raw.record,
            plots: raw.plot,
        })
    }

    /// A directory name for point `index`: its axis values, readable and
    /// stable when other values are added to the sweep.
    pub fn point_name(&self, index: usize) -> String {
        if self.axes.is_empty() {
            return "base".into();
        }
        let parts: Vec<String> = self
            .axes
            .iter()
            .zip(&self.points[index])
            .map(|(axis, value)| format!("{}-{}", slug(axis), slug(&Display(value).to_string())))
            .collect();
        parts.join("_")
    }

    /// The scenario of point `index`, validated, or why it cannot be made.
    pub fn scenario(&self, index: usize) -> Result<Scenario, String> {
        let values = &self.points[index];
        let value_of = |axis: &str| self.axes.iter().position(|a| a == axis).map(|i| &values[i]);
        let mut scenario = match (&self.base, value_of("agents")) {
            (_, Some(n)) => {
                let n = n
                    .as_integer()
                    .and_then(|n| usize::try_from(n).ok())
                    .ok_or_else(|| format!("agents = {n}: a number of robots"))?;
                Scenario::grid(n, 1).map_err(|e| format!("agents = {n}: {e}"))?
            }
            (Base::Grid(n), None) => Scenario::grid(*n, 1).map_err(|e| e.to_string())?,
            (Base::File(path), None) => Scenario::load(path).map_err(|e| e.to_string())?,
            (Base::Builtin, None) => Scenario::thesis_fig56(),
        };
        let mut table = toml::Table::try_from(&scenario).map_err(|e| e.to_string())?;
        let keyed = self.axes.iter().zip(values).filter_map(|(axis, value)| {
            scenario_key(axis).map(|key| (key.to_string(), value.clone()))
        });
        for (key, value) in self.set.iter().cloned().chain(keyed) {
            set_key(&mut table, &key, value)?;
        }
        let text = toml::to_string(&table).map_err(|e| e.to_string())?;
        let label = PathBuf::from(format!("point {}", self.point_name(index)));
        scenario = Scenario::from_toml_str(&text, &label).map_err(|e| e.to_string())?;
        if let Some(flag) = value_of("misbehave") {
            let flag = flag
                .as_str()
                .ok_or_else(|| format!("misbehave = {flag}: a flag like \"3=liar\" or \"none\""))?;
            scenario.misbehaving.clear();
            if flag != "none" {
                scenario.misbehaving.push(Misbehaviour::parse_flag(flag)?);
            }
        }
        if let (Some(mode), Some(id)) = (value_of("mode"), value_of("misbehaver")) {
            scenario.misbehaving.clear();
            let mode = mode
                .as_str()
                .ok_or_else(|| format!("mode = {mode}: a misbehaviour mode"))?;
            if mode != "none" {
                let flag = format!("{}={mode}", Display(id));
                scenario.misbehaving.push(Misbehaviour::parse_flag(&flag)?);
            }
        }
        if let Some(value) = value_of("thesis_only") {
            let on = value
                .as_bool()
                .ok_or_else(|| format!("thesis_only = {value}: true or false"))?;
            if on {
                scenario.scaling = swarm_common::scenario::Scaling::thesis_only();
                scenario.trust = swarm_common::scenario::TrustConfig::thesis();
            }
        }
        scenario.validate(&label, None).map_err(|e| e.to_string())?;
        Ok(scenario)
    }
}

/// The scenario-file key an axis sets; `None` for the shorthands handled
/// apart (`agents`, `misbehave`, `mode`, `misbehaver`, `thesis_only`).
fn scenario_key(axis: &str) -> Option<&str> {
    match axis {
        "agents" | "misbehave" | "mode" | "misbehaver" | "thesis_only" => None,
        "trust" => Some("params.trust_enabled"),
        key => Some(key),
    }
}

/// `[set]` may be written as nested tables or with dotted keys; both come
/// out as (dotted key, value).
fn flatten_keys(table: &toml::Table) -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    for (key, value) in table {
        match value {
            toml::Value::Table(inner) => out.extend(
                flatten_keys(inner)
                    .into_iter()
                    .map(|(k, v)| (format!("{key}.{k}"), v)),
            ),
            _ => out.push((key.clone(), value.clone())),
        }
    }
    out
}

/// Sets `key` (dotted) in a scenario's table. Only keys the scenario already
/// has can be set, so a typo is an error, not a silently ignored key.
fn set_key(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts = key.split('.').peekable();
    let mut here = table;
    while let Some(part) = parts.next() {
        let known = here.keys().cloned().collect::<Vec<_>>().join(", ");
        let Some(slot) = here.get_mut(part) else {
            return Err(format!(
                "`{key}`: the scenario has no `{part}` here (it has: {known})"
            ));
        };
        if parts.peek().is_none() {
            *slot = value;
            return Ok(());
        }
        here = match slot {
            toml::Value::Table(t) => t,
            _ => return Err(format!("`{key}`: `{part}` is a value, not a table")),
        };
    }
    Err(format!("`{key}`: an empty key"))
}

/// Every combination of the axes, the first axis slowest.
fn product(axes: &toml::Table) -> Result<(Vec<String>, Vec<Vec<toml::Value>>), String> {
    let mut names = Vec::new();
    let mut values = Vec::new();
    for (name, value) in axes {
        // Nested tables are dotted keys (`[axes.params] k2 = [...]`), but a
        // table with `from`/`to` is a range.
        for (name, value) in flatten_axis(name, value) {
            let list = axis_values(&name, &value)?;
            names.push(name);
            values.push(list);
        }
    }
    let total = values
        .iter()
        .try_fold(1usize, |acc, v| acc.checked_mul(v.len()))
        .filter(|&n| n <= MAX_POINTS)
        .ok_or_else(|| format!("more than {MAX_POINTS} points: at most that many in one sweep"))?;
    let mut points = Vec::with_capacity(total);
    for mut index in 0..total {
        let mut point = vec![toml::Value::Boolean(false); values.len()];
        for (slot, list) in values.iter().enumerate().rev() {
            point[slot] = list[index % list.len()].clone();
            index /= list.len();
        }
        points.push(point);
    }
    Ok((names, points))
}

fn flatten_axis(name: &str, value: &toml::Value) -> Vec<(String, toml::Value)> {
    match value {
        toml::Value::Table(t) if !t.contains_key("from") => t
            .iter()
            .flat_map(|(k, v)| flatten_axis(&format!("{name}.{k}"), v))
            .collect(),
        _ => vec![(name.to_string(), value.clone())],
    }
}

/// An axis's values: a list, or `{ from = A, to = B }` (integers, inclusive).
fn axis_values(name: &str, value: &toml::Value) -> Result<Vec<toml::Value>, String> {
    let list = match value {
        toml::Value::Array(list) => list.clone(),
        toml::Value::Table(range) => {
            let bound = |key: &str| {
                range
                    .get(key)
                    .and_then(toml::Value::as_integer)
                    .ok_or_else(|| format!("axis `{name}`: a range needs integer `from` and `to`"))
            };
            let (from, to) = (bound("from")?, bound("to")?);
            if let Some(extra) = range.keys().find(|k| *k != "from" && *k != "to") {
                return Err(format!("axis `{name}`: unknown range key `{extra}`"));
            }
            if to < from || to - from >= MAX_POINTS as i64 {
                return Err(format!(
                    "axis `{name}`: range {from}..={to} is empty or too long"
                ));
            }
            (from..=to).map(toml::Value::Integer).collect()
        }
        _ => {
            return Err(format!(
                "axis `{name}`: a list of values or {{ from = A, to = B }}"
            ));
        }
    };
    if list.is_empty() {
        return Err(format!("axis `{name}` has no values"));
    }
    Ok(list)
}

/// Listed points: every point gives the same keys.
fn listed(points: &[toml::Table]) -> Result<(Vec<String>, Vec<Vec<toml::Value>>), String> {
    let flat: Vec<Vec<(String, toml::Value)>> = points.iter().map(flatten_keys).collect();
    let axes: Vec<String> = flat[0].iter().map(|(k, _)| k.clone()).collect();
    let mut out = Vec::with_capacity(flat.len());
    for (i, point) in flat.into_iter().enumerate() {
        let keys: BTreeMap<String, toml::Value> = point.into_iter().collect();
        let mut values = Vec::with_capacity(axes.len());
        for axis in &axes {
            values.push(keys.get(axis).cloned().ok_or_else(|| {
                format!(
                    "[[points]] {}: no `{axis}` (every point gives the same keys)",
                    i + 1
                )
            })?);
        }
        if keys.len() != axes.len() {
            return Err(format!(
                "[[points]] {}: keys differ from the first point's ({})",
                i + 1,
                axes.join(", ")
            ));
        }
        out.push(values);
    }
    Ok((axes, out))
}

/// A value as a table cell: strings without quotes.
pub struct Display<'a>(pub &'a toml::Value);

impl fmt::Display for Display<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            toml::Value::String(s) => f.write_str(s),
            other => write!(f, "{other}"),
        }
    }
}

/// Keeps letters, digits, `.`, `+` and `-`; anything else becomes `-`.
fn slug(text: &str) -> String {
    text.chars()
        .map(|c| match c {
            'a'..='z' | 'A'..='Z' | '0'..='9' | '.' | '+' | '-' => c,
            _ => '-',
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Spec, SpecError> {
        Spec::parse(text, Path::new("test.toml"))
    }

    #[test]
    fn axes_make_every_combination_first_axis_slowest() {
        let spec = parse("[axes]\nseed = { from = 1, to = 3 }\ntrust = [true, false]\n").unwrap();
        assert_eq!(spec.axes, ["seed", "trust"]);
        assert_eq!(spec.points.len(), 6);
        let names: Vec<String> = (0..6).map(|i| spec.point_name(i)).collect();
        assert_eq!(names[0], "seed-1_trust-true");
        assert_eq!(names[1], "seed-1_trust-false");
        assert_eq!(names[5], "seed-3_trust-false");
    }

    #[test]
    fn a_point_sets_its_keys_on_the_base_scenario() {
        let spec = parse(
            "[set]\nduration = 2.0\n[axes]\nseed = [4]\ntrust = [false]\n\"camera.distractors\" = [2]\n",
        )
        .unwrap();
        let s = spec.scenario(0).unwrap();
        assert_eq!(s.seed, 4);
        assert_eq!(s.duration, 2.0);
        assert!(!s.params.trust_enabled);
        assert_eq!(s.camera.distractors, 2);
        assert_eq!(s.name, Scenario::thesis_fig56().name, "the built-in base");
    }

    #[test]
    fn nested_axis_tables_are_dotted_keys() {
        let spec = parse("[axes.params]\nk2 = [0.01, 0.02]\n").unwrap();
        assert_eq!(spec.axes, ["params.k2"]);
        assert_eq!(spec.scenario(1).unwrap().params.k2, 0.02);
    }

    #[test]
    fn agents_make_a_grid_and_misbehaviour_axes_place_one_misbehaver() {
        let spec =
            parse("[axes]\nagents = [6]\nmode = [\"liar\", \"none\"]\nmisbehaver = [2, 5]\n")
                .unwrap();
        assert_eq!(spec.points.len(), 4);
        let s = spec.scenario(1).unwrap();
        assert_eq!(s.robots.len(), 6);
        assert_eq!(s.misbehaving.len(), 1);
        assert_eq!(s.misbehaving[0].id, 5);
        assert!(
            spec.scenario(2).unwrap().misbehaving.is_empty(),
            "mode none"
        );
        let flag = parse("[axes]\nmisbehave = [\"none\", \"3=silent\"]\n").unwrap();
        assert!(flag.scenario(0).unwrap().misbehaving.is_empty());
        assert_eq!(flag.scenario(1).unwrap().misbehaving[0].id, 3);
    }

    #[test]
    fn listed_points_need_the_same_keys() {
        let spec = parse("[[points]]\nseed = 1\n[[points]]\nseed = 2\n").unwrap();
        assert_eq!(spec.points.len(), 2);
        let err = parse("[[points]]\nseed = 1\n[[points]]\nduration = 2.0\n").unwrap_err();
        assert!(err.to_string().contains("no `seed`"), "{err}");
    }

    #[test]
    fn a_bad_value_fails_its_point_not_the_file() {
        let spec = parse("[axes]\n\"params.v_max\" = [0.2, -1.0]\n").unwrap();
        assert!(spec.scenario(0).is_ok());
        let err = spec.scenario(1).unwrap_err();
        assert!(err.contains("v_max"), "{err}");
    }

    #[test]
    fn the_shipped_sweeps_make_valid_scenarios_at_every_point() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/sweeps");
        let mut files = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let spec = Spec::load(&path).unwrap();
            for i in 0..spec.points.len() {
                spec.scenario(i).unwrap_or_else(|e| {
                    panic!("{}: point {}: {e}", path.display(), spec.point_name(i))
                });
            }
            files += 1;
        }
        assert!(files >= 3, "the shipped sweeps are in {}", dir.display());
    }

    #[test]
    fn unknown_keys_and_bad_files_are_errors_that_say_why() {
        let spec = parse("[axes]\n\"params.no_such\" = [1]\n").unwrap();
        let err = spec.scenario(0).unwrap_err();
        assert!(err.contains("no `no_such`"), "{err}");
        for (text, says) in [
            ("[axes]\nseed = []\n", "no values"),
            ("[axes]\nseed = { from = 5, to = 1 }\n", "empty"),
            ("[axes]\nseed = [1]\n[[points]]\nseed = 2\n", "not both"),
            ("[axes]\nmode = [\"liar\"]\n", "go together"),
            (
                "[axes]\nseed = [1]\n[[plot]]\nfigure = \"collisions\"\nagainst = \"agents\"\n",
                "not an axis",
            ),
            ("[axes]\nseed = { from = 0, to = 1000000 }\n", "too long"),
            (
                "[axes]\na = { from = 1, to = 400 }\nb = { from = 1, to = 400 }\n",
                "more than",
            ),
            ("nme = 1\n", "unknown field"),
            (
                "[base]\nscenario = \"x.toml\"\n[axes]\nagents = [5]\n",
                "cannot be combined",
            ),
        ] {
            let err = parse(text).unwrap_err().to_string();
            assert!(err.contains(says), "{text:?}: {err}");
        }
    }
}
