//! DENSO b-CAP: frames, VARIANTs, HRESULTs, a TCP/UDP client and a server core.
//!
//! The wire facts it relies on are in docs/bcap.md; this crate implements them:
//! - [`Variant`]: every VARIANT type (scalars, arrays, BSTR as UTF-16LE, `VT_ARRAY|VT_VARIANT`),
//!   decoded without a panic or an unbounded allocation on any input;
//! - [`Frame`]: the packet, [`encode_packet`], [`packet_length`] for streams; [`Arg`],
//!   [`encode_packet_into`], [`FrameView`] and [`VariantView`] to send and read without
//!   allocating;
//! - [`Hresult`] and [`FunctionId`] with named constants;
//! - [`Client`]: TCP or UDP, serials, UDP retries, keep-alive skipping, typed calls (and
//!   borrowed ones that allocate nothing per call once warm);
//! - [`server`]: framing, E_INVALIDPACKET and the UDP retry cache for a [`server::Handler`].
#![deny(missing_docs)]

pub mod arg;
pub mod client;
pub mod error;
pub mod frame;
pub mod function;
pub mod hresult;
pub mod server;
pub mod variant;
pub mod view;

pub use arg::{Arg, WireValue};
pub use client::{CallTiming, Client, ClientOptions, Handle, HandleType, slave_timeout};
pub use error::{BcapError, Transport};
pub use frame::{Frame, FrameError, FrameView, encode_packet, encode_packet_into, packet_length};
pub use function::FunctionId;
pub use hresult::Hresult;
pub use variant::{EncodeError, Variant, VariantError};
pub use view::VariantView;

/// dynreg's convention over Controller_Connect's free-form name: when the configuration calls
/// the controller simulated, the output connects as `dynreg:<instance>` and dynreg-sim-rc8
/// refuses a set that is not its own (E_ACCESSDENIED), so a set whose simulated controller
/// could not listen never drives another set's arm. Real controllers ignore the name.
pub const DYNREG_SET_NAME_PREFIX: &str = "dynreg:";

/// The fuzzing entry point: decodes `data` as a packet and, when that succeeds, checks that
/// the frame re-encodes and decodes to the same bytes. Never panics on any input; returns
/// whether `data` was a valid packet. The cargo-fuzz target and a proptest both call it.
pub fn fuzz_decode(data: &[u8]) -> bool {
    let Ok(frame) = Frame::decode(data) else {
        // Also exercise the stream-side helpers and the bare VARIANT decoder.
        let _ = packet_length(data, frame::DEFAULT_MAX_PACKET);
        let _ = Variant::decode(data);
        return false;
    };
    // Any decoded frame must encode again; the bytes may differ only where decoding is
    // lenient (BOOL non-zero values, scalar EMPTY with count 0), so compare decoded frames.
    match frame.encode() {
        Ok(bytes) => Frame::decode(&bytes)
            .map(|again| same_frame(&again, &frame))
            .unwrap_or(false),
        Err(_) => false,
    }
}

/// Frame equality that treats floats bit-for-bit (NaN payloads included).
pub fn same_frame(a: &Frame, b: &Frame) -> bool {
    a.serial == b.serial
        && a.retry == b.retry
        && a.code == b.code
        && a.args.len() == b.args.len()
        && a.args.iter().zip(&b.args).all(|(x, y)| same_variant(x, y))
}

/// Variant equality that treats floats bit-for-bit (NaN payloads included).
pub fn same_variant(a: &Variant, b: &Variant) -> bool {
    match (a, b) {
        (Variant::VariantArray(x), Variant::VariantArray(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| same_variant(p, q))
        }
        _ => match (a.encode(), b.encode()) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        },
    }
}
