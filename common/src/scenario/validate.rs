//! Validation: every value's range and the cross references of a scenario.

use super::parse::{KeyPart, key_display, line_of_key};
use super::*;

impl Scenario {
    /// Checks every value's range and the cross references; the first problem
    /// is reported with the line of its key when `text` is given.
    pub fn validate(&self, file: &Path, text: Option<&str>) -> Result<(), ScenarioError> {
        let mut problems = Vec::new();
        self.collect_problems(&mut problems);
        match problems.into_iter().next() {
            None => Ok(()),
            Some((path, message)) => Err(ScenarioError {
                file: file.to_path_buf(),
                line: text.and_then(|t| line_of_key(t, &path)),
                key: Some(key_display(&path)),
                message,
            }),
        }
    }

    fn collect_problems(&self, out: &mut Vec<(Vec<KeyPart>, String)>) {
        let mut v = Checker { out };
        v.positive(&["dt"], self.dt);
        v.positive(&["duration"], self.duration);
        let ticks = self.ticks();
        if self.dt > 0.0 && self.duration > 0.0 {
            v.check(
                &["duration"],
                ticks >= 1,
                format!(
                    "gives a run of 0 ticks (duration {} s / dt {} s rounds to 0)",
                    self.duration, self.dt
                ),
            );
            v.check(
                &["duration"],
                ticks <= MAX_TICKS,
                format!(
                    "gives {} ticks, at most {MAX_TICKS} are allowed",
                    (self.duration / self.dt).round()
                ),
            );
        }
        v.check(
            &["name"],
            self.name.chars().count() <= MAX_NAME_CHARS,
            format!(
                "is {} characters long, at most {MAX_NAME_CHARS} are allowed",
                self.name.chars().count()
            ),
        );
        v.check(
            &["name"],
            !self.name.chars().any(char::is_control),
            "must not hold control characters (they would reach terminals and logs raw)".into(),
        );
        v.check(
            &["leader", "waypoints"],
            self.leader.waypoints.len() <= MAX_PATH_POINTS,
            format!("at most {MAX_PATH_POINTS} waypoints are allowed"),
        );
        v.check(
            &["substeps"],
            self.substeps >= 1,
            format!("must be at least 1 (got {})", self.substeps),
        );
        let sv = &self.supervision;
        v.positive(&["supervision", "window"], sv.window);
        v.positive(&["supervision", "hang_timeout"], sv.hang_timeout);
        for (key, value) in [
            ("window", sv.window),
            ("hang_timeout", sv.hang_timeout),
            ("backoff_max", sv.backoff_max),
        ] {
            v.check(
                &["supervision", key],
                value.is_nan() || value <= MAX_SUPERVISION_S,
                format!("must be at most {MAX_SUPERVISION_S} s (got {value})"),
            );
        }
        v.check(
            &["supervision", "backoff"],
            sv.backoff.is_finite() && sv.backoff >= 0.0 && sv.backoff <= sv.backoff_max,
            format!(
                "must be within 0 ≤ backoff ≤ backoff_max = {} s (got {})",
                sv.backoff_max, sv.backoff
            ),
        );
        let sc = &self.scaling;
        v.positive(&["scaling", "r_sense"], sc.r_sense);
        v.check(
            &["scaling", "r_sense"],
            sc.r_sense.is_nan() || sc.r_sense <= MAX_R_SENSE,
            format!("must be at most {MAX_R_SENSE} m (got {})", sc.r_sense),
        );
        v.non_negative(&["scaling", "range_sigma"], sc.range_sigma);
        v.non_negative(&["scaling", "bearing_sigma_deg"], sc.bearing_sigma_deg);
        v.check(
            &["scaling", "safe_distance"],
            sc.safe_distance.is_finite()
                && sc.safe_distance >= 2.0 * self.params.r_robot
                && sc.safe_distance < sc.r_sense,
            format!(
                "must be at least the contact distance 2·r_robot = {} m and below r_sense = {} m (got {})",
                2.0 * self.params.r_robot,
                sc.r_sense,
                sc.safe_distance
            ),
        );
        let tc = &self.trust;
        v.positive(&["trust", "lie_tolerance"], tc.lie_tolerance);
        v.non_negative(&["trust", "lie_penalty"], tc.lie_penalty);
        v.non_negative(&["trust", "danger_penalty"], tc.danger_penalty);
        v.non_negative(&["trust", "chase_penalty"], tc.chase_penalty);
        v.non_negative(&["trust", "danger_margin"], tc.danger_margin);
        v.non_negative(&["trust", "vote_penalty"], tc.vote_penalty);
        v.positive(&["trust", "unresponsive_s"], tc.unresponsive_s);
        v.check(
            &["trust", "f"],
            tc.f <= 8,
            format!("must be at most 8 (got {})", tc.f),
        );
        v.positive(&["arena", "width"], self.arena.width);
        v.positive(&["arena", "height"], self.arena.height);
        v.check(
            &["robots"],
            !self.robots.is_empty(),
            "a scenario needs at least one robot (got 0)".into(),
        );
        v.check(
            &["robots"],
            self.robots.len() <= MAX_AGENTS,
            format!(
                "at most {MAX_AGENTS} robots are supported (got {})",
                self.robots.len()
            ),
        );
        let p = &self.params;
        for (i, r) in self.robots.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("robots".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            v.check_at(
                at("id"),
                r.id >= 1,
                format!("robot ids start at 1 (got {})", r.id),
            );
            if self.robots[..i].iter().any(|o| o.id == r.id) {
                v.check_at(at("id"), false, format!("robot id {} appears twice", r.id));
            }
            let [x, y, th] = r.start;
            let inside = x.is_finite()
                && y.is_finite()
                && th.is_finite()
                && x >= p.r_robot
                && y >= p.r_robot
                && x <= self.arena.width - p.r_robot
                && y <= self.arena.height - p.r_robot;
            v.check_at(
                at("start"),
                inside,
                format!(
                    "start [{x}, {y}, {th}] must be finite and inside the {}×{} m arena (at least r_robot from the walls)",
                    self.arena.width, self.arena.height
                ),
            );
            if let Some(o) = self.robots[..i]
                .iter()
                .find(|o| (o.start[0] - x).hypot(o.start[1] - y) < 2.0 * p.r_robot)
            {
                v.check_at(
                    at("start"),
                    false,
                    format!("robot {} starts in contact with robot {}", r.id, o.id),
                );
            }
        }
        if let Some(id) = self.leader.id {
            v.check(
                &["leader", "id"],
                self.index_of(id).is_some(),
                format!("leader {id} is not one of the robots"),
            );
        }
        for (i, w) in self.leader.waypoints.iter().enumerate() {
            v.check_at(
                vec![
                    KeyPart::Key("leader".into()),
                    KeyPart::Key("waypoints".into()),
                    KeyPart::Index(i),
                ],
                self.inside_arena(*w),
                format!("waypoint [{}, {}] is outside the arena", w[0], w[1]),
            );
        }
        for (i, e) in self.events.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("events".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            v.check_at(
                at("id"),
                e.id.agent().is_none_or(|id| self.index_of(id).is_some()),
                format!(
                    "event for robot {}, which is not one of the robots",
                    e.id.agent().unwrap_or_default()
                ),
            );
            let within = e.at.is_finite() && e.at >= 0.0 && e.at < self.duration;
            v.check_at(
                at("at"),
                within,
                format!(
                    "must be within the run, 0 ≤ at < duration = {} s (got {})",
                    self.duration, e.at
                ),
            );
            if within && self.dt > 0.0 {
                v.check_at(
                    at("at"),
                    e.tick(self.dt) < ticks,
                    format!(
                        "{} s falls on tick {}, past the run's last tick {}: it would never happen",
                        e.at,
                        e.tick(self.dt),
                        ticks.saturating_sub(1)
                    ),
                );
            }
        }
        for (i, m) in self.misbehaving.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("misbehaving".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            v.check_at(
                at("id"),
                self.index_of(m.id).is_some(),
                format!("misbehaving agent {} is not one of the robots", m.id),
            );
            if self.misbehaving[..i].iter().any(|o| o.id == m.id) {
                v.check_at(
                    at("id"),
                    false,
                    format!("agent {} is listed as misbehaving twice", m.id),
                );
            }
            v.check_at(
                at("from"),
                m.from.is_finite() && m.from >= 0.0,
                format!("must be ≥ 0 s (got {})", m.from),
            );
            v.check_at(
                at("speed"),
                m.speed.is_finite() && m.speed > 0.0,
                format!("must be > 0 m/s (got {})", m.speed),
            );
            v.check_at(
                at("path"),
                m.path.iter().all(|w| self.inside_arena(*w)),
                "every path point must be inside the arena".into(),
            );
            v.check_at(
                at("path"),
                m.path.len() <= MAX_PATH_POINTS,
                format!("at most {MAX_PATH_POINTS} path points are allowed"),
            );
            v.check_at(
                at("lie_offset"),
                m.lie_offset.iter().all(|c| c.is_finite()),
                "must be finite".into(),
            );
        }
        for (key, value) in [
            ("lambda1", p.lambda1),
            ("lambda2", p.lambda2),
            ("lambda3", p.lambda3),
            ("lambda4", p.lambda4),
            ("lambda5", p.lambda5),
            ("lambda6", p.lambda6),
            ("k2", p.k2),
            ("k3", p.k3),
            ("k4", p.k4),
            ("k_goal", p.k_goal),
            ("c", p.c),
            ("c_out", p.c_out),
            ("c_e", p.c_e),
            ("alpha", p.alpha),
            ("beta", p.beta),
            ("gamma", p.gamma),
            ("rho", p.rho),
        ] {
            v.non_negative(&["params", key], value);
        }
        for (key, value) in [
            ("k_v", p.k_v),
            ("k_omega", p.k_omega),
            ("waypoint_radius", p.waypoint_radius),
            ("r_robot", p.r_robot),
            ("r_min", p.r_min),
            ("r_vis", p.r_vis),
            ("v_max", p.v_max),
            ("omega_max", p.omega_max),
            ("peer_tau", p.peer_tau),
        ] {
            v.positive(&["params", key], value);
        }
        v.check(
            &["params", "d_max_in"],
            p.d_max_in >= 1,
            format!("must be at least 1 (got {})", p.d_max_in),
        );
        v.check(
            &["params", "d_max_out"],
            p.d_max_out >= 1,
            format!("must be at least 1 (got {})", p.d_max_out),
        );
        v.check(
            &["params", "hops_cap"],
            p.hops_cap >= 1,
            format!("must be at least 1 (got {})", p.hops_cap),
        );
        let e = &self.ekf;
        for (key, value) in [
            ("q_v", e.q_v),
            ("q_theta", e.q_theta),
            ("q_a", e.q_a),
            ("q_omega_dot", e.q_omega_dot),
        ] {
            v.non_negative(&["ekf", key], value);
        }
        for (key, value) in [
            ("fix_sigma", e.fix_sigma),
            ("wheel_sigma", e.wheel_sigma),
            ("gyro_sigma", e.gyro_sigma),
            ("gate_chi2", e.gate_chi2),
            ("initial_position_sigma", e.initial_position_sigma),
            ("initial_heading_sigma", e.initial_heading_sigma),
        ] {
            v.positive(&["ekf", key], value);
        }
        v.non_negative(&["noise", "sensor_scale"], self.noise.sensor_scale);
        self.check_links(&mut v);
        let c = &self.camera;
        v.check(
            &["camera", "width_px"],
            (16..=8192).contains(&c.width_px),
            format!("must be 16..=8192 (got {})", c.width_px),
        );
        v.check(
            &["camera", "height_px"],
            (16..=8192).contains(&c.height_px),
            format!("must be 16..=8192 (got {})", c.height_px),
        );
        v.positive(&["camera", "focal_px"], c.focal_px);
        v.non_negative(&["camera", "led_height"], c.led_height);
        v.check(
            &["camera", "height"],
            c.height.is_finite() && c.height > c.led_height,
            format!("must be above led_height (got {})", c.height),
        );
        v.check(
            &["camera", "k1"],
            c.k1.is_finite() && c.k1.abs() < 0.5,
            format!("must be in (-0.5, 0.5) (got {})", c.k1),
        );
        v.check(
            &["camera", "k2"],
            c.k2.is_finite() && c.k2.abs() < 0.5,
            format!("must be in (-0.5, 0.5) (got {})", c.k2),
        );
        for (key, value) in [
            ("background_mean", c.background_mean),
            ("background_noise", c.background_noise),
            ("distractor_peak", c.distractor_peak),
            ("quality_threshold", c.quality_threshold),
        ] {
            v.non_negative(&["camera", key], value);
        }
        v.positive(&["camera", "led_peak"], c.led_peak);
        v.positive(&["camera", "led_sigma_px"], c.led_sigma_px);
    }

    fn check_links(&self, v: &mut Checker<'_>) {
        for (key, message) in self.links.problems() {
            let mut path = vec![KeyPart::Key("links".into())];
            path.extend(key.split('.').map(|k| KeyPart::Key(k.into())));
            v.check_at(path, false, message);
        }
        let base = self.links.base();
        for (i, o) in self.links.overrides.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("links".into()),
                    KeyPart::Key("override".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            for (key, message) in o.problems(&base) {
                v.check_at(at(&key), false, message);
            }
            for (key, side) in [("from", &o.from), ("to", &o.to)] {
                if let Some(id) = side.iter().find(|id| self.index_of(**id).is_none()) {
                    v.check_at(
                        at(key),
                        false,
                        format!("robot {id} is not one of the robots"),
                    );
                }
            }
        }
        for (i, part) in self.links.partitions.iter().enumerate() {
            let at = |k: &str| {
                vec![
                    KeyPart::Key("links".into()),
                    KeyPart::Key("partitions".into()),
                    KeyPart::Index(i),
                    KeyPart::Key(k.into()),
                ]
            };
            v.check_at(
                at("a"),
                !part.a.is_empty(),
                "a partition needs at least one robot on side `a`".into(),
            );
            for (key, side) in [("a", &part.a), ("b", &part.b)] {
                if let Some(id) = side.iter().find(|id| self.index_of(**id).is_none()) {
                    v.check_at(
                        at(key),
                        false,
                        format!("robot {id} is not one of the robots"),
                    );
                }
            }
            if let Some(id) = part.a.iter().find(|id| part.b.contains(id)) {
                v.check_at(
                    at("b"),
                    false,
                    format!("robot {id} is on both sides of the partition"),
                );
            }
            v.check_at(
                at("from"),
                part.from.is_finite() && part.from >= 0.0,
                format!("must be ≥ 0 s (got {})", part.from),
            );
            v.check_at(
                at("until"),
                part.until.is_finite() && part.until > part.from,
                format!(
                    "must be after `from` = {} s (got {})",
                    part.from, part.until
                ),
            );
        }
    }

    fn inside_arena(&self, w: [f64; 2]) -> bool {
        w[0].is_finite()
            && w[1].is_finite()
            && (0.0..=self.arena.width).contains(&w[0])
            && (0.0..=self.arena.height).contains(&w[1])
    }
}

struct Checker<'a> {
    out: &'a mut Vec<(Vec<KeyPart>, String)>,
}

impl Checker<'_> {
    fn check(&mut self, path: &[&str], ok: bool, message: String) {
        self.check_at(
            path.iter().map(|k| KeyPart::Key((*k).into())).collect(),
            ok,
            message,
        );
    }

    fn check_at(&mut self, path: Vec<KeyPart>, ok: bool, message: String) {
        if !ok {
            self.out.push((path, message));
        }
    }

    fn positive(&mut self, path: &[&str], value: f64) {
        self.check(
            path,
            value.is_finite() && value > 0.0,
            format!("must be a finite number > 0 (got {value})"),
        );
    }

    fn non_negative(&mut self, path: &[&str], value: f64) {
        self.check(
            path,
            value.is_finite() && value >= 0.0,
            format!("must be a finite number ≥ 0 (got {value})"),
        );
    }
}
