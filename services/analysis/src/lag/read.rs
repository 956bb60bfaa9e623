//! The lag report of recording files: each read in order as one recording.

use std::path::{Path, PathBuf};

use dynreg_recording::read::{RecordingReader, Tail};

use super::analyse::{LagAnalyzer, LagError, LagOptions};
use super::report::LagReport;

/// Reads `path` and reports on it.
pub fn analyze_file(path: &Path, options: LagOptions) -> Result<LagReport, LagError> {
    analyze_files(&[path.to_owned()], options)
}

/// Reads `inputs` (files, or run folders standing for their segments, see
/// [`dynreg_recording::segments::recording_files`]) in order as one recording and reports on it.
pub fn analyze_files(inputs: &[PathBuf], options: LagOptions) -> Result<LagReport, LagError> {
    let files = dynreg_recording::segments::recording_files(inputs)?;
    let mut analyzer = LagAnalyzer::new(options)?;
    let mut tail = Tail::Reading;
    for path in &files {
        analyzer.start_segment(&path.display().to_string());
        let mut reader = RecordingReader::open(path)?;
        while let Some(entry) = reader.next_entry()? {
            analyzer.push(&entry);
        }
        analyzer.undecodable(
            reader.undecodable(),
            reader
                .first_problem()
                .map(|p| format!("{}: {}", p.topic, p.message)),
        );
        tail = reader.tail().clone();
        analyzer.end_segment(&tail);
    }
    let c = &analyzer.counts;
    if c.joints + c.target + c.command + c.feedback == 0 {
        return Err(LagError::NoSamples {
            path: inputs.first().cloned().unwrap_or_default(),
        });
    }
    Ok(analyzer.finish(&dynreg_recording::segments::describe(inputs), &tail))
}
