//! Property tests of the wire decoders and of the world's check of what
//! they decode: whatever a (rogue) sender puts in a sample's fields, decoding
//! is an error or a value, never a panic, and telemetry that passes
//! `validate` is finite and in range.

use proptest::prelude::*;
use transport::wire::{
    COUNTERS, CommandHeader, InboxHeader, InboxMessage, KIND_REQUEST, KIND_STATE, WIRE_VERSION,
    WirePeerRow, WireState,
};

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        -3.0..3.0f64,
        any::<f64>(),
        Just(f64::NAN),
        Just(1.0),
        Just(0.0)
    ]
}

fn state() -> impl Strategy<Value = WireState> {
    (number(), number(), number(), number(), number()).prop_map(|(x, y, theta, v, omega)| {
        WireState {
            x,
            y,
            theta,
            v,
            omega,
        }
    })
}

fn small_u32() -> impl Strategy<Value = u32> {
    prop_oneof![0u32..8, any::<u32>()]
}

fn version() -> impl Strategy<Value = u32> {
    prop_oneof![Just(WIRE_VERSION), any::<u32>()]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn commands_decode_or_are_refused_and_validate_guards_the_results(
        version in version(),
        agent in small_u32(),
        tick in any::<u64>(),
        estimate in state(),
        hops in small_u32(),
        mode in small_u32(),
        counters in prop::array::uniform::<_, COUNTERS>(any::<u64>()),
        rows in prop::collection::vec((number(), number(), state(), small_u32()), 0..6),
        n in 1usize..6,
    ) {
        let header = CommandHeader {
            version, agent, tick, v_ref: estimate.v, omega_ref: estimate.omega,
            estimate, hops, mode, counters,
        };
        let rows: Vec<WirePeerRow> = rows
            .into_iter()
            .map(|(trust, predictability, estimate, links)| WirePeerRow {
                trust, predictability, estimate, links, reserved: 0,
            })
            .collect();
        let ids: Vec<u32> = (1..=n as u32).collect();
        if let Ok((_, telemetry)) = header.decode(&rows, &ids) {
            prop_assert_eq!(telemetry.trust.len(), n);
            if telemetry.validate(n).is_ok() {
                prop_assert!(telemetry.trust.iter().all(|t| (-1.0..=1.0).contains(t)));
                prop_assert!(telemetry.peer_estimates.iter().all(|s| s.x.is_finite() && s.v.is_finite()));
                // A non-finite number would be written as null; `mode` is
                // null for an honest agent, which is not a number.
                let mut json = serde_json::to_value(&telemetry).unwrap();
                json["mode"] = serde_json::Value::Bool(false);
                prop_assert!(!json.to_string().contains("null"), "{}", json);
            }
        }
    }

    #[test]
    fn inbox_samples_decode_or_are_refused(
        version in version(),
        kind in prop_oneof![Just(KIND_STATE), Just(KIND_REQUEST), any::<u32>()],
        from in small_u32(),
        to in small_u32(),
        tick in any::<u64>(),
        hops in small_u32(),
        in_degree in small_u32(),
        state in state(),
        trust in prop::collection::vec(number(), 0..6),
        n in 1usize..6,
    ) {
        let h = InboxHeader { version, kind, from, to, tick, hops, in_degree, state };
        if let Ok(m) = InboxMessage::decode(&h, &trust, 2, n) {
            prop_assert_eq!(version, WIRE_VERSION);
            prop_assert_eq!(to, 2);
            prop_assert_eq!(m.from(), from);
            if let InboxMessage::State(s) = m {
                prop_assert_eq!(s.trust.len(), n);
            }
        }
    }
}
