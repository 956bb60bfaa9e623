//! OpenIGTLink messages on the wire: the 58-byte header, the version 2 extended header, the
//! TRANSFORM and STATUS contents; an encoder and a decoder that names what was wrong.
//!
//! Layout (big-endian throughout; docs/slicer.md restates it):
//! `VERSION u16, TYPE char[12], DEVICE_NAME char[20], TIMESTAMP u64, BODY_SIZE u64,
//! CRC u64` (CRC-64 of the body, [`crate::crc`]), then the body. A header version 1 body is
//! the content alone; a version 2 body is the extended header (`EXT_HEADER_SIZE u16 = 12,
//! METADATA_HEADER_SIZE u16, METADATA_SIZE u32, MESSAGE_ID u32`), the content, then the
//! metadata (its header starts with `INDEX_COUNT u16`). dynreg writes version 2 with no
//! metadata entries (an index count of 0, as the OpenIGTLink library writes it), and version
//! 1 to a client until it sends version 2 ([`crate::frame`]); it reads both versions,
//! skipping metadata.
//!
//! The CRC covers the body only: a corrupted device name or timestamp cannot be detected
//! by anyone, only seen (the decoded message differs). Everything else that is wrong is one
//! [`DecodeError`].

use crate::crc::crc64;

/// Bytes of the header.
pub const HEADER_SIZE: usize = 58;
/// Bytes of the version 2 extended header.
pub const EXT_HEADER_SIZE: usize = 12;
/// Longest type name.
pub const TYPE_LEN: usize = 12;
/// Longest device name.
pub const DEVICE_LEN: usize = 20;
/// Bytes of a TRANSFORM content: 12 float32.
pub const TRANSFORM_SIZE: usize = 48;
/// Bytes of a STATUS content before its message: code, subcode, error name.
pub const STATUS_FIXED_SIZE: usize = 2 + 8 + 20;
/// Longest STATUS error name.
pub const ERROR_NAME_LEN: usize = 20;

/// A device or error name: 0 to `N` bytes of printable ASCII (OpenIGTLink's names are
/// NUL-padded character arrays).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Default)]
pub struct Name<const N: usize>(String);

/// A device name (`DEVICE_NAME`, 20 bytes).
pub type DeviceName = Name<DEVICE_LEN>;

/// A name that cannot be sent.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{name:?}: expected at most {max} characters of printable ASCII")]
pub struct NameError {
    /// The name refused.
    pub name: String,
    /// The longest allowed.
    pub max: usize,
}

impl<const N: usize> Name<N> {
    /// A name, if it is at most `N` printable ASCII characters.
    pub fn new(name: &str) -> Result<Self, NameError> {
        if name.len() <= N && name.bytes().all(|b| (0x20..0x7f).contains(&b)) {
            Ok(Self(name.to_owned()))
        } else {
            Err(NameError {
                name: name.to_owned(),
                max: N,
            })
        }
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl<const N: usize> core::fmt::Display for Name<N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A STATUS content.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    /// `CODE`: 1 OK, 0 invalid, 2 unknown error, ... (see [`crate::status`]).
    pub code: u16,
    /// `SUBCODE`: device-specific (dynreg: the gate's reason bits).
    pub subcode: i64,
    /// `ERROR_NAME` (dynreg: the gate's state).
    pub error_name: Name<ERROR_NAME_LEN>,
    /// `STATUS_MESSAGE` without its terminating NUL (no NUL inside).
    pub message: String,
}

/// What a message carries.
#[derive(Debug, Clone, PartialEq)]
pub enum Content {
    /// `TRANSFORM`: the upper 3×4 of a homogeneous matrix, column by column:
    /// `R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ`.
    Transform([f32; 12]),
    /// `STATUS`.
    Status(Status),
    /// Any other type (`GET_TRANS`, `STRING`, ...): read whole and CRC-checked, not
    /// interpreted.
    Other {
        /// The type name.
        type_name: Name<TYPE_LEN>,
        /// The content bytes.
        content: Vec<u8>,
    },
}

impl Content {
    /// The `TYPE` field of the header.
    pub fn type_name(&self) -> &str {
        match self {
            Content::Transform(_) => "TRANSFORM",
            Content::Status(_) => "STATUS",
            Content::Other { type_name, .. } => type_name.as_str(),
        }
    }
}

/// One OpenIGTLink message.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Header version: 1 (no extended header) or 2.
    pub version: u16,
    /// `DEVICE_NAME`.
    pub device: DeviceName,
    /// `TIMESTAMP`: seconds since 1970 in the high 32 bits, the fraction of a second
    /// (× 2⁻³²) in the low 32 bits; 0 = none. See [`timestamp_from_unix_ns`].
    pub timestamp: u64,
    /// `MESSAGE_ID` of the extended header (0 in version 1). dynreg puts the low 32 bits of
    /// the sample's `seq` there, so a message can be matched with the recording.
    pub message_id: u32,
    /// The content.
    pub content: Content,
}

/// A message that cannot be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// Only header versions 1 and 2 are written.
    #[error("header version {0}: only 1 and 2 are written")]
    Version(u16),
    /// A STATUS message contains a NUL (it would end the message early).
    #[error("STATUS message contains a NUL byte")]
    StatusNul,
}

/// Why bytes are not an OpenIGTLink message.
///
/// [`DecodeError::is_framing`] tells the two kinds apart: a framing error leaves a stream
/// without a trustworthy next message boundary; any other error is about one whole message
/// with a valid CRC, which a stream can skip.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Not all of the message is there (yet): a stream waits for more, a datagram is cut.
    #[error("incomplete message: {needed} bytes needed, {have} present")]
    Incomplete {
        /// Bytes the message needs (the header's 58 until the header is whole).
        needed: u64,
        /// Bytes present.
        have: usize,
    },
    /// The header's `VERSION` is neither 1 nor 2.
    #[error("header: version {0} (expected 1 or 2)")]
    Version(u16),
    /// The `TYPE` field is empty or not NUL-padded printable ASCII.
    #[error("header: the type name is empty or not NUL-padded printable ASCII")]
    TypeName,
    /// The `DEVICE_NAME` field is not NUL-padded printable ASCII.
    #[error("header: the device name is not NUL-padded printable ASCII")]
    DeviceName,
    /// `BODY_SIZE` exceeds what this reader accepts.
    #[error("header: a body of {size} bytes exceeds the limit of {max}")]
    BodyTooLarge {
        /// The header's body size.
        size: u64,
        /// The limit.
        max: u64,
    },
    /// The body's CRC-64 is not the header's.
    #[error("CRC-64 mismatch: the header says {header:016x}, the body gives {body:016x}")]
    Crc {
        /// The header's `CRC`.
        header: u64,
        /// Computed over the body received.
        body: u64,
    },
    /// A version 2 extended header that does not fit its body.
    #[error("extended header: {0}")]
    ExtendedHeader(&'static str),
    /// A content of the wrong size for its type.
    #[error("{type_name} content of {found} bytes (expected {expected})")]
    ContentSize {
        /// The type.
        type_name: &'static str,
        /// The size it must have (a STATUS: at least).
        expected: usize,
        /// Its size.
        found: usize,
    },
    /// A STATUS whose `ERROR_NAME` is not NUL-padded printable ASCII.
    #[error("STATUS error name is not NUL-padded printable ASCII")]
    StatusErrorName,
    /// A STATUS whose message has no terminating NUL.
    #[error("STATUS message has no terminating NUL")]
    StatusUnterminated,
}

impl DecodeError {
    /// True when the stream's next message boundary is lost (or not yet there:
    /// `Incomplete`): the version, type or body size cannot be trusted, or the CRC failed.
    pub fn is_framing(&self) -> bool {
        matches!(
            self,
            DecodeError::Incomplete { .. }
                | DecodeError::Version(_)
                | DecodeError::TypeName
                | DecodeError::BodyTooLarge { .. }
                | DecodeError::Crc { .. }
        )
    }
}

/// The OpenIGTLink timestamp of a Unix time in ns.
pub fn timestamp_from_unix_ns(unix_ns: u64) -> u64 {
    let secs = unix_ns / 1_000_000_000;
    let nanos = unix_ns % 1_000_000_000;
    // The fraction × 2⁻³² of a second, rounded down.
    let frac = (nanos << 32) / 1_000_000_000;
    (secs.min(u64::from(u32::MAX)) << 32) | frac
}

/// The Unix time in ns of an OpenIGTLink timestamp.
pub fn unix_ns_from_timestamp(timestamp: u64) -> u64 {
    let secs = timestamp >> 32;
    let frac = timestamp & 0xffff_ffff;
    secs * 1_000_000_000 + ((frac * 1_000_000_000) >> 32)
}

fn put_name(out: &mut Vec<u8>, name: &str, len: usize) {
    let start = out.len();
    out.extend_from_slice(name.as_bytes());
    out.resize(start + len, 0);
}

fn content_bytes(content: &Content) -> Result<Vec<u8>, EncodeError> {
    Ok(match content {
        Content::Transform(m) => m.iter().flat_map(|v| v.to_be_bytes()).collect(),
        Content::Status(s) => {
            if s.message.contains('\0') {
                return Err(EncodeError::StatusNul);
            }
            let mut out = Vec::with_capacity(STATUS_FIXED_SIZE + s.message.len() + 1);
            out.extend_from_slice(&s.code.to_be_bytes());
            out.extend_from_slice(&s.subcode.to_be_bytes());
            put_name(&mut out, s.error_name.as_str(), ERROR_NAME_LEN);
            out.extend_from_slice(s.message.as_bytes());
            out.push(0);
            out
        }
        Content::Other { content, .. } => content.clone(),
    })
}

/// The message's bytes: header and body.
pub fn encode(message: &Message) -> Result<Vec<u8>, EncodeError> {
    let content = content_bytes(&message.content)?;
    let mut body = Vec::with_capacity(EXT_HEADER_SIZE + content.len() + 2);
    match message.version {
        1 => body.extend_from_slice(&content),
        2 => {
            // No metadata entries: the metadata header is the index count alone.
            body.extend_from_slice(&(EXT_HEADER_SIZE as u16).to_be_bytes());
            body.extend_from_slice(&2u16.to_be_bytes());
            body.extend_from_slice(&0u32.to_be_bytes());
            body.extend_from_slice(&message.message_id.to_be_bytes());
            body.extend_from_slice(&content);
            body.extend_from_slice(&0u16.to_be_bytes());
        }
        v => return Err(EncodeError::Version(v)),
    }
    let mut out = Vec::with_capacity(HEADER_SIZE + body.len());
    out.extend_from_slice(&message.version.to_be_bytes());
    put_name(&mut out, message.content.type_name(), TYPE_LEN);
    put_name(&mut out, message.device.as_str(), DEVICE_LEN);
    out.extend_from_slice(&message.timestamp.to_be_bytes());
    out.extend_from_slice(&(body.len() as u64).to_be_bytes());
    out.extend_from_slice(&crc64(&body).to_be_bytes());
    out.extend_from_slice(&body);
    Ok(out)
}

/// A NUL-padded field: printable ASCII up to the first NUL, only NULs after it.
fn read_name(field: &[u8]) -> Option<String> {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    let (name, pad) = field.split_at(end);
    (name.iter().all(|b| (0x20..0x7f).contains(b)) && pad.iter().all(|&b| b == 0))
        .then(|| String::from_utf8_lossy(name).into_owned())
}

fn be_u16(b: &[u8], at: usize) -> u16 {
    u16::from_be_bytes([b[at], b[at + 1]])
}

fn be_u32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn be_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_be_bytes(a)
}

/// The header's fields, checked (version, names, body size), before the body is there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// `VERSION`.
    pub version: u16,
    /// `TYPE`.
    pub type_name: String,
    /// `DEVICE_NAME`, when it is NUL-padded printable ASCII (checked by [`decode`] after
    /// the CRC, so that a stream can skip a whole message it cannot read).
    pub device: Option<String>,
    /// `TIMESTAMP`.
    pub timestamp: u64,
    /// `BODY_SIZE`.
    pub body_size: u64,
    /// `CRC`.
    pub crc: u64,
}

/// Reads and checks a header from the first [`HEADER_SIZE`] bytes of `bytes`, accepting
/// bodies of at most `max_body` bytes.
pub fn decode_header(bytes: &[u8], max_body: u64) -> Result<Header, DecodeError> {
    if bytes.len() < HEADER_SIZE {
        return Err(DecodeError::Incomplete {
            needed: HEADER_SIZE as u64,
            have: bytes.len(),
        });
    }
    let version = be_u16(bytes, 0);
    if version != 1 && version != 2 {
        return Err(DecodeError::Version(version));
    }
    let type_name = read_name(&bytes[2..14])
        .filter(|t| !t.is_empty())
        .ok_or(DecodeError::TypeName)?;
    let device = read_name(&bytes[14..34]);
    let body_size = be_u64(bytes, 42);
    if body_size > max_body {
        return Err(DecodeError::BodyTooLarge {
            size: body_size,
            max: max_body,
        });
    }
    Ok(Header {
        version,
        type_name,
        device,
        timestamp: be_u64(bytes, 34),
        body_size,
        crc: be_u64(bytes, 50),
    })
}

/// Decodes the message at the start of `bytes`; returns it and how many bytes it took.
/// A message of an unknown type is returned as [`Content::Other`]: a stream skips it
/// without losing its place.
pub fn decode(bytes: &[u8], max_body: u64) -> Result<(Message, usize), DecodeError> {
    let header = decode_header(bytes, max_body)?;
    let total = HEADER_SIZE as u64 + header.body_size;
    if (bytes.len() as u64) < total {
        return Err(DecodeError::Incomplete {
            needed: total,
            have: bytes.len(),
        });
    }
    let total = total as usize;
    let body = &bytes[HEADER_SIZE..total];
    let crc = crc64(body);
    if crc != header.crc {
        return Err(DecodeError::Crc {
            header: header.crc,
            body: crc,
        });
    }
    let device = header.device.ok_or(DecodeError::DeviceName)?;
    let (content, message_id) = match header.version {
        2 => {
            if body.len() < EXT_HEADER_SIZE {
                return Err(DecodeError::ExtendedHeader("body shorter than 12 bytes"));
            }
            let ext = usize::from(be_u16(body, 0));
            let meta_header = usize::from(be_u16(body, 2));
            let meta = be_u32(body, 4) as usize;
            if ext < EXT_HEADER_SIZE {
                return Err(DecodeError::ExtendedHeader("EXT_HEADER_SIZE below 12"));
            }
            let end = ext
                .checked_add(meta_header)
                .and_then(|n| n.checked_add(meta))
                .filter(|&n| n <= body.len())
                .map(|n| body.len() - (n - ext))
                .ok_or(DecodeError::ExtendedHeader(
                    "the extended header and metadata exceed the body",
                ))?;
            (&body[ext..end], be_u32(body, 8))
        }
        _ => (body, 0),
    };
    let content = match header.type_name.as_str() {
        "TRANSFORM" => {
            if content.len() != TRANSFORM_SIZE {
                return Err(DecodeError::ContentSize {
                    type_name: "TRANSFORM",
                    expected: TRANSFORM_SIZE,
                    found: content.len(),
                });
            }
            let mut m = [0f32; 12];
            for (i, v) in m.iter_mut().enumerate() {
                *v = f32::from_bits(be_u32(content, 4 * i));
            }
            Content::Transform(m)
        }
        "STATUS" => Content::Status(decode_status(content)?),
        other => Content::Other {
            // Checked by decode_header.
            type_name: Name(other.to_owned()),
            content: content.to_vec(),
        },
    };
    Ok((
        Message {
            version: header.version,
            device: Name(device),
            timestamp: header.timestamp,
            message_id,
            content,
        },
        total,
    ))
}

fn decode_status(content: &[u8]) -> Result<Status, DecodeError> {
    if content.len() < STATUS_FIXED_SIZE + 1 {
        return Err(DecodeError::ContentSize {
            type_name: "STATUS",
            expected: STATUS_FIXED_SIZE + 1,
            found: content.len(),
        });
    }
    let error_name = read_name(&content[10..30]).ok_or(DecodeError::StatusErrorName)?;
    let text = &content[STATUS_FIXED_SIZE..];
    let end = text
        .iter()
        .position(|&b| b == 0)
        .ok_or(DecodeError::StatusUnterminated)?;
    Ok(Status {
        code: be_u16(content, 0),
        subcode: be_u64(content, 2) as i64,
        error_name: Name(error_name),
        message: String::from_utf8_lossy(&text[..end]).into_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_transform_has_the_documented_layout() {
        let m = Message {
            version: 2,
            device: Name::new("ImplantTarget").unwrap(),
            timestamp: 0x0102_0304_0506_0708,
            message_id: 7,
            content: Content::Transform([
                1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 10.0, 20.0, 30.0,
            ]),
        };
        let bytes = encode(&m).unwrap();
        assert_eq!(
            bytes.len(),
            HEADER_SIZE + EXT_HEADER_SIZE + TRANSFORM_SIZE + 2
        );
        assert_eq!(&bytes[0..2], &[0, 2]);
        assert_eq!(&bytes[2..14], b"TRANSFORM\0\0\0");
        assert_eq!(&bytes[14..34], b"ImplantTarget\0\0\0\0\0\0\0");
        assert_eq!(
            be_u64(&bytes, 42),
            (EXT_HEADER_SIZE + TRANSFORM_SIZE + 2) as u64
        );
        assert_eq!(be_u64(&bytes, 50), crc64(&bytes[HEADER_SIZE..]));
        // Extended header: 12, metadata header 2 (the index count), metadata 0, id 7.
        assert_eq!(&bytes[58..70], &[0, 12, 0, 2, 0, 0, 0, 0, 0, 0, 0, 7]);
        // TX is the tenth float.
        assert_eq!(&bytes[70 + 36..70 + 40], &10.0f32.to_be_bytes());
        assert_eq!(&bytes[bytes.len() - 2..], &[0, 0]);
        assert_eq!(decode(&bytes, 1024).unwrap(), (m, bytes.len()));
    }

    #[test]
    fn timestamps_carry_seconds_and_the_fraction() {
        let t = timestamp_from_unix_ns(1_700_000_000_500_000_000);
        assert_eq!(t >> 32, 1_700_000_000);
        assert_eq!(t & 0xffff_ffff, 1 << 31);
        let back = unix_ns_from_timestamp(t);
        assert!(back.abs_diff(1_700_000_000_500_000_000) <= 1);
    }

    #[test]
    fn names_are_checked_where_they_are_made() {
        assert!(DeviceName::new("ImplantPlan").is_ok());
        assert!(DeviceName::new("a-name-of-21-letters!").is_err());
        assert!(DeviceName::new("Ümlaut").is_err());
        assert!(DeviceName::new("tab\t").is_err());
    }
}
