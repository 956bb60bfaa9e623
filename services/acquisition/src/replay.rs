//! Replay: the joint samples of a recording re-emitted at their recorded timing (or faster
//! or slower with `speed`), as a new session.

use std::path::Path;

use std::collections::HashMap;

use dynreg_messages::{DigitizerModel, JointSample, ModelOrigin, Source};
use dynreg_recording::replay::{JointStream, recorded_models_of};
use dynreg_recording::segments::recording_files;
use dynreg_runtime::clock::sleep_until_ns;
use dynreg_runtime::now_ns;

use crate::{SampleSource, SourceError};

/// Re-emits a recording's joint samples.
pub struct ReplaySource {
    stream: JointStream,
    speed: f64,
    start_ns: u64,
    first_recorded_ns: Option<u64>,
    /// The recording's model of each recorded session, origin `recording`.
    models: HashMap<u64, DigitizerModel>,
    /// The model of the recorded session being replayed (`None`: the recording has none, the
    /// configured table applies).
    model: Option<DigitizerModel>,
}

impl std::fmt::Debug for ReplaySource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReplaySource")
            .field("speed", &self.speed)
            .finish()
    }
}

impl ReplaySource {
    /// Opens `path`, a recording or a run folder (its segments `recording.mcap`,
    /// `recording-001.mcap`, ... played in order as one); `speed` 1.0 replays in real time,
    /// 2.0 twice as fast.
    pub fn open(path: &Path, speed: f64) -> Result<Self, SourceError> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(SourceError::Setup(format!(
                "--speed {speed}: expected a positive number"
            )));
        }
        let setup = |e| SourceError::Setup(format!("{}: {e}", path.display()));
        let files = recording_files(&[path.to_owned()]).map_err(setup)?;
        let stream = JointStream::open_segments(&files).map_err(setup)?;
        // The same table as the recorded run (so its registration applies); the id is the
        // rows', so only the origin says it was replayed.
        let models = recorded_models_of(&files)
            .map_err(setup)?
            .into_iter()
            .map(|(session, mut m)| {
                m.origin = ModelOrigin::Recording.code();
                (session, m)
            })
            .collect();
        Ok(Self {
            stream,
            speed,
            start_ns: 0,
            first_recorded_ns: None,
            models,
            model: None,
        })
    }
}

impl SampleSource for ReplaySource {
    fn kind(&self) -> Source {
        Source::Replay
    }

    fn digitizer_model(&self) -> Option<&DigitizerModel> {
        self.model.as_ref()
    }

    fn next_sample(&mut self) -> Result<Option<JointSample>, SourceError> {
        let Some(recorded) = self.stream.next() else {
            return Ok(None);
        };
        let recorded = recorded.map_err(|e| SourceError::Failed(e.to_string()))?;
        self.model = self.models.get(&recorded.header.session).copied();
        let t_recorded = recorded.header.timeline.t_sample_ns;
        let first = *self.first_recorded_ns.get_or_insert_with(|| {
            self.start_ns = now_ns();
            t_recorded
        });
        let offset = t_recorded.saturating_sub(first) as f64 / self.speed;
        sleep_until_ns(self.start_ns + offset as u64);
        // The body is the recording's; the header and timeline are this run's.
        let mut sample = JointSample {
            header: Default::default(),
            ..recorded
        };
        sample.header.timeline.t_sample_ns = now_ns();
        Ok(Some(sample))
    }
}
