//! Reading a recording back into typed samples, streaming, complete or cut off at the tail.
//!
//! The reader walks the file front to back and never needs the summary, so a recording left
//! by a killed recorder (no summary, no footer, perhaps half a chunk at the end) reads up to
//! its last whole chunk; [`RecordingReader::tail`] says how the file ended.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use crate::writer::{
    CHANNEL_TOPIC_KEY, ClockAnchor, GAPS_METADATA, GapReport, Recordable, json, topic_of_schema,
    topic_of_suffix,
};
use dynreg_messages::service::Topic;
use dynreg_messages::{
    Command, DigitizerModel, Feedback, JointSample, RequestRecord, StageStatus, Target, Truth,
};
use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

mod chunk;
mod lengths;

/// Largest record (and decompressed chunk) the reader accepts: the largest chunk the recorder
/// writes (`chunk_kib` ≤ 65536) with its framing. A garbled length in a damaged tail may make
/// the reader buffer up to this much before it finds the file shorter, never more.
const RECORD_LENGTH_LIMIT: usize = 65 * 1024 * 1024;

/// Why a recording could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file does not exist.
    #[error("{path}: no such file")]
    NotFound {
        /// The path.
        path: PathBuf,
    },
    /// The file could not be opened or read.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A run folder holds no segment of a recording.
    #[error("{path}: no recording in this folder (recording.mcap, recording-NNN.mcap)")]
    NoSegments {
        /// The folder.
        path: PathBuf,
    },
    /// The file does not start with the MCAP magic.
    #[error("{path}: not an MCAP file (no MCAP magic at the start)")]
    NotMcap {
        /// The path.
        path: PathBuf,
    },
}

/// One recorded payload with the recording's times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped<T> {
    /// When the recorder received it (CLOCK_MONOTONIC ns).
    pub log_time_ns: u64,
    /// When the publishing stage sent it, as recorded (CLOCK_MONOTONIC ns).
    pub publish_time_ns: u64,
    /// The payload.
    pub payload: T,
}

/// One item of a recording, in file order.
// Entries are streamed one at a time and unpacked at once (a `Recording` keeps the inner
// payloads), so the size of the largest variant costs nothing worth a box per model.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Entry {
    /// A `dynreg/joints` message.
    Joints(Stamped<JointSample>),
    /// A `dynreg/target` message.
    Target(Stamped<Target>),
    /// A `dynreg/command` message.
    Command(Stamped<Command>),
    /// A `dynreg/feedback` message.
    Feedback(Stamped<Feedback>),
    /// A `dynreg/status` message.
    Status(Stamped<StageStatus>),
    /// A `dynreg/digitizer` message.
    Digitizer(Stamped<DigitizerModel>),
    /// A `dynreg/truth` message.
    Truth(Stamped<Truth>),
    /// A `dynreg/requests` message: a control request and its reply.
    Request(Stamped<RequestRecord>),
    /// A metadata record.
    Metadata {
        /// The record's name (`dynreg.gaps`, ...).
        name: String,
        /// Its key-value map.
        map: BTreeMap<String, String>,
    },
}

/// How the file ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Tail {
    /// Not read to the end yet.
    Reading,
    /// The data section ended properly (the recorder finished the file).
    Complete,
    /// The file stops early or is damaged at the tail (a killed recorder); everything before
    /// that point was read. The text says what was found.
    Truncated(String),
}

#[derive(Debug, Clone, Copy)]
enum ChannelKind {
    Known(Topic),
    Foreign,
}

/// A message that could not be decoded: counted and skipped, the first one kept for the
/// report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeProblem {
    /// The channel's topic name.
    pub topic: String,
    /// What was wrong.
    pub message: String,
}

/// Streams the entries of a recording.
pub struct RecordingReader {
    path: PathBuf,
    file: Box<dyn Read + Send>,
    reader: LinearReader,
    /// Records of the last chunk not handed out yet.
    pending: std::collections::VecDeque<(u8, Vec<u8>)>,
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, (ChannelKind, String)>,
    tail: Tail,
    undecodable: u64,
    first_problem: Option<DecodeProblem>,
    foreign: u64,
}

impl std::fmt::Debug for RecordingReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingReader")
            .field("path", &self.path)
            .field("tail", &self.tail)
            .finish_non_exhaustive()
    }
}

impl RecordingReader {
    /// Opens `path` and checks the MCAP magic.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let io = |source: std::io::Error| io_error(path, source);
        let file = File::open(path).map_err(io)?;
        if file.metadata().map_err(io)?.is_dir() {
            return Err(ReadError::Io {
                path: path.to_owned(),
                source: std::io::Error::other("is a directory"),
            });
        }
        Self::from_reader(path, BufReader::with_capacity(256 * 1024, file))
    }

    /// Reads a recording from any byte source (`path` names it in errors), checking the
    /// MCAP magic.
    pub fn from_reader(
        path: &Path,
        mut source: impl Read + Send + 'static,
    ) -> Result<Self, ReadError> {
        let mut magic = [0u8; 8];
        let mut got = 0;
        while got < magic.len() {
            match source.read(&mut magic[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(io_error(path, e)),
            }
        }
        if got < magic.len() || magic != *mcap::MAGIC {
            return Err(ReadError::NotMcap {
                path: path.to_owned(),
            });
        }
        let options = LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            // Check a chunk whole before yielding any of it: a half-written last chunk then
            // yields nothing rather than some of its records.
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(RECORD_LENGTH_LIMIT)
            // Chunks come whole and are unpacked apart (read/chunk.rs says why).
            .with_emit_chunks(true);
        Ok(Self {
            path: path.to_owned(),
            file: Box::new(source),
            reader: LinearReader::new_with_options(options),
            pending: std::collections::VecDeque::new(),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            tail: Tail::Reading,
            undecodable: 0,
            first_problem: None,
            foreign: 0,
        })
    }

    /// Reads a recording held in memory (the fuzz target, tests).
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Self, ReadError> {
        Self::from_reader(path, std::io::Cursor::new(bytes))
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// How the file ended (meaningful once the iterator returned `None`).
    pub fn tail(&self) -> &Tail {
        &self.tail
    }

    /// Messages that could not be decoded (skipped).
    pub fn undecodable(&self) -> u64 {
        self.undecodable
    }

    /// The first message that could not be decoded.
    pub fn first_problem(&self) -> Option<&DecodeProblem> {
        self.first_problem.as_ref()
    }

    /// Messages on channels this reader does not know (skipped).
    pub fn foreign_messages(&self) -> u64 {
        self.foreign
    }

    fn problem(&mut self, topic: &str, message: String) {
        self.undecodable += 1;
        if self.first_problem.is_none() {
            self.first_problem = Some(DecodeProblem {
                topic: topic.to_owned(),
                message,
            });
        }
    }

    fn channel_of(&self, ch: &mcap::records::Channel) -> ChannelKind {
        let by_schema = self
            .schemas
            .get(&ch.schema_id)
            .and_then(|name| topic_of_schema(name));
        let by_meta = ch
            .metadata
            .get(CHANNEL_TOPIC_KEY)
            .and_then(|s| topic_of_suffix(s));
        match by_schema.or(by_meta) {
            Some(t) => ChannelKind::Known(t),
            None => ChannelKind::Foreign,
        }
    }

    /// Reads the next entry; `Ok(None)` at the end (see [`RecordingReader::tail`]).
    /// Errors are I/O errors only: a damaged tail ends the stream instead.
    pub fn next_entry(&mut self) -> Result<Option<Entry>, ReadError> {
        if self.tail != Tail::Reading {
            return Ok(None);
        }
        loop {
            // The borrow of the record ends before self is touched again: copy out what is
            // needed.
            let (opcode, data) = if let Some(record) = self.pending.pop_front() {
                record
            } else {
                match self.reader.next_event() {
                    None => {
                        // End of input at a record boundary without a data end record: the
                        // recorder stopped between records.
                        self.tail =
                            Tail::Truncated("the file ends without a data end record".into());
                        return Ok(None);
                    }
                    Some(Err(e)) => {
                        self.tail = Tail::Truncated(match e {
                            mcap::McapError::UnexpectedEof => {
                                "the file ends in the middle of a record (killed recorder?)".into()
                            }
                            other => format!("damaged data at the tail: {other}"),
                        });
                        return Ok(None);
                    }
                    Some(Ok(LinearReadEvent::ReadRequest(n))) => {
                        let buf = self.reader.insert(n);
                        let read = loop {
                            match self.file.read(buf) {
                                Ok(k) => break k,
                                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                                Err(source) => {
                                    return Err(ReadError::Io {
                                        path: self.path.clone(),
                                        source,
                                    });
                                }
                            }
                        };
                        self.reader.notify_read(read);
                        continue;
                    }
                    Some(Ok(LinearReadEvent::Record { opcode, data })) => (opcode, data.to_vec()),
                }
            };
            if opcode == op::CHUNK {
                match chunk::unpack(&data, RECORD_LENGTH_LIMIT) {
                    Ok(records) => self.pending.extend(records),
                    Err(what) => {
                        self.tail = Tail::Truncated(format!("damaged chunk at the tail: {what}"));
                        return Ok(None);
                    }
                }
                continue;
            }
            // Only the records read below are parsed; their lengths are checked first.
            if !matches!(
                opcode,
                op::SCHEMA | op::CHANNEL | op::METADATA | op::MESSAGE | op::DATA_END
            ) {
                continue;
            }
            if let Err(what) = lengths::check(opcode, &data) {
                self.tail = Tail::Truncated(format!("damaged record at the tail: {what}"));
                return Ok(None);
            }
            let record = match mcap::parse_record(opcode, &data) {
                Ok(r) => r,
                Err(e) => {
                    self.tail = Tail::Truncated(format!("damaged record at the tail: {e}"));
                    return Ok(None);
                }
            };
            match record {
                Record::Schema { header, .. } => {
                    self.schemas.insert(header.id, header.name);
                }
                Record::Channel(ch) => {
                    let kind = self.channel_of(&ch);
                    self.channels.insert(ch.id, (kind, ch.topic));
                }
                Record::Metadata(m) => {
                    return Ok(Some(Entry::Metadata {
                        name: m.name,
                        map: m.metadata,
                    }));
                }
                Record::DataEnd(_) => {
                    self.tail = Tail::Complete;
                    return Ok(None);
                }
                Record::Message { header, data } => {
                    let Some((kind, topic)) = self.channels.get(&header.channel_id).cloned() else {
                        self.problem(
                            "?",
                            format!("message on unknown channel {}", header.channel_id),
                        );
                        continue;
                    };
                    let ChannelKind::Known(t) = kind else {
                        self.foreign += 1;
                        continue;
                    };
                    match decode_entry(t, header.log_time, header.publish_time, &data) {
                        Ok(e) => return Ok(Some(e)),
                        Err(e) => self.problem(&topic, e.to_string()),
                    }
                }
                _ => {}
            }
        }
    }
}

fn io_error(path: &Path, source: std::io::Error) -> ReadError {
    if source.kind() == std::io::ErrorKind::NotFound {
        ReadError::NotFound {
            path: path.to_owned(),
        }
    } else {
        ReadError::Io {
            path: path.to_owned(),
            source,
        }
    }
}

fn stamped<T: Recordable>(
    log: u64,
    publish: u64,
    data: &[u8],
) -> Result<Stamped<T>, serde_json::Error> {
    Ok(Stamped {
        log_time_ns: log,
        publish_time_ns: publish,
        payload: json::decode::<T>(data)?,
    })
}

fn decode_entry(
    topic: Topic,
    log: u64,
    publish: u64,
    data: &[u8],
) -> Result<Entry, serde_json::Error> {
    Ok(match topic {
        Topic::Joints => Entry::Joints(stamped(log, publish, data)?),
        Topic::Target => Entry::Target(stamped(log, publish, data)?),
        Topic::Command => Entry::Command(stamped(log, publish, data)?),
        Topic::Feedback => Entry::Feedback(stamped(log, publish, data)?),
        Topic::Status => Entry::Status(stamped(log, publish, data)?),
        Topic::Digitizer => Entry::Digitizer(stamped(log, publish, data)?),
        Topic::Truth => Entry::Truth(stamped(log, publish, data)?),
        Topic::Requests => Entry::Request(stamped(log, publish, data)?),
    })
}

impl Iterator for RecordingReader {
    type Item = Result<Entry, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_entry().transpose()
    }
}

/// A whole recording in memory (tests, plots, short runs; `dynreg lag` streams instead).
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// `dynreg/joints`, in file order.
    pub joints: Vec<Stamped<JointSample>>,
    /// `dynreg/target`.
    pub targets: Vec<Stamped<Target>>,
    /// `dynreg/command`.
    pub commands: Vec<Stamped<Command>>,
    /// `dynreg/feedback`.
    pub feedback: Vec<Stamped<Feedback>>,
    /// `dynreg/status`.
    pub status: Vec<Stamped<StageStatus>>,
    /// `dynreg/digitizer`.
    pub digitizer: Vec<Stamped<DigitizerModel>>,
    /// `dynreg/truth` (simulation only).
    pub truth: Vec<Stamped<Truth>>,
    /// `dynreg/requests`: every control request served, with its reply.
    pub requests: Vec<Stamped<RequestRecord>>,
    /// Metadata records in file order (a name may repeat: `dynreg.gaps` snapshots).
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// How the file ended.
    pub tail: Option<Tail>,
    /// Messages that could not be decoded.
    pub undecodable: u64,
    /// The first of them.
    pub first_problem: Option<DecodeProblem>,
}

impl Recording {
    /// Reads all of `path`.
    pub fn read(path: &Path) -> Result<Recording, ReadError> {
        Self::read_all(RecordingReader::open(path)?)
    }

    /// Reads a recording held in memory (`name` names it in errors).
    pub fn from_bytes(name: &Path, bytes: Vec<u8>) -> Result<Recording, ReadError> {
        Self::read_all(RecordingReader::from_bytes(name, bytes)?)
    }

    fn read_all(mut reader: RecordingReader) -> Result<Recording, ReadError> {
        let mut r = Recording::default();
        while let Some(entry) = reader.next_entry()? {
            r.push(entry);
        }
        r.tail = Some(reader.tail().clone());
        r.undecodable = reader.undecodable();
        r.first_problem = reader.first_problem().cloned();
        Ok(r)
    }

    /// Reads the segments `files` in order as one recording (see
    /// [`crate::segments::recording_files`]): entries concatenated, `tail` the first cut-off
    /// segment's (else the last one's), the undecodable messages summed.
    pub fn read_segments(files: &[PathBuf]) -> Result<Recording, ReadError> {
        let mut r = Recording::default();
        for path in files {
            let part = Recording::read(path)?;
            r.joints.extend(part.joints);
            r.targets.extend(part.targets);
            r.commands.extend(part.commands);
            r.feedback.extend(part.feedback);
            r.status.extend(part.status);
            r.digitizer.extend(part.digitizer);
            r.truth.extend(part.truth);
            r.requests.extend(part.requests);
            r.metadata.extend(part.metadata);
            if !r.is_truncated() {
                r.tail = part.tail;
            }
            r.undecodable += part.undecodable;
            if r.first_problem.is_none() {
                r.first_problem = part.first_problem;
            }
        }
        Ok(r)
    }

    fn push(&mut self, entry: Entry) {
        match entry {
            Entry::Joints(s) => self.joints.push(s),
            Entry::Target(s) => self.targets.push(s),
            Entry::Command(s) => self.commands.push(s),
            Entry::Feedback(s) => self.feedback.push(s),
            Entry::Status(s) => self.status.push(s),
            Entry::Digitizer(s) => self.digitizer.push(s),
            Entry::Truth(s) => self.truth.push(s),
            Entry::Request(s) => self.requests.push(s),
            Entry::Metadata { name, map } => self.metadata.push((name, map)),
        }
    }

    /// The last metadata record called `name`.
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// The recorder's last gap report and whether it was the final one.
    pub fn gaps(&self) -> Option<Result<(GapReport, bool), String>> {
        self.metadata(GAPS_METADATA).map(GapReport::from_metadata)
    }

    /// The monotonic/wall-clock anchor written at the start.
    pub fn clock(&self) -> Option<ClockAnchor> {
        self.metadata(crate::writer::CLOCK_METADATA)
            .and_then(ClockAnchor::from_metadata)
    }

    /// True when the file was cut off (no data end record).
    pub fn is_truncated(&self) -> bool {
        matches!(self.tail, Some(Tail::Truncated(_)))
    }

    /// Pipeline messages (joints, target, command, feedback) in the recording.
    pub fn pipeline_messages(&self) -> usize {
        self.joints.len() + self.targets.len() + self.commands.len() + self.feedback.len()
    }
}
