//! A decoded VARIANT that borrows the packet: the one place decoding checks a VARIANT, so a
//! reply can be read without allocating ([`VariantView`]) and an owned [`Variant`] is the
//! view copied ([`VariantView::to_variant`]): both accept and refuse exactly the same bytes.

use crate::variant::{MAX_DEPTH, Reader, Variant, VariantError, fixed_size, scalar_from, vt};

/// One VARIANT as it lies in a packet, checked (every count, BSTR and nesting as
/// [`Variant::decode`] checks them) but not copied.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VariantView<'a> {
    /// A scalar other than BSTR (such a [`Variant`] owns no memory).
    Scalar(ScalarValue),
    /// VT_BSTR: the UTF-16LE text (checked to be valid UTF-16).
    Bstr(&'a [u8]),
    /// An array of fixed-size elements: the element type and the little-endian data.
    Fixed {
        /// The element type code (without VT_ARRAY).
        elem: u16,
        /// The element count.
        count: usize,
        /// `count` × the element size bytes.
        data: &'a [u8],
    },
    /// VT_ARRAY | VT_BSTR: `count` × (u32 byte length, text), each checked.
    BstrArray {
        /// The element count.
        count: usize,
        /// The elements' bytes.
        data: &'a [u8],
    },
    /// VT_ARRAY | VT_VARIANT: `count` whole VARIANTs, each checked at `depth + 1`.
    VariantArray {
        /// The element count.
        count: usize,
        /// The elements' bytes.
        data: &'a [u8],
        /// This array's nesting depth (a top-level value is 0).
        depth: usize,
    },
}

/// A scalar [`Variant`] (never BSTR nor an array), so a view can hold it by value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalarValue(Scalar);

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    Empty,
    Null,
    I2(i16),
    I4(i32),
    R4(f32),
    R8(f64),
    Cy(i64),
    Date(f64),
    Error(i32),
    Bool(bool),
    Ui1(u8),
    Ui2(u16),
    Ui4(u32),
    I8(i64),
    Ui8(u64),
}

impl ScalarValue {
    /// From a scalar variant; `None` for BSTR and arrays (which own memory).
    fn of(v: &Variant) -> Option<ScalarValue> {
        Some(ScalarValue(match *v {
            Variant::Empty => Scalar::Empty,
            Variant::Null => Scalar::Null,
            Variant::I2(x) => Scalar::I2(x),
            Variant::I4(x) => Scalar::I4(x),
            Variant::R4(x) => Scalar::R4(x),
            Variant::R8(x) => Scalar::R8(x),
            Variant::Cy(x) => Scalar::Cy(x),
            Variant::Date(x) => Scalar::Date(x),
            Variant::Error(x) => Scalar::Error(x),
            Variant::Bool(x) => Scalar::Bool(x),
            Variant::Ui1(x) => Scalar::Ui1(x),
            Variant::Ui2(x) => Scalar::Ui2(x),
            Variant::Ui4(x) => Scalar::Ui4(x),
            Variant::I8(x) => Scalar::I8(x),
            Variant::Ui8(x) => Scalar::Ui8(x),
            _ => return None,
        }))
    }

    /// The value as a [`Variant`] (allocation-free: scalars own nothing).
    pub fn variant(self) -> Variant {
        match self.0 {
            Scalar::Empty => Variant::Empty,
            Scalar::Null => Variant::Null,
            Scalar::I2(x) => Variant::I2(x),
            Scalar::I4(x) => Variant::I4(x),
            Scalar::R4(x) => Variant::R4(x),
            Scalar::R8(x) => Variant::R8(x),
            Scalar::Cy(x) => Variant::Cy(x),
            Scalar::Date(x) => Variant::Date(x),
            Scalar::Error(x) => Variant::Error(x),
            Scalar::Bool(x) => Variant::Bool(x),
            Scalar::Ui1(x) => Variant::Ui1(x),
            Scalar::Ui2(x) => Variant::Ui2(x),
            Scalar::Ui4(x) => Variant::Ui4(x),
            Scalar::I8(x) => Variant::I8(x),
            Scalar::Ui8(x) => Variant::Ui8(x),
        }
    }
}

/// Reads a BSTR (u32 byte length, UTF-16LE) and checks it; returns the text's bytes.
fn read_bstr<'a>(r: &mut Reader<'a>) -> Result<&'a [u8], VariantError> {
    let at = r.pos();
    let len = r.u32("BSTR byte length")?;
    if len % 2 != 0 {
        return Err(VariantError::OddBstrLength { at, len });
    }
    let bytes = r.take(len as usize, "BSTR text")?;
    if char::decode_utf16(utf16_units(bytes)).any(|c| c.is_err()) {
        return Err(VariantError::InvalidUtf16 { at });
    }
    Ok(bytes)
}

fn utf16_units(bytes: &[u8]) -> impl Iterator<Item = u16> + '_ {
    bytes
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
}

/// Text of a BSTR already checked by [`read_bstr`].
fn bstr_text(bytes: &[u8]) -> String {
    char::decode_utf16(utf16_units(bytes))
        .map(|c| c.unwrap_or(char::REPLACEMENT_CHARACTER))
        .collect()
}

impl VariantView<'static> {
    /// VT_EMPTY.
    pub const EMPTY: VariantView<'static> = VariantView::Scalar(ScalarValue(Scalar::Empty));
}

impl<'a> VariantView<'a> {
    /// Decodes one VARIANT from the start of `buf`; returns it and the bytes consumed.
    pub fn decode(buf: &'a [u8]) -> Result<(VariantView<'a>, usize), VariantError> {
        let mut r = Reader::new(buf, 0);
        let v = Self::read(&mut r, 0)?;
        Ok((v, r.pos()))
    }

    /// Decodes one VARIANT at the reader's position (`depth`: its nesting).
    pub(crate) fn read(r: &mut Reader<'a>, depth: usize) -> Result<VariantView<'a>, VariantError> {
        let at = r.pos();
        let vtc = r.u16("VARIANT type")?;
        let count = r.u32("VARIANT count")?;
        if vtc & vt::ARRAY != 0 {
            Self::read_array(r, at, vtc, count, depth)
        } else {
            Self::read_scalar(r, at, vtc, count)
        }
    }

    fn read_scalar(
        r: &mut Reader<'a>,
        at: usize,
        vtc: u16,
        count: u32,
    ) -> Result<VariantView<'a>, VariantError> {
        let empty_like = vtc == vt::EMPTY || vtc == vt::NULL;
        let known = empty_like || vtc == vt::BSTR || fixed_size(vtc).is_some();
        if !known {
            return Err(VariantError::UnsupportedType { at, vt: vtc });
        }
        if count != 1 && !(empty_like && count == 0) {
            return Err(VariantError::BadScalarCount { at, vt: vtc, count });
        }
        let scalar = match vtc {
            vt::EMPTY => Variant::Empty,
            vt::NULL => Variant::Null,
            vt::BSTR => return Ok(VariantView::Bstr(read_bstr(r)?)),
            _ => scalar_from(vtc, r)?,
        };
        match ScalarValue::of(&scalar) {
            Some(s) => Ok(VariantView::Scalar(s)),
            None => Err(VariantError::UnsupportedType { at, vt: vtc }),
        }
    }

    fn read_array(
        r: &mut Reader<'a>,
        at: usize,
        vtc: u16,
        count: u32,
        depth: usize,
    ) -> Result<VariantView<'a>, VariantError> {
        let elem = vtc & !vt::ARRAY;
        let remaining = r.remaining();
        // The smallest possible element size bounds the count before anything is read.
        let min_elem = match elem {
            vt::BSTR => 4,
            vt::VARIANT => 6,
            e => match fixed_size(e) {
                Some(s) => s,
                None => return Err(VariantError::UnsupportedType { at, vt: vtc }),
            },
        };
        let n = count as usize;
        if n.saturating_mul(min_elem) > remaining {
            return Err(VariantError::CountTooLarge {
                at,
                vt: vtc,
                count,
                remaining,
            });
        }
        let start = r.pos();
        match elem {
            vt::BSTR => {
                for _ in 0..n {
                    read_bstr(r)?;
                }
                Ok(VariantView::BstrArray {
                    count: n,
                    data: r.since(start),
                })
            }
            vt::VARIANT => {
                if depth >= MAX_DEPTH {
                    return Err(VariantError::TooDeep { at, max: MAX_DEPTH });
                }
                for _ in 0..n {
                    Self::read(r, depth + 1)?;
                }
                Ok(VariantView::VariantArray {
                    count: n,
                    data: r.since(start),
                    depth,
                })
            }
            // A fixed size: `min_elem` is the element size, and the count fits.
            _ => Ok(VariantView::Fixed {
                elem,
                count: n,
                data: r.take(n * min_elem, "array data")?,
            }),
        }
    }

    /// The owned value (allocates for BSTRs and arrays).
    pub fn to_variant(&self) -> Variant {
        match *self {
            VariantView::Scalar(s) => s.variant(),
            VariantView::Bstr(bytes) => Variant::Bstr(bstr_text(bytes)),
            VariantView::Fixed { elem, data, .. } => fixed_array(elem, data),
            VariantView::BstrArray { count, data } => {
                let mut r = Reader::new(data, 0);
                let mut v = Vec::with_capacity(count);
                // Checked when the view was made: each read succeeds.
                while let Ok(bytes) = read_bstr(&mut r) {
                    v.push(bstr_text(bytes));
                    if v.len() == count {
                        break;
                    }
                }
                Variant::BstrArray(v)
            }
            VariantView::VariantArray { count, .. } => {
                let mut v = Vec::with_capacity(count);
                v.extend(self.elements().map(|e| e.to_variant()));
                Variant::VariantArray(v)
            }
        }
    }

    /// The elements of a VT_ARRAY | VT_VARIANT (nothing for any other value).
    pub fn elements(&self) -> Elements<'a> {
        match *self {
            VariantView::VariantArray { count, data, depth } => Elements {
                reader: Reader::new(data, 0),
                left: count,
                depth: depth + 1,
            },
            _ => Elements {
                reader: Reader::new(&[], 0),
                left: 0,
                depth: 0,
            },
        }
    }

    /// The element count field: 1 for scalars, the number of elements for arrays.
    pub fn count(&self) -> usize {
        match *self {
            VariantView::Scalar(_) | VariantView::Bstr(_) => 1,
            VariantView::Fixed { count, .. }
            | VariantView::BstrArray { count, .. }
            | VariantView::VariantArray { count, .. } => count,
        }
    }

    /// A float view of a numeric scalar, as [`Variant::as_f64`].
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            VariantView::Scalar(s) => s.variant().as_f64(),
            _ => None,
        }
    }

    /// An integer view of a scalar, as [`Variant::as_i32`].
    pub fn as_i32(&self) -> Option<i32> {
        match self {
            VariantView::Scalar(s) => s.variant().as_i32(),
            _ => None,
        }
    }

    /// The numbers of a numeric array, as [`Variant::as_f64_vec`] reads them (R8, R4, I4, I2
    /// arrays and VARIANT arrays of numeric scalars), without allocating: the first `N`
    /// into an array, and how many there are. `None` where `as_f64_vec` is `None`.
    pub fn f64_prefix<const N: usize>(&self) -> Option<([f64; N], usize)> {
        let mut out = [0.0; N];
        let mut n = 0;
        let mut put = |x: f64| {
            if let Some(o) = out.get_mut(n) {
                *o = x;
            }
            n += 1;
        };
        match *self {
            VariantView::Fixed { elem, data, .. } => match elem {
                vt::R8 => data
                    .chunks_exact(8)
                    .for_each(|c| put(f64::from_le_bytes(le8(c)))),
                vt::R4 => data
                    .chunks_exact(4)
                    .for_each(|c| put(f64::from(f32::from_le_bytes(le4(c))))),
                vt::I4 => data
                    .chunks_exact(4)
                    .for_each(|c| put(f64::from(i32::from_le_bytes(le4(c))))),
                vt::I2 => data
                    .chunks_exact(2)
                    .for_each(|c| put(f64::from(i16::from_le_bytes([c[0], c[1]])))),
                _ => return None,
            },
            VariantView::VariantArray { .. } => {
                for e in self.elements() {
                    put(e.as_f64()?);
                }
            }
            _ => return None,
        }
        Some((out, n))
    }

    /// A short description for error messages (`VT_ARRAY|VT_R8[7]`); allocates.
    pub fn describe(&self) -> String {
        self.to_variant().describe()
    }
}

/// The elements of a VARIANT array view.
#[derive(Clone)]
pub struct Elements<'a> {
    reader: Reader<'a>,
    left: usize,
    depth: usize,
}

impl<'a> Iterator for Elements<'a> {
    type Item = VariantView<'a>;

    fn next(&mut self) -> Option<VariantView<'a>> {
        if self.left == 0 {
            return None;
        }
        self.left -= 1;
        // Checked when the array's view was made: each read succeeds.
        VariantView::read(&mut self.reader, self.depth).ok()
    }
}

fn le8(c: &[u8]) -> [u8; 8] {
    let mut a = [0u8; 8];
    a.copy_from_slice(c);
    a
}

fn le4(c: &[u8]) -> [u8; 4] {
    [c[0], c[1], c[2], c[3]]
}

/// An owned array of fixed-size elements from its checked data.
fn fixed_array(elem: u16, data: &[u8]) -> Variant {
    macro_rules! fixed {
        ($variant:ident, $ty:ty, $size:expr) => {{
            Variant::$variant(
                data.chunks_exact($size)
                    .map(|c| {
                        let mut a = [0u8; $size];
                        a.copy_from_slice(c);
                        <$ty>::from_le_bytes(a)
                    })
                    .collect(),
            )
        }};
    }
    match elem {
        vt::I2 => fixed!(I2Array, i16, 2),
        vt::I4 => fixed!(I4Array, i32, 4),
        vt::R4 => fixed!(R4Array, f32, 4),
        vt::R8 => fixed!(R8Array, f64, 8),
        vt::CY => fixed!(CyArray, i64, 8),
        vt::DATE => fixed!(DateArray, f64, 8),
        vt::ERROR => fixed!(ErrorArray, i32, 4),
        vt::UI2 => fixed!(Ui2Array, u16, 2),
        vt::UI4 => fixed!(Ui4Array, u32, 4),
        vt::I8 => fixed!(I8Array, i64, 8),
        vt::UI8 => fixed!(Ui8Array, u64, 8),
        vt::UI1 => Variant::Ui1Array(data.to_vec()),
        // BOOL: the only other fixed-size element type.
        _ => Variant::BoolArray(
            data.chunks_exact(2)
                .map(|c| i16::from_le_bytes([c[0], c[1]]) != 0)
                .collect(),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(v: &Variant) -> (Vec<u8>, usize) {
        let bytes = v.encode().unwrap();
        let n = VariantView::decode(&bytes).unwrap().1;
        (bytes, n)
    }

    #[test]
    fn a_view_copies_to_the_value_it_was_encoded_from() {
        let values = [
            Variant::Empty,
            Variant::I4(-3),
            Variant::Bstr("slvMove ü".into()),
            Variant::R8Array(vec![1.5, -2.0, 3.25]),
            Variant::BoolArray(vec![true, false]),
            Variant::Ui1Array(vec![1, 2, 3]),
            Variant::BstrArray(vec!["a".into(), String::new(), "Robot0".into()]),
            Variant::VariantArray(vec![
                Variant::R8Array(vec![1.0; 7]),
                Variant::VariantArray(vec![Variant::I2(4), Variant::Bstr("x".into())]),
            ]),
        ];
        for v in &values {
            let (bytes, used) = view(v);
            assert_eq!(used, bytes.len(), "{v:?}");
            let (w, _) = VariantView::decode(&bytes).unwrap();
            assert!(crate::same_variant(&w.to_variant(), v), "{v:?}");
            assert_eq!(w.count(), v.count());
        }
    }

    #[test]
    fn the_number_prefix_reads_what_as_f64_vec_reads() {
        let values = [
            Variant::R8Array(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]),
            Variant::R4Array(vec![0.5, 1.5]),
            Variant::I4Array(vec![-1, 2]),
            Variant::I2Array(vec![3]),
            Variant::VariantArray(vec![Variant::R8(1.0), Variant::I4(2)]),
            Variant::VariantArray(vec![Variant::R8(1.0), Variant::Bstr("x".into())]),
            Variant::Ui4Array(vec![1]),
            Variant::R8(1.0),
        ];
        for v in &values {
            let bytes = v.encode().unwrap();
            let (w, _) = VariantView::decode(&bytes).unwrap();
            let got = w.f64_prefix::<8>();
            match v.as_f64_vec() {
                None => assert!(got.is_none(), "{v:?}"),
                Some(all) => {
                    let (first, n) = got.unwrap();
                    assert_eq!(n, all.len(), "{v:?}");
                    let k = n.min(8);
                    assert_eq!(&first[..k], &all[..k], "{v:?}");
                }
            }
        }
    }

    #[test]
    fn the_elements_of_a_variant_array_are_views() {
        let v = Variant::VariantArray(vec![Variant::R8Array(vec![1.0; 7]), Variant::I4(9)]);
        let bytes = v.encode().unwrap();
        let (w, _) = VariantView::decode(&bytes).unwrap();
        let mut e = w.elements();
        assert_eq!(e.next().unwrap().f64_prefix::<8>().unwrap().1, 7);
        assert_eq!(e.next().unwrap().as_i32(), Some(9));
        assert!(e.next().is_none());
        assert_eq!(
            VariantView::Scalar(ScalarValue(Scalar::I4(1)))
                .elements()
                .count(),
            0
        );
    }
}
