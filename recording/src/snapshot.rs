//! The `/swarm/snapshot` message layout (format 5; formats 2 to 4 still read).
//!
//! CBOR through serde, with the field names of [`TickSnapshot`] and
//! [`AgentSnapshot`]. Each agent's O(N) rows (`trust`, `predictability`,
//! `peer_estimates`) are RFC 8746 typed arrays (tag 86: binary64, little
//! endian; indices tag 70: uint32, little endian): bit-exact (NaN payloads
//! and -0.0 included), written and read with a copy.
//!
//! Writing every row every tick is O(N²) per tick (at 200 robots, 2 MB a
//! tick). Format 3 writes an agent's rows in full only at its *keyframes*
//! (see [`RowMemory::is_keyframe`]) and otherwise only the `trust` and
//! `predictability` entries whose bits changed since the agent's previous
//! message, as (`trust_at` indices, `trust` values) pairs; peer estimates,
//! which every agent's prediction moves on every tick, go only into
//! keyframes. Format 4 adds `predictability_decayed_at`: the indices of the
//! predictability entries that took eq 180's decay step (see [`decayed`]),
//! which are most of the changes in a large swarm (a robot hears from a few
//! peers a tick; every other entry above −1 decays), written without their
//! values. [`RowReader`] rebuilds the full trust and predictability rows
//! of every tick exactly; a read-back agent's `peer_estimates` is empty on
//! its ticks without a keyframe. Format 5 rounds the robot states (truth,
//! estimate, peer estimates) with [`recorded_state`] (an exact f64
//! position is nearly incompressible, and at 200 robots those states were
//! a third of the file), and writes an agent's counters whole only at its
//! keyframes and otherwise as differences (`counters_delta`).
//!
//! A format-2 message is a format-3 keyframe without the `keyframe` field,
//! so both decode through the same mirror structs. The mirror structs below
//! destructure and build the shared types exhaustively: a field added to
//! them does not compile until it is added here too (with
//! `#[serde(default)]` on the reading side, so older files still read).

use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use swarm_common::results::{AgentCounters, EventKind, EventRecord};
use swarm_common::scenario::Target;
use swarm_common::snapshot::{AgentSnapshot, TickSnapshot};
use swarm_common::{AgentId, RobotState};

use crate::encode::{recorded_state, to_pose_resolution};

/// CBOR tag of a typed array of little-endian binary64 (RFC 8746).
const F64_LE: u64 = 86;

/// CBOR tag of a typed array of little-endian uint32 (RFC 8746).
const U32_LE: u64 = 70;

/// Floats per robot state in `peer_estimates`.
const STATE_LEN: usize = 5;

/// One agent's trust and predictability rows and counters as last
/// written or read.
#[derive(Clone, Debug, Default, PartialEq)]
struct Rows {
    trust: Vec<f64>,
    predictability: Vec<f64>,
    counters: AgentCounters,
}

/// What the writer remembers between ticks: each agent's rows as last
/// written, and which agents write a keyframe at the tick being encoded.
pub(crate) struct RowMemory {
    keyframe_every: u64,
    ids: Vec<AgentId>,
    /// None after a tick without the agent's report.
    last: Vec<Option<Rows>>,
    keyframes: Vec<bool>,
    /// The tick `keyframes` was planned for.
    planned: Option<u64>,
    /// Eq 180's decay of a predictability entry without data (λ3).
    predictability_decay: f64,
}

impl RowMemory {
    /// `keyframe_every` 0 is taken as 1 (every tick a keyframe);
    /// `predictability_decay` is the scenario's λ3.
    pub fn new(ids: &[AgentId], keyframe_every: u64, predictability_decay: f64) -> Self {
        Self {
            keyframe_every: keyframe_every.max(1),
            ids: ids.to_vec(),
            last: vec![None; ids.len()],
            keyframes: vec![false; ids.len()],
            planned: None,
            predictability_decay,
        }
    }

    /// Decides which agents of `snap` write their full rows. Agent index i
    /// does at the ticks with tick mod K = i mod K (K = `keyframe_every`;
    /// spread so that no tick carries every agent's rows), at its first
    /// report after ticks without one (the start, a kill, a lost report),
    /// at a restart or rejoin event of its own, and when its rows changed
    /// length.
    pub fn plan(&mut self, snap: &TickSnapshot) {
        self.planned = Some(snap.tick);
        let k = self.keyframe_every;
        for (i, (agent, keyframe)) in snap.agents.iter().zip(&mut self.keyframes).enumerate() {
            let Some(agent) = agent else {
                *keyframe = false;
                continue;
            };
            let id = self.ids[i];
            let restarted = snap.events.iter().any(|e| {
                e.id == Target::Agent(id)
                    && matches!(
                        e.kind,
                        EventKind::Restart | EventKind::Rejoin | EventKind::Reconnect
                    )
            });
            *keyframe = snap.tick % k == i as u64 % k
                || restarted
                || self.last[i].as_ref().is_none_or(|last| {
                    last.trust.len() != agent.trust.len()
                        || last.predictability.len() != agent.predictability.len()
                });
        }
    }

    /// Whether agent index `i` writes a keyframe at the tick last planned.
    pub fn is_keyframe(&self, i: usize) -> bool {
        self.keyframes[i]
    }

    /// The tick has been written: its rows are what later changes are
    /// taken against.
    fn remember(&mut self, snap: &TickSnapshot) {
        for (agent, last) in snap.agents.iter().zip(&mut self.last) {
            match (agent, last) {
                (None, last) => *last = None,
                (Some(a), Some(rows)) => {
                    rows.trust.clone_from(&a.trust);
                    rows.predictability.clone_from(&a.predictability);
                    rows.counters = a.counters;
                }
                (Some(a), last) => {
                    *last = Some(Rows {
                        trust: a.trust.clone(),
                        predictability: a.predictability.clone(),
                        counters: a.counters,
                    })
                }
            }
        }
    }
}

/// Encodes `snap` (format 5) at the end of `out`, with the keyframes
/// `memory` planned for it (planned here if they were not), and remembers
/// its rows.
pub(crate) fn encode(
    snap: &TickSnapshot,
    memory: &mut RowMemory,
    out: &mut Vec<u8>,
) -> Result<(), String> {
    let TickSnapshot {
        tick,
        time_s,
        truth,
        agents,
        events,
        contacts,
    } = snap;
    if agents.len() != memory.last.len() {
        return Err(format!(
            "{} agents, the recording has {}",
            agents.len(),
            memory.last.len()
        ));
    }
    if memory.planned != Some(*tick) {
        memory.plan(snap);
    }
    let wire = TickOut {
        tick: *tick,
        time_s: *time_s,
        truth: RecordedStates(truth),
        agents: agents
            .iter()
            .enumerate()
            .map(|(i, a)| {
                a.as_ref().map(|a| match &memory.last[i] {
                    Some(last) if !memory.keyframes[i] => {
                        AgentOut::changes(a, last, memory.predictability_decay)
                    }
                    _ => AgentOut::keyframe(a),
                })
            })
            .collect(),
        events,
        contacts,
    };
    ciborium::into_writer(&wire, out).map_err(|e| e.to_string())?;
    memory.remember(snap);
    Ok(())
}

/// Rebuilds the full rows from keyframes and changes, tick after tick.
#[derive(Default)]
pub(crate) struct RowReader {
    last: Vec<Option<Rows>>,
}

/// Decodes one format-2 to 5 snapshot, the next of the file; the
/// whole of `data` must be used.
pub(crate) fn decode(data: &[u8], rows: &mut RowReader) -> Result<TickSnapshot, String> {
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
    if rows.last.len() < agents.len() {
        rows.last.resize(agents.len(), None);
    }
    let agents = agents
        .into_iter()
        .zip(&mut rows.last)
        .enumerate()
        .map(|(i, (a, last))| {
            a.map(|a| a.into_snapshot(last))
                .transpose()
                .map_err(|e| format!("agent {}: {e}", i + 1))
        })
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
    truth: RecordedStates<'a>,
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

/// States written as [`recorded_state`] gives them, without a copy.
struct RecordedStates<'a>(&'a [RobotState]);

impl Serialize for RecordedStates<'_> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_seq(self.0.iter().map(recorded_state))
    }
}

#[derive(Serialize)]
struct AgentOut<'a> {
    mode: &'a Option<String>,
    estimate: RobotState,
    hops: u32,
    /// Full rows and peer estimates; otherwise changes only.
    keyframe: bool,
    /// The whole row at a keyframe, else the values at `trust_at`.
    trust: F64Array,
    #[serde(skip_serializing_if = "Option::is_none")]
    trust_at: Option<U32Array>,
    predictability: F64Array,
    #[serde(skip_serializing_if = "Option::is_none")]
    predictability_at: Option<U32Array>,
    /// Entries that took the decay step, with the step (format 4).
    #[serde(skip_serializing_if = "Option::is_none")]
    predictability_decayed_at: Option<U32Array>,
    #[serde(skip_serializing_if = "Option::is_none")]
    predictability_decay: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    peer_estimates: Option<F64Array>,
    asked: &'a [AgentId],
    sent_to: &'a [AgentId],
    /// Whole at a keyframe.
    #[serde(skip_serializing_if = "Option::is_none")]
    counters: Option<&'a AgentCounters>,
    /// Otherwise each counter's difference from the agent's previous
    /// message, modulo 2⁶⁴ (format 5): a few counts a tick, one byte each.
    #[serde(skip_serializing_if = "Option::is_none")]
    counters_delta: Option<[u64; AgentCounters::COUNT]>,
}

impl<'a> AgentOut<'a> {
    fn keyframe(a: &'a AgentSnapshot) -> Self {
        AgentOut {
            trust: F64Array::from_iter(a.trust.iter().copied()),
            predictability: F64Array::from_iter(a.predictability.iter().copied()),
            peer_estimates: Some(F64Array::from_iter(
                a.peer_estimates
                    .iter()
                    .flat_map(|s| [s.x, s.y, s.theta, s.v, s.omega])
                    .map(to_pose_resolution),
            )),
            ..AgentOut::keyframe_fields(a)
        }
    }

    /// The entries of `a`'s rows whose bits differ from `last` (same
    /// lengths: `RowMemory::plan` makes a keyframe otherwise), the
    /// predictability entries that took the step `decay` by their index
    /// only.
    fn changes(a: &'a AgentSnapshot, last: &Rows, decay: f64) -> Self {
        let trust = changed(&a.trust, &last.trust, None);
        let predictability = changed(&a.predictability, &last.predictability, Some(decay));
        let any_decayed = !predictability.decayed_at.0.is_empty();
        AgentOut {
            trust: trust.values,
            trust_at: Some(trust.at),
            predictability: predictability.values,
            predictability_at: Some(predictability.at),
            predictability_decayed_at: any_decayed.then_some(predictability.decayed_at),
            predictability_decay: any_decayed.then_some(decay),
            peer_estimates: None,
            keyframe: false,
            counters: None,
            counters_delta: Some(counters_delta(&last.counters, &a.counters)),
            ..AgentOut::keyframe_fields(a)
        }
    }

    /// The fields written the same way in keyframes and changes, with
    /// empty rows.
    fn keyframe_fields(a: &'a AgentSnapshot) -> Self {
        // Destructured so that a field added to the snapshot cannot be
        // left out of the recording unnoticed.
        let AgentSnapshot {
            mode,
            estimate,
            hops,
            trust: _,
            predictability: _,
            peer_estimates: _,
            asked,
            sent_to,
            counters,
        } = a;
        AgentOut {
            mode,
            estimate: recorded_state(estimate),
            hops: *hops,
            keyframe: true,
            trust: TypedArray(Vec::new()),
            trust_at: None,
            predictability: TypedArray(Vec::new()),
            predictability_at: None,
            predictability_decayed_at: None,
            predictability_decay: None,
            peer_estimates: None,
            asked,
            sent_to,
            counters: Some(counters),
            counters_delta: None,
        }
    }
}

/// `new − old` per counter, modulo 2⁶⁴ (a restart's reset included).
fn counters_delta(old: &AgentCounters, new: &AgentCounters) -> [u64; AgentCounters::COUNT] {
    let (old, mut new) = (old.to_array(), new.to_array());
    for (n, o) in new.iter_mut().zip(old) {
        *n = n.wrapping_sub(o);
    }
    new
}

/// A predictability entry after eq 180's step without data, as the agent
/// computes it; the writer and the reader share it, so an entry written as
/// decayed is rebuilt with the same bits.
fn decayed(old: f64, decay: f64) -> f64 {
    (old - decay).clamp(-1.0, 1.0)
}

/// The entries of a row whose bits differ from the last message's.
struct Changes {
    /// Indices of the entries set to `values`.
    at: U32Array,
    values: F64Array,
    /// Indices of the entries that equal [`decayed`] of their last value.
    decayed_at: U32Array,
}

/// The entries of `row` whose bits differ from `last`; with a `decay`,
/// those equal to [`decayed`] of their last value go by index only.
fn changed(row: &[f64], last: &[f64], decay: Option<f64>) -> Changes {
    let (mut at, mut values, mut decayed_at) = (Vec::new(), Vec::new(), Vec::new());
    for (j, (new, old)) in row.iter().zip(last).enumerate() {
        if new.to_bits() == old.to_bits() {
            continue;
        }
        let index = (j as u32).to_le_bytes();
        // Finite only: NaN arithmetic has no portable bits, and a reader in
        // another language may clamp a NaN differently.
        let finite = old.is_finite() && new.is_finite();
        if finite && decay.is_some_and(|d| decayed(*old, d).to_bits() == new.to_bits()) {
            decayed_at.extend_from_slice(&index);
        } else {
            at.extend_from_slice(&index);
            values.extend_from_slice(&new.to_le_bytes());
        }
    }
    Changes {
        at: TypedArray(at),
        values: TypedArray(values),
        decayed_at: TypedArray(decayed_at),
    }
}

/// A format-2 message has no `keyframe` field: every row in it is full.
fn format_2_keyframe() -> bool {
    true
}

#[derive(Deserialize)]
struct AgentIn {
    mode: Option<String>,
    estimate: RobotState,
    hops: u32,
    #[serde(default = "format_2_keyframe")]
    keyframe: bool,
    trust: F64Array,
    #[serde(default)]
    trust_at: Option<U32Array>,
    predictability: F64Array,
    #[serde(default)]
    predictability_at: Option<U32Array>,
    #[serde(default)]
    predictability_decayed_at: Option<U32Array>,
    #[serde(default)]
    predictability_decay: Option<f64>,
    #[serde(default)]
    peer_estimates: Option<F64Array>,
    asked: Vec<AgentId>,
    sent_to: Vec<AgentId>,
    /// Absent from format-5 changes.
    #[serde(default)]
    counters: Option<AgentCounters>,
    #[serde(default)]
    counters_delta: Option<Vec<u64>>,
}

impl AgentIn {
    /// The agent's snapshot, its rows rebuilt on `last` (its rows as of its
    /// previous message), which it then updates.
    fn into_snapshot(self, last: &mut Option<Rows>) -> Result<AgentSnapshot, String> {
        let rows = if self.keyframe {
            if self.trust_at.is_some()
                || self.predictability_at.is_some()
                || self.predictability_decayed_at.is_some()
                || self.predictability_decay.is_some()
                || self.counters_delta.is_some()
            {
                return Err("a keyframe with row changes".into());
            }
            if self.peer_estimates.is_none() {
                return Err("a keyframe without peer estimates".into());
            }
            let Some(counters) = self.counters else {
                return Err("a keyframe without counters".into());
            };
            Rows {
                trust: self.trust.to_f64s("trust")?,
                predictability: self.predictability.to_f64s("predictability")?,
                counters,
            }
        } else {
            let Some(mut rows) = last.take() else {
                return Err("row changes before the agent's first keyframe".into());
            };
            let (Some(trust_at), Some(predictability_at)) = (self.trust_at, self.predictability_at)
            else {
                return Err("changes without their indices".into());
            };
            apply(
                &mut rows.trust,
                &trust_at.to_u32s("trust")?,
                &self.trust,
                "trust",
            )?;
            let set = predictability_at.to_u32s("predictability")?;
            apply(
                &mut rows.predictability,
                &set,
                &self.predictability,
                "predictability",
            )?;
            match (self.predictability_decayed_at, self.predictability_decay) {
                (None, None) => {}
                (Some(at), Some(decay)) => apply_decay(&mut rows.predictability, &at, decay, &set)?,
                _ => return Err("decayed predictability without its step or indices".into()),
            }
            // Whole counters in a change: formats 3 and 4.
            rows.counters = match (self.counters, self.counters_delta) {
                (Some(counters), None) => counters,
                (None, Some(delta)) => add_delta(&rows.counters, &delta)?,
                _ => return Err("changes need either counters or their delta".into()),
            };
            rows
        };
        let peers = match self.peer_estimates {
            Some(p) => p.to_f64s("peer_estimates")?,
            None => Vec::new(),
        };
        if peers.len() % STATE_LEN != 0 {
            return Err(format!(
                "peer_estimates holds {} floats, not a multiple of {STATE_LEN}",
                peers.len()
            ));
        }
        let snapshot = AgentSnapshot {
            mode: self.mode,
            estimate: self.estimate,
            hops: self.hops,
            trust: rows.trust.clone(),
            predictability: rows.predictability.clone(),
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
            counters: rows.counters,
        };
        *last = Some(rows);
        Ok(snapshot)
    }
}

/// `old + delta` per counter, modulo 2⁶⁴ (undoes [`counters_delta`]).
fn add_delta(old: &AgentCounters, delta: &[u64]) -> Result<AgentCounters, String> {
    let mut sum = old.to_array();
    if delta.len() != sum.len() {
        return Err(format!(
            "{} counter deltas for {} counters",
            delta.len(),
            sum.len()
        ));
    }
    for (s, d) in sum.iter_mut().zip(delta) {
        *s = s.wrapping_add(*d);
    }
    Ok(AgentCounters::from_array(sum))
}

/// Sets `row[at[k]] = values[k]` for every k.
fn apply(row: &mut [f64], at: &[u32], values: &F64Array, what: &str) -> Result<(), String> {
    let values = values.to_f64s(what)?;
    if at.len() != values.len() {
        return Err(format!(
            "{} {what} indices for {} values",
            at.len(),
            values.len()
        ));
    }
    let len = row.len();
    for (&j, v) in at.iter().zip(values) {
        *row.get_mut(j as usize)
            .ok_or_else(|| format!("{what} index {j} is outside the row of {len}"))? = v;
    }
    Ok(())
}

/// Sets `row[j] = decayed(row[j], decay)` for every j in `at`, which must
/// increase and share no index with `set` (the entries given a value):
/// the writer lists each changed entry once.
fn apply_decay(row: &mut [f64], at: &U32Array, decay: f64, set: &[u32]) -> Result<(), String> {
    let len = row.len();
    let at = at.to_u32s("predictability_decayed")?;
    if at.windows(2).any(|w| w[0] >= w[1]) {
        return Err("predictability_decayed_at does not increase".into());
    }
    for j in at {
        if set.binary_search(&j).is_ok() {
            return Err(format!("predictability entry {j} is both set and decayed"));
        }
        let entry = row.get_mut(j as usize).ok_or_else(|| {
            format!("predictability_decayed_at index {j} is outside the row of {len}")
        })?;
        *entry = decayed(*entry, decay);
    }
    Ok(())
}

/// An RFC 8746 typed array with tag `TAG`: its values' little-endian bytes.
struct TypedArray<const TAG: u64>(Vec<u8>);

/// Tag 70: uint32, the indices of changed entries.
type U32Array = TypedArray<U32_LE>;
/// Tag 86: float64, rows and their changed values.
type F64Array = TypedArray<F64_LE>;

impl<const TAG: u64> TypedArray<TAG> {
    /// The values' bytes, `W` at a time; an error names the array `what`
    /// of element type `kind` when the length is not a multiple of `W`.
    fn values<const W: usize>(
        &self,
        what: &str,
        kind: &str,
    ) -> Result<impl Iterator<Item = [u8; W]> + '_, String> {
        if self.0.len() % W != 0 {
            return Err(format!(
                "{what} is a {kind} array of {} bytes, not a multiple of {W}",
                self.0.len()
            ));
        }
        Ok(self
            .0
            .chunks_exact(W)
            .map(|b| b.try_into().expect("a chunk of W bytes")))
    }
}

impl U32Array {
    fn to_u32s(&self, what: &str) -> Result<Vec<u32>, String> {
        Ok(self
            .values::<4>(&format!("{what}_at"), "uint32")?
            .map(u32::from_le_bytes)
            .collect())
    }
}

impl F64Array {
    fn from_iter(values: impl Iterator<Item = f64>) -> Self {
        let mut bytes = Vec::with_capacity(values.size_hint().0 * 8);
        for v in values {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        TypedArray(bytes)
    }

    fn to_f64s(&self, what: &str) -> Result<Vec<f64>, String> {
        Ok(self
            .values::<8>(what, "float64")?
            .map(f64::from_le_bytes)
            .collect())
    }
}

impl<const TAG: u64> Serialize for TypedArray<TAG> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        ciborium::tag::Required::<_, TAG>(Bytes(&self.0)).serialize(serializer)
    }
}

impl<'de, const TAG: u64> Deserialize<'de> for TypedArray<TAG> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let ciborium::tag::Required(ByteBuf(bytes)) =
            ciborium::tag::Required::<ByteBuf, TAG>::deserialize(deserializer)?;
        Ok(TypedArray(bytes))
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

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_common::results::EventRecord;

    /// λ3 of the rows below.
    const DECAY: f64 = 0.01;

    /// Three agents; agent index 1 is missing at ticks 3 and 4, and
    /// restarted (an event) at tick 8 without a gap.
    fn tick(t: u64) -> TickSnapshot {
        // Predictability entry 1 decays by DECAY a tick until it is held
        // at −1 (from tick 7); entry 2 changes otherwise every third tick.
        let quiet = (0..t).fold(-0.93, |p: f64, _| decayed(p, DECAY));
        let agent = |i: usize| AgentSnapshot {
            // Entry 2 changes at every tick, entry 0 never; entry 1 flips
            // between 0.0 and -0.0 (equal, but not the same bits).
            trust: vec![
                1.0,
                if t % 2 == 0 { 0.0 } else { -0.0 },
                0.5 - t as f64 * 0.01,
            ],
            predictability: vec![-1.0, quiet, (t / 3) as f64 * 0.1 - 0.5 + i as f64 * 0.01],
            peer_estimates: (0..3)
                .map(|j| RobotState::at_rest(t as f64, j as f64, i as f64))
                .collect(),
            hops: t as u32,
            ..Default::default()
        };
        TickSnapshot {
            tick: t,
            time_s: t as f64 * 0.05,
            truth: vec![RobotState::at_rest(1.0, 2.0, 0.5); 3],
            agents: (0..3)
                .map(|i| (i != 1 || !(3..5).contains(&t)).then(|| agent(i)))
                .collect(),
            events: if t == 8 {
                vec![EventRecord::new(t, EventKind::Restart, Target::Agent(2))]
            } else {
                Vec::new()
            },
            contacts: Vec::new(),
        }
    }

    /// Writes ticks 0..ticks with keyframes every `k`; returns each
    /// message and which agents it keyframed.
    fn write(ticks: u64, k: u64) -> Vec<(Vec<u8>, Vec<bool>)> {
        write_decaying(ticks, k, DECAY)
    }

    /// [`write`] with the writer's decay step `decay`.
    fn write_decaying(ticks: u64, k: u64, decay: f64) -> Vec<(Vec<u8>, Vec<bool>)> {
        let mut memory = RowMemory::new(&[1, 2, 3], k, decay);
        (0..ticks)
            .map(|t| {
                let snap = tick(t);
                memory.plan(&snap);
                let keyframes = (0..3).map(|i| memory.is_keyframe(i)).collect();
                let mut out = Vec::new();
                encode(&snap, &mut memory, &mut out).unwrap();
                (out, keyframes)
            })
            .collect()
    }

    #[test]
    fn encoding_without_a_plan_plans_the_tick_itself() {
        let mut memory = RowMemory::new(&[1, 2, 3], 5, DECAY);
        let unplanned: Vec<Vec<u8>> = (0..12)
            .map(|t| {
                let mut out = Vec::new();
                encode(&tick(t), &mut memory, &mut out).unwrap();
                out
            })
            .collect();
        let planned: Vec<Vec<u8>> = write(12, 5).into_iter().map(|(m, _)| m).collect();
        assert_eq!(unplanned, planned);
    }

    #[test]
    fn keyframes_come_in_turn_at_a_first_report_and_at_a_restart() {
        let keyframes: Vec<Vec<bool>> = write(12, 5).into_iter().map(|(_, k)| k).collect();
        let of = |i: usize| -> Vec<u64> { (0..12).filter(|&t| keyframes[t as usize][i]).collect() };
        assert_eq!(of(0), [0, 5, 10]);
        // Index 1: first report, its turns (1, 6, 11), back after the gap
        // (5), the restart at 8.
        assert_eq!(of(1), [0, 1, 5, 6, 8, 11]);
        assert_eq!(of(2), [0, 2, 7]);
        assert!(
            !keyframes[3][1] && !keyframes[4][1],
            "no keyframe while missing"
        );
    }

    #[test]
    fn the_rows_are_rebuilt_exactly_and_peer_estimates_kept_at_keyframes() {
        // Decay 0 is the format-3 layout: every changed entry with its value.
        for decay in [DECAY, 0.0] {
            rows_are_rebuilt_exactly(&write_decaying(12, 5, decay));
        }
        // Changes are the changed entries (two, and the sign flip), not the
        // rows: tick 9 (no keyframe) is smaller than tick 10 (one).
        let messages = write(12, 5);
        assert!(messages[9].0.len() < messages[10].0.len());
    }

    #[test]
    fn decayed_entries_are_written_by_their_index_only() {
        // Agent index 0 at tick 4 (no keyframe): entry 1 decayed, nothing
        // else in its predictability row changed.
        let field = |fields: &[(String, ciborium::Value)], name: &str| {
            fields
                .iter()
                .find(|(k, _)| k == name)
                .map(|(_, v)| match v {
                    ciborium::Value::Tag(_, bytes) => bytes.as_bytes().unwrap().clone(),
                    other => panic!("{name}: {other:?}"),
                })
        };
        let with = agent_0(&write(12, 5)[4].0);
        assert_eq!(
            field(&with, "predictability_decayed_at"),
            Some(1u32.to_le_bytes().to_vec())
        );
        assert_eq!(field(&with, "predictability_at"), Some(Vec::new()));
        assert_eq!(field(&with, "predictability"), Some(Vec::new()));
        // Without a decay step (format 3's layout) the entry and its value.
        let without = agent_0(&write_decaying(12, 5, 0.0)[4].0);
        assert_eq!(field(&without, "predictability_decayed_at"), None);
        assert_eq!(
            field(&without, "predictability_at"),
            Some(1u32.to_le_bytes().to_vec())
        );
        let quiet_at_4 = (0..4).fold(-0.93, |p: f64, _| decayed(p, DECAY));
        assert_eq!(
            field(&without, "predictability"),
            Some(quiet_at_4.to_le_bytes().to_vec())
        );
    }

    /// An agent's changes with `decayed_at` decayed by `decay` and `set`
    /// set to 0.2, read on rows of 0.5.
    fn read_changes(
        keyframe: bool,
        set: &[u32],
        decayed_at: Option<&[u32]>,
        decay: Option<f64>,
    ) -> Result<Vec<f64>, String> {
        let indices = |at: &[u32]| TypedArray(at.iter().flat_map(|j| j.to_le_bytes()).collect());
        let message = AgentIn {
            mode: None,
            estimate: RobotState::default(),
            hops: 0,
            keyframe,
            trust: TypedArray(Vec::new()),
            trust_at: (!keyframe).then(|| indices(&[])),
            predictability: F64Array::from_iter(set.iter().map(|_| 0.2)),
            predictability_at: (!keyframe).then(|| indices(set)),
            predictability_decayed_at: decayed_at.map(indices),
            predictability_decay: decay,
            peer_estimates: keyframe.then(|| TypedArray(Vec::new())),
            asked: Vec::new(),
            sent_to: Vec::new(),
            counters: Some(AgentCounters::default()),
            counters_delta: None,
        };
        let mut last = Some(Rows {
            trust: Vec::new(),
            predictability: vec![0.5; 3],
            counters: AgentCounters::default(),
        });
        message.into_snapshot(&mut last).map(|a| a.predictability)
    }

    /// The fields of the first agent of an encoded tick.
    fn agent_0(bytes: &[u8]) -> Vec<(String, ciborium::Value)> {
        let tick: ciborium::Value = ciborium::from_reader(bytes).unwrap();
        let agents = tick.into_map().unwrap().into_iter();
        let (_, agents) = agents
            .into_iter()
            .find(|(k, _)| k.as_text() == Some("agents"))
            .unwrap();
        let first = agents.into_array().unwrap().remove(0).into_map().unwrap();
        first
            .into_iter()
            .map(|(k, v)| (k.into_text().unwrap(), v))
            .collect()
    }

    #[test]
    fn counters_between_keyframes_are_their_differences() {
        let ids = [1, 2, 3];
        let mut memory = RowMemory::new(&ids, 100, 0.0);
        let mut reader = RowReader::default();
        let mut counters = AgentCounters {
            states_sent: 7,
            ekf_errors: u64::MAX,
            ..Default::default()
        };
        for t in 0..4 {
            let mut snap = tick(t);
            // One up, one wrapping past 2⁶⁴, and a reset at tick 3.
            counters.states_sent += 2;
            counters.ekf_errors = counters.ekf_errors.wrapping_add(1);
            if t == 3 {
                counters = AgentCounters::default();
            }
            for a in snap.agents.iter_mut().flatten() {
                a.counters = counters;
            }
            let mut out = Vec::new();
            encode(&snap, &mut memory, &mut out).unwrap();
            let agent = agent_0(&out);
            let field = |name: &str| agent.iter().find(|(k, _)| k == name).map(|(_, v)| v);
            assert_eq!(field("counters").is_some(), t == 0, "tick {t}");
            if t > 0 {
                // Small differences, and the wrap and the reset as such.
                let delta: Vec<u64> = field("counters_delta")
                    .unwrap()
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|v| u64::try_from(v.as_integer().unwrap()).unwrap())
                    .collect();
                let mut want = [0; AgentCounters::COUNT];
                if t < 3 {
                    want[0] = 2;
                    want[8] = 1;
                } else {
                    want[0] = 0u64.wrapping_sub(7 + 2 * 3);
                    want[8] = 0u64.wrapping_sub(2);
                }
                assert_eq!(delta, want, "tick {t}");
            }
            let back = decode(&out, &mut reader).unwrap();
            for a in back.agents.iter().flatten() {
                assert_eq!(a.counters, counters, "tick {t}");
            }
        }
        // A change with neither is refused, and one with both.
        for (counters, counters_delta) in [
            (None, None),
            (
                Some(AgentCounters::default()),
                Some(vec![0; AgentCounters::COUNT]),
            ),
        ] {
            let message = AgentIn {
                counters,
                counters_delta,
                ..changes_in()
            };
            let mut last = Some(Rows::default());
            assert!(message.into_snapshot(&mut last).is_err());
        }
    }

    #[test]
    fn whole_counters_in_a_change_are_taken_as_they_are() {
        // Formats 3 and 4 write every message's counters whole.
        let counters = AgentCounters {
            states_sent: 41,
            ekf_errors: 3,
            ..Default::default()
        };
        let message = AgentIn {
            counters: Some(counters),
            counters_delta: None,
            ..changes_in()
        };
        let mut last = Some(Rows {
            counters: AgentCounters {
                states_sent: 7,
                ..Default::default()
            },
            ..Rows::default()
        });
        let back = message.into_snapshot(&mut last).unwrap();
        assert_eq!(back.counters, counters);
        assert_eq!(last.unwrap().counters, counters, "remembered for the next");
    }

    /// An empty change of an agent, counters unchanged.
    fn changes_in() -> AgentIn {
        AgentIn {
            mode: None,
            estimate: RobotState::default(),
            hops: 0,
            keyframe: false,
            trust: TypedArray(Vec::new()),
            trust_at: Some(TypedArray(Vec::new())),
            predictability: TypedArray(Vec::new()),
            predictability_at: Some(TypedArray(Vec::new())),
            predictability_decayed_at: None,
            predictability_decay: None,
            peer_estimates: None,
            asked: Vec::new(),
            sent_to: Vec::new(),
            counters: None,
            counters_delta: Some(vec![0; AgentCounters::COUNT]),
        }
    }

    #[test]
    fn decayed_entries_are_checked_on_reading() {
        let down = decayed(0.5, DECAY);
        assert_eq!(
            read_changes(false, &[1], Some(&[0, 2]), Some(DECAY)),
            Ok(vec![down, 0.2, down])
        );
        let refused = |e: Result<Vec<f64>, String>, what: &str| {
            let e = e.unwrap_err();
            assert!(e.contains(what), "{e}");
        };
        refused(
            read_changes(false, &[], Some(&[1]), None),
            "without its step",
        );
        refused(
            read_changes(false, &[], None, Some(DECAY)),
            "without its step",
        );
        refused(
            read_changes(false, &[], Some(&[3]), Some(DECAY)),
            "outside the row",
        );
        refused(
            read_changes(false, &[], Some(&[2, 1]), Some(DECAY)),
            "does not increase",
        );
        refused(
            read_changes(false, &[], Some(&[1, 1]), Some(DECAY)),
            "does not increase",
        );
        refused(
            read_changes(false, &[1], Some(&[1]), Some(DECAY)),
            "both set and decayed",
        );
        refused(
            read_changes(true, &[], None, Some(DECAY)),
            "a keyframe with row changes",
        );
    }

    #[test]
    fn non_finite_entries_are_written_with_their_values() {
        // decayed(∞) is 1: the step would rebuild it, but only finite
        // entries go by index.
        assert_eq!(decayed(f64::INFINITY, DECAY), 1.0);
        let changes = changed(&[1.0, 0.25], &[f64::INFINITY, 0.25], Some(DECAY));
        assert!(changes.decayed_at.0.is_empty());
        assert_eq!(changes.at.0, 0u32.to_le_bytes());
        assert_eq!(changes.values.0, 1.0f64.to_le_bytes());
    }

    fn rows_are_rebuilt_exactly(messages: &[(Vec<u8>, Vec<bool>)]) {
        let mut reader = RowReader::default();
        for (t, (bytes, keyframes)) in messages.iter().enumerate() {
            let back = decode(bytes, &mut reader).unwrap();
            let want = tick(t as u64);
            assert_eq!(back.agents.len(), 3);
            for (i, (b, w)) in back.agents.iter().zip(&want.agents).enumerate() {
                let (Some(b), Some(w)) = (b, w) else {
                    assert_eq!(b.is_none(), w.is_none(), "tick {t} agent {i}");
                    continue;
                };
                let bits = |r: &[f64]| r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&b.trust), bits(&w.trust), "trust, tick {t} agent {i}");
                assert_eq!(bits(&b.predictability), bits(&w.predictability));
                if keyframes[i] {
                    assert_eq!(b, w, "tick {t} agent {i}");
                } else {
                    assert!(b.peer_estimates.is_empty(), "tick {t} agent {i}");
                    assert_eq!(
                        AgentSnapshot {
                            peer_estimates: w.peer_estimates.clone(),
                            ..b.clone()
                        },
                        *w
                    );
                }
            }
        }
    }

    #[test]
    fn changes_without_a_keyframe_before_them_are_refused() {
        let messages = write(3, 5);
        let mut reader = RowReader::default();
        // Tick 1 holds agent index 0's changes; read without tick 0.
        let e = decode(&messages[1].0, &mut reader).unwrap_err();
        assert!(e.contains("before the agent's first keyframe"), "{e}");
    }

    #[test]
    fn every_tick_is_a_keyframe_with_keyframe_every_1() {
        for k in [1, 0] {
            for (t, (_, keyframes)) in write(6, k).iter().enumerate() {
                let present: Vec<bool> =
                    tick(t as u64).agents.iter().map(Option::is_some).collect();
                assert_eq!(*keyframes, present, "tick {t}, keyframe_every {k}");
            }
        }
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

    fn snap(tick: u64, trust_1: f64) -> TickSnapshot {
        TickSnapshot {
            tick,
            time_s: 0.35,
            truth: vec![RobotState::at_rest(1.0, 2.0, 0.5); 3],
            agents: vec![
                Some(AgentSnapshot {
                    trust: vec![1.0, trust_1, -0.25],
                    // Tick 1's entries decayed: the fuzzing reaches them.
                    predictability: [0.0, 0.5, 1.0]
                        .map(|p| if tick == 0 { p } else { decayed(p, 0.01) })
                        .to_vec(),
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
        }
    }

    /// A keyframe (tick 0) and a message of changes (tick 1).
    fn encoded() -> [Vec<u8>; 2] {
        let mut memory = RowMemory::new(&[1, 2, 3], 100, 0.01);
        let mut reader = RowReader::default();
        [snap(0, 0.5), snap(1, 0.25)].map(|s| {
            let mut out = Vec::new();
            memory.plan(&s);
            encode(&s, &mut memory, &mut out).unwrap();
            let mut back = decode(&out, &mut reader).unwrap();
            if s.tick == 1 {
                back.agents[0].as_mut().unwrap().peer_estimates =
                    s.agents[0].as_ref().unwrap().peer_estimates.clone();
            }
            assert_eq!(back, s);
            out
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 10_000, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn damaged_snapshots_decode_or_fail(
            changes in any::<bool>(),
            flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
            cut in any::<prop::sample::Index>(),
            truncate in any::<bool>(),
            extra in prop::collection::vec(any::<u8>(), 0..4),
        ) {
            let [keyframe, later] = encoded();
            let mut reader = RowReader::default();
            let mut bytes = if changes {
                decode(&keyframe, &mut reader).unwrap();
                later
            } else {
                keyframe
            };
            for (at, value) in flips {
                let i = at.index(bytes.len());
                bytes[i] = value;
            }
            if truncate {
                bytes.truncate(cut.index(bytes.len()));
            }
            bytes.extend(extra);
            let _ = decode(&bytes, &mut reader);
        }
    }
}
