//! Runs the session driver (connect, poll, stream, stop) against an arm that answers with
//! arbitrary bytes (see `dynreg_hci::fuzz_session` for the script's layout), and crashes on
//! a sample that breaks the driver's contract. The same entry point runs under proptest in
//! `tests/fuzz_corpus.rs`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = dynreg_hci::fuzz_session(data) {
        panic!("{broken}");
    }
});
