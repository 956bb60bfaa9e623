//! The captured Service_Start("") exchange (docs/bcap.md, "Frame"), byte for byte.

use dynreg_bcap::{Frame, FunctionId, Hresult, Variant, encode_packet};

const REQUEST: [u8; 30] = [
    0x01, 0x1e, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x01, 0x00, 0x0a,
    0x00, 0x00, 0x00, 0x08, 0x00, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04,
];
const REPLY: [u8; 16] = [
    0x01, 0x10, 0x00, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x04,
];

#[test]
fn service_start_request_encodes_to_the_capture() {
    let f = Frame::request(
        1,
        0,
        FunctionId::SERVICE_START,
        vec![Variant::Bstr(String::new())],
    );
    assert_eq!(f.encode().unwrap(), REQUEST);
    assert_eq!(
        encode_packet(1, 0, 1, &[Variant::Bstr(String::new())]).unwrap(),
        REQUEST
    );
}

#[test]
fn service_start_request_capture_decodes() {
    let f = Frame::decode(&REQUEST).unwrap();
    assert_eq!(f.serial, 1);
    assert_eq!(f.retry, 0);
    assert_eq!(f.function(), FunctionId::SERVICE_START);
    assert_eq!(f.args, vec![Variant::Bstr(String::new())]);
}

#[test]
fn service_start_reply_encodes_and_decodes() {
    let f = Frame::reply(1, Hresult::S_OK, None);
    assert_eq!(f.encode().unwrap(), REPLY);
    let d = Frame::decode(&REPLY).unwrap();
    assert_eq!(d, f);
    assert_eq!(d.hresult(), Hresult::S_OK);
    assert!(d.args.is_empty());
}

#[test]
fn bstr_is_utf16le_with_byte_length() {
    // "P0" → 'P' = 0x0050, '0' = 0x0030; byte length 4.
    let bytes = Variant::Bstr("P0".into()).encode().unwrap();
    assert_eq!(
        bytes,
        [
            0x08, 0x00, 0x01, 0, 0, 0, 0x04, 0, 0, 0, 0x50, 0x00, 0x30, 0x00
        ]
    );
    // Non-BMP text uses surrogate pairs: 4 bytes for one char.
    let bytes = Variant::Bstr("\u{1F600}".into()).encode().unwrap();
    assert_eq!(&bytes[6..10], &[4, 0, 0, 0]);
}

#[test]
fn bool_true_is_ffff_and_arrays_are_packed() {
    assert_eq!(
        Variant::Bool(true).encode().unwrap(),
        [0x0b, 0x00, 1, 0, 0, 0, 0xff, 0xff]
    );
    let r8 = Variant::R8Array(vec![1.0, 2.0]).encode().unwrap();
    assert_eq!(&r8[..6], &[0x05, 0x20, 2, 0, 0, 0]);
    assert_eq!(r8.len(), 6 + 16);
    let ui1 = Variant::Ui1Array(vec![9, 8, 7]).encode().unwrap();
    assert_eq!(ui1, [0x11, 0x20, 3, 0, 0, 0, 9, 8, 7]);
    // VARIANT array: elements as full vt,count,data without per-element length prefix.
    let va = Variant::VariantArray(vec![Variant::I4(5), Variant::Empty])
        .encode()
        .unwrap();
    assert_eq!(
        va,
        [
            0x0c, 0x20, 2, 0, 0, 0, 0x03, 0, 1, 0, 0, 0, 5, 0, 0, 0, 0, 0, 1, 0, 0, 0
        ]
    );
    let bs = Variant::BstrArray(vec!["A".into(), "".into()])
        .encode()
        .unwrap();
    assert_eq!(
        bs,
        [0x08, 0x20, 2, 0, 0, 0, 2, 0, 0, 0, 0x41, 0, 0, 0, 0, 0]
    );
}

#[test]
fn hresult_names_and_signs() {
    assert_eq!(Hresult::E_INVALIDPACKET.as_u32(), 0x8001_0000);
    assert!(Hresult::E_BUF_FULL.is_error());
    assert!(Hresult::S_BUF_FULL.is_success());
    assert_eq!(Hresult::E_NOTIMPL.to_string(), "E_NOTIMPL (0x80004001)");
    assert_eq!(Hresult(0x1234).to_string(), "0x00001234");
    assert_eq!(FunctionId(64).to_string(), "Robot_Execute");
}
