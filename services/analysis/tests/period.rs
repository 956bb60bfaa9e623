//! The lag report measures deadlines and jitter from the period the acquisition recorded
//! (its heartbeats' `period_ns`), not from an assumed 2 ms; a recording that does not say
//! falls back with a note.

use std::path::Path;

use dynreg_analysis::lag::{ASSUMED_PERIOD_NS, LagOptions, LagReport, PeriodSource, analyze_file};
use dynreg_analysis::synthetic::{TYPICAL_HOPS_NS, record_sample, uniform_run};
use dynreg_messages::{ProcessKind, Source, StageStatus};
use dynreg_recording::writer::{McapWriter, McapWriterOptions, RecordCompression};

const KHZ_SESSION: u64 = 0x1000;
const OTHER_SESSION: u64 = 0x2000;
const T0: u64 = 50_000_000_000;
const MS: u64 = 1_000_000;

/// 1000 samples at 1 kHz: every tenth takes 1.5 ms end to end (late at 1 kHz, in time at
/// 500 Hz), every hundredth 2.5 ms (late either way). `heartbeat_period_ns`: what the
/// acquisition's heartbeats say (0: recorded before they said it), sent after the first
/// 100 samples, so that lags seen before it wait for it.
fn write_khz(rec: &mut McapWriter, heartbeat_period_ns: u64) {
    for (i, mut s) in uniform_run(1, 1000, T0, MS, TYPICAL_HOPS_NS)
        .into_iter()
        .enumerate()
    {
        if s.seq % 100 == 0 {
            s.hops_ns[6] += 2_500_000 - 190_000;
        } else if s.seq % 10 == 0 {
            s.hops_ns[6] += 1_500_000 - 190_000;
        }
        record_sample(rec, KHZ_SESSION, Source::Sim, &s).unwrap();
        if i == 100 {
            let beat = StageStatus {
                stage: ProcessKind::Acquisition.code(),
                pid: 77,
                beat: 1,
                session: KHZ_SESSION,
                t_ns: s.t_sample_ns,
                period_ns: heartbeat_period_ns,
                ..StageStatus::default()
            };
            rec.record(&beat, s.t_sample_ns + 1_000).unwrap();
        }
    }
}

fn recorder(path: &Path) -> McapWriter {
    McapWriter::create(
        path,
        McapWriterOptions {
            compression: RecordCompression::None,
            ..McapWriterOptions::default()
        },
    )
    .unwrap()
}

fn analyze(path: &Path, period_ns: Option<u64>) -> LagReport {
    analyze_file(
        path,
        LagOptions {
            period_ns,
            ..LagOptions::default()
        },
    )
    .unwrap()
}

#[test]
fn a_1khz_recording_is_measured_against_its_own_period() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("khz.mcap");
    let mut rec = recorder(&path);
    write_khz(&mut rec, MS);
    rec.finish().unwrap();
    let r = analyze(&path, None);
    assert_eq!(r.period_source, PeriodSource::Recording);
    assert_eq!(r.period_us, 1000.0);
    assert_eq!(r.sessions[0].period_us, Some(1000.0));
    // 100 lags above 1 ms (every tenth, the hundredths among them), the ones before the
    // heartbeat included.
    assert_eq!(r.deadline_misses, 100);
    assert_eq!(r.jitter_us.nominal_period_us, 1000.0);
    assert_eq!(r.jitter_us.max, Some(0.0), "exactly 1 ms apart");
    assert!(r.notes.is_empty(), "{:?}", r.notes);
    let text = r.to_text();
    assert!(
        text.contains("above the 1000 µs period (recorded by the acquisition)"),
        "{text}"
    );
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["period_source"], "recording");
    assert_eq!(json["sessions"][0]["period_us"], 1000.0);
    // The option still overrides what the recording says.
    let r = analyze(&path, Some(2 * MS));
    assert_eq!(r.period_source, PeriodSource::Option);
    assert_eq!(r.period_us, 2000.0);
    assert_eq!(r.deadline_misses, 10);
}

#[test]
fn a_recording_without_the_period_falls_back_with_a_note() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("old.mcap");
    let mut rec = recorder(&path);
    write_khz(&mut rec, 0);
    rec.finish().unwrap();
    let r = analyze(&path, None);
    assert_eq!(r.period_source, PeriodSource::Assumed);
    assert_eq!(ASSUMED_PERIOD_NS, 2 * MS);
    assert_eq!(r.period_us, 2000.0);
    assert_eq!(r.sessions[0].period_us, None);
    assert_eq!(r.deadline_misses, 10, "only the 2.5 ms lags");
    assert_eq!(r.jitter_us.p50, Some(1000.0));
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("does not say the acquisition's period")
                && n.contains("assumed 2000 µs")),
        "{:?}",
        r.notes
    );
    // The mean period (1 ms) is far from the assumed one: that is noted too.
    assert!(
        r.notes.iter().any(|n| n.contains("--period-us 1000")),
        "{:?}",
        r.notes
    );
    assert!(
        r.to_text()
            .contains("(assumed: the recording does not say)")
    );
}

#[test]
fn each_session_is_measured_against_its_own_period() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("two.mcap");
    let mut rec = recorder(&path);
    write_khz(&mut rec, MS);
    // A second session, 500 Hz, whose heartbeats say nothing: 1.5 ms lags are in time.
    for mut s in uniform_run(1, 200, T0 + 2_000 * MS, 2 * MS, TYPICAL_HOPS_NS) {
        if s.seq % 10 == 0 {
            s.hops_ns[6] += 1_500_000 - 190_000;
        }
        record_sample(&mut rec, OTHER_SESSION, Source::Sim, &s).unwrap();
    }
    rec.finish().unwrap();
    let r = analyze(&path, None);
    assert_eq!(r.period_source, PeriodSource::Partly);
    assert_eq!(r.period_us, 1000.0, "the first session's");
    assert_eq!(r.deadline_misses, 100, "none from the 500 Hz session");
    assert_eq!(r.sessions[1].period_us, None);
    assert!(
        r.notes.iter().any(|n| n.contains("1 of 2 sessions")),
        "{:?}",
        r.notes
    );
    // Each session's intervals are exact against its own period.
    assert_eq!(r.jitter_us.max, Some(0.0));
}

#[test]
fn the_late_samples_are_listed_one_by_one_with_the_hop_that_held_them() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("khz.mcap");
    let mut rec = recorder(&path);
    write_khz(&mut rec, MS);
    rec.finish().unwrap();
    let listed = |period_ns: Option<u64>, late: usize| {
        analyze_file(
            &path,
            LagOptions {
                period_ns,
                late,
                ..LagOptions::default()
            },
        )
        .unwrap()
    };
    // At the recorded 1 kHz: the first five late ones came before the heartbeat that said
    // the period, and are listed all the same, earliest first.
    let r = listed(None, 5);
    assert_eq!(r.deadline_misses, 100, "listing changes no count");
    let seqs: Vec<u64> = r.late.iter().map(|l| l.seq).collect();
    assert_eq!(seqs, vec![10, 20, 30, 40, 50]);
    for l in &r.late {
        assert_eq!(l.session, KHZ_SESSION);
        assert_eq!(l.slowest, "out", "the output's hop was made long");
        let sum: f64 = l.hops_us.values().iter().map(|h| h.unwrap()).sum();
        assert!((sum - l.e2e_us).abs() < 1e-6, "{sum} against {}", l.e2e_us);
        assert!(l.e2e_us > 1000.0);
    }
    assert_eq!(r.late[0].t_sample_ns, T0 + 9 * MS);
    let text = r.to_text();
    assert!(text.contains("late       the first 5 of them"), "{text}");
    assert!(text.contains("seq      10 at"), "{text}");
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["late"][0]["seq"], 10);
    assert_eq!(json["late"][0]["slowest"], "out");
    // At 2 ms only the 2.5 ms lags are late; unasked, none is listed.
    let r = listed(Some(2 * MS), 3);
    let seqs: Vec<u64> = r.late.iter().map(|l| l.seq).collect();
    assert_eq!(seqs, vec![100, 200, 300]);
    assert!(listed(None, 0).late.is_empty());
    assert!(!listed(None, 0).to_text().contains("late       "));
}
