//! `dynreg-recorder --out FILE.mcap`: every sample of every service to an MCAP file, or,
//! when FILE exists (a restarted recorder), to its next segment (`FILE-001.mcap`, ...).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use dynreg_messages::service::Topic;
use dynreg_messages::{
    Command, DigitizerModel, Feedback, Health, JointSample, Stage, StageStatus, Target, Truth, qos,
};
use dynreg_recording::frames::CellFrames;
use dynreg_recording::writer::{RecordCompression, RecordError, Recorder, RecorderOptions};
use dynreg_runtime::heartbeat::Heartbeat;
use dynreg_runtime::wake::{Flow, timer_loop};
use dynreg_runtime::{
    ExitReason, Failure, PolledSubscriber, Ports, PortsError, Shutdown, now_ns, run_stage, trace,
};

mod frames;
use frames::FrameRecorder;

/// Recorder of dynreg.
#[derive(Debug, Parser)]
#[command(name = "dynreg-recorder", version)]
struct Args {
    #[command(flatten)]
    stage: dynreg_runtime::args::StageArgs,
    /// The MCAP file to write; when it exists, the recording continues in the next free
    /// segment (`recording-001.mcap`, `recording-002.mcap`, ...), unless --overwrite.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing file instead of starting a new segment.
    #[arg(long)]
    overwrite: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    trace::init("recorder", args.stage.log_json);
    run_stage("recorder", || run(args))
}

/// After a stop request the recorder keeps draining this long. When the whole set stops at
/// once (its supervisor died: every stage got SIGTERM together), the gate and the output
/// send their last messages, the hold they command on the way out, after the recorder was
/// told to stop; they are recorded all the same. In an ordered stop the recorder is
/// stopped last and this only delays its exit.
const STOP_GRACE_NS: u64 = 300_000_000;

/// How often the recorder drains its subscribers: well inside the shortest flush interval
/// (10 ms is the configuration's floor), and a small fraction of what its buffers hold.
const DRAIN_PERIOD: Duration = Duration::from_millis(5);

#[derive(Debug)]
enum StepError {
    Ports(PortsError),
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

struct Inputs {
    joints: PolledSubscriber<JointSample>,
    target: PolledSubscriber<Target>,
    command: PolledSubscriber<Command>,
    feedback: PolledSubscriber<Feedback>,
    status: PolledSubscriber<StageStatus>,
    digitizer: PolledSubscriber<DigitizerModel>,
    truth: PolledSubscriber<Truth>,
}

/// Moves everything buffered into the file; the first error is returned after the rest was
/// written, so one bad write loses as little as possible.
fn drain_all(
    inputs: &Inputs,
    recorder: &mut Recorder,
    frames: &mut FrameRecorder,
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
    inputs
        .digitizer
        .drain(|m| keep(recorder.record_digitizer(m, now_ns())))
        .map_err(StepError::Ports)?;
    inputs
        .joints
        .drain(|s| keep(recorder.record_joints(s, now_ns())))
        .map_err(StepError::Ports)?;
    inputs
        .target
        .drain(|s| {
            let now = now_ns();
            let r = recorder.record_target(s, now);
            keep(r.and_then(|()| frames.record(recorder, now, |c, out| c.target(s, out))))
        })
        .map_err(StepError::Ports)?;
    inputs
        .command
        .drain(|s| {
            let now = now_ns();
            let r = recorder.record_command(s, now);
            keep(r.and_then(|()| frames.record(recorder, now, |c, out| c.command(s, out))))
        })
        .map_err(StepError::Ports)?;
    inputs
        .feedback
        .drain(|s| {
            let now = now_ns();
            let r = recorder.record_feedback(s, now);
            keep(r.and_then(|()| frames.record(recorder, now, |c, out| c.feedback(s, out))))
        })
        .map_err(StepError::Ports)?;
    inputs
        .status
        .drain(|s| keep(recorder.record_status(s, now_ns())))
        .map_err(StepError::Ports)?;
    inputs
        .truth
        .drain(|s| keep(recorder.record_truth(s, now_ns())))
        .map_err(StepError::Ports)?;
    match first_error {
        Some(e) => Err(StepError::Record(e)),
        None => Ok(n),
    }
}

fn run(args: Args) -> Result<ExitReason, Failure> {
    let instance = args.stage.instance()?;
    // The configuration goes into the recording as text; an unreadable one is not fatal to
    // recording, but it is reported.
    let config = match std::fs::read_to_string(&args.stage.config) {
        Ok(text) => Some((args.stage.config.display().to_string(), text)),
        Err(e) => {
            tracing::warn!("{}: not recorded: {e}", args.stage.config.display());
            None
        }
    };
    let shutdown = Shutdown::install()?;
    let ports = Ports::new(instance.clone(), Stage::Recorder.name())?;
    let buffer = qos::RECORDER_SUBSCRIBER_BUFFER;
    let inputs = Inputs {
        joints: ports.polled_subscriber(Topic::Joints, buffer)?,
        target: ports.polled_subscriber(Topic::Target, buffer)?,
        command: ports.polled_subscriber(Topic::Command, buffer)?,
        feedback: ports.polled_subscriber(Topic::Feedback, buffer)?,
        status: ports.polled_subscriber(Topic::Status, buffer)?,
        digitizer: ports.polled_subscriber(Topic::Digitizer, qos::STAGE_SUBSCRIBER_BUFFER)?,
        // The simulation's truth (jaw and arm, 500 Hz each): as deep as the pipeline's.
        truth: ports.polled_subscriber(Topic::Truth, buffer)?,
    };
    // The tool transform lets `dynreg plot` track the drill tip rather than the flange.
    let mut arm = std::collections::BTreeMap::new();
    let mut options = RecorderOptions::default();
    let mut cell_frames = None;
    if let Ok(cell) = dynreg_config::CellConfig::load(&args.stage.config) {
        // The cell's frames for Foxglove's 3D panel (docs/foxglove.md).
        cell_frames = Some(CellFrames::new(
            cell.cell.T_D0_M0.pose(),
            cell.cell.T_D6_tool.pose(),
        ));
        let rows = dynreg_kinematics::pose::to_rows(&cell.cell.T_D6_tool.pose());
        let text: Vec<String> = rows.iter().map(|v| format!("{v:?}")).collect();
        arm.insert("T_D6_tool".to_owned(), format!("[{}]", text.join(",")));
        // `[recorder]`, validated by the config (flush_interval_ms 10..=1000).
        options.flush_interval_ns = cell.recorder.flush_interval_ns();
        options.chunk_max_bytes = cell.recorder.chunk_bytes();
        options.compression = match cell.recorder.compression {
            dynreg_config::recorder::RecorderCompression::Zstd => RecordCompression::Zstd,
            dynreg_config::recorder::RecorderCompression::None => RecordCompression::None,
        };
    }
    let options = RecorderOptions {
        instance,
        overwrite: args.overwrite,
        config,
        arm,
        ..options
    };
    let mut heartbeat = Heartbeat::new(&ports, Stage::Recorder)?;
    let created = if args.overwrite {
        Recorder::create(&args.out, options)
    } else {
        Recorder::create_segment(&args.out, options)
    };
    let mut recorder = created.map_err(|e| fail(&mut heartbeat, e))?;
    tracing::info!(file = %recorder.path().display(), "recording");

    let mut frames = FrameRecorder::new(cell_frames);
    let mut last_input_ns = 0u64;
    // Drained on its own timer, never woken by a publisher: the recorder costs the pipeline
    // no wake-up per sample. Its buffers hold RECORDER_SUBSCRIBER_BUFFER samples a topic
    // (2 s at 4 kHz), far more than one drain period.
    let result = timer_loop(DRAIN_PERIOD, &shutdown, |wake| -> Result<Flow, StepError> {
        let n = drain_all(&inputs, &mut recorder, &mut frames)?;
        if n > 0 {
            last_input_ns = wake.now_ns;
            heartbeat.count_messages(n);
        }
        recorder
            .maybe_flush(wake.now_ns)
            .map_err(StepError::Record)?;
        let status = heartbeat.status_mut();
        status.input_age_ns = if last_input_ns == 0 {
            u64::MAX
        } else {
            wake.now_ns.saturating_sub(last_input_ns)
        };
        status.health = Health::Ok.code();
        heartbeat
            .maybe_send(wake.now_ns)
            .map_err(StepError::Ports)?;
        Ok(Flow::Continue)
    });
    // Whatever stopped the loop, what is buffered still goes into the file before it is
    // finished; after a stop request, also what comes during the grace.
    let mut tail = drain_all(&inputs, &mut recorder, &mut frames);
    if result.is_ok() && shutdown.requested() {
        let until = now_ns() + STOP_GRACE_NS;
        while tail.is_ok() && now_ns() < until {
            std::thread::sleep(Duration::from_millis(10));
            tail = drain_all(&inputs, &mut recorder, &mut frames);
        }
    }
    if let Err(dynreg_runtime::wake::LoopError::Step(StepError::Record(e))) = &result
        && e.is_storage()
    {
        // Finishing would fail the same way; the file holds what was flushed.
        drop(recorder);
        return Err(storage_failure(&mut heartbeat, e));
    }
    let summary = recorder.finish().map_err(|e| fail(&mut heartbeat, e))?;
    tracing::info!(
        file = %summary.path.display(),
        messages = summary.messages,
        "recording finished; gaps: {:?}",
        summary.gaps
    );
    result.map_err(|e| Failure::new(ExitReason::Internal, e))?;
    tail.map_err(|e| match e {
        StepError::Record(e) => fail(&mut heartbeat, e),
        other => Failure::new(ExitReason::Internal, other),
    })?;
    Ok(ExitReason::Stopped)
}

/// A recording error as the process's failure: a storage fault (disk full, folder
/// unwritable) is reported as a Failed heartbeat and exit 7, which the supervisor does not
/// restart; anything else is internal.
fn fail(heartbeat: &mut Heartbeat, e: RecordError) -> Failure {
    if e.is_storage() {
        storage_failure(heartbeat, &e)
    } else {
        Failure::new(ExitReason::Internal, e)
    }
}

fn storage_failure(heartbeat: &mut Heartbeat, e: &RecordError) -> Failure {
    // `dynreg status` shows the last heartbeat's health and detail.
    heartbeat.set_health(Health::Failed, &e.brief());
    let _ = heartbeat.send_now(now_ns());
    Failure::new(ExitReason::Storage, e)
}
