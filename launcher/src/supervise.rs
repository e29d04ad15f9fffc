//! Restart decisions for failed processes, after Erlang/OTP supervisors: a
//! policy per kind of process, an intensity limit (at most `max_restarts`
//! restarts in any `window` seconds; one more failure and the process is
//! marked failed and left down) and capped exponential backoff. Pure: time
//! is an argument (seconds on any monotonic clock).

use std::collections::HashMap;
use swarm_common::results::ProcessRecord;
use swarm_common::scenario::{RestartPolicy, Supervision, Target};

/// What to do about a process that ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Decision {
    /// Start it again at this time.
    RestartAt(f64),
    /// Past its restart intensity: leave it down, it is failed.
    GiveUp,
    /// Its policy does not restart it.
    LeaveDown,
}

#[derive(Debug)]
pub struct Supervisor {
    config: Supervision,
    /// Per process: the times of the supervisor's restarts (inside the window).
    restarts: HashMap<Target, Vec<f64>>,
    records: Vec<ProcessRecord>,
}

impl Supervisor {
    pub fn new(config: &Supervision) -> Self {
        Self {
            config: config.clone(),
            restarts: HashMap::new(),
            records: Vec::new(),
        }
    }

    fn policy(&self, t: Target) -> RestartPolicy {
        match t {
            Target::Agent(_) => self.config.agents,
            Target::Process(_) => self.config.localizer,
        }
    }

    fn record(&mut self, t: Target) -> &mut ProcessRecord {
        if let Some(i) = self.records.iter().position(|r| r.id == t) {
            return &mut self.records[i];
        }
        self.records.push(ProcessRecord {
            id: t,
            failures: 0,
            restarts: 0,
            failed: false,
        });
        self.records.last_mut().expect("just pushed")
    }

    /// `t` ended at `now` without being asked to; `failure` is false for a
    /// clean exit (status 0).
    pub fn ended(&mut self, t: Target, now: f64, failure: bool) -> Decision {
        if failure {
            self.record(t).failures += 1;
        }
        if self.record(t).failed {
            return Decision::LeaveDown;
        }
        let restart = match self.policy(t) {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => failure,
            RestartPolicy::Always => true,
        };
        if !restart {
            return Decision::LeaveDown;
        }
        let window = self.config.window;
        let recent = self.restarts.entry(t).or_default();
        recent.retain(|&at| now - at < window);
        if recent.len() as u32 >= self.config.max_restarts {
            self.record(t).failed = true;
            return Decision::GiveUp;
        }
        let delay = self.config.backoff_for(recent.len() as u32);
        recent.push(now + delay);
        self.record(t).restarts += 1;
        Decision::RestartAt(now + delay)
    }

    pub fn records(&self) -> &[ProcessRecord] {
        &self.records
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::scenario::ProcessKind;

    fn config(agents: RestartPolicy) -> Supervision {
        Supervision {
            agents,
            max_restarts: 3,
            window: 10.0,
            backoff: 0.5,
            backoff_max: 1.5,
            ..Supervision::default()
        }
    }

    #[test]
    fn restarts_back_off_until_the_intensity_limit_then_give_up() {
        let mut s = Supervisor::new(&config(RestartPolicy::OnFailure));
        let a = Target::Agent(2);
        assert_eq!(s.ended(a, 0.0, true), Decision::RestartAt(0.5));
        assert_eq!(s.ended(a, 1.0, true), Decision::RestartAt(2.0));
        assert_eq!(s.ended(a, 3.0, true), Decision::RestartAt(4.5), "capped");
        assert_eq!(s.ended(a, 5.0, true), Decision::GiveUp, "4th in 10 s");
        assert_eq!(s.ended(a, 30.0, true), Decision::LeaveDown, "failed stays");
        assert_eq!(
            s.records(),
            &[ProcessRecord {
                id: a,
                failures: 5,
                restarts: 3,
                failed: true
            }]
        );
    }

    #[test]
    fn restarts_outside_the_window_do_not_count() {
        let mut s = Supervisor::new(&config(RestartPolicy::OnFailure));
        let a = Target::Agent(1);
        for k in 0..10 {
            let now = k as f64 * 20.0;
            assert_eq!(s.ended(a, now, true), Decision::RestartAt(now + 0.5));
        }
        assert!(!s.records()[0].failed);
    }

    #[test]
    fn policies_decide_which_ends_are_restarted() {
        let mut never = Supervisor::new(&config(RestartPolicy::Never));
        assert_eq!(
            never.ended(Target::Agent(1), 0.0, true),
            Decision::LeaveDown
        );
        let mut on_failure = Supervisor::new(&config(RestartPolicy::OnFailure));
        assert_eq!(
            on_failure.ended(Target::Agent(1), 0.0, false),
            Decision::LeaveDown,
            "a clean exit is not a failure"
        );
        let mut always = Supervisor::new(&config(RestartPolicy::Always));
        assert_eq!(
            always.ended(Target::Agent(1), 0.0, false),
            Decision::RestartAt(0.5)
        );
        // The localizer has a policy of its own (default on-failure).
        let loc = Target::Process(ProcessKind::Localizer);
        assert_eq!(never.ended(loc, 0.0, true), Decision::RestartAt(0.5));
    }
}
