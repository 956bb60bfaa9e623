//! Segments: a restarted recorder continues in the next file, never refusing and never
//! overwriting; storage faults are told apart from the rest.

use std::path::Path;

use dynreg_messages::JointSample;
use dynreg_recording::read::Recording;
use dynreg_recording::segments::{MAX_SEGMENT, next_segment, segment_number, segment_path};
use dynreg_recording::writer::{McapWriter, McapWriterOptions, RecordError};

fn sample(seq: u64) -> JointSample {
    let mut s = JointSample::default();
    s.header.seq = seq;
    s.header.session = 7;
    s.n_joints = 6;
    s
}

#[test]
fn segment_names_follow_the_base_name() {
    let base = Path::new("/runs/r1/recording.mcap");
    assert_eq!(segment_path(base, 0), base);
    assert_eq!(
        segment_path(base, 1),
        Path::new("/runs/r1/recording-001.mcap")
    );
    assert_eq!(
        segment_path(base, 42),
        Path::new("/runs/r1/recording-042.mcap")
    );
    assert_eq!(
        segment_path(Path::new("rec"), 3),
        Path::new("rec-003"),
        "a base without extension"
    );
}

#[test]
fn segment_numbers_are_parsed_back_and_strangers_rejected() {
    let b = "recording.mcap";
    assert_eq!(segment_number(b, "recording.mcap"), Some(0));
    assert_eq!(segment_number(b, "recording-001.mcap"), Some(1));
    assert_eq!(segment_number(b, "recording-999.mcap"), Some(999));
    for stranger in [
        "recording-01.mcap",
        "recording-000.mcap",
        "recording-1000.mcap",
        "recording-abc.mcap",
        "recording-001.mcap.bak",
        "recording_001.mcap",
        "other-001.mcap",
        "recording.mcap.tmp",
    ] {
        assert_eq!(segment_number(b, stranger), None, "{stranger}");
    }
    for n in [1, 17, MAX_SEGMENT] {
        let name = segment_path(Path::new(b), n);
        let name = name.to_str().unwrap();
        assert_eq!(segment_number(b, name), Some(n));
    }
}

#[test]
fn a_restart_continues_in_the_next_segment_and_never_overwrites() {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("run/recording.mcap");
    let mut paths = Vec::new();
    for k in 0..3u64 {
        let mut r = McapWriter::create_segment(&base, McapWriterOptions::default()).unwrap();
        r.record_joints(&sample(k), 1_000 + k).unwrap();
        paths.push(r.path().to_owned());
        r.finish().unwrap();
    }
    assert_eq!(
        paths,
        [0, 1, 2].map(|n| segment_path(&base, n)),
        "recording.mcap, then -001, then -002"
    );
    for (k, p) in paths.iter().enumerate() {
        let rec = Recording::read(p).unwrap();
        assert_eq!(rec.joints.len(), 1, "{}", p.display());
        assert_eq!(
            rec.joints[0].payload.header.seq, k as u64,
            "not overwritten"
        );
        let meta = rec.metadata("dynreg.recording").unwrap();
        assert_eq!(meta["segment"], k.to_string());
    }
}

#[test]
fn the_next_segment_follows_the_highest_even_after_a_removal() {
    let dir = tempfile::tempdir().unwrap();
    let base = dir.path().join("recording.mcap");
    assert_eq!(next_segment(&base).unwrap(), 0, "an empty folder");
    std::fs::write(segment_path(&base, 2), b"x").unwrap();
    std::fs::write(dir.path().join("recording-notes.mcap"), b"x").unwrap();
    assert_eq!(next_segment(&base).unwrap(), 3);
    let r = McapWriter::create_segment(&base, McapWriterOptions::default()).unwrap();
    assert_eq!(r.path(), segment_path(&base, 3));
    assert!(!base.exists(), "no segment 0 written after segment 2");
    assert_eq!(
        next_segment(&dir.path().join("missing/recording.mcap")).unwrap(),
        0,
        "a folder not made yet"
    );
}

#[test]
fn an_unwritable_folder_is_a_storage_fault() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"not a folder").unwrap();
    // A folder that cannot be made (its parent is a file): refused whoever runs the test,
    // root included, unlike a permission bit.
    let e = McapWriter::create_segment(&file.join("recording.mcap"), McapWriterOptions::default())
        .unwrap_err();
    assert!(
        matches!(&e, RecordError::Create { path, .. } if *path == file),
        "the folder is named: {e}"
    );
    assert!(e.is_storage(), "{e}");
    // The heartbeat's 64-byte detail keeps the cause, not the folder's path.
    let brief = e.brief();
    assert!(brief.starts_with("a-file: cannot create: "), "{brief}");
    assert!(brief.len() <= 64, "{brief}");
}

#[test]
fn io_failures_are_storage_faults_and_the_rest_are_not() {
    let path = std::path::PathBuf::from("/r/recording.mcap");
    let full = std::io::Error::from_raw_os_error(libc::ENOSPC);
    assert!(
        RecordError::Write {
            path: path.clone(),
            source: mcap::McapError::Io(full),
        }
        .is_storage()
    );
    assert!(
        RecordError::Sync {
            path: path.clone(),
            source: std::io::Error::from_raw_os_error(libc::EIO),
        }
        .is_storage()
    );
    assert!(RecordError::SegmentsExhausted { base: path.clone() }.is_storage());
    assert!(!RecordError::Exists { path: path.clone() }.is_storage());
    assert!(!RecordError::Options("x".into()).is_storage());
    assert!(
        !RecordError::Write {
            path,
            source: mcap::McapError::UnexpectedEof,
        }
        .is_storage()
    );
}
