//! The length prefixes of a record, checked before the mcap crate parses it: the crate
//! reserves a string's claimed length before it looks whether the record holds that many
//! bytes, so a garbled length in a 29-byte record made it ask for 3 GB and abort (found by
//! fuzzing, in a header record, which the reader now skips; regression seeds
//! `fuzz/corpus/decode/regression_*`).

use mcap::records::op;

/// Checks that every string, map and byte array of the record fits in `body`; names the
/// first that does not.
pub(super) fn check(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut f = Fields { body, at: 0 };
    match opcode {
        op::SCHEMA => {
            f.skip(2, "schema id")?;
            f.string("schema name")?;
            f.string("schema encoding")?;
            f.bytes("schema data")?;
        }
        op::CHANNEL => {
            f.skip(4, "channel ids")?;
            f.string("channel topic")?;
            f.string("channel message encoding")?;
            f.map("channel metadata")?;
        }
        op::METADATA => {
            f.string("metadata name")?;
            f.map("metadata map")?;
        }
        // Messages and data end records have fixed fields only: the crate refuses a short
        // one without allocating.
        _ => {}
    }
    Ok(())
}

struct Fields<'a> {
    body: &'a [u8],
    at: usize,
}

impl Fields<'_> {
    fn left(&self) -> usize {
        self.body.len().saturating_sub(self.at)
    }

    fn skip(&mut self, n: usize, what: &str) -> Result<(), String> {
        if n > self.left() {
            return Err(format!(
                "{what}: {n} bytes at offset {} of a {}-byte record",
                self.at,
                self.body.len()
            ));
        }
        self.at += n;
        Ok(())
    }

    fn u32(&mut self, what: &str) -> Result<usize, String> {
        let start = self.at;
        self.skip(4, what)?;
        let mut b = [0u8; 4];
        b.copy_from_slice(&self.body[start..start + 4]);
        Ok(u32::from_le_bytes(b) as usize)
    }

    /// A u32 length, then that many bytes.
    fn bytes(&mut self, what: &str) -> Result<usize, String> {
        let len = self.u32(what)?;
        if len > self.left() {
            return Err(format!(
                "{what} claims {len} bytes, the record has {} left",
                self.left()
            ));
        }
        self.at += len;
        Ok(len)
    }

    fn string(&mut self, what: &str) -> Result<(), String> {
        self.bytes(what).map(|_| ())
    }

    /// A u32 byte length, then key and value strings until that many bytes are read.
    fn map(&mut self, what: &str) -> Result<(), String> {
        let len = self.u32(what)?;
        if len > self.left() {
            return Err(format!(
                "{what} claims {len} bytes, the record has {} left",
                self.left()
            ));
        }
        let end = self.at + len;
        while self.at < end {
            self.string(what)?;
            self.string(what)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s);
        v
    }

    #[test]
    fn well_formed_records_pass_and_lying_lengths_are_named() {
        let mut meta = string(b"dynreg.clock");
        meta.extend(0u32.to_le_bytes());
        assert_eq!(check(op::METADATA, &meta), Ok(()));
        // The fuzzer's find: a 29-byte record whose first string claims 0xB4B40000 bytes.
        let mut lying = vec![0, 0, 0xb4, 0xb4];
        lying.extend([0xb4; 25]);
        let err = check(op::METADATA, &lying).unwrap_err();
        assert!(
            err.contains("metadata name claims 3031695360 bytes"),
            "{err}"
        );

        let mut map = string(b"dynreg.topic");
        map.extend(string(b"joints"));
        let mut channel = vec![1, 0, 1, 0];
        channel.extend(string(b"dynreg/joints"));
        channel.extend(string(b"json"));
        channel.extend((map.len() as u32).to_le_bytes());
        channel.extend(&map);
        assert_eq!(check(op::CHANNEL, &channel), Ok(()));
        // A map whose value claims more than is left.
        let n = channel.len();
        channel[n - 10..n - 6].copy_from_slice(&1000u32.to_le_bytes());
        assert!(check(op::CHANNEL, &channel).is_err());
        // A map byte length past the end.
        let mut meta = string(b"dynreg.gaps");
        meta.extend(u32::MAX.to_le_bytes());
        assert!(
            check(op::METADATA, &meta)
                .unwrap_err()
                .contains("metadata map")
        );
        // Too short for its fixed fields.
        assert!(check(op::SCHEMA, &[1]).unwrap_err().contains("schema id"));
    }
}
