//! The standard Python `mcap` package (1.6.0) on the committed segments: complete ones open
//! in its indexed reader; its stream reader yields exactly the messages dynreg reads from a
//! cut-off one; and `tests/python/mcap_recover.py` turns a cut-off segment into a complete
//! file that both read in full.
//!
//! Needs `python3` with `mcap` importable from `target/pydeps` (scripts/test.sh installs it:
//! `python3 -m pip install --target target/pydeps mcap==1.6.0`); `DYNREG_PYTHON` and
//! `DYNREG_PYDEPS` override the interpreter and the folder. Without them the test fails and
//! says what is missing: it never skips.

use std::path::{Path, PathBuf};
use std::process::Command;

use dynreg_recording::read::{Recording, Tail};

fn manifest() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn python() -> Command {
    let exe = std::env::var("DYNREG_PYTHON").unwrap_or_else(|_| "python3".into());
    let pydeps = std::env::var("DYNREG_PYDEPS")
        .map(PathBuf::from)
        .unwrap_or_else(|_| manifest().join("../../target/pydeps"));
    let mut c = Command::new(exe);
    c.env("PYTHONPATH", pydeps);
    c
}

const HOW: &str = "python3 -m pip install --target target/pydeps mcap==1.6.0 \
                   (scripts/test.sh does it)";

/// Runs the script; its stdout split in words.
fn script(args: &[&str]) -> Vec<String> {
    let out = python()
        .arg(manifest().join("tests/python/mcap_recover.py"))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): this test needs Python 3; {HOW}"));
    assert!(
        out.status.success(),
        "mcap_recover.py {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .map(str::to_owned)
        .collect()
}

fn messages(r: &Recording) -> usize {
    r.pipeline_messages() + r.status.len() + r.digitizer.len()
}

fn seeds() -> Vec<PathBuf> {
    let dir = manifest().join("fuzz/corpus/decode");
    let mut out: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        // what the recorder wrote (the regression seeds are the fuzzer's garbage)
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n != "not_mcap" && !n.starts_with("regression_"))
        })
        .collect();
    out.sort();
    out
}

fn name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

#[test]
fn python_mcap_is_installed() {
    let out = python()
        .args(["-c", "import mcap; print(mcap.__version__)"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}): this test needs Python 3; {HOW}"));
    let version = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    assert!(
        out.status.success() && version == "1.6.0",
        "Python mcap 1.6.0 is not importable (got {version:?}: {}); {HOW}",
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

#[test]
fn python_mcap_reads_what_dynreg_reads_complete_or_cut_off() {
    for seed in seeds() {
        let name = name(&seed);
        let ours = Recording::read(&seed).unwrap_or_else(|e| panic!("{e}"));
        let got = script(&["count", &seed.to_string_lossy()]);
        let [indexed, streamed, end] = &got[..] else {
            panic!("{name}: {got:?}");
        };
        let streamed: usize = streamed.parse().expect("a count");
        // The stream reader yields the messages before the cut, as dynreg's reader does.
        assert_eq!(streamed, messages(&ours), "{name}: streamed ({end})");
        if name.starts_with("complete") {
            assert_eq!(indexed, &messages(&ours).to_string(), "{name}: indexed");
            assert_eq!(end, "complete", "{name}");
        } else {
            // The indexed reader needs the summary and footer a cut-off segment lacks.
            assert_eq!(indexed, "-1", "{name}: the indexed reader should refuse it");
        }
    }
}

#[test]
fn a_cut_off_segment_recovered_with_python_mcap_reads_complete_everywhere() {
    let dir = tempfile::tempdir().expect("a scratch folder");
    for seed in [
        "killed_after_two_flushes",
        "cut_inside_second_chunk",
        "cut_inside_gap_snapshot",
    ] {
        let cut = manifest().join("fuzz/corpus/decode").join(seed);
        let ours = Recording::read(&cut).unwrap_or_else(|e| panic!("{e}"));
        assert!(ours.is_truncated(), "{seed}");
        let out = dir.path().join(format!("{seed}.recovered.mcap"));
        let got = script(&["recover", &cut.to_string_lossy(), &out.to_string_lossy()]);
        assert_eq!(got[0], messages(&ours).to_string(), "{seed}: {got:?}");
        // The copy is a complete MCAP file: the indexed reader opens it...
        let got = script(&["count", &out.to_string_lossy()]);
        assert_eq!(
            got,
            [
                messages(&ours).to_string(),
                messages(&ours).to_string(),
                "complete".into()
            ],
            "{seed}"
        );
        // ... and dynreg reads it complete, with the same samples and metadata.
        let back = Recording::read(&out).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(back.tail, Some(Tail::Complete), "{seed}");
        assert_eq!(back.undecodable, 0, "{seed}");
        assert_eq!(
            format!("{:?}", back.joints),
            format!("{:?}", ours.joints),
            "{seed}"
        );
        assert_eq!(back.feedback.len(), ours.feedback.len(), "{seed}");
        assert_eq!(back.metadata, ours.metadata, "{seed}");
    }
}
