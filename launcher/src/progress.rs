//! The progress bar of `swarm sim` and lockstep `swarm run` on a terminal:
//! ticks, simulated time, speed as a multiple of real time and ETA, redrawn
//! at most 5 times a second on one line that log lines clear first.

use std::io::Write;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use transport::logging::PROGRESS_LINE_SHOWN;

const REDRAW_EVERY: Duration = Duration::from_millis(200);
const BAR_WIDTH: usize = 30;

pub struct Progress {
    enabled: bool,
    started: Instant,
    last_draw: Option<Instant>,
}

impl Progress {
    /// Draws nothing unless `enabled` (stderr is a terminal, not --quiet).
    pub fn new(enabled: bool) -> Self {
        Self {
            enabled,
            started: Instant::now(),
            last_draw: None,
        }
    }

    pub fn update(&mut self, done: u64, all: u64, dt: f64) {
        if !self.enabled || self.last_draw.is_some_and(|t| t.elapsed() < REDRAW_EVERY) {
            return;
        }
        self.last_draw = Some(Instant::now());
        let line = render(done, all, dt, self.started.elapsed().as_secs_f64());
        let mut err = std::io::stderr().lock();
        let _ = write!(err, "\r\x1b[2K{line}");
        let _ = err.flush();
        PROGRESS_LINE_SHOWN.store(true, Ordering::Relaxed);
    }

    pub fn clear(&self) {
        if self.enabled && PROGRESS_LINE_SHOWN.swap(false, Ordering::Relaxed) {
            eprint!("\r\x1b[2K");
        }
    }
}

/// The progress line after `elapsed` seconds with `done` of `all` ticks.
pub fn render(done: u64, all: u64, dt: f64, elapsed: f64) -> String {
    let fraction = (done as f64 / all.max(1) as f64).clamp(0.0, 1.0);
    let filled = (fraction * BAR_WIDTH as f64).round() as usize;
    let speed = if elapsed > 0.0 {
        done as f64 * dt / elapsed
    } else {
        0.0
    };
    let eta = if done > 0 {
        format!(
            "{:.0} s",
            elapsed * (all.saturating_sub(done)) as f64 / done as f64
        )
    } else {
        "-".into()
    };
    format!(
        "  [{}{}] {:>3.0}%  tick {done}/{all}  {:.1} s simulated  {speed:.1}x real time  ETA {eta}",
        "#".repeat(filled),
        "-".repeat(BAR_WIDTH - filled),
        100.0 * fraction,
        done as f64 * dt,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_shows_the_fraction_speed_and_time_left() {
        let line = render(200, 800, 0.05, 2.0);
        assert!(
            line.contains(&format!("[{}{}]", "#".repeat(8), "-".repeat(22))),
            "{line}"
        );
        assert!(
            line.contains(" 25%  tick 200/800  10.0 s simulated  5.0x real time  ETA 6 s"),
            "{line}"
        );
        assert!(render(0, 800, 0.05, 0.0).contains("ETA -"));
        assert!(render(800, 800, 0.05, 4.0).contains(&format!("[{}]", "#".repeat(BAR_WIDTH))));
    }
}
