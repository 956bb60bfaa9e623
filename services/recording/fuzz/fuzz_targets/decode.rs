//! Reads arbitrary bytes as a recording, whole and cut off at a few points, and crashes on
//! a broken promise (a cut copy that reads complete, or other than the whole's first
//! entries; an I/O error from memory). The same entry point runs under proptest in
//! `tests/fuzz_corpus.rs`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = dynreg_recording::fuzz_decode(data) {
        panic!("{broken}");
    }
});
