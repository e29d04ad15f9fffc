//! The localizer process: for every frame the world announces, it reads the
//! pixels in place in shared memory, locates the lit LED and publishes the
//! fix (or "no fix") for the robot whose LED was lit, then tells the world
//! the frame is done.

use anyhow::{Context, Result};
use camera_localizer::Localizer;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;
use swarm_common::camera::Camera;
use swarm_common::scenario::Scenario;
use transport::{LocalizerPorts, RunId, Wake};

#[derive(Debug, clap::Parser)]
#[command(
    name = "camera-localizer",
    about = "The camera localizer of a swarm (started by `swarm run`)"
)]
pub struct Args {
    #[arg(long)]
    pub run_id: String,
    #[arg(long)]
    pub scenario: PathBuf,
}

const POLL: Duration = Duration::from_millis(100);

/// Silence from the world after which its process is looked for.
const WORLD_SILENCE: Duration = Duration::from_secs(1);

/// How long a restarted localizer waits for its fix publisher's slot while
/// the node of a dead predecessor is being cleaned up.
const ROLE_WAIT: Duration = Duration::from_secs(3);

pub fn run(args: &Args) -> Result<()> {
    let stop = transport::stop_on_signals().context("install signal handlers")?;
    let scenario = Scenario::load(&args.scenario)?;
    let run_id = RunId::new(&args.run_id)?;
    let cam = &scenario.camera;
    let ports = LocalizerPorts::create_waiting_for_role(
        &run_id,
        &scenario.agent_ids(),
        cam.width_px,
        cam.height_px,
        ROLE_WAIT,
    )?;
    let localizer = Localizer::new(Camera::new(
        scenario.camera.clone(),
        scenario.arena.center(),
    ));
    ports.notify_done()?;
    tracing::info!(run = run_id.as_str(), "ready");
    let mut last_frame = None;
    let mut world_watch = transport::PeerWatch::new(WORLD_SILENCE);
    while !stop.load(Ordering::Relaxed) {
        let announced = match ports.wait_tick(POLL)? {
            Wake::Tick(t) => {
                world_watch.heard();
                t
            }
            Wake::Stop => break,
            Wake::Timeout => {
                if world_watch.is_gone(&run_id, transport::names::WORLD_NODE)? {
                    tracing::warn!(last_frame, "the world is gone; stopping");
                    break;
                }
                continue;
            }
        };
        if last_frame.is_some_and(|f| f >= announced) {
            // Realtime: this tick's frame came in (and its fix went out)
            // before its announcement was read.
            ports.notify_done()?;
            continue;
        }
        // The world renders a tick's frame after announcing the tick, while
        // the agents step: wait for it (an older frame left over is skipped).
        let located = loop {
            let located = ports.with_frame(|header, pixels| {
                (header.tick >= announced).then(|| {
                    (
                        header.tick,
                        header.lit_robot,
                        localizer.locate(header, pixels),
                    )
                })
            })?;
            if let Some(located) = located.flatten() {
                break Some(located);
            }
            if stop.load(Ordering::Relaxed) {
                break None;
            }
            if !ports.wait_frame(POLL)?
                && world_watch.is_gone(&run_id, transport::names::WORLD_NODE)?
            {
                tracing::warn!(last_frame, "the world is gone; stopping");
                break None;
            }
        };
        let Some((tick, robot, fix)) = located else {
            break;
        };
        if last_frame.is_some_and(|t| tick <= t) {
            continue;
        }
        last_frame = Some(tick);
        ports.publish_fix(tick, robot, fix)?;
        ports.notify_done()?;
    }
    tracing::info!(last_frame, "stopped");
    Ok(())
}
