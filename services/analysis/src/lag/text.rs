//! The report as text for people (`dynreg lag` without `--json`).

use super::report::LagReport;
use crate::dist::LagStats;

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
        if !self.late.is_empty() {
            let _ = writeln!(
                s,
                "late       the first {} of them, µs: e2e = {}",
                self.late.len(),
                super::late::HOP_NAMES.join(" + ")
            );
            for l in &self.late {
                let hops: Vec<String> = l
                    .hops_us
                    .values()
                    .iter()
                    .map(|h| h.map_or("-".to_owned(), |v| format!("{v:.0}")))
                    .collect();
                let _ = writeln!(
                    s,
                    "  {:#018x} seq {:>7} at {:.6} s: {:.0} = {}  ({})",
                    l.session,
                    l.seq,
                    l.t_sample_ns as f64 * 1e-9,
                    l.e2e_us,
                    hops.join(" + "),
                    l.slowest
                );
            }
        }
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
