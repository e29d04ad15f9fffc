//! The `swarm` command line: parse, pick the scenario, run, report.

use crate::sim::{self, SimOptions};
use crate::summary::Summary;
use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use swarm_common::scenario::{Event, EventKind, Misbehaviour, Scenario};

#[derive(Debug, Parser)]
#[command(
    name = "swarm",
    version,
    about = "Launch, perturb and measure N-robot swarms with trust-weighted communication"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scenario in one process (the deterministic reference run).
    Sim(RunArgs),
    /// List running swarms (`swarm run`s on this machine).
    Ps(PsArgs),
    /// Run a scenario as separate processes (world, camera-localizer, one agent per robot) over iceoryx2.
    Run(MultiProcessArgs),
    /// Control a running swarm: status, kill ID|localizer|world, restart ID|localizer, misbehave ID MODE, honest ID, stop.
    Ctl(CtlArgs),
}

/// `swarm ctl`.
#[derive(Debug, Args, Clone)]
pub struct CtlArgs {
    /// The swarm's run id (`swarm ps` lists them).
    pub run_id: String,
    /// status | kill ID|localizer|world | restart ID|localizer | misbehave ID MODE | honest ID | stop
    #[arg(required = true, num_args = 1..)]
    pub request: Vec<String>,
    /// Print the answer as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `swarm run`: the scenario flags plus how to run the processes.
#[derive(Debug, Args, Clone)]
pub struct MultiProcessArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// lockstep: deterministic, as fast as the machine allows; realtime: 20 Hz on the wall clock.
    #[arg(long, value_enum, default_value = "lockstep")]
    pub mode: Mode,
    /// Directory holding the world, camera-localizer and agent binaries (default: next to swarm).
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
    /// Run id (default: generated); it prefixes every shared-memory service of the run.
    #[arg(long)]
    pub run_id: Option<String>,
}

/// `swarm ps`.
#[derive(Debug, Args, Clone)]
pub struct PsArgs {
    /// Print only the run ids, one per line.
    #[arg(short, long)]
    pub quiet: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Lockstep,
    Realtime,
}

/// Which scenario to run and where results go.
#[derive(Debug, Args, Clone)]
pub struct RunArgs {
    /// Scenario file (TOML). Without it: the built-in thesis Figures 56–59 experiment, or a grid with --agents.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Override the scenario's seed.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// N honest robots (ids 1..N) on a grid, robot 1 the leader with a goal across the arena.
    #[arg(long, value_name = "N", conflicts_with = "scenario")]
    pub agents: Option<usize>,
    /// Override the run length (seconds).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Directory for summary.json (default: runs/RUN_ID).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Hold every trust value at 1 (the no-trust baseline).
    #[arg(long)]
    pub no_trust: bool,
    /// Make robot ID misbehave: forced-path, liar, trust-attack, flood or silent, optionally from SECONDS on (repeatable).
    #[arg(long, value_name = "ID=MODE[@SECONDS]", value_parser = parse_misbehave)]
    pub misbehave: Vec<Misbehaviour>,
    /// SIGKILL robot ID's agent (or the camera-localizer: `localizer@SECONDS`) at SECONDS, exactly between two ticks (repeatable).
    #[arg(long, value_name = "ID@SECONDS", value_parser = parse_kill)]
    pub kill: Vec<Event>,
    /// Start robot ID's agent (or the localizer) again at SECONDS; an agent resumes from its last checkpoint (repeatable).
    #[arg(long, value_name = "ID@SECONDS", value_parser = parse_restart)]
    pub restart: Vec<Event>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

impl RunArgs {
    /// The scenario these arguments select, with overrides applied and validated.
    pub fn scenario(&self) -> Result<Scenario> {
        let mut scenario = match (&self.scenario, self.agents) {
            (Some(path), _) => Scenario::load(path)?,
            (None, Some(n)) => Scenario::grid(n, 1).context("--agents")?,
            (None, None) => Scenario::thesis_fig56(),
        };
        if let Some(seed) = self.seed {
            scenario.seed = seed;
        }
        if let Some(duration) = self.duration {
            if !(duration.is_finite() && duration > 0.0) {
                bail!("--duration must be a number of seconds > 0 (got {duration})");
            }
            scenario.duration = duration;
        }
        if self.no_trust {
            scenario.params.trust_enabled = false;
        }
        scenario
            .events
            .extend(self.kill.iter().chain(&self.restart).cloned());
        for m in &self.misbehave {
            scenario.misbehaving.retain(|old| old.id != m.id);
            scenario.misbehaving.push(m.clone());
        }
        scenario.validate(Path::new("command line"), None)?;
        Ok(scenario)
    }
}

fn parse_kill(text: &str) -> Result<Event, String> {
    Event::parse_flag(EventKind::Kill, text)
}

fn parse_restart(text: &str) -> Result<Event, String> {
    Event::parse_flag(EventKind::Restart, text)
}

fn parse_misbehave(text: &str) -> Result<Misbehaviour, String> {
    Misbehaviour::parse_flag(text)
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sim(args) => run_sim(&args),
        Command::Run(args) => run_processes(&args),
        Command::Ps(args) => {
            list_runs(&args);
            Ok(())
        }
        Command::Ctl(args) => control(&args),
    }
}

fn control(args: &CtlArgs) -> Result<()> {
    let request = args.request.join(" ");
    let reply = crate::ctl::request(&args.run_id, &request)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&reply)?);
    } else if let Some(status) = &reply.status {
        print!("{}", crate::ctl::format_status(status));
    } else if reply.ok {
        println!("{}", reply.message);
    }
    if !reply.ok {
        bail!("{}: {}", args.run_id, reply.message);
    }
    Ok(())
}

fn new_run_id(prefix: &str) -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!("{prefix}-{secs}-{}", std::process::id())
}

fn run_sim(args: &RunArgs) -> Result<()> {
    let scenario = args.scenario()?;
    let run_id = new_run_id("sim");
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("runs").join(&run_id));
    // Fail before the run, not after it, if results cannot be written.
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let mut progress = Progress::new(!args.quiet && std::io::stderr().is_terminal());
    let result = sim::run(
        &scenario,
        SimOptions {
            run_id,
            ..Default::default()
        },
        |done, all| progress.update(done, all, scenario.dt),
    );
    progress.clear();
    let path = write_summary(&out, &result.summary)?;
    if !args.quiet {
        print_summary(&result.summary, &path);
    }
    Ok(())
}

fn list_runs(args: &PsArgs) {
    let runs = crate::registry::running();
    if args.quiet {
        for r in &runs {
            println!("{}", r.run_id);
        }
        return;
    }
    println!(
        "{:<40} {:>8} {:<9} {:>6}  OUT",
        "RUN ID", "PID", "MODE", "AGENTS"
    );
    for r in &runs {
        println!(
            "{:<40} {:>8} {:<9} {:>6}  {}",
            r.run_id,
            r.pid,
            r.mode,
            r.agents,
            r.out.display()
        );
    }
}

fn run_processes(args: &MultiProcessArgs) -> Result<()> {
    let scenario = args.run.scenario()?;
    let run_id = match &args.run_id {
        Some(id) => transport::RunId::new(id)?,
        None => transport::RunId::new(new_run_id("run"))?,
    };
    let binaries = crate::run::Binaries::find(args.bin_dir.as_deref())?;
    let out = args
        .run
        .out
        .clone()
        .unwrap_or_else(|| Path::new("runs").join(run_id.as_str()));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&interrupted))?;
    }
    let mode = match args.mode {
        Mode::Lockstep => "lockstep",
        Mode::Realtime => "realtime",
    };
    if !args.run.quiet {
        eprintln!(
            "run {} ({mode}): {} agents, logs in {}",
            run_id.as_str(),
            scenario.robots.len(),
            out.join("logs").display()
        );
    }
    let options = crate::run::RunOptions {
        run_id,
        mode,
        out: out.clone(),
        binaries,
        progress: !args.run.quiet && std::io::stderr().is_terminal(),
    };
    let summary = crate::run::run(&scenario, &options, &interrupted)?;
    let path = write_summary(&out, &summary)?;
    if !args.run.quiet {
        print_summary(&summary, &path);
    }
    Ok(())
}

/// Writes `DIR/summary.json` atomically.
pub fn write_summary(dir: &Path, summary: &Summary) -> Result<PathBuf> {
    let path = dir.join("summary.json");
    crate::summary::write_json(&path, summary)
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(path)
}

fn print_summary(s: &Summary, path: &Path) {
    let n = s.agent_ids.len();
    let per_agent_tick = s.messages.peer_sent as f64 / (n.max(1) as f64 * s.ticks.max(1) as f64);
    println!(
        "{} ({}): {} agents, {} ticks ({:.1} s simulated) in {:.2} s ({:.0}× real time)",
        s.scenario,
        s.mode,
        n,
        s.ticks,
        s.ticks as f64 * s.dt,
        s.wall_time_s,
        s.speed_x_realtime
    );
    let min_d = s
        .min_distance_m
        .map_or("n/a".into(), |d| format!("{d:.3} m"));
    println!(
        "  honest collisions {}  (any {})  min honest distance {}",
        s.collisions, s.collisions_any, min_d
    );
    println!(
        "  EKF position RMSE {:.1} mm   fixes fused {} rejected {}",
        s.ekf_position_rmse_m * 1000.0,
        s.messages.fixes_fused,
        s.messages.fixes_rejected
    );
    println!(
        "  peer messages {:.2} per agent per tick   dropped unsolicited {}  invalid {}   max in/out degree {}/{}",
        per_agent_tick,
        s.messages.dropped_unsolicited,
        s.messages.rejected_invalid,
        s.max_in_degree,
        s.max_out_degree
    );
    for &m in &s.misbehaving {
        let Some(col) = s.agent_ids.iter().position(|&id| id == m) else {
            continue;
        };
        let row: Vec<String> = s
            .agent_ids
            .iter()
            .enumerate()
            .filter(|(i, id)| **id != m && !s.misbehaving.contains(id) && *i < s.trust_min.len())
            .map(|(i, id)| {
                format!(
                    "{id}: {:+.2}/{:+.2}",
                    s.trust_min[i][col], s.trust_final[i][col]
                )
            })
            .collect();
        println!("  trust in misbehaving {m} (min/final): {}", row.join("  "));
    }
    if s.mode == "realtime" {
        let slots = (n.max(1) as u64 * s.ticks.max(1)) as f64;
        println!(
            "  deadline misses {} ({:.2} % of agent ticks)",
            s.deadline_misses,
            100.0 * s.deadline_misses as f64 / slots
        );
    }
    println!("  ground truth sha256 {}", s.ground_truth_sha256);
    println!("  summary: {}", path.display());
}

/// A one-line progress indication on a terminal, redrawn at most 5 times a second.
struct Progress {
    enabled: bool,
    started: std::time::Instant,
    last_draw: Option<std::time::Instant>,
}

impl Progress {
    fn new(enabled: bool) -> Self {
        Self {
            enabled,
            started: std::time::Instant::now(),
            last_draw: None,
        }
    }

    fn update(&mut self, done: u64, all: u64, dt: f64) {
        if !self.enabled
            || self
                .last_draw
                .is_some_and(|t| t.elapsed().as_millis() < 200)
        {
            return;
        }
        self.last_draw = Some(std::time::Instant::now());
        let elapsed = self.started.elapsed().as_secs_f64();
        let speed = if elapsed > 0.0 {
            done as f64 * dt / elapsed
        } else {
            0.0
        };
        let eta = if done > 0 {
            elapsed * (all - done) as f64 / done as f64
        } else {
            0.0
        };
        eprint!(
            "\r  tick {done}/{all} ({:.0}%)  {:.1} s simulated  {speed:.0}x real time  ETA {eta:.0} s ",
            100.0 * done as f64 / all.max(1) as f64,
            done as f64 * dt
        );
        let _ = std::io::stderr().flush();
    }

    fn clear(&self) {
        if self.enabled && self.last_draw.is_some() {
            eprint!("\r\x1b[2K");
        }
    }
}
