//! Reading `recording.mcap` back.

use crate::error::RecordingError;
use crate::snapshot::RowReader;
use crate::{
    FORMAT_VERSION, FORMAT_VERSION_1, FORMAT_VERSION_2, FORMAT_VERSION_3, FORMAT_VERSION_4,
    METADATA_NAME, SNAPSHOT_ENCODING, SNAPSHOT_TOPIC,
};
use mcap::parse_record;
use mcap::records::{Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;
use swarm_common::snapshot::{RunInfo, TickSnapshot};
use swarm_common::{AgentId, Detection, Fix, FixCandidate, InReach, Proximity, SensorPacket};

/// A recording as read back.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    pub info: RunInfo,
    /// Every recorded tick, in the order written, with every agent's whole
    /// trust and predictability rows. An agent's `peer_estimates` are
    /// empty on the ticks that were not one of its keyframes (format 3;
    /// see recording/README.md), never filled in.
    pub ticks: Vec<TickSnapshot>,
    /// False when the file was cut off (the writer died before finishing):
    /// `ticks` then holds what was flushed before.
    pub complete: bool,
}

/// Reads the run's metadata and every tick snapshot.
///
/// A file cut off after its metadata (a crashed run) is read up to its last
/// complete chunk and returned with `complete == false`; damage inside a
/// complete file is an error.
pub fn read(path: &Path) -> Result<Recording, RecordingError> {
    let mut info = None;
    let mut format_1 = false;
    let mut snapshot_channel = None;
    let mut rows = RowReader::default();
    let mut ticks = Vec::new();
    let mut footer = false;
    let cut_off = scan(path, |record| {
        match record {
            Record::Metadata(m) if m.name == METADATA_NAME => {
                info = Some(parse_metadata(path, &m)?);
                format_1 = m.metadata.get("format").map(String::as_str) == Some(FORMAT_VERSION_1);
            }
            Record::Channel(c) if c.topic == SNAPSHOT_TOPIC => {
                if c.message_encoding != SNAPSHOT_ENCODING {
                    return Err(RecordingError::BadMetadata {
                        path: path.into(),
                        what: format!(
                            "channel {SNAPSHOT_TOPIC} has message encoding {:?}, expected {SNAPSHOT_ENCODING:?}",
                            c.message_encoding
                        ),
                    });
                }
                snapshot_channel = Some(c.id);
            }
            Record::Message { header, data } if Some(header.channel_id) == snapshot_channel => {
                let bad = |what: String| RecordingError::BadSnapshot {
                    path: path.into(),
                    index: ticks.len(),
                    log_time_ns: header.log_time,
                    what,
                };
                let snap = if format_1 {
                    decode_format_1(&data)
                } else {
                    crate::snapshot::decode(&data, &mut rows)
                }
                .map_err(bad)?;
                ticks.push(snap);
            }
            Record::Footer(_) => footer = true,
            _ => {}
        }
        Ok(Flow::Continue)
    })?;
    let info = info.ok_or_else(|| RecordingError::NoMetadata { path: path.into() })?;
    Ok(Recording {
        info,
        ticks,
        // A footer without the closing magic after it is a file cut short by
        // a byte or a few: not complete.
        complete: footer && !cut_off,
    })
}

/// What one agent was given at one tick, as `/agent/ID/sensors` recorded
/// it ([`RecordOptions::sensors`](crate::RecordOptions::sensors)): the
/// world's sensor packet and the camera fix it took, bit for bit.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorSample {
    /// Its tick is the sample's.
    pub packet: SensorPacket,
    pub fix: Option<Fix>,
}

/// The JSON of `/agent/ID/sensors` (see `encode.rs`).
#[derive(serde::Deserialize)]
struct SensorJson {
    accel: f64,
    fix: Option<FixJson>,
    gyro: f64,
    in_reach: Vec<AgentId>,
    proximity: Vec<Detection>,
    robot: AgentId,
    tick: u64,
    wheel_left: f64,
    wheel_right: f64,
}

#[derive(serde::Deserialize)]
struct FixJson {
    candidates: Vec<FixCandidate>,
    frame_tick: u64,
}

/// Reads every `/agent/ID/sensors` message, in the order written (tick by
/// tick, robots in `agent_ids` order); empty if the run did not record them.
pub fn read_sensors(path: &Path) -> Result<Vec<SensorSample>, RecordingError> {
    let mut channels = std::collections::HashMap::new();
    let mut samples = Vec::new();
    scan(path, |record| {
        match record {
            Record::Channel(c)
                if c.topic.starts_with("/agent/") && c.topic.ends_with("/sensors") =>
            {
                channels.insert(c.id, c.topic.clone());
            }
            Record::Message { header, data } => {
                let Some(topic) = channels.get(&header.channel_id) else {
                    return Ok(Flow::Continue);
                };
                let json: SensorJson =
                    serde_json::from_slice(&data).map_err(|e| RecordingError::BadSensors {
                        path: path.into(),
                        topic: topic.clone(),
                        log_time_ns: header.log_time,
                        what: e.to_string(),
                    })?;
                samples.push(SensorSample {
                    packet: SensorPacket {
                        tick: json.tick,
                        robot: json.robot,
                        accel: json.accel,
                        gyro: json.gyro,
                        wheel_left: json.wheel_left,
                        wheel_right: json.wheel_right,
                        proximity: Proximity::new(&json.proximity),
                        in_reach: InReach::new(json.in_reach),
                    },
                    fix: json
                        .fix
                        .and_then(|f| Fix::new(f.frame_tick, json.robot, &f.candidates)),
                });
            }
            _ => {}
        }
        Ok(Flow::Continue)
    })?;
    Ok(samples)
}

/// Reads only the run's metadata (it is the first record after the header,
/// so this stops early and ignores anything cut off later).
pub fn read_info(path: &Path) -> Result<RunInfo, RecordingError> {
    let mut info = None;
    scan(path, |record| match record {
        Record::Metadata(m) if m.name == METADATA_NAME => {
            info = Some(parse_metadata(path, &m)?);
            Ok(Flow::Stop)
        }
        _ => Ok(Flow::Continue),
    })?;
    info.ok_or_else(|| RecordingError::NoMetadata { path: path.into() })
}

enum Flow {
    Continue,
    Stop,
}

/// Streams the records of the file at `path` (chunks decompressed, each
/// chunk's CRC checked before any of its records is visited) until `visit`
/// says stop or the data ends. A file without the closing magic bytes was cut
/// off by a crash: its first unreadable record ends the scan quietly, since
/// everything before it is intact. Returns whether the file was cut off.
fn scan(
    path: &Path,
    mut visit: impl FnMut(Record<'_>) -> Result<Flow, RecordingError>,
) -> Result<bool, RecordingError> {
    let io = |source| RecordingError::Io {
        path: path.into(),
        action: "read",
        source,
    };
    let mut file = File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let mut magic = [0u8; 8];
    if file.read_exact(&mut magic).is_err() || magic[..] != *mcap::MAGIC {
        return Err(RecordingError::NotMcap { path: path.into() });
    }
    let cut_off = len < 16 || {
        file.seek(SeekFrom::End(-8)).map_err(io)?;
        file.read_exact(&mut magic).map_err(io)?;
        magic[..] != *mcap::MAGIC
    };
    file.seek(SeekFrom::Start(0)).map_err(io)?;

    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_end_magic(cut_off)
            .with_prevalidate_chunk_crcs(true)
            // Chunks close at about 4 MiB (plus one message); the limit only
            // stops damaged length fields from allocating gigabytes.
            .with_record_length_limit(256 << 20),
    );
    let mut file = BufReader::new(file);
    while let Some(event) = reader.next_event() {
        let record = match event.and_then(|event| match event {
            LinearReadEvent::ReadRequest(need) => Ok(Err(need)),
            LinearReadEvent::Record { opcode, data } => parse_record(opcode, data).map(Ok),
        }) {
            Ok(Ok(record)) => record,
            Ok(Err(need)) => {
                let n = file.read(reader.insert(need)).map_err(io)?;
                reader.notify_read(n);
                continue;
            }
            Err(_) if cut_off => return Ok(true),
            Err(source) => return Err(corrupt(path, source)),
        };
        if let Flow::Stop = visit(record)? {
            break;
        }
    }
    Ok(cut_off)
}

fn corrupt(path: &Path, source: mcap::McapError) -> RecordingError {
    RecordingError::Corrupt {
        path: path.into(),
        source,
    }
}

/// A format-1 snapshot: plain serde → CBOR of the shared type.
fn decode_format_1(data: &[u8]) -> Result<TickSnapshot, String> {
    let mut rest = data;
    let snap = ciborium::from_reader(&mut rest).map_err(|e| e.to_string())?;
    if !rest.is_empty() {
        return Err(format!("{} trailing bytes after the snapshot", rest.len()));
    }
    Ok(snap)
}

fn parse_metadata(path: &Path, m: &Metadata) -> Result<RunInfo, RecordingError> {
    let format = m.metadata.get("format").map(String::as_str).unwrap_or("");
    if ![
        FORMAT_VERSION,
        FORMAT_VERSION_4,
        FORMAT_VERSION_3,
        FORMAT_VERSION_2,
        FORMAT_VERSION_1,
    ]
    .contains(&format)
    {
        return Err(RecordingError::UnsupportedFormat {
            path: path.into(),
            found: format!("{format:?}"),
        });
    }
    let json = m
        .metadata
        .get("run_info_json")
        .ok_or_else(|| RecordingError::BadMetadata {
            path: path.into(),
            what: "no run_info_json key".into(),
        })?;
    serde_json::from_str(json).map_err(|e| RecordingError::BadMetadata {
        path: path.into(),
        what: format!("run_info_json: {e}"),
    })
}
