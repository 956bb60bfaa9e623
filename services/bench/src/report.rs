//! What a run measured (written as JSON) and its text table.

use std::fmt::Write;

use serde::Serialize;

use crate::host::HostAttribution;
use crate::stats::{COLUMNS, Ratios, Summary};
use crate::strace::PerSample;
use crate::tracking::TruthError;

/// Which chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The UDP chain.
    Baseline,
    /// dynreg with the null sink.
    Pipeline,
}

impl Side {
    /// Its name in the table.
    pub fn name(self) -> &'static str {
        match self {
            Side::Baseline => "baseline",
            Side::Pipeline => "pipeline",
        }
    }
}

/// One latency round.
#[derive(Debug, Clone, Serialize)]
pub struct Round {
    /// Which chain.
    pub side: Side,
    /// 1-based, in run order.
    pub index: usize,
    /// Sample period, µs.
    pub period_us: u32,
    /// Periods in the window (more than `expected`: the host ran the source too late).
    pub periods: u64,
    /// Its percentiles (`None`: nothing measured).
    pub e2e_us: Option<Summary>,
    /// Samples stamped in the window.
    pub expected: u64,
    /// Never reached the sink.
    pub lost: u64,
    /// Reached the sink but not sent on (the gate held them; counted in `e2e_us` with the
    /// output's arrival stamp).
    pub held: u64,
    /// End-to-end lags above the period (a deadline missed).
    pub over_period: u64,
    /// The gate's commands that held for stale input (the pipeline only).
    pub stale_holds: u64,
    /// The misses set against the host's own stalls (`None`: not witnessed).
    pub host: Option<HostAttribution>,
}

/// The tracking round: the pipeline in variable mode against dynreg-sim-rc8 under the same
/// load, the drill tip against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct TrackingRound {
    /// The simulated jaw's profile.
    pub profile: String,
    /// Measured seconds.
    pub seconds: f64,
    /// End-to-end lag (the output's send stamp; its arrival stamp for held and superseded
    /// samples).
    pub e2e_us: Option<Summary>,
    /// End-to-end lags above the 2 ms period.
    pub over_period: u64,
    /// Samples stamped in the window.
    pub expected: u64,
    /// Never reached the output.
    pub lost: u64,
    /// Reached the output, nothing sent: the gate held them.
    pub held: u64,
    /// Reached the output, a newer command sent in their place (the controller's call before
    /// was still out): not a hold.
    pub superseded: u64,
    /// The gate's commands that held for stale input.
    pub stale_holds: u64,
    /// The tracked point against the truth (`None`: no truth recorded).
    pub truth: Option<TruthError>,
    /// The misses set against the host's own stalls (`None`: not witnessed).
    pub host: Option<HostAttribution>,
}

/// A process's CPU over the measured windows.
#[derive(Debug, Clone, Serialize)]
pub struct StageCpu {
    /// The stage.
    pub stage: String,
    /// Percent of one core.
    pub percent: f64,
    /// Clock ticks it used (the resolution: one tick).
    pub ticks: u64,
    /// Length of the windows summed, s.
    pub seconds: f64,
    /// Context switches of all its threads per sample period (`/proc/PID/task/*/status`): a
    /// stage woken once per sample, never preempted, makes 1; more is an extra wake-up or a
    /// preemption per sample.
    pub switches_per_sample: f64,
}

/// One stage's system calls per sample.
#[derive(Debug, Clone, Serialize)]
pub struct StageSyscalls {
    /// The stage.
    pub stage: String,
    /// How long strace watched it, s.
    pub seconds: f64,
    /// Per sample (`None`: no sample in the window, or strace failed: see `error`).
    pub per_sample: Option<PerSample>,
    /// Why there is no figure.
    pub error: Option<String>,
}

/// One side at one rate.
#[derive(Debug, Clone, Serialize)]
pub struct SweepPoint {
    /// Which chain.
    pub side: Side,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Sample period, µs.
    pub period_us: u32,
    /// Periods in the window: the samples a source that never woke late would stamp.
    pub periods: u64,
    /// Samples stamped in the window (fewer than `periods`: the source skipped periods it
    /// woke too late for, as the acquisition's clock does).
    pub expected: u64,
    /// Never reached the sink.
    pub lost: u64,
    /// Percentiles.
    pub e2e_us: Option<Summary>,
    /// CPU per stage.
    pub cpu: Vec<StageCpu>,
}

/// One stage killed with SIGKILL and brought back by the supervisor.
#[derive(Debug, Clone, Serialize)]
pub struct Restart {
    /// The stage.
    pub stage: String,
    /// Kill to the first sample stamped after the kill reaching the output (for the
    /// recorder: to its first recorded sample), ms.
    pub to_first_sample_ms: Option<f64>,
    /// Kill to the first such sample the output sent on (an end-to-end lag), ms.
    pub to_first_sent_ms: Option<f64>,
    /// The backoff the supervisor logged for this restart, ms.
    pub backoff_ms: Option<u64>,
    /// `to_first_sample_ms − backoff_ms`.
    pub net_ms: Option<f64>,
    /// What else to know.
    pub note: Option<String>,
}

/// The whole run.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// What was measured (`--label`, e.g. the commit).
    pub label: String,
    /// The binaries' folder.
    pub bin_dir: String,
    /// When (UTC), as `date -u` would.
    pub started_utc: String,
    /// `nproc`.
    pub cores: usize,
    /// Latency round length, s.
    pub round_seconds: f64,
    /// Latency rounds per side.
    pub rounds_per_side: usize,
    /// Every latency round in run order.
    pub rounds: Vec<Round>,
    /// All latency rounds of the baseline together.
    pub baseline_e2e_us: Option<Summary>,
    /// All latency rounds of the pipeline together.
    pub pipeline_e2e_us: Option<Summary>,
    /// pipeline / baseline, all rounds together.
    pub ratio: Option<Ratios>,
    /// pipeline / baseline of each pair of rounds run one after the other: the spread, and a
    /// figure one stalled round cannot dominate.
    pub paired_ratios: Vec<Ratios>,
    /// Baseline CPU per process over the latency windows.
    pub baseline_cpu: Vec<StageCpu>,
    /// Pipeline CPU per process over the latency windows.
    pub pipeline_cpu: Vec<StageCpu>,
    /// Baseline system calls per sample.
    pub baseline_syscalls: Vec<StageSyscalls>,
    /// Pipeline system calls per sample.
    pub pipeline_syscalls: Vec<StageSyscalls>,
    /// The rate sweep.
    pub sweep: Vec<SweepPoint>,
    /// Restart to first sample per stage.
    pub restarts: Vec<Restart>,
    /// The tracking round (`None`: not run).
    pub tracking: Option<TrackingRound>,
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

fn latency_row(out: &mut String, name: &str, s: Option<&Summary>) {
    let _ = write!(out, "{name:<10}");
    match s {
        Some(s) => {
            for v in s.values() {
                let _ = write!(out, " {v:>9.1}");
            }
            let _ = writeln!(out, " {:>9}", s.samples);
        }
        None => {
            let _ = writeln!(out, "  (no samples)");
        }
    }
}

fn syscalls_table(out: &mut String, title: &str, rows: &[StageSyscalls]) {
    let _ = writeln!(out, "{title}");
    for r in rows {
        match (&r.per_sample, &r.error) {
            (Some(p), _) => {
                let top: Vec<String> = p
                    .by_name
                    .iter()
                    .take(6)
                    .map(|(n, c, e)| {
                        if *e > 0.0 {
                            format!("{n} {c:.1} ({e:.1} err)")
                        } else {
                            format!("{n} {c:.1}")
                        }
                    })
                    .collect();
                let _ = writeln!(
                    out,
                    "  {:<13} {:>6.1} /sample ({:.1} errors; {} samples in {:.1} s): {}",
                    r.stage,
                    p.total,
                    p.errors,
                    p.samples,
                    r.seconds,
                    top.join(", ")
                );
            }
            (None, Some(e)) => {
                let _ = writeln!(out, "  {:<13} -  ({e})", r.stage);
            }
            (None, None) => {
                let _ = writeln!(out, "  {:<13} -  (no sample in the window)", r.stage);
            }
        }
    }
}

fn switches_line(out: &mut String, title: &str, rows: &[StageCpu]) {
    let cells: Vec<String> = rows
        .iter()
        .map(|c| format!("{} {:.2}", c.stage, c.switches_per_sample))
        .collect();
    let _ = writeln!(out, "{title:<10} {}", cells.join(", "));
}

fn cpu_line(out: &mut String, title: &str, rows: &[StageCpu]) {
    let cells: Vec<String> = rows
        .iter()
        .map(|c| format!("{} {:.1}", c.stage, c.percent))
        .collect();
    let _ = writeln!(out, "{title:<10} {}", cells.join(", "));
}

impl Report {
    /// The table the run prints.
    pub fn to_text(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "dynreg bench: {} ({}), {} cores, started {} UTC",
            self.label, self.bin_dir, self.cores, self.started_utc
        );
        let _ = writeln!(
            out,
            "\nend-to-end lag, µs ({} interleaved rounds of {:.0} s per side at 500 Hz)\n\
             e2e = sink's arrival stamp − source stamp (pipeline: t_out_sent_ns, or t_out_recv_ns of a sample the gate held)",
            self.rounds_per_side, self.round_seconds
        );
        let _ = write!(out, "{:<10}", "");
        for c in COLUMNS {
            let _ = write!(out, " {c:>9}");
        }
        let _ = writeln!(out, " {:>9}", "samples");
        latency_row(&mut out, "baseline", self.baseline_e2e_us.as_ref());
        latency_row(&mut out, "pipeline", self.pipeline_e2e_us.as_ref());
        if let Some(r) = &self.ratio {
            let _ = write!(out, "{:<10}", "ratio");
            for v in r.values() {
                let _ = write!(out, " {:>9}", opt(v, 2));
            }
            let _ = writeln!(out);
        }
        for (k, r) in self.paired_ratios.iter().enumerate() {
            let _ = write!(out, "{:<10}", format!("pair {}", k + 1));
            for v in r.values() {
                let _ = write!(out, " {:>9}", opt(v, 2));
            }
            let _ = writeln!(out);
        }
        let _ = writeln!(
            out,
            "per round (p50 / p99 µs, lost; stamped/periods: fewer when the host ran the source late):"
        );
        for r in &self.rounds {
            let (p50, p99) = r
                .e2e_us
                .map_or((None, None), |s| (Some(s.p50), Some(s.p99)));
            let _ = writeln!(
                out,
                "  {:>2} {:<8} {:>7} / {:>7}  lost {}, stamped {}/{}, {} above the period{}{}{}",
                r.index,
                r.side.name(),
                opt(p50, 1),
                opt(p99, 1),
                r.lost,
                r.expected,
                r.periods,
                r.over_period,
                if r.held > 0 {
                    format!(", {} held by the gate", r.held)
                } else {
                    String::new()
                },
                if r.stale_holds > 0 {
                    format!(", {} commands held for stale input", r.stale_holds)
                } else {
                    String::new()
                },
                r.host
                    .as_ref()
                    .map_or(String::new(), |h| h.to_text(r.over_period, r.stale_holds))
            );
        }
        let _ = writeln!(
            out,
            "\nCPU, % of a core, over the latency windows (/proc/PID/stat):"
        );
        cpu_line(&mut out, "baseline", &self.baseline_cpu);
        cpu_line(&mut out, "pipeline", &self.pipeline_cpu);
        let _ = writeln!(
            out,
            "context switches per sample (1: one wake-up per sample, never preempted):"
        );
        switches_line(&mut out, "baseline", &self.baseline_cpu);
        switches_line(&mut out, "pipeline", &self.pipeline_cpu);
        let _ = writeln!(
            out,
            "\nsystem calls per sample (strace -c -f, one stage at a time, separate rounds):"
        );
        syscalls_table(&mut out, "baseline", &self.baseline_syscalls);
        syscalls_table(&mut out, "pipeline", &self.pipeline_syscalls);
        let _ = writeln!(out, "\nrate sweep:");
        let _ = writeln!(
            out,
            "  {:<8} {:>7} {:>13} {:>6} {:>9} {:>9}  CPU % per stage",
            "", "rate Hz", "stamped/per.", "lost", "p50 µs", "p99 µs"
        );
        for p in &self.sweep {
            let cpu: Vec<String> = p
                .cpu
                .iter()
                .map(|c| format!("{} {:.1}", c.stage, c.percent))
                .collect();
            let _ = writeln!(
                out,
                "  {:<8} {:>7.0} {:>13} {:>6} {:>9} {:>9}  {}",
                p.side.name(),
                p.rate_hz,
                format!("{}/{}", p.expected, p.periods),
                p.lost,
                opt(p.e2e_us.map(|s| s.p50), 1),
                opt(p.e2e_us.map(|s| s.p99), 1),
                cpu.join(", ")
            );
        }
        let _ = writeln!(
            out,
            "\nrestart to first sample (kill -9; net = minus the supervisor's logged backoff), ms:"
        );
        let _ = writeln!(
            out,
            "  {:<13} {:>9} {:>8} {:>8} {:>11}",
            "stage", "to first", "backoff", "net", "first sent"
        );
        for r in &self.restarts {
            let _ = writeln!(
                out,
                "  {:<13} {:>9} {:>8} {:>8} {:>11}{}",
                r.stage,
                opt(r.to_first_sample_ms, 1),
                r.backoff_ms.map_or("-".into(), |b| b.to_string()),
                opt(r.net_ms, 1),
                opt(r.to_first_sent_ms, 1),
                r.note
                    .as_ref()
                    .map_or(String::new(), |n| format!("  ({n})"))
            );
        }
        if let Some(t) = &self.tracking {
            tracking_section(&mut out, t);
        }
        out
    }
}

fn tracking_section(out: &mut String, t: &TrackingRound) {
    let _ = writeln!(
        out,
        "\ntracking round (variable mode against dynreg-sim-rc8, profile {}, {:.0} s):",
        t.profile, t.seconds
    );
    let _ = write!(out, "{:<10}", "");
    for c in COLUMNS {
        let _ = write!(out, " {c:>9}");
    }
    let _ = writeln!(out, " {:>9}", "samples");
    latency_row(out, "e2e µs", t.e2e_us.as_ref());
    let _ = writeln!(
        out,
        "  {} above the period, lost {} of {}, held by the gate {}, superseded {}, {} commands held for stale input{}",
        t.over_period,
        t.lost,
        t.expected,
        t.held,
        t.superseded,
        t.stale_holds,
        t.host
            .as_ref()
            .map_or(String::new(), |h| h.to_text(t.over_period, t.stale_holds))
    );
    match &t.truth {
        Some(e) => {
            let _ = writeln!(
                out,
                "  drill tip against the truth: rms {:.3} mm, max {:.3} mm over {} points",
                e.rms_mm, e.max_mm, e.points
            );
        }
        None => {
            let _ = writeln!(out, "  drill tip against the truth: no truth recorded");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(p50: f64) -> Summary {
        Summary {
            samples: 5000,
            p50,
            p90: p50 * 2.0,
            p99: p50 * 4.0,
            p999: p50 * 8.0,
            max: p50 * 16.0,
        }
    }

    #[test]
    fn the_table_shows_both_sides_their_ratio_and_every_section() {
        let b = summary(50.0);
        let p = summary(100.0);
        let report = Report {
            label: "abc1234".into(),
            bin_dir: "/tmp/bin".into(),
            started_utc: "2026-12-15 17:30:00".into(),
            cores: 2,
            round_seconds: 10.0,
            rounds_per_side: 1,
            rounds: vec![Round {
                side: Side::Pipeline,
                index: 2,
                period_us: 2000,
                periods: 5000,
                e2e_us: Some(p),
                expected: 5000,
                lost: 3,
                held: 0,
                over_period: 2,
                stale_holds: 7,
                host: None,
            }],
            baseline_e2e_us: Some(b),
            pipeline_e2e_us: Some(p),
            ratio: Some(p.ratio_to(&b)),
            paired_ratios: vec![p.ratio_to(&b)],
            baseline_cpu: vec![],
            pipeline_cpu: vec![StageCpu {
                stage: "safety".into(),
                percent: 2.5,
                ticks: 25,
                seconds: 10.0,
                switches_per_sample: 1.02,
            }],
            baseline_syscalls: vec![],
            pipeline_syscalls: vec![StageSyscalls {
                stage: "safety".into(),
                seconds: 3.0,
                per_sample: None,
                error: Some("strace: attach: not permitted".into()),
            }],
            sweep: vec![],
            restarts: vec![Restart {
                stage: "safety".into(),
                to_first_sample_ms: Some(260.0),
                to_first_sent_ms: None,
                backoff_ms: Some(200),
                net_ms: Some(60.0),
                note: None,
            }],
            tracking: Some(TrackingRound {
                profile: "sinusoid".into(),
                seconds: 10.0,
                e2e_us: Some(p),
                over_period: 0,
                expected: 5000,
                lost: 0,
                held: 4,
                superseded: 12,
                stale_holds: 3,
                truth: Some(TruthError {
                    rms_mm: 0.038,
                    max_mm: 0.131,
                    points: 1250,
                }),
                host: None,
            }),
        };
        let text = report.to_text();
        let line = |start: &str| {
            text.lines()
                .find(|l| l.starts_with(start))
                .unwrap_or_else(|| panic!("no line {start:?} in\n{text}"))
                .to_owned()
        };
        assert!(line("baseline ").contains("50.0"));
        assert!(line("pipeline ").contains("1600.0"));
        assert_eq!(
            line("ratio").split_whitespace().skip(1).collect::<Vec<_>>(),
            ["2.00"; 5]
        );
        assert!(line("   2 pipeline").contains(
            "lost 3, stamped 5000/5000, 2 above the period, 7 commands held for stale input"
        ));
        assert!(
            text.contains("held by the gate 4, superseded 12, 3 commands held for stale input"),
            "{text}"
        );
        assert!(line("  drill tip").contains("rms 0.038 mm, max 0.131 mm over 1250 points"));
        assert!(line("pair 1").contains("2.00"));
        assert!(text.contains("safety 2.5"));
        assert!(text.contains("safety 1.02"), "{text}");
        assert!(text.contains("strace: attach: not permitted"));
        assert!(
            text.lines()
                .any(|l| l.starts_with("  safety") && l.contains("260.0") && l.contains(" 60.0")),
            "{text}"
        );
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["ratio"]["p99"], 2.0);
        assert_eq!(json["rounds"][0]["side"], "pipeline");
    }
}
