//! The joint samples of a recording, in recorded order, for `dynreg-acquisition --source
//! replay FILE.mcap`.
//!
//! The stream yields each recorded [`JointSample`] unchanged (its header still carries the
//! recorded seq, session and `t_sample_ns`); the replay source re-stamps seq and session as a
//! new session and uses the differences of the recorded `t_sample_ns` to pace itself. A file
//! cut off at the tail ends the stream cleanly; [`JointStream::tail`] says so.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use std::collections::HashMap;

use dynreg_messages::{DigitizerModel, JointSample};

use crate::read::{Entry, ReadError, RecordingReader, Stamped, Tail};

/// The newest digitizer model the recording holds for each recorded session (empty for a
/// recording made before models were recorded). Reads the whole file.
pub fn recorded_models(path: &Path) -> Result<HashMap<u64, DigitizerModel>, ReadError> {
    let mut reader = RecordingReader::open(path)?;
    let mut models = HashMap::new();
    while let Some(entry) = reader.next_entry()? {
        if let Entry::Digitizer(m) = entry {
            models.insert(m.payload.header.session, m.payload);
        }
    }
    Ok(models)
}

/// [`recorded_models`] of a recording's segments read in order (a later segment's model of
/// a session replaces an earlier one's).
pub fn recorded_models_of(files: &[PathBuf]) -> Result<HashMap<u64, DigitizerModel>, ReadError> {
    let mut models = HashMap::new();
    for f in files {
        models.extend(recorded_models(f)?);
    }
    Ok(models)
}

/// Recorded joint samples, streamed from the file in order.
#[derive(Debug)]
pub struct JointStream {
    reader: RecordingReader,
    /// The segments after the one being read.
    rest: VecDeque<PathBuf>,
    /// The first segment that was cut off, if one was.
    cut: Option<Tail>,
    yielded: u64,
}

impl JointStream {
    /// Opens a recording (complete or cut off).
    pub fn open(path: &Path) -> Result<JointStream, ReadError> {
        Self::open_segments(&[path.to_owned()])
    }

    /// Opens a recording's segments (each complete or cut off), to be streamed in order as
    /// one recording; all are checked to be MCAP files now.
    pub fn open_segments(files: &[PathBuf]) -> Result<JointStream, ReadError> {
        let Some((first, rest)) = files.split_first() else {
            return Err(ReadError::NoSegments {
                path: PathBuf::new(),
            });
        };
        for f in rest {
            RecordingReader::open(f)?;
        }
        Ok(Self {
            reader: RecordingReader::open(first)?,
            rest: rest.iter().cloned().collect(),
            cut: None,
            yielded: 0,
        })
    }

    /// The next joint sample with the recorder's times, or `None` at the end.
    pub fn next_stamped(&mut self) -> Result<Option<Stamped<JointSample>>, ReadError> {
        loop {
            while let Some(entry) = self.reader.next_entry()? {
                if let Entry::Joints(s) = entry {
                    self.yielded += 1;
                    return Ok(Some(s));
                }
            }
            let Some(next) = self.rest.pop_front() else {
                return Ok(None);
            };
            if self.cut.is_none() && matches!(self.reader.tail(), Tail::Truncated(_)) {
                self.cut = Some(self.reader.tail().clone());
            }
            self.reader = RecordingReader::open(&next)?;
        }
    }

    /// Samples yielded so far.
    pub fn yielded(&self) -> u64 {
        self.yielded
    }

    /// How the file ended (meaningful once the stream returned `None`): of segments, the
    /// first one cut off, else the last one's end.
    pub fn tail(&self) -> &Tail {
        self.cut.as_ref().unwrap_or_else(|| self.reader.tail())
    }

    /// Joint messages that could not be decoded and were skipped (any channel).
    pub fn undecodable(&self) -> u64 {
        self.reader.undecodable()
    }
}

impl Iterator for JointStream {
    type Item = Result<JointSample, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_stamped()
            .map(|o| o.map(|s| s.payload))
            .transpose()
    }
}
