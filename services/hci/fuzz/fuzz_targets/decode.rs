//! Feeds arbitrary bytes to the HCI packet decoders (accept-any and streaming 0x23) and
//! crashes on a broken promise (accounting, field widths, round trip, layout). The same
//! entry point runs under proptest in `tests/fuzz_corpus.rs`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Err(broken) = dynreg_hci::fuzz_decode(data) {
        panic!("{broken}");
    }
});
