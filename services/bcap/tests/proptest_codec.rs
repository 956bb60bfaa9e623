//! Round trips for every VARIANT type, and no panic on arbitrary or mutated bytes.

use dynreg_bcap::{
    Frame, FrameView, Variant, VariantView, encode_packet, fuzz_decode, same_frame, same_variant,
};
use proptest::prelude::*;

fn text() -> impl Strategy<Value = String> {
    // Any Unicode scalar values, including non-BMP (surrogate pairs on the wire).
    proptest::collection::vec(any::<char>(), 0..12).prop_map(|v| v.into_iter().collect())
}

fn scalar() -> impl Strategy<Value = Variant> {
    prop_oneof![
        Just(Variant::Empty),
        Just(Variant::Null),
        any::<i16>().prop_map(Variant::I2),
        any::<i32>().prop_map(Variant::I4),
        any::<f32>().prop_map(Variant::R4),
        any::<f64>().prop_map(Variant::R8),
        any::<i64>().prop_map(Variant::Cy),
        any::<f64>().prop_map(Variant::Date),
        text().prop_map(Variant::Bstr),
        any::<i32>().prop_map(Variant::Error),
        any::<bool>().prop_map(Variant::Bool),
        any::<u8>().prop_map(Variant::Ui1),
        any::<u16>().prop_map(Variant::Ui2),
        any::<u32>().prop_map(Variant::Ui4),
        any::<i64>().prop_map(Variant::I8),
        any::<u64>().prop_map(Variant::Ui8),
    ]
}

fn array() -> impl Strategy<Value = Variant> {
    use proptest::collection::vec;
    prop_oneof![
        vec(any::<i16>(), 0..9).prop_map(Variant::I2Array),
        vec(any::<i32>(), 0..9).prop_map(Variant::I4Array),
        vec(any::<f32>(), 0..9).prop_map(Variant::R4Array),
        vec(any::<f64>(), 0..9).prop_map(Variant::R8Array),
        vec(any::<i64>(), 0..9).prop_map(Variant::CyArray),
        vec(any::<f64>(), 0..9).prop_map(Variant::DateArray),
        vec(text(), 0..5).prop_map(Variant::BstrArray),
        vec(any::<i32>(), 0..9).prop_map(Variant::ErrorArray),
        vec(any::<bool>(), 0..9).prop_map(Variant::BoolArray),
        vec(any::<u8>(), 0..33).prop_map(Variant::Ui1Array),
        vec(any::<u16>(), 0..9).prop_map(Variant::Ui2Array),
        vec(any::<u32>(), 0..9).prop_map(Variant::Ui4Array),
        vec(any::<i64>(), 0..9).prop_map(Variant::I8Array),
        vec(any::<u64>(), 0..9).prop_map(Variant::Ui8Array),
    ]
}

fn variant() -> impl Strategy<Value = Variant> {
    let leaf = prop_oneof![scalar(), array()];
    leaf.prop_recursive(3, 24, 5, |inner| {
        proptest::collection::vec(inner, 0..5).prop_map(Variant::VariantArray)
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn every_variant_round_trips(v in variant()) {
        let bytes = v.encode().unwrap();
        prop_assert_eq!(bytes.len(), v.encoded_len().unwrap());
        let (back, used) = Variant::decode(&bytes).unwrap();
        prop_assert_eq!(used, bytes.len());
        prop_assert!(same_variant(&back, &v), "{:?} != {:?}", back, v);
        // Bit-exact: re-encoding gives the same bytes.
        prop_assert_eq!(back.encode().unwrap(), bytes);
    }

    #[test]
    fn frames_round_trip(serial in any::<u16>(), retry in any::<u16>(), code in any::<i32>(),
                         args in proptest::collection::vec(variant(), 0..5)) {
        let f = Frame { serial, retry, code, args };
        let bytes = f.encode().unwrap();
        let back = Frame::decode(&bytes).unwrap();
        prop_assert!(same_frame(&back, &f));
        prop_assert!(fuzz_decode(&bytes));
    }

    #[test]
    fn decoder_never_panics_on_random_bytes(data in proptest::collection::vec(any::<u8>(), 0..600)) {
        let _ = Variant::decode(&data);
        let _ = Frame::decode(&data);
        let _ = fuzz_decode(&data);
    }

    #[test]
    fn decoder_never_panics_on_random_bytes_in_a_valid_envelope(
        body in proptest::collection::vec(any::<u8>(), 0..400), argc in any::<u16>()
    ) {
        // A correct SOH/length/EOT around random content reaches the argument decoder.
        let mut p = vec![0x01];
        p.extend_from_slice(&((16 + body.len()) as u32).to_le_bytes());
        p.extend_from_slice(&[1, 0, 0, 0, 1, 0, 0, 0]);
        p.extend_from_slice(&argc.to_le_bytes());
        p.extend_from_slice(&body);
        p.push(0x04);
        let _ = fuzz_decode(&p);
    }

    #[test]
    fn decoder_never_panics_on_mutated_valid_frames(
        args in proptest::collection::vec(variant(), 1..4),
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
    ) {
        let mut bytes = encode_packet(7, 0, 64, &args).unwrap();
        for (i, b) in flips {
            let n = bytes.len();
            bytes[i % n] = b;
        }
        let _ = fuzz_decode(&bytes);
    }
}

/// The borrowed frame reader against the owned decode on the same bytes: the same verdict
/// (the same error), and the same return value.
fn same_verdict(bytes: &[u8]) -> Result<(), TestCaseError> {
    match (FrameView::decode(bytes), Frame::decode(bytes)) {
        (Ok(view), Ok(frame)) => {
            prop_assert_eq!(
                (view.serial, view.retry, view.code, usize::from(view.argc)),
                (frame.serial, frame.retry, frame.code, frame.args.len())
            );
            match (view.first, frame.args.first()) {
                (Some(v), Some(f)) => prop_assert!(same_variant(&v.to_variant(), f)),
                (None, None) => {}
                (v, f) => prop_assert!(false, "{:?} vs {:?}", v, f),
            }
        }
        (Err(a), Err(b)) => prop_assert_eq!(a, b),
        (a, b) => prop_assert!(false, "view {:?}, owned {:?}", a, b),
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn the_borrowed_view_reads_what_the_owned_decode_reads(v in variant()) {
        let bytes = v.encode().unwrap();
        let (view, used) = VariantView::decode(&bytes).unwrap();
        prop_assert_eq!(used, bytes.len());
        prop_assert!(same_variant(&view.to_variant(), &v));
        prop_assert_eq!(view.count(), v.count());
        // The numbers the output reads a pose from, in place, as `as_f64_vec` reads them.
        match (view.f64_prefix::<8>(), v.as_f64_vec()) {
            (None, None) => {}
            (Some((first, n)), Some(all)) => {
                prop_assert_eq!(n, all.len());
                let k = n.min(8);
                prop_assert_eq!(
                    first[..k].iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                    all[..k].iter().map(|x| x.to_bits()).collect::<Vec<_>>()
                );
            }
            (a, b) => prop_assert!(false, "{:?} vs {:?}", a, b),
        }
    }

    #[test]
    fn the_borrowed_frame_refuses_what_the_owned_decode_refuses(
        args in proptest::collection::vec(variant(), 0..4),
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..4),
        cut in any::<usize>(),
    ) {
        let mut bytes = encode_packet(7, 0, 0, &args).unwrap();
        same_verdict(&bytes)?;
        for (i, b) in flips {
            let n = bytes.len();
            bytes[i % n] = b;
        }
        same_verdict(&bytes)?;
        same_verdict(&bytes[..cut % (bytes.len() + 1)])?;
    }

    #[test]
    fn the_borrowed_frame_refuses_random_bytes_like_the_owned_decode(
        data in proptest::collection::vec(any::<u8>(), 0..300)
    ) {
        same_verdict(&data)?;
    }
}

#[test]
fn a_lying_count_is_refused_without_allocating() {
    // VT_ARRAY|VT_R8 claiming u32::MAX elements in a 6-byte buffer.
    let bytes = [0x05, 0x20, 0xff, 0xff, 0xff, 0xff];
    let err = Variant::decode(&bytes).unwrap_err();
    assert!(
        matches!(
            err,
            dynreg_bcap::VariantError::CountTooLarge {
                count: u32::MAX,
                ..
            }
        ),
        "{err}"
    );
    // A VARIANT array nested past the bound is refused, not recursed into.
    let mut deep = Vec::new();
    for _ in 0..100 {
        deep.extend_from_slice(&[0x0c, 0x20, 1, 0, 0, 0]);
    }
    let err = Variant::decode(&deep).unwrap_err();
    assert!(
        matches!(err, dynreg_bcap::VariantError::TooDeep { .. }),
        "{err}"
    );
    // A BSTR with an odd byte length, and one with a lone surrogate.
    assert!(matches!(
        Variant::decode(&[8, 0, 1, 0, 0, 0, 3, 0, 0, 0, 0x41, 0, 0]).unwrap_err(),
        dynreg_bcap::VariantError::OddBstrLength { len: 3, .. }
    ));
    assert!(matches!(
        Variant::decode(&[8, 0, 1, 0, 0, 0, 2, 0, 0, 0, 0x00, 0xd8]).unwrap_err(),
        dynreg_bcap::VariantError::InvalidUtf16 { .. }
    ));
    // An argument whose length prefix disagrees with its VARIANT.
    let mut p = encode_packet(1, 0, 1, &[Variant::I4(3)]).unwrap();
    p[15] = 9; // prefix 10 → 9
    assert!(Frame::decode(&p).is_err());
}

fn corpus() -> Vec<(String, Vec<u8>)> {
    dynreg_testkit::corpus::read(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/decode"),
    )
}

#[test]
fn the_committed_fuzz_corpus_decodes_as_expected() {
    let seeds = corpus();
    assert!(seeds.len() >= 10);
    for (name, bytes) in &seeds {
        // Every seed is a valid packet except the deliberately lying one.
        assert_eq!(fuzz_decode(bytes), name != "lying_count", "{name}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// What the fuzzer does, on a budget: mutate corpus seeds through the fuzz entry point.
    #[test]
    fn mutated_corpus_seeds_never_panic(
        pick in any::<usize>(),
        flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
        cut in any::<usize>(),
    ) {
        let seeds = corpus();
        let mut bytes = seeds[pick % seeds.len()].1.clone();
        for (i, b) in flips {
            let n = bytes.len();
            bytes[i % n] = b;
        }
        bytes.truncate(cut % (bytes.len() + 1));
        let _ = fuzz_decode(&bytes);
    }
}
