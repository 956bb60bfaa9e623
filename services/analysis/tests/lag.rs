//! The lag report on a synthetic recording whose timelines, losses, deadline misses and
//! jitter are known exactly.

use std::collections::BTreeMap;
use std::path::Path;

use approx::assert_relative_eq;
use dynreg_analysis::LagError;
use dynreg_analysis::lag::{LagOptions, LagReport, LagStats, analyze_file};
use dynreg_analysis::synthetic::{
    Reach, SyntheticSample, TYPICAL_HOPS_NS, jaw_position_mm, record_sample, uniform_run,
    with_flags,
};
use dynreg_analysis::tracking::{TrackedPoint, Tracking, e2e_lags_us};
use dynreg_messages::service::Topic;
use dynreg_messages::{Feedback, HeaderFlags, OutputStatus, ProcessKind, Source, StageStatus};
use dynreg_recording::read::{ReadError, Recording, Tail};
use dynreg_recording::replay::JointStream;
use dynreg_recording::writer::{ClockAnchor, McapWriter, McapWriterOptions, RecordCompression};

const SESSION_A: u64 = 0xA000_0000_0000_000A;
const SESSION_B: u64 = 0xB;
const T0_A: u64 = 10_000_000_000;
const T0_B: u64 = 13_000_000_000;
const PERIOD: u64 = 2_000_000;

fn options() -> McapWriterOptions {
    McapWriterOptions {
        clock: Some(ClockAnchor {
            monotonic_ns: T0_A,
            realtime_unix_ns: 1_700_000_000_000_000_000,
        }),
        arm: BTreeMap::from([(
            "T_D6_tool".to_string(),
            "[1,0,0,0, 0,1,0,0, 0,0,1,120]".to_string(),
        )]),
        compression: RecordCompression::None,
        ..McapWriterOptions::default()
    }
}

/// Session A: 1000 samples with known hops, losses at every stage, a deadline miss, a
/// controller reply, a jittered sample, a non-monotonic timeline and a synthetic repeat.
fn session_a() -> Vec<SyntheticSample> {
    let mut run = Vec::new();
    for seq in 1..=1000u64 {
        let mut hops = TYPICAL_HOPS_NS;
        hops[6] = 15_000 + (seq % 100) * 1_000;
        if seq == 500 {
            hops[6] = 3_000_000; // 3 ms in the output: a deadline miss
        }
        if seq == 501 {
            hops[7] = 400_000; // the controller answered after 400 µs
        }
        let mut t_sample = T0_A + (seq - 1) * PERIOD;
        if seq == 700 {
            t_sample += 50_000; // read 50 µs late
        }
        let mut s = SyntheticSample::new(seq, t_sample, hops);
        match seq {
            100 | 1000 => s.reach = Reach::Joints,
            200 => s.reach = Reach::Target,
            300 | 800 => s.reach = Reach::Command,
            600 => s.unrecorded = vec![Topic::Joints],
            650 => s.unrecorded = vec![Topic::Target, Topic::Command],
            _ => {}
        }
        run.push(s);
    }
    run
}

fn write_scenario(path: &Path, finish: bool) -> Option<McapWriter> {
    let mut rec = McapWriter::create(path, options()).unwrap();
    for s in session_a() {
        if s.seq == 400 {
            continue; // never published
        }
        record_sample(&mut rec, SESSION_A, Source::Sim, &s).unwrap();
        if s.seq == 800 {
            // Feedback whose output received the command before the gate sent it.
            let mut tl = s.full_timeline();
            tl.t_out_recv_ns = tl.t_gate_send_ns - 10_000;
            let mut f = Feedback {
                status: OutputStatus::Ok.code(),
                ..Feedback::default()
            };
            f.header.seq = 800;
            f.header.session = SESSION_A;
            f.header.source = Source::Sim.code();
            f.header.timeline = tl;
            rec.record(&f, tl.t_out_sent_ns + 1_000).unwrap();
        }
        if s.seq == 900 {
            // The gate repeats the hold: synthetic, skipped by the statistics.
            let mut again = with_flags(s.clone(), HeaderFlags::SYNTHETIC);
            again.hops_ns[6] = 5_000_000;
            again.unrecorded = vec![Topic::Joints, Topic::Target];
            record_sample(&mut rec, SESSION_A, Source::Sim, &again).unwrap();
        }
    }
    // Heartbeats: acquisition's running late-period count (3 at last) beside another
    // stage's, which has none of its own.
    let mut status = StageStatus::default();
    for beat in 1..=5 {
        status.beat = beat;
        status.stage = if beat % 2 == 0 {
            ProcessKind::Acquisition.code()
        } else {
            ProcessKind::Safety.code()
        };
        status.pid = 100;
        status.session = SESSION_A;
        // Acquisition says its period (2 ms); the gate's heartbeats have none.
        status.period_ns = if beat % 2 == 0 { PERIOD } else { 0 };
        status.late_periods = beat.min(3) + if beat % 2 == 0 { 0 } else { 40 };
        status.t_ns = T0_A + beat * 100_000_000;
        // The gate (odd beats) uses 10 ms of CPU per 100 ms, acquisition (even) 25 ms.
        status.cpu_ns = beat
            * if beat % 2 == 0 {
                25_000_000
            } else {
                10_000_000
            };
        rec.record(&status, T0_A + beat * 100_000_000).unwrap();
    }
    for mut s in uniform_run(1, 50, T0_B, PERIOD, TYPICAL_HOPS_NS) {
        if s.seq == 50 {
            s.reach = Reach::Joints; // still in flight when the recording ends
        }
        record_sample(&mut rec, SESSION_B, Source::Replay, &s).unwrap();
    }
    let mut status_b = StageStatus {
        stage: ProcessKind::Acquisition.code(),
        pid: 200,
        session: SESSION_B,
        late_periods: 2,
        period_ns: PERIOD,
        ..StageStatus::default()
    };
    rec.record(&status_b, T0_B + 50_000_000).unwrap();
    status_b.late_periods = 1; // never lower in practice: the largest counts
    rec.record(&status_b, T0_B + 60_000_000).unwrap();
    rec.add_overflow(Topic::Target, 4);
    rec.maybe_flush(T0_B).unwrap();
    rec.flush().unwrap();
    if finish {
        rec.finish().unwrap();
        None
    } else {
        Some(rec)
    }
}

/// The exact e2e lags of the scenario (µs).
fn expected_e2e_us() -> Vec<f64> {
    let mut v: Vec<f64> = session_a()
        .iter()
        .filter(|s| s.reach == Reach::Feedback || s.seq == 800)
        .filter(|s| s.seq != 400)
        .map(|s| s.e2e_ns() as f64 / 1000.0)
        .collect();
    v.extend(std::iter::repeat_n(190.0, 49));
    v.sort_by(f64::total_cmp);
    v
}

fn exact_quantile(sorted: &[f64], q: f64) -> f64 {
    let rank = ((q * sorted.len() as f64).ceil() as usize).max(1);
    sorted[rank - 1]
}

fn check_stats(st: &LagStats, sorted: &[f64]) {
    assert_eq!(st.count, sorted.len() as u64);
    assert_eq!(st.min, Some(sorted[0]));
    assert_eq!(st.max, Some(sorted[sorted.len() - 1]));
    let mean = sorted.iter().sum::<f64>() / sorted.len() as f64;
    assert_relative_eq!(st.mean.unwrap(), mean, max_relative = 1e-9);
    for (got, q) in [
        (st.p50, 0.5),
        (st.p90, 0.9),
        (st.p99, 0.99),
        (st.p999, 0.999),
    ] {
        // 3 significant digits: within 0.1 % of the exact order statistic.
        assert_relative_eq!(got.unwrap(), exact_quantile(sorted, q), max_relative = 1e-3);
    }
}

fn report(path: &Path) -> LagReport {
    analyze_file(path, LagOptions::default()).unwrap()
}

#[test]
fn known_timelines_give_known_percentiles() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("known.mcap");
    write_scenario(&path, true);
    let r = report(&path);
    assert!(!r.truncated);
    let expected = expected_e2e_us();
    assert_eq!(expected.len(), 995 + 49);
    check_stats(&r.e2e_us, &expected);
    assert_eq!(r.e2e_us.max, Some(3_175.0));

    // Hops with one constant value are exact at every percentile within 0.1 %.
    let h = &r.hops_us;
    assert_eq!(h.acq.count, 998 + 50);
    for (st, us) in [
        (&h.acq, 20.0),
        (&h.acq_to_reg, 30.0),
        (&h.reg, 40.0),
        (&h.gate, 25.0),
    ] {
        assert_eq!((st.min, st.max), (Some(us), Some(us)));
        assert_relative_eq!(st.p999.unwrap(), us, max_relative = 1e-3);
    }
    // The non-monotonic feedback of seq 800 has no gate→out hop.
    assert_eq!(h.gate_to_out.count, 995 + 49 - 1);
    assert_eq!(h.ack.count, 1);
    assert_eq!(h.ack.max, Some(400.0));
    assert_eq!(h.out.max, Some(3_000.0));
    assert!(h.out.p50.unwrap() < 100.0);
}

#[test]
fn losses_misses_jitter_sessions_and_monotonicity() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("losses.mcap");
    write_scenario(&path, true);
    let r = report(&path);

    let l = &r.lost;
    assert_eq!(l.acquisition, 1, "seq 400 was never published");
    assert_eq!(
        l.registration, 2,
        "seqs 100 and 1000 (the last before the swap) stopped after acquisition"
    );
    assert_eq!(l.gate, 1, "seq 200 stopped at the gate");
    assert_eq!(l.output, 1, "seq 300 got no feedback");
    assert_eq!(
        l.not_recorded.joints, 1,
        "seq 600 was not recorded on joints"
    );
    assert_eq!(
        (l.not_recorded.target, l.not_recorded.command),
        (1, 1),
        "seq 650"
    );
    assert_eq!(
        l.at_edges, 1,
        "session B's seq 50 was still in flight at the end"
    );
    let rg = r.recorder.as_ref().unwrap();
    assert_eq!(
        l.recorder_seq_gaps,
        Some(rg.lost.joints + rg.lost.target + rg.lost.command + rg.lost.feedback)
    );
    assert!(rg.complete);
    assert_eq!(rg.overflow.target, 4);
    assert_eq!(
        rg.lost.joints, 2,
        "the recorder saw 400 and 600 missing on joints"
    );

    assert_eq!(r.deadline_misses, 1, "seq 500");

    let j = &r.jitter_us;
    assert_eq!(j.intervals, 999 - 4 + 49);
    assert_eq!(j.mean_period_us, Some(2_000.0));
    assert_eq!(j.p50, Some(0.0));
    assert_eq!(j.p99, Some(0.0));
    assert_eq!(j.max, Some(50.0));
    assert_eq!(j.nominal_period_us, 2_000.0);
    // acquisition's last count per process (3 in A, 2 in B); the gate's beats are not counted
    assert_eq!(j.skipped_periods, 3 + 2);

    // CPU shares from the heartbeats' CPU clock; session B's acquisition reported none.
    let cpu: Vec<_> = r
        .cpu
        .iter()
        .map(|p| (p.stage.as_str(), p.pid, p.heartbeats))
        .collect();
    assert_eq!(cpu, [("acquisition", 100, 2), ("safety", 100, 3)]);
    let acq = &r.cpu[0];
    assert_relative_eq!(acq.share_pct.unwrap(), 25.0, epsilon = 1e-9);
    assert_relative_eq!(acq.cpu_ms, 50.0, epsilon = 1e-9);
    assert_relative_eq!(acq.over_s, 0.2, epsilon = 1e-9);
    assert_relative_eq!(r.cpu[1].share_pct.unwrap(), 10.0, epsilon = 1e-9);

    assert_eq!(r.sessions.len(), 2);
    let (a, b) = (&r.sessions[0], &r.sessions[1]);
    assert_eq!(
        (a.session, a.source.as_str(), a.samples),
        (SESSION_A, "sim", 998)
    );
    assert_eq!((a.first_seq, a.last_seq), (1, 1000));
    assert_eq!(a.session_hex, "0xa00000000000000a");
    assert_eq!(
        (b.session, b.source.as_str(), b.samples),
        (SESSION_B, "replay", 50)
    );

    let c = &r.samples;
    assert_eq!(
        (c.joints, c.target, c.command, c.feedback),
        (1048, 1045, 1045, 1045)
    );
    assert_eq!(
        (c.synthetic_command, c.synthetic_feedback, c.status),
        (1, 1, 7)
    );
    assert_eq!(r.non_monotonic, 1);
    assert_eq!(r.non_monotonic_by_channel.feedback, 1);
    assert!(r.notes.is_empty(), "{:?}", r.notes);
}

#[test]
fn the_period_option_moves_the_deadline_and_the_jitter_reference() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("period.mcap");
    write_scenario(&path, true);
    let r = analyze_file(
        &path,
        LagOptions {
            period_ns: Some(250_000),
            ..LagOptions::default()
        },
    )
    .unwrap();
    // Above 250 µs: seqs whose out hop exceeds 75 µs (seq % 100 > 60) in A, and seq 500.
    let expected = expected_e2e_us().iter().filter(|&&v| v > 250.0).count() as u64;
    assert_eq!(r.deadline_misses, expected);
    assert!(expected > 300);
    assert_relative_eq!(r.jitter_us.p50.unwrap(), 1_750.0, max_relative = 1e-3);
    // The recording's own period (2 ms) is far from the one asked for: the report says so.
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("(2000 µs) is not the nominal 250 µs")
                && n.contains("--period-us 2000")),
        "{:?}",
        r.notes
    );
    assert!(
        analyze_file(
            &path,
            LagOptions {
                period_ns: Some(0),
                ..LagOptions::default()
            }
        )
        .is_err()
    );
}

#[test]
fn a_cut_off_recording_is_reported_up_to_its_last_flush() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("live.mcap");
    let rec = write_scenario(&path, false).unwrap();
    let copy = d.path().join("killed.mcap");
    std::fs::copy(&path, &copy).unwrap();
    let r = report(&copy);
    assert!(r.truncated);
    assert!(r.truncated_reason.is_some());
    assert_eq!(r.e2e_us.count, 995 + 49);
    // Only a flush snapshot of the recorder's gaps survives.
    assert!(!r.recorder.as_ref().unwrap().complete);
    assert!(
        r.notes.iter().any(|n| n.contains("cut off")),
        "{:?}",
        r.notes
    );
    drop(rec);
}

#[test]
fn unreadable_inputs_are_clear_errors() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("nope.mcap");
    let e = analyze_file(&missing, LagOptions::default()).unwrap_err();
    assert!(
        matches!(e, LagError::Read(ReadError::NotFound { .. })),
        "{e}"
    );
    assert!(e.to_string().contains("no such file"), "{e}");

    let text = d.path().join("notes.txt");
    std::fs::write(&text, "this is not a recording\n").unwrap();
    let e = analyze_file(&text, LagOptions::default()).unwrap_err();
    assert!(e.to_string().contains("not an MCAP file"), "{e}");
    let tiny = d.path().join("tiny.mcap");
    std::fs::write(&tiny, [0x89u8, b'M']).unwrap();
    assert!(matches!(
        analyze_file(&tiny, LagOptions::default()),
        Err(LagError::Read(ReadError::NotMcap { .. }))
    ));

    let empty = d.path().join("empty.mcap");
    McapWriter::create(&empty, options())
        .unwrap()
        .finish()
        .unwrap();
    let e = analyze_file(&empty, LagOptions::default()).unwrap_err();
    assert!(matches!(e, LagError::NoSamples { .. }), "{e}");

    let only_status = d.path().join("status.mcap");
    let mut rec = McapWriter::create(&only_status, options()).unwrap();
    rec.record(&StageStatus::default(), 1).unwrap();
    rec.finish().unwrap();
    let e = analyze_file(&only_status, LagOptions::default()).unwrap_err();
    assert!(e.to_string().contains("no samples"), "{e}");

    // A folder stands for its segments (recording.mcap, ...): this one has none.
    let e = analyze_file(d.path(), LagOptions::default()).unwrap_err();
    assert!(
        matches!(e, LagError::Read(ReadError::NoSegments { .. })),
        "{e}"
    );
}

#[test]
fn missing_channels_are_noted() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("joints-only.mcap");
    let mut rec = McapWriter::create(&path, options()).unwrap();
    for mut s in uniform_run(1, 200, T0_A, PERIOD, TYPICAL_HOPS_NS) {
        s.reach = Reach::Joints;
        record_sample(&mut rec, SESSION_A, Source::Sim, &s).unwrap();
    }
    rec.finish().unwrap();
    let r = report(&path);
    assert_eq!(r.e2e_us.count, 0);
    assert_eq!(r.e2e_us.p50, None);
    assert_eq!(r.jitter_us.intervals, 199);
    assert!(
        r.notes
            .iter()
            .any(|n| n.contains("target channel is empty")),
        "{:?}",
        r.notes
    );
    // 200 samples over 0.4 s: those within 100 ms of either end are in flight, the rest lost
    // at registration.
    assert_eq!(r.lost.registration + r.lost.at_edges, 200);
    assert!(r.lost.registration > 90);
    let json = serde_json::to_value(&r).unwrap();
    assert!(json["e2e_us"]["p50"].is_null());
}

#[test]
fn replay_stream_yields_the_recorded_joints_in_order() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("replay.mcap");
    write_scenario(&path, true);
    let mut stream = JointStream::open(&path).unwrap();
    let mut samples = Vec::new();
    while let Some(s) = stream.next_stamped().unwrap() {
        samples.push(s);
    }
    assert_eq!(stream.tail(), &Tail::Complete);
    assert_eq!(samples.len(), 1048);
    assert_eq!(stream.yielded(), 1048);
    let first = &samples[0].payload;
    assert_eq!((first.header.seq, first.header.session), (1, SESSION_A));
    assert_eq!(first.header.timeline.t_sample_ns, T0_A);
    assert_eq!(first.n_joints, 6);
    // Recorded order: session A by seq (400 and 600 absent), then session B.
    let a: Vec<u64> = samples[..998]
        .iter()
        .map(|s| s.payload.header.seq)
        .collect();
    assert!(a.windows(2).all(|w| w[0] < w[1]));
    assert!(!a.contains(&400) && !a.contains(&600));
    assert_eq!(samples[998].payload.header.session, SESSION_B);
    assert_eq!(samples[998].payload.header.timeline.t_sample_ns, T0_B);
    let t: Vec<u64> = samples
        .iter()
        .map(|s| s.payload.header.timeline.t_sample_ns)
        .collect();
    assert!(t.windows(2).all(|w| w[0] < w[1]), "t_sample_ns increases");

    // As an iterator, and on a cut-off copy.
    assert_eq!(JointStream::open(&path).unwrap().count(), 1048);
    let live = d.path().join("live.mcap");
    let rec = write_scenario(&live, false).unwrap();
    let copy = d.path().join("copy.mcap");
    std::fs::copy(&live, &copy).unwrap();
    let mut s = JointStream::open(&copy).unwrap();
    assert_eq!(s.by_ref().filter(|r| r.is_ok()).count(), 1048);
    assert!(matches!(s.tail(), Tail::Truncated(_)));
    drop(rec);
    assert!(JointStream::open(&d.path().join("missing.mcap")).is_err());
}

#[test]
fn tracking_series_follow_the_drill_tip() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("track.mcap");
    write_scenario(&path, true);
    let rec = Recording::read(&path).unwrap();
    let (tr, warning) = Tracking::from_recording(&rec);
    assert!(warning.is_none());
    assert_eq!(
        tr.point,
        TrackedPoint::ToolTip {
            t_D6_tool_mm: [0.0, 0.0, 120.0]
        }
    );
    // The flange points down (z axis flipped): the tip is 120 mm below it.
    let (t, p) = tr.target[0];
    assert_eq!(t, 0.0);
    let jaw = jaw_position_mm(T0_A as f64 / 1e9);
    assert_relative_eq!(p[0], jaw[0], epsilon = 1e-9);
    assert_relative_eq!(p[2], jaw[2] - 120.0, epsilon = 1e-9);
    // Registered targets only (997 in A minus one unrecorded, 49 in B).
    assert_eq!(tr.target.len(), 996 + 49);
    // Motion-allowed commands: 995 in A plus the synthetic repeat, 49 in B.
    assert_eq!(tr.commanded.len(), 995 + 1 + 49);
    // Feedback with a pose: 994 in A (seq 800's hand-made one has none) plus the synthetic
    // repeat, 49 in B.
    assert_eq!(tr.actual.len(), 994 + 1 + 49);
    let lags = e2e_lags_us(&rec);
    assert_eq!(lags.len(), 995 + 49);
    // The robot lags the jaw: its actual tip at time t is where the target was earlier.
    assert!(tr.actual.iter().all(|(t, _)| *t > 0.0));
}

#[test]
fn tracking_error_is_the_distance_to_the_target_at_the_same_time() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("error.mcap");
    write_scenario(&path, true);
    let rec = Recording::read(&path).unwrap();
    let (tr, _) = Tracking::from_recording(&rec);
    let error = tr.error_mm(0.05);
    assert!(error.len() > 1000);
    // The synthetic robot is ROBOT_LAG_S behind the jaw, and reports at t_out_sent.
    let mut expected = std::collections::HashMap::new();
    for f in rec.feedback.iter().filter(|f| f.payload.pose_valid != 0) {
        let t_fb = f.payload.t_feedback_ns;
        let t_s = f.payload.header.timeline.t_sample_ns as f64 / 1e9;
        let want = jaw_position_mm(t_fb as f64 / 1e9);
        let got = jaw_position_mm(t_s - dynreg_analysis::synthetic::ROBOT_LAG_S);
        let dist = (0..3)
            .map(|k| (want[k] - got[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        expected.insert(((t_fb as f64 - T0_A as f64) / 1e9).to_bits(), dist);
    }
    let mut compared = 0;
    for (t, e) in &error {
        if let Some(want) = expected.get(&t.to_bits()) {
            // Linear interpolation of a 2 ms-sampled smooth motion: micrometre accurate.
            assert_relative_eq!(*e, *want, epsilon = 1e-3);
            compared += 1;
        }
    }
    assert!(compared > 1000, "{compared}");
    // Across the 1 s swap gap between the sessions nothing is interpolated.
    assert!(error.iter().all(|(t, _)| !(2.0..3.0).contains(t)));
}

#[test]
fn extreme_values_are_counted_not_panicked_on() {
    use dynreg_analysis::lag::LagAnalyzer;
    use dynreg_messages::{Header, JointSample, Timeline};
    use dynreg_recording::read::{Entry, Stamped};
    let mut a = LagAnalyzer::new(LagOptions::default()).unwrap();
    for (seq, t) in [
        (0, 0),
        (u64::MAX, u64::MAX),
        (u64::MAX - 1, 5),
        (1, u64::MAX),
    ] {
        let j = JointSample {
            header: Header {
                seq,
                session: 1,
                source: 99, // not a known source code
                flags: 0,
                timeline: Timeline {
                    t_sample_ns: t,
                    t_acq_send_ns: 3,
                    ..Timeline::default()
                },
            },
            ..JointSample::default()
        };
        a.push(&Entry::Joints(Stamped {
            log_time_ns: t,
            publish_time_ns: 0,
            payload: j,
        }));
        let mut f = Feedback {
            header: j.header,
            ..Feedback::default()
        };
        f.header.timeline.t_out_sent_ns = 1;
        a.push(&Entry::Feedback(Stamped {
            log_time_ns: u64::MAX,
            publish_time_ns: 0,
            payload: f,
        }));
    }
    let r = a.finish("x", &Tail::Complete);
    assert_eq!(r.sessions[0].source, "unknown");
    assert_eq!(r.samples.joints, 4);
    assert!(r.non_monotonic >= 2);
    assert!(r.lost.acquisition > 0);
    assert!(serde_json::to_string(&r).is_ok());
}
