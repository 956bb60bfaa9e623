//! The recorder's process: every recorded topic drained into the MCAP file on its own timer;
//! after a stop request, the drain to the end ([`crate::stop`]); the file finished whatever
//! ended the loop, unless its storage failed.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use dynreg_config::CellConfig;
use dynreg_messages::Health;
use dynreg_recording::frames::CellFrames;
use dynreg_recording::writer::{McapWriter, McapWriterOptions, RecordCompression, RecordError};
use dynreg_runtime::heartbeat::Heartbeat;
use dynreg_runtime::process::{Process, Start};
use dynreg_runtime::wake::{Flow, LoopError, timer_loop};
use dynreg_runtime::{ExitReason, Failure, now_ns};

use crate::frames::FrameRecorder;
use crate::inputs::{Inputs, StepError};
use crate::stop::{
    FinalWait, STOP_WAIT_NS, StageWatch, WaitEnd, drain_until_stages_exit, process_alive,
};

/// How often the recorder drains its subscribers: the configuration's shortest flush
/// interval (10 ms), and a small fraction of what its buffers hold (8192 samples a topic:
/// 10 ms is 40 samples at 4 kHz, 5 at 500 Hz). Each drain is a wake-up and a poll of every
/// topic; fewer of them cost less CPU, and the flush check looks one drain ahead
/// ([`McapWriter::maybe_flush_before`]), so the interval between flushes, what a killed
/// recorder may lose, does not grow with the drain period.
pub const DRAIN_PERIOD: Duration = Duration::from_millis(10);

/// Where the recording goes (`--out`, `--overwrite`).
#[derive(Debug, Clone)]
pub struct Output {
    /// The MCAP file; when it exists, the recording continues in its next free segment.
    pub path: PathBuf,
    /// Replace an existing file instead of starting a new segment.
    pub overwrite: bool,
}

/// Runs the recorder until a signal, a storage failure or an IPC error.
pub fn run(start: Start, out: &Output) -> Result<ExitReason, Failure> {
    // The configuration goes into the recording as text; an unreadable one is not fatal to
    // recording, but it is reported.
    let config_path = start.config_path();
    let config = match std::fs::read_to_string(config_path) {
        Ok(text) => Some((config_path.display().to_string(), text)),
        Err(e) => {
            tracing::warn!("{}: not recorded: {e}", config_path.display());
            None
        }
    };
    let Process {
        instance,
        shutdown,
        ports,
        mut heartbeat,
        ..
    } = start.open()?;
    let inputs = Inputs::open(&ports)?;
    // Read after the subscribers are open: they record from the first moment.
    let cell = start.config();
    let mut options = McapWriterOptions::default();
    let mut cell_frames = None;
    let mut arm = BTreeMap::new();
    let mut calibration = None;
    match cell {
        Err(e) => tracing::warn!(
            "the configuration's cell and calibration are not recorded: {}",
            e.message
        ),
        Ok(cell) => {
            let recorded = RecordedCell::of(&cell);
            calibration = Some(recorded.calibration);
            cell_frames = Some(recorded.frames);
            arm = recorded.arm;
            options = recorded.options;
        }
    }
    let options = McapWriterOptions {
        instance,
        overwrite: out.overwrite,
        config,
        arm,
        calibration,
        ..options
    };
    let created = if out.overwrite {
        McapWriter::create(&out.path, options)
    } else {
        McapWriter::create_segment(&out.path, options)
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
            .maybe_flush_before(wake.now_ns, wake.now_ns + DRAIN_PERIOD.as_nanos() as u64)
            .map_err(StepError::Record)?;
        heartbeat.set_input_age(last_input_ns, wake.now_ns);
        heartbeat.status_mut().health = Health::Ok.code();
        heartbeat
            .maybe_send(wake.now_ns)
            .map_err(StepError::Ports)?;
        Ok(Flow::Continue)
    });
    // Whatever stopped the loop, what is buffered still goes into the file before it is
    // finished; after a stop request, also what the stages still running send on their
    // way out, until they have exited (crate::stop).
    let mut tail = inputs.drain_all(&mut recorder, &mut frames, &mut watch);
    if result.is_ok() && shutdown.requested() {
        let started = now_ns();
        let mut wait = FinalWait::new(&watch, started, STOP_WAIT_NS);
        tracing::info!(stages = ?wait.pending(), "stopping: waiting for the stages still running");
        let (end, rest) = drain_until_stages_exit(
            &mut wait,
            now_ns,
            process_alive,
            || std::thread::sleep(DRAIN_PERIOD),
            || inputs.drain_all(&mut recorder, &mut frames, &mut watch),
        );
        tail = tail.and(rest);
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
    if let Err(LoopError::Step(StepError::Record(e))) = &result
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

/// What the recording holds of the cell configuration beside its text.
#[derive(Debug)]
pub struct RecordedCell {
    /// The tool transform (`T_D6_tool`, rows), so `dynreg plot` tracks the drill tip.
    pub arm: BTreeMap<String, String>,
    /// `[recorder]`: flush interval, chunk size, compression.
    pub options: McapWriterOptions,
    /// The cell's frames for Foxglove's 3D panel (docs/foxglove.md).
    pub frames: CellFrames,
    /// The calibration files in use, with their quality and provenance.
    pub calibration: BTreeMap<String, String>,
}

impl RecordedCell {
    /// What `cell` contributes to the recording.
    pub fn of(cell: &CellConfig) -> Self {
        let rows = dynreg_kinematics::pose::to_rows(&cell.cell.T_D6_tool.pose());
        let text: Vec<String> = rows.iter().map(|v| format!("{v:?}")).collect();
        let mut arm = BTreeMap::new();
        arm.insert("T_D6_tool".to_owned(), format!("[{}]", text.join(",")));
        // `[recorder]`, validated by the config (flush_interval_ms 10..=1000).
        let options = McapWriterOptions {
            flush_interval_ns: cell.recorder.flush_interval_ns(),
            chunk_max_bytes: cell.recorder.chunk_bytes(),
            compression: match cell.recorder.compression {
                dynreg_config::recorder::RecorderCompression::Zstd => RecordCompression::Zstd,
                dynreg_config::recorder::RecorderCompression::None => RecordCompression::None,
            },
            ..McapWriterOptions::default()
        };
        Self {
            arm,
            options,
            frames: CellFrames::new(cell.cell.T_D0_M0.pose(), cell.cell.T_D6_tool.pose()),
            calibration: crate::calibration::metadata(&cell.calibration.applied),
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recording_holds_the_tool_transform_and_the_recorder_section() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let cell = CellConfig::load(&dir.join("dynreg.toml")).expect("the shipped configuration");
        let recorded = RecordedCell::of(&cell);
        let tool = &recorded.arm["T_D6_tool"];
        assert!(tool.starts_with('[') && tool.ends_with(']'), "{tool}");
        let rows = dynreg_kinematics::pose::to_rows(&cell.cell.T_D6_tool.pose());
        assert_eq!(tool.split(',').count(), rows.len());
        assert_eq!(
            recorded.options.flush_interval_ns,
            cell.recorder.flush_interval_ns()
        );
        assert_eq!(
            recorded.options.chunk_max_bytes,
            cell.recorder.chunk_bytes()
        );
        assert_eq!(
            recorded.calibration,
            crate::calibration::metadata(&cell.calibration.applied)
        );
    }
}
