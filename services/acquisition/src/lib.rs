//! Acquisition: one digitizer sample per period from a simulated arm, a MicroScribe or a
//! recording, stamped with the encoder-read time, a sequence number and the session.
//!
//! Every source implements [`SampleSource`]; [`source_select`] opens the one the command line
//! and the configuration choose; the process ([`process`]) stamps the header ([`Stamper`])
//! and publishes. Sources never see iceoryx2.
#![deny(missing_docs)]

pub mod follow;
pub mod microscribe;
pub mod process;
pub mod replay;
pub mod sim;
pub mod source_select;
pub mod touch;

use dynreg_messages::{DigitizerModel, JointSample, Source, Truth};

/// A source could not produce samples.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// The source could not be set up (bad profile, missing file, wrong configuration).
    #[error("{0}")]
    Setup(String),
    /// The source failed while running and cannot recover by itself.
    #[error("{0}")]
    Failed(String),
}

/// One acquisition source.
pub trait SampleSource {
    /// Which source this is (goes into every header).
    fn kind(&self) -> Source;

    /// Blocks until the next sample is complete and returns its body: joints, counts, quality,
    /// device time and `header.timeline.t_sample_ns` (the moment the reading completed).
    /// `Ok(None)` means the input has ended (a replay reached its end).
    ///
    /// Implementations return within about 100 ms even when the device is silent (with a
    /// sample flagged stale, or by returning [`SourceError`]), so the caller can notice
    /// shutdown requests.
    fn next_sample(&mut self) -> Result<Option<JointSample>, SourceError>;

    /// Periods the source's clock had to skip because the process came back late.
    fn late_periods(&self) -> u64 {
        0
    }

    /// The nominal period the source delivers samples at, ns; `None` when it has none of its
    /// own (a replay follows the recorded timing). The shell puts it in every heartbeat
    /// (`period_ns`), so a recording says what its deadlines and jitter are measured from.
    fn period_ns(&self) -> Option<u64> {
        None
    }

    /// The digitizer model the samples are to be read with, when the source has its own
    /// (the MicroScribe's table read at connect, a recording's); `None`: the configured
    /// table. It may change (a different arm plugged in); the shell publishes it before the
    /// next sample.
    fn digitizer_model(&self) -> Option<&DigitizerModel> {
        None
    }

    /// What a simulated source knows to be true about the sample it returned last (kind,
    /// time, pose and exact joints; the shell fills the header and publishes it on
    /// `<instance>/truth` after the sample). `None` for a real device or a replay.
    fn truth(&self) -> Option<Truth> {
        None
    }
}

/// Stamps the header of every sample of one session: `seq` from 1, the session id chosen at
/// start, the source code.
#[derive(Debug, Clone)]
pub struct Stamper {
    session: u64,
    next_seq: u64,
    source: Source,
}

impl Stamper {
    /// A new session with a random non-zero id.
    pub fn new(source: Source) -> Self {
        Self::with_session(source, random_session())
    }

    /// A session with a given id (tests).
    pub fn with_session(source: Source, session: u64) -> Self {
        Self {
            session,
            next_seq: 1,
            source,
        }
    }

    /// The source every header is stamped with.
    pub fn kind(&self) -> Source {
        self.source
    }

    /// The session id.
    pub fn session(&self) -> u64 {
        self.session
    }

    /// Fills `seq`, `session` and `source`; returns the seq given.
    pub fn stamp(&mut self, sample: &mut JointSample) -> u64 {
        let seq = self.next_seq;
        self.next_seq += 1;
        sample.header.seq = seq;
        sample.header.session = self.session;
        sample.header.source = self.source.code();
        seq
    }
}

/// A random, non-zero session id from the kernel's generator (time and pid as a fallback).
pub fn random_session() -> u64 {
    let mut bytes = [0u8; 8];
    // SAFETY: getrandom writes at most `bytes.len()` bytes into the buffer.
    let n = unsafe { libc::getrandom(bytes.as_mut_ptr().cast(), bytes.len(), 0) };
    let mut id = if n == 8 {
        u64::from_le_bytes(bytes)
    } else {
        dynreg_runtime::now_ns() ^ ((std::process::id() as u64) << 32)
    };
    if id == 0 {
        id = 1;
    }
    id
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamper_numbers_samples_from_one_in_one_session() {
        let mut st = Stamper::with_session(Source::Sim, 9);
        let mut a = JointSample::default();
        let mut b = JointSample::default();
        assert_eq!(st.stamp(&mut a), 1);
        assert_eq!(st.stamp(&mut b), 2);
        assert_eq!((b.header.session, b.header.source), (9, Source::Sim.code()));
    }

    #[test]
    fn sessions_differ() {
        assert_ne!(random_session(), random_session());
        assert_ne!(Stamper::new(Source::Sim).session(), 0);
    }
}
