//! The report assembled from what the analyser accumulated.

use dynreg_messages::{ModelOrigin, Source};
use dynreg_recording::read::Tail;
use dynreg_recording::writer::GapReport;

use super::analyse::LagAnalyzer;
use super::report::{ChannelCounts, Hops, LagReport, RecorderGaps, SegmentInfo, SessionInfo};
use crate::window::WindowAcc;

impl LagAnalyzer {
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
            late: std::mem::take(&mut self.late).finish(),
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
