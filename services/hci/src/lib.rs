//! Immersion HCI: the MicroScribe serial protocol, decoder and session driver.
//!
//! Layers, bottom up:
//! - [`protocol`]: command bytes, the data-request bit layout, packet and configuration-reply
//!   encodings (both directions, so the emulator shares them);
//! - [`PacketDecoder`]: bytes in, packets out, re-synchronising on the header bit and counting
//!   what it threw away; never panics on any input;
//! - [`EncoderUnwrap`] / [`TimestampUnwrap`]: the 14-bit registers made continuous;
//! - [`Transport`]: the byte link ([`SerialTransport`] for ttys and ptys; tests plug in their
//!   own);
//! - [`Microscribe`]: the session driver (baud detection, the arm's parameters, streaming,
//!   [`ArmSample`]s stamped with `CLOCK_MONOTONIC` at packet completion).
//!
//! Only the RS-232 HCI arms are covered (MicroScribe-3D/3DX/3DL/G2 and serial MX-era arms);
//! USB-HID models (Revware MicroScribe M/MX) speak another protocol.
#![deny(missing_docs)]

mod decoder;
mod error;
pub mod fuzz;
pub mod protocol;
mod session;
mod transport;
mod unwrap;

pub use decoder::PacketDecoder;
pub use error::HciError;
pub use fuzz::{fuzz_decode, fuzz_session};
pub use protocol::{
    AnalogSet, AngleSet, DataPacket, DataRequest, MaxFieldValues, PhysicalParameters,
    RespondToMotion,
};
pub use session::{ArmDhRow, ArmInfo, ArmSample, BETA_ROW, MAX_ANGLES, Microscribe, Timeouts};
pub use transport::{SerialTransport, Transport};
pub use unwrap::{EncoderUnwrap, TimestampUnwrap};
