//! Property tests: whatever the text, parsing a scenario returns a scenario
//! that passes validation or an error, never a panic; every accepted
//! scenario's run is bounded.

use super::*;
use proptest::prelude::*;

/// Bits of scenario syntax, so mutations reach past the TOML parser.
fn fragment() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("[[robots]]\nid = 1\nstart = [0.5, 0.5, 0.0]\n".to_string()),
        Just("[[robots]]\nid = 2\nstart = [1.5, 0.5, 0.0]\n".to_string()),
        Just("[[events]]\nkind = \"kill\"\nid = 1\n".to_string()),
        Just("[[events]]\nkind = \"restart\"\nid = \"localizer\"\n".to_string()),
        Just("[supervision]\n".to_string()),
        Just("[leader]\n".to_string()),
        (
            prop::sample::select(vec![
                "duration",
                "dt",
                "at",
                "seed",
                "substeps",
                "name",
                "hang_timeout",
                "waypoints",
                "width",
                "id",
                "from",
            ]),
            prop_oneof![
                any::<f64>().prop_map(|v| format!("{v:?}")),
                any::<i64>().prop_map(|v| v.to_string()),
                "[a-z\\\\\"]{0,8}".prop_map(|v| format!("\"{v}\"")),
                Just("[[0.1, 0.2]]".to_string()),
                Just("nan".to_string()),
                Just("inf".to_string()),
            ]
        )
            .prop_map(|(k, v)| format!("{k} = {v}\n")),
        "\\PC{0,12}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn scenario_text_never_panics_and_what_is_accepted_is_bounded(parts in prop::collection::vec(fragment(), 0..8)) {
        let text = parts.concat();
        if let Ok(s) = Scenario::from_toml_str(&text, Path::new("prop.toml")) {
            prop_assert!(s.validate(Path::new("again"), None).is_ok());
            prop_assert!((1..=MAX_TICKS).contains(&s.ticks()));
            prop_assert!(!s.robots.is_empty() && s.robots.len() <= MAX_AGENTS);
            prop_assert!(s.events.iter().all(|e| e.tick(s.dt) < s.ticks()));
            prop_assert!(!s.name.chars().any(char::is_control));
            // What was accepted round-trips through its own TOML.
            let again = toml::to_string(&s).unwrap();
            prop_assert_eq!(Scenario::from_toml_str(&again, Path::new("rt")).unwrap(), s);
        }
    }
}
