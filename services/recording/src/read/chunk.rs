//! A chunk's records, unpacked apart from the file's reader: the mcap crate's reader (0.26)
//! panics on an uncompressed chunk whose inner record claims more than the chunk holds (an
//! integer underflow; found by fuzzing, regression seed
//! `fuzz/corpus/decode/regression_chunk_record_overruns`), so the reader takes chunks whole
//! (`emit_chunks`), checks an uncompressed chunk's record lengths, and only then lets a
//! reader of its own unpack it (CRC, decompression) into records.

use mcap::records::op;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// The records of the chunk whose record body is `body`, in order, or what is wrong with it.
pub(super) fn unpack(
    body: &[u8],
    record_length_limit: usize,
) -> Result<Vec<(u8, Vec<u8>)>, String> {
    check_uncompressed(body)?;
    let mut whole = Vec::with_capacity(9 + body.len());
    whole.push(op::CHUNK);
    whole.extend_from_slice(&(body.len() as u64).to_le_bytes());
    whole.extend_from_slice(body);
    let options = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_skip_end_magic(true)
        .with_validate_chunk_crcs(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(record_length_limit);
    let mut reader = LinearReader::new_with_options(options);
    let mut rest = &whole[..];
    let mut records = Vec::new();
    while let Some(event) = reader.next_event() {
        match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let k = n.min(rest.len());
                reader.insert(k).copy_from_slice(&rest[..k]);
                reader.notify_read(k);
                rest = &rest[k..];
            }
            Ok(LinearReadEvent::Record { opcode, data }) => records.push((opcode, data.to_vec())),
            Err(e) => return Err(e.to_string()),
        }
    }
    Ok(records)
}

/// Walks the records of an uncompressed chunk: each must fit in what is left of it.
fn check_uncompressed(body: &[u8]) -> Result<(), String> {
    let u64_at = |at: usize| -> Result<u64, String> {
        body.get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
            .ok_or_else(|| format!("the header is cut at byte {at}"))
    };
    // start time, end time, uncompressed size (8 each), uncompressed CRC (4), compression.
    let name_len = body
        .get(28..32)
        .map(|b| u32::from_le_bytes(b.try_into().unwrap_or([0; 4])) as usize)
        .ok_or("the header is cut before the compression")?;
    let name_end = 32usize
        .checked_add(name_len)
        .filter(|&e| e <= body.len())
        .ok_or_else(|| format!("the compression name claims {name_len} bytes"))?;
    if name_len != 0 {
        return Ok(()); // compressed: the decompressor is bounded by the uncompressed size
    }
    let records_len = u64_at(name_end)?;
    let records = &body[name_end + 8..];
    if records_len != records.len() as u64 {
        return Err(format!(
            "the records claim {records_len} bytes, the chunk holds {}",
            records.len()
        ));
    }
    let mut at = 0usize;
    while at < records.len() {
        let left = records.len() - at;
        if left < 9 {
            return Err(format!(
                "a record header is cut at byte {at} of the records"
            ));
        }
        let len = u64::from_le_bytes(records[at + 1..at + 9].try_into().unwrap_or([0; 8]));
        if len > (left - 9) as u64 {
            return Err(format!(
                "a record at byte {at} of the records claims {len} bytes, {} are left",
                left - 9
            ));
        }
        at += 9 + len as usize;
    }
    Ok(())
}
