//! Request arguments borrowed from the caller, so a hot path sends a pose or a command name
//! without building a [`Variant`] (which owns its array or text). An [`Arg`] encodes to the
//! same bytes as the [`Variant`] it stands for.

use crate::variant::{EncodeError, Variant, bstr_len, put_bstr, vt};

/// A value that can be written as one packet argument.
pub trait WireValue {
    /// Bytes it takes on the wire (`vt` and `count` included), or why it cannot be encoded.
    fn wire_len(&self) -> Result<usize, EncodeError>;
    /// Appends it; only called after [`WireValue::wire_len`] succeeded.
    fn put_wire(&self, out: &mut Vec<u8>);
}

impl WireValue for Variant {
    fn wire_len(&self) -> Result<usize, EncodeError> {
        self.encoded_len()
    }
    fn put_wire(&self, out: &mut Vec<u8>) {
        self.put(out);
    }
}

/// One argument, borrowed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arg<'a> {
    /// Any value.
    Value(&'a Variant),
    /// VT_I4 (as [`Variant::I4`]).
    I4(i32),
    /// VT_UI4 (as [`Variant::Ui4`]).
    Ui4(u32),
    /// VT_BSTR (as [`Variant::Bstr`]).
    Bstr(&'a str),
    /// VT_ARRAY | VT_R8 (as [`Variant::R8Array`]).
    R8Array(&'a [f64]),
}

/// A length that must fit the u32 length field.
fn fits(len: u64) -> Result<usize, EncodeError> {
    if len > u64::from(u32::MAX) {
        return Err(EncodeError::TooLarge { len });
    }
    usize::try_from(len).map_err(|_| EncodeError::TooLarge { len })
}

fn put_header(out: &mut Vec<u8>, vt_code: u16, count: usize) {
    out.extend_from_slice(&vt_code.to_le_bytes());
    out.extend_from_slice(&(count as u32).to_le_bytes());
}

impl WireValue for Arg<'_> {
    fn wire_len(&self) -> Result<usize, EncodeError> {
        match *self {
            Arg::Value(v) => v.encoded_len(),
            Arg::I4(_) | Arg::Ui4(_) => Ok(10),
            Arg::Bstr(s) => fits(6 + bstr_len(s)),
            Arg::R8Array(v) => fits(6 + 8 * v.len() as u64),
        }
    }

    fn put_wire(&self, out: &mut Vec<u8>) {
        match *self {
            Arg::Value(v) => v.put(out),
            Arg::I4(x) => {
                put_header(out, vt::I4, 1);
                out.extend_from_slice(&x.to_le_bytes());
            }
            Arg::Ui4(x) => {
                put_header(out, vt::UI4, 1);
                out.extend_from_slice(&x.to_le_bytes());
            }
            Arg::Bstr(s) => {
                put_header(out, vt::BSTR, 1);
                put_bstr(out, s);
            }
            Arg::R8Array(v) => {
                put_header(out, vt::ARRAY | vt::R8, v.len());
                v.iter()
                    .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bytes(a: &dyn WireValue) -> Vec<u8> {
        let mut out = Vec::new();
        let n = a.wire_len().unwrap();
        a.put_wire(&mut out);
        assert_eq!(out.len(), n);
        out
    }

    #[test]
    fn each_argument_encodes_as_the_variant_it_stands_for() {
        let pose = [1.5, -2.25, 3.0, 180.0, -0.0, f64::NAN, 5.0];
        let pairs: [(Arg<'_>, Variant); 7] = [
            (Arg::I4(-7), Variant::I4(-7)),
            (Arg::Ui4(0xFFFF_FFFE), Variant::Ui4(0xFFFF_FFFE)),
            (Arg::Bstr("slvMove"), Variant::Bstr("slvMove".into())),
            (Arg::Bstr(""), Variant::Bstr(String::new())),
            (Arg::Bstr("Ω P0"), Variant::Bstr("Ω P0".into())),
            (Arg::R8Array(&pose), Variant::R8Array(pose.to_vec())),
            (Arg::R8Array(&[]), Variant::R8Array(Vec::new())),
        ];
        for (arg, value) in &pairs {
            assert_eq!(bytes(arg), value.encode().unwrap(), "{value:?}");
            assert_eq!(bytes(&Arg::Value(value)), value.encode().unwrap());
        }
    }
}
