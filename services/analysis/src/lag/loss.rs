//! Samples lost and where: by which channels each sample reached, the sequence numbers no
//! channel saw, and the recorder's absence between segments.

use std::collections::HashMap;

use super::analyse::{C, F, J, LagAnalyzer, T};
use super::report::{ChannelCounts, Lost, SegmentGap};
use crate::window::Fate;

impl LagAnalyzer {
    /// Per pair of consecutive segments: the gap, and per session the seqs no channel saw
    /// between them.
    pub(super) fn gaps_between(&self) -> (Vec<SegmentGap>, u64) {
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

    pub(super) fn losses(&mut self) -> Lost {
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
}
