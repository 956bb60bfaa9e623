//! What is injected, and in which order: every kind of fault once per round, each round in
//! an order drawn from the seed (so a run is reproducible: same seed, same sequence).

use dynreg_messages::ProcessKind;
use serde::Serialize;

/// A process of the set the suite can kill or stop: a process of the plan, or the
/// supervisor that runs them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Process {
    /// A process of the plan (`dynreg-acquisition` reading the emulated MicroScribe, ...,
    /// `dynreg-sim-rc8`, the simulated controller).
    Stage(ProcessKind),
    /// `dynreg up`, the supervisor.
    Supervisor,
}

impl Process {
    /// Every process, pipeline order first (the order of the table's rows and of a round
    /// before its shuffle: changing it changes every seed's schedule).
    pub const ALL: [Process; 7] = [
        Process::Stage(ProcessKind::Acquisition),
        Process::Stage(ProcessKind::Registration),
        Process::Stage(ProcessKind::Safety),
        Process::Stage(ProcessKind::Output),
        Process::Stage(ProcessKind::Recorder),
        Process::Supervisor,
        Process::Stage(ProcessKind::SimRc8),
    ];

    /// The name in the table (the plan's names, and `supervisor`).
    pub fn name(self) -> &'static str {
        match self {
            Process::Stage(kind) => kind.name(),
            Process::Supervisor => "supervisor",
        }
    }

    /// The plan's process (`None`: the supervisor).
    pub fn kind(self) -> Option<ProcessKind> {
        match self {
            Process::Stage(kind) => Some(kind),
            Process::Supervisor => None,
        }
    }

    fn rank(self) -> usize {
        Process::ALL
            .iter()
            .position(|p| *p == self)
            .unwrap_or(usize::MAX)
    }
}

impl PartialOrd for Process {
    fn partial_cmp(&self, other: &Self) -> Option<core::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Process {
    fn cmp(&self, other: &Self) -> core::cmp::Ordering {
        self.rank().cmp(&other.rank())
    }
}

/// One kind of fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FaultKind {
    /// SIGKILL of the process (a crash: nothing is cleaned up).
    Kill(Process),
    /// SIGSTOP of the process, SIGCONT after [`STOP_MS`] (a stall).
    Stop(Process),
    /// The simulated controller drops its TCP connections (SIGUSR1 to `dynreg-sim-rc8`).
    ControllerDisconnect,
    /// The MicroScribe's cable pulled for the emulator's `--signal-unplug-ms` (SIGUSR1).
    MicroscribeUnplug,
    /// A burst of line noise from the MicroScribe (SIGUSR2: `--signal-garbage-bytes`).
    MicroscribeGarbage,
}

/// How long a stop lasts, ms: above the host's usual stalls, below the supervisor's hang
/// bound (1 s), as in the last-hop system test.
pub const STOP_MS: u64 = 300;

impl FaultKind {
    /// Every kind, in a fixed order (the table's).
    pub fn all() -> Vec<FaultKind> {
        let mut all: Vec<FaultKind> = Process::ALL.into_iter().map(FaultKind::Kill).collect();
        all.extend(Process::ALL.into_iter().map(FaultKind::Stop));
        all.extend([
            FaultKind::ControllerDisconnect,
            FaultKind::MicroscribeUnplug,
            FaultKind::MicroscribeGarbage,
        ]);
        all
    }

    /// The row's name: `kill safety`, `stop recorder`, `disconnect sim-rc8`, ...
    pub fn name(self) -> String {
        match self {
            FaultKind::Kill(p) => format!("kill {}", p.name()),
            FaultKind::Stop(p) => format!("stop {}", p.name()),
            FaultKind::ControllerDisconnect => "disconnect sim-rc8".into(),
            FaultKind::MicroscribeUnplug => "unplug microscribe".into(),
            FaultKind::MicroscribeGarbage => "garbage microscribe".into(),
        }
    }

    /// True when the robot must be held after this fault: everything that interrupts the
    /// chain from the digitizer to the controller. Not the recorder (it is beside the
    /// chain), not a stalled supervisor (nothing waits on it), not a garbage burst (the
    /// decoder re-synchronises; a hold is allowed, not required).
    pub fn must_hold(self) -> bool {
        match self {
            FaultKind::Kill(Process::Stage(ProcessKind::Recorder))
            | FaultKind::Stop(Process::Stage(ProcessKind::Recorder))
            | FaultKind::Stop(Process::Supervisor)
            | FaultKind::MicroscribeGarbage => false,
            FaultKind::Kill(_)
            | FaultKind::Stop(_)
            | FaultKind::ControllerDisconnect
            | FaultKind::MicroscribeUnplug => true,
        }
    }
}

impl core::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.name())
    }
}

impl Serialize for FaultKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}

/// splitmix64: reproducible, dependency-free; the order needs no better randomness.
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Round `round` (0, 1, ...) of the schedule of `seed`: every kind once, shuffled
/// (Fisher-Yates).
pub fn round(seed: u64, round: u32) -> Vec<FaultKind> {
    let mut state = seed ^ (u64::from(round) << 32 | u64::from(round));
    let mut kinds = FaultKind::all();
    for i in (1..kinds.len()).rev() {
        let j = (splitmix64(&mut state) % (i as u64 + 1)) as usize;
        kinds.swap(i, j);
    }
    kinds
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_round_holds_every_kind_once_in_an_order_fixed_by_the_seed() {
        let a = round(7, 0);
        let mut sorted = a.clone();
        sorted.sort();
        let mut all = FaultKind::all();
        all.sort();
        assert_eq!(sorted, all);
        assert_eq!(a, round(7, 0), "same seed, same order");
        assert_ne!(a, round(7, 1), "each round its own order");
        assert_ne!(a, round(8, 0), "another seed, another order");
        assert_eq!(all.len(), 17);
    }

    #[test]
    fn the_rows_keep_their_names_and_order() {
        let names: Vec<String> = FaultKind::all().iter().map(|k| k.name()).collect();
        assert_eq!(
            names[..7],
            [
                "kill acquisition",
                "kill registration",
                "kill safety",
                "kill denso-output",
                "kill recorder",
                "kill supervisor",
                "kill sim-rc8"
            ]
        );
        // Seed 1's first round, as before the rows came from the plan.
        let first: Vec<String> = round(1, 0).iter().take(3).map(|k| k.name()).collect();
        assert_eq!(first, ["stop recorder", "stop safety", "stop sim-rc8"]);
    }

    #[test]
    fn names_are_unique() {
        let mut names: Vec<String> = FaultKind::all().iter().map(|k| k.name()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), 17);
    }
}
