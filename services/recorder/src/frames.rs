//! The cell's frames for Foxglove, recorded beside the payloads they come from
//! (`dynreg_recording::frames`: which frames, at what rate, in Foxglove's units).

use dynreg_recording::frames::{CellFrames, FrameTransform};
use dynreg_recording::writer::{McapWriter, RecordError};

/// The frames of a cell, or none when the configuration could not be read (the recording
/// then holds the payloads only).
pub struct FrameRecorder {
    cell: Option<CellFrames>,
    scratch: Vec<FrameTransform>,
}

impl FrameRecorder {
    /// Frames from the cell's constant transforms, or none.
    pub fn new(cell: Option<CellFrames>) -> Self {
        Self {
            cell,
            scratch: Vec::with_capacity(8),
        }
    }

    /// Records what `make` derives from one payload received at `log_ns`.
    pub fn record(
        &mut self,
        recorder: &mut McapWriter,
        log_ns: u64,
        make: impl FnOnce(&mut CellFrames, &mut Vec<FrameTransform>),
    ) -> Result<(), RecordError> {
        let Some(cell) = self.cell.as_mut() else {
            return Ok(());
        };
        self.scratch.clear();
        make(cell, &mut self.scratch);
        for frame in &self.scratch {
            recorder.record_frame(frame, log_ns)?;
        }
        Ok(())
    }
}
