//! The report's types: what `dynreg lag --json` prints (see docs/recording.md).

use serde::Serialize;

use crate::dist::LagStats;
use crate::window::Windows;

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
    /// The first of them one by one, earliest first, with their hops (as many as `--late`
    /// asks; empty when not asked).
    pub late: Vec<super::late::LateSample>,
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
