//! What the run left, read into the table's inputs: the recording's segments (the gate's
//! decisions, the output's sends), the controller's motion log, and what `dynreg lag`
//! reports as not recorded between segments.

use std::path::{Path, PathBuf};

use anyhow::Context;
use dynreg_analysis::lag::{LagOptions, analyze_files};
use dynreg_recording::read::{Entry, RecordingReader};
use dynreg_recording::segments::recording_files;

use crate::table::{Decision, Injection, Inputs, NotRecorded, Sent};

/// The table's inputs from the run folder `run`.
pub fn inputs(run: &Path, injections: Vec<Injection>, end_ns: u64) -> anyhow::Result<Inputs> {
    let mut decisions = Vec::new();
    let mut sent = Vec::new();
    for file in recording_files(&[run.to_owned()])? {
        let mut reader = RecordingReader::open(&file)?;
        // A cut-off segment (a killed recorder) is read up to the cut.
        while let Some(entry) = reader.next_entry()? {
            match entry {
                Entry::Command(c) => {
                    let c = c.payload;
                    decisions.push(Decision {
                        t_gate_send_ns: c.header.timeline.t_gate_send_ns,
                        command_count: c.command_count,
                        state: c.state,
                        motion_allowed: c.motion_allowed,
                        p: c.p_denso,
                    });
                }
                Entry::Feedback(f) => {
                    let f = f.payload;
                    if f.refusal == 0 && f.header.timeline.t_out_sent_ns != 0 {
                        sent.push(Sent {
                            t_out_sent_ns: f.header.timeline.t_out_sent_ns,
                            t_gate_send_ns: f.header.timeline.t_gate_send_ns,
                            command_count: f.command_count,
                        });
                    }
                }
                _ => {}
            }
        }
    }
    let log = dynreg_supervision::RunDir::new(run).motion_log();
    let wire = dynreg_sim_rc8::motion_log::read(&log)?;
    let report = analyze_files(&[run.to_owned()], LagOptions::default())
        .with_context(|| format!("cannot analyse the recording of {}", run.display()))?;
    let segment = |file: &str| report.segments.iter().find(|s| s.file == file);
    let not_recorded = report
        .between_segments
        .iter()
        .filter_map(|g| {
            Some(NotRecorded {
                from_ns: segment(&g.after)?.last_log_ns?,
                to_ns: segment(&g.before)?.first_log_ns?,
                joints: g.not_recorded.joints,
            })
        })
        .collect();
    Ok(Inputs {
        injections,
        decisions,
        sent,
        wire,
        not_recorded,
        end_ns,
    })
}

/// `dynreg lag`'s loss figures of the whole run (for the JSON beside the table).
pub fn lost_summary(run: &Path) -> anyhow::Result<serde_json::Value> {
    let report = analyze_files(&[PathBuf::from(run)], LagOptions::default())?;
    Ok(serde_json::json!({
        "lost": report.lost,
        "segments": report.segments,
        "between_segments": report.between_segments,
    }))
}
