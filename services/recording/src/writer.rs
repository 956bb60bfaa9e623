//! The MCAP writer: one channel per service, JSON messages with a JSON schema, gap
//! accounting, and chunks flushed often enough that a killed recorder leaves a readable file.
//!
//! # The file
//! - One channel per topic, named by the instance (`dynreg/joints`, `dynreg/target`,
//!   `dynreg/command`, `dynreg/feedback`, `dynreg/status`, `dynreg/digitizer`,
//!   `dynreg/truth`, `dynreg/requests`), message encoding `json`, schema
//!   encoding `jsonschema`, schema name = the payload's type name (`dynreg.JointSample`, ...).
//! - `sequence` = the low 32 bits of `header.seq` (heartbeats: `beat`); the full value is in
//!   the JSON. `publish_time` = the publishing stage's send time from the timeline
//!   (`t_acq_send_ns`, `t_reg_send_ns`, `t_gate_send_ns`, `t_out_sent_ns`; heartbeats `t_ns`),
//!   or `log_time` when the stage did not stamp it (as the MCAP spec asks). `log_time` = the
//!   recorder's receive time, CLOCK_MONOTONIC ns, handed in by the process.
//! - Metadata: `dynreg.recording` (format, instance, recorder version), `dynreg.clock`
//!   (monotonic ↔ wall clock at start), `dynreg.config` (the run's config text, when given),
//!   `dynreg.arm` (arm parameters, when given), `dynreg.calibration` (the calibration
//!   files in use with their quality, when the configuration was read), and `dynreg.gaps` (gap counts: a snapshot at
//!   each flush after they changed, and the final one at [`McapWriter::finish`]).
//!
//! # Crash safety
//! The file is written directly at its final path (no temporary name to rename: a killed
//! recorder must leave its data where the operator looks for it). Chunks are assembled in
//! memory and written whole, at least every `flush_interval_ns` (driven by
//! [`McapWriter::maybe_flush`]) or every `flush_every_messages` messages, so a killed recorder
//! leaves a file readable up to its last flush; it lacks only the summary and footer, which a
//! streaming reader (e.g. [`crate::read`]) does not need. An existing file is never
//! overwritten unless [`McapWriterOptions::overwrite`] says so. Every flush is followed by
//! `fdatasync`, so a power loss, too, takes at most what came since the last flush; the
//! folder is synced once the file is created, so a new segment's name survives one too.
//!
//! # Segments
//! A recorder restarted with the same path (killed, then restarted by its supervisor) must
//! neither refuse nor overwrite: [`McapWriter::create_segment`] continues the run's recording
//! in the next segment, `recording.mcap`, `recording-001.mcap`, `recording-002.mcap`, ...
//! (see [`crate::segments::segment_path`]). Readers put the segments back together in that order.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use dynreg_messages::service::{Instance, Topic};

use crate::segments::{MAX_SEGMENT, next_segment, segment_path};
use dynreg_messages::{
    Command, DigitizerModel, Feedback, JointSample, RequestRecord, StageStatus, Target, Truth,
};

mod clock;
mod error;
mod gaps;
pub mod json;
mod recordable;
pub mod schema;

pub use clock::{CLOCK_METADATA, ClockAnchor};
pub use error::RecordError;
pub use gaps::{ChannelGaps, GAPS_METADATA, GapCounter, GapReport};
pub use recordable::{Recordable, topic_index, topic_of_schema, topic_of_suffix};

/// Metadata record describing the recording itself.
pub const RECORDING_METADATA: &str = "dynreg.recording";
/// Metadata record holding the run's configuration text (`path`, `text`).
pub const CONFIG_METADATA: &str = "dynreg.config";
/// Metadata record holding arm parameters (free-form keys; see docs/recording.md).
pub const ARM_METADATA: &str = "dynreg.arm";
/// Metadata record naming the calibration files in use with their quality: one key per
/// `[cell]` value a file replaced, a JSON object each (docs/recording.md).
pub const CALIBRATION_METADATA: &str = "dynreg.calibration";
/// The recording format version written to `dynreg.recording`.
pub const FORMAT_VERSION: &str = "1";
/// The MCAP profile string (no well-known profile applies to JSON payloads).
pub const PROFILE: &str = "";
/// Channel metadata key naming the topic suffix (`joints`, ...), independent of the instance.
pub const CHANNEL_TOPIC_KEY: &str = "dynreg.topic";

/// The zstd level of the chunks (see [`McapWriter::create`]).
pub const ZSTD_LEVEL: u32 = 1;

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RecordCompression {
    /// zstd (what Foxglove and every MCAP reader support); about a tenth of the JSON size.
    #[default]
    Zstd,
    /// No compression.
    None,
}

/// How to record.
#[derive(Debug, Clone)]
pub struct McapWriterOptions {
    /// The instance whose topic names become the channel names.
    pub instance: Instance,
    /// Chunk compression.
    pub compression: RecordCompression,
    /// Longest time between chunk flushes that [`McapWriter::maybe_flush`] allows, ns.
    pub flush_interval_ns: u64,
    /// Also flush after this many messages (0 = by time only).
    pub flush_every_messages: u64,
    /// Close a chunk once its uncompressed size reaches this many bytes.
    pub chunk_max_bytes: u64,
    /// Replace an existing file at the path (otherwise creating fails).
    pub overwrite: bool,
    /// The run's configuration: (path, text), written as `dynreg.config`.
    pub config: Option<(String, String)>,
    /// Arm parameters written as `dynreg.arm` (e.g. `T_D6_tool` as a JSON array of 12).
    pub arm: BTreeMap<String, String>,
    /// The calibration files in use, written as `dynreg.calibration` (written, empty, even
    /// when there are none: the recording then says the nominal `[cell]` was used).
    pub calibration: Option<BTreeMap<String, String>>,
    /// The monotonic/wall-clock anchor to write; `None` reads both clocks at creation.
    pub clock: Option<ClockAnchor>,
    /// The segment number written to `dynreg.recording` (0: the first or only one).
    pub segment: u32,
}

impl Default for McapWriterOptions {
    fn default() -> Self {
        Self {
            instance: Instance::default(),
            compression: RecordCompression::Zstd,
            flush_interval_ns: 500_000_000,
            flush_every_messages: 0,
            chunk_max_bytes: 1024 * 1024,
            overwrite: false,
            config: None,
            arm: BTreeMap::new(),
            calibration: None,
            clock: None,
            segment: 0,
        }
    }
}

/// What a finished recording holds.
#[derive(Debug, Clone)]
pub struct RecordingSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Gap counts at the end.
    pub gaps: GapReport,
}

/// An open recording.
pub struct McapWriter {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// The same file, for `fdatasync` after each flush (the writer owns the other handle).
    sync: File,
    channel_ids: [u16; Topic::ALL.len()],
    topics: [String; Topic::ALL.len()],
    gaps: GapCounter,
    buf: Vec<u8>,
    messages: u64,
    since_flush: u64,
    last_flush_ns: Option<u64>,
    latest_ns: u64,
    flush_interval_ns: u64,
    flush_every_messages: u64,
    gaps_written: Option<GapReport>,
    /// The `<instance>/tf` channel of the cell's frames (`crate::frames`), and its count.
    frames_channel: u16,
    frames_sequence: u32,
}

impl std::fmt::Debug for McapWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapWriter")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

impl McapWriter {
    /// Creates the next segment of the recording `base` (see [`segment_path`]): `base`
    /// itself when no segment exists, else the one after the highest. Never overwrites: a
    /// name taken meanwhile (another recorder) moves on to the next. The segment number
    /// goes into `dynreg.recording` (`segment`).
    pub fn create_segment(
        base: &Path,
        options: McapWriterOptions,
    ) -> Result<McapWriter, RecordError> {
        // A folder that cannot be made is named as such (its own error, e.g. "File exists"
        // when a component is a file, says little with the file's path).
        let dir = base.parent().filter(|d| !d.as_os_str().is_empty());
        let folder_err = |source| RecordError::Create {
            path: dir.unwrap_or(base).to_owned(),
            source,
        };
        if let Some(dir) = dir {
            std::fs::create_dir_all(dir).map_err(folder_err)?;
        }
        let mut n = next_segment(base).map_err(folder_err)?;
        while n <= MAX_SEGMENT {
            let options = McapWriterOptions {
                overwrite: false,
                segment: n,
                ..options.clone()
            };
            match McapWriter::create(&segment_path(base, n), options) {
                Err(RecordError::Exists { .. }) => n += 1,
                other => return other,
            }
        }
        Err(RecordError::SegmentsExhausted {
            base: base.to_owned(),
        })
    }

    /// Creates the file at `path` (refusing an existing one unless `options.overwrite`),
    /// writes the schemas, channels and start metadata, and flushes them to disk.
    pub fn create(path: &Path, options: McapWriterOptions) -> Result<McapWriter, RecordError> {
        if options.flush_interval_ns == 0 {
            return Err(RecordError::Options(
                "flush_interval_ns must be positive".into(),
            ));
        }
        if options.chunk_max_bytes == 0 {
            return Err(RecordError::Options(
                "chunk_max_bytes must be positive".into(),
            ));
        }
        let create_err = |source| RecordError::Create {
            path: path.to_owned(),
            source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(create_err)?;
        }
        let mut open = OpenOptions::new();
        open.write(true);
        if options.overwrite {
            open.create(true).truncate(true);
        } else {
            // create_new is atomic: two recorders can never share one file.
            open.create_new(true);
        }
        let file = open.open(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                RecordError::Exists {
                    path: path.to_owned(),
                }
            } else {
                create_err(e)
            }
        })?;

        let sync = file.try_clone().map_err(create_err)?;

        let compression = match options.compression {
            RecordCompression::Zstd => Some(mcap::Compression::Zstd),
            RecordCompression::None => None,
        };
        let write_options = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("dynreg-recorder {}", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            // zstd's fastest level: the recorder's largest cost at its default level (3)
            // was the compression itself; level 1 keeps most of the ratio at about half the
            // CPU (docs/recording.md, "Cost").
            .compression_level(ZSTD_LEVEL)
            .chunk_size(Some(options.chunk_max_bytes))
            // Buffer each chunk and write it whole: never a half-written chunk header on disk
            // that a reader of a killed recording would have to guess about.
            .disable_seeking(true)
            // Compress on the recorder's thread: the stages own the other core.
            .compression_threads(0);
        let write_err = |source| RecordError::Write {
            path: path.to_owned(),
            source,
        };
        let mut writer = write_options
            .create(BufWriter::new(file))
            .map_err(write_err)?;

        let topics = Topic::ALL.map(|t| options.instance.topic(t));
        let mut channel_ids = [0u16; Topic::ALL.len()];
        macro_rules! channel {
            ($t:ty) => {{
                let i = topic_index(<$t>::TOPIC);
                let schema = writer
                    .add_schema(
                        <$t>::SCHEMA_NAME,
                        schema::SCHEMA_ENCODING,
                        &schema::schema_bytes::<$t>(),
                    )
                    .map_err(write_err)?;
                let meta = BTreeMap::from([(
                    CHANNEL_TOPIC_KEY.to_string(),
                    <$t>::TOPIC.suffix().to_string(),
                )]);
                channel_ids[i] = writer
                    .add_channel(schema, &topics[i], schema::MESSAGE_ENCODING, &meta)
                    .map_err(write_err)?;
            }};
        }
        channel!(JointSample);
        channel!(Target);
        channel!(Command);
        channel!(Feedback);
        channel!(StageStatus);
        channel!(DigitizerModel);
        channel!(Truth);
        channel!(RequestRecord);
        // The cell's frames for Foxglove: Foxglove's schema, not a dynreg payload, so the
        // dynreg reader skips the channel (a foreign one) and counts no gaps on it.
        let frames_schema = writer
            .add_schema(
                crate::frames::FRAME_TRANSFORM_SCHEMA,
                schema::SCHEMA_ENCODING,
                crate::frames::frame_transform_schema().as_bytes(),
            )
            .map_err(write_err)?;
        let frames_channel = writer
            .add_channel(
                frames_schema,
                &format!(
                    "{}/{}",
                    options.instance.as_str(),
                    crate::frames::FRAMES_SUFFIX
                ),
                schema::MESSAGE_ENCODING,
                &BTreeMap::from([(
                    CHANNEL_TOPIC_KEY.to_string(),
                    crate::frames::FRAMES_SUFFIX.to_string(),
                )]),
            )
            .map_err(write_err)?;

        let anchor = options.clock.unwrap_or_else(ClockAnchor::now);
        let mut recorder = McapWriter {
            path: path.to_owned(),
            writer: Some(writer),
            sync,
            channel_ids,
            topics,
            gaps: GapCounter::new(),
            buf: Vec::with_capacity(2048),
            messages: 0,
            since_flush: 0,
            last_flush_ns: None,
            latest_ns: 0,
            flush_interval_ns: options.flush_interval_ns,
            flush_every_messages: options.flush_every_messages,
            gaps_written: None,
            frames_channel,
            frames_sequence: 0,
        };
        recorder.add_metadata(
            RECORDING_METADATA,
            BTreeMap::from([
                ("format_version".into(), FORMAT_VERSION.into()),
                ("instance".into(), options.instance.as_str().into()),
                (
                    "recorder".into(),
                    format!("dynreg-recorder {}", env!("CARGO_PKG_VERSION")),
                ),
                ("message_encoding".into(), schema::MESSAGE_ENCODING.into()),
                ("segment".into(), options.segment.to_string()),
            ]),
        )?;
        recorder.add_metadata(CLOCK_METADATA, anchor.to_metadata())?;
        if let Some((config_path, text)) = &options.config {
            recorder.add_metadata(
                CONFIG_METADATA,
                BTreeMap::from([
                    ("path".into(), config_path.clone()),
                    ("text".into(), text.clone()),
                ]),
            )?;
        }
        if !options.arm.is_empty() {
            recorder.add_metadata(ARM_METADATA, options.arm.clone())?;
        }
        if let Some(calibration) = &options.calibration {
            recorder.add_metadata(CALIBRATION_METADATA, calibration.clone())?;
        }
        // Channels and start metadata on disk now: even an immediately killed recorder
        // leaves a valid (empty) recording.
        recorder.flush()?;
        // The file's entry in its folder on disk too: without it a power loss could leave
        // the synced data under no name (a new segment would vanish from the run folder).
        let dir = match path.parent().filter(|d| !d.as_os_str().is_empty()) {
            Some(d) => d.to_owned(),
            None => PathBuf::from("."),
        };
        File::open(&dir)
            .and_then(|d| d.sync_all())
            .map_err(|source| RecordError::Sync { path: dir, source })?;
        // The flush interval counts from the process's first maybe_flush.
        recorder.last_flush_ns = None;
        Ok(recorder)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The channel (topic) name of `topic` in this recording.
    pub fn topic_name(&self, topic: Topic) -> &str {
        &self.topics[topic_index(topic)]
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Gap counts so far (also written as `dynreg.gaps`).
    pub fn gaps(&self) -> &GapReport {
        self.gaps.report()
    }

    fn writer(&mut self) -> &mut mcap::Writer<BufWriter<File>> {
        // `writer` is only None after finish(), which consumes self; Drop is the only other
        // taker.
        self.writer
            .as_mut()
            .expect("the writer is present until finish or drop")
    }

    fn write_err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Write {
            path: self.path.clone(),
            source,
        }
    }

    /// Writes one payload received at `log_time_ns` (the recorder's CLOCK_MONOTONIC) and
    /// accounts its sequence number. Flushes when `flush_every_messages` is reached.
    pub fn record<T: Recordable>(
        &mut self,
        payload: &T,
        log_time_ns: u64,
    ) -> Result<(), RecordError> {
        let i = topic_index(T::TOPIC);
        json::encode_into(payload, &mut self.buf).map_err(|source| RecordError::Encode {
            topic: self.topics[i].clone(),
            source,
        })?;
        let publish = match payload.publish_time_ns() {
            0 => log_time_ns,
            t => t,
        };
        let header = mcap::records::MessageHeader {
            channel_id: self.channel_ids[i],
            // MCAP's sequence is 32 bits; the full seq is in the message.
            sequence: payload.sequence() as u32,
            log_time: log_time_ns,
            publish_time: publish,
        };
        let buf = std::mem::take(&mut self.buf);
        let result = self.writer().write_to_known_channel(&header, &buf);
        self.buf = buf;
        result.map_err(|e| self.write_err(e))?;
        self.gaps
            .observe(T::TOPIC, payload.gap_stream(), payload.sequence());
        self.messages += 1;
        self.since_flush += 1;
        self.latest_ns = self.latest_ns.max(log_time_ns);
        if self.flush_every_messages > 0 && self.since_flush >= self.flush_every_messages {
            self.flush()?;
        }
        Ok(())
    }

    /// Records a joint sample (`dynreg/joints`).
    pub fn record_joints(&mut self, s: &JointSample, log_time_ns: u64) -> Result<(), RecordError> {
        self.record(s, log_time_ns)
    }

    /// Records a target (`dynreg/target`).
    pub fn record_target(&mut self, t: &Target, log_time_ns: u64) -> Result<(), RecordError> {
        self.record(t, log_time_ns)
    }

    /// Records a command (`dynreg/command`).
    pub fn record_command(&mut self, c: &Command, log_time_ns: u64) -> Result<(), RecordError> {
        self.record(c, log_time_ns)
    }

    /// Records feedback (`dynreg/feedback`).
    pub fn record_feedback(&mut self, f: &Feedback, log_time_ns: u64) -> Result<(), RecordError> {
        self.record(f, log_time_ns)
    }

    /// Records a heartbeat (`dynreg/status`).
    pub fn record_status(&mut self, s: &StageStatus, log_time_ns: u64) -> Result<(), RecordError> {
        self.record(s, log_time_ns)
    }

    /// Records one of the cell's frames (`dynreg/tf`, see [`crate::frames`]), received with
    /// the payload it came from at `log_time_ns`; its publish time is its own stamp.
    pub fn record_frame(
        &mut self,
        frame: &crate::frames::FrameTransform,
        log_time_ns: u64,
    ) -> Result<(), RecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, frame).map_err(|source| RecordError::Encode {
            topic: crate::frames::FRAMES_SUFFIX.to_owned(),
            source,
        })?;
        self.frames_sequence = self.frames_sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: self.frames_channel,
            sequence: self.frames_sequence,
            log_time: log_time_ns,
            publish_time: frame.timestamp.to_ns(),
        };
        let buf = std::mem::take(&mut self.buf);
        let result = self.writer().write_to_known_channel(&header, &buf);
        self.buf = buf;
        result.map_err(|e| self.write_err(e))?;
        self.messages += 1;
        self.since_flush += 1;
        self.latest_ns = self.latest_ns.max(log_time_ns);
        Ok(())
    }

    /// Records a digitizer model (`dynreg/digitizer`).
    pub fn record_digitizer(
        &mut self,
        m: &DigitizerModel,
        log_time_ns: u64,
    ) -> Result<(), RecordError> {
        self.record(m, log_time_ns)
    }

    /// Records a true pose of the simulation (`dynreg/truth`).
    pub fn record_truth(&mut self, t: &Truth, log_time_ns: u64) -> Result<(), RecordError> {
        self.record(t, log_time_ns)
    }

    /// Records a control request and its reply (`dynreg/requests`).
    pub fn record_request(
        &mut self,
        r: &RequestRecord,
        log_time_ns: u64,
    ) -> Result<(), RecordError> {
        self.record(r, log_time_ns)
    }

    /// Adds `count` samples the process's subscriber on `topic` dropped on overflow; they are
    /// counted as the recorder's own losses in `dynreg.gaps`.
    pub fn add_overflow(&mut self, topic: Topic, count: u64) {
        self.gaps.add_overflow(topic, count);
    }

    /// Writes a metadata record (outside any chunk, so it is on disk at the next flush).
    pub fn add_metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let record = mcap::records::Metadata {
            name: name.to_owned(),
            metadata,
        };
        let result = self.writer().write_metadata(&record);
        result.map_err(|e| self.write_err(e))
    }

    /// Flushes when `flush_interval_ns` has passed since the last flush (by `now_ns`, the
    /// recorder's CLOCK_MONOTONIC) and something was written since. Call it from the
    /// recorder's loop at least a few times a second. Returns whether it flushed.
    pub fn maybe_flush(&mut self, now_ns: u64) -> Result<bool, RecordError> {
        self.maybe_flush_before(now_ns, now_ns)
    }

    /// [`McapWriter::maybe_flush`] for a loop that calls it next at `next_check_ns`: flushes
    /// now when the interval will have passed by then, so that checking only every drain
    /// period never leaves more than `flush_interval_ns` between two flushes (what a killed
    /// recorder may lose, docs/recording.md).
    pub fn maybe_flush_before(
        &mut self,
        now_ns: u64,
        next_check_ns: u64,
    ) -> Result<bool, RecordError> {
        self.latest_ns = self.latest_ns.max(now_ns);
        let last = *self.last_flush_ns.get_or_insert(now_ns);
        let due = next_check_ns.max(now_ns).saturating_sub(last) >= self.flush_interval_ns;
        let pending = self.since_flush > 0 || self.gaps_changed();
        if due && pending {
            self.flush()?;
            self.last_flush_ns = Some(now_ns);
            return Ok(true);
        }
        if due {
            self.last_flush_ns = Some(now_ns);
        }
        Ok(false)
    }

    fn gaps_changed(&self) -> bool {
        let now = self.gaps.report();
        match &self.gaps_written {
            None => !now.is_clean(),
            Some(w) => w != now,
        }
    }

    /// Closes the open chunk, writes a gap snapshot if the counts changed, hands all of it
    /// to the operating system and waits until it is on the disk (`fdatasync`): a recorder
    /// killed, or a host losing power, after this leaves a file readable up to here.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if self.gaps_changed() {
            let snapshot = self.gaps.report().clone();
            self.add_metadata(GAPS_METADATA, snapshot.to_metadata(false))?;
            self.gaps_written = Some(snapshot);
        }
        let result = self.writer().flush();
        result.map_err(|e| self.write_err(e))?;
        // The data, not the metadata (mtime): the file's length is among what fdatasync
        // writes, so the flushed chunks are readable after a power loss.
        self.sync.sync_data().map_err(|source| RecordError::Sync {
            path: self.path.clone(),
            source,
        })?;
        self.since_flush = 0;
        self.last_flush_ns = Some(self.latest_ns);
        Ok(())
    }

    /// Writes the final `dynreg.gaps`, the summary and footer, and syncs the file to disk.
    pub fn finish(mut self) -> Result<RecordingSummary, RecordError> {
        let gaps = self.gaps.report().clone();
        self.add_metadata(GAPS_METADATA, gaps.to_metadata(true))?;
        let mut writer = self
            .writer
            .take()
            .expect("the writer is present until finish or drop");
        writer.finish().map_err(|e| self.write_err(e))?;
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| self.write_err(mcap::McapError::Io(e.into_error())))?;
        file.sync_all()
            .map_err(|e| self.write_err(mcap::McapError::Io(e)))?;
        Ok(RecordingSummary {
            path: self.path.clone(),
            messages: self.messages,
            gaps,
        })
    }
}

impl Drop for McapWriter {
    /// A recorder dropped without [`McapWriter::finish`] (an error path) still closes its
    /// file properly, best effort.
    fn drop(&mut self) {
        if let Some(mut w) = self.writer.take() {
            let record = mcap::records::Metadata {
                name: GAPS_METADATA.to_owned(),
                metadata: self.gaps.report().to_metadata(true),
            };
            let _ = w.write_metadata(&record);
            let _ = w.finish();
        }
    }
}
