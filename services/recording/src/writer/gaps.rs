//! Gap accounting: which sequence numbers the recorder never saw, per channel.
//!
//! Sequence numbers must be consecutive within a stream (an acquisition session for the
//! pipeline channels, a process for heartbeats). A new stream starts a new expectation, so a
//! swap or restart is never a gap; a jump within a stream is. The recorder cannot tell who
//! lost a sample (an upstream stage or its own subscriber); `dynreg lag` works that out by
//! comparing channels. The subscriber overflow counts handed in by the process are the
//! recorder's own losses.

use std::collections::{BTreeMap, HashMap};

use dynreg_messages::service::Topic;
use serde::Serialize;

use super::recordable::{topic_index, topic_of_suffix};

/// The name of the metadata record the gap counts are written to.
pub const GAPS_METADATA: &str = "dynreg.gaps";

/// The gap counts of one channel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ChannelGaps {
    /// Messages recorded on the channel.
    pub messages: u64,
    /// Sequence numbers skipped within a stream (samples the recorder never saw here).
    pub lost: u64,
    /// How many jumps those skipped numbers came in.
    pub gap_events: u64,
    /// Messages whose sequence number repeated the previous one of their stream.
    pub repeated: u64,
    /// Messages whose sequence number went backwards within their stream.
    pub out_of_order: u64,
    /// Messages not counted (synthetic commands and their feedback).
    pub uncounted: u64,
    /// Streams (sessions, or processes for heartbeats) seen.
    pub streams: u64,
    /// Overflow drops the writer was told of ([`GapCounter::add_overflow`]); 0 from
    /// `dynreg-recorder`, whose iceoryx2 subscriber drops silently (the drops are in `lost`).
    pub overflow: u64,
}

/// Gap counts of every channel.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GapReport {
    channels: [ChannelGaps; Topic::ALL.len()],
}

impl GapReport {
    /// The counts of one channel.
    pub fn channel(&self, topic: Topic) -> &ChannelGaps {
        &self.channels[topic_index(topic)]
    }

    /// Every channel with its topic, in pipeline order.
    pub fn iter(&self) -> impl Iterator<Item = (Topic, &ChannelGaps)> {
        Topic::ALL.into_iter().map(|t| (t, self.channel(t)))
    }

    /// Sequence numbers skipped on all channels together.
    pub fn total_lost(&self) -> u64 {
        self.channels.iter().map(|c| c.lost).sum()
    }

    /// Overflow drops on all channels together.
    pub fn total_overflow(&self) -> u64 {
        self.channels.iter().map(|c| c.overflow).sum()
    }

    /// True when nothing was lost, repeated out of order or dropped on overflow.
    pub fn is_clean(&self) -> bool {
        self.channels
            .iter()
            .all(|c| c.lost == 0 && c.out_of_order == 0 && c.overflow == 0)
    }

    /// The metadata record's map: `<channel>.<count>` keys (`joints.lost`, `status.overflow`,
    /// ...) with decimal values, plus `total.lost` and `total.overflow`.
    pub fn to_metadata(&self, complete: bool) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        for (topic, c) in self.iter() {
            let t = topic.suffix();
            for (k, v) in [
                ("messages", c.messages),
                ("lost", c.lost),
                ("gap_events", c.gap_events),
                ("repeated", c.repeated),
                ("out_of_order", c.out_of_order),
                ("uncounted", c.uncounted),
                ("streams", c.streams),
                ("overflow", c.overflow),
            ] {
                m.insert(format!("{t}.{k}"), v.to_string());
            }
        }
        m.insert("total.lost".into(), self.total_lost().to_string());
        m.insert("total.overflow".into(), self.total_overflow().to_string());
        // A snapshot written at a flush is superseded by later ones and by the final one.
        m.insert("complete".into(), complete.to_string());
        m
    }

    /// Reads a map written by [`GapReport::to_metadata`]; unknown keys are ignored so that a
    /// newer recorder's record still reads. Returns the report and whether it was the final
    /// one, or the first key whose value is not a number.
    pub fn from_metadata(map: &BTreeMap<String, String>) -> Result<(GapReport, bool), String> {
        let mut r = GapReport::default();
        for (k, v) in map {
            let Some((t, field)) = k.split_once('.') else {
                continue;
            };
            let Some(topic) = topic_of_suffix(t) else {
                continue;
            };
            let n: u64 = v
                .parse()
                .map_err(|_| format!("{GAPS_METADATA}: {k}: expected a count, found {v:?}"))?;
            let c = &mut r.channels[topic_index(topic)];
            match field {
                "messages" => c.messages = n,
                "lost" => c.lost = n,
                "gap_events" => c.gap_events = n,
                "repeated" => c.repeated = n,
                "out_of_order" => c.out_of_order = n,
                "uncounted" => c.uncounted = n,
                "streams" => c.streams = n,
                "overflow" => c.overflow = n,
                _ => {}
            }
        }
        let complete = map.get("complete").is_some_and(|v| v == "true");
        Ok((r, complete))
    }
}

/// Counts gaps as messages arrive.
#[derive(Debug, Default)]
pub struct GapCounter {
    report: GapReport,
    /// (channel index, stream) -> last sequence number seen.
    last: HashMap<(usize, u64), u64>,
}

impl GapCounter {
    /// A counter with nothing seen.
    pub fn new() -> Self {
        Self::default()
    }

    /// Accounts one message of `topic` with `seq` in `stream` (`None`: not counted).
    pub fn observe(&mut self, topic: Topic, stream: Option<u64>, seq: u64) {
        let i = topic_index(topic);
        let c = &mut self.report.channels[i];
        c.messages += 1;
        let Some(stream) = stream else {
            c.uncounted += 1;
            return;
        };
        match self.last.get_mut(&(i, stream)) {
            None => {
                c.streams += 1;
                self.last.insert((i, stream), seq);
            }
            Some(last) => {
                if seq == last.wrapping_add(1) {
                    *last = seq;
                } else if seq > *last {
                    c.lost += seq - *last - 1;
                    c.gap_events += 1;
                    *last = seq;
                } else if seq == *last {
                    c.repeated += 1;
                } else {
                    c.out_of_order += 1;
                }
            }
        }
    }

    /// Adds `count` overflow drops the process's subscriber reported on `topic`.
    pub fn add_overflow(&mut self, topic: Topic, count: u64) {
        let c = &mut self.report.channels[topic_index(topic)];
        c.overflow = c.overflow.saturating_add(count);
    }

    /// The counts so far.
    pub fn report(&self) -> &GapReport {
        &self.report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jumps_within_a_session_are_lost_samples() {
        let mut g = GapCounter::new();
        for seq in [1, 2, 3, 7, 8, 10] {
            g.observe(Topic::Joints, Some(42), seq);
        }
        let c = g.report().channel(Topic::Joints);
        assert_eq!((c.messages, c.lost, c.gap_events, c.streams), (6, 4, 2, 1));
    }

    #[test]
    fn a_new_session_resets_the_expectation() {
        let mut g = GapCounter::new();
        for seq in [5, 6] {
            g.observe(Topic::Target, Some(1), seq);
        }
        for seq in [1, 2, 3] {
            g.observe(Topic::Target, Some(2), seq);
        }
        // The old session continuing (two acquisitions at once) is still consecutive.
        g.observe(Topic::Target, Some(1), 7);
        let c = g.report().channel(Topic::Target);
        assert_eq!((c.lost, c.streams, c.messages), (0, 2, 6));
        assert!(g.report().is_clean());
    }

    #[test]
    fn repeats_reorders_uncounted_and_overflow() {
        let mut g = GapCounter::new();
        g.observe(Topic::Command, Some(1), 4);
        g.observe(Topic::Command, Some(1), 4);
        g.observe(Topic::Command, Some(1), 3);
        g.observe(Topic::Command, None, 4);
        g.add_overflow(Topic::Command, 9);
        let c = *g.report().channel(Topic::Command);
        assert_eq!(
            (c.repeated, c.out_of_order, c.uncounted, c.overflow),
            (1, 1, 1, 9)
        );
        assert_eq!(g.report().total_overflow(), 9);
        assert!(!g.report().is_clean());
    }

    #[test]
    fn channels_are_counted_apart() {
        let mut g = GapCounter::new();
        g.observe(Topic::Joints, Some(1), 1);
        g.observe(Topic::Feedback, Some(1), 1);
        g.observe(Topic::Feedback, Some(1), 3);
        assert_eq!(g.report().channel(Topic::Joints).lost, 0);
        assert_eq!(g.report().channel(Topic::Feedback).lost, 1);
        assert_eq!(g.report().total_lost(), 1);
    }

    #[test]
    fn metadata_round_trip() {
        let mut g = GapCounter::new();
        g.observe(Topic::Status, Some(3), 1);
        g.observe(Topic::Status, Some(3), 5);
        g.add_overflow(Topic::Joints, 2);
        let m = g.report().to_metadata(true);
        assert_eq!(m["status.lost"], "3");
        assert_eq!(m["joints.overflow"], "2");
        let (back, complete) = GapReport::from_metadata(&m).unwrap();
        assert!(complete);
        assert_eq!(&back, g.report());
        let mut bad = m.clone();
        bad.insert("joints.lost".into(), "many".into());
        let e = GapReport::from_metadata(&bad).unwrap_err();
        assert!(e.contains("joints.lost"), "{e}");
    }
}
