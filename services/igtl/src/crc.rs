//! CRC-64 as OpenIGTLink computes it over a message body: the ECMA-182 polynomial
//! 0x42F0E1EBA9EA3693, initial value 0, no reflection, no final xor (CRC-64/ECMA-182).

const POLY: u64 = 0x42F0_E1EB_A9EA_3693;

/// One byte's contribution, for the table-driven loop (built at compile time).
const TABLE: [u64; 256] = {
    let mut table = [0u64; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u64) << 56;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & (1 << 63) != 0 {
                (crc << 1) ^ POLY
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// The CRC-64 of `bytes`.
pub fn crc64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0u64, |crc, &b| {
        TABLE[((crc >> 56) as u8 ^ b) as usize] ^ (crc << 8)
    })
}

#[cfg(test)]
mod tests {
    use super::crc64;

    #[test]
    fn the_catalogued_check_value_and_the_empty_body() {
        // CRC-64/ECMA-182's check value (the CRC of the ASCII digits 1 to 9).
        assert_eq!(crc64(b"123456789"), 0x6C40_DF5F_0B49_7347);
        assert_eq!(crc64(b""), 0);
    }

    #[test]
    fn the_table_agrees_with_the_bitwise_definition() {
        fn bitwise(bytes: &[u8]) -> u64 {
            let mut crc = 0u64;
            for &b in bytes {
                crc ^= u64::from(b) << 56;
                for _ in 0..8 {
                    crc = if crc & (1 << 63) != 0 {
                        (crc << 1) ^ super::POLY
                    } else {
                        crc << 1
                    };
                }
            }
            crc
        }
        let data: Vec<u8> = (0..=255u8)
            .chain((0..100u8).map(|i| i.wrapping_mul(7)))
            .collect();
        for end in [0, 1, 7, 58, data.len()] {
            assert_eq!(crc64(&data[..end]), bitwise(&data[..end]), "{end} bytes");
        }
    }
}
