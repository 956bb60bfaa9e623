//! The message encoding of the recording: JSON, one object per message.
//!
//! JSON has no NaN or infinity; serde_json writes a non-finite float as `null`. A recording
//! must keep exactly the samples that travelled, bad values included (a NaN pose is what the
//! gate has to reject), so [`decode`] reads `null` where a float is expected back as NaN.
//! The sign of an infinity is lost: a recorded `null` means "not a finite number".

use serde::de::{
    self, DeserializeOwned, DeserializeSeed, Deserializer, IntoDeserializer, MapAccess, SeqAccess,
    Visitor,
};
use serde_json::Value;

use super::Recordable;

/// Appends the JSON encoding of `payload` to `out` (cleared first).
pub fn encode_into<T: Recordable>(payload: &T, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
    out.clear();
    serde_json::to_writer(out, payload)
}

/// Decodes one recorded message, reading `null` floats back as NaN.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, serde_json::Error> {
    let value: Value = serde_json::from_slice(bytes)?;
    T::deserialize(NullAsNan(&value))
}

/// A deserializer over a parsed JSON value that turns `null` into NaN for float fields.
struct NullAsNan<'v>(&'v Value);

impl<'de> Deserializer<'de> for NullAsNan<'_> {
    type Error = serde_json::Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_unit(),
            Value::Bool(b) => visitor.visit_bool(*b),
            Value::Number(n) => {
                if let Some(u) = n.as_u64() {
                    visitor.visit_u64(u)
                } else if let Some(i) = n.as_i64() {
                    visitor.visit_i64(i)
                } else {
                    visitor.visit_f64(n.as_f64().unwrap_or(f64::NAN))
                }
            }
            Value::String(s) => visitor.visit_str(s),
            Value::Array(items) => {
                let mut seq = Seq(items.iter());
                let value = visitor.visit_seq(&mut seq)?;
                let left = seq.0.len();
                if left != 0 {
                    return Err(de::Error::invalid_length(
                        items.len(),
                        &format!("{} elements", items.len() - left).as_str(),
                    ));
                }
                Ok(value)
            }
            Value::Object(map) => visitor.visit_map(Map {
                iter: map.iter(),
                value: None,
            }),
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_f64(f64::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_f32(f32::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Null => visitor.visit_none(),
            _ => visitor.visit_some(self),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, Self::Error> {
        visitor.visit_newtype_struct(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 char str string bytes byte_buf unit
        unit_struct seq tuple tuple_struct map struct enum identifier ignored_any
    }
}

struct Seq<'v>(std::slice::Iter<'v, Value>);

impl<'de> SeqAccess<'de> for Seq<'_> {
    type Error = serde_json::Error;

    fn next_element_seed<S: DeserializeSeed<'de>>(
        &mut self,
        seed: S,
    ) -> Result<Option<S::Value>, Self::Error> {
        match self.0.next() {
            Some(v) => seed.deserialize(NullAsNan(v)).map(Some),
            None => Ok(None),
        }
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.0.len())
    }
}

struct Map<'v> {
    iter: serde_json::map::Iter<'v>,
    value: Option<&'v Value>,
}

impl<'de> MapAccess<'de> for Map<'_> {
    type Error = serde_json::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, Self::Error> {
        match self.iter.next() {
            Some((k, v)) => {
                self.value = Some(v);
                let key: de::value::StrDeserializer<'_, serde_json::Error> =
                    k.as_str().into_deserializer();
                seed.deserialize(key).map(Some)
            }
            None => Ok(None),
        }
    }

    fn next_value_seed<S: DeserializeSeed<'de>>(
        &mut self,
        seed: S,
    ) -> Result<S::Value, Self::Error> {
        match self.value.take() {
            Some(v) => seed.deserialize(NullAsNan(v)),
            None => Err(de::Error::custom(
                "a map value was asked for before its key",
            )),
        }
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.iter.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_messages::{Feedback, Target};

    #[test]
    fn nan_survives_a_round_trip_as_nan() {
        let mut t = Target::default();
        t.T_D0_D6[3] = f64::NAN;
        t.T_D0_implant[0] = f64::INFINITY;
        let mut bytes = Vec::new();
        encode_into(&t, &mut bytes).unwrap();
        let back: Target = decode(&bytes).unwrap();
        assert!(back.T_D0_D6[3].is_nan());
        assert!(back.T_D0_implant[0].is_nan());
        assert_eq!(back.T_D0_D6[0], 1.0);
        assert_eq!(back.header, t.header);
    }

    proptest::proptest! {
        /// A recording reads back bit-exact: a digitizer model's id is a hash of its rows'
        /// bits, so one ulp lost would make a recorded model unusable.
        #[test]
        fn every_finite_double_reads_back_bit_exact(
            v in proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO,
        ) {
            let mut m = dynreg_messages::DigitizerModel::default();
            m.rows[3].a_mm = v;
            m.rows[0].beta_rad = -v;
            let mut bytes = Vec::new();
            encode_into(&m, &mut bytes).unwrap();
            let back: dynreg_messages::DigitizerModel = decode(&bytes).unwrap();
            proptest::prop_assert_eq!(back.rows[3].a_mm.to_bits(), v.to_bits());
            proptest::prop_assert_eq!(back.rows[0].beta_rad.to_bits(), (-v).to_bits());
        }
    }

    #[test]
    fn negative_integers_and_extremes_round_trip() {
        let mut f = Feedback {
            hresult: -2147483648,
            command_count: u64::MAX,
            ..Feedback::default()
        };
        f.header.session = u64::MAX - 7;
        let mut bytes = Vec::new();
        encode_into(&f, &mut bytes).unwrap();
        let back: Feedback = decode(&bytes).unwrap();
        assert_eq!(back, f);
    }

    #[test]
    fn a_wrong_array_length_is_an_error() {
        let mut t = serde_json::to_value(Target::default()).unwrap();
        t["T_D0_D6"].as_array_mut().unwrap().push(Value::from(1.0));
        let bytes = serde_json::to_vec(&t).unwrap();
        assert!(decode::<Target>(&bytes).is_err());
        t["T_D0_D6"].as_array_mut().unwrap().truncate(11);
        let bytes = serde_json::to_vec(&t).unwrap();
        assert!(decode::<Target>(&bytes).is_err());
    }

    #[test]
    fn a_missing_field_is_an_error_naming_it() {
        let mut t = serde_json::to_value(Target::default()).unwrap();
        t.as_object_mut().unwrap().remove("plan_step");
        let bytes = serde_json::to_vec(&t).unwrap();
        let e = decode::<Target>(&bytes).unwrap_err().to_string();
        assert!(e.contains("plan_step"), "{e}");
    }
}
