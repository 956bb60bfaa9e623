//! What each kind of process of a set is: its executable, where it starts and stops, its
//! real-time priority. Declared once, for the plan, the stages themselves, the heartbeats and
//! the fault suite.

use crate::ProcessKind;

impl ProcessKind {
    /// The start order: the recorder first (it records everything that follows), the
    /// controller before the output that connects to it, then downstream first so that every
    /// stage's consumer is listening before its first sample, the acquisition last of the
    /// pipeline; then the viewers.
    pub const START_ORDER: [ProcessKind; 9] = [
        ProcessKind::Recorder,
        ProcessKind::SimRc8,
        ProcessKind::Output,
        ProcessKind::Safety,
        ProcessKind::Registration,
        ProcessKind::Acquisition,
        ProcessKind::Igtl,
        ProcessKind::Foxglove,
        ProcessKind::Operator,
    ];

    /// The stop order, the start order reversed: upstream first, so the gate sees its input
    /// end and holds while the output still runs and sends that hold; the recorder last, so
    /// it records the stop.
    pub fn stop_order() -> impl Iterator<Item = ProcessKind> {
        Self::START_ORDER.into_iter().rev()
    }

    /// The executable's file name.
    pub fn binary(self) -> &'static str {
        match self {
            ProcessKind::Recorder => "dynreg-recorder",
            ProcessKind::SimRc8 => "dynreg-sim-rc8",
            ProcessKind::Output => "dynreg-denso-output",
            ProcessKind::Safety => "dynreg-safety",
            ProcessKind::Registration => "dynreg-registration",
            ProcessKind::Acquisition => "dynreg-acquisition",
            ProcessKind::Igtl => "dynreg-igtl",
            ProcessKind::Foxglove => "dynreg-foxglove",
            ProcessKind::Operator => "dynreg-operator",
        }
    }

    /// Whether it publishes heartbeats on `<instance>/status` (all but the simulated
    /// controller).
    pub fn has_heartbeat(self) -> bool {
        self != ProcessKind::SimRc8
    }

    /// The `SCHED_FIFO` priority it asks for when real-time scheduling is on: the gate above
    /// the output above the pipeline's ends; the simulated controller just below the output
    /// it answers, since it stands for the robot's own computer, which the cell PC's load
    /// does not slow (normally scheduled, a busy host made its replies, and so the output's
    /// next send, late); none for the recorder and the viewers.
    pub fn realtime_priority(self) -> Option<i32> {
        match self {
            ProcessKind::Safety => Some(30),
            ProcessKind::Output => Some(25),
            ProcessKind::SimRc8 => Some(24),
            ProcessKind::Registration | ProcessKind::Acquisition => Some(20),
            ProcessKind::Recorder
            | ProcessKind::Igtl
            | ProcessKind::Foxglove
            | ProcessKind::Operator => None,
        }
    }

    /// True for the acquisition: its source arguments come from the run folder's
    /// `acquisition.args`, read at every start (rewriting the file swaps the source).
    pub fn takes_source_args(self) -> bool {
        self == ProcessKind::Acquisition
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_starts_once_and_its_binary_is_dynreg_and_its_name() {
        for kind in ProcessKind::ALL {
            let starts = ProcessKind::START_ORDER
                .iter()
                .filter(|k| *k == kind)
                .count();
            assert_eq!(starts, 1, "{kind} in the start order");
            assert_eq!(kind.binary(), format!("dynreg-{}", kind.name()), "{kind}");
        }
        let stops: Vec<_> = ProcessKind::stop_order().collect();
        assert_eq!(stops.first(), Some(&ProcessKind::Operator));
        assert_eq!(stops.last(), Some(&ProcessKind::Recorder));
    }
}
