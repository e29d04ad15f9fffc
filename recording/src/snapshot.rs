//! The `/swarm/snapshot` message layout (format 2).
//!
//! Still CBOR through serde, with the field names of
//! [`TickSnapshot`] and [`AgentSnapshot`], but each agent's three O(N) rows
//! (`trust`, `predictability`, `peer_estimates`) are RFC 8746 typed arrays
//! (tag 86: binary64, little endian) instead of arrays of CBOR floats and
//! maps. At 50 robots those rows are nearly all of a tick's data: per float
//! CBOR spends a header byte and the encoder and decoder a few dozen
//! instructions, and each peer estimate repeated the five field names. As raw
//! bytes the snapshot is about a quarter smaller, encodes and decodes with a
//! copy, and is still bit-exact (NaN payloads and -0.0 included).
//!
//! `peer_estimates` is one array of 5·N floats, per robot `x, y, theta, v,
//! omega` in `agent_ids` order. Everything else is the shared types' own
//! serde form, so their attributes (skipped optional fields, defaults) keep
//! working. The mirror structs below destructure and build the shared types
//! exhaustively: a field added to them does not compile until it is added
//! here too (with `#[serde(default)]` on the reading side, so older format-2
//! files still read).

use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use swarm_common::results::{AgentCounters, EventRecord};
use swarm_common::snapshot::{AgentSnapshot, TickSnapshot};
use swarm_common::{AgentId, RobotState};

/// CBOR tag of a typed array of little-endian binary64 (RFC 8746).
const F64_LE: u64 = 86;

/// Floats per robot state in `peer_estimates`.
const STATE_LEN: usize = 5;

/// Encodes `snap` (format 2) at the end of `out`.
pub(crate) fn encode(snap: &TickSnapshot, out: &mut Vec<u8>) -> Result<(), String> {
    let TickSnapshot {
        tick,
        time_s,
        truth,
        agents,
        events,
        contacts,
    } = snap;
    let wire = TickOut {
        tick: *tick,
        time_s: *time_s,
        truth,
        agents: agents
            .iter()
            .map(|a| a.as_ref().map(AgentOut::new))
            .collect(),
        events,
        contacts,
    };
    ciborium::into_writer(&wire, out).map_err(|e| e.to_string())
}

/// Decodes one format-2 snapshot; the whole of `data` must be used.
pub(crate) fn decode(data: &[u8]) -> Result<TickSnapshot, String> {
    let mut rest = data;
    let TickIn {
        tick,
        time_s,
        truth,
        agents,
        events,
        contacts,
    } = ciborium::from_reader(&mut rest).map_err(|e| e.to_string())?;
    if !rest.is_empty() {
        return Err(format!("{} trailing bytes after the snapshot", rest.len()));
    }
    let agents = agents
        .into_iter()
        .map(|a| a.map(AgentIn::into_snapshot).transpose())
        .collect::<Result<_, _>>()?;
    Ok(TickSnapshot {
        tick,
        time_s,
        truth,
        agents,
        events,
        contacts,
    })
}

#[derive(Serialize)]
struct TickOut<'a> {
    tick: u64,
    time_s: f64,
    truth: &'a [RobotState],
    agents: Vec<Option<AgentOut<'a>>>,
    events: &'a [EventRecord],
    contacts: &'a [(AgentId, AgentId)],
}

#[derive(Deserialize)]
struct TickIn {
    tick: u64,
    time_s: f64,
    truth: Vec<RobotState>,
    agents: Vec<Option<AgentIn>>,
    events: Vec<EventRecord>,
    contacts: Vec<(AgentId, AgentId)>,
}

#[derive(Serialize)]
struct AgentOut<'a> {
    mode: &'a Option<String>,
    estimate: &'a RobotState,
    hops: u32,
    trust: F64Array,
    predictability: F64Array,
    peer_estimates: F64Array,
    asked: &'a [AgentId],
    sent_to: &'a [AgentId],
    counters: &'a AgentCounters,
}

impl<'a> AgentOut<'a> {
    fn new(a: &'a AgentSnapshot) -> Self {
        let AgentSnapshot {
            mode,
            estimate,
            hops,
            trust,
            predictability,
            peer_estimates,
            asked,
            sent_to,
            counters,
        } = a;
        AgentOut {
            mode,
            estimate,
            hops: *hops,
            trust: F64Array::from_iter(trust.iter().copied()),
            predictability: F64Array::from_iter(predictability.iter().copied()),
            peer_estimates: F64Array::from_iter(
                peer_estimates
                    .iter()
                    .flat_map(|s| [s.x, s.y, s.theta, s.v, s.omega]),
            ),
            asked,
            sent_to,
            counters,
        }
    }
}

#[derive(Deserialize)]
struct AgentIn {
    mode: Option<String>,
    estimate: RobotState,
    hops: u32,
    trust: F64Array,
    predictability: F64Array,
    peer_estimates: F64Array,
    asked: Vec<AgentId>,
    sent_to: Vec<AgentId>,
    counters: AgentCounters,
}

impl AgentIn {
    fn into_snapshot(self) -> Result<AgentSnapshot, String> {
        let peers = self.peer_estimates.to_f64s("peer_estimates")?;
        if peers.len() % STATE_LEN != 0 {
            return Err(format!(
                "peer_estimates holds {} floats, not a multiple of {STATE_LEN}",
                peers.len()
            ));
        }
        Ok(AgentSnapshot {
            mode: self.mode,
            estimate: self.estimate,
            hops: self.hops,
            trust: self.trust.to_f64s("trust")?,
            predictability: self.predictability.to_f64s("predictability")?,
            peer_estimates: peers
                .chunks_exact(STATE_LEN)
                .map(|s| RobotState {
                    x: s[0],
                    y: s[1],
                    theta: s[2],
                    v: s[3],
                    omega: s[4],
                })
                .collect(),
            asked: self.asked,
            sent_to: self.sent_to,
            counters: self.counters,
        })
    }
}

/// A tag-86 typed array: the floats' little-endian bytes.
struct F64Array(Vec<u8>);

impl F64Array {
    fn from_iter(values: impl Iterator<Item = f64>) -> Self {
        let mut bytes = Vec::with_capacity(values.size_hint().0 * 8);
        for v in values {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        F64Array(bytes)
    }

    fn to_f64s(&self, what: &str) -> Result<Vec<f64>, String> {
        if self.0.len() % 8 != 0 {
            return Err(format!(
                "{what} is a float64 array of {} bytes, not a multiple of 8",
                self.0.len()
            ));
        }
        Ok(self
            .0
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8-byte chunk")))
            .collect())
    }
}

impl Serialize for F64Array {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        ciborium::tag::Required::<_, F64_LE>(Bytes(&self.0)).serialize(serializer)
    }
}

impl<'de> Deserialize<'de> for F64Array {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let ciborium::tag::Required(ByteBuf(bytes)) =
            ciborium::tag::Required::<ByteBuf, F64_LE>::deserialize(deserializer)?;
        Ok(F64Array(bytes))
    }
}

/// Serialises as a CBOR byte string (serde's default for `&[u8]` is an
/// array of integers).
struct Bytes<'a>(&'a [u8]);

impl Serialize for Bytes<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_bytes(self.0)
    }
}

/// Deserialises a CBOR byte string.
struct ByteBuf(Vec<u8>);

impl<'de> Deserialize<'de> for ByteBuf {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ByteBuf;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte string")
            }
            fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<ByteBuf, E> {
                Ok(ByteBuf(v.to_vec()))
            }
            fn visit_byte_buf<E: de::Error>(self, v: Vec<u8>) -> Result<ByteBuf, E> {
                Ok(ByteBuf(v))
            }
        }
        deserializer.deserialize_byte_buf(V)
    }
}

/// Property tests of the snapshot decoder: any bytes (here: a real
/// snapshot's encoding with bytes changed, cut or appended) decode to a
/// snapshot or an error, never a panic or an abort.
#[cfg(test)]
mod properties {
    use super::*;
    use proptest::prelude::*;
    use swarm_common::RobotState;
    use swarm_common::snapshot::AgentSnapshot;

    fn encoded() -> Vec<u8> {
        let snap = TickSnapshot {
            tick: 7,
            time_s: 0.35,
            truth: vec![RobotState::at_rest(1.0, 2.0, 0.5); 3],
            agents: vec![
                Some(AgentSnapshot {
                    trust: vec![1.0, 0.5, -0.25],
                    predictability: vec![0.0, 0.5, 1.0],
                    peer_estimates: vec![RobotState::at_rest(1.0, 2.0, 0.5); 3],
                    asked: vec![2],
                    sent_to: vec![3],
                    mode: Some("liar".into()),
                    ..Default::default()
                }),
                None,
                None,
            ],
            events: Vec::new(),
            contacts: vec![(1, 2)],
        };
        let mut out = Vec::new();
        encode(&snap, &mut out).unwrap();
        assert_eq!(decode(&out).unwrap(), snap);
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn damaged_snapshots_decode_or_fail(
            flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
            cut in any::<prop::sample::Index>(),
            truncate in any::<bool>(),
            extra in prop::collection::vec(any::<u8>(), 0..4),
        ) {
            let mut bytes = encoded();
            for (at, value) in flips {
                let i = at.index(bytes.len());
                bytes[i] = value;
            }
            if truncate {
                bytes.truncate(cut.index(bytes.len()));
            }
            bytes.extend(extra);
            let _ = decode(&bytes);
        }
    }
}
