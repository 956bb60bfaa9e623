//! Only live data is tracked: a sample from a synthetic source (`sim`, `replay`, or a source
//! code the gate does not know) never moves a controller that is not simulated, and a change
//! of acquisition session or source while armed disarms (an operator arms the new source).
//!
//! Which outputs may follow synthetic data: the null sink (recognised from the feedback's
//! `output_mode`, whatever the configuration says: nothing reaches a robot) and a controller
//! the configuration names as simulated (`[output] controller = "simulated"`, passed in with
//! [`Gate::allow_synthetic`]).

use core::fmt;

use dynreg_messages::{OutputMode, Source};

use super::Gate;

/// A source code's name (the code itself when unknown).
fn source_name(code: u32) -> String {
    Source::from_code(code).map_or_else(|| format!("source {code}"), |s| s.to_string())
}

/// Why the gate disarmed itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum DisarmCause {
    /// A new acquisition session (a swap, a restart) or a new source code within one.
    SourceChanged {
        /// The source code before.
        from: u32,
        /// The source code now.
        to: u32,
    },
}

impl fmt::Display for DisarmCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DisarmCause::SourceChanged { from, to } => write!(
                f,
                "disarmed by the gate: the acquisition session changed ({} -> {}); arm to \
                 track the new session",
                source_name(*from),
                source_name(*to)
            ),
        }
    }
}

/// True for a source whose samples are readings of a real digitizer.
pub(crate) fn is_live(source: u32) -> bool {
    Source::from_code(source) == Some(Source::Microscribe)
}

impl Gate {
    /// Whether synthetic sources (`sim`, `replay`) may be tracked by a controller: true only
    /// when the configuration names the controller as simulated (`[output] controller =
    /// "simulated"`). The null output may always follow them. Default false.
    pub fn allow_synthetic(&mut self, simulated_controller: bool) {
        self.synthetic_allowed = simulated_controller;
    }

    /// Whether samples of `source` may be tracked with the output as it reports itself now.
    pub(crate) fn source_trackable(&self, source: u32) -> bool {
        is_live(source) || self.synthetic_allowed || self.output_mode == OutputMode::Null.code()
    }

    /// What `not-live-source` means now, for the summary and the arm refusal.
    pub(crate) fn not_live_detail(&self) -> String {
        let output = OutputMode::from_code(self.output_mode)
            .map_or_else(|| "unknown".to_string(), |m| m.to_string());
        format!(
            "{} samples are synthetic: tracked only by the null output or a controller the \
             configuration names as simulated (output {output})",
            source_name(self.last_source)
        )
    }

    /// A new session, or a new source within the session, while armed: disarm (the operator
    /// arms the new source deliberately; a recording or a simulation never takes over a
    /// tracking robot by itself).
    pub(crate) fn source_changed(&mut self, from: u32, to: u32) {
        if self.armed {
            self.drop_arming();
            self.disarmed_by = Some(DisarmCause::SourceChanged { from, to });
        }
    }
}
