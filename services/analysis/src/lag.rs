//! The lag report: computed from a recording alone.
//!
//! - End-to-end lag `t_out_sent_ns − t_sample_ns` from the feedback channel (the last payload
//!   of a sample carries its whole timeline), synthetic payloads skipped.
//! - Per-hop lag, each hop from the channel of the stage that stamped its later end, so the
//!   early hops are measured even when later stages are absent.
//! - Acquisition period jitter from consecutive `t_sample_ns` within a session.
//! - Samples lost and at which stage, by comparing which channels each sample reached.
//! - Deadline misses (end-to-end lag above the period), sessions, timeline monotonicity.
//!
//! Percentiles come from an HDR histogram at nanosecond resolution with 3 significant digits
//! (each percentile within 0.1 % of the exact value); `min`, `max` and `mean` are exact.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use dynreg_messages::{HeaderFlags, ModelOrigin, ProcessKind, Source, StageStatus, Timeline};
use dynreg_recording::writer::{GAPS_METADATA, GapReport};
use serde::Serialize;

use dynreg_recording::read::{Entry, ReadError, RecordingReader, Tail};

use crate::dist::Dist;
pub use crate::dist::LagStats;
use crate::window::{Fate, WindowAcc, Windows};

/// How to analyse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LagOptions {
    /// The nominal acquisition period, ns: the deadline and the jitter reference. `None`:
    /// each session's own, as its acquisition recorded it (the heartbeats' `period_ns`),
    /// else [`ASSUMED_PERIOD_NS`] with a note saying so.
    pub period_ns: Option<u64>,
    /// Samples first seen this close to the start or end of the recording are not counted as
    /// lost (subscriptions connect one by one; at the end samples are still in flight).
    pub edge_window_ns: u64,
    /// Also report per window of this length, ns (see [`crate::window`]).
    pub window_ns: Option<u64>,
}

impl Default for LagOptions {
    fn default() -> Self {
        Self {
            period_ns: None,
            edge_window_ns: 100_000_000,
            window_ns: None,
        }
    }
}

/// The period assumed for a session whose recording does not say its acquisition's period
/// (recorded before heartbeats carried it, or no acquisition heartbeat recorded): the
/// pipeline's default, 2 ms.
pub const ASSUMED_PERIOD_NS: u64 = dynreg_messages::qos::SAMPLE_PERIOD_NS;

/// Where the report's nominal period came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PeriodSource {
    /// Given by the caller (`--period-us`), for every session.
    Option,
    /// Recorded by the acquisition of every session.
    Recording,
    /// Recorded for some sessions; the others assumed [`ASSUMED_PERIOD_NS`].
    Partly,
    /// Not in the recording: [`ASSUMED_PERIOD_NS`] assumed.
    Assumed,
}

impl std::fmt::Display for PeriodSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Option => "as given",
            Self::Recording => "recorded by the acquisition",
            Self::Partly => "recorded for some sessions, assumed for the others",
            Self::Assumed => "assumed: the recording does not say",
        })
    }
}

/// Why no report could be made.
#[derive(Debug, thiserror::Error)]
pub enum LagError {
    /// The recording could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The recording holds no pipeline sample at all.
    #[error(
        "{path}: the recording holds no samples (no joints, target, command or feedback messages)"
    )]
    NoSamples {
        /// The file.
        path: PathBuf,
    },
    /// The options are unusable.
    #[error("invalid lag options: {0}")]
    Options(String),
}

/// Per-hop lags, microseconds. Each hop's name says which slots it subtracts.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Hops {
    /// `t_acq_send − t_sample` (joints): inside acquisition.
    pub acq: LagStats,
    /// `t_reg_recv − t_acq_send` (target): the joints service.
    pub acq_to_reg: LagStats,
    /// `t_reg_send − t_reg_recv` (target): inside registration.
    pub reg: LagStats,
    /// `t_gate_recv − t_reg_send` (command): the target service.
    pub reg_to_gate: LagStats,
    /// `t_gate_send − t_gate_recv` (command): inside the gate.
    pub gate: LagStats,
    /// `t_out_recv − t_gate_send` (feedback): the command service.
    pub gate_to_out: LagStats,
    /// `t_out_sent − t_out_recv` (feedback): inside the output, up to the socket.
    pub out: LagStats,
    /// `t_out_ack − t_out_sent` (feedback, when the controller answered): the controller.
    pub ack: LagStats,
}

/// Message counts per channel.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct SampleCounts {
    /// `dynreg/joints` messages.
    pub joints: u64,
    /// `dynreg/target` messages.
    pub target: u64,
    /// `dynreg/command` messages (synthetic ones included).
    pub command: u64,
    /// `dynreg/feedback` messages (synthetic ones included).
    pub feedback: u64,
    /// `dynreg/status` messages.
    pub status: u64,
    /// `dynreg/digitizer` messages (the session's model, republished with each heartbeat).
    pub digitizer: u64,
    /// Commands flagged synthetic (repeated holds), skipped by the lag statistics.
    pub synthetic_command: u64,
    /// Feedback flagged synthetic.
    pub synthetic_feedback: u64,
    /// Messages that could not be decoded (skipped).
    pub undecodable: u64,
}

/// Counts per pipeline channel.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct ChannelCounts {
    /// `dynreg/joints`.
    pub joints: u64,
    /// `dynreg/target`.
    pub target: u64,
    /// `dynreg/command`.
    pub command: u64,
    /// `dynreg/feedback`.
    pub feedback: u64,
}

impl ChannelCounts {
    /// The four channels together.
    pub fn total(&self) -> u64 {
        self.joints + self.target + self.command + self.feedback
    }
}

/// Samples lost, by stage.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Lost {
    /// Sequence numbers missing from every channel within a session's range: never
    /// published by acquisition, or dropped by the recorder on every channel.
    pub acquisition: u64,
    /// Recorded on joints but on no later channel: lost between acquisition and
    /// registration's output.
    pub registration: u64,
    /// Reached target but no command: lost at the gate.
    pub gate: u64,
    /// Reached command but no feedback: lost at the output (in slave mode the output sends
    /// only the newest command per controller cycle, so these are expected there).
    pub output: u64,
    /// Seen on a later channel but missing on this one: the recorder did not record it.
    pub not_recorded: ChannelCounts,
    /// Samples first seen within the edge window of the recording's start or end, not
    /// counted above (still in flight, or a subscription not yet connected).
    pub at_edges: u64,
    /// Samples not recorded while the recorder was down between two segments, per channel:
    /// the seqs of a session missing between its last in one segment and its first in the
    /// next (see [`LagReport::between_segments`]); not counted above.
    pub between_segments: ChannelCounts,
    /// Sequence numbers the recorder itself saw skipped on the pipeline channels
    /// (`dynreg.gaps`, summed over the segments), if it wrote that record. Its subscriber's own overflow drops are
    /// among them: iceoryx2 drops the oldest sample silently, so a drop shows as a gap.
    pub recorder_seq_gaps: Option<u64>,
}

/// Acquisition period jitter, microseconds.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Jitter {
    /// The nominal period the deviations are measured from.
    pub nominal_period_us: f64,
    /// Consecutive-sample intervals measured (seq n to n+1 within a session).
    pub intervals: u64,
    /// Mean interval.
    pub mean_period_us: Option<f64>,
    /// Median absolute deviation of an interval from the nominal period.
    pub p50: Option<f64>,
    /// 99th percentile of the absolute deviation.
    pub p99: Option<f64>,
    /// Largest absolute deviation (exact).
    pub max: Option<f64>,
    /// Intervals that went backwards (a later sample stamped earlier), not measured.
    pub backwards: u64,
    /// Periods the acquisition's clock skipped because it woke up more than a period late
    /// (the host did not run it in time), summed over sessions from its heartbeats.
    pub skipped_periods: u64,
}

/// The CPU one process used while the recording ran, from its heartbeats' `cpu_ns`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessCpu {
    /// The stage's name (`acquisition`, `registration`, `safety`, `denso-output`, `recorder`).
    pub stage: String,
    /// Its process id.
    pub pid: u32,
    /// Heartbeats that carried a CPU time.
    pub heartbeats: u64,
    /// Time between its first and last such heartbeat, s.
    pub over_s: f64,
    /// CPU time it used meanwhile, ms.
    pub cpu_ms: f64,
    /// `cpu_ms` as a share of `over_s`, % of one core (null with fewer than two heartbeats).
    pub share_pct: Option<f64>,
}

/// The earliest and latest heartbeat of one process that carried a CPU time.
#[derive(Debug, Clone, Copy)]
struct CpuAcc {
    first: StageStatus,
    last: StageStatus,
    heartbeats: u64,
}

/// One acquisition session seen in the recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SessionInfo {
    /// The session id.
    pub session: u64,
    /// The same in hex (JavaScript readers round large integers).
    pub session_hex: String,
    /// The acquisition source's name (`sim`, `microscribe`, `replay`, or `unknown`).
    pub source: String,
    /// Joint samples recorded in the session.
    pub samples: u64,
    /// Messages of the session per pipeline channel.
    pub channels: ChannelCounts,
    /// Lowest seq seen in the session (any channel).
    pub first_seq: u64,
    /// Highest seq seen.
    pub last_seq: u64,
    /// Where the session's digitizer model came from (`arm`, `configured`, `recording`),
    /// when the recording holds one.
    pub model_origin: Option<String>,
    /// The model's id in hex.
    pub model_id_hex: Option<String>,
    /// The acquisition's nominal period as its heartbeats recorded it, µs (`null`: not
    /// recorded).
    pub period_us: Option<f64>,
}

/// What the recorder reported about its own gaps (`dynreg.gaps`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RecorderGaps {
    /// True for the final record written at finish; false when only a flush snapshot
    /// survived (the recorder was killed).
    pub complete: bool,
    /// Sequence numbers the recorder saw skipped, per channel.
    pub lost: ChannelCounts,
    /// Overflow drops the writer was told of, per channel (always 0 from `dynreg-recorder`:
    /// iceoryx2 does not report a subscriber's drops; they are among `lost`).
    pub overflow: ChannelCounts,
    /// Heartbeats skipped.
    pub status_lost: u64,
}

/// One segment of the recording.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentInfo {
    /// The file.
    pub file: String,
    /// True when it was cut off (a killed recorder).
    pub truncated: bool,
    /// Pipeline messages (joints, target, command, feedback) in it.
    pub messages: u64,
    /// Its first and last pipeline message's log time (CLOCK_MONOTONIC ns).
    pub first_log_ns: Option<u64>,
    /// The last.
    pub last_log_ns: Option<u64>,
}

/// The recorder's absence between two segments.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentGap {
    /// The earlier segment.
    pub after: String,
    /// The later one.
    pub before: String,
    /// From the earlier segment's last pipeline message to the later one's first, µs.
    pub down_us: Option<f64>,
    /// Per channel, the samples not recorded in between (summed over sessions present in
    /// both segments).
    pub not_recorded: ChannelCounts,
}

/// The whole report (`dynreg lag --json` prints exactly this; see docs/recording.md).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LagReport {
    /// The file analysed.
    pub file: String,
    /// True when the file was cut off (killed recorder); the report covers what was read.
    pub truncated: bool,
    /// Why, when truncated.
    pub truncated_reason: Option<String>,
    /// The nominal period used, µs: the first session's (each session is measured against
    /// its own).
    pub period_us: f64,
    /// Where it came from.
    pub period_source: PeriodSource,
    /// Message counts per channel.
    pub samples: SampleCounts,
    /// End-to-end lag, encoder read to command on the wire.
    pub e2e_us: LagStats,
    /// Per-hop lags.
    pub hops_us: Hops,
    /// Samples lost and where.
    pub lost: Lost,
    /// End-to-end lags above the period.
    pub deadline_misses: u64,
    /// Acquisition period jitter.
    pub jitter_us: Jitter,
    /// Acquisition sessions, in order of first appearance.
    pub sessions: Vec<SessionInfo>,
    /// CPU share per process, by stage then start.
    pub cpu: Vec<ProcessCpu>,
    /// Payloads whose timeline goes backwards (a stamped slot earlier than the one before).
    pub non_monotonic: u64,
    /// The same per channel.
    pub non_monotonic_by_channel: ChannelCounts,
    /// The recorder's own gap report, when the file has one (summed over the segments).
    pub recorder: Option<RecorderGaps>,
    /// The files read, in order (one, or a run's segments).
    pub segments: Vec<SegmentInfo>,
    /// What fell between consecutive segments (empty for one file).
    pub between_segments: Vec<SegmentGap>,
    /// The report per time window (`--window`), `null` when not asked for.
    pub windows: Option<Windows>,
    /// Hints for a person (an empty channel, a garbled record).
    pub notes: Vec<String>,
}

const J: u8 = 1;
const T: u8 = 2;
const C: u8 = 4;
const F: u8 = 8;

#[derive(Debug, Clone, Copy)]
struct Presence {
    bits: u8,
    first_log: u64,
    /// The encoder read time its payloads carry (the first nonzero one seen).
    t_sample: u64,
}

#[derive(Debug, Clone)]
struct SessionAcc {
    source: u32,
    channels: ChannelCounts,
    first_seq: u64,
    last_seq: u64,
    /// (seq, t_sample_ns) of the joint samples.
    joint_times: Vec<(u64, u64)>,
}

/// Builds a [`LagReport`] one entry at a time (a recording need not fit in memory).
pub struct LagAnalyzer {
    options: LagOptions,
    counts: SampleCounts,
    e2e: Dist,
    hops: [Dist; 8],
    presence: HashMap<(u64, u64), Presence>,
    sessions: Vec<(u64, SessionAcc)>,
    session_index: HashMap<u64, usize>,
    non_monotonic: ChannelCounts,
    deadline_misses: u64,
    first_log: Option<u64>,
    last_log: u64,
    /// The newest digitizer model (origin, id) per session.
    models: HashMap<u64, (u32, u64)>,
    /// Highest `late_periods` an acquisition process reported, per (pid, session).
    acquisition_late: HashMap<(u32, u64), u64>,
    /// First and last (t_ns, cpu_ns) per (stage, pid).
    cpu: HashMap<(u32, u32), CpuAcc>,
    notes: Vec<String>,
    /// The segments seen so far; the last is being read.
    segments: Vec<SegmentAcc>,
    /// The per-window report, when asked for.
    windows: Option<WindowAcc>,
    /// The nominal period per session, ns, from acquisition heartbeats.
    periods: HashMap<u64, u64>,
    /// (session, end-to-end lag ns) of samples whose session's period is not known yet:
    /// counted against the deadline once it is (its first heartbeat), or at the end.
    pending_deadline: Vec<(u64, u64)>,
}

/// What one segment holds: its log-time span, and per (channel bit, session) its first and
/// last seq, from which the gaps between segments are computed.
#[derive(Debug, Clone, Default)]
struct SegmentAcc {
    file: String,
    tail: Option<Tail>,
    messages: u64,
    first_log: Option<u64>,
    last_log: u64,
    seqs: HashMap<(u8, u64), (u64, u64)>,
    gaps: Option<BTreeGaps>,
}

impl SegmentAcc {
    fn named(file: &str) -> Self {
        Self {
            file: file.to_owned(),
            ..Self::default()
        }
    }
}

type BTreeGaps = std::collections::BTreeMap<String, String>;

impl LagAnalyzer {
    /// An analyzer with nothing seen.
    pub fn new(options: LagOptions) -> Result<Self, LagError> {
        if options.period_ns == Some(0) {
            return Err(LagError::Options("the period must be positive".into()));
        }
        if options.window_ns == Some(0) {
            return Err(LagError::Options("the window must be positive".into()));
        }
        Ok(Self {
            options,
            counts: SampleCounts::default(),
            e2e: Dist::new(),
            hops: std::array::from_fn(|_| Dist::new()),
            presence: HashMap::new(),
            sessions: Vec::new(),
            session_index: HashMap::new(),
            non_monotonic: ChannelCounts::default(),
            deadline_misses: 0,
            first_log: None,
            last_log: 0,
            acquisition_late: HashMap::new(),
            cpu: HashMap::new(),
            models: HashMap::new(),
            notes: Vec::new(),
            segments: vec![SegmentAcc::default()],
            windows: options.window_ns.map(WindowAcc::new),
            periods: HashMap::new(),
            pending_deadline: Vec::new(),
        })
    }

    /// The entries pushed from now on are from the next segment, `file` (the first call
    /// names the first segment). Samples missing between the last of one segment and the
    /// first of the next are the recorder's absence, reported apart.
    pub fn start_segment(&mut self, file: &str) {
        match self.segments.last_mut() {
            Some(s) if s.messages == 0 && s.gaps.is_none() && s.tail.is_none() => {
                s.file = file.to_owned();
            }
            _ => self.segments.push(SegmentAcc::named(file)),
        }
    }

    /// The current segment ended as `tail`.
    pub fn end_segment(&mut self, tail: &Tail) {
        if let Some(s) = self.segments.last_mut() {
            s.tail = Some(tail.clone());
        }
    }

    fn segment(&mut self) -> &mut SegmentAcc {
        if self.segments.is_empty() {
            self.segments.push(SegmentAcc::default());
        }
        let last = self.segments.len() - 1;
        &mut self.segments[last]
    }

    fn session(&mut self, session: u64, source: u32, seq: u64) -> &mut SessionAcc {
        let i = *self.session_index.entry(session).or_insert_with(|| {
            self.sessions.push((
                session,
                SessionAcc {
                    source,
                    channels: ChannelCounts::default(),
                    first_seq: seq,
                    last_seq: seq,
                    joint_times: Vec::new(),
                },
            ));
            self.sessions.len() - 1
        });
        let s = &mut self.sessions[i].1;
        s.first_seq = s.first_seq.min(seq);
        s.last_seq = s.last_seq.max(seq);
        s
    }

    fn seen(&mut self, session: u64, seq: u64, bit: u8, log: u64, t_sample: u64) {
        if let Some(w) = &mut self.windows {
            w.saw(t_sample);
        }
        let span = self
            .segment()
            .seqs
            .entry((bit, session))
            .or_insert((seq, seq));
        span.0 = span.0.min(seq);
        span.1 = span.1.max(seq);
        let p = self.presence.entry((session, seq)).or_insert(Presence {
            bits: 0,
            first_log: log,
            t_sample,
        });
        p.bits |= bit;
        p.first_log = p.first_log.min(log);
        if p.t_sample == 0 {
            p.t_sample = t_sample;
        }
    }

    fn hop(&mut self, i: usize, from: u64, to: u64) {
        if from != 0 && to != 0 && to >= from {
            self.hops[i].add(to - from);
        }
    }

    fn log_time(&mut self, log: u64) {
        self.first_log = Some(self.first_log.map_or(log, |f| f.min(log)));
        self.last_log = self.last_log.max(log);
        let seg = self.segment();
        seg.messages += 1;
        seg.first_log = Some(seg.first_log.map_or(log, |f| f.min(log)));
        seg.last_log = seg.last_log.max(log);
    }

    /// Accounts one entry.
    pub fn push(&mut self, entry: &Entry) {
        match entry {
            Entry::Joints(s) => {
                let h = &s.payload.header;
                self.counts.joints += 1;
                self.log_time(s.log_time_ns);
                let tl = h.timeline;
                if !tl.is_monotonic() {
                    self.non_monotonic.joints += 1;
                }
                let acc = self.session(h.session, h.source, h.seq);
                acc.channels.joints += 1;
                acc.joint_times.push((h.seq, tl.t_sample_ns));
                self.seen(h.session, h.seq, J, s.log_time_ns, tl.t_sample_ns);
                self.hop(0, tl.t_sample_ns, tl.t_acq_send_ns);
            }
            Entry::Target(s) => {
                let h = &s.payload.header;
                self.counts.target += 1;
                self.log_time(s.log_time_ns);
                let tl = h.timeline;
                if !tl.is_monotonic() {
                    self.non_monotonic.target += 1;
                }
                self.session(h.session, h.source, h.seq).channels.target += 1;
                self.seen(h.session, h.seq, T, s.log_time_ns, tl.t_sample_ns);
                self.hop(1, tl.t_acq_send_ns, tl.t_reg_recv_ns);
                self.hop(2, tl.t_reg_recv_ns, tl.t_reg_send_ns);
            }
            Entry::Command(s) => {
                let h = &s.payload.header;
                self.counts.command += 1;
                self.log_time(s.log_time_ns);
                if HeaderFlags(h.flags).contains(HeaderFlags::SYNTHETIC) {
                    self.counts.synthetic_command += 1;
                    return;
                }
                let tl = h.timeline;
                if !tl.is_monotonic() {
                    self.non_monotonic.command += 1;
                }
                self.session(h.session, h.source, h.seq).channels.command += 1;
                self.seen(h.session, h.seq, C, s.log_time_ns, tl.t_sample_ns);
                self.hop(3, tl.t_reg_send_ns, tl.t_gate_recv_ns);
                self.hop(4, tl.t_gate_recv_ns, tl.t_gate_send_ns);
            }
            Entry::Feedback(s) => {
                let h = &s.payload.header;
                self.counts.feedback += 1;
                self.log_time(s.log_time_ns);
                if HeaderFlags(h.flags).contains(HeaderFlags::SYNTHETIC) {
                    self.counts.synthetic_feedback += 1;
                    return;
                }
                let tl: Timeline = h.timeline;
                if !tl.is_monotonic() {
                    self.non_monotonic.feedback += 1;
                }
                self.session(h.session, h.source, h.seq).channels.feedback += 1;
                self.seen(h.session, h.seq, F, s.log_time_ns, tl.t_sample_ns);
                self.hop(5, tl.t_gate_send_ns, tl.t_out_recv_ns);
                self.hop(6, tl.t_out_recv_ns, tl.t_out_sent_ns);
                if tl.t_out_ack_ns != 0 {
                    self.hop(7, tl.t_out_sent_ns, tl.t_out_ack_ns);
                }
                if tl.t_sample_ns != 0
                    && tl.t_out_sent_ns != 0
                    && let Some(lag) = tl.end_to_end_ns()
                {
                    self.e2e.add(lag);
                    if let Some(w) = &mut self.windows {
                        w.e2e(tl.t_sample_ns, lag);
                    }
                    match self
                        .options
                        .period_ns
                        .or(self.periods.get(&h.session).copied())
                    {
                        Some(period) => self.deadline_misses += u64::from(lag > period),
                        None => self.pending_deadline.push((h.session, lag)),
                    }
                }
            }
            Entry::Status(st) => {
                self.counts.status += 1;
                let st = &st.payload;
                // 0: a recording from before heartbeats carried CPU time.
                if st.cpu_ns != 0 {
                    let acc = self.cpu.entry((st.stage, st.pid)).or_insert(CpuAcc {
                        first: *st,
                        last: *st,
                        heartbeats: 0,
                    });
                    acc.heartbeats += 1;
                    if st.t_ns < acc.first.t_ns {
                        acc.first = *st;
                    }
                    if st.t_ns > acc.last.t_ns {
                        acc.last = *st;
                    }
                }
                if ProcessKind::from_code(st.stage) == Some(ProcessKind::Acquisition)
                    && st.period_ns != 0
                    && st.session != 0
                    && self.periods.insert(st.session, st.period_ns).is_none()
                {
                    self.settle_deadlines(Some(st.session));
                }
                if ProcessKind::from_code(st.stage) == Some(ProcessKind::Acquisition) {
                    // Heartbeats carry a running count: the last (largest) one per process
                    // and session is its total.
                    let late = self
                        .acquisition_late
                        .entry((st.pid, st.session))
                        .or_default();
                    *late = (*late).max(st.late_periods);
                }
            }
            Entry::Digitizer(m) => {
                self.counts.digitizer += 1;
                let m = &m.payload;
                self.models.insert(m.header.session, (m.origin, m.model_id));
            }
            // The simulation's truth is for the tracking report, not the lag.
            Entry::Truth(_) => {}
            // The audit trail: operator requests are not samples.
            Entry::Request(_) => {}
            Entry::Metadata { name, map } => {
                if name == GAPS_METADATA {
                    // The last record of a segment wins: snapshots are superseded by the
                    // final one.
                    self.segment().gaps = Some(map.clone());
                }
            }
        }
    }

    /// The nominal period of `session`, ns: the option's, the recorded one, or the assumed.
    fn period_of(&self, session: u64) -> u64 {
        self.options
            .period_ns
            .or(self.periods.get(&session).copied())
            .unwrap_or(ASSUMED_PERIOD_NS)
    }

    /// Counts the pending lags of `session` (all of them with `None`) against its period.
    fn settle_deadlines(&mut self, session: Option<u64>) {
        let pending = std::mem::take(&mut self.pending_deadline);
        for (s, lag) in pending {
            if session.is_none_or(|want| want == s) {
                self.deadline_misses += u64::from(lag > self.period_of(s));
            } else {
                self.pending_deadline.push((s, lag));
            }
        }
    }

    /// The report's period, where it came from, and a note when it was not recorded.
    fn report_period(&self) -> (u64, PeriodSource, Option<String>) {
        if let Some(p) = self.options.period_ns {
            return (p, PeriodSource::Option, None);
        }
        let known = self
            .sessions
            .iter()
            .filter(|(id, _)| self.periods.contains_key(id))
            .count();
        let first = self.sessions.first().map(|(id, _)| self.period_of(*id));
        let assumed_us = ASSUMED_PERIOD_NS / 1000;
        if known == 0 {
            let note = format!(
                "the recording does not say the acquisition's period (no acquisition heartbeat \
                 with period_ns: recorded before it was, or no heartbeat recorded): the deadline \
                 and the jitter are measured from an assumed {assumed_us} µs; --period-us N sets it"
            );
            (ASSUMED_PERIOD_NS, PeriodSource::Assumed, Some(note))
        } else if known < self.sessions.len() {
            let note = format!(
                "{} of {} sessions do not record the acquisition's period: those are measured \
                 from an assumed {assumed_us} µs (see sessions[].period_us); --period-us N sets it",
                self.sessions.len() - known,
                self.sessions.len()
            );
            (
                first.unwrap_or(ASSUMED_PERIOD_NS),
                PeriodSource::Partly,
                Some(note),
            )
        } else {
            (
                first.unwrap_or(ASSUMED_PERIOD_NS),
                PeriodSource::Recording,
                None,
            )
        }
    }

    /// Notes that `n` messages could not be decoded (the first one described).
    pub fn undecodable(&mut self, n: u64, first: Option<String>) {
        self.counts.undecodable += n;
        if let Some(f) = first {
            self.notes.push(format!(
                "{n} message(s) could not be decoded; the first: {f}"
            ));
        }
    }

    /// Per pair of consecutive segments: the gap, and per session the seqs no channel saw
    /// between them.
    fn gaps_between(&self) -> (Vec<SegmentGap>, u64) {
        let mut gaps = Vec::new();
        let mut unseen = 0u64;
        for pair in self.segments.windows(2) {
            let (a, b) = (&pair[0], &pair[1]);
            let mut not_recorded = ChannelCounts::default();
            let mut spans: HashMap<u64, (u64, u64)> = HashMap::new();
            for (&(bit, session), &(_, last)) in &a.seqs {
                let Some(&(first, _)) = b.seqs.get(&(bit, session)) else {
                    continue;
                };
                let missing = first.saturating_sub(last).saturating_sub(1);
                match bit {
                    J => not_recorded.joints += missing,
                    T => not_recorded.target += missing,
                    C => not_recorded.command += missing,
                    _ => not_recorded.feedback += missing,
                }
                let s = spans.entry(session).or_insert((last, first));
                s.0 = s.0.max(last);
                s.1 = s.1.min(first);
            }
            unseen += spans
                .values()
                .map(|(last, first)| first.saturating_sub(*last).saturating_sub(1))
                .sum::<u64>();
            gaps.push(SegmentGap {
                after: a.file.clone(),
                before: b.file.clone(),
                down_us: match (a.first_log, b.first_log) {
                    (Some(_), Some(first)) => {
                        Some(first.saturating_sub(a.last_log) as f64 / 1000.0)
                    }
                    _ => None,
                },
                not_recorded,
            });
        }
        (gaps, unseen)
    }

    fn losses(&mut self) -> Lost {
        let mut lost = Lost::default();
        let w = self.options.edge_window_ns;
        // Each segment's start and end is an edge: a restarted recorder subscribes anew and
        // a killed one loses what was in flight.
        let edges: Vec<(u64, u64)> = self
            .segments
            .iter()
            .filter_map(|s| s.first_log.map(|f| (f, s.last_log)))
            .collect();
        let near_edge = |log: u64| {
            edges.iter().any(|(start, end)| {
                log <= start.saturating_add(w) && log.saturating_add(w) >= *start
                    || log.saturating_add(w) >= *end && log <= end.saturating_add(w)
            })
        };
        let mut windows = self.windows.take();
        for p in self.presence.values() {
            if let Some(w) = &mut windows {
                let fate = if p.bits & F != 0 {
                    Fate::Through
                } else if near_edge(p.first_log) {
                    Fate::AtEdge
                } else {
                    Fate::Lost
                };
                w.count(p.t_sample, fate);
            }
            let furthest = if p.bits & F != 0 {
                F
            } else if p.bits & C != 0 {
                C
            } else if p.bits & T != 0 {
                T
            } else {
                J
            };
            // Missing on a channel although a later channel proves the sample got past it.
            let unrecorded = |bit: u8| p.bits & bit == 0 && furthest > bit;
            let incomplete = furthest != F;
            let any_unrecorded = unrecorded(J) || unrecorded(T) || unrecorded(C);
            if !incomplete && !any_unrecorded {
                continue;
            }
            if near_edge(p.first_log) {
                lost.at_edges += 1;
                continue;
            }
            match furthest {
                J => lost.registration += 1,
                T => lost.gate += 1,
                C => lost.output += 1,
                _ => {}
            }
            lost.not_recorded.joints += u64::from(unrecorded(J));
            lost.not_recorded.target += u64::from(unrecorded(T));
            lost.not_recorded.command += u64::from(unrecorded(C));
        }
        // Sequence numbers no channel saw, inside each session's recorded range.
        let mut seen_per_session: HashMap<u64, u64> = HashMap::new();
        for (session, _) in self.presence.keys() {
            *seen_per_session.entry(*session).or_default() += 1;
        }
        for (id, s) in &self.sessions {
            let span = s.last_seq.saturating_sub(s.first_seq).saturating_add(1);
            let seen = seen_per_session.get(id).copied().unwrap_or(0);
            lost.acquisition += span.saturating_sub(seen);
        }
        if let Some(w) = &mut windows {
            let mut per_session: HashMap<u64, Vec<(u64, u64)>> = HashMap::new();
            for (&(session, seq), p) in &self.presence {
                per_session
                    .entry(session)
                    .or_default()
                    .push((seq, p.t_sample));
            }
            for seen in per_session.values_mut() {
                w.count_unseen(seen);
            }
        }
        self.windows = windows;
        let (between, unseen) = self.gaps_between();
        lost.acquisition = lost.acquisition.saturating_sub(unseen);
        for g in &between {
            let n = &g.not_recorded;
            lost.between_segments.joints += n.joints;
            lost.between_segments.target += n.target;
            lost.between_segments.command += n.command;
            lost.between_segments.feedback += n.feedback;
        }
        lost
    }

    fn jitter(&mut self, nominal: u64) -> Jitter {
        let mut dev = Dist::new();
        let mut sum: u128 = 0;
        let mut backwards = 0;
        let nominals: Vec<u64> = self
            .sessions
            .iter()
            .map(|(id, _)| self.period_of(*id))
            .collect();
        for ((_, s), &session_nominal) in self.sessions.iter_mut().zip(&nominals) {
            s.joint_times.sort_unstable();
            for pair in s.joint_times.windows(2) {
                let ((a_seq, a_t), (b_seq, b_t)) = (pair[0], pair[1]);
                if a_seq.checked_add(1) != Some(b_seq) || a_t == 0 || b_t == 0 {
                    continue;
                }
                if b_t < a_t {
                    backwards += 1;
                    continue;
                }
                let period = b_t - a_t;
                sum += u128::from(period);
                dev.add(period.abs_diff(session_nominal));
            }
        }
        let n = dev.count();
        Jitter {
            nominal_period_us: nominal as f64 / 1000.0,
            intervals: n,
            mean_period_us: (n > 0).then(|| sum as f64 / n as f64 / 1000.0),
            p50: dev.quantile_us(0.50),
            p99: dev.quantile_us(0.99),
            max: (n > 0).then_some(dev.max as f64 / 1000.0),
            backwards,
            skipped_periods: self.acquisition_late.values().sum(),
        }
    }

    fn cpu_shares(&self) -> Vec<ProcessCpu> {
        let mut by_start: Vec<_> = self.cpu.iter().collect();
        by_start.sort_by_key(|((stage, pid), acc)| (*stage, acc.first.t_ns, *pid));
        by_start
            .into_iter()
            .map(|((stage, pid), acc)| {
                let over_ns = acc.last.t_ns - acc.first.t_ns;
                let cpu_ns = acc.last.cpu_ns.saturating_sub(acc.first.cpu_ns);
                ProcessCpu {
                    stage: ProcessKind::from_code(*stage)
                        .map_or("unknown", |v| v.name())
                        .to_owned(),
                    pid: *pid,
                    heartbeats: acc.heartbeats,
                    over_s: over_ns as f64 / 1e9,
                    cpu_ms: cpu_ns as f64 / 1e6,
                    share_pct: acc.last.cpu_share_pct(&acc.first),
                }
            })
            .collect()
    }

    /// The report. `file` and `tail` describe the source for the report's header.
    pub fn finish(mut self, file: &str, tail: &Tail) -> LagReport {
        if self.segment().tail.is_none() {
            self.end_segment(tail);
        }
        // The recording is cut off where any of its segments is.
        let cut = self
            .segments
            .iter()
            .find_map(|s| match &s.tail {
                Some(t @ Tail::Truncated(_)) => Some(t.clone()),
                _ => None,
            })
            .unwrap_or_else(|| tail.clone());
        let tail = &cut;
        let mut lost = self.losses();
        let (between_segments, _) = self.gaps_between();
        self.settle_deadlines(None);
        let (period_ns, period_source, period_note) = self.report_period();
        let jitter = self.jitter(period_ns);
        let mut notes = std::mem::take(&mut self.notes);
        notes.extend(period_note);
        if let Some(mean) = jitter.mean_period_us {
            // A source streaming at its own period (a MicroScribe's whole 1.111 ms ticks:
            // 2.222 ms when 2 ms is asked) makes every interval "deviate" by the difference.
            let nominal = jitter.nominal_period_us;
            if (mean - nominal).abs() > 0.05 * nominal {
                notes.push(format!(
                    "the mean acquisition period ({mean:.0} µs) is not the nominal {nominal:.0} µs: \
                     the jitter and the deadline are measured from the nominal; \
                     --period-us {mean:.0} measures them from the source's own period"
                ));
            }
        }
        let parsed: Vec<_> = self
            .segments
            .iter()
            .filter_map(|s| s.gaps.as_ref())
            .map(GapReport::from_metadata)
            .collect();
        let recorder = if parsed.is_empty() {
            None
        } else if let Some(Err(e)) = parsed.iter().find(|p| p.is_err()) {
            notes.push(format!("the recorder's gap record is unreadable: {e}"));
            None
        } else {
            use dynreg_messages::service::Topic;
            let reports: Vec<&(GapReport, bool)> = parsed.iter().flatten().collect();
            let per = |f: fn(&dynreg_recording::writer::ChannelGaps) -> u64| ChannelCounts {
                joints: reports
                    .iter()
                    .map(|(g, _)| f(g.channel(Topic::Joints)))
                    .sum(),
                target: reports
                    .iter()
                    .map(|(g, _)| f(g.channel(Topic::Target)))
                    .sum(),
                command: reports
                    .iter()
                    .map(|(g, _)| f(g.channel(Topic::Command)))
                    .sum(),
                feedback: reports
                    .iter()
                    .map(|(g, _)| f(g.channel(Topic::Feedback)))
                    .sum(),
            };
            let recorder_lost = per(|c| c.lost);
            lost.recorder_seq_gaps = Some(recorder_lost.total());
            Some(RecorderGaps {
                complete: reports.iter().all(|(_, complete)| *complete),
                lost: recorder_lost,
                overflow: per(|c| c.overflow),
                status_lost: reports
                    .iter()
                    .map(|(g, _)| g.channel(Topic::Status).lost)
                    .sum(),
            })
        };
        if self.counts.joints > 0 || self.counts.target > 0 {
            for (n, name, why) in [
                (self.counts.target, "target", "registration not running"),
                (self.counts.command, "command", "safety gate not running"),
                (self.counts.feedback, "feedback", "output not running"),
            ] {
                if n == 0 {
                    notes.push(format!(
                        "the {name} channel is empty ({why}, or not recorded): its losses mean that"
                    ));
                }
            }
        }
        if self.segments.len() > 1 {
            for seg in &self.segments {
                if let Some(Tail::Truncated(why)) = &seg.tail {
                    notes.push(format!(
                        "{} is cut off ({why}); the report covers what was read",
                        seg.file
                    ));
                }
            }
        } else if let Tail::Truncated(why) = tail {
            notes.push(format!(
                "the file is cut off ({why}); the report covers what was read"
            ));
        }
        let non_monotonic = self.non_monotonic.total();
        LagReport {
            file: file.to_owned(),
            truncated: matches!(tail, Tail::Truncated(_)),
            truncated_reason: match tail {
                Tail::Truncated(w) => Some(w.clone()),
                _ => None,
            },
            period_us: period_ns as f64 / 1000.0,
            period_source,
            samples: self.counts.clone(),
            e2e_us: self.e2e.stats(),
            hops_us: Hops {
                acq: self.hops[0].stats(),
                acq_to_reg: self.hops[1].stats(),
                reg: self.hops[2].stats(),
                reg_to_gate: self.hops[3].stats(),
                gate: self.hops[4].stats(),
                gate_to_out: self.hops[5].stats(),
                out: self.hops[6].stats(),
                ack: self.hops[7].stats(),
            },
            lost,
            deadline_misses: self.deadline_misses,
            jitter_us: jitter,
            sessions: self
                .sessions
                .iter()
                .map(|(id, s)| SessionInfo {
                    session: *id,
                    session_hex: format!("{id:#018x}"),
                    source: Source::from_code(s.source)
                        .map_or("unknown", |v| v.name())
                        .to_owned(),
                    samples: s.channels.joints,
                    channels: s.channels.clone(),
                    first_seq: s.first_seq,
                    last_seq: s.last_seq,
                    model_origin: self.models.get(id).map(|(o, _)| {
                        ModelOrigin::from_code(*o)
                            .map_or("unknown", |v| v.name())
                            .to_owned()
                    }),
                    model_id_hex: self.models.get(id).map(|(_, m)| format!("{m:#018x}")),
                    period_us: self.periods.get(id).map(|p| *p as f64 / 1000.0),
                })
                .collect(),
            cpu: self.cpu_shares(),
            non_monotonic,
            non_monotonic_by_channel: self.non_monotonic.clone(),
            recorder,
            segments: self
                .segments
                .iter()
                .map(|seg| SegmentInfo {
                    file: seg.file.clone(),
                    truncated: matches!(seg.tail, Some(Tail::Truncated(_))),
                    messages: seg.messages,
                    first_log_ns: seg.first_log,
                    last_log_ns: seg.first_log.map(|_| seg.last_log),
                })
                .collect(),
            between_segments,
            windows: self.windows.take().map(WindowAcc::finish),
            notes,
        }
    }
}

/// Reads `path` and reports on it.
pub fn analyze_file(path: &Path, options: LagOptions) -> Result<LagReport, LagError> {
    analyze_files(&[path.to_owned()], options)
}

/// Reads `inputs` (files, or run folders standing for their segments, see
/// [`dynreg_recording::segments::recording_files`]) in order as one recording and reports on it.
pub fn analyze_files(inputs: &[PathBuf], options: LagOptions) -> Result<LagReport, LagError> {
    let files = dynreg_recording::segments::recording_files(inputs)?;
    let mut analyzer = LagAnalyzer::new(options)?;
    let mut tail = Tail::Reading;
    for path in &files {
        analyzer.start_segment(&path.display().to_string());
        let mut reader = RecordingReader::open(path)?;
        while let Some(entry) = reader.next_entry()? {
            analyzer.push(&entry);
        }
        analyzer.undecodable(
            reader.undecodable(),
            reader
                .first_problem()
                .map(|p| format!("{}: {}", p.topic, p.message)),
        );
        tail = reader.tail().clone();
        analyzer.end_segment(&tail);
    }
    let c = &analyzer.counts;
    if c.joints + c.target + c.command + c.feedback == 0 {
        return Err(LagError::NoSamples {
            path: inputs.first().cloned().unwrap_or_default(),
        });
    }
    Ok(analyzer.finish(&dynreg_recording::segments::describe(inputs), &tail))
}

fn fmt_us(v: Option<f64>) -> String {
    match v {
        None => "-".into(),
        Some(v) if v >= 10_000.0 => format!("{:.1} ms", v / 1000.0),
        Some(v) => format!("{v:.1}"),
    }
}

/// Like [`fmt_us`], with the unit always written (for lines outside the µs tables).
fn fmt_time(v: Option<f64>) -> String {
    match v {
        None => "-".into(),
        Some(v) if v >= 10_000.0 => format!("{:.1} ms", v / 1000.0),
        Some(v) => format!("{v:.1} µs"),
    }
}

impl LagReport {
    /// The report for a person: a few aligned tables.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "recording  {}{}",
            self.file,
            if self.truncated { "  (cut off)" } else { "" }
        );
        let c = &self.samples;
        let _ = writeln!(
            s,
            "messages   joints {}  target {}  command {} ({} synthetic)  feedback {} ({} synthetic)  status {}",
            c.joints,
            c.target,
            c.command,
            c.synthetic_command,
            c.feedback,
            c.synthetic_feedback,
            c.status
        );
        let _ = writeln!(
            s,
            "\nlag (µs)       count      p50      p90      p99    p99.9      max"
        );
        let mut row = |name: &str, st: &LagStats| {
            let _ = writeln!(
                s,
                "{name:<12} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8}",
                st.count,
                fmt_us(st.p50),
                fmt_us(st.p90),
                fmt_us(st.p99),
                fmt_us(st.p999),
                fmt_us(st.max)
            );
        };
        row("end-to-end", &self.e2e_us);
        let h = &self.hops_us;
        for (name, st) in [
            ("acq", &h.acq),
            ("acq→reg", &h.acq_to_reg),
            ("reg", &h.reg),
            ("reg→gate", &h.reg_to_gate),
            ("gate", &h.gate),
            ("gate→out", &h.gate_to_out),
            ("out", &h.out),
            ("ack", &h.ack),
        ] {
            row(name, st);
        }
        let _ = writeln!(
            s,
            "\ndeadline   {} of {} end-to-end lags above the {:.0} µs period ({})",
            self.deadline_misses, self.e2e_us.count, self.period_us, self.period_source
        );
        let j = &self.jitter_us;
        let _ = writeln!(
            s,
            "jitter     {} intervals, mean period {}; |deviation| p50 {} p99 {} max {}; {} periods skipped (woke too late)",
            j.intervals,
            fmt_time(j.mean_period_us),
            fmt_time(j.p50),
            fmt_time(j.p99),
            fmt_time(j.max),
            j.skipped_periods
        );
        let l = &self.lost;
        let _ = writeln!(
            s,
            "lost       acquisition {}  registration {}  gate {}  output {}  (edges, not counted: {})",
            l.acquisition, l.registration, l.gate, l.output, l.at_edges
        );
        let n = &l.not_recorded;
        let _ = writeln!(
            s,
            "unrecorded joints {}  target {}  command {}{}",
            n.joints,
            n.target,
            n.command,
            match l.recorder_seq_gaps {
                Some(o) => format!("  (the recorder's own seq gaps: {o})"),
                None => "  (no recorder gap record)".into(),
            }
        );
        if self.segments.len() > 1 {
            let b = &l.between_segments;
            let _ = writeln!(
                s,
                "segments   {}; not recorded between them: joints {}  target {}  command {}  feedback {}",
                self.segments.len(),
                b.joints,
                b.target,
                b.command,
                b.feedback
            );
            for g in &self.between_segments {
                let n = &g.not_recorded;
                let _ = writeln!(
                    s,
                    "  {} -> {}: down {}, joints {}  target {}  command {}  feedback {}",
                    g.after,
                    g.before,
                    fmt_time(g.down_us),
                    n.joints,
                    n.target,
                    n.command,
                    n.feedback
                );
            }
        }
        let _ = writeln!(s, "timelines  {} non-monotonic", self.non_monotonic);
        let _ = writeln!(s, "sessions   {}", self.sessions.len());
        for ss in &self.sessions {
            let _ = writeln!(
                s,
                "  {} {:<12} {} samples, seq {}..{}, digitizer model {}",
                ss.session_hex,
                ss.source,
                ss.samples,
                ss.first_seq,
                ss.last_seq,
                match (&ss.model_origin, &ss.model_id_hex) {
                    (Some(o), Some(id)) => format!("{o} {id}"),
                    _ => "not recorded".to_owned(),
                }
            );
        }
        if !self.cpu.is_empty() {
            let _ = writeln!(s, "cpu        % of one core, from heartbeats");
            for p in &self.cpu {
                let _ = writeln!(
                    s,
                    "  {:<12} pid {:<8} {:>6} over {:.1} s",
                    p.stage,
                    p.pid,
                    p.share_pct.map_or("-".to_owned(), |v| format!("{v:.1} %")),
                    p.over_s
                );
            }
        }
        if let Some(w) = &self.windows {
            let _ = writeln!(
                s,
                "\nper {:.0} s window (samples by encoder read time; loss = lost + unseen, not through)",
                w.window_s
            );
            s.push_str(&w.to_text());
        }
        for note in &self.notes {
            let _ = writeln!(s, "note: {note}");
        }
        s
    }
}
