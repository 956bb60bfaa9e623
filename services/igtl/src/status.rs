//! The gate's state as an OpenIGTLink STATUS: what 3D Slicer shows for the device
//! `GateStatus` (the name is configurable).
//!
//! | gate | CODE | ERROR_NAME | SUBCODE | STATUS_MESSAGE |
//! |---|---|---|---|---|
//! | tracking | 1 (OK) | `tracking` | reason bits | `tracking (track): none` |
//! | holding | 13 (not ready) | `holding` | reason bits | `holding (track): jaw-motion` |
//! | disarmed | 15 (disabled) | `disarmed` | reason bits | `disarmed (track): not-armed` |
//! | faulted | 2 (error) | `faulted` | reason bits | `faulted (track): stale-fault` |
//! | unknown | 7 (time out) | `unknown` | 0 | `no word from the gate for 1200 ms` |
//!
//! The reason bits leave out the limiter's (`Reasons::LIMITER`: speed and acceleration
//! limits, which change from one sample to the next while tracking), so the STATUS changes
//! only when the state or a hold reason does; the task reports the limiter's activity in
//! the message of each STATUS it sends, at most once a second otherwise.

use dynreg_messages::{GateMode, GateState, Reasons};

use crate::wire::{Name, Status};

/// OpenIGTLink status codes used here (from the protocol's list).
pub mod code {
    /// Invalid packet.
    pub const INVALID: u16 = 0;
    /// OK.
    pub const OK: u16 = 1;
    /// Unknown error.
    pub const UNKNOWN_ERROR: u16 = 2;
    /// Time out / connection lost.
    pub const TIME_OUT: u16 = 7;
    /// Configuration error.
    pub const CONFIG_ERROR: u16 = 10;
    /// Illegal or unknown instruction.
    pub const ILLEGAL_INSTRUCTION: u16 = 12;
    /// Device not ready.
    pub const NOT_READY: u16 = 13;
    /// Device disabled.
    pub const DISABLED: u16 = 15;
}

/// What is known of the gate at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GateKnown {
    /// A state heard recently.
    Heard {
        /// The state (`None`: a code this build does not know).
        state: Option<GateState>,
        /// The mode.
        mode: Option<GateMode>,
        /// Active reasons.
        reasons: Reasons,
    },
    /// Nothing heard for this long (`u64::MAX`: never).
    Silent {
        /// Since the last word, ns.
        for_ns: u64,
    },
}

/// The STATUS content for the gate.
pub fn gate_status(gate: GateKnown) -> Status {
    match gate {
        GateKnown::Heard {
            state,
            mode,
            reasons,
        } => {
            let (code, name) = match state {
                Some(GateState::Tracking) => (code::OK, "tracking"),
                Some(GateState::Holding) => (code::NOT_READY, "holding"),
                Some(GateState::Disarmed) => (code::DISABLED, "disarmed"),
                Some(GateState::Faulted) => (code::UNKNOWN_ERROR, "faulted"),
                None => (code::INVALID, "unknown-state"),
            };
            let mode = mode.map_or("?", |m| m.name());
            // The limiter's bits change from sample to sample: not part of the state.
            let reasons = Reasons(reasons.bits() & !Reasons::LIMITER.bits());
            Status {
                code,
                subcode: i64::from(reasons.bits()),
                error_name: Name::new(name).unwrap_or_default(),
                message: format!("{name} ({mode}): {reasons}"),
            }
        }
        GateKnown::Silent { for_ns } => Status {
            code: code::TIME_OUT,
            subcode: 0,
            error_name: Name::new("unknown").unwrap_or_default(),
            message: if for_ns == u64::MAX {
                "no word from the gate yet".to_owned()
            } else {
                format!("no word from the gate for {} ms", for_ns / 1_000_000)
            },
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_state_has_its_code_and_the_reasons_in_words() {
        let s = gate_status(GateKnown::Heard {
            state: Some(GateState::Holding),
            mode: Some(GateMode::Track),
            reasons: Reasons::JAW_MOTION | Reasons::OPERATOR_HOLD,
        });
        assert_eq!(s.code, code::NOT_READY);
        assert_eq!(s.error_name.as_str(), "holding");
        assert_eq!(
            s.subcode,
            i64::from((Reasons::JAW_MOTION | Reasons::OPERATOR_HOLD).bits())
        );
        assert_eq!(s.message, "holding (track): jaw-motion,operator-hold");
        let t = gate_status(GateKnown::Heard {
            state: Some(GateState::Tracking),
            mode: Some(GateMode::StopAndReplan),
            reasons: Reasons::empty(),
        });
        assert_eq!(
            (t.code, t.message.as_str()),
            (code::OK, "tracking (stop-and-replan): none")
        );
        let limited = gate_status(GateKnown::Heard {
            state: Some(GateState::Tracking),
            mode: Some(GateMode::Track),
            reasons: Reasons::ACCEL_LIMIT | Reasons::SPEED_LIMIT,
        });
        assert_eq!(
            (limited.subcode, limited.message.as_str()),
            (0, "tracking (track): none"),
            "the limiter is not a state"
        );
        let u = gate_status(GateKnown::Silent {
            for_ns: 1_200_000_000,
        });
        assert_eq!(u.code, code::TIME_OUT);
        assert_eq!(u.message, "no word from the gate for 1200 ms");
    }
}
