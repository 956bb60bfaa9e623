//! The b-CAP packet: `SOH, u32 length, u16 serial, u16 retry, i32 function/HRESULT,
//! u16 argc, argc × (u32 length, VARIANT), EOT`, all little-endian.

use crate::arg::WireValue;
use crate::variant::{EncodeError, Reader, Variant, VariantError};
use crate::view::VariantView;
use crate::{FunctionId, Hresult};

/// Start of a packet.
pub const SOH: u8 = 0x01;
/// End of a packet.
pub const EOT: u8 = 0x04;
/// The smallest packet (no arguments).
pub const MIN_PACKET: usize = 16;
/// The largest packet over UDP.
pub const UDP_MAX_PACKET: usize = 503;
/// Bytes before the first argument: SOH, length, serial, retry, code, argc.
pub const HEADER_LEN: usize = 15;
/// The default bound on a packet's length field when reading a stream: a larger declared
/// length is refused before anything is allocated.
pub const DEFAULT_MAX_PACKET: usize = 1 << 20;

/// One packet, request or reply.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// 1..=65535 (0 is never sent by a client); the reply echoes the request's.
    pub serial: u16,
    /// UDP retry field: 0 on a first try and in replies, the first try's serial on a retry.
    pub retry: u16,
    /// The function ID (request) or the HRESULT (reply).
    pub code: i32,
    /// The arguments (request) or the return value, if any (reply).
    pub args: Vec<Variant>,
}

/// A packet that could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Fewer than 16 bytes.
    #[error("packet of {len} bytes is shorter than the 16-byte minimum")]
    TooShort {
        /// Bytes given.
        len: usize,
    },
    /// The first byte is not SOH.
    #[error("packet starts with 0x{found:02x}, not SOH 0x01")]
    BadSoh {
        /// The byte found.
        found: u8,
    },
    /// The last byte is not EOT.
    #[error("packet ends with 0x{found:02x}, not EOT 0x04")]
    BadEot {
        /// The byte found.
        found: u8,
    },
    /// The length field disagrees with the bytes given.
    #[error("length field says {declared} bytes, packet has {actual}")]
    LengthMismatch {
        /// The length field.
        declared: u32,
        /// The bytes given.
        actual: usize,
    },
    /// The length field is outside 16..=max.
    #[error("length field {declared} is outside {min}..={max}")]
    BadLength {
        /// The length field.
        declared: u32,
        /// The minimum (16).
        min: usize,
        /// The maximum accepted.
        max: usize,
    },
    /// More arguments claimed than the packet can hold.
    #[error("argument count {argc} cannot fit in {remaining} bytes")]
    TooManyArgs {
        /// The count claimed.
        argc: u16,
        /// Bytes left for arguments.
        remaining: usize,
    },
    /// An argument's length prefix is missing or runs past the end.
    #[error("argument {index}: length {declared} at byte {at} exceeds the {remaining} bytes left")]
    ArgLength {
        /// 0-based argument index.
        index: usize,
        /// Offset of the length prefix.
        at: usize,
        /// The length claimed (0 when the prefix itself is missing).
        declared: u32,
        /// Bytes left.
        remaining: usize,
    },
    /// An argument's VARIANT used a different number of bytes than its length prefix.
    #[error("argument {index}: length prefix {declared}, but the VARIANT takes {used} bytes")]
    ArgLengthMismatch {
        /// 0-based argument index.
        index: usize,
        /// The prefix.
        declared: u32,
        /// The bytes the VARIANT took.
        used: usize,
    },
    /// An argument's VARIANT is malformed.
    #[error("argument {index}: {source}")]
    Variant {
        /// 0-based argument index.
        index: usize,
        /// What was wrong.
        source: VariantError,
    },
    /// Bytes between the last argument and EOT.
    #[error("{extra} unexpected bytes after the last argument")]
    TrailingBytes {
        /// How many.
        extra: usize,
    },
}

/// Encodes a packet without building a [`Frame`].
pub fn encode_packet(
    serial: u16,
    retry: u16,
    code: i32,
    args: &[Variant],
) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::new();
    encode_packet_into(&mut out, serial, retry, code, args)?;
    Ok(out)
}

/// Encodes a packet into `out` (cleared first; its capacity is kept, so a client reusing one
/// buffer allocates nothing per call once it is large enough). On an error `out` is empty.
pub fn encode_packet_into<A: WireValue>(
    out: &mut Vec<u8>,
    serial: u16,
    retry: u16,
    code: i32,
    args: &[A],
) -> Result<(), EncodeError> {
    out.clear();
    let mut total: u64 = MIN_PACKET as u64;
    for a in args {
        total += 4 + a.wire_len()? as u64;
    }
    if total > u64::from(u32::MAX) {
        return Err(EncodeError::TooLarge { len: total });
    }
    let argc = u16::try_from(args.len()).map_err(|_| EncodeError::TooLarge { len: total })?;
    out.reserve(total as usize);
    out.push(SOH);
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&serial.to_le_bytes());
    out.extend_from_slice(&retry.to_le_bytes());
    out.extend_from_slice(&code.to_le_bytes());
    out.extend_from_slice(&argc.to_le_bytes());
    for a in args {
        // Checked above: the length fits u32.
        out.extend_from_slice(&(a.wire_len()? as u32).to_le_bytes());
        a.put_wire(out);
    }
    out.push(EOT);
    Ok(())
}

/// From the first bytes of a stream, the whole packet's length: `Ok(None)` while fewer than 5
/// bytes are known, an error when the first byte is not SOH or the length is outside
/// `16..=max_packet`.
pub fn packet_length(prefix: &[u8], max_packet: usize) -> Result<Option<usize>, FrameError> {
    let Some(&first) = prefix.first() else {
        return Ok(None);
    };
    if first != SOH {
        return Err(FrameError::BadSoh { found: first });
    }
    if prefix.len() < 5 {
        return Ok(None);
    }
    let declared = u32::from_le_bytes([prefix[1], prefix[2], prefix[3], prefix[4]]);
    let len = declared as usize;
    if len < MIN_PACKET || len > max_packet {
        return Err(FrameError::BadLength {
            declared,
            min: MIN_PACKET,
            max: max_packet,
        });
    }
    Ok(Some(len))
}

/// The serial field of a packet that may be malformed (for an E_INVALIDPACKET reply), or 0.
pub fn peek_serial(packet: &[u8]) -> u16 {
    match packet.get(5..7) {
        Some(s) => u16::from_le_bytes([s[0], s[1]]),
        None => 0,
    }
}

impl Frame {
    /// A request.
    pub fn request(serial: u16, retry: u16, function: FunctionId, args: Vec<Variant>) -> Self {
        Self {
            serial,
            retry,
            code: function.0,
            args,
        }
    }

    /// A reply: the HRESULT and the return value, if any (retry is always 0 in replies).
    pub fn reply(serial: u16, hresult: Hresult, ret: Option<Variant>) -> Self {
        Self {
            serial,
            retry: 0,
            code: hresult.0,
            args: ret.into_iter().collect(),
        }
    }

    /// The code read as a function ID.
    pub fn function(&self) -> FunctionId {
        FunctionId(self.code)
    }

    /// The code read as an HRESULT.
    pub fn hresult(&self) -> Hresult {
        Hresult(self.code)
    }

    /// The bytes on the wire.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        encode_packet(self.serial, self.retry, self.code, &self.args)
    }

    /// Decodes exactly one whole packet (`packet` must be the packet and nothing more).
    pub fn decode(packet: &[u8]) -> Result<Frame, FrameError> {
        let mut args = Vec::new();
        let h = walk(packet, |v| args.push(v.to_variant()))?;
        Ok(Frame {
            serial: h.serial,
            retry: h.retry,
            code: h.code,
            args,
        })
    }
}

/// A packet decoded without copying: checked exactly as [`Frame::decode`] checks it, its
/// return value (the first argument) borrowed from the bytes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameView<'a> {
    /// The serial.
    pub serial: u16,
    /// The retry field.
    pub retry: u16,
    /// The function ID (request) or the HRESULT (reply).
    pub code: i32,
    /// How many arguments the packet carries.
    pub argc: u16,
    /// The first argument, if any (a reply's return value).
    pub first: Option<VariantView<'a>>,
}

impl<'a> FrameView<'a> {
    /// Decodes exactly one whole packet; allocates nothing.
    pub fn decode(packet: &'a [u8]) -> Result<FrameView<'a>, FrameError> {
        let mut first = None;
        let h = walk(packet, |v| {
            if first.is_none() {
                first = Some(v);
            }
        })?;
        Ok(FrameView {
            serial: h.serial,
            retry: h.retry,
            code: h.code,
            argc: h.argc,
            first,
        })
    }

    /// The code read as an HRESULT.
    pub fn hresult(&self) -> Hresult {
        Hresult(self.code)
    }
}

struct Header {
    serial: u16,
    retry: u16,
    code: i32,
    argc: u16,
}

/// Checks a whole packet and hands each argument, in order, to `on_arg`.
fn walk<'a>(
    packet: &'a [u8],
    mut on_arg: impl FnMut(VariantView<'a>),
) -> Result<Header, FrameError> {
    let len = packet.len();
    if len < MIN_PACKET {
        return Err(FrameError::TooShort { len });
    }
    if packet[0] != SOH {
        return Err(FrameError::BadSoh { found: packet[0] });
    }
    let declared = u32::from_le_bytes([packet[1], packet[2], packet[3], packet[4]]);
    if declared as usize != len {
        return Err(FrameError::LengthMismatch {
            declared,
            actual: len,
        });
    }
    if packet[len - 1] != EOT {
        return Err(FrameError::BadEot {
            found: packet[len - 1],
        });
    }
    let serial = u16::from_le_bytes([packet[5], packet[6]]);
    let retry = u16::from_le_bytes([packet[7], packet[8]]);
    let code = i32::from_le_bytes([packet[9], packet[10], packet[11], packet[12]]);
    let argc = u16::from_le_bytes([packet[13], packet[14]]);
    // Arguments live between the header and EOT.
    let body = &packet[..len - 1];
    let mut r = Reader::new(body, HEADER_LEN);
    // Each argument is at least a 4-byte prefix and a 6-byte VARIANT header.
    if usize::from(argc) * 10 > r.remaining() {
        return Err(FrameError::TooManyArgs {
            argc,
            remaining: r.remaining(),
        });
    }
    for index in 0..usize::from(argc) {
        let at = r.pos();
        let remaining = r.remaining();
        let declared = r
            .u32("argument length")
            .map_err(|_| FrameError::ArgLength {
                index,
                at,
                declared: 0,
                remaining,
            })?;
        if declared as usize > r.remaining() {
            return Err(FrameError::ArgLength {
                index,
                at,
                declared,
                remaining: r.remaining(),
            });
        }
        // Decode within the declared window so a VARIANT cannot read past it.
        let start = r.pos();
        let end = start + declared as usize;
        let mut inner = Reader::new(&body[..end], start);
        let v = VariantView::read(&mut inner, 0)
            .map_err(|source| FrameError::Variant { index, source })?;
        let used = inner.pos() - start;
        if used != declared as usize {
            return Err(FrameError::ArgLengthMismatch {
                index,
                declared,
                used,
            });
        }
        r.take(declared as usize, "argument")
            .map_err(|source| FrameError::Variant { index, source })?;
        on_arg(v);
    }
    if r.remaining() != 0 {
        return Err(FrameError::TrailingBytes {
            extra: r.remaining(),
        });
    }
    Ok(Header {
        serial,
        retry,
        code,
        argc,
    })
}
