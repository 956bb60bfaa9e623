//! The writer through the readers: round trip of every payload type, MCAP-level fields,
//! gap accounting, flushing, and a killed recorder's file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use dynreg_messages::service::{Instance, Topic};
use dynreg_messages::{
    Command, Feedback, GateState, Header, HeaderFlags, JointSample, OutputStatus, Source,
    StageStatus, Target, Text, Timeline,
};
use dynreg_recording::read::{Recording, Tail};
use dynreg_recording::writer::{
    ClockAnchor, GAPS_METADATA, GapReport, McapWriter, McapWriterOptions, RecordCompression,
    RecordError,
};

fn options() -> McapWriterOptions {
    McapWriterOptions {
        clock: Some(ClockAnchor {
            monotonic_ns: 1_000,
            realtime_unix_ns: 1_709_210_096_789_000_000,
        }),
        ..McapWriterOptions::default()
    }
}

fn header(seq: u64, session: u64, base: u64) -> Header {
    Header {
        seq,
        session,
        source: Source::Sim.code(),
        flags: 0,
        timeline: Timeline {
            t_sample_ns: base,
            t_acq_send_ns: base + 10,
            t_reg_recv_ns: base + 20,
            t_reg_send_ns: base + 30,
            t_gate_recv_ns: base + 40,
            t_gate_send_ns: base + 50,
            t_out_recv_ns: base + 60,
            t_out_sent_ns: base + 70,
            t_out_ack_ns: base + 80,
        },
    }
}

fn payloads(seq: u64) -> (JointSample, Target, Command, Feedback, StageStatus) {
    let base = 1_000_000 * seq;
    let mut j = JointSample {
        header: header(seq, 0xDEAD_BEEF_0000_0001, base),
        n_joints: 6,
        buttons: 3,
        quality: 1,
        ..JointSample::default()
    };
    for i in 0..8 {
        j.q_rad[i] = 0.125 * i as f64 - 0.3;
        j.counts[i] = -(i as i64) * 1000 + seq as i64;
    }
    j.device_time_ns = 77;
    let mut t = Target {
        header: header(seq, 0xDEAD_BEEF_0000_0001, base),
        registration_id: 9,
        flags: 1,
        plan_step: 2,
        ..Target::default()
    };
    t.T_D0_D6[3] = 401.25;
    t.T_D0_implant[11] = -12.5;
    t.q_digitizer_rad[5] = 1.5;
    let c = Command {
        header: header(seq, 0xDEAD_BEEF_0000_0001, base),
        state: GateState::Holding.code(),
        reasons: 0x4010,
        motion_allowed: 1,
        p_denso: [1.0, 2.0, 3.0, 90.0, -45.0, 180.0],
        fig: 5,
        q_robot_rad: [0.1, -0.2, 0.3, -0.4, 0.5, -0.6],
        command_count: 1000 + seq,
        registration_id: 9,
        ..Command::default()
    };
    let f = Feedback {
        header: header(seq, 0xDEAD_BEEF_0000_0001, base),
        status: OutputStatus::ControllerError.code(),
        hresult: -2_147_023_170,
        pose_valid: 1,
        p_actual: [4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
        t_feedback_ns: base + 75,
        command_count: 1000 + seq,
        ..Feedback::default()
    };
    let s = StageStatus {
        stage: 3,
        pid: 4242,
        t_ns: base + 5,
        beat: seq,
        session: 0xDEAD_BEEF_0000_0001,
        rate_hz: 499.75,
        detail: Text::new("holding: jaw motion ✓"),
        ..StageStatus::default()
    };
    (j, t, c, f, s)
}

fn dir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn every_payload_type_round_trips_through_the_reader() {
    let d = dir();
    let path = d.path().join("run.mcap");
    let mut rec = McapWriter::create(&path, options()).unwrap();
    let mut expected = Vec::new();
    for seq in 1..=5 {
        let p = payloads(seq);
        rec.record_joints(&p.0, 1_000_000 * seq + 11).unwrap();
        rec.record_target(&p.1, 1_000_000 * seq + 31).unwrap();
        rec.record_command(&p.2, 1_000_000 * seq + 51).unwrap();
        rec.record_feedback(&p.3, 1_000_000 * seq + 71).unwrap();
        rec.record_status(&p.4, 1_000_000 * seq + 6).unwrap();
        expected.push(p);
    }
    let summary = rec.finish().unwrap();
    assert_eq!(summary.messages, 25);
    assert!(summary.gaps.is_clean());

    let r = Recording::read(&path).unwrap();
    assert_eq!(r.tail, Some(Tail::Complete));
    assert_eq!(r.undecodable, 0);
    assert_eq!(r.joints.len(), 5);
    for (i, p) in expected.iter().enumerate() {
        assert_eq!(r.joints[i].payload, p.0);
        assert_eq!(r.targets[i].payload, p.1);
        assert_eq!(r.commands[i].payload, p.2);
        assert_eq!(r.feedback[i].payload, p.3);
        assert_eq!(r.status[i].payload, p.4);
        let seq = i as u64 + 1;
        // publish_time = the publishing stage's send slot; log_time = what was handed in.
        assert_eq!(r.joints[i].publish_time_ns, 1_000_000 * seq + 10);
        assert_eq!(r.targets[i].publish_time_ns, 1_000_000 * seq + 30);
        assert_eq!(r.commands[i].publish_time_ns, 1_000_000 * seq + 50);
        assert_eq!(r.feedback[i].publish_time_ns, 1_000_000 * seq + 70);
        assert_eq!(r.status[i].publish_time_ns, 1_000_000 * seq + 5);
        assert_eq!(r.feedback[i].log_time_ns, 1_000_000 * seq + 71);
    }
    assert_eq!(r.status[0].payload.detail.as_str(), "holding: jaw motion ✓");
    let clock = r.clock().unwrap();
    assert_eq!(clock.monotonic_ns, 1_000);
    let (gaps, complete) = r.gaps().unwrap().unwrap();
    assert!(complete && gaps.is_clean());
    assert_eq!(gaps.channel(Topic::Feedback).messages, 5);
}

/// The finished file passes the mcap crate's own strict reader: summary, footer, CRCs,
/// channel names, encodings, schemas and the MCAP sequence field.
#[test]
fn the_mcap_crate_reads_the_file_strictly() {
    let d = dir();
    let path = d.path().join("strict.mcap");
    let instance = Instance::new("bench2").unwrap();
    let mut rec = McapWriter::create(
        &path,
        McapWriterOptions {
            instance,
            config: Some(("config/dynreg.toml".into(), "[gate]\n".into())),
            arm: BTreeMap::from([("T_D6_tool".into(), "[1,0,0,0,0,1,0,0,0,0,1,120]".into())]),
            ..options()
        },
    )
    .unwrap();
    for seq in 1..=3 {
        let p = payloads(seq);
        rec.record(&p.0, 10 * seq).unwrap();
        rec.record(&p.4, 10 * seq + 1).unwrap();
    }
    rec.finish().unwrap();

    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let stats = summary.stats.expect("statistics");
    assert_eq!(stats.message_count, 6);
    let mut topics: Vec<_> = summary.channels.values().map(|c| c.topic.clone()).collect();
    topics.sort();
    assert_eq!(
        topics,
        [
            "bench2/command",
            "bench2/digitizer",
            "bench2/feedback",
            "bench2/joints",
            "bench2/requests",
            "bench2/status",
            "bench2/target",
            "bench2/tf",
            "bench2/truth"
        ]
    );
    for c in summary.channels.values() {
        assert_eq!(c.message_encoding, "json");
        let schema = c.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        // The cell's frames carry Foxglove's own schema (frames.rs).
        assert!(
            schema.name.starts_with("dynreg.") || schema.name == "foxglove.FrameTransform",
            "{}",
            schema.name
        );
        let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(s["type"], "object");
    }
    let messages: Vec<_> = mcap::MessageStream::new_with_options(
        &bytes,
        mcap::read::Options::ValidateChunkCrcs.into(),
    )
    .unwrap()
    .collect::<Result<_, _>>()
    .unwrap();
    assert_eq!(messages.len(), 6);
    let status: Vec<_> = messages
        .iter()
        .filter(|m| m.channel.topic == "bench2/status")
        .collect();
    assert_eq!(
        status.iter().map(|m| m.sequence).collect::<Vec<_>>(),
        [1, 2, 3]
    );
    assert_eq!(status[1].log_time, 21);
    let names: Vec<String> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.clone())
        .collect();
    for want in [
        "dynreg.recording",
        "dynreg.clock",
        "dynreg.config",
        "dynreg.arm",
        "dynreg.gaps",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing from {names:?}"
        );
    }
}

#[test]
fn an_existing_file_is_refused_unless_overwrite() {
    let d = dir();
    let path = d.path().join("exists.mcap");
    std::fs::write(&path, b"precious").unwrap();
    let e = McapWriter::create(&path, options()).unwrap_err();
    assert!(matches!(e, RecordError::Exists { .. }), "{e}");
    assert!(e.to_string().contains("already exists"), "{e}");
    assert_eq!(std::fs::read(&path).unwrap(), b"precious");
    let rec = McapWriter::create(
        &path,
        McapWriterOptions {
            overwrite: true,
            ..options()
        },
    )
    .unwrap();
    rec.finish().unwrap();
    assert!(Recording::read(&path).is_ok());
}

#[test]
fn an_uncreatable_path_is_one_clear_error() {
    let d = dir();
    let blocker = d.path().join("file");
    std::fs::write(&blocker, b"x").unwrap();
    let e = McapWriter::create(&blocker.join("sub/run.mcap"), options()).unwrap_err();
    assert!(matches!(e, RecordError::Create { .. }), "{e}");
    assert!(e.to_string().contains("cannot create"), "{e}");
}

#[test]
fn gaps_are_counted_per_channel_and_session_and_written() {
    let d = dir();
    let path = d.path().join("gaps.mcap");
    let mut rec = McapWriter::create(&path, options()).unwrap();
    let (j, _, c, _, s) = payloads(1);
    let mut t = 0;
    let mut joints = |rec: &mut McapWriter, session: u64, seq: u64| {
        let mut x = j;
        x.header.seq = seq;
        x.header.session = session;
        t += 1;
        rec.record(&x, t).unwrap();
    };
    for seq in [1, 2, 3, 6, 7, 9] {
        joints(&mut rec, 1, seq);
    }
    // A new session starts over at 1: no gap. Its own jump counts.
    for seq in [1, 2, 4] {
        joints(&mut rec, 2, seq);
    }
    // Synthetic commands repeat a seq: not counted; the real ones are consecutive.
    let mut cmd = c;
    for (seq, synthetic) in [(1, false), (2, false), (2, true), (2, true), (3, false)] {
        cmd.header.seq = seq;
        cmd.header.flags = if synthetic {
            HeaderFlags::SYNTHETIC.bits()
        } else {
            0
        };
        rec.record(&cmd, 100).unwrap();
    }
    // Heartbeats of two processes, one skipping a beat.
    let mut hb = s;
    for (pid, beat) in [(10, 1), (11, 1), (10, 2), (11, 3)] {
        hb.pid = pid;
        hb.beat = beat;
        rec.record(&hb, 200).unwrap();
    }
    rec.add_overflow(Topic::Feedback, 3);
    rec.add_overflow(Topic::Feedback, 2);

    let g = rec.gaps().clone();
    let jg = g.channel(Topic::Joints);
    assert_eq!(
        (jg.messages, jg.lost, jg.gap_events, jg.streams),
        (9, 4, 3, 2)
    );
    let cg = g.channel(Topic::Command);
    assert_eq!((cg.lost, cg.uncounted, cg.repeated), (0, 2, 0));
    assert_eq!(g.channel(Topic::Status).lost, 1);
    assert_eq!(g.channel(Topic::Feedback).overflow, 5);
    assert_eq!((g.total_lost(), g.total_overflow()), (5, 5));
    let summary = rec.finish().unwrap();
    assert_eq!(summary.gaps, g);

    let r = Recording::read(&path).unwrap();
    let (written, complete) = r.gaps().unwrap().unwrap();
    assert!(complete);
    assert_eq!(written, g);
    assert_eq!(r.metadata(GAPS_METADATA).unwrap()["joints.lost"], "4");
}

/// Copies the file as it is on disk now, without finishing: what a SIGKILL leaves behind.
fn snapshot(path: &Path, to: &Path) -> PathBuf {
    std::fs::copy(path, to).unwrap();
    to.to_owned()
}

#[test]
fn a_killed_recorder_leaves_a_file_readable_up_to_its_last_flush() {
    let d = dir();
    let path = d.path().join("killed.mcap");
    let mut rec = McapWriter::create(
        &path,
        McapWriterOptions {
            flush_interval_ns: 1_000_000_000,
            ..options()
        },
    )
    .unwrap();
    // Right after create the file is already a valid, empty recording.
    let empty = Recording::read(&snapshot(&path, &d.path().join("empty.mcap"))).unwrap();
    assert_eq!(empty.pipeline_messages(), 0);
    assert!(empty.clock().is_some());

    let (j, ..) = payloads(1);
    let at = |i: u64| 5_000_000_000 + i * 2_000_000;
    assert!(!rec.maybe_flush(at(0)).unwrap(), "nothing to flush yet");
    for i in 0..400u64 {
        let mut x = j;
        // Two samples missed before seq 203: the gap snapshot must survive the kill.
        x.header.seq = i + 1 + if i >= 200 { 2 } else { 0 };
        rec.record(&x, at(i)).unwrap();
        // 400 samples span 0.8 s: no time-based flush yet.
        assert!(!rec.maybe_flush(at(i)).unwrap(), "flushed early at {i}");
    }
    // 1 s after the first maybe_flush: due.
    assert!(rec.maybe_flush(at(0) + 1_000_000_000).unwrap());
    // More samples, not flushed: lost by the kill.
    for i in 400..450u64 {
        let mut x = j;
        x.header.seq = i + 3;
        rec.record(&x, at(i)).unwrap();
    }
    let killed = snapshot(&path, &d.path().join("copy.mcap"));
    let killed_len = std::fs::metadata(&killed).unwrap().len() as usize;

    let r = Recording::read(&killed).unwrap();
    assert!(r.is_truncated(), "{:?}", r.tail);
    assert_eq!(r.joints.len(), 400);
    assert_eq!(r.joints[399].payload.header.seq, 402);
    let (gaps, complete) = r.gaps().unwrap().unwrap();
    assert!(!complete, "only a flush snapshot survives a kill");
    assert_eq!(gaps.channel(Topic::Joints).lost, 2);

    // The mcap crate's tolerant streaming reader agrees.
    let file = std::fs::File::open(&killed).unwrap();
    let mut n = 0;
    for m in mcap::io::MessageReader::new_with_options(
        std::io::BufReader::new(file),
        mcap::sans_io::LinearReaderOptions::default().with_skip_end_magic(true),
    ) {
        match m {
            Ok(_) => n += 1,
            Err(_) => break,
        }
    }
    assert_eq!(n, 400);

    // Cut the copy inside its last chunk: everything before that chunk still reads.
    rec.flush().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    // The next chunk starts where the killed copy ended; 40 bytes in is inside it.
    assert!(bytes.len() > killed_len + 200);
    let cut = d.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..killed_len + 40]).unwrap();
    let r = Recording::read(&cut).unwrap();
    assert!(
        matches!(&r.tail, Some(Tail::Truncated(why)) if why.contains("middle")),
        "{:?}",
        r.tail
    );
    assert_eq!(r.joints.len(), 400, "the half-written chunk yields nothing");

    rec.finish().unwrap();
    let r = Recording::read(&path).unwrap();
    assert_eq!(r.tail, Some(Tail::Complete));
    assert_eq!(r.joints.len(), 450);
}

#[test]
fn flush_every_n_messages() {
    let d = dir();
    let path = d.path().join("every.mcap");
    let mut rec = McapWriter::create(
        &path,
        McapWriterOptions {
            flush_every_messages: 10,
            compression: RecordCompression::None,
            ..options()
        },
    )
    .unwrap();
    let (j, ..) = payloads(1);
    for i in 0..25u64 {
        let mut x = j;
        x.header.seq = i + 1;
        rec.record(&x, i).unwrap();
    }
    let r = Recording::read(&snapshot(&path, &d.path().join("c.mcap"))).unwrap();
    assert_eq!(r.joints.len(), 20);
    rec.finish().unwrap();
}

#[test]
fn a_dropped_recorder_still_closes_its_file() {
    let d = dir();
    let path = d.path().join("dropped.mcap");
    {
        let mut rec = McapWriter::create(&path, options()).unwrap();
        let (j, ..) = payloads(1);
        rec.record(&j, 1).unwrap();
        rec.add_overflow(Topic::Joints, 1);
    }
    let r = Recording::read(&path).unwrap();
    assert_eq!(r.tail, Some(Tail::Complete));
    assert_eq!(r.joints.len(), 1);
    let (g, complete): (GapReport, bool) = r.gaps().unwrap().unwrap();
    assert!(complete);
    assert_eq!(g.channel(Topic::Joints).overflow, 1);
}

#[test]
fn bad_options_are_refused() {
    let d = dir();
    let e = McapWriter::create(
        &d.path().join("x.mcap"),
        McapWriterOptions {
            flush_interval_ns: 0,
            ..options()
        },
    )
    .unwrap_err();
    assert!(matches!(e, RecordError::Options(_)), "{e}");
}

#[test]
fn a_flush_checked_once_per_drain_is_never_later_than_the_interval() {
    let d = dir();
    let path = d.path().join("ahead.mcap");
    let interval = 100_000_000;
    let mut rec = McapWriter::create(
        &path,
        McapWriterOptions {
            flush_interval_ns: interval,
            ..options()
        },
    )
    .unwrap();
    let (j, ..) = payloads(1);
    // Checked every 10 ms, as the recorder's loop does: each check looks one drain ahead.
    let drain = 10_000_000;
    let start = 5_000_000_000u64;
    let mut flushes = Vec::new();
    for k in 0..100u64 {
        let now = start + k * drain;
        let mut x = j;
        x.header.seq = k + 1;
        rec.record(&x, now).unwrap();
        if rec.maybe_flush_before(now, now + drain).unwrap() {
            flushes.push(now);
        }
    }
    assert!(flushes.len() >= 9, "{flushes:?}");
    // The first flush comes within one interval of the first check, each next one within
    // one interval of the last (never an interval plus a drain period), and none more than
    // a drain period before it is due.
    assert!(flushes[0] - start <= interval, "{flushes:?}");
    for w in flushes.windows(2) {
        let gap = w[1] - w[0];
        assert!(gap <= interval && gap >= interval - drain, "{flushes:?}");
    }
    // Nothing written since: no flush, however late the check.
    let last = *flushes.last().unwrap();
    rec.flush().unwrap();
    assert!(
        !rec.maybe_flush_before(last + 10 * interval, last + 11 * interval)
            .unwrap()
    );
    rec.finish().unwrap();
}
