//! The lag report: computed from a recording alone.
//!
//! - End-to-end lag `t_out_sent_ns − t_sample_ns` from the feedback channel (the last payload
//!   of a sample carries its whole timeline), synthetic payloads skipped.
//! - Per-hop lag, each hop from the channel of the stage that stamped its later end, so the
//!   early hops are measured even when later stages are absent.
//! - Acquisition period jitter from consecutive `t_sample_ns` within a session.
//! - Samples lost and at which stage, by comparing which channels each sample reached.
//! - Deadline misses (end-to-end lag above the period), and the first of them one by one with
//!   their hops (`--late N`), sessions, timeline monotonicity.
//!
//! Percentiles come from an HDR histogram at nanosecond resolution with 3 significant digits
//! (each percentile within 0.1 % of the exact value); `min`, `max` and `mean` are exact.

mod analyse;
mod cpu;
mod finish;
mod jitter;
mod late;
mod loss;
mod period;
mod read;
mod report;
mod text;

pub use crate::dist::LagStats;
pub use analyse::{LagAnalyzer, LagError, LagOptions};
pub use late::{HOP_NAMES, LateHops, LateSample};
pub use read::{analyze_file, analyze_files};
pub use report::{
    ASSUMED_PERIOD_NS, ChannelCounts, Hops, Jitter, LagReport, Lost, PeriodSource, ProcessCpu,
    RecorderGaps, SampleCounts, SegmentGap, SegmentInfo, SessionInfo,
};
