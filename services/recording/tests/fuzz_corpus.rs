//! The reader's fuzz entry point on the committed seed corpus (fuzz/corpus/decode/, written
//! by the recorder's writer through `examples/recording_fuzz_seeds.rs`), each seed with its expected
//! outcome; a killed recorder's segment cut at every byte; and mutated seeds and random
//! bytes: what the cargo-fuzz target does, on a budget, in every CI run.

use std::path::Path;

use dynreg_recording::fuzz_decode;
use dynreg_recording::read::{Recording, RecordingReader, Tail};
use proptest::prelude::*;

fn seed(name: &str) -> Vec<u8> {
    corpus()
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no seed {name}"))
        .1
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Ending {
    NotMcap,
    Complete,
    /// Cut at a record boundary: no data end record.
    AtRecordBoundary,
    /// Cut inside a record.
    InsideRecord,
    /// A record (or the data after the last whole one) is damaged; the reason says this.
    Damaged(&'static str),
}

fn end_of(tail: &Option<Tail>, expected: Ending) -> Ending {
    match tail {
        None => Ending::NotMcap,
        Some(Tail::Complete) => Ending::Complete,
        Some(Tail::Truncated(why)) if why.contains("without a data end") => {
            Ending::AtRecordBoundary
        }
        Some(Tail::Truncated(why)) if why.contains("middle of a record") => Ending::InsideRecord,
        Some(Tail::Truncated(why)) => match expected {
            Ending::Damaged(says) if why.contains(says) => expected,
            _ => panic!("unexpected tail {why:?}"),
        },
        Some(Tail::Reading) => panic!("the reader stopped before the end"),
    }
}

// Start metadata: dynreg.recording, dynreg.clock, dynreg.config, dynreg.arm.
const START: usize = 4;
// The first chunk: the digitizer model, a status, 3 samples × 4 channels (no gap snapshot:
// the counts are clean).
const CHUNK1: usize = 1 + 1 + 12;
// The second: 3 samples × 4 channels (two seqs skipped before them), a status; then the
// gap snapshot the skipped seqs call for.
const CHUNK2: usize = 12 + 1 + 1;
// finish(): the final dynreg.gaps.
const FINAL: usize = 1;

/// (seed, how it ends, entries read).
const SEEDS: &[(&str, Ending, usize)] = &[
    ("created_empty", Ending::AtRecordBoundary, START),
    (
        "killed_after_two_flushes",
        Ending::AtRecordBoundary,
        START + CHUNK1 + CHUNK2,
    ),
    // Half of the second chunk: it yields nothing (its CRC is checked before any record).
    (
        "cut_inside_second_chunk",
        Ending::InsideRecord,
        START + CHUNK1,
    ),
    // Past the second chunk, inside the gap snapshot written after it.
    (
        "cut_inside_gap_snapshot",
        Ending::InsideRecord,
        START + CHUNK1 + CHUNK2 - 1,
    ),
    ("cut_inside_first_chunk", Ending::InsideRecord, START),
    ("cut_inside_header", Ending::InsideRecord, 0),
    (
        "complete_zstd",
        Ending::Complete,
        START + CHUNK1 + CHUNK2 + FINAL,
    ),
    (
        "complete_uncompressed",
        Ending::Complete,
        START + CHUNK1 + CHUNK2 + FINAL,
    ),
    // The reader stops at the data end record: summary and footer are not needed.
    (
        "cut_after_data_end",
        Ending::Complete,
        START + CHUNK1 + CHUNK2 + FINAL,
    ),
    (
        "cut_before_end_magic",
        Ending::Complete,
        START + CHUNK1 + CHUNK2 + FINAL,
    ),
    ("not_mcap", Ending::NotMcap, 0),
    // Found by the fuzzer: a 29-byte header record whose profile string claims 3 GB made the
    // mcap crate reserve it and abort. The reader skips header records now; the bytes after
    // it claim a record longer than the limit.
    (
        "regression_header_string_length",
        Ending::Damaged("damaged data at the tail"),
        0,
    ),
    // The same lie in a metadata record (which the reader parses): refused by the length
    // check before the crate sees it.
    (
        "regression_metadata_string_length",
        Ending::Damaged("metadata name claims 3031741440 bytes, the record has 25 left"),
        0,
    ),
    // Found by the fuzzer: a 132-byte file whose second record claims 224 MiB, which the
    // reader buffered (a slow unit: 13 s in a fuzz run) before finding the file shorter.
    // The limit is now the recorder's largest chunk (65 MiB), not 256 MiB.
    (
        "regression_record_claims_224_mib",
        Ending::Damaged("record with opcode 1d length exceeds limit: `234881036`"),
        0,
    ),
    // Found by the fuzzer: an uncompressed chunk (CRC 0: not checked) whose inner record
    // claims more than the chunk holds made the mcap crate's reader panic (an integer
    // underflow) in a cut copy; the file itself ends inside a later record. Chunks are
    // unpacked apart now, their record lengths checked first.
    ("regression_chunk_record_overruns", Ending::InsideRecord, 0),
];

#[test]
fn the_committed_corpus_reads_as_expected() {
    let seeds = corpus();
    let mut names: Vec<_> = seeds.iter().map(|(n, _)| n.as_str()).collect();
    let mut expected: Vec<_> = SEEDS.iter().map(|(n, ..)| *n).collect();
    names.sort();
    expected.sort();
    assert_eq!(
        names, expected,
        "every committed seed has its expected outcome"
    );
    for (name, bytes) in &seeds {
        let (_, end, entries) = SEEDS.iter().find(|(n, ..)| n == name).expect("listed");
        let got = fuzz_decode(bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(end_of(&got.tail, *end), *end, "{name}: {:?}", got.tail);
        assert_eq!(got.entries, *entries, "{name}");
        assert_eq!(got.undecodable, 0, "{name}");
    }
}

#[test]
fn a_killed_recorder_s_segment_keeps_its_samples_and_gap_snapshot() {
    let r =
        Recording::from_bytes(Path::new("killed"), seed("killed_after_two_flushes")).expect("MCAP");
    assert!(r.is_truncated());
    let seqs: Vec<u64> = r.joints.iter().map(|j| j.payload.header.seq).collect();
    assert_eq!(seqs, [1, 2, 3, 6, 7, 8]);
    assert!(
        r.joints[1].payload.q_rad[2].is_nan(),
        "null reads back as NaN"
    );
    assert_eq!(r.feedback.len(), 6);
    assert_eq!(r.digitizer.len(), 1);
    let (gaps, complete) = r.gaps().expect("a gap snapshot").expect("well formed");
    assert!(!complete, "only flush snapshots survive a kill");
    assert_eq!(
        gaps.total_lost(),
        2 * 4,
        "seq 4 and 5 on each pipeline channel"
    );
    assert!(r.clock().is_some());
    // The complete one says the same, and that its report is final.
    let r = Recording::from_bytes(Path::new("complete"), seed("complete_zstd")).expect("MCAP");
    assert_eq!(r.tail, Some(Tail::Complete));
    assert_eq!(r.joints.len(), 6);
    assert!(r.gaps().expect("gaps").expect("well formed").1);
}

fn entries(data: &[u8]) -> (Vec<String>, Tail) {
    let mut reader =
        RecordingReader::from_bytes(Path::new("cut"), data.to_vec()).expect("MCAP magic");
    let mut out = Vec::new();
    while let Some(e) = reader.next_entry().expect("no I/O error from memory") {
        out.push(format!("{e:?}"));
    }
    (out, reader.tail().clone())
}

#[test]
fn a_segment_cut_at_any_byte_reads_what_came_before_the_cut() {
    // The killed recorder's file cut at every byte past the magic: never complete, never an
    // error, and always the first entries of the whole, ending at a whole chunk.
    let whole = seed("killed_after_two_flushes");
    let (all, _) = entries(&whole);
    let mut counts = std::collections::BTreeSet::new();
    for cut in 8..whole.len() {
        let (got, tail) = entries(&whole[..cut]);
        assert!(matches!(tail, Tail::Truncated(_)), "cut at {cut}: {tail:?}");
        assert_eq!(got[..], all[..got.len()], "cut at {cut}");
        counts.insert(got.len());
    }
    // Every start record alone (they are outside chunks), then a chunk whole or not at all;
    // the last record, the gap snapshot, is whole only in the whole file.
    assert_eq!(
        counts.into_iter().collect::<Vec<_>>(),
        [
            0,
            1,
            2,
            3,
            START,
            START + CHUNK1,
            START + CHUNK1 + CHUNK2 - 1
        ]
    );
    assert_eq!(all.len(), START + CHUNK1 + CHUNK2);
}

fn corpus() -> Vec<(String, Vec<u8>)> {
    dynreg_testkit::corpus::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode"))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// What the fuzzer does, on a budget: mutate seeds through the entry point. A broken
    /// promise is an `Err`; a panic fails the test as well.
    #[test]
    fn mutated_seeds_keep_the_reader_s_promises(
        pick in any::<usize>(),
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
        cut in any::<usize>(),
    ) {
        let seeds = corpus();
        let bytes = dynreg_testkit::corpus::mutate(seeds[pick % seeds.len()].1.clone(), &flips, cut);
        let got = fuzz_decode(&bytes);
        prop_assert!(got.is_ok(), "{:?}", got.err());
    }

    #[test]
    fn random_bytes_after_the_magic_keep_the_reader_s_promises(
        body in proptest::collection::vec(any::<u8>(), 0..2000),
    ) {
        let mut data = mcap::MAGIC.to_vec();
        data.extend_from_slice(&body);
        let got = fuzz_decode(&data);
        prop_assert!(got.is_ok(), "{:?}", got.err());
    }
}
