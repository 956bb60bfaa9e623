//! What registration knows of the gate's state: the newest command it heard and when.
//!
//! Registration refuses `register` while the gate is Tracking: a new registration would
//! move the target under a robot that follows it. It learns the state from the gate's
//! commands (`<instance>/command`, 500 Hz while samples flow), read on each of its own
//! wake-ups, never waited for.
//!
//! A state older than [`GATE_STATE_FRESH_NS`], or none at all, is *unknown*, and unknown is
//! not Tracking: `register` is then accepted. That is safe because the gate never adopts a
//! new registration by itself: a tracking gate that sees targets under another registration
//! holds (`not-registered`), and `arm` arms only the registration the operator names
//! (`dynreg arm --registration ID`). Refusing while unknown would instead make a silent or
//! restarted gate block registering for no safety gain.

use dynreg_messages::{Command, GateState, Reasons};

/// How long a command tells the gate's state: 100 ms (50 commands at 500 Hz; the gate also
/// repeats a hold on its stale-input tick).
pub const GATE_STATE_FRESH_NS: u64 = 100_000_000;

/// The gate's state as registration last heard it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateWatch {
    newest: Option<Heard>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Heard {
    state: Option<GateState>,
    registration_id: u64,
    reasons: Reasons,
    t_ns: u64,
}

/// The gate's state at one moment, as far as registration can tell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GateView {
    /// Nothing heard, or nothing within [`GATE_STATE_FRESH_NS`]: treated as not tracking.
    Unknown,
    /// The newest command's state (`None`: a code this build does not know).
    Known {
        /// The state.
        state: Option<GateState>,
        /// The registration the command was computed under.
        registration_id: u64,
        /// How old the command is.
        age_ns: u64,
    },
}

impl GateView {
    /// True when the gate is known to be tracking.
    pub fn is_tracking(&self) -> bool {
        matches!(
            self,
            GateView::Known {
                state: Some(GateState::Tracking),
                ..
            }
        )
    }
}

impl GateWatch {
    /// Notes a command received at `now_ns`. Commands arrive in order; the newest wins.
    pub fn on_command(&mut self, command: &Command, now_ns: u64) {
        self.newest = Some(Heard {
            state: GateState::from_code(command.state),
            registration_id: command.registration_id,
            reasons: Reasons(command.reasons),
            t_ns: now_ns,
        });
    }

    /// True when the gate is known to be armed and not held by an operator: tracking, or
    /// holding on a reason it releases by itself (stale input, jaw motion, ...), so it may
    /// track again at any moment. A move along the plan is selected only otherwise
    /// (disarmed, faulted, operator-held, or unknown).
    pub fn armed_unheld(&self, now_ns: u64) -> bool {
        match self.newest {
            Some(h) if now_ns.saturating_sub(h.t_ns) < GATE_STATE_FRESH_NS => match h.state {
                Some(GateState::Tracking) => true,
                Some(GateState::Holding) => !h.reasons.contains(Reasons::OPERATOR_HOLD),
                _ => false,
            },
            _ => false,
        }
    }

    /// The gate's state at `now_ns`.
    pub fn view(&self, now_ns: u64) -> GateView {
        match self.newest {
            Some(h) if now_ns.saturating_sub(h.t_ns) < GATE_STATE_FRESH_NS => GateView::Known {
                state: h.state,
                registration_id: h.registration_id,
                age_ns: now_ns.saturating_sub(h.t_ns),
            },
            _ => GateView::Unknown,
        }
    }
}
