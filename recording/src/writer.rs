//! Writing `recording.mcap`, and serving the same channels live.

use crate::encode::{EncodeError, Messages, TickEncoder};
use crate::error::RecordingError;
use crate::live::LiveServer;
use crate::{FORMAT_VERSION, METADATA_NAME};
use foxglove::Encode;
use mcap::records::{MessageHeader, Metadata};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use swarm_common::snapshot::{FrameView, RunInfo, TickSnapshot};
use swarm_common::{Fix, SensorPacket};

/// How much to record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordOptions {
    /// Record every k-th camera frame (ticks divisible by k); 0 records none.
    /// The default 20 is 1 Hz at dt = 0.05 s.
    pub frame_every: u64,
    /// Wall-clock time after which a tick closes the current chunk and
    /// flushes it to the file, bounding what a crash can lose.
    pub flush_interval: Duration,
    /// Every agent writes its whole trust, predictability and peer-estimate
    /// rows once in this many ticks (and at its first report after a gap or
    /// a restart), only the changed entries in between (recording/README.md,
    /// "Rows"); 1 writes them every tick. None (the default):
    /// [`default_keyframe_every`](crate::default_keyframe_every) of the
    /// swarm's size.
    pub keyframe_every: Option<u64>,
    /// Record every agent's sensor packet and camera fix, each tick, on
    /// `/agent/ID/sensors` (recording/README.md, "Sensors"). Off by default:
    /// noisy sensor values do not compress; at 200 robots the file is 1.8
    /// times as large.
    pub sensors: bool,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            frame_every: 20,
            flush_interval: Duration::from_secs(1),
            keyframe_every: None,
            sensors: false,
        }
    }
}

/// Where a [`Recorder`] sends a run.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Outputs {
    /// The MCAP file (`DIR/recording.mcap`).
    pub file: Option<PathBuf>,
    /// Serve the Foxglove WebSocket protocol on this address (port 0: any
    /// free port; [`Recorder::foxglove_addr`] tells which).
    pub foxglove: Option<SocketAddr>,
}

/// Writes one run's recording tick by tick, to the MCAP file, to live
/// Foxglove clients, or both; each tick is converted into messages once
/// and both outputs get the same bytes.
///
/// Dropped without [`finish`](Self::finish) (e.g. while unwinding from a
/// panic), the MCAP writer still closes the file with its summary, ignoring
/// errors. If the process dies without unwinding, the file holds everything
/// up to the last flush (at most `flush_interval` of wall time is lost) and
/// [`read`](crate::read) returns that prefix with `complete == false`.
pub struct Recorder {
    encoder: TickEncoder,
    options: RecordOptions,
    file: Option<FileOutput>,
    live: Option<LiveServer>,
}

struct FileOutput {
    path: PathBuf,
    writer: McapWriter,
    /// The MCAP channel id of each of the encoder's channels.
    channels: Vec<u16>,
    last_flush: Instant,
}

impl Recorder {
    /// Creates (truncates) `path` and writes the run's metadata, flushed at
    /// once so that even a run that dies at its first tick leaves a file
    /// [`read_info`](crate::read_info) can reproduce it from.
    pub fn create(
        path: &Path,
        info: &RunInfo,
        options: RecordOptions,
    ) -> Result<Recorder, RecordingError> {
        let encoder = TickEncoder::new(info, options.keyframe_every, options.sensors);
        let file = FileOutput::create(path, info, &encoder)?;
        Ok(Recorder {
            encoder,
            options,
            file: Some(file),
            live: None,
        })
    }

    /// A recorder for `outputs` (the file as [`create`](Self::create) makes
    /// it), or None when there are none.
    pub fn open(
        outputs: &Outputs,
        info: &RunInfo,
        options: RecordOptions,
    ) -> Result<Option<Recorder>, RecordingError> {
        let encoder = TickEncoder::new(info, options.keyframe_every, options.sensors);
        let file = match &outputs.file {
            Some(path) => Some(FileOutput::create(path, info, &encoder)?),
            None => None,
        };
        let live = match outputs.foxglove {
            Some(addr) => Some(LiveServer::start(
                addr,
                &format!("swarm {}", info.run_id),
                encoder.channels(),
            )?),
            None => None,
        };
        if file.is_none() && live.is_none() {
            return Ok(None);
        }
        Ok(Some(Recorder {
            encoder,
            options,
            file,
            live,
        }))
    }

    /// The address the Foxglove WebSocket server listens on, if serving.
    pub fn foxglove_addr(&self) -> Option<SocketAddr> {
        self.live.as_ref().map(LiveServer::addr)
    }

    /// Whether [`record_frame`](Self::record_frame) would keep the frame of
    /// `tick`; callers skip rendering or copying frames on other ticks.
    pub fn wants_frame(&self, tick: u64) -> bool {
        self.options.frame_every != 0 && tick % self.options.frame_every == 0
    }

    /// Records a camera frame on /camera if [`wants_frame`](Self::wants_frame)
    /// says so, otherwise does nothing.
    pub fn record_frame(&mut self, frame: &FrameView) -> Result<(), RecordingError> {
        if !self.wants_frame(frame.tick) {
            return Ok(());
        }
        let messages = match self.encoder.frame(frame) {
            Ok(messages) => messages,
            Err(e) => return Err(input_error(&self.file, &self.live, e)),
        };
        send(&mut self.file, &self.live, messages)
    }

    /// Whether [`record_sensors`](Self::record_sensors) records
    /// ([`RecordOptions::sensors`]).
    pub fn records_sensors(&self) -> bool {
        self.options.sensors
    }

    /// Records what each live agent (`alive`, in `agent_ids` order) is given
    /// at `tick`: its sensor packet and the camera fix among `fixes` for its
    /// robot, if [`RecordOptions::sensors`] is on; otherwise does nothing.
    pub fn record_sensors(
        &mut self,
        tick: u64,
        packets: &[SensorPacket],
        fixes: &[Fix],
        alive: &[bool],
    ) -> Result<(), RecordingError> {
        if !self.options.sensors {
            return Ok(());
        }
        let messages = match self.encoder.sensors(tick, packets, fixes, alive) {
            Ok(messages) => messages,
            Err(e) => return Err(input_error(&self.file, &self.live, e)),
        };
        send(&mut self.file, &self.live, messages)
    }

    /// Records one tick: the snapshot and every viewer channel.
    pub fn record(&mut self, snap: &TickSnapshot) -> Result<(), RecordingError> {
        let messages = match self.encoder.tick(snap) {
            Ok(messages) => messages,
            Err(e) => return Err(input_error(&self.file, &self.live, e)),
        };
        send(&mut self.file, &self.live, messages)?;
        if let Some(file) = &mut self.file {
            if file.last_flush.elapsed() >= self.options.flush_interval {
                file.flush()?;
            }
        }
        Ok(())
    }

    /// Closes the current chunk and writes it to the file now.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        match &mut self.file {
            Some(file) => file.flush(),
            None => Ok(()),
        }
    }

    /// Writes the file's summary (schemas, channels, statistics, indexes)
    /// and closes it; disconnects the live clients.
    pub fn finish(self) -> Result<(), RecordingError> {
        if let Some(live) = self.live {
            live.stop();
        }
        match self.file {
            Some(file) => finish_mcap(file.writer, &file.path),
            None => Ok(()),
        }
    }
}

/// Hands `messages` to each output.
fn send(
    file: &mut Option<FileOutput>,
    live: &Option<LiveServer>,
    messages: &Messages,
) -> Result<(), RecordingError> {
    if let Some(live) = live {
        live.publish(messages);
    }
    if let Some(file) = file {
        for (channel, payload) in messages.iter() {
            write_message(
                &mut file.writer,
                &file.path,
                file.channels[channel],
                messages.sequence,
                messages.time,
                payload,
            )?;
        }
    }
    Ok(())
}

/// An input that cannot be recorded, named by where it was going.
fn input_error(
    file: &Option<FileOutput>,
    live: &Option<LiveServer>,
    e: EncodeError,
) -> RecordingError {
    match (file, live) {
        (Some(file), _) => {
            let path = file.path.clone();
            match e {
                EncodeError::BadInput(what) => RecordingError::BadInput { path, what },
                EncodeError::Encode { what, reason } => {
                    RecordingError::Encode { path, what, reason }
                }
            }
        }
        (None, live) => RecordingError::Live {
            addr: live
                .as_ref()
                .map(LiveServer::addr)
                .expect("a recorder has an output"),
            what: match e {
                EncodeError::BadInput(what) => what,
                EncodeError::Encode { what, reason } => format!("cannot encode {what}: {reason}"),
            },
        },
    }
}

impl FileOutput {
    fn create(path: &Path, info: &RunInfo, encoder: &TickEncoder) -> Result<Self, RecordingError> {
        let write_err = |source| RecordingError::Write {
            path: path.into(),
            source,
        };
        let mut writer = create_mcap(path)?;
        writer
            .write_metadata(&Metadata {
                name: METADATA_NAME.into(),
                metadata: metadata(path, info)?,
            })
            .map_err(write_err)?;
        let mut channels = Vec::with_capacity(encoder.channels().len());
        for spec in encoder.channels() {
            // Schema id 0 is MCAP's "no schema"; identical schemas are
            // stored once.
            let schema_id = match &spec.schema {
                Some(s) => writer
                    .add_schema(&s.name, &s.encoding, &s.data)
                    .map_err(write_err)?,
                None => 0,
            };
            let id = writer
                .add_channel(
                    schema_id,
                    &spec.topic,
                    spec.message_encoding,
                    &spec.metadata,
                )
                .map_err(write_err)?;
            channels.push(id);
        }
        writer.flush().map_err(write_err)?;
        Ok(FileOutput {
            path: path.into(),
            writer,
            channels,
            last_flush: Instant::now(),
        })
    }

    fn flush(&mut self) -> Result<(), RecordingError> {
        self.writer
            .flush()
            .map_err(|source| RecordingError::Write {
                path: self.path.clone(),
                source,
            })?;
        self.last_flush = Instant::now();
        Ok(())
    }
}

pub(crate) type McapWriter = mcap::Writer<BufWriter<File>>;

/// Uncompressed bytes after which a chunk closes.
const CHUNK_SIZE: u64 = 4 << 20;

/// Creates (truncates) `path` as an MCAP file the way every recording of
/// this crate is written.
pub(crate) fn create_mcap(path: &Path) -> Result<McapWriter, RecordingError> {
    let file = File::create(path).map_err(|source| RecordingError::Io {
        path: path.into(),
        action: "create",
        source,
    })?;
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .library(format!("swarm-recording {}", env!("CARGO_PKG_VERSION")))
        // Whole chunks are built in memory and written at once, so the
        // file never holds a chunk header whose lengths are still to be
        // patched: a crash leaves a clean prefix.
        .disable_seeking(true)
        // Compress on the calling thread: deterministic, and the machine
        // running the swarm has no cores to spare. The level stays zstd's
        // default (3): level 1 costs a third less on camera frames but
        // makes them half as large again.
        .compression_threads(0)
        // 4 MiB: at 200 robots a tick is about 0.3 MB before compression,
        // and a larger window finds the repeats between ticks (about 4 %
        // smaller than 1 MiB chunks; durability is the flush interval's).
        .chunk_size(Some(CHUNK_SIZE))
        .create(BufWriter::new(file))
        .map_err(|source| RecordingError::Write {
            path: path.into(),
            source,
        })
}

/// Encodes `message` into `buf` (cleared first); `what` names it in an error.
pub(crate) fn encode_message<T: Encode>(
    buf: &mut Vec<u8>,
    message: &T,
    path: &Path,
    what: impl FnOnce() -> String,
) -> Result<(), RecordingError> {
    buf.clear();
    message.encode(buf).map_err(|e| RecordingError::Encode {
        path: path.into(),
        what: what(),
        reason: e.to_string(),
    })
}

/// Writes `payload` as one message on `channel` at `time` (ns).
pub(crate) fn write_message(
    writer: &mut McapWriter,
    path: &Path,
    channel: u16,
    sequence: u32,
    time: u64,
    payload: &[u8],
) -> Result<(), RecordingError> {
    let header = MessageHeader {
        channel_id: channel,
        sequence,
        log_time: time,
        publish_time: time,
    };
    writer
        .write_to_known_channel(&header, payload)
        .map_err(|source| RecordingError::Write {
            path: path.into(),
            source,
        })
}

/// Writes the summary and flushes the file.
pub(crate) fn finish_mcap(mut writer: McapWriter, path: &Path) -> Result<(), RecordingError> {
    writer.finish().map_err(|source| RecordingError::Write {
        path: path.into(),
        source,
    })?;
    writer
        .into_inner()
        .flush()
        .map_err(|source| RecordingError::Io {
            path: path.into(),
            action: "write",
            source,
        })
}

fn metadata(path: &Path, info: &RunInfo) -> Result<BTreeMap<String, String>, RecordingError> {
    let encode = |what: &str, reason: String| RecordingError::Encode {
        path: path.into(),
        what: what.into(),
        reason,
    };
    let run_info_json =
        serde_json::to_string(info).map_err(|e| encode("run info as JSON", e.to_string()))?;
    let scenario_toml =
        toml::to_string(&info.scenario).map_err(|e| encode("scenario as TOML", e.to_string()))?;
    let ids = info.scenario.agent_ids();
    Ok(BTreeMap::from([
        ("format".into(), FORMAT_VERSION.into()),
        ("run_id".into(), info.run_id.clone()),
        ("mode".into(), info.mode.to_string()),
        ("version".into(), info.version.clone()),
        ("scenario_name".into(), info.scenario.name.clone()),
        ("seed".into(), info.scenario.seed.to_string()),
        ("dt".into(), info.scenario.dt.to_string()),
        (
            "agent_ids".into(),
            serde_json::to_string(&ids).map_err(|e| encode("agent ids", e.to_string()))?,
        ),
        ("scenario_toml".into(), scenario_toml),
        ("run_info_json".into(), run_info_json),
    ]))
}
