//! The fuzz entry points on the committed seed corpora (fuzz/corpus/, written from the
//! emulator by `examples/fuzz_seeds.rs`), each with its expected outcome, and on mutated
//! seeds and random bytes: what the cargo-fuzz targets do, on a budget, in every CI run.

use std::path::Path;

use dynreg_hci::fuzz::DecodeOutcome;
use dynreg_hci::{HciError, fuzz_decode, fuzz_session};
use proptest::prelude::*;

/// Packets delivered and bytes discarded by one decoder.
type Counts = (u64, u64);

/// (seed, counts of the accept-any decoder, of the streaming one).
const DECODE_SEEDS: &[(&str, Counts, Counts)] = &[
    // The echo of 0xCF (a configuration byte: discarded), then 20 packets of 16 bytes.
    ("stream_3dx_20", (20, 1), (20, 1)),
    // 11 garbage bytes before every third packet: every packet still arrives, the garbage
    // is discarded (by the accept-any decoder too: no garbage byte started a packet that
    // completed).
    ("stream_garbage_every_3", (20, 12), (20, 12)),
    // Every 37th byte dropped: 8 drops cost 8 packets, their remains are discarded.
    ("stream_drop_every_37", (12, 121), (12, 121)),
    // The 32 layouts polled once each: the streaming decoder keeps only 0x23's.
    ("every_layout_polled", (32, 0), (1, 504)),
    // The connect's replies: echoes, strings, parameters. A parameter byte with bit 7 set
    // starts a packet in the accept-any decoder, but none is followed by enough data bytes.
    ("connect_replies", (0, 144), (0, 144)),
];

#[test]
fn the_committed_decode_corpus_decodes_as_expected() {
    let seeds = corpus("decode");
    let names: Vec<_> = seeds.iter().map(|(n, _)| n.as_str()).collect();
    let expected: Vec<_> = {
        let mut v: Vec<_> = DECODE_SEEDS.iter().map(|(n, ..)| *n).collect();
        v.sort();
        v
    };
    assert_eq!(
        names, expected,
        "every committed seed has its expected outcome"
    );
    for (name, bytes) in &seeds {
        let (_, any, streamed) = DECODE_SEEDS
            .iter()
            .find(|(n, ..)| n == name)
            .expect("listed");
        let got = fuzz_decode(bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(
            got,
            DecodeOutcome {
                packets_any: any.0,
                discarded_any: any.1,
                packets_streamed: streamed.0,
                discarded_streamed: streamed.1,
            },
            "{name}"
        );
    }
}

/// (seed, samples delivered, serial number, BETA reported): every session seed carries its
/// plan out.
const SESSION_SEEDS: &[(&str, usize, &str, bool)] = &[
    ("3dx_stream_20", 20, "40937", true),
    // poll one, stream 5, stop, poll one
    ("3dx_poll_stream_stop_poll", 7, "40937", true),
    ("standard_arm_stream_8", 8, "EMU-0001", false),
    ("3dx_garbage_stream_12", 12, "40937", true),
];

#[test]
fn the_committed_session_corpus_connects_and_streams_as_expected() {
    let seeds = corpus("session");
    assert_eq!(seeds.len(), SESSION_SEEDS.len(), "one outcome per seed");
    for (name, bytes) in &seeds {
        let (_, samples, serial, beta) = SESSION_SEEDS
            .iter()
            .find(|(n, ..)| n == name)
            .unwrap_or_else(|| panic!("{name}: no expected outcome"));
        let got = fuzz_session(bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(got.end.is_none(), "{name}: stopped by {:?}", got.end);
        let info = got.info.expect("connected");
        assert_eq!(info.product_id, "MSCR", "{name}");
        assert_eq!(&info.serial_number, serial, "{name}");
        assert_eq!(info.has_beta(), *beta, "{name}");
        assert_eq!(got.samples, *samples, "{name}");
    }
}

#[test]
fn a_session_script_cut_short_is_one_clear_error() {
    let seeds = corpus("session");
    let (_, script) = seeds
        .iter()
        .find(|(n, _)| n == "3dx_stream_20")
        .expect("the seed");
    // Cut inside the connect: the link is reported lost, nothing was connected.
    let got = fuzz_session(&script[..40]).expect("no broken promise");
    assert!(got.info.is_none());
    assert!(
        matches!(got.end, Some(HciError::Disconnected { .. })),
        "{:?}",
        got.end
    );
    // Cut inside the stream: connected, fewer samples, the link lost.
    let got = fuzz_session(&script[..script.len() - 40]).expect("no broken promise");
    assert!(got.info.is_some());
    assert!(got.samples < 20, "{}", got.samples);
    assert!(matches!(got.end, Some(HciError::Disconnected { .. })));
}

fn corpus(target: &str) -> Vec<(String, Vec<u8>)> {
    dynreg_testkit::corpus::read(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fuzz/corpus")
            .join(target),
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// What the fuzzer does, on a budget: mutate seeds through the entry points. A broken
    /// promise is an `Err`; a panic fails the test as well.
    #[test]
    fn mutated_decode_seeds_keep_the_decoder_s_promises(
        pick in any::<usize>(),
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
        cut in any::<usize>(),
    ) {
        let seeds = corpus("decode");
        let bytes = dynreg_testkit::corpus::mutate(seeds[pick % seeds.len()].1.clone(), &flips, cut);
        prop_assert!(fuzz_decode(&bytes).is_ok(), "{:?}", fuzz_decode(&bytes));
    }

    #[test]
    fn mutated_session_seeds_keep_the_driver_s_promises(
        pick in any::<usize>(),
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
        cut in any::<usize>(),
    ) {
        let seeds = corpus("session");
        let bytes = dynreg_testkit::corpus::mutate(seeds[pick % seeds.len()].1.clone(), &flips, cut);
        let got = fuzz_session(&bytes);
        prop_assert!(got.is_ok(), "{:?}", got.err());
    }

    #[test]
    fn random_bytes_keep_both_entry_points_promises(
        data in proptest::collection::vec(any::<u8>(), 0..800),
    ) {
        prop_assert!(fuzz_decode(&data).is_ok());
        prop_assert!(fuzz_session(&data).is_ok());
    }
}
