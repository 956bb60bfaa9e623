//! Whose miss is it: a round's lags above the period and the gate's stale-input holds set
//! against the host's own stalls, seen by a witness thread on each CPU at a real-time
//! priority above every stage (`dynreg_analysis::witness`). A miss that overlaps a stall of
//! any CPU's witness is the machine's (a top-priority thread did not run there either); one
//! that does not is dynreg's. Which CPU the late stage was on is not recorded, so a miss of
//! dynreg's own that falls in a stall of the other CPU is counted as the host's: the report
//! gives the share of the window some CPU was stalled, the chance of that.

use serde::Serialize;

use dynreg_analysis::witness::{HOST_STALL_NS, HostRecord, HostStalls};

use crate::trace::Window;

/// The witness's `SCHED_FIFO` priority: above every stage of the plan (30 at most) and the
/// simulated controller (24), so that its lateness is the host's alone.
pub const WITNESS_PRIORITY: i32 = 50;

/// A round's misses, told apart.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HostAttribution {
    /// The witness over the round's window.
    pub witness: HostStalls,
    /// Of the lags above the period, those during which a CPU's witness stalled too.
    pub over_period_in_stalls: u64,
    /// Of the commands held for stale input, those whose missing input span (the hold's
    /// `hold_span_ns` before it) overlaps a stall.
    pub stale_holds_in_stalls: u64,
}

/// Sets the misses of `window` against the witness: `late` are the `(t_sample, t_end)` of the
/// lags above the period, `stale_holds` when the gate published each stale-input hold, and
/// `hold_span_ns` how long input was missing before such a hold is sent.
pub fn attribute(
    record: &HostRecord,
    window: Window,
    late: &[(u64, u64)],
    stale_holds: &[u64],
    hold_span_ns: u64,
) -> HostAttribution {
    let stalled = |from: u64, to: u64| record.stalled_within(from, to, HOST_STALL_NS);
    HostAttribution {
        witness: record.stalls(window.start_ns, window.end_ns),
        over_period_in_stalls: late.iter().filter(|(a, b)| stalled(*a, *b)).count() as u64,
        stale_holds_in_stalls: stale_holds
            .iter()
            .filter(|t| window.contains(**t))
            .filter(|t| stalled(t.saturating_sub(hold_span_ns), **t))
            .count() as u64,
    }
}

impl HostAttribution {
    /// `; the host stalled a CPU N times (witnesses, max M µs late, share S): a of the lags
    /// above the period, b of the stale-input holds in a stall`, for a report line.
    pub fn to_text(&self, over_period: u64, stale_holds: u64) -> String {
        let w = &self.witness;
        let max = w.late_us.max.map_or("-".to_owned(), |m| format!("{m:.0}"));
        let mut s = format!(
            "; the host stalled a CPU {} times ({} {} witnesses, one per CPU, {} µs late at \
             most; a CPU stalled {:.1} % of the window)",
            w.stalls,
            w.cpus.len(),
            if w.fifo { "SCHED_FIFO" } else { "normal" },
            max,
            w.stalled_share * 100.0
        );
        if over_period > 0 {
            s += &format!(
                ", {} of the {over_period} above the period during a stall",
                self.over_period_in_stalls
            );
        }
        if stale_holds > 0 {
            s += &format!(
                ", {} of the {stale_holds} stale-input holds after one",
                self.stale_holds_in_stalls
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_analysis::witness::{Wake, WitnessRecord};

    #[test]
    fn a_miss_in_a_stall_is_the_hosts_and_one_outside_is_dynregs() {
        // The witness was due at 100 ms and ran at 104.5 ms; on time otherwise.
        let wakes = (1..200)
            .map(|k| Wake {
                deadline_ns: k * 1_000_000,
                late_ns: if k == 100 { 4_500_000 } else { 20_000 },
            })
            .collect();
        let record = HostRecord {
            cpus: vec![WitnessRecord {
                fifo: true,
                cpu: Some(1),
                wakes,
            }],
        };
        let window = Window {
            start_ns: 0,
            end_ns: 200_000_000,
        };
        // One lag spans the stall, one is far from it.
        let late = [(99_000_000, 103_000_000), (150_000_000, 152_500_000)];
        // A hold at 106 ms (input missing since 100 ms) and one at 180 ms.
        let holds = [106_000_000, 180_000_000, 300_000_000];
        let a = attribute(&record, window, &late, &holds, 6_000_000);
        assert_eq!(a.over_period_in_stalls, 1);
        assert_eq!(a.stale_holds_in_stalls, 1);
        assert_eq!(a.witness.stalls, 1);
        let text = a.to_text(2, 2);
        assert!(
            text.contains("stalled a CPU 1 times")
                && text.contains("a CPU stalled 2.2 % of the window")
                && text.contains("1 of the 2 above the period")
                && text.contains("1 of the 2 stale-input holds"),
            "{text}"
        );
    }
}
