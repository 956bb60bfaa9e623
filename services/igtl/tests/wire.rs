//! The encoder and decoder: every message round-trips; every cut of a frame is one
//! `Incomplete` error; every one-byte corruption is an error, or (in the header fields the
//! CRC does not cover: version, type, device name, timestamp) a visibly different message;
//! never a panic.

use dynreg_igtl::crc::crc64;
use dynreg_igtl::wire::{
    Content, DecodeError, DeviceName, HEADER_SIZE, Message, Name, Status, decode, encode,
};
use proptest::prelude::*;

const MAX_BODY: u64 = 1 << 16;

fn printable(max: usize) -> impl Strategy<Value = String> {
    proptest::collection::vec(0x20u8..0x7f, 0..=max)
        .prop_map(|b| String::from_utf8(b).expect("ascii"))
}

fn content() -> impl Strategy<Value = Content> {
    prop_oneof![
        proptest::array::uniform12(-1e6f32..1e6f32).prop_map(Content::Transform),
        (any::<u16>(), any::<i64>(), printable(20), "[^\u{0}]{0,80}").prop_map(
            |(code, subcode, name, message)| Content::Status(Status {
                code,
                subcode,
                error_name: Name::new(&name).unwrap(),
                message,
            })
        ),
    ]
}

fn message() -> impl Strategy<Value = Message> {
    (
        1u16..=2,
        printable(20),
        any::<u64>(),
        any::<u32>(),
        content(),
    )
        .prop_map(|(version, device, timestamp, id, content)| Message {
            version,
            device: DeviceName::new(&device).unwrap(),
            timestamp,
            message_id: if version == 2 { id } else { 0 },
            content,
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn every_message_round_trips(m in message()) {
        let bytes = encode(&m).unwrap();
        prop_assert_eq!(decode(&bytes, MAX_BODY).unwrap(), (m.clone(), bytes.len()));
        // Back to back in one stream: each in turn.
        let mut two = bytes.clone();
        two.extend_from_slice(&bytes);
        let (first, used) = decode(&two, MAX_BODY).unwrap();
        prop_assert_eq!(&first, &m);
        prop_assert_eq!(decode(&two[used..], MAX_BODY).unwrap().0, m);
    }

    #[test]
    fn every_cut_is_incomplete(m in message()) {
        let bytes = encode(&m).unwrap();
        for len in 0..bytes.len() {
            let needed = if len < HEADER_SIZE { HEADER_SIZE } else { bytes.len() } as u64;
            prop_assert_eq!(
                decode(&bytes[..len], MAX_BODY),
                Err(DecodeError::Incomplete { needed, have: len })
            );
        }
    }

    #[test]
    fn every_corruption_is_an_error_or_visible(m in message(), at in any::<prop::sample::Index>(), x in 1u8..=255) {
        let mut bytes = encode(&m).unwrap();
        let i = at.index(bytes.len());
        bytes[i] ^= x;
        match decode(&bytes, MAX_BODY) {
            // BODY_SIZE, CRC and the body are covered: always an error.
            Ok(_) if i >= 42 => prop_assert!(false, "byte {i} ^ {x:#x} went unnoticed"),
            // VERSION, TYPE, DEVICE_NAME and TIMESTAMP have no checksum: the message
            // decodes only as a different one.
            Ok((other, _)) => prop_assert_ne!(other, m),
            Err(_) => {}
        }
    }

    #[test]
    fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        let _ = decode(&bytes, MAX_BODY);
    }
}

#[test]
fn errors_name_what_was_wrong() {
    let m = Message {
        version: 2,
        device: DeviceName::new("ImplantPlan").unwrap(),
        timestamp: 0,
        message_id: 0,
        content: Content::Transform([0.0; 12]),
    };
    let good = encode(&m).unwrap();
    let mut bad = good.clone();
    bad[1] = 9;
    assert_eq!(decode(&bad, MAX_BODY), Err(DecodeError::Version(9)));
    let mut bad = good.clone();
    bad[60] ^= 1;
    let e = decode(&bad, MAX_BODY).unwrap_err();
    assert!(matches!(e, DecodeError::Crc { .. }), "{e}");
    assert!(e.to_string().starts_with("CRC-64 mismatch"), "{e}");
    assert_eq!(
        decode(&good, 10),
        Err(DecodeError::BodyTooLarge { size: 62, max: 10 })
    );
    // A TRANSFORM of the wrong size, with a correct CRC.
    let mut short = good[..good.len() - 6].to_vec();
    let body = (short.len() - HEADER_SIZE) as u64;
    short[42..50].copy_from_slice(&body.to_be_bytes());
    let crc = crc64(&short[HEADER_SIZE..]);
    short[50..58].copy_from_slice(&crc.to_be_bytes());
    let e = decode(&short, MAX_BODY).unwrap_err();
    assert_eq!(e.to_string(), "TRANSFORM content of 42 bytes (expected 48)");
    let mut name = good.clone();
    name[14] = 0x07;
    assert_eq!(decode(&name, MAX_BODY), Err(DecodeError::DeviceName));
}
