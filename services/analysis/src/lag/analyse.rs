//! The analyser: accounts a recording's entries one at a time into per-sample presence,
//! per-hop distributions, sessions and segments; the other files of `lag` turn that into
//! the report.

use std::collections::HashMap;
use std::path::PathBuf;

use dynreg_messages::{HeaderFlags, ProcessKind, Timeline};
use dynreg_recording::read::{Entry, ReadError, Tail};
use dynreg_recording::writer::GAPS_METADATA;

use super::cpu::CpuAcc;
use super::late::LateAcc;
use super::report::{ChannelCounts, SampleCounts};
use crate::dist::Dist;
use crate::window::WindowAcc;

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
    /// List this many end-to-end lags above the period one by one, the earliest first, each
    /// with its hops ([`crate::lag::LateSample`]); 0: none.
    pub late: usize,
}

impl Default for LagOptions {
    fn default() -> Self {
        Self {
            period_ns: None,
            edge_window_ns: 100_000_000,
            window_ns: None,
            late: 0,
        }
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

pub(super) const J: u8 = 1;
pub(super) const T: u8 = 2;
pub(super) const C: u8 = 4;
pub(super) const F: u8 = 8;

#[derive(Debug, Clone, Copy)]
pub(super) struct Presence {
    pub(super) bits: u8,
    pub(super) first_log: u64,
    /// The encoder read time its payloads carry (the first nonzero one seen).
    pub(super) t_sample: u64,
}

#[derive(Debug, Clone)]
pub(super) struct SessionAcc {
    pub(super) source: u32,
    pub(super) channels: ChannelCounts,
    pub(super) first_seq: u64,
    pub(super) last_seq: u64,
    /// (seq, t_sample_ns) of the joint samples.
    pub(super) joint_times: Vec<(u64, u64)>,
}

/// Builds a [`LagReport`] one entry at a time (a recording need not fit in memory).
pub struct LagAnalyzer {
    pub(super) options: LagOptions,
    pub(super) counts: SampleCounts,
    pub(super) e2e: Dist,
    pub(super) hops: [Dist; 8],
    pub(super) presence: HashMap<(u64, u64), Presence>,
    pub(super) sessions: Vec<(u64, SessionAcc)>,
    pub(super) session_index: HashMap<u64, usize>,
    pub(super) non_monotonic: ChannelCounts,
    pub(super) deadline_misses: u64,
    /// The first deadline misses, one by one (`late`).
    pub(super) late: LateAcc,
    pub(super) first_log: Option<u64>,
    pub(super) last_log: u64,
    /// The newest digitizer model (origin, id) per session.
    pub(super) models: HashMap<u64, (u32, u64)>,
    /// Highest `late_periods` an acquisition process reported, per (pid, session).
    pub(super) acquisition_late: HashMap<(u32, u64), u64>,
    /// First and last (t_ns, cpu_ns) per (stage, pid).
    pub(super) cpu: HashMap<(u32, u32), CpuAcc>,
    pub(super) notes: Vec<String>,
    /// The segments seen so far; the last is being read.
    pub(super) segments: Vec<SegmentAcc>,
    /// The per-window report, when asked for.
    pub(super) windows: Option<WindowAcc>,
    /// The nominal period per session, ns, from acquisition heartbeats.
    pub(super) periods: HashMap<u64, u64>,
    /// (session, seq, end-to-end lag ns, timeline) of samples whose session's period is not
    /// known yet: counted against the deadline once it is (its first heartbeat), or at the
    /// end.
    pub(super) pending_deadline: Vec<(u64, u64, u64, Timeline)>,
}

/// What one segment holds: its log-time span, and per (channel bit, session) its first and
/// last seq, from which the gaps between segments are computed.
#[derive(Debug, Clone, Default)]
pub(super) struct SegmentAcc {
    pub(super) file: String,
    pub(super) tail: Option<Tail>,
    pub(super) messages: u64,
    pub(super) first_log: Option<u64>,
    pub(super) last_log: u64,
    pub(super) seqs: HashMap<(u8, u64), (u64, u64)>,
    pub(super) gaps: Option<BTreeGaps>,
}

impl SegmentAcc {
    fn named(file: &str) -> Self {
        Self {
            file: file.to_owned(),
            ..Self::default()
        }
    }
}

pub(super) type BTreeGaps = std::collections::BTreeMap<String, String>;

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
            late: LateAcc::new(options.late),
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

    pub(super) fn segment(&mut self) -> &mut SegmentAcc {
        if self.segments.is_empty() {
            self.segments.push(SegmentAcc::default());
        }
        let last = self.segments.len() - 1;
        &mut self.segments[last]
    }

    pub(super) fn session(&mut self, session: u64, source: u32, seq: u64) -> &mut SessionAcc {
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

    pub(super) fn seen(&mut self, session: u64, seq: u64, bit: u8, log: u64, t_sample: u64) {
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

    pub(super) fn hop(&mut self, i: usize, from: u64, to: u64) {
        if from != 0 && to != 0 && to >= from {
            self.hops[i].add(to - from);
        }
    }

    pub(super) fn log_time(&mut self, log: u64) {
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
                if HeaderFlags(h.flags).contains(HeaderFlags::SUPERSEDED)
                    && let Some(w) = &mut self.windows
                {
                    w.superseded(tl.t_sample_ns);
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
                        Some(period) => self.judge_deadline(h.session, h.seq, lag, &tl, period),
                        None => self.pending_deadline.push((h.session, h.seq, lag, tl)),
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

    /// Notes that `n` messages could not be decoded (the first one described).
    pub fn undecodable(&mut self, n: u64, first: Option<String>) {
        self.counts.undecodable += n;
        if let Some(f) = first {
            self.notes.push(format!(
                "{n} message(s) could not be decoded; the first: {f}"
            ));
        }
    }
}
