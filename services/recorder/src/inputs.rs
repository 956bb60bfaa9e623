//! The recorder's subscribers and the drain that moves what they hold into the file.

use dynreg_messages::service::Topic;
use dynreg_messages::{
    Command, DigitizerModel, Feedback, JointSample, RequestRecord, StageStatus, Target, Truth, qos,
};
use dynreg_recording::writer::{McapWriter, RecordError};
use dynreg_runtime::{PolledSubscriber, Ports, PortsError, now_ns};

use crate::frames::FrameRecorder;
use crate::stop::StageWatch;

/// Why a drain failed.
#[derive(Debug)]
pub enum StepError {
    /// Receiving from a subscriber failed.
    Ports(PortsError),
    /// Writing the file failed.
    Record(RecordError),
}

impl std::fmt::Display for StepError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StepError::Ports(e) => e.fmt(f),
            StepError::Record(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for StepError {}

/// A polled subscriber per recorded topic (the recorder is drained on its own timer, never
/// woken by a publisher: it costs the pipeline no wake-up per sample).
pub struct Inputs {
    joints: PolledSubscriber<JointSample>,
    target: PolledSubscriber<Target>,
    command: PolledSubscriber<Command>,
    feedback: PolledSubscriber<Feedback>,
    status: PolledSubscriber<StageStatus>,
    digitizer: PolledSubscriber<DigitizerModel>,
    truth: PolledSubscriber<Truth>,
    requests: PolledSubscriber<RequestRecord>,
}

impl Inputs {
    /// Subscribes to every recorded topic of `ports`' instance.
    pub fn open(ports: &Ports) -> Result<Self, PortsError> {
        let buffer = qos::RECORDER_SUBSCRIBER_BUFFER;
        Ok(Self {
            joints: ports.polled_subscriber(Topic::Joints, buffer)?,
            target: ports.polled_subscriber(Topic::Target, buffer)?,
            command: ports.polled_subscriber(Topic::Command, buffer)?,
            feedback: ports.polled_subscriber(Topic::Feedback, buffer)?,
            status: ports.polled_subscriber(Topic::Status, buffer)?,
            digitizer: ports.polled_subscriber(Topic::Digitizer, qos::STAGE_SUBSCRIBER_BUFFER)?,
            // The simulation's truth (jaw and arm, 500 Hz each): as deep as the pipeline's.
            truth: ports.polled_subscriber(Topic::Truth, buffer)?,
            // Operator requests come at human rates; a stage buffer is seconds of them.
            requests: ports.polled_subscriber(Topic::Requests, qos::STAGE_SUBSCRIBER_BUFFER)?,
        })
    }

    /// Moves everything buffered into the file, telling `watch` of every heartbeat; the
    /// first error is returned after the rest was written, so one bad write loses as
    /// little as possible. Returns how many messages were handled.
    pub fn drain_all(
        &self,
        recorder: &mut McapWriter,
        frames: &mut FrameRecorder,
        watch: &mut StageWatch,
    ) -> Result<u64, StepError> {
        let mut first_error: Option<RecordError> = None;
        let mut n = 0u64;
        let mut keep = |r: Result<(), RecordError>| {
            n += 1;
            if let Err(e) = r {
                first_error.get_or_insert(e);
            }
        };
        // The model first: a session's model then precedes its first sample in the file.
        self.digitizer
            .drain(|m| keep(recorder.record_digitizer(m, now_ns())))
            .map_err(StepError::Ports)?;
        self.joints
            .drain(|s| keep(recorder.record_joints(s, now_ns())))
            .map_err(StepError::Ports)?;
        self.target
            .drain(|s| {
                let now = now_ns();
                let r = recorder.record_target(s, now);
                keep(r.and_then(|()| frames.record(recorder, now, |c, out| c.target(s, out))))
            })
            .map_err(StepError::Ports)?;
        self.command
            .drain(|s| {
                let now = now_ns();
                let r = recorder.record_command(s, now);
                keep(r.and_then(|()| frames.record(recorder, now, |c, out| c.command(s, out))))
            })
            .map_err(StepError::Ports)?;
        self.feedback
            .drain(|s| {
                let now = now_ns();
                let r = recorder.record_feedback(s, now);
                keep(r.and_then(|()| frames.record(recorder, now, |c, out| c.feedback(s, out))))
            })
            .map_err(StepError::Ports)?;
        self.status
            .drain(|s| {
                let now = now_ns();
                watch.observe(s, now);
                keep(recorder.record_status(s, now))
            })
            .map_err(StepError::Ports)?;
        self.truth
            .drain(|s| keep(recorder.record_truth(s, now_ns())))
            .map_err(StepError::Ports)?;
        self.requests
            .drain(|r| keep(recorder.record_request(r, now_ns())))
            .map_err(StepError::Ports)?;
        match first_error {
            Some(e) => Err(StepError::Record(e)),
            None => Ok(n),
        }
    }
}
