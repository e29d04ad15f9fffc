//! The `swarm` command line: parse, pick the scenario, run, report.

use crate::sim::{Sim, SimOptions};
use crate::summary::Summary;
use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use swarm_common::linkfault::{Burst, LinkOverride, Partition};
use swarm_common::scenario::{Event, EventKind, Misbehaviour, Scenario};
use swarm_common::snapshot::{RunInfo, RunMode};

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
    /// (Re)generate DIR/report/ (PNG and SVG plots) from DIR/recording.mcap.
    Report(ReportArgs),
    /// Run a sweep file (a base scenario over axes of seeds, sizes, parameters, misbehaviours): one table of results.
    Sweep(SweepArgs),
    /// Fly the thesis's quadrotor (ch. 5.9): summary.json, recording.mcap, report/.
    Quad(QuadArgs),
}

/// `swarm quad`.
#[derive(Debug, Args, Clone)]
pub struct QuadArgs {
    /// Flight settings (TOML: trajectory, duration, wind, imbalance, adapt, seed); flags override.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Wind towards north and east, m/s.
    #[arg(long, value_name = "N,E", value_parser = crate::quad::parse_wind)]
    pub wind: Option<[f64; 2]>,
    /// Weight imbalance: KG at (X, Y) m in body axes.
    #[arg(long, value_name = "KG,X,Y", value_parser = crate::quad::parse_imbalance)]
    pub imbalance: Option<crate::quad::Imbalance>,
    /// Fly the plain PD, without the adaptive actors.
    #[arg(long)]
    pub no_adapt: bool,
    /// Flight time in seconds (default 160, the thesis's two laps).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Replace the outputs of an earlier run in --out DIR (refused otherwise).
    #[arg(long)]
    pub force: bool,
}

/// `swarm sweep`.
#[derive(Debug, Args, Clone)]
pub struct SweepArgs {
    /// The sweep file (TOML; see scenarios/sweeps/).
    pub file: PathBuf,
    /// Directory for the points and results.csv (default: runs/sweep-NAME).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Points run at once (default: the machine's cores).
    #[arg(long, short, value_name = "N", value_parser = clap::value_parser!(u16).range(1..))]
    pub jobs: Option<u16>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `swarm report`.
#[derive(Debug, Args, Clone)]
pub struct ReportArgs {
    /// A run directory (holding recording.mcap) or a recording file.
    pub dir: PathBuf,
    /// Where the plots go (default: report/ beside the recording).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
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
    /// Run these agents (comma-separated ids) on another host, behind a pair of swarm-bridge processes over Zenoh.
    #[arg(long, value_name = "IDS", value_delimiter = ',')]
    pub remote_agents: Vec<swarm_common::AgentId>,
    /// The command prefix that starts a program on the remote host, split on whitespace, e.g. 'ip netns exec NS' or 'ssh HOST' (binaries, scenario and run directory at the same paths there).
    #[arg(long, value_name = "PREFIX", requires = "remote_agents")]
    pub remote_exec: Option<String>,
    /// The remote host's iceoryx2 domain (its processes get SWARM_IPC_DOMAIN=NAME).
    #[arg(long, value_name = "NAME", default_value = crate::run::DEFAULT_REMOTE_DOMAIN, requires = "remote_agents")]
    pub remote_domain: String,
    /// Zenoh endpoint the bridge on this host listens on and the remote one connects to (default: a free port on 127.0.0.1, which only a remote host on this machine's loopback reaches).
    #[arg(long, value_name = "ENDPOINT", requires = "remote_agents")]
    pub bridge_endpoint: Option<String>,
}

/// A loopback endpoint on a port that was free a moment ago.
fn free_loopback_endpoint() -> Result<String> {
    let listener =
        std::net::TcpListener::bind("127.0.0.1:0").context("find a free port for the bridge")?;
    Ok(format!("tcp/{}", listener.local_addr()?))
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
    #[arg(long, value_name = "FILE", conflicts_with = "from")]
    pub scenario: Option<PathBuf>,
    /// Reproduce a recorded run: take the scenario (every parameter and seed) from its recording.mcap.
    #[arg(long, value_name = "RECORDING")]
    pub from: Option<PathBuf>,
    /// Override the scenario's seed.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// N honest robots (ids 1..N) on a grid, robot 1 the leader with a goal across the arena.
    #[arg(long, value_name = "N", conflicts_with_all = ["scenario", "from"])]
    pub agents: Option<usize>,
    /// Override the run length (seconds).
    #[arg(long, value_name = "SECONDS", allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Directory for summary.json (default: runs/RUN_ID).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace the outputs of an earlier run in --out DIR (refused otherwise).
    #[arg(long)]
    pub force: bool,
    /// Hold every trust value at 1 (the no-trust baseline).
    #[arg(long)]
    pub no_trust: bool,
    /// Turn off every part beyond the thesis (proximity sensing and radio reach, safety layer, local field, neighbour links): the thesis's own behaviour.
    #[arg(long)]
    pub thesis_only: bool,
    /// Make robot ID misbehave: forced-path, liar, trust-attack, flood or silent, optionally from SECONDS on (repeatable).
    #[arg(long, value_name = "ID=MODE[@SECONDS]", value_parser = parse_misbehave)]
    pub misbehave: Vec<Misbehaviour>,
    /// SIGKILL robot ID's agent (or the camera-localizer: `localizer@SECONDS`) at SECONDS, exactly between two ticks (repeatable).
    #[arg(long, value_name = "ID@SECONDS", value_parser = parse_kill)]
    pub kill: Vec<Event>,
    /// Start robot ID's agent (or the localizer) again at SECONDS; an agent resumes from its last checkpoint (repeatable).
    #[arg(long, value_name = "ID@SECONDS", value_parser = parse_restart)]
    pub restart: Vec<Event>,
    /// Link faults: lose each peer message with probability P (sets `links.loss`).
    #[arg(long, value_name = "P")]
    pub loss: Option<f64>,
    /// Link faults: bursty Gilbert–Elliott loss, per-tick P(good→bad),P(bad→good)[,loss in bad] (`links.burst`).
    #[arg(long, value_name = "ENTER,LEAVE[,LOSS_BAD]", value_parser = parse_burst)]
    pub burst: Option<Burst>,
    /// Link faults: every peer message arrives TICKS late (`links.delay`).
    #[arg(long, value_name = "TICKS")]
    pub delay: Option<u32>,
    /// Link faults: up to TICKS more delay, uniform per message (`links.jitter`).
    #[arg(long, value_name = "TICKS")]
    pub jitter: Option<u32>,
    /// Link faults: deliver a peer message twice with probability P (`links.duplicate`).
    #[arg(long, value_name = "P")]
    pub duplicate: Option<f64>,
    /// Link faults: hold a peer message one tick, behind the next, with probability P (`links.reorder`).
    #[arg(long, value_name = "P")]
    pub reorder: Option<f64>,
    /// Link faults: cut robots A off from robots B (default: all others) from FROM to UNTIL seconds, e.g. "1,2|3,4,5@5-10" (repeatable).
    #[arg(long, value_name = "A|B@FROM-UNTIL", value_parser = parse_partition)]
    pub partition: Vec<Partition>,
    /// Link faults on some links for a time: FROM and TO a robot id or `*`, keys loss, burst, delay, jitter, duplicate, reorder, e.g. "2->* loss=1@3-6" (`links.override`, repeatable).
    #[arg(long = "link", value_name = "[FROM->TO] KEY=VALUE...[@START-[END]]", value_parser = parse_link_override)]
    pub link_overrides: Vec<LinkOverride>,
    /// Print nothing but errors.
    #[arg(long, short)]
    pub quiet: bool,
    /// Do not write DIR/recording.mcap and DIR/report/.
    #[arg(long)]
    pub no_record: bool,
    /// Also record what every agent is given each tick (its sensor packet and camera fix) on /agent/ID/sensors, for running a filter outside the tool on exactly that data (7 % more file on the default scenario, 80 % more at 200 robots).
    #[arg(long, conflicts_with = "no_record")]
    pub record_sensors: bool,
    /// Serve a live view of the run (`swarm sim` then runs at real time).
    #[arg(long)]
    pub view: bool,
    /// Address of the live view.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:0")]
    pub view_addr: std::net::SocketAddr,
    /// Stream the recording's channels live to Foxglove or Lichtblick (Foxglove WebSocket protocol) on ADDR (default 127.0.0.1:8765; port 0 picks a free one; `swarm sim` then runs at real time).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = FOXGLOVE_ADDR)]
    pub foxglove: Option<std::net::SocketAddr>,
}

/// Where `--foxglove` without an address listens: Foxglove's default port,
/// this host only (the protocol has no authentication).
const FOXGLOVE_ADDR: &str = "127.0.0.1:8765";

impl RunArgs {
    /// The scenario these arguments select, with overrides applied and validated.
    pub fn scenario(&self) -> Result<Scenario> {
        let mut scenario = match (&self.scenario, self.agents, &self.from) {
            (_, _, Some(recording)) => swarm_recording::read_info(recording)?.scenario,
            (Some(path), _, None) => Scenario::load(path)?,
            (None, Some(n), None) => Scenario::grid(n, 1).context("--agents")?,
            (None, None, None) => Scenario::thesis_fig56(),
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
        if self.thesis_only {
            scenario.scaling = swarm_common::scenario::Scaling::thesis_only();
            scenario.trust = swarm_common::scenario::TrustConfig::thesis();
        }
        scenario
            .events
            .extend(self.kill.iter().chain(&self.restart).cloned());
        for m in &self.misbehave {
            scenario.misbehaving.retain(|old| old.id != m.id);
            scenario.misbehaving.push(m.clone());
        }
        let links = &mut scenario.links;
        if let Some(p) = self.loss {
            links.loss = p;
        }
        if let Some(b) = &self.burst {
            links.burst = Some(*b);
        }
        if let Some(d) = self.delay {
            links.delay = d;
        }
        if let Some(j) = self.jitter {
            links.jitter = j;
        }
        if let Some(p) = self.duplicate {
            links.duplicate = p;
        }
        if let Some(p) = self.reorder {
            links.reorder = p;
        }
        links.partitions.extend(self.partition.iter().cloned());
        links.overrides.extend(self.link_overrides.iter().cloned());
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

fn parse_partition(text: &str) -> Result<Partition, String> {
    Partition::parse_flag(text)
}

fn parse_link_override(text: &str) -> Result<LinkOverride, String> {
    LinkOverride::parse_flag(text)
}

fn parse_burst(text: &str) -> Result<Burst, String> {
    Burst::parse_flag(text)
}

fn parse_misbehave(text: &str) -> Result<Misbehaviour, String> {
    Misbehaviour::parse_flag(text)
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let quiet = match &cli.command {
        Command::Sim(a) => a.quiet,
        Command::Run(a) => a.run.quiet,
        _ => false,
    };
    transport::init_terminal_logging(if quiet { "error" } else { "warn" });
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", printable(&format!("{e:#}")));
            ExitCode::FAILURE
        }
    }
}

/// `text` safe to print on a terminal: control characters (escape
/// sequences, carriage returns, bells) from scenario names, paths, ctl
/// replies or error messages are shown escaped, not sent raw. Newlines and
/// tabs stay.
pub fn printable(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() && c != '\n' && c != '\t' {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// What to print for a live view served at `addr` whose local URL is `url`:
/// an unspecified address serves every interface, which the user should
/// know, not only the loopback URL.
pub fn view_announcement(url: &str, addr: std::net::SocketAddr) -> String {
    if addr.ip().is_unspecified() {
        let port = url.trim_end_matches('/').rsplit(':').next().unwrap_or("?");
        format!(
            "{url} (listening on every interface, {}: reachable from other machines at this host's address, port {port})",
            addr.ip()
        )
    } else {
        url.to_string()
    }
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Sim(args) => run_sim(&args),
        Command::Run(args) => run_processes(&args),
        Command::Ps(args) => list_runs(&args),
        Command::Ctl(args) => control(&args),
        Command::Report(args) => report(&args),
        Command::Sweep(args) => sweep(&args),
        Command::Quad(args) => quad(&args),
    }
}

fn sweep(args: &SweepArgs) -> Result<()> {
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, usize::from),
        usize::from,
    );
    let options = crate::sweep::SweepOptions {
        file: args.file.clone(),
        out: args.out.clone(),
        jobs,
        swarm: crate::sweep::this_binary()?,
        progress: !args.quiet,
    };
    let interrupted = crate::sweep::interrupt_flag()?;
    let result = crate::sweep::run(&options, &interrupted)?;
    use crate::sweep::Outcome;
    let failed = result.count(|o| matches!(o, Outcome::Failed(_)));
    let not_run = result.count(|o| *o == Outcome::NotRun);
    if !args.quiet {
        println!(
            "{} points: {} ran, {} reused, {} failed{}; results in {}",
            result.names.len(),
            result.count(|o| *o == Outcome::Ran),
            result.count(|o| *o == Outcome::Reused),
            failed,
            if not_run > 0 {
                format!(", {not_run} not run")
            } else {
                String::new()
            },
            result.out.join(crate::sweep::RESULTS_CSV).display()
        );
    }
    if result.interrupted {
        bail!("interrupted: run the same command again to resume");
    }
    if failed > 0 {
        for (name, o) in result.names.iter().zip(&result.outcomes) {
            if let Outcome::Failed(e) = o {
                eprintln!("point {name}: {e}");
            }
        }
        bail!(
            "{failed} of {} points failed (each one's error is in results.csv)",
            result.names.len()
        );
    }
    Ok(())
}

fn quad(args: &QuadArgs) -> Result<()> {
    let mut flight = match &args.scenario {
        Some(path) => crate::quad::QuadFlight::load(path)?,
        None => crate::quad::QuadFlight::default(),
    };
    flight.wind = args.wind.unwrap_or(flight.wind);
    flight.imbalance = args.imbalance.or(flight.imbalance);
    flight.adapt &= !args.no_adapt;
    flight.duration = args.duration.unwrap_or(flight.duration);
    flight.seed = args.seed.unwrap_or(flight.seed);
    let s = crate::quad::run(&flight, &args.out, args.force)?;
    println!(
        "rms {:.3} m, max {:.3} m, stable {}, neurons +{} -{}: {}",
        s.rms_error,
        s.max_error,
        s.stable,
        s.neurons_added,
        s.neurons_removed,
        args.out.display()
    );
    Ok(())
}

fn report(args: &ReportArgs) -> Result<()> {
    let recording = if args.dir.is_dir() {
        args.dir.join(swarm_recording::RECORDING_FILE)
    } else {
        args.dir.clone()
    };
    let out = args.out.clone().unwrap_or_else(|| {
        recording
            .parent()
            .unwrap_or(Path::new("."))
            .join(REPORT_DIR)
    });
    let written = write_report_from(&recording, &out)?;
    println!("{} files in {}", written, out.display());
    Ok(())
}

/// Draws the plots of a finished run; a failure there is a warning, since
/// the run's results are already written.
fn report_after_run(out: &Path) {
    if let Err(e) = write_report_from(
        &out.join(swarm_recording::RECORDING_FILE),
        &out.join(REPORT_DIR),
    ) {
        tracing::warn!(
            "no report: {e:#} (`swarm report {}` tries again)",
            out.display()
        );
    }
}

/// The plots' directory in a run directory.
pub const REPORT_DIR: &str = "report";

/// Reads `recording` and writes its plots into `out`; returns how many files.
pub fn write_report_from(recording: &Path, out: &Path) -> Result<usize> {
    let run = swarm_recording::read(recording)?;
    if !run.complete {
        tracing::warn!(
            "{} is cut off (the run did not finish): plotting its {} ticks",
            recording.display(),
            run.ticks.len()
        );
    }
    let written = swarm_report::write_report(
        out,
        &run.info,
        &run.ticks,
        &swarm_report::ReportOptions::default(),
    )?;
    Ok(written.len())
}

fn control(args: &CtlArgs) -> Result<()> {
    let request = args.request.join(" ");
    let reply = crate::ctl::request(&args.run_id, &request)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&reply)?);
    } else if let Some(status) = &reply.status {
        print!("{}", printable(&crate::ctl::format_status(status)));
    } else if reply.ok {
        println!("{}", printable(&reply.message));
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
    let text = toml::to_string(&scenario).context("serialise the scenario")?;
    crate::out::prepare(&out, args.force, &text)?;
    let info = RunInfo::new(&run_id, RunMode::Sim, &scenario);
    let outputs = swarm_recording::Outputs {
        file: (!args.no_record).then(|| out.join(swarm_recording::RECORDING_FILE)),
        foxglove: args.foxglove,
    };
    let record_options = swarm_recording::RecordOptions {
        sensors: args.record_sensors,
        ..Default::default()
    };
    let mut recorder = swarm_recording::Recorder::open(&outputs, &info, record_options)?;
    if let Some(addr) = recorder.as_ref().and_then(|r| r.foxglove_addr()) {
        eprintln!("foxglove: ws://{addr} (the run goes at real time)");
    }
    let view = match args.view {
        true => {
            let view = swarm_view::ViewServer::start(args.view_addr, &info)
                .with_context(|| format!("serve the live view on {}", args.view_addr))?;
            // As `swarm run`'s world does: scripts find the page here.
            let url_file = out.join("view-url");
            std::fs::write(&url_file, view.url())
                .with_context(|| format!("write {}", url_file.display()))?;
            eprintln!(
                "live view: {} (the run goes at real time)",
                view_announcement(&view.url(), view.local_addr())
            );
            Some(view)
        }
        false => None,
    };
    let mut progress =
        crate::progress::Progress::new(!args.quiet && std::io::stderr().is_terminal());
    let ticks = scenario.ticks();
    let mut sim = Sim::new(
        &scenario,
        SimOptions {
            run_id,
            snapshots: recorder.is_some() || view.is_some(),
            ..Default::default()
        },
    );
    let started = std::time::Instant::now();
    while sim.tick() < ticks {
        sim.step();
        let tick = sim.tick() - 1;
        if let Some(r) = recorder.as_mut() {
            if r.wants_frame(tick) {
                r.record_frame(&sim.frame())?;
            }
            let (packets, fixes, alive) = sim.sensors_given();
            r.record_sensors(tick, packets, fixes, alive)?;
            r.record(sim.snapshot().expect("snapshots on"))?;
        }
        if let Some(v) = &view {
            v.publish(sim.snapshot().expect("snapshots on"));
        }
        if view.is_some() || args.foxglove.is_some() {
            // A live view of a run that is over in a blink shows nothing.
            let due = started + std::time::Duration::from_secs_f64(sim.tick() as f64 * scenario.dt);
            std::thread::sleep(due.saturating_duration_since(std::time::Instant::now()));
        }
        progress.update(sim.tick(), ticks, scenario.dt);
    }
    progress.clear();
    let result = sim.finish();
    if let Some(v) = view {
        v.shutdown();
    }
    let path = write_summary(&out, &result.summary)?;
    if let Some(r) = recorder {
        r.finish()?;
    }
    if outputs.file.is_some() {
        report_after_run(&out);
    }
    if !args.quiet {
        print_summary(&result.summary, &path);
    }
    Ok(())
}

fn list_runs(args: &PsArgs) -> Result<()> {
    let runs = crate::registry::Registry::open_existing()?
        .map(|r| r.running())
        .unwrap_or_default();
    if args.quiet {
        for r in &runs {
            println!("{}", r.run_id);
        }
        return Ok(());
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
            printable(&r.mode),
            r.agents,
            printable(&r.out.display().to_string())
        );
    }
    Ok(())
}

fn run_processes(args: &MultiProcessArgs) -> Result<()> {
    let scenario = args.run.scenario()?;
    let run_id = match &args.run_id {
        Some(id) => transport::RunId::new(id)?,
        None => transport::RunId::new(new_run_id("run"))?,
    };
    let binaries = crate::run::Binaries::find(args.bin_dir.as_deref())?;
    let remote = match args.remote_agents.as_slice() {
        [] => None,
        ids => {
            let bridge = binaries.bridge()?;
            let endpoint = match &args.bridge_endpoint {
                Some(e) => e.clone(),
                None => free_loopback_endpoint()?,
            };
            Some(crate::run::RemoteAgents::new(
                ids,
                &scenario.agent_ids(),
                args.remote_exec.as_deref(),
                &args.remote_domain,
                endpoint,
                bridge,
            )?)
        }
    };
    let out = args
        .run
        .out
        .clone()
        .unwrap_or_else(|| Path::new("runs").join(run_id.as_str()));
    let mode = match args.mode {
        Mode::Lockstep => RunMode::Lockstep,
        Mode::Realtime => RunMode::Realtime,
    };
    // Claimed before anything is written, so a run id in use is refused
    // without touching that run's files.
    let registry = crate::registry::Registry::open_default()?;
    let _registration = registry.register(&crate::registry::entry_for_this_process(
        run_id.as_str(),
        mode.as_str(),
        scenario.robots.len(),
        &out,
    ))?;
    // The resolved scenario goes beside the results, so the run can be
    // repeated with `--scenario DIR/scenario.toml`.
    let text = toml::to_string(&scenario).context("serialise the scenario")?;
    crate::out::prepare(&out, args.run.force, &text)?;
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&interrupted))?;
    }
    if !args.run.quiet {
        eprintln!(
            "run {} ({mode}): {} agents, logs in {}",
            run_id.as_str(),
            scenario.robots.len(),
            out.join("logs").display()
        );
    }
    let run_id_text = &run_id.as_str().to_string();
    let options = crate::run::RunOptions {
        run_id: run_id.clone(),
        mode,
        out: out.clone(),
        binaries,
        progress: !args.run.quiet && std::io::stderr().is_terminal(),
        record: !args.run.no_record,
        record_sensors: args.run.record_sensors,
        view: args.run.view.then_some(args.run.view_addr),
        foxglove: args.run.foxglove,
        ctl_socket: registry.socket_path(run_id_text),
        remote,
    };
    let summary = crate::run::run(&scenario, &options, &interrupted)?;
    let path = write_summary(&out, &summary)?;
    if options.record {
        report_after_run(&out);
    }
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
        printable(&s.scenario),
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
    let goal = s
        .leader_goal_distance_m
        .map_or("holds formation".into(), |d| {
            format!("{d:.3} m from its goal")
        });
    let groups = match s.groups_at_end {
        1 => "connected".to_string(),
        k => format!("in {k} groups"),
    };
    println!("  at the end: leader {goal}, the swarm {groups}");
    println!(
        "  peer messages {:.2} per agent per tick   dropped unsolicited {}  stale {}  invalid {}   max in/out degree {}/{}",
        per_agent_tick,
        s.messages.dropped_unsolicited,
        s.messages.dropped_stale,
        s.messages.rejected_invalid,
        s.max_in_degree,
        s.max_out_degree
    );
    let m = &s.messages;
    if m.lost + m.delayed + m.duplicated + m.partitioned > 0 {
        println!(
            "  link faults: lost {}  delayed {}  duplicated {}  partitioned {}",
            m.lost, m.delayed, m.duplicated, m.partitioned
        );
    }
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
    for d in &s.detection {
        println!(
            "  detection of {} ({}): caught by {} honest {} ({} came near){}, distrusted at the end by {}",
            d.id,
            d.mode,
            d.caught,
            if d.caught == 1 { "robot" } else { "robots" },
            d.observers,
            d.time_to_detect_s
                .map_or(String::new(), |t| format!(" (first after {t:.1} s)")),
            d.distrusted_at_end,
        );
        println!(
            "    endangered {} (caught within 1 s of the near miss: {})   sensed by {} (distrusting at the end: {})   contacts {}",
            d.observers_endangered,
            d.endangered_caught_within_1s,
            d.observers_sensed,
            d.sensed_distrusted_at_end,
            d.contacts,
        );
        if d.needed_by > 0 || d.noticed_by > 0 {
            println!(
                "    needed by {} (asked it, no answer for ≥ 2 s)   noticed by {}{}",
                d.needed_by,
                d.noticed_by,
                d.time_to_notice_s.map_or(String::new(), |t| format!(
                    " (at worst {t:.2} s after the first unanswered request)"
                )),
            );
        }
    }
    if !s.misbehaving.is_empty() {
        println!(
            "  honest pairs in distrust (false positives) {} at the end, {} at some time",
            s.false_positive_pairs, s.false_positive_pairs_any_time
        );
    }
    if s.unanswered_honest_pairs > 0 {
        println!(
            "  honest pairs left unanswered long enough to look unresponsive {}",
            s.unanswered_honest_pairs
        );
    }
    use swarm_common::results::EventKind as Recorded;
    let count = |kind: Recorded| s.events.iter().filter(|e| e.kind == kind).count();
    if !s.events.is_empty() || !s.supervision.is_empty() {
        let failed: Vec<String> = s
            .supervision
            .iter()
            .filter(|r| r.failed)
            .map(|r| r.id.to_string())
            .collect();
        println!(
            "  kills {}  restarts {} (by the supervisor {})  rejoins {}  lost {}  hung {}  failed: {}",
            count(Recorded::Kill),
            count(Recorded::Restart),
            s.supervision.iter().map(|r| r.restarts).sum::<u32>(),
            count(Recorded::Rejoin),
            count(Recorded::Lost),
            count(Recorded::Hung),
            if failed.is_empty() {
                "none".into()
            } else {
                failed.join(", ")
            }
        );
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
    println!("  summary: {}", printable(&path.display().to_string()));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escape_sequences_are_shown_not_sent() {
        assert_eq!(printable("a\u{1b}[2Jb\rc\u{7}"), "a\\u{1b}[2Jb\\rc\\u{7}");
        assert_eq!(
            printable("line one\n\tline two ü"),
            "line one\n\tline two ü"
        );
    }

    #[test]
    fn an_unspecified_view_address_is_announced_as_every_interface() {
        let any: std::net::SocketAddr = "0.0.0.0:0".parse().unwrap();
        let text = view_announcement("http://127.0.0.1:8123/", any);
        assert!(
            text.starts_with("http://127.0.0.1:8123/ (listening on every interface"),
            "{text}"
        );
        assert!(text.contains("port 8123"), "{text}");
        let local: std::net::SocketAddr = "127.0.0.1:0".parse().unwrap();
        assert_eq!(
            view_announcement("http://127.0.0.1:8123/", local),
            "http://127.0.0.1:8123/"
        );
    }
}
