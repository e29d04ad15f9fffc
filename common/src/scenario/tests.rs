use super::*;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, Path::new("test.toml"))
}

const MINIMAL: &str = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n";

#[test]
fn minimal_scenario_gets_defaults() {
    let s = parse(MINIMAL).unwrap();
    assert_eq!(s.agent_ids(), vec![1]);
    assert_eq!(s.leader_id(), 1);
    assert_eq!(s.dt, 0.05);
    assert_eq!(s.robots[0].kind, RobotKind::Small);
    assert_eq!(s.ticks(), 600);
}

#[test]
fn unknown_key_names_file_line_and_key() {
    let text = format!("{MINIMAL}\n[params]\nlambda1 = 0.1\nlambda9 = 2.0\n");
    let e = parse(&text).unwrap_err();
    assert_eq!(e.line, Some(7), "{e}");
    assert!(e.to_string().starts_with("test.toml:7"), "{e}");
    assert!(e.message.contains("lambda9"), "{e}");
}

#[test]
fn out_of_range_value_names_line_and_key() {
    let text = format!("{MINIMAL}\n[params]\nlambda1 = 0.1\nr_vis = -2.0\n");
    let e = parse(&text).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("params.r_vis"));
    assert_eq!(e.line, Some(7), "{e}");
    assert!(e.message.contains("-2"), "{e}");
}

#[test]
fn links_parse_and_bad_values_name_their_key() {
    let two = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n[[robots]]\nid = 2\nstart = [1.0, 0.5, 0.0]\n";
    let ok = format!(
        "{two}[links]\nloss = 0.3\ndelay = 2\nburst = {{ enter_bad = 0.1, leave_bad = 0.5 }}\n[[links.partitions]]\na = [1]\nfrom = 1.0\nuntil = 2.0\n"
    );
    let s = parse(&ok).unwrap();
    assert_eq!((s.links.loss, s.links.delay), (0.3, 2));
    assert_eq!(s.links.burst.as_ref().map(|b| b.loss_bad), Some(1.0));
    assert!(s.links.partitions[0].separates(1, 2));
    // What the launcher writes for the processes reads back the same.
    let text = toml::to_string(&s).unwrap();
    assert_eq!(parse(&text).unwrap().links, s.links);
    assert!(!parse(two).unwrap().links.any(), "perfect links by default");

    let e = parse(&format!("{two}[links]\nloss = 1.5\n")).unwrap_err();
    assert_eq!(
        (e.key.as_deref(), e.line),
        (Some("links.loss"), Some(8)),
        "{e}"
    );
    let e = parse(&format!("{two}[links]\ndelay = 100\n")).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("links.delay"), "{e}");
    for (partition, key, words) in [
        ("a = [1]\nb = [7]\nfrom = 1.0\nuntil = 2.0", "b", "robot 7"),
        (
            "a = [1]\nb = [1, 2]\nfrom = 1.0\nuntil = 2.0",
            "b",
            "both sides",
        ),
        ("a = [1]\nfrom = 3.0\nuntil = 2.0", "until", "after"),
        ("a = []\nfrom = 1.0\nuntil = 2.0", "a", "at least one"),
    ] {
        let e = parse(&format!("{two}[[links.partitions]]\n{partition}\n")).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some(format!("links.partitions[0].{key}").as_str()),
            "{e}"
        );
        assert!(e.message.contains(words), "{e}");
    }
}

#[test]
fn link_overrides_parse_apply_to_their_links_and_window_and_are_checked() {
    let two = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n[[robots]]\nid = 2\nstart = [1.0, 0.5, 0.0]\n";
    let ok = format!(
        "{two}[links]\nloss = 0.1\n[[links.override]]\nfrom = [1]\nto = [2]\nloss = 0.9\ndelay = 3\n[[links.override]]\nstart = 10.0\nend = 20.0\nduplicate = 0.5\n"
    );
    let s = parse(&ok).unwrap();
    let l = &s.links;
    let dt = 0.05;
    assert_eq!(
        (l.settings(1, 2, 0, dt).loss, l.settings(1, 2, 0, dt).delay),
        (0.9, 3)
    );
    assert_eq!(l.settings(2, 1, 0, dt), l.base(), "only 1 → 2");
    // The second override: ticks 200..400, every link, on top of the first.
    let at = |tick| l.settings(1, 2, tick, dt);
    assert_eq!(
        (at(199).duplicate, at(200).duplicate, at(399).duplicate),
        (0.0, 0.5, 0.5)
    );
    assert_eq!((at(400).duplicate, at(200).loss), (0.0, 0.9));
    assert_eq!(l.settings(2, 1, 300, dt).duplicate, 0.5);
    let text = toml::to_string(&s).unwrap();
    assert_eq!(parse(&text).unwrap().links, s.links);

    for (body, key, words) in [
        ("from = [7]\nloss = 0.5", "from", "robot 7"),
        ("loss = 2.0", "loss", "probability"),
        ("delay = 99\njitter = 5", "delay", "at most"),
        ("start = 5.0\nend = 5.0\nloss = 0.5", "end", "after"),
    ] {
        let e = parse(&format!("{two}[[links.override]]\n{body}\n")).unwrap_err();
        assert_eq!(
            e.key.as_deref(),
            Some(format!("links.override[0].{key}").as_str()),
            "{e}"
        );
        assert!(e.message.contains(words), "{e}");
    }
    // Each alone within the bound, together past it.
    let e = parse(&format!(
        "{two}[[links.override]]\nfrom = [1]\ndelay = 90\n[[links.override]]\nto = [1]\njitter = 20\n"
    ))
    .unwrap_err();
    assert_eq!(e.key.as_deref(), Some("links.override"), "{e}");
    assert!(e.message.contains("together"), "{e}");
}

#[test]
fn unknown_robot_type_is_an_error_on_its_line() {
    let text = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n\n[[robots]]\nid = 2\ntype = \"tank\"\nstart = [1.0, 0.5, 0.0]\n";
    let e = parse(text).unwrap_err();
    assert_eq!(e.line, Some(7), "{e}");
    assert!(e.message.contains("tank"), "{e}");
}

#[test]
fn errors_inside_arrays_of_tables_point_at_the_element() {
    let text = "[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n\n[[robots]]\nid = 1\nstart = [1.0, 0.5, 0.0]\n";
    let e = parse(text).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("robots[1].id"));
    assert_eq!(e.line, Some(6), "{e}");
}

#[test]
fn no_robots_and_negative_duration_are_rejected() {
    let e = parse("duration = 10.0\n").unwrap_err();
    assert!(e.message.contains("at least one robot"), "{e}");
    let e = parse(&format!("duration = -1.0\n{MINIMAL}")).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("duration"));
    assert_eq!(e.line, Some(1));
}

#[test]
fn bad_toml_reports_its_line() {
    let e = parse("dt = 0.05\nduration = = 3\n").unwrap_err();
    assert_eq!(e.line, Some(2), "{e}");
}

#[test]
fn misbehave_flag_parses_id_mode_and_start() {
    let m = Misbehaviour::parse_flag("3=liar@2.5").unwrap();
    assert_eq!((m.id, m.mode, m.from), (3, MisbehaviourMode::Liar, 2.5));
    let m = Misbehaviour::parse_flag("7=silent").unwrap();
    assert_eq!((m.id, m.mode, m.from), (7, MisbehaviourMode::Silent, 0.0));
    assert!(
        Misbehaviour::parse_flag("3")
            .unwrap_err()
            .contains("ID=MODE")
    );
    assert!(
        Misbehaviour::parse_flag("x=liar")
            .unwrap_err()
            .contains("not a robot id")
    );
    assert!(
        Misbehaviour::parse_flag("3=sneaky")
            .unwrap_err()
            .contains("unknown misbehaviour")
    );
}

#[test]
fn events_parse_and_must_fall_within_the_run() {
    let e = Event::parse_flag(EventKind::Kill, "4@10").unwrap();
    assert_eq!(
        (e.kind, e.id, e.at, e.tick(0.05)),
        (EventKind::Kill, Target::Agent(4), 10.0, 200)
    );
    assert!(
        Event::parse_flag(EventKind::Kill, "4")
            .unwrap_err()
            .contains("ID@SECONDS")
    );
    let text = format!("{MINIMAL}\n[[events]]\nkind = \"kill\"\nid = 1\nat = 99.0\n");
    let e = parse(&text).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("events[0].at"), "{e}");
    assert_eq!(e.line, Some(8), "{e}");
    let text = format!("{MINIMAL}\n[[events]]\nkind = \"kill\"\nid = 9\nat = 1.0\n");
    assert!(parse(&text).unwrap_err().message.contains("robot 9"));
}

#[test]
fn nonsense_runs_are_refused_with_the_reason() {
    let problem = |extra: &str| {
        parse(&format!("{extra}{MINIMAL}"))
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    assert!(
        problem("duration = 0.02\n")
            .unwrap_err()
            .contains("0 ticks")
    );
    assert!(problem("duration = 1e9\n").unwrap_err().contains("at most"));
    // 29.99 s rounds to tick 600 of a 600-tick run: it would never happen.
    let late = "duration = 30.0\n[[events]]\nkind = \"kill\"\nid = 1\nat = 29.99\n";
    assert!(problem(late).unwrap_err().contains("never happen"));
    let long = format!("name = \"{}\"\n", "n".repeat(MAX_NAME_CHARS + 1));
    assert!(problem(&long).unwrap_err().contains("characters long"));
    assert!(
        problem("name = \"a\\u001b[2Jb\"\n")
            .unwrap_err()
            .contains("control")
    );
    assert!(
        problem("[supervision]\nhang_timeout = 1e12\n")
            .unwrap_err()
            .contains("at most")
    );
}

#[test]
fn scenario_files_must_be_small_regular_files() {
    let dir = std::env::temp_dir().join(format!("swarm-scn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.toml");
    let mut text = MINIMAL.to_string();
    text.push_str(&"# padding\n".repeat(MAX_SCENARIO_BYTES as usize / 10 + 1));
    std::fs::write(&big, text).unwrap();
    assert!(
        Scenario::load(&big)
            .unwrap_err()
            .to_string()
            .contains("larger than")
    );
    let fifo = dir.join("fifo.toml");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo on a path in our own scratch directory.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    // A FIFO nobody writes to would block a plain read for ever.
    let e = Scenario::load(&fifo).unwrap_err();
    assert!(e.to_string().contains("not a regular file"), "{e}");
    let e = Scenario::load(Path::new("/dev/zero")).unwrap_err();
    assert!(e.to_string().contains("not a regular file"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn events_name_agents_or_the_localizer() {
    let e = Event::parse_flag(EventKind::Kill, "localizer@2.5").unwrap();
    assert_eq!(e.id, Target::Process(ProcessKind::Localizer));
    assert_eq!(e.tick(0.05), 50);
    let text = format!(
        "{MINIMAL}\n[[events]]\nkind = \"kill\"\nid = \"localizer\"\nat = 0.5\n[[events]]\nkind = \"restart\"\nid = \"localizer\"\nat = 1.0\n"
    );
    assert_eq!(
        parse(&text).unwrap().events[1].id,
        Target::Process(ProcessKind::Localizer)
    );
    assert!(
        Event::parse_flag(EventKind::Kill, "world@1")
            .unwrap_err()
            .contains("`world` is not a robot id or `localizer`")
    );
}

#[test]
fn supervision_parses_and_backoff_doubles_up_to_its_cap() {
    let text = format!(
        "{MINIMAL}\n[supervision]\nagents = \"on-failure\"\nmax_restarts = 2\nbackoff = 0.5\nbackoff_max = 1.5\n"
    );
    let s = parse(&text).unwrap();
    assert_eq!(s.supervision.agents, RestartPolicy::OnFailure);
    assert_eq!(s.supervision.max_restarts, 2);
    let delays: Vec<f64> = (0..4).map(|n| s.supervision.backoff_for(n)).collect();
    assert_eq!(delays, vec![0.5, 1.0, 1.5, 1.5]);
    let text = format!("{MINIMAL}\n[supervision]\nagents = \"sometimes\"\n");
    assert!(parse(&text).unwrap_err().to_string().contains("sometimes"));
    let text = format!("{MINIMAL}\n[supervision]\nbackoff = 5.0\nbackoff_max = 1.0\n");
    assert_eq!(
        parse(&text).unwrap_err().key.as_deref(),
        Some("supervision.backoff")
    );
}

#[test]
fn builtin_scenario_is_the_thesis_experiment() {
    let s = Scenario::thesis_fig56();
    assert_eq!(s.agent_ids(), vec![1, 2, 3, 4, 5]);
    let m = s.misbehaviour_of(1).expect("robot 1 is forced");
    assert_eq!(m.mode, MisbehaviourMode::ForcedPath);
    let path = s.forced_path(m);
    let (start, end) = (path[0], *path.last().unwrap());
    assert!(start[0] < 0.5 && start[1] < 0.5, "starts lower-left");
    assert!(
        end[0] > s.arena.width - 0.5 && end[1] > s.arena.height - 0.5,
        "ends upper-right"
    );
}

#[test]
fn grid_fits_every_robot_and_camera_sees_the_arena() {
    for n in [1, 5, 50, 200] {
        let s = Scenario::grid(n, 3).unwrap();
        assert_eq!(s.robots.len(), n);
        let cam = crate::camera::Camera::new(s.camera.clone(), s.arena.center());
        for corner in [[0.0, 0.0], [s.arena.width, s.arena.height]] {
            let (u, v) = cam.project(corner[0], corner[1], s.camera.led_height);
            assert!(cam.in_image(u, v), "n={n}: corner {corner:?} at ({u}, {v})");
        }
    }
    assert!(
        Scenario::grid(0, 1)
            .unwrap_err()
            .message
            .contains("at least one robot")
    );
}
