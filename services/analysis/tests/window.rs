//! The lag report per time window on a synthetic recording whose losses and lags per
//! window are known exactly.

use std::path::Path;

use dynreg_analysis::lag::{LagOptions, LagReport, analyze_file};
use dynreg_analysis::synthetic::{Reach, SyntheticSample, TYPICAL_HOPS_NS, record_sample};
use dynreg_messages::Source;
use dynreg_messages::service::Topic;
use dynreg_recording::writer::{McapWriter, McapWriterOptions, RecordCompression};

const SESSION: u64 = 0x50A4;
const T0: u64 = 20_000_000_000;
const PERIOD: u64 = 2_000_000;
const SECOND: u64 = 1_000_000_000;

/// 500 samples a second for 4 s of acquisition clock, then a 2.5 s stall (no sample, no seq
/// skipped), then 1 s more:
/// - s 0-1: healthy, 190 µs end to end;
/// - s 1-2: 7 samples stop at the gate, 5 never published, 3 not recorded on feedback;
/// - s 2-3: the output hop takes 1 ms more (1190 µs), one sample 5 ms;
/// - s 3-4: healthy;
/// - s 4-6: nothing (the stall): two empty windows;
/// - s 6.5-7.5: healthy, the last sample still in flight at the end.
fn samples() -> Vec<SyntheticSample> {
    let mut out = Vec::new();
    let mut t = T0;
    for seq in 1..=2500u64 {
        if seq == 2001 {
            t += 2_500_000_000;
        }
        let mut hops = TYPICAL_HOPS_NS;
        let second = (t - T0) / SECOND;
        if second == 2 {
            hops[6] += 1_000_000;
        }
        if seq == 1200 {
            hops[6] = 5_000_000;
        }
        let mut s = SyntheticSample::new(seq, t, hops);
        match seq {
            600..=606 => s.reach = Reach::Target,
            700 | 702 => s.unrecorded = vec![Topic::Feedback],
            701 => s.unrecorded = vec![Topic::Feedback, Topic::Command],
            2500 => s.reach = Reach::Joints,
            _ => {}
        }
        out.push(s);
        t += PERIOD;
    }
    out
}

fn write(path: &Path) {
    let mut rec = McapWriter::create(
        path,
        McapWriterOptions {
            compression: RecordCompression::None,
            ..McapWriterOptions::default()
        },
    )
    .unwrap();
    for s in samples() {
        if (800..805).contains(&s.seq) {
            continue; // never published
        }
        record_sample(&mut rec, SESSION, Source::Sim, &s).unwrap();
    }
    rec.finish().unwrap();
}

fn report(path: &Path, window_s: u64) -> LagReport {
    analyze_file(
        path,
        LagOptions {
            window_ns: Some(window_s * SECOND),
            ..LagOptions::default()
        },
    )
    .unwrap()
}

#[test]
fn each_window_counts_its_own_losses_and_lags() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("soak.mcap");
    write(&path);
    let r = report(&path, 1);
    let w = r.windows.as_ref().expect("windows asked for");
    assert_eq!(w.window_s, 1.0);
    assert_eq!(w.origin_ns, T0);
    // s 0..7.5: eight windows, the stall's two empty.
    assert_eq!(w.rows.len(), 8, "{}", w.to_text());
    let samples: Vec<u64> = w.rows.iter().map(|r| r.samples).collect();
    assert_eq!(samples, [500, 500, 500, 500, 0, 0, 250, 250]);
    let lost: Vec<u64> = w.rows.iter().map(|r| r.lost).collect();
    assert_eq!(lost, [0, 7 + 3, 0, 0, 0, 0, 0, 0]);
    let unseen: Vec<u64> = w.rows.iter().map(|r| r.unseen).collect();
    assert_eq!(unseen, [0, 5, 0, 0, 0, 0, 0, 0]);
    let loss: Vec<u64> = w.rows.iter().map(|r| r.loss).collect();
    assert_eq!(loss, [0, 15, 0, 0, 0, 0, 0, 0]);
    // The first samples and the last one are near the recording's edges, not lost.
    assert_eq!(w.rows[0].at_edges, 0, "all of window 0 got through");
    assert_eq!(w.rows[7].at_edges, 1);
    for row in &w.rows {
        assert_eq!(
            row.samples,
            row.through + row.lost + row.unseen + row.at_edges
        );
    }
    // Lags: 190 µs where healthy, 1190 µs in s 2-3 with its 5 ms outlier.
    let e = &w.rows[0].e2e_us;
    assert_eq!(e.count, 500);
    assert_eq!((e.p50, e.max), (Some(190.0), Some(190.0)));
    assert_eq!(w.rows[1].e2e_us.count, 500 - 7 - 3 - 5);
    let e = &w.rows[2].e2e_us;
    assert_eq!(e.count, 500);
    assert!((e.p50.unwrap() - 1190.0).abs() <= 1.2, "{e:?}");
    assert!((e.p99.unwrap() - 1190.0).abs() <= 1.2, "{e:?}");
    assert_eq!(e.max, Some(5_175.0));
    assert_eq!(w.rows[4].e2e_us.count, 0);
    assert_eq!(w.rows[4].e2e_us.p50, None);
    assert_eq!(w.rows[7].e2e_us.count, 249);
    assert!(
        w.rows.iter().all(|r| r.held == 0),
        "every sample through was sent"
    );
    // The windows add up to the whole report.
    let sum = |f: fn(&dynreg_analysis::window::WindowRow) -> u64| w.rows.iter().map(f).sum::<u64>();
    assert_eq!(sum(|r| r.e2e_us.count), r.e2e_us.count);
    assert_eq!(
        sum(|r| r.lost),
        r.lost.registration + r.lost.gate + r.lost.output
    );
    assert_eq!(sum(|r| r.unseen), r.lost.acquisition);
    assert_eq!(sum(|r| r.at_edges), 1);
    // The text has one row per window and the JSON carries them.
    let text = r.to_text();
    assert!(text.contains("per 1 s window"), "{text}");
    assert_eq!(w.to_text().lines().count(), 1 + 8);
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["windows"]["rows"][1]["loss"], 15);
    assert_eq!(json["windows"]["rows"].as_array().unwrap().len(), 8);
}

#[test]
fn wider_windows_sum_the_narrow_ones_and_no_window_means_none() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("soak.mcap");
    write(&path);
    let r = report(&path, 5);
    let w = r.windows.as_ref().unwrap();
    let samples: Vec<u64> = w.rows.iter().map(|r| r.samples).collect();
    assert_eq!(samples, [2000, 500]);
    assert_eq!(w.rows[0].loss, 15);
    assert_eq!(w.rows[0].e2e_us.count, 2000 - 15);
    let plain = analyze_file(&path, LagOptions::default()).unwrap();
    assert_eq!(plain.windows, None);
    assert!(!plain.to_text().contains("window"));
    assert_eq!(
        serde_json::to_value(&plain).unwrap()["windows"],
        serde_json::Value::Null
    );
    assert!(
        analyze_file(
            &path,
            LagOptions {
                window_ns: Some(0),
                ..LagOptions::default()
            }
        )
        .is_err()
    );
}

/// A second of samples where the output sent only some: 40 were superseded (a newer command
/// went out while the controller's call was out) and 25 were answered without a send (the
/// gate held). The window tells the two apart: only the second is a hold.
#[test]
fn superseded_samples_are_not_counted_as_held() {
    use dynreg_messages::HeaderFlags;
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("superseded.mcap");
    let mut rec = McapWriter::create(
        &path,
        McapWriterOptions {
            compression: RecordCompression::None,
            ..McapWriterOptions::default()
        },
    )
    .unwrap();
    for seq in 1..=500u64 {
        let mut s = SyntheticSample::new(seq, T0 + (seq - 1) * PERIOD, TYPICAL_HOPS_NS);
        match seq {
            100..=139 => {
                s.unsent = true;
                s.downstream_flags = HeaderFlags::SUPERSEDED.bits();
            }
            300..=324 => s.unsent = true,
            _ => {}
        }
        record_sample(&mut rec, SESSION, Source::Sim, &s).unwrap();
    }
    rec.finish().unwrap();
    let r = report(&path, 1);
    let w = r.windows.as_ref().unwrap();
    let row = &w.rows[0];
    assert_eq!(row.through, 500, "{}", w.to_text());
    assert_eq!(row.superseded, 40, "{}", w.to_text());
    assert_eq!(row.held, 25, "{}", w.to_text());
    assert_eq!(row.e2e_us.count, 500 - 40 - 25);
    assert!(w.to_text().contains("superseded"));
}
