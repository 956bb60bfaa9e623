//! The end-to-end lags above the period, one by one: each with its whole timeline split into
//! hops, so a tail can be traced to the stage that held it (`dynreg lag --late N`). The
//! feedback payload of a sample carries every stamp from the encoder read to the socket.

use std::collections::BinaryHeap;

use serde::Serialize;

use dynreg_messages::Timeline;

/// One end-to-end lag above the period.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LateSample {
    /// Its acquisition session.
    pub session: u64,
    /// Its sequence number in the session.
    pub seq: u64,
    /// The encoder read, `CLOCK_MONOTONIC` ns (to set against a trace or a witness).
    pub t_sample_ns: u64,
    /// `t_out_sent − t_sample`, µs.
    pub e2e_us: f64,
    /// The hops in pipeline order, µs (`null`: a stamp missing).
    pub hops_us: LateHops,
    /// The largest hop's name (`acq→reg`, `gate`, ...): where the time went.
    pub slowest: &'static str,
}

/// The hops of one sample, µs, named as the report's per-hop rows.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LateHops {
    /// Inside acquisition.
    pub acq: Option<f64>,
    /// The joints service.
    pub acq_to_reg: Option<f64>,
    /// Inside registration.
    pub reg: Option<f64>,
    /// The target service.
    pub reg_to_gate: Option<f64>,
    /// Inside the gate.
    pub gate: Option<f64>,
    /// The command service.
    pub gate_to_out: Option<f64>,
    /// Inside the output.
    pub out: Option<f64>,
}

/// The hop names, in [`LateHops`] order.
pub const HOP_NAMES: [&str; 7] = [
    "acq",
    "acq→reg",
    "reg",
    "reg→gate",
    "gate",
    "gate→out",
    "out",
];

impl LateHops {
    fn of(tl: &Timeline) -> Self {
        let hop = |from: u64, to: u64| {
            (from != 0 && to != 0 && to >= from).then(|| (to - from) as f64 / 1000.0)
        };
        LateHops {
            acq: hop(tl.t_sample_ns, tl.t_acq_send_ns),
            acq_to_reg: hop(tl.t_acq_send_ns, tl.t_reg_recv_ns),
            reg: hop(tl.t_reg_recv_ns, tl.t_reg_send_ns),
            reg_to_gate: hop(tl.t_reg_send_ns, tl.t_gate_recv_ns),
            gate: hop(tl.t_gate_recv_ns, tl.t_gate_send_ns),
            gate_to_out: hop(tl.t_gate_send_ns, tl.t_out_recv_ns),
            out: hop(tl.t_out_recv_ns, tl.t_out_sent_ns),
        }
    }

    /// The hops in order.
    pub fn values(&self) -> [Option<f64>; 7] {
        [
            self.acq,
            self.acq_to_reg,
            self.reg,
            self.reg_to_gate,
            self.gate,
            self.gate_to_out,
            self.out,
        ]
    }
}

impl LateSample {
    /// The sample whose feedback carried `tl`, late by `lag_ns` end to end.
    pub fn new(session: u64, seq: u64, tl: &Timeline, lag_ns: u64) -> Self {
        let hops = LateHops::of(tl);
        let slowest = hops
            .values()
            .iter()
            .zip(HOP_NAMES)
            .filter_map(|(v, name)| v.map(|v| (v, name)))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map_or("-", |(_, name)| name);
        LateSample {
            session,
            seq,
            t_sample_ns: tl.t_sample_ns,
            e2e_us: lag_ns as f64 / 1000.0,
            hops_us: hops,
            slowest,
        }
    }
}

/// Keeps the earliest `limit` late samples by encoder read, however many come and in
/// whatever order (a session's lags are judged once its period is known, so some arrive
/// late): memory stays `limit` samples for any recording.
#[derive(Debug, Clone, Default)]
pub(super) struct LateAcc {
    limit: usize,
    /// A max-heap on `t_sample_ns`: the latest kept is the one to drop.
    kept: BinaryHeap<ByTime>,
}

#[derive(Debug, Clone)]
struct ByTime(LateSample);

impl PartialEq for ByTime {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == std::cmp::Ordering::Equal
    }
}
impl Eq for ByTime {}
impl PartialOrd for ByTime {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for ByTime {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.0.t_sample_ns, self.0.session, self.0.seq).cmp(&(
            other.0.t_sample_ns,
            other.0.session,
            other.0.seq,
        ))
    }
}

impl LateAcc {
    pub(super) fn new(limit: usize) -> Self {
        Self {
            limit,
            kept: BinaryHeap::with_capacity(limit.min(4096) + 1),
        }
    }

    /// Notes a late sample (built only when it may be kept).
    pub(super) fn add(&mut self, session: u64, seq: u64, tl: &Timeline, lag_ns: u64) {
        if self.limit == 0 {
            return;
        }
        if self.kept.len() == self.limit
            && self
                .kept
                .peek()
                .is_some_and(|latest| latest.0.t_sample_ns <= tl.t_sample_ns)
        {
            return;
        }
        self.kept
            .push(ByTime(LateSample::new(session, seq, tl, lag_ns)));
        if self.kept.len() > self.limit {
            self.kept.pop();
        }
    }

    /// The kept samples, earliest first.
    pub(super) fn finish(self) -> Vec<LateSample> {
        self.kept
            .into_sorted_vec()
            .into_iter()
            .map(|b| b.0)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timeline(t0: u64, hops_us: [u64; 7]) -> Timeline {
        let mut hops_ns = [0; 8];
        for (ns, us) in hops_ns.iter_mut().zip(hops_us) {
            *ns = us * 1000;
        }
        crate::synthetic::SyntheticSample::new(1, t0, hops_ns).full_timeline()
    }

    #[test]
    fn a_late_sample_names_the_hop_that_held_it() {
        let tl = timeline(1_000_000, [1, 4571, 13, 38, 6, 34, 1]);
        let s = LateSample::new(7, 639, &tl, 4_664_000);
        assert_eq!(s.slowest, "acq→reg");
        assert_eq!(s.hops_us.acq_to_reg, Some(4571.0));
        assert_eq!(s.e2e_us, 4664.0);
        // A missing stamp is no hop, not a negative one.
        let mut cut = tl;
        cut.t_gate_recv_ns = 0;
        let s = LateSample::new(7, 639, &cut, 4_664_000);
        assert_eq!((s.hops_us.reg_to_gate, s.hops_us.gate), (None, None));
    }

    #[test]
    fn the_earliest_are_kept_whatever_the_order_they_come_in() {
        let mut acc = LateAcc::new(3);
        for (seq, t) in [(5u64, 50u64), (1, 10), (9, 90), (3, 30), (2, 20), (8, 80)] {
            acc.add(
                1,
                seq,
                &timeline(t * 1_000_000, [1, 2500, 1, 1, 1, 1, 1]),
                2_506_000,
            );
        }
        let kept: Vec<u64> = acc.finish().iter().map(|s| s.seq).collect();
        assert_eq!(kept, vec![1, 2, 3]);
        let mut none = LateAcc::new(0);
        none.add(1, 1, &timeline(1, [1; 7]), 7_000);
        assert!(none.finish().is_empty());
    }
}
