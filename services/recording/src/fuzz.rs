//! The fuzzing entry point of the reader: arbitrary bytes as a recording, whole and cut off.
//! Never panics; the cargo-fuzz target (fuzz/) and the proptests (tests/fuzz_corpus.rs) call
//! it.

use std::path::Path;

use crate::read::{Entry, ReadError, RecordingReader, Tail};
use crate::writer::{CLOCK_METADATA, ClockAnchor, GAPS_METADATA, GapReport};

/// What the reader made of the bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FuzzOutcome {
    /// How the data ended; `None` when it is not MCAP (no magic).
    pub tail: Option<Tail>,
    /// Entries read (messages of the known channels and metadata records).
    pub entries: usize,
    /// Messages that could not be decoded (skipped).
    pub undecodable: u64,
}

/// A broken promise of the reader: what the fuzz target turns into a crash.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Inconsistency {
    /// Reading from memory failed otherwise than "not MCAP": only a file can have I/O errors.
    #[error("reading from memory failed: {0}")]
    Read(String),
    /// The same bytes cut off at `cut` read otherwise than the start of the whole.
    #[error("cut at byte {cut} of {len}: {what}")]
    Cut {
        /// Where the copy was cut.
        cut: usize,
        /// The whole length.
        len: usize,
        /// What differed.
        what: String,
    },
    /// A metadata record the reader handed out breaks its parser.
    #[error("{0}")]
    Metadata(String),
}

/// Reads `data` as a recording, then copies of it cut off at a few points (the middle, one
/// byte short, and a point the last two bytes pick), and checks what a cut-off segment must
/// give: never `Complete` unless the whole is complete, and always the whole's first entries
/// in file order (a cut costs the tail, never changes what came before it). The metadata
/// parsers (`dynreg.gaps`, `dynreg.clock`) run on what was read. Never panics.
pub fn fuzz_decode(data: &[u8]) -> Result<FuzzOutcome, Inconsistency> {
    let Some(whole) = read(data)? else {
        return Ok(FuzzOutcome {
            tail: None,
            entries: 0,
            undecodable: 0,
        });
    };
    let len = data.len();
    let picked = if len > 8 {
        let k = usize::from(data[len - 1]) | (usize::from(data[len - 2]) << 8);
        8 + k % (len - 8)
    } else {
        len
    };
    for cut in [len / 2, len.saturating_sub(1), picked] {
        if cut >= len {
            continue;
        }
        let Some(part) = read(&data[..cut])? else {
            // Only a cut inside the 8 bytes of magic loses it.
            if cut >= 8 {
                return Err(Inconsistency::Cut {
                    cut,
                    len,
                    what: "the magic was lost".into(),
                });
            }
            continue;
        };
        let cut_err = |what: String| Inconsistency::Cut { cut, len, what };
        if part.tail == Tail::Complete && whole.tail != Tail::Complete {
            return Err(cut_err(format!(
                "the cut copy reads complete, the whole {:?}",
                whole.tail
            )));
        }
        let n = part.entries.len();
        if n > whole.entries.len() || part.entries[..] != whole.entries[..n] {
            return Err(cut_err(format!(
                "{n} entries, not the first of the whole's {}",
                whole.entries.len()
            )));
        }
    }
    Ok(FuzzOutcome {
        tail: Some(whole.tail),
        entries: whole.entries.len(),
        undecodable: whole.undecodable,
    })
}

struct Read {
    /// Every entry in file order, as text (NaN payloads compare equal this way).
    entries: Vec<String>,
    tail: Tail,
    undecodable: u64,
}

fn read(data: &[u8]) -> Result<Option<Read>, Inconsistency> {
    let mut reader = match RecordingReader::from_bytes(Path::new("<fuzz input>"), data.to_vec()) {
        Ok(r) => r,
        Err(ReadError::NotMcap { .. }) => return Ok(None),
        Err(e) => return Err(Inconsistency::Read(e.to_string())),
    };
    let mut entries = Vec::new();
    while let Some(entry) = reader
        .next_entry()
        .map_err(|e| Inconsistency::Read(e.to_string()))?
    {
        // The parsers above the reader: gap reports and the clock anchor.
        if let Entry::Metadata { name, map } = &entry {
            if name == GAPS_METADATA {
                let _ = GapReport::from_metadata(map);
            }
            if name == CLOCK_METADATA
                && let Some(clock) = ClockAnchor::from_metadata(map)
            {
                let _ = clock.realtime_of(clock.monotonic_ns);
                let _ = dynreg_bb::Utc::from_unix_ns(clock.realtime_unix_ns).rfc3339_millis();
                if ClockAnchor::from_metadata(&clock.to_metadata()) != Some(clock) {
                    return Err(Inconsistency::Metadata(format!(
                        "dynreg.clock {clock:?} does not survive its own map"
                    )));
                }
            }
        }
        entries.push(format!("{entry:?}"));
    }
    Ok(Some(Read {
        entries,
        tail: reader.tail().clone(),
        undecodable: reader.undecodable(),
    }))
}
