//! A run's segments read as one recording: the folder's files in segment order, and what
//! fell between them (the recorder's absence) reported apart from every other loss.

use std::path::{Path, PathBuf};

use dynreg_analysis::lag::{LagOptions, analyze_file, analyze_files};
use dynreg_analysis::synthetic::{Reach, TYPICAL_HOPS_NS, record_sample, uniform_run};
use dynreg_messages::Source;
use dynreg_recording::read::{ReadError, Recording, Tail};
use dynreg_recording::replay::JointStream;
use dynreg_recording::segments::{recording_files, segment_path};
use dynreg_recording::writer::{McapWriter, McapWriterOptions, RecordCompression};

const SESSION: u64 = 0x5E55_0000_0000_0001;
const LATE_SESSION: u64 = 0x5E55_0000_0000_0002;
const T0: u64 = 10_000_000_000;
const PERIOD: u64 = 2_000_000;

fn options() -> McapWriterOptions {
    McapWriterOptions {
        compression: RecordCompression::None,
        ..McapWriterOptions::default()
    }
}

/// Segment 0: seqs 1..=1000, the last three in flight (only on joints) when the recorder
/// was killed, left cut off. Down for seqs 1001..=1250. Segment 1: seqs 1251..=2000 and a
/// session that starts only there, finished.
fn write_run(dir: &Path) -> PathBuf {
    let base = dir.join("recording.mcap");
    let mut first = McapWriter::create_segment(&base, options()).unwrap();
    for mut s in uniform_run(1, 1000, T0, PERIOD, TYPICAL_HOPS_NS) {
        if s.seq > 997 {
            s.reach = Reach::Joints;
        }
        record_sample(&mut first, SESSION, Source::Sim, &s).unwrap();
    }
    first.flush().unwrap();
    // A killed recorder: no summary, no footer (dropping it would finish the file).
    std::mem::forget(first);

    let mut second = McapWriter::create_segment(&base, options()).unwrap();
    assert_eq!(second.path(), segment_path(&base, 1));
    let t = T0 + 1250 * PERIOD;
    for s in uniform_run(1251, 750, t, PERIOD, TYPICAL_HOPS_NS) {
        record_sample(&mut second, SESSION, Source::Sim, &s).unwrap();
    }
    for s in uniform_run(1, 10, t + 1_000_000, PERIOD, TYPICAL_HOPS_NS) {
        record_sample(&mut second, LATE_SESSION, Source::Sim, &s).unwrap();
    }
    second.finish().unwrap();
    base
}

#[test]
fn a_run_folder_stands_for_its_segments_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let base = write_run(dir.path());
    // Not segments: a recovered copy, another file, a name with too few digits.
    for stray in ["recording.recovered.mcap", "notes.txt", "recording-01.mcap"] {
        std::fs::write(dir.path().join(stray), b"x").unwrap();
    }
    std::fs::write(segment_path(&base, 10), b"").unwrap();
    let files = recording_files(&[dir.path().to_owned()]).unwrap();
    assert_eq!(
        files,
        [0, 1, 10].map(|n| segment_path(&base, n)),
        "numeric segment order, strangers left out"
    );
    let given = vec![base.clone(), dir.path().join("notes.txt")];
    assert_eq!(
        recording_files(&given).unwrap(),
        given,
        "files stand for themselves"
    );

    let empty = tempfile::tempdir().unwrap();
    let e = recording_files(&[empty.path().to_owned()]).unwrap_err();
    assert!(matches!(e, ReadError::NoSegments { .. }), "{e}");
}

#[test]
fn the_gap_between_segments_is_reported_per_channel_and_nothing_else_is_lost() {
    let dir = tempfile::tempdir().unwrap();
    write_run(dir.path());
    let r = analyze_files(&[dir.path().to_owned()], LagOptions::default()).unwrap();
    let b = &r.lost.between_segments;
    assert_eq!(b.joints, 250, "seqs 1001..=1250");
    // Target, command and feedback last had 997 in segment 0.
    assert_eq!((b.target, b.command, b.feedback), (253, 253, 253));
    assert_eq!(r.between_segments.len(), 1);
    let g = &r.between_segments[0];
    assert_eq!(g.not_recorded, *b);
    assert!(g.after.ends_with("recording.mcap") && g.before.ends_with("recording-001.mcap"));
    // From seq 1000's joints to seq 1251's: 251 periods.
    let down = g.down_us.unwrap();
    assert!((down - 502_000.0).abs() < 1.0, "{down}");
    // The recorder's absence is not a loss of the pipeline; the three in flight at the cut
    // are at an edge.
    assert_eq!(r.lost.acquisition, 0);
    assert_eq!((r.lost.registration, r.lost.gate, r.lost.output), (0, 0, 0));
    assert_eq!(r.lost.at_edges, 3);
    assert_eq!(r.samples.joints, 1000 + 750 + 10);
    assert_eq!(r.segments.len(), 2);
    assert!(r.segments[0].truncated && !r.segments[1].truncated);
    assert!(r.truncated, "a cut-off segment makes the recording cut off");
    assert!(
        r.to_text()
            .contains("not recorded between them: joints 250")
    );

    // The same files given one by one read the same.
    let files = recording_files(&[dir.path().to_owned()]).unwrap();
    let by_files = analyze_files(&files, LagOptions::default()).unwrap();
    assert_eq!(by_files.lost, r.lost);
    assert_eq!(by_files.between_segments, r.between_segments);

    // One segment alone has no gap between segments; its cut-off tail loses nothing either.
    let alone = analyze_file(&files[0], LagOptions::default()).unwrap();
    assert!(alone.between_segments.is_empty());
    assert_eq!(alone.lost.between_segments.total(), 0);
    assert_eq!(alone.lost.acquisition, 0);
}

#[test]
fn the_whole_recording_and_the_replay_stream_span_the_segments() {
    let dir = tempfile::tempdir().unwrap();
    write_run(dir.path());
    let files = recording_files(&[dir.path().to_owned()]).unwrap();
    let rec = Recording::read_segments(&files).unwrap();
    assert_eq!(rec.joints.len(), 1760);
    assert!(rec.is_truncated());

    let mut stream = JointStream::open_segments(&files).unwrap();
    let mut seqs = Vec::new();
    for s in stream.by_ref() {
        let s = s.unwrap();
        if s.header.session == SESSION {
            seqs.push(s.header.seq);
        }
    }
    let expected: Vec<u64> = (1..=1000).chain(1251..=2000).collect();
    assert_eq!(seqs, expected, "in recorded order, segment after segment");
    assert!(matches!(stream.tail(), Tail::Truncated(_)));
}
