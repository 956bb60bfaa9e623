//! `dynreg-recorder --out FILE.mcap`: every sample of every service to an MCAP file, or,
//! when FILE exists (a restarted recorder), to its next segment (`FILE-001.mcap`, ...).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use dynreg_messages::{Health, ProcessKind};
use dynreg_recorder::frames::FrameRecorder;
use dynreg_recorder::inputs::{Inputs, StepError};
use dynreg_recorder::stop::{FinalWait, STOP_WAIT_NS, StageWatch, WaitEnd, process_alive};
use dynreg_recording::frames::CellFrames;
use dynreg_recording::writer::{McapWriter, McapWriterOptions, RecordCompression, RecordError};
use dynreg_runtime::heartbeat::Heartbeat;
use dynreg_runtime::wake::{Flow, timer_loop};
use dynreg_runtime::{ExitReason, Failure, Ports, Shutdown, now_ns, run_stage, trace};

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

/// How often the recorder drains its subscribers: well inside the shortest flush interval
/// (10 ms is the configuration's floor), and a small fraction of what its buffers hold.
const DRAIN_PERIOD: Duration = Duration::from_millis(5);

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
    let ports = Ports::new(instance.clone(), ProcessKind::Recorder.name())?;
    let inputs = Inputs::open(&ports)?;
    // The tool transform lets `dynreg plot` track the drill tip rather than the flange.
    let mut arm = std::collections::BTreeMap::new();
    let mut options = McapWriterOptions::default();
    let mut cell_frames = None;
    let mut calibration = None;
    match dynreg_config::CellConfig::load(&args.stage.config) {
        Err(e) => tracing::warn!("the configuration's cell and calibration are not recorded: {e}"),
        Ok(cell) => {
            // The calibration files in use, with their quality and provenance.
            calibration = Some(dynreg_recorder::calibration::metadata(
                &cell.calibration.applied,
            ));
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
    }
    let options = McapWriterOptions {
        instance,
        overwrite: args.overwrite,
        config,
        arm,
        calibration,
        ..options
    };
    let mut heartbeat = Heartbeat::new(&ports, ProcessKind::Recorder)?;
    let created = if args.overwrite {
        McapWriter::create(&args.out, options)
    } else {
        McapWriter::create_segment(&args.out, options)
    };
    let mut recorder = created.map_err(|e| fail(&mut heartbeat, e))?;
    tracing::info!(file = %recorder.path().display(), "recording");

    let mut frames = FrameRecorder::new(cell_frames);
    let mut watch = StageWatch::new(std::process::id());
    let mut last_input_ns = 0u64;
    // Drained on its own timer, never woken by a publisher: the recorder costs the pipeline
    // no wake-up per sample. Its buffers hold RECORDER_SUBSCRIBER_BUFFER samples a topic
    // (2 s at 4 kHz), far more than one drain period.
    let result = timer_loop(DRAIN_PERIOD, &shutdown, |wake| -> Result<Flow, StepError> {
        let n = inputs.drain_all(&mut recorder, &mut frames, &mut watch)?;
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
    // finished; after a stop request, also what the stages still running send on their
    // way out, until they have exited (dynreg_recorder::stop).
    let mut tail = inputs.drain_all(&mut recorder, &mut frames, &mut watch);
    if result.is_ok() && shutdown.requested() {
        let started = now_ns();
        let mut wait = FinalWait::new(&watch, started, STOP_WAIT_NS);
        tracing::info!(stages = ?wait.pending(), "stopping: waiting for the stages still running");
        let end = loop {
            if let Some(end) = wait.poll(now_ns(), process_alive) {
                break end;
            }
            std::thread::sleep(DRAIN_PERIOD);
            tail = tail.and(inputs.drain_all(&mut recorder, &mut frames, &mut watch));
        };
        // Everything the exited stages sent is buffered now.
        tail = tail.and(inputs.drain_all(&mut recorder, &mut frames, &mut watch));
        let waited_ms = (now_ns() - started) / 1_000_000;
        match end {
            WaitEnd::TimedOut(still) => {
                tracing::warn!(
                    ?still,
                    waited_ms,
                    "stages still running when the recorder finished"
                )
            }
            WaitEnd::AllExited => tracing::info!(waited_ms, "every stage exited"),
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
