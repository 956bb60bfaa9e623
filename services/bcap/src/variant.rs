//! The b-CAP VARIANT: `u16 vt`, `u32 count`, then the data (docs/bcap.md).
//!
//! Decoding never trusts a count: every length is checked against the bytes that remain
//! before anything is allocated, and nesting of `VT_ARRAY | VT_VARIANT` is bounded, so any
//! input (including a hostile one) yields either a value or a [`VariantError`].

use std::fmt;

use crate::view::VariantView;

/// VARIANT type codes (`vt`).
pub mod vt {
    /// VT_EMPTY: no data.
    pub const EMPTY: u16 = 0;
    /// VT_NULL: no data.
    pub const NULL: u16 = 1;
    /// VT_I2: i16.
    pub const I2: u16 = 2;
    /// VT_I4: i32.
    pub const I4: u16 = 3;
    /// VT_R4: f32.
    pub const R4: u16 = 4;
    /// VT_R8: f64.
    pub const R8: u16 = 5;
    /// VT_CY: currency, i64 scaled by 10 000.
    pub const CY: u16 = 6;
    /// VT_DATE: f64 days since 1899-12-30.
    pub const DATE: u16 = 7;
    /// VT_BSTR: u32 byte length, UTF-16LE text.
    pub const BSTR: u16 = 8;
    /// VT_ERROR: an i32 SCODE.
    pub const ERROR: u16 = 10;
    /// VT_BOOL: i16, true = 0xFFFF.
    pub const BOOL: u16 = 11;
    /// VT_VARIANT: only as the element type of an array.
    pub const VARIANT: u16 = 12;
    /// VT_UI1: u8.
    pub const UI1: u16 = 17;
    /// VT_UI2: u16.
    pub const UI2: u16 = 18;
    /// VT_UI4: u32.
    pub const UI4: u16 = 19;
    /// VT_I8: i64.
    pub const I8: u16 = 20;
    /// VT_UI8: u64.
    pub const UI8: u16 = 21;
    /// The array flag: `ARRAY | x` is an array of x.
    pub const ARRAY: u16 = 0x2000;
}

/// How deep `VT_ARRAY | VT_VARIANT` may nest (a top-level value is depth 0). Real traffic uses
/// at most 2 (the slvMove reply); the bound keeps hostile input from exhausting the stack.
pub const MAX_DEPTH: usize = 8;

/// One b-CAP VARIANT value.
///
/// Scalars and arrays are flat variants so callers can match them directly. `Cy` is the raw
/// 64-bit currency value (units of 1/10 000). Arrays of VT_EMPTY / VT_NULL have no element data
/// and are not supported (decoding them is a [`VariantError::UnsupportedType`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Variant {
    /// VT_EMPTY.
    Empty,
    /// VT_NULL.
    Null,
    /// VT_I2.
    I2(i16),
    /// VT_I4.
    I4(i32),
    /// VT_R4.
    R4(f32),
    /// VT_R8.
    R8(f64),
    /// VT_CY (raw, 1/10 000 units).
    Cy(i64),
    /// VT_DATE (days since 1899-12-30).
    Date(f64),
    /// VT_BSTR.
    Bstr(String),
    /// VT_ERROR.
    Error(i32),
    /// VT_BOOL.
    Bool(bool),
    /// VT_UI1.
    Ui1(u8),
    /// VT_UI2.
    Ui2(u16),
    /// VT_UI4.
    Ui4(u32),
    /// VT_I8.
    I8(i64),
    /// VT_UI8.
    Ui8(u64),
    /// VT_ARRAY | VT_I2.
    I2Array(Vec<i16>),
    /// VT_ARRAY | VT_I4.
    I4Array(Vec<i32>),
    /// VT_ARRAY | VT_R4.
    R4Array(Vec<f32>),
    /// VT_ARRAY | VT_R8.
    R8Array(Vec<f64>),
    /// VT_ARRAY | VT_CY.
    CyArray(Vec<i64>),
    /// VT_ARRAY | VT_DATE.
    DateArray(Vec<f64>),
    /// VT_ARRAY | VT_BSTR: each element is its u32 byte length then its text.
    BstrArray(Vec<String>),
    /// VT_ARRAY | VT_ERROR.
    ErrorArray(Vec<i32>),
    /// VT_ARRAY | VT_BOOL.
    BoolArray(Vec<bool>),
    /// VT_ARRAY | VT_UI1: raw bytes.
    Ui1Array(Vec<u8>),
    /// VT_ARRAY | VT_UI2.
    Ui2Array(Vec<u16>),
    /// VT_ARRAY | VT_UI4.
    Ui4Array(Vec<u32>),
    /// VT_ARRAY | VT_I8.
    I8Array(Vec<i64>),
    /// VT_ARRAY | VT_UI8.
    Ui8Array(Vec<u64>),
    /// VT_ARRAY | VT_VARIANT (0x200C): each element a full `vt, count, data`.
    VariantArray(Vec<Variant>),
}

/// A VARIANT that could not be decoded. `at` is the byte offset of the problem in the buffer
/// handed to the decoder (the whole packet when decoding a frame).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VariantError {
    /// Fewer bytes remain than the field needs.
    #[error("at byte {at}: {what} needs {needed} bytes, {remaining} remain")]
    Truncated {
        /// Offset.
        at: usize,
        /// Which field.
        what: &'static str,
        /// Bytes needed.
        needed: usize,
        /// Bytes left.
        remaining: usize,
    },
    /// The `vt` is not one b-CAP uses (or a bare VT_VARIANT, or an array of EMPTY/NULL).
    #[error("at byte {at}: unsupported VARIANT type 0x{vt:04x}")]
    UnsupportedType {
        /// Offset.
        at: usize,
        /// The type code.
        vt: u16,
    },
    /// A scalar with a count other than 1 (0 is also accepted for EMPTY and NULL).
    #[error("at byte {at}: scalar VARIANT type 0x{vt:04x} with count {count} (expected 1)")]
    BadScalarCount {
        /// Offset.
        at: usize,
        /// The type code.
        vt: u16,
        /// The count found.
        count: u32,
    },
    /// An array count that the remaining bytes cannot hold.
    #[error(
        "at byte {at}: array of type 0x{vt:04x} claims {count} elements, {remaining} bytes remain"
    )]
    CountTooLarge {
        /// Offset.
        at: usize,
        /// The type code.
        vt: u16,
        /// The count claimed.
        count: u32,
        /// Bytes left.
        remaining: usize,
    },
    /// A BSTR byte length that is odd (UTF-16 units are 2 bytes).
    #[error("at byte {at}: BSTR byte length {len} is odd")]
    OddBstrLength {
        /// Offset.
        at: usize,
        /// The length.
        len: u32,
    },
    /// A BSTR that is not valid UTF-16 (an unpaired surrogate).
    #[error("at byte {at}: BSTR is not valid UTF-16")]
    InvalidUtf16 {
        /// Offset.
        at: usize,
    },
    /// VARIANT arrays nested deeper than [`MAX_DEPTH`].
    #[error("at byte {at}: VARIANT arrays nested deeper than {max}")]
    TooDeep {
        /// Offset.
        at: usize,
        /// The bound.
        max: usize,
    },
}

/// A value that cannot be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The encoding would exceed a u32 length field.
    #[error("encoded size {len} exceeds the u32 length field")]
    TooLarge {
        /// Bytes it would take.
        len: u64,
    },
    /// VARIANT arrays nested deeper than [`MAX_DEPTH`].
    #[error("VARIANT arrays nested deeper than {max}")]
    TooDeep {
        /// The bound.
        max: usize,
    },
}

/// A bounds-checked little-endian reader over a byte slice.
#[derive(Clone)]
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// Reads `buf` from `pos`.
    pub(crate) fn new(buf: &'a [u8], pos: usize) -> Self {
        Self { buf, pos }
    }

    pub(crate) fn pos(&self) -> usize {
        self.pos
    }

    pub(crate) fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }

    pub(crate) fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], VariantError> {
        let remaining = self.remaining();
        if n > remaining {
            return Err(VariantError::Truncated {
                at: self.pos,
                what,
                needed: n,
                remaining,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// The bytes from `start` to the position.
    pub(crate) fn since(&self, start: usize) -> &'a [u8] {
        &self.buf[start.min(self.pos)..self.pos]
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], VariantError> {
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u16(&mut self, what: &'static str) -> Result<u16, VariantError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }

    pub(crate) fn u32(&mut self, what: &'static str) -> Result<u32, VariantError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
}

/// Fixed element size of a scalar type's data, `None` for EMPTY/NULL/BSTR/VARIANT/unknown.
pub(crate) fn fixed_size(vt_code: u16) -> Option<usize> {
    Some(match vt_code {
        vt::UI1 => 1,
        vt::I2 | vt::BOOL | vt::UI2 => 2,
        vt::I4 | vt::R4 | vt::ERROR | vt::UI4 => 4,
        vt::R8 | vt::CY | vt::DATE | vt::I8 | vt::UI8 => 8,
        _ => return None,
    })
}

pub(crate) fn bstr_len(s: &str) -> u64 {
    4 + 2 * s.encode_utf16().count() as u64
}

pub(crate) fn put_bstr(out: &mut Vec<u8>, s: &str) {
    let units = s.encode_utf16().count();
    // The caller checked the whole encoding against u32 first, so this cannot truncate.
    out.extend_from_slice(&((units * 2) as u32).to_le_bytes());
    for u in s.encode_utf16() {
        out.extend_from_slice(&u.to_le_bytes());
    }
}

impl Variant {
    /// The VARIANT type code.
    pub fn vt(&self) -> u16 {
        use Variant::*;
        match self {
            Empty => vt::EMPTY,
            Null => vt::NULL,
            I2(_) => vt::I2,
            I4(_) => vt::I4,
            R4(_) => vt::R4,
            R8(_) => vt::R8,
            Cy(_) => vt::CY,
            Date(_) => vt::DATE,
            Bstr(_) => vt::BSTR,
            Error(_) => vt::ERROR,
            Bool(_) => vt::BOOL,
            Ui1(_) => vt::UI1,
            Ui2(_) => vt::UI2,
            Ui4(_) => vt::UI4,
            I8(_) => vt::I8,
            Ui8(_) => vt::UI8,
            I2Array(_) => vt::ARRAY | vt::I2,
            I4Array(_) => vt::ARRAY | vt::I4,
            R4Array(_) => vt::ARRAY | vt::R4,
            R8Array(_) => vt::ARRAY | vt::R8,
            CyArray(_) => vt::ARRAY | vt::CY,
            DateArray(_) => vt::ARRAY | vt::DATE,
            BstrArray(_) => vt::ARRAY | vt::BSTR,
            ErrorArray(_) => vt::ARRAY | vt::ERROR,
            BoolArray(_) => vt::ARRAY | vt::BOOL,
            Ui1Array(_) => vt::ARRAY | vt::UI1,
            Ui2Array(_) => vt::ARRAY | vt::UI2,
            Ui4Array(_) => vt::ARRAY | vt::UI4,
            I8Array(_) => vt::ARRAY | vt::I8,
            Ui8Array(_) => vt::ARRAY | vt::UI8,
            VariantArray(_) => vt::ARRAY | vt::VARIANT,
        }
    }

    /// The element count field: 1 for scalars, the number of elements for arrays.
    pub fn count(&self) -> usize {
        use Variant::*;
        match self {
            I2Array(v) => v.len(),
            I4Array(v) | ErrorArray(v) => v.len(),
            R4Array(v) => v.len(),
            R8Array(v) | DateArray(v) => v.len(),
            CyArray(v) | I8Array(v) => v.len(),
            BstrArray(v) => v.len(),
            BoolArray(v) => v.len(),
            Ui1Array(v) => v.len(),
            Ui2Array(v) => v.len(),
            Ui4Array(v) => v.len(),
            Ui8Array(v) => v.len(),
            VariantArray(v) => v.len(),
            _ => 1,
        }
    }

    /// Bytes this value takes on the wire (`vt` and `count` included), or an error when it
    /// nests too deep or would not fit a u32 length.
    pub fn encoded_len(&self) -> Result<usize, EncodeError> {
        let len = self.len_at(0)?;
        if len > u64::from(u32::MAX) {
            return Err(EncodeError::TooLarge { len });
        }
        usize::try_from(len).map_err(|_| EncodeError::TooLarge { len })
    }

    fn len_at(&self, depth: usize) -> Result<u64, EncodeError> {
        use Variant::*;
        let data: u64 = match self {
            Empty | Null => 0,
            Bstr(s) => bstr_len(s),
            BstrArray(v) => v.iter().map(|s| bstr_len(s)).sum(),
            VariantArray(v) => {
                if depth >= MAX_DEPTH {
                    return Err(EncodeError::TooDeep { max: MAX_DEPTH });
                }
                let mut sum = 0u64;
                for e in v {
                    sum = sum.saturating_add(e.len_at(depth + 1)?);
                }
                sum
            }
            other => {
                let vtc = other.vt() & !vt::ARRAY;
                let size = fixed_size(vtc).unwrap_or(0) as u64;
                size * other.count() as u64
            }
        };
        Ok(6u64.saturating_add(data))
    }

    /// Appends the encoding to `out`. Fails (appending nothing) when the value nests too deep
    /// or does not fit a u32 length.
    pub fn encode_into(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let len = self.encoded_len()?;
        out.reserve(len);
        self.put(out);
        Ok(())
    }

    /// The encoding as a new vector.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let mut out = Vec::new();
        self.encode_into(&mut out)?;
        Ok(out)
    }

    /// Writes the value; only called after `encoded_len` succeeded (so counts fit u32).
    pub(crate) fn put(&self, out: &mut Vec<u8>) {
        use Variant::*;
        out.extend_from_slice(&self.vt().to_le_bytes());
        out.extend_from_slice(&(self.count() as u32).to_le_bytes());
        match self {
            Empty | Null => {}
            I2(x) => out.extend_from_slice(&x.to_le_bytes()),
            I4(x) | Error(x) => out.extend_from_slice(&x.to_le_bytes()),
            R4(x) => out.extend_from_slice(&x.to_le_bytes()),
            R8(x) | Date(x) => out.extend_from_slice(&x.to_le_bytes()),
            Cy(x) | I8(x) => out.extend_from_slice(&x.to_le_bytes()),
            Bstr(s) => put_bstr(out, s),
            Bool(b) => out.extend_from_slice(&bool_word(*b).to_le_bytes()),
            Ui1(x) => out.push(*x),
            Ui2(x) => out.extend_from_slice(&x.to_le_bytes()),
            Ui4(x) => out.extend_from_slice(&x.to_le_bytes()),
            Ui8(x) => out.extend_from_slice(&x.to_le_bytes()),
            I2Array(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            I4Array(v) | ErrorArray(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            R4Array(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            R8Array(v) | DateArray(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            CyArray(v) | I8Array(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            BstrArray(v) => v.iter().for_each(|s| put_bstr(out, s)),
            BoolArray(v) => v
                .iter()
                .for_each(|b| out.extend_from_slice(&bool_word(*b).to_le_bytes())),
            Ui1Array(v) => out.extend_from_slice(v),
            Ui2Array(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            Ui4Array(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            Ui8Array(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            VariantArray(v) => v.iter().for_each(|e| e.put(out)),
        }
    }

    /// Decodes one VARIANT from the start of `buf`; returns it and the bytes consumed.
    pub fn decode(buf: &[u8]) -> Result<(Variant, usize), VariantError> {
        let mut r = Reader::new(buf, 0);
        let v = Self::read(&mut r, 0)?;
        Ok((v, r.pos()))
    }

    /// Decodes one VARIANT at the reader's position: the checked view, copied.
    pub(crate) fn read(r: &mut Reader<'_>, depth: usize) -> Result<Variant, VariantError> {
        VariantView::read(r, depth).map(|v| v.to_variant())
    }

    // ---- convenience views -------------------------------------------------------------

    /// An integer view of I2, I4, UI1, UI2, UI4 (when it fits i32), BOOL (-1 / 0) and I8/UI8
    /// (when it fits).
    pub fn as_i32(&self) -> Option<i32> {
        match *self {
            Variant::I2(x) => Some(i32::from(x)),
            Variant::I4(x) => Some(x),
            Variant::Ui1(x) => Some(i32::from(x)),
            Variant::Ui2(x) => Some(i32::from(x)),
            Variant::Ui4(x) => i32::try_from(x).ok(),
            Variant::I8(x) => i32::try_from(x).ok(),
            Variant::Ui8(x) => i32::try_from(x).ok(),
            Variant::Bool(b) => Some(if b { -1 } else { 0 }),
            _ => None,
        }
    }

    /// A handle: VT_I4 (DENSO's Python/C clients) or VT_UI4 (its ROS driver), bit-for-bit.
    pub fn as_handle(&self) -> Option<u32> {
        match *self {
            Variant::I4(x) => Some(x as u32),
            Variant::Ui4(x) => Some(x),
            _ => None,
        }
    }

    /// A float view of any numeric scalar.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Variant::R4(x) => Some(f64::from(x)),
            Variant::R8(x) => Some(x),
            Variant::I2(x) => Some(f64::from(x)),
            Variant::I4(x) => Some(f64::from(x)),
            Variant::Ui1(x) => Some(f64::from(x)),
            Variant::Ui2(x) => Some(f64::from(x)),
            Variant::Ui4(x) => Some(f64::from(x)),
            _ => None,
        }
    }

    /// A numeric-array view: R4, R8, I2, I4 arrays, and VARIANT arrays of numeric scalars
    /// (DENSO's Python client sends a list mixing floats and ints that way).
    pub fn as_f64_vec(&self) -> Option<Vec<f64>> {
        match self {
            Variant::R8Array(v) => Some(v.clone()),
            Variant::R4Array(v) => Some(v.iter().map(|&x| f64::from(x)).collect()),
            Variant::I4Array(v) => Some(v.iter().map(|&x| f64::from(x)).collect()),
            Variant::I2Array(v) => Some(v.iter().map(|&x| f64::from(x)).collect()),
            Variant::VariantArray(v) => v.iter().map(Variant::as_f64).collect(),
            _ => None,
        }
    }

    /// An integer-array view: I4, I2, UI4 arrays and VARIANT arrays of integer scalars; a single
    /// integer scalar is a one-element array.
    pub fn as_i32_vec(&self) -> Option<Vec<i32>> {
        match self {
            Variant::I4Array(v) => Some(v.clone()),
            Variant::I2Array(v) => Some(v.iter().map(|&x| i32::from(x)).collect()),
            Variant::Ui4Array(v) => v.iter().map(|&x| i32::try_from(x).ok()).collect(),
            Variant::VariantArray(v) => v.iter().map(Variant::as_i32).collect(),
            other => other.as_i32().map(|x| vec![x]),
        }
    }

    /// The text of a BSTR.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Variant::Bstr(s) => Some(s),
            _ => None,
        }
    }

    /// A boolean view: BOOL, or any integer (non-zero = true).
    pub fn as_bool(&self) -> Option<bool> {
        match self {
            Variant::Bool(b) => Some(*b),
            other => other.as_i32().map(|x| x != 0),
        }
    }

    /// A short description for error messages (`VT_ARRAY|VT_R8[7]`).
    pub fn describe(&self) -> String {
        let base = self.vt() & !vt::ARRAY;
        let name = type_name(base);
        if self.vt() & vt::ARRAY != 0 {
            format!("VT_ARRAY|{name}[{}]", self.count())
        } else {
            name.to_string()
        }
    }
}

fn bool_word(b: bool) -> i16 {
    if b { -1 } else { 0 }
}

pub(crate) fn scalar_from(vtc: u16, r: &mut Reader<'_>) -> Result<Variant, VariantError> {
    let size = fixed_size(vtc).unwrap_or(0);
    let b = r.take(size, "scalar data")?;
    let mut a8 = [0u8; 8];
    a8[..size].copy_from_slice(b);
    let a2 = [a8[0], a8[1]];
    let a4 = [a8[0], a8[1], a8[2], a8[3]];
    Ok(match vtc {
        vt::I2 => Variant::I2(i16::from_le_bytes(a2)),
        vt::I4 => Variant::I4(i32::from_le_bytes(a4)),
        vt::R4 => Variant::R4(f32::from_le_bytes(a4)),
        vt::R8 => Variant::R8(f64::from_le_bytes(a8)),
        vt::CY => Variant::Cy(i64::from_le_bytes(a8)),
        vt::DATE => Variant::Date(f64::from_le_bytes(a8)),
        vt::ERROR => Variant::Error(i32::from_le_bytes(a4)),
        vt::BOOL => Variant::Bool(i16::from_le_bytes(a2) != 0),
        vt::UI1 => Variant::Ui1(a8[0]),
        vt::UI2 => Variant::Ui2(u16::from_le_bytes(a2)),
        vt::UI4 => Variant::Ui4(u32::from_le_bytes(a4)),
        vt::I8 => Variant::I8(i64::from_le_bytes(a8)),
        vt::UI8 => Variant::Ui8(u64::from_le_bytes(a8)),
        _ => {
            return Err(VariantError::UnsupportedType {
                at: r.pos(),
                vt: vtc,
            });
        }
    })
}

/// The name of a (non-array) VARIANT type code.
pub fn type_name(vt_code: u16) -> &'static str {
    match vt_code {
        vt::EMPTY => "VT_EMPTY",
        vt::NULL => "VT_NULL",
        vt::I2 => "VT_I2",
        vt::I4 => "VT_I4",
        vt::R4 => "VT_R4",
        vt::R8 => "VT_R8",
        vt::CY => "VT_CY",
        vt::DATE => "VT_DATE",
        vt::BSTR => "VT_BSTR",
        vt::ERROR => "VT_ERROR",
        vt::BOOL => "VT_BOOL",
        vt::VARIANT => "VT_VARIANT",
        vt::UI1 => "VT_UI1",
        vt::UI2 => "VT_UI2",
        vt::UI4 => "VT_UI4",
        vt::I8 => "VT_I8",
        vt::UI8 => "VT_UI8",
        _ => "VT_?",
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Variant::Bstr(s) => write!(f, "{:?}", s),
            Variant::R8Array(v) => write!(f, "{v:?}"),
            Variant::R4Array(v) => write!(f, "{v:?}"),
            Variant::I4Array(v) => write!(f, "{v:?}"),
            other => write!(f, "{other:?}"),
        }
    }
}

impl From<&str> for Variant {
    fn from(s: &str) -> Self {
        Variant::Bstr(s.to_owned())
    }
}

impl From<String> for Variant {
    fn from(s: String) -> Self {
        Variant::Bstr(s)
    }
}

impl From<i32> for Variant {
    fn from(x: i32) -> Self {
        Variant::I4(x)
    }
}

impl From<f64> for Variant {
    fn from(x: f64) -> Self {
        Variant::R8(x)
    }
}

impl From<bool> for Variant {
    fn from(b: bool) -> Self {
        Variant::Bool(b)
    }
}

impl From<Vec<f64>> for Variant {
    fn from(v: Vec<f64>) -> Self {
        Variant::R8Array(v)
    }
}
