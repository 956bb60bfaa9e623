//! What one round saw, the same for both chains: the samples the source stamped and the
//! samples the sink got, with the sink's arrival stamp. End-to-end lag is
//! `t_end_ns − t_sample_ns` on both sides (for the pipeline: `t_out_sent_ns − t_sample_ns`,
//! as `dynreg lag` computes it from the recording; for a sample the output did not send on,
//! because the gate held it or a newer one superseded it, `t_out_recv_ns − t_sample_ns`, so
//! that a sample held for arriving late still counts with its lag).

use std::collections::HashSet;

use serde::Serialize;

use crate::stats::Latencies;

/// A sample's identity: acquisition session and sequence number.
pub type Key = (u64, u64);

/// A sample the source stamped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sent {
    /// Its identity.
    pub key: Key,
    /// The source's `CLOCK_MONOTONIC` stamp.
    pub t_sample_ns: u64,
}

/// A sample that reached the sink.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arrived {
    /// Its identity.
    pub key: Key,
    /// The source's stamp, as carried through.
    pub t_sample_ns: u64,
    /// When the sink had it (the UDP sink's arrival stamp; the pipeline's `t_out_sent_ns`,
    /// or `t_out_recv_ns` when the output sent nothing for it).
    pub t_end_ns: u64,
    /// The sink handed it on: for the pipeline, the output sent the command (false: the gate
    /// held it, or a newer command superseded it).
    pub sent_on: bool,
    /// Not sent because a newer command went out in its place (the pipeline's feedback
    /// flagged `superseded`): not a hold.
    pub superseded: bool,
}

/// One round's samples.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    /// Stamped by the source.
    pub sent: Vec<Sent>,
    /// Reached the sink.
    pub arrived: Vec<Arrived>,
}

/// A measured stretch of time, `CLOCK_MONOTONIC` ns, `[start, end)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Window {
    /// First instant in it.
    pub start_ns: u64,
    /// First instant after it.
    pub end_ns: u64,
}

impl Window {
    /// True when `t` is in the window.
    pub fn contains(&self, t: u64) -> bool {
        t >= self.start_ns && t < self.end_ns
    }

    /// Its length.
    pub fn len_ns(&self) -> u64 {
        self.end_ns.saturating_sub(self.start_ns)
    }
}

/// The samples stamped in a window, and what became of them.
#[derive(Debug, Clone, Default)]
pub struct WindowResult {
    /// End-to-end lags of those that reached the sink.
    pub latencies: Latencies,
    /// Stamped in the window (by the source, or seen arriving).
    pub expected: u64,
    /// Reached the sink.
    pub delivered: u64,
    /// Reached the sink but were not sent on, and not superseded: the gate held them
    /// (`dynreg lag` leaves these out of its e2e, the benchmark keeps them, with the
    /// output's arrival stamp).
    pub held: u64,
    /// Reached the sink and not sent because a newer command went out in their place (kept
    /// in the e2e with the output's arrival stamp, as the held ones).
    pub superseded: u64,
    /// Never reached the sink.
    pub lost: u64,
}

impl Trace {
    /// The samples stamped in `w`: their lags and how many were lost. A sample counts once
    /// (its first arrival), so a duplicate cannot hide a loss.
    pub fn window(&self, w: Window) -> WindowResult {
        let mut r = WindowResult::default();
        let mut expected: HashSet<Key> = self
            .sent
            .iter()
            .filter(|s| w.contains(s.t_sample_ns))
            .map(|s| s.key)
            .collect();
        let mut seen: HashSet<Key> = HashSet::new();
        for a in self.arrived.iter().filter(|a| w.contains(a.t_sample_ns)) {
            if !seen.insert(a.key) {
                continue;
            }
            expected.insert(a.key);
            r.delivered += 1;
            if a.t_end_ns >= a.t_sample_ns {
                r.latencies.record_ns(a.t_end_ns - a.t_sample_ns);
            }
            if a.superseded {
                r.superseded += 1;
            } else if !a.sent_on {
                r.held += 1;
            }
        }
        r.expected = expected.len() as u64;
        r.lost = r.expected - r.delivered;
        r
    }

    /// `(t_sample, t_end)` of the samples stamped in `w` whose first arrival came more than
    /// `limit_ns` after their stamp: the deadlines missed, to set against the host's stalls.
    pub fn late_spans(&self, w: Window, limit_ns: u64) -> Vec<(u64, u64)> {
        let mut seen: HashSet<Key> = HashSet::new();
        self.arrived
            .iter()
            .filter(|a| w.contains(a.t_sample_ns) && seen.insert(a.key))
            .filter(|a| a.t_end_ns.saturating_sub(a.t_sample_ns) > limit_ns)
            .map(|a| (a.t_sample_ns, a.t_end_ns))
            .collect()
    }

    /// How many samples the sink had within `w` (by its own stamp): what a stage handled in a
    /// traced window.
    pub fn arrived_in(&self, w: Window) -> u64 {
        let mut seen: HashSet<Key> = HashSet::new();
        self.arrived
            .iter()
            .filter(|a| w.contains(a.t_end_ns) && seen.insert(a.key))
            .count() as u64
    }

    /// The first sample stamped after `t_ns` to reach the sink (with `sent_only`, the first
    /// the sink sent on): the first one through after a kill at `t_ns`.
    pub fn first_through_after(&self, t_ns: u64, sent_only: bool) -> Option<Arrived> {
        self.arrived
            .iter()
            .filter(|a| a.t_sample_ns > t_ns && (a.sent_on || !sent_only))
            .min_by_key(|a| a.t_end_ns)
            .copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sent(seq: u64, t: u64) -> Sent {
        Sent {
            key: (1, seq),
            t_sample_ns: t,
        }
    }

    fn arrived(seq: u64, t: u64, lag: u64, sent_on: bool) -> Arrived {
        Arrived {
            key: (1, seq),
            t_sample_ns: t,
            t_end_ns: t + lag,
            sent_on,
            superseded: false,
        }
    }

    /// Ten samples every 2 ms from t = 1000 ns; 4 lost, 7 held, 9 superseded, 2 arrives twice.
    fn trace() -> Trace {
        let sent = (1..=10).map(|s| sent(s, 1000 + s * 2_000_000)).collect();
        let mut got: Vec<Arrived> = (1..=10)
            .filter(|s| *s != 4)
            .map(|s| arrived(s, 1000 + s * 2_000_000, s * 10_000, s != 7))
            .collect();
        got.push(arrived(2, 1000 + 4_000_000, 999_000, true));
        // 9: not sent, a newer command went out in its place.
        let nine = got.iter_mut().find(|a| a.key.1 == 9).unwrap();
        nine.sent_on = false;
        nine.superseded = true;
        Trace { sent, arrived: got }
    }

    #[test]
    fn a_window_counts_lost_held_and_duplicates_once() {
        let all = Window {
            start_ns: 0,
            end_ns: u64::MAX,
        };
        let r = trace().window(all);
        assert_eq!(r.expected, 10);
        assert_eq!(r.delivered, 9);
        assert_eq!(r.lost, 1);
        assert_eq!((r.held, r.superseded), (1, 1));
        // The held sample counts with its lag too.
        assert_eq!(r.latencies.len(), 9);
        // The duplicate of seq 2 (999 µs) is not a latency: the first arrival was 20 µs.
        assert!(r.latencies.summary().unwrap().max < 101.0);
    }

    #[test]
    fn a_window_takes_the_samples_stamped_inside_it() {
        // Samples 3..=5 (t = 6, 8, 10 ms + 1 µs).
        let w = Window {
            start_ns: 6_000_000,
            end_ns: 11_000_000,
        };
        let r = trace().window(w);
        assert_eq!((r.expected, r.delivered, r.lost), (3, 2, 1));
        let s = r.latencies.summary().unwrap();
        assert!((s.p50 - 30.0).abs() < 0.1 && (s.max - 50.0).abs() < 0.1);
    }

    #[test]
    fn a_sample_seen_only_at_the_sink_is_expected_too() {
        let t = Trace {
            sent: vec![],
            arrived: vec![arrived(5, 100, 10, true)],
        };
        let r = t.window(Window {
            start_ns: 0,
            end_ns: 1000,
        });
        assert_eq!((r.expected, r.delivered, r.lost), (1, 1, 0));
    }

    #[test]
    fn late_spans_are_the_first_arrivals_above_the_limit() {
        let all = Window {
            start_ns: 0,
            end_ns: u64::MAX,
        };
        // Lags s*10 µs: 8, 9, 10 are above 75 µs (4 was lost); the late duplicate of 2
        // (999 µs) is not its first arrival.
        let spans = trace().late_spans(all, 75_000);
        let seqs: Vec<u64> = spans.iter().map(|(t, _)| (t - 1000) / 2_000_000).collect();
        assert_eq!(seqs, [8, 9, 10]);
        assert_eq!(spans[0].1 - spans[0].0, 80_000);
    }

    #[test]
    fn arrivals_in_a_window_by_the_sinks_stamp() {
        let t = trace();
        // Sink stamps: seq s at 1000 + s*2 ms + s*10 µs; the duplicate of 2 is not counted.
        let w = Window {
            start_ns: 0,
            end_ns: 7_000_000,
        };
        assert_eq!(t.arrived_in(w), 3);
    }

    #[test]
    fn first_through_after_a_kill_is_the_earliest_fresh_sample_at_the_sink() {
        let mut t = trace();
        // An old sample (seq 3) that arrives late must not count as the first fresh one.
        t.arrived
            .push(arrived(3, 1000 + 6_000_000, 50_000_000, true));
        let first = t.first_through_after(13_000_000, false).unwrap();
        assert_eq!(first.key, (1, 7));
        // Seq 7 was held: the first one the output sent on is 8.
        let sent = t.first_through_after(13_000_000, true).unwrap();
        assert_eq!(sent.key, (1, 8));
        assert!(t.first_through_after(1_000_000_000, false).is_none());
    }
}
