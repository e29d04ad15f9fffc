//! Behaviour of `write_report` on synthetic runs built here: robots on known
//! paths, one of them misbehaving, trust values that drop and recover.

use super::*;
use crate::figures::HIGHLIGHT;
use std::collections::HashSet;
use swarm_common::RobotState;
use swarm_common::results::{AgentCounters, EventKind, EventRecord};
use swarm_common::robot_type::RobotKind;
use swarm_common::scenario::{Misbehaviour, MisbehaviourMode, RobotSpec, Scenario, Target};
use swarm_common::snapshot::AgentSnapshot;

const TICKS: u64 = 60;
const DT: f64 = 0.05;
/// Robot 3's agent is dead for these ticks.
const DEAD: std::ops::Range<u64> = 20..30;

fn scenario(misbehaving: bool) -> Scenario {
    let mut s = Scenario {
        name: "synthetic".into(),
        dt: DT,
        duration: TICKS as f64 * DT,
        ..Scenario::default()
    };
    s.robots = (1..=3)
        .map(|id| RobotSpec {
            id,
            kind: RobotKind::Small,
            start: [0.5 * f64::from(id), 1.0, 0.0],
        })
        .collect();
    if misbehaving {
        s.misbehaving = vec![Misbehaviour::new(1, MisbehaviourMode::ForcedPath, 0.5)];
    }
    s
}

/// Robot 1 crosses the arena diagonally; robots 2 and 3 circle their starts.
fn truth(id: u32, tick: u64) -> RobotState {
    let t = tick as f64 * DT;
    match id {
        1 => RobotState::at_rest(0.2 + 0.8 * t, 0.2 + 0.6 * t, 0.6),
        _ => {
            let centre = 0.5 * f64::from(id);
            RobotState::at_rest(centre + 0.2 * t.cos(), 1.0 + 0.2 * t.sin(), t)
        }
    }
}

fn ticks(scenario: &Scenario) -> Vec<TickSnapshot> {
    let ids = scenario.agent_ids();
    (0..TICKS)
        .map(|tick| {
            let truth: Vec<RobotState> = ids.iter().map(|&id| truth(id, tick)).collect();
            let agents = ids
                .iter()
                .enumerate()
                .map(|(i, &id)| {
                    (!(id == 3 && DEAD.contains(&tick))).then(|| {
                        let mut estimate = truth[i];
                        estimate.x += 0.001 * (1.0 + (tick as f64).sin());
                        // Trust in robot 1 falls to −1 over the first half and recovers.
                        let phase = tick as f64 / TICKS as f64;
                        let in_robot_1 =
                            (1.0 - 4.0 * phase).max(-1.0) + (phase - 0.5).max(0.0) * 4.0;
                        let trust = ids
                            .iter()
                            .map(|&target| match target {
                                _ if target == id => 1.0,
                                1 => in_robot_1.clamp(-1.0, 1.0),
                                _ => 0.8 + 0.1 * (tick as f64 * 0.3 + f64::from(id)).sin(),
                            })
                            .collect();
                        AgentSnapshot {
                            mode: (id == 1).then(|| "forced-path".to_string()),
                            estimate,
                            hops: 1,
                            trust,
                            predictability: vec![1.0; ids.len()],
                            peer_estimates: truth.clone(),
                            asked: ids.iter().copied().filter(|&o| o != id).take(1).collect(),
                            sent_to: ids.iter().copied().filter(|&o| o != id).collect(),
                            counters: AgentCounters::default(),
                        }
                    })
                })
                .collect();
            let events = match tick {
                20 => vec![EventRecord::new(tick, EventKind::Kill, Target::Agent(3))],
                30 => vec![EventRecord::new(tick, EventKind::Restart, Target::Agent(3))],
                _ => Vec::new(),
            };
            TickSnapshot {
                tick,
                time_s: tick as f64 * DT,
                truth,
                agents,
                events,
                contacts: Vec::new(),
            }
        })
        .collect()
}

fn run(misbehaving: bool) -> (RunInfo, Vec<TickSnapshot>) {
    let scenario = scenario(misbehaving);
    let ticks = ticks(&scenario);
    (
        RunInfo::new("test-run", swarm_common::snapshot::RunMode::Sim, &scenario),
        ticks,
    )
}

fn small() -> ReportOptions {
    ReportOptions {
        width: 480,
        height: 320,
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("swarm-report-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

struct Decoded {
    width: u32,
    height: u32,
    colours: HashSet<[u8; 3]>,
}

fn decode_png(path: &Path) -> Decoded {
    let file = std::fs::File::open(path).unwrap();
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut pixels).unwrap();
    assert_eq!(frame.color_type, png::ColorType::Rgb, "{}", path.display());
    let colours = pixels[..frame.buffer_size()]
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    Decoded {
        width: frame.width,
        height: frame.height,
        colours,
    }
}

const ALL_FIGURES: [&str; 6] = [
    "trajectories",
    "trust-in-misbehaving",
    "trust-honest",
    "min-distance",
    "links",
    "ekf-error",
];

#[test]
fn every_figure_is_written_as_a_png_of_the_chosen_size_and_an_svg_with_labels() {
    let (info, ticks) = run(true);
    let dir = temp_dir("all");
    let written = write_report(&dir, &info, &ticks, &small()).unwrap();

    let expected: Vec<PathBuf> = ALL_FIGURES
        .iter()
        .flat_map(|name| ["png", "svg"].map(|ext| dir.join(format!("{name}.{ext}"))))
        .collect();
    assert_eq!(written, expected);

    for name in ALL_FIGURES {
        let png = decode_png(&dir.join(format!("{name}.png")));
        assert_eq!((png.width, png.height), (480, 320), "{name}");
        // Lines, anti-aliased text and fills give many colours; a blank or
        // failed render has one or two.
        assert!(
            png.colours.len() > 50,
            "{name}: {} colours",
            png.colours.len()
        );

        let svg = std::fs::read_to_string(dir.join(format!("{name}.svg"))).unwrap();
        let root = svg
            .find("<svg")
            .unwrap_or_else(|| panic!("{name}: no <svg"));
        assert!(
            svg[..root].trim().is_empty() || svg.starts_with("<?xml"),
            "{name}"
        );
        assert!(svg.trim_end().ends_with("</svg>"), "{name}");
        assert!(svg.contains("<text"), "{name}");
        let axis = if name == "trajectories" {
            "x (m)"
        } else {
            "time (s)"
        };
        assert!(svg.contains(axis), "{name}: no axis label {axis:?}");
    }
    let trajectories = decode_png(&dir.join("trajectories.png"));
    let [r, g, b] = [HIGHLIGHT.0, HIGHLIGHT.1, HIGHLIGHT.2];
    assert!(trajectories.colours.contains(&[r, g, b]));
    let svg = std::fs::read_to_string(dir.join("trust-in-misbehaving.svg")).unwrap();
    assert!(
        svg.contains("robot → robot: caught") && svg.contains("2 → 1: "),
        "legend names observer, target and whether it caught it"
    );
    let svg = std::fs::read_to_string(dir.join("links.svg")).unwrap();
    assert!(
        svg.contains("kill 3") && svg.contains("restart 3"),
        "event markers"
    );
    let svg = std::fs::read_to_string(dir.join("trust-honest.svg")).unwrap();
    assert!(
        svg.contains("(2 ordered pairs, 0 below 0 at some time)"),
        "robots 2 and 3 trust each other throughout"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn without_misbehaving_robots_there_is_no_red_and_no_trust_in_misbehaving_figure() {
    let (info, ticks) = run(false);
    let dir = temp_dir("honest");
    let written = write_report(&dir, &info, &ticks, &small()).unwrap();
    assert_eq!(written.len(), 2 * (ALL_FIGURES.len() - 1));
    assert!(!dir.join("trust-in-misbehaving.png").exists());
    let trajectories = decode_png(&dir.join("trajectories.png"));
    let [r, g, b] = [HIGHLIGHT.0, HIGHLIGHT.1, HIGHLIGHT.2];
    assert!(!trajectories.colours.contains(&[r, g, b]));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn honest_pairs_that_distrusted_each_other_are_counted_forgiven_or_not() {
    // Without a misbehaving robot, robot 1 is honest and robots 2 and 3
    // distrust it in mid-run, then forgive it.
    let (info, ticks) = run(false);
    let series = RunSeries::new(&info, &ticks).unwrap();
    assert_eq!(series.honest_pairs, 6);
    assert_eq!(series.honest_pairs_distrusted, 2);
    let (info, ticks) = run(true);
    assert_eq!(
        RunSeries::new(&info, &ticks)
            .unwrap()
            .honest_pairs_distrusted,
        0
    );
}

#[test]
fn a_dead_agent_leaves_gaps_not_zeros() {
    let (info, ticks) = run(true);
    let series = RunSeries::new(&info, &ticks).unwrap();
    let robot_3 = 2;
    let gap = |track: &series::Track| {
        assert_eq!(track.segments.len(), 2);
        let before = track.segments[0].last().unwrap().0;
        let after = track.segments[1][0].0;
        assert!((before - 19.0 * DT).abs() < 1e-9, "{before}");
        assert!((after - 30.0 * DT).abs() < 1e-9, "{after}");
    };
    gap(&series.ekf_error_mm[robot_3]);
    let curve = series
        .trust_in_misbehaving
        .iter()
        .find(|c| c.observer == robot_3)
        .unwrap();
    gap(&curve.track);
    // Robot 2 still reports its trust in robot 3, so the honest band goes on.
    assert_eq!(series.trust_honest.segments.len(), 1);
    // Links are counted over the live agents, so they continue.
    assert_eq!(series.in_links.segments.len(), 1);
    let at = |t: &series::Track, tick: usize| t.segments[0][tick].1;
    assert_eq!(at(&series.out_links, 10), 6.0);
    assert_eq!(at(&series.out_links, 25), 4.0);
    // The closest pair: robot 1 is at the start (0.2, 0.2), robot 2 at (1.2, 1.0).
    let expected = (1.0f64).hypot(0.8);
    assert!((at(&series.min_distance_honest_misbehaving, 0) - expected).abs() < 1e-9);
}

/// Lost and cut messages per tick come from the receivers' cumulative
/// counters; a restarted agent's counters start again at 0.
#[test]
fn link_faults_are_counted_per_tick_in_the_links_figure() {
    let (info, mut ticks) = run(true);
    let series = RunSeries::new(&info, &ticks).unwrap();
    assert!(
        series
            .faulted_links
            .segments
            .iter()
            .flatten()
            .all(|&(_, y)| y == 0.0),
        "a perfect radio loses nothing"
    );
    // Robot 2 loses 2 messages a tick; robot 3 one a tick and is restarted.
    for (tick, t) in ticks.iter_mut().enumerate() {
        let tick = tick as u64;
        if let Some(a) = t.agents[1].as_mut() {
            a.counters.lost = 2 * tick;
        }
        if let Some(a) = t.agents[2].as_mut() {
            let since = if tick >= 30 { tick - 30 } else { tick };
            a.counters.partitioned = since;
        }
    }
    let series = RunSeries::new(&info, &ticks).unwrap();
    let at = |tick: usize| series.faulted_links.segments[0][tick].1;
    assert_eq!((at(5), at(25), at(30), at(35)), (3.0, 2.0, 2.0, 3.0));
    let dir = temp_dir("faults");
    write_report(&dir, &info, &ticks, &small()).unwrap();
    let svg = std::fs::read_to_string(dir.join("links.svg")).unwrap();
    assert!(
        svg.contains("messages lost or cut"),
        "shown when there are faults"
    );
    std::fs::remove_dir_all(&dir).unwrap();
    let (info, ticks) = run(true);
    let dir = temp_dir("no-faults");
    write_report(&dir, &info, &ticks, &small()).unwrap();
    let svg = std::fs::read_to_string(dir.join("links.svg")).unwrap();
    assert!(!svg.contains("messages lost or cut"), "and only then");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn no_ticks_is_an_error_and_creates_nothing() {
    let (info, _) = run(true);
    let dir = temp_dir("empty");
    let e = write_report(&dir, &info, &[], &small()).unwrap_err();
    assert!(matches!(e, ReportError::NoTicks), "{e}");
    assert!(e.to_string().contains("no ticks"), "{e}");
    assert!(!dir.exists());
}

#[test]
fn a_directory_that_cannot_be_created_is_named_in_the_error() {
    let (info, ticks) = run(true);
    let base = temp_dir("blocked");
    std::fs::create_dir_all(&base).unwrap();
    let file = base.join("not-a-directory");
    std::fs::write(&file, b"").unwrap();
    let dir = file.join("report");
    let e = write_report(&dir, &info, &ticks, &small()).unwrap_err();
    assert!(matches!(e, ReportError::CreateDir { .. }), "{e}");
    assert!(e.to_string().contains(&dir.display().to_string()), "{e}");
    std::fs::remove_dir_all(&base).unwrap();
}

#[test]
fn a_file_that_cannot_be_written_is_named_in_the_error() {
    let (info, ticks) = run(true);
    let dir = temp_dir("occupied");
    // A directory where the figure should go makes the write fail even as root.
    let occupied = dir.join("trajectories.png");
    std::fs::create_dir_all(&occupied).unwrap();
    let e = write_report(&dir, &info, &ticks, &small()).unwrap_err();
    assert!(matches!(e, ReportError::Write { .. }), "{e}");
    assert!(
        e.to_string().contains(&occupied.display().to_string()),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn inconsistent_snapshots_and_sizes_are_errors() {
    let (info, mut ticks) = run(true);
    ticks[7].truth.pop();
    let e = write_report(&temp_dir("short"), &info, &ticks, &small()).unwrap_err();
    assert!(e.to_string().contains("tick 7 has 2 robot states"), "{e}");

    let (info, ticks) = run(true);
    let tiny = ReportOptions {
        width: 10,
        height: 10,
    };
    let e = write_report(&temp_dir("tiny"), &info, &ticks, &tiny).unwrap_err();
    assert!(matches!(e, ReportError::InvalidSize { .. }), "{e}");
}

#[test]
fn a_trust_curve_says_when_it_caught_and_whether_it_forgave() {
    use crate::series::{Track, TrustCurve};
    let curve = |values: &[f64]| {
        let mut track = Track::default();
        for (k, &v) in values.iter().enumerate() {
            track.push(k as f64 * 0.5, Some(v));
        }
        TrustCurve {
            observer: 1,
            target: 0,
            track,
        }
    };
    assert_eq!(
        curve(&[1.0, 0.5, -0.2, 0.4, 1.0]).verdict(),
        "at 1.0 s, forgiven"
    );
    assert_eq!(curve(&[1.0, -0.5, -1.0]).verdict(), "at 0.5 s, kept");
    assert_eq!(curve(&[1.0, 0.1, 0.9]).verdict(), "not caught");
    assert_eq!(
        curve(&[1.0, 1.0, 0.0, 0.0]).verdict(),
        "not caught, held at 0 from 1.0 s"
    );
}
