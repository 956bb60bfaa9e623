//! The cell's frames in a recording, read by the standard Python `mcap` package (1.6.0,
//! what Foxglove's own reader is modelled on): every `foxglove.FrameTransform` the writer
//! recorded comes back with Foxglove's schema name, JSON encodings and the same values, and
//! dynreg's own reader still reads the file's pipeline channels (it skips `tf`).
//!
//! Needs `python3` with `mcap` in `target/pydeps` (scripts/test.sh installs it); fails,
//! saying so, without it.

use std::path::PathBuf;
use std::process::Command;

use dynreg_kinematics::pose::{from_translation_xyz_fixed_deg, to_rows};
use dynreg_messages::service::Instance;
use dynreg_messages::{Target, TargetFlags};
use dynreg_recording::frames::{CellFrames, FRAME_TRANSFORM_SCHEMA, FrameTransform};
use dynreg_recording::read::Recording;
use dynreg_recording::writer::{McapWriter, McapWriterOptions};

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

const HOW: &str = "python3 -m pip install --target target/pydeps mcap==1.6.0 \
                   (scripts/test.sh does it)";

#[test]
fn python_mcap_reads_the_frame_transforms_the_recorder_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frames.mcap");
    let options = McapWriterOptions {
        instance: Instance::new("fx").unwrap(),
        ..McapWriterOptions::default()
    };
    let mut recorder = McapWriter::create(&path, options).unwrap();
    let mut cell = CellFrames::new(
        from_translation_xyz_fixed_deg([400.0, -200.0, 0.0], [0.0, 0.0, 90.0]),
        from_translation_xyz_fixed_deg([0.0, 0.0, 150.0], [0.0, 0.0, 0.0]),
    );
    // Half a second of targets at 500 Hz, the jaw turning and drifting.
    let mut written: Vec<FrameTransform> = Vec::new();
    for i in 0..250u64 {
        let t_ns = 10_000_000_000 + i * 2_000_000;
        let mut t = Target::default();
        t.header.seq = i + 1;
        t.header.session = 7;
        t.header.timeline.t_sample_ns = t_ns;
        let a = i as f64 * 0.1;
        t.T_D0_implant = to_rows(&from_translation_xyz_fixed_deg(
            [600.0 + a, 10.0, 300.0],
            [a, 2.0 * a, -a],
        ));
        t.T_D0_D6 = to_rows(&from_translation_xyz_fixed_deg(
            [600.0, a, 500.0],
            [180.0, 0.0, a],
        ));
        t.flags = TargetFlags::REGISTERED.bits();
        recorder.record_target(&t, t_ns + 1_000).unwrap();
        let mut frames = Vec::new();
        cell.target(&t, &mut frames);
        for f in &frames {
            recorder.record_frame(f, t_ns + 1_000).unwrap();
        }
        written.extend(frames);
    }
    recorder.finish().unwrap();
    // 25 of each moving frame (every 20 ms of 500 ms), the base once.
    assert_eq!(written.len(), 1 + 25 + 25);

    let exe = std::env::var("DYNREG_PYTHON").unwrap_or_else(|_| "python3".into());
    let pydeps = std::env::var("DYNREG_PYDEPS")
        .map(PathBuf::from)
        .unwrap_or_else(|_| manifest().join("../../target/pydeps"));
    let out = Command::new(exe)
        .env("PYTHONPATH", pydeps)
        .arg(manifest().join("tests/python/frames.py"))
        .arg(&path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); {HOW}"));
    assert!(
        out.status.success(),
        "frames.py failed ({HOW}): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(read.len(), written.len(), "frames Python read");
    for (py, rust) in read.iter().zip(&written) {
        assert_eq!(py["topic"], "fx/tf");
        assert_eq!(py["schema_encoding"], "jsonschema");
        assert_eq!(py["schema"]["title"], FRAME_TRANSFORM_SCHEMA);
        assert_eq!(py["message_encoding"], "json");
        // Exactly the values written (JSON numbers round-trip).
        let back: FrameTransform = serde_json::from_value(py["data"].clone()).unwrap();
        assert_eq!(&back, rust);
        assert_eq!(py["publish_time"].as_u64(), Some(rust.timestamp.to_ns()));
        let q = &back.rotation;
        let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
        assert!((norm - 1.0).abs() < 1e-12, "{back:?}");
    }
    // Foxglove's units: metres. The implant's first x is 600 mm.
    let implant = read
        .iter()
        .find(|m| m["data"]["child_frame_id"] == "implant")
        .expect("an implant frame");
    assert_eq!(implant["data"]["translation"]["x"].as_f64(), Some(0.6));
    assert_eq!(implant["data"]["parent_frame_id"], "robot_base");

    // dynreg's reader skips the channel and reads the rest as before.
    let r = Recording::read(&path).unwrap();
    assert_eq!(r.targets.len(), 250);
    assert_eq!(r.undecodable, 0);
}
