//! `dynreg lag` and `dynreg plot` on generated recordings, and their error cases.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dynreg_analysis::synthetic::{
    Reach, SyntheticSample, TYPICAL_HOPS_NS, record_sample, uniform_run,
};
use dynreg_messages::Source;
use dynreg_recording::writer::{McapWriter, McapWriterOptions};

fn dynreg(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args(args)
        .env_remove("DYNREG_FONT")
        .output()
        .expect("dynreg runs")
}

fn os(s: &str) -> &std::ffi::OsStr {
    s.as_ref()
}

/// 3 s of samples with a lag that varies deterministically, a sample lost at the gate and
/// one deadline miss; returns the file.
fn recording(dir: &Path) -> PathBuf {
    let path = dir.join("run.mcap");
    let mut rec = McapWriter::create(&path, McapWriterOptions::default()).unwrap();
    let mut x: u64 = 12345;
    for mut s in uniform_run(1, 1500, 50_000_000_000, 2_000_000, TYPICAL_HOPS_NS) {
        // A small linear-congruential wobble: 0..255 µs in the output hop.
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        s.hops_ns[6] = 10_000 + ((x >> 33) % 256) * 1_000;
        if s.seq == 700 {
            s.hops_ns[6] = 2_500_000;
        }
        if s.seq == 900 {
            s.reach = Reach::Target;
        }
        record_sample(&mut rec, 0x5E55, Source::Sim, &s).unwrap();
    }
    rec.finish().unwrap();
    path
}

#[test]
fn lag_json_reports_the_documented_fields() {
    let d = tempfile::tempdir().unwrap();
    let file = recording(d.path());
    let out = dynreg(&[os("lag"), file.as_os_str(), os("--json")]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "file",
        "truncated",
        "period_us",
        "period_source",
        "samples",
        "e2e_us",
        "hops_us",
        "lost",
        "deadline_misses",
        "jitter_us",
        "sessions",
        "non_monotonic",
        "recorder",
        "windows",
        "notes",
    ] {
        assert!(v.get(key).is_some(), "missing {key} in {v}");
    }
    for q in ["p50", "p90", "p99", "p999", "max"] {
        assert!(v["e2e_us"][q].is_f64(), "e2e_us.{q}");
        for hop in [
            "acq",
            "acq_to_reg",
            "reg",
            "reg_to_gate",
            "gate",
            "gate_to_out",
            "out",
        ] {
            assert!(v["hops_us"][hop][q].is_f64(), "hops_us.{hop}.{q}");
        }
    }
    assert_eq!(v["hops_us"]["ack"]["count"], 0);
    assert_eq!(v["samples"]["joints"], 1500);
    assert_eq!(v["samples"]["feedback"], 1499);
    assert_eq!(v["lost"]["gate"], 1);
    assert_eq!(v["deadline_misses"], 1);
    assert_eq!(v["e2e_us"]["max"], 175.0 + 2_500.0);
    assert_eq!(v["sessions"][0]["samples"], 1500);
    assert_eq!(v["sessions"][0]["source"], "sim");
    assert_eq!(v["jitter_us"]["intervals"], 1499);
    assert_eq!(v["jitter_us"]["max"], 0.0);
    assert_eq!(v["non_monotonic"], 0);

    // --period-us moves the deadline.
    let out = dynreg(&[
        os("lag"),
        file.as_os_str(),
        os("--json"),
        os("--period-us"),
        os("100"),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["period_us"], 100.0);
    assert_eq!(v["period_source"], "option");
    assert_eq!(v["deadline_misses"], 1499, "every lag is above 100 µs");
}

#[test]
fn lag_window_reports_each_window() {
    let d = tempfile::tempdir().unwrap();
    let file = recording(d.path());
    // No acquisition heartbeat says the period: the report assumes 2 ms and says so.
    let out = dynreg(&[
        os("lag"),
        file.as_os_str(),
        os("--json"),
        os("--window"),
        os("1"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["period_source"], "assumed");
    let rows = v["windows"]["rows"].as_array().unwrap();
    let samples: Vec<u64> = rows
        .iter()
        .map(|r| r["samples"].as_u64().unwrap())
        .collect();
    assert_eq!(samples, [500, 500, 500], "3 s at 500 Hz");
    assert_eq!(rows[1]["loss"], 1, "seq 900 stopped at the gate");
    assert_eq!(rows[1]["e2e_us"]["max"], 175.0 + 2_500.0, "seq 700");
    let out = dynreg(&[os("lag"), file.as_os_str(), os("--window"), os("1")]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("per 1 s window"), "{text}");
    assert!(
        text.contains("note: the recording does not say the acquisition's period"),
        "{text}"
    );
    let out = dynreg(&[os("lag"), file.as_os_str(), os("--window"), os("0")]);
    assert!(!out.status.success(), "a zero window is refused");
}

#[test]
fn lag_text_is_readable() {
    let d = tempfile::tempdir().unwrap();
    let file = recording(d.path());
    let out = dynreg(&[os("lag"), file.as_os_str()]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for want in [
        "end-to-end",
        "gate→out",
        "deadline   1 of 1499",
        "jitter",
        "lost",
        "sessions   1",
    ] {
        assert!(text.contains(want), "{want:?} missing from:\n{text}");
    }
}

fn one_line_failure(out: &Output, want: &str) {
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains(want), "{want:?} not in {err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn lag_errors_are_one_clear_line() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("missing.mcap");
    one_line_failure(&dynreg(&[os("lag"), missing.as_os_str()]), "no such file");

    let text = d.path().join("notes.mcap");
    std::fs::write(&text, "not a recording").unwrap();
    one_line_failure(
        &dynreg(&[os("lag"), text.as_os_str(), os("--json")]),
        "not an MCAP file",
    );

    let empty = d.path().join("empty.mcap");
    McapWriter::create(&empty, McapWriterOptions::default())
        .unwrap()
        .finish()
        .unwrap();
    one_line_failure(&dynreg(&[os("lag"), empty.as_os_str()]), "no samples");
    one_line_failure(&dynreg(&[os("plot"), empty.as_os_str()]), "no samples");
    one_line_failure(&dynreg(&[os("plot"), missing.as_os_str()]), "no such file");
}

/// Width and height from a PNG's IHDR, after checking the signature.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR");
    let w = u32::from_be_bytes([b[16], b[17], b[18], b[19]]);
    let h = u32::from_be_bytes([b[20], b[21], b[22], b[23]]);
    assert_eq!(&b[b.len() - 8..b.len() - 4], b"IEND");
    (w, h)
}

#[test]
fn plot_writes_valid_pngs() {
    let d = tempfile::tempdir().unwrap();
    let file = recording(d.path());
    // Default folder: beside the recording.
    let out = dynreg(&[os("plot"), file.as_os_str()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tracking = d.path().join("run-tracking.png");
    let lag = d.path().join("run-lag.png");
    assert_eq!(png_size(&tracking), (1400, 1300));
    assert_eq!(png_size(&lag), (1100, 650));
    let listed = String::from_utf8(out.stdout).unwrap();
    assert!(listed.contains("run-tracking.png") && listed.contains("run-lag.png"));

    // Without a font the plots are still drawn, with a warning; --out picks the folder.
    let bare = d.path().join("bare");
    let out = Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args([os("plot"), file.as_os_str(), os("--out"), bare.as_os_str()])
        .env("DYNREG_FONT", "none")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(png_size(&bare.join("run-tracking.png")), (1400, 1300));
    // Text makes the picture differ: the two renderings are not the same bytes.
    assert_ne!(
        std::fs::read(bare.join("run-lag.png")).unwrap(),
        std::fs::read(&lag).unwrap()
    );
}

#[test]
fn a_single_sample_recording_still_plots() {
    let d = tempfile::tempdir().unwrap();
    let path = d.path().join("one.mcap");
    let mut rec = McapWriter::create(&path, McapWriterOptions::default()).unwrap();
    let s = SyntheticSample::new(1, 1_000_000_000, TYPICAL_HOPS_NS);
    record_sample(&mut rec, 1, Source::Sim, &s).unwrap();
    rec.finish().unwrap();
    let out = dynreg(&[os("plot"), path.as_os_str()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    png_size(&d.path().join("one-tracking.png"));
    let out = dynreg(&[os("lag"), path.as_os_str(), os("--json")]);
    assert!(out.status.success());
}
