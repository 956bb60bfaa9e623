//! The gate's reasons in words for the page, one sentence per [`Reasons`] bit (the names are
//! messages' own, `Reasons::NAMED`; the sentences say what the bit's documentation says).

use dynreg_messages::Reasons;

/// The words for one reason bit; `None` for a bit this table does not know (a test keeps
/// it complete).
pub fn reason_words(bit: Reasons) -> Option<&'static str> {
    let words = match bit {
        Reasons::STALE_INPUT => "no target within the hold timeout",
        Reasons::STALE_FAULT => "no target within the fault timeout",
        Reasons::ENCODER_JUMP => "a digitizer joint moved more in one period than the arm can",
        Reasons::INVALID_VALUE => "NaN, infinite or out-of-range values in the input",
        Reasons::JAW_MOTION => "the jaw moved (displacement or speed above threshold)",
        Reasons::STEP_LIMIT => "the target stepped further than the per-cycle limit",
        Reasons::SPEED_LIMIT => "Cartesian speed limit reached: the command was slowed",
        Reasons::ACCEL_LIMIT => "Cartesian acceleration limit reached: the command was slowed",
        Reasons::UNREACHABLE => "the target is unreachable by the robot",
        Reasons::NEAR_JOINT_LIMIT => "the target is within the margin of a joint limit",
        Reasons::NEAR_SINGULARITY => "the target is within the margin of a singularity",
        Reasons::TWO_SESSIONS => "two acquisition sessions publish at once",
        Reasons::FEEDBACK_MISMATCH => "the robot's feedback disagrees with the commands",
        Reasons::NOT_REGISTERED => "no registration, or registration and gate disagree",
        Reasons::OPERATOR_HOLD => "an operator asked to hold",
        Reasons::NOT_ARMED => "not armed by an operator",
        Reasons::OUTPUT_FAULT => "the output reported a lost link or a controller error",
        Reasons::APPROACHING => "approaching the released target through a bounded approach",
        Reasons::NEW_SESSION => "the acquisition session changed",
        Reasons::OUTSIDE_WORKSPACE => "the target is outside the configured workspace box",
        Reasons::OUTPUT_LOST => {
            "no fresh feedback from the output: nobody confirms what reaches the robot"
        }
        Reasons::OUTPUT_REFUSED => {
            "the output refused a command: re-approaching from its reference pose"
        }
        Reasons::DEGRADED_SAMPLE => {
            "the sample is not a fresh good reading (stale, resynced or out of range)"
        }
        Reasons::CONTROLLER_ERROR => {
            "the controller reported an error: latched until an operator resets"
        }
        Reasons::NOT_LIVE_SOURCE => {
            "the sample comes from a synthetic source while the output drives a real controller"
        }
        Reasons::PLANNED_MOVE => "a move along the treatment plan is under way",
        Reasons::PLAN_JUMP => {
            "the plan relation jumped faster than the plan feed: hold until armed again"
        }
        _ => return None,
    };
    Some(words)
}

/// One active reason: its name (as `dynreg status` prints it) and its words.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ReasonView {
    /// The name, e.g. `not-armed`.
    pub name: &'static str,
    /// What it means.
    pub words: &'static str,
}

/// The reasons set in `reasons`, in bit order, with their words.
pub fn reasons_in_words(reasons: Reasons) -> Vec<ReasonView> {
    Reasons::NAMED
        .iter()
        .filter(|(bit, _)| reasons.contains(*bit))
        .map(|(bit, name)| ReasonView {
            name,
            words: reason_words(*bit).unwrap_or("(no words for this reason)"),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_reason_has_words() {
        for (bit, name) in Reasons::NAMED {
            assert!(reason_words(*bit).is_some(), "{name} has no words");
        }
    }

    #[test]
    fn the_active_reasons_come_in_bit_order_with_their_names() {
        let v = reasons_in_words(Reasons::NOT_ARMED | Reasons::STALE_INPUT);
        assert_eq!(
            v.iter().map(|r| r.name).collect::<Vec<_>>(),
            ["stale-input", "not-armed"]
        );
        assert_eq!(v[1].words, "not armed by an operator");
        assert!(reasons_in_words(Reasons::empty()).is_empty());
    }
}
