//! The tracking round's accuracy: the pipeline in variable mode against dynreg-sim-rc8,
//! which records the truth (where the jaw and the arm really were), so the benchmark says
//! what each load did to the drill tip, beside the lag of the same window.

use std::path::{Path, PathBuf};

use dynreg_analysis::tracking::{Tracking, rms_max};
use dynreg_recording::read::{ReadError, Recording};
use dynreg_recording::segments::recording_files;
use serde::Serialize;

use crate::trace::Window;

/// Points next to a gap in the truth longer than this are left out (as `dynreg plot`).
const MAX_GAP_S: f64 = 0.05;

/// The tracked point (the drill tip, or the flange without a tool) against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TruthError {
    /// Root mean square, mm.
    pub rms_mm: f64,
    /// Largest, mm.
    pub max_mm: f64,
    /// Points compared.
    pub points: usize,
}

/// The errors `(s since origin, mm)` that fall in `window` (CLOCK_MONOTONIC ns).
pub fn within(errors: &[(f64, f64)], origin_ns: u64, window: Window) -> Vec<(f64, f64)> {
    let s = |t_ns: u64| (t_ns as f64 - origin_ns as f64) / 1e9;
    let (from, to) = (s(window.start_ns), s(window.end_ns));
    errors
        .iter()
        .copied()
        .filter(|(t, _)| *t >= from && *t < to)
        .collect()
}

/// The error against the truth in `window`, over every segment of the run folder (`None`:
/// no truth in it, e.g. a run without the simulated controller).
pub fn truth_error(run_dir: &Path, window: Window) -> Result<Option<TruthError>, ReadError> {
    let files = recording_files(&[PathBuf::from(run_dir)])?;
    let mut errors = Vec::new();
    for file in &files {
        let recording = Recording::read(file)?;
        let (tracking, _) = Tracking::from_recording(&recording);
        errors.extend(within(
            &tracking.truth_error_mm(MAX_GAP_S),
            Tracking::origin_ns(&recording),
            window,
        ));
    }
    Ok(rms_max(&errors).map(|(rms_mm, max_mm)| TruthError {
        rms_mm,
        max_mm,
        points: errors.len(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_errors_of_the_window_count() {
        // Origin at 10 s of the monotonic clock; the window is 12-13 s: 2-3 s from it.
        let errors = [(1.5, 9.0), (2.0, 0.1), (2.5, 0.2), (2.999, 0.3), (3.0, 7.0)];
        let w = Window {
            start_ns: 12_000_000_000,
            end_ns: 13_000_000_000,
        };
        let got = within(&errors, 10_000_000_000, w);
        assert_eq!(got, [(2.0, 0.1), (2.5, 0.2), (2.999, 0.3)]);
    }
}
