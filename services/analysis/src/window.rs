//! The lag report per time window (`dynreg lag --window SECS`): for a long run, whether loss
//! or lag drifts. Windows are cut on the acquisition's clock (`t_sample_ns`), from the first
//! sample the recording holds; each sample falls in the window of its encoder read.
//!
//! Per window: the samples whose seq falls in it (seen on some channel, or missing from
//! every channel between two that were seen, placed by interpolating their neighbours'
//! times), how many got through (reached the feedback channel), how many did not (`lost`,
//! outside the edge windows), how many no channel saw (`unseen`), and the end-to-end lag of
//! those that got through. The rows add up to the whole report's counts.

use serde::Serialize;

use crate::dist::{Dist, LagStats};

/// One window's row.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct WindowRow {
    /// Its start, s from the first sample.
    pub start_s: f64,
    /// Its end, s from the first sample.
    pub end_s: f64,
    /// Samples whose seq falls in it: `through + lost + unseen + at_edges`.
    pub samples: u64,
    /// Reached the feedback channel.
    pub through: u64,
    /// Seen on some channel but never reached feedback (lost in the pipeline, or not
    /// recorded on feedback), away from the recording's edges.
    pub lost: u64,
    /// Seen on no channel although later and earlier seqs of the session were: never
    /// published, or not recorded at all (a recorder restart's gap is among them).
    pub unseen: u64,
    /// Not through but seen within the edge window of a segment's start or end (in flight,
    /// a subscription not yet connected): not counted as lost.
    pub at_edges: u64,
    /// `lost + unseen`: the samples not through.
    pub loss: u64,
    /// Through, but the output sent a newer command in their place (the feedback says
    /// `superseded`: they queued while the controller's call was out), so they are not in
    /// `e2e_us`. Not a hold: the robot went on tracking.
    pub superseded: u64,
    /// Through, neither sent nor superseded: the output sent nothing to the controller for
    /// them (the gate held or faulted: motion not allowed), so they are not in `e2e_us`.
    pub held: u64,
    /// End-to-end lag of the non-synthetic feedback in the window, µs.
    pub e2e_us: LagStats,
}

/// The windowed report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Windows {
    /// The window length, s.
    pub window_s: f64,
    /// The first sample's `t_sample_ns` (CLOCK_MONOTONIC): where window 0 starts.
    pub origin_ns: u64,
    /// One row per window from the first sample to the last, empty windows included.
    pub rows: Vec<WindowRow>,
}

/// Accumulates the windows as the recording is read.
pub(crate) struct WindowAcc {
    window_ns: u64,
    origin: Option<u64>,
    e2e: Vec<Dist>,
    rows: Vec<WindowRow>,
}

/// How a sample ended, for [`WindowAcc::count`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Fate {
    Through,
    Lost,
    Unseen,
    AtEdge,
}

impl WindowAcc {
    /// Windows of `window_ns` (positive).
    pub(crate) fn new(window_ns: u64) -> Self {
        Self {
            window_ns,
            origin: None,
            e2e: Vec::new(),
            rows: Vec::new(),
        }
    }

    /// The window of a sample read at `t_sample_ns`, growing the rows to it. The first
    /// stamp seen is the origin; a stamp before it (a slightly reordered read) is window 0.
    fn index(&mut self, t_sample_ns: u64) -> usize {
        let origin = *self.origin.get_or_insert(t_sample_ns);
        let i = (t_sample_ns.saturating_sub(origin) / self.window_ns) as usize;
        while self.rows.len() <= i {
            let n = self.rows.len() as f64;
            let w = self.window_ns as f64 / 1e9;
            self.rows.push(WindowRow {
                start_s: n * w,
                end_s: (n + 1.0) * w,
                ..WindowRow::default()
            });
            self.e2e.push(Dist::new());
        }
        i
    }

    /// Sets the origin from the first sample seen, if none yet.
    pub(crate) fn saw(&mut self, t_sample_ns: u64) {
        if t_sample_ns != 0 && self.origin.is_none() {
            self.index(t_sample_ns);
        }
    }

    /// One end-to-end lag of a sample read at `t_sample_ns`.
    pub(crate) fn e2e(&mut self, t_sample_ns: u64, lag_ns: u64) {
        let i = self.index(t_sample_ns);
        self.e2e[i].add(lag_ns);
    }

    /// One sample the output answered as superseded, read at `t_sample_ns`.
    pub(crate) fn superseded(&mut self, t_sample_ns: u64) {
        let i = self.index(t_sample_ns);
        self.rows[i].superseded += 1;
    }

    /// One sample's fate.
    pub(crate) fn count(&mut self, t_sample_ns: u64, fate: Fate) {
        let i = self.index(t_sample_ns);
        let r = &mut self.rows[i];
        r.samples += 1;
        match fate {
            Fate::Through => r.through += 1,
            Fate::Lost => r.lost += 1,
            Fate::Unseen => r.unseen += 1,
            Fate::AtEdge => r.at_edges += 1,
        }
    }

    /// Places the seqs no channel saw: `seen` is one session's (seq, t_sample_ns), any
    /// order; a missing seq between two seen ones gets the time interpolated between them.
    pub(crate) fn count_unseen(&mut self, seen: &mut [(u64, u64)]) {
        seen.sort_unstable();
        for pair in seen.windows(2) {
            let ((a, ta), (b, tb)) = (pair[0], pair[1]);
            let span = b - a;
            for k in 1..span {
                // tb may precede ta (a lying stamp): then the earlier one stands for all.
                let t = ta.saturating_add(
                    (u128::from(tb.saturating_sub(ta)) * u128::from(k) / u128::from(span)) as u64,
                );
                self.count(t, Fate::Unseen);
            }
        }
    }

    /// The rows.
    pub(crate) fn finish(mut self) -> Windows {
        for (r, d) in self.rows.iter_mut().zip(&self.e2e) {
            r.loss = r.lost + r.unseen;
            r.e2e_us = d.stats();
            r.held = r
                .through
                .saturating_sub(r.e2e_us.count)
                .saturating_sub(r.superseded);
        }
        Windows {
            window_s: self.window_ns as f64 / 1e9,
            origin_ns: self.origin.unwrap_or(0),
            rows: self.rows,
        }
    }
}

impl Windows {
    /// The table for a person: one line per window.
    pub fn to_text(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "window (s)        samples    loss  (lost unseen) edges     held superseded   e2e p50     p99   p99.9      max (µs)"
        );
        for r in &self.rows {
            let e = &r.e2e_us;
            let f = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
            let _ = writeln!(
                s,
                "{:>7.0}-{:<7.0} {:>9} {:>7}  ({:>4} {:>6}) {:>5} {:>8} {:>10} {:>9} {:>7} {:>7} {:>8}",
                r.start_s,
                r.end_s,
                r.samples,
                r.loss,
                r.lost,
                r.unseen,
                r.at_edges,
                r.held,
                r.superseded,
                f(e.p50),
                f(e.p99),
                f(e.p999),
                f(e.max)
            );
        }
        s
    }
}
