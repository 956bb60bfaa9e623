//! The nominal acquisition period of each session (given, recorded or assumed) and the
//! deadline misses counted against it.

use super::analyse::LagAnalyzer;
use super::report::{ASSUMED_PERIOD_NS, PeriodSource};

impl LagAnalyzer {
    /// The nominal period of `session`, ns: the option's, the recorded one, or the assumed.
    pub(super) fn period_of(&self, session: u64) -> u64 {
        self.options
            .period_ns
            .or(self.periods.get(&session).copied())
            .unwrap_or(ASSUMED_PERIOD_NS)
    }

    /// Counts the pending lags of `session` (all of them with `None`) against its period.
    pub(super) fn settle_deadlines(&mut self, session: Option<u64>) {
        let pending = std::mem::take(&mut self.pending_deadline);
        for (s, seq, lag, tl) in pending {
            if session.is_none_or(|want| want == s) {
                let period = self.period_of(s);
                self.judge_deadline(s, seq, lag, &tl, period);
            } else {
                self.pending_deadline.push((s, seq, lag, tl));
            }
        }
    }

    /// Counts an end-to-end lag against its session's period, and keeps it one by one when
    /// above (`--late`).
    pub(super) fn judge_deadline(
        &mut self,
        session: u64,
        seq: u64,
        lag: u64,
        tl: &dynreg_messages::Timeline,
        period: u64,
    ) {
        if lag > period {
            self.deadline_misses += 1;
            self.late.add(session, seq, tl, lag);
        }
    }

    /// The report's period, where it came from, and a note when it was not recorded.
    pub(super) fn report_period(&self) -> (u64, PeriodSource, Option<String>) {
        if let Some(p) = self.options.period_ns {
            return (p, PeriodSource::Option, None);
        }
        let known = self
            .sessions
            .iter()
            .filter(|(id, _)| self.periods.contains_key(id))
            .count();
        let first = self.sessions.first().map(|(id, _)| self.period_of(*id));
        let assumed_us = ASSUMED_PERIOD_NS / 1000;
        if known == 0 {
            let note = format!(
                "the recording does not say the acquisition's period (no acquisition heartbeat \
                 with period_ns: recorded before it was, or no heartbeat recorded): the deadline \
                 and the jitter are measured from an assumed {assumed_us} µs; --period-us N sets it"
            );
            (ASSUMED_PERIOD_NS, PeriodSource::Assumed, Some(note))
        } else if known < self.sessions.len() {
            let note = format!(
                "{} of {} sessions do not record the acquisition's period: those are measured \
                 from an assumed {assumed_us} µs (see sessions[].period_us); --period-us N sets it",
                self.sessions.len() - known,
                self.sessions.len()
            );
            (
                first.unwrap_or(ASSUMED_PERIOD_NS),
                PeriodSource::Partly,
                Some(note),
            )
        } else {
            (
                first.unwrap_or(ASSUMED_PERIOD_NS),
                PeriodSource::Recording,
                None,
            )
        }
    }
}
