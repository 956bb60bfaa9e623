//! The mapping from the pipeline's CLOCK_MONOTONIC time to wall-clock time, written once at
//! the start of a recording so its monotonic stamps can be placed in calendar time.

use std::collections::BTreeMap;

use dynreg_bb::Utc;
use dynreg_bb::clock::{now_ns, unix_now_ns};

/// The name of the metadata record holding the clock anchor.
pub const CLOCK_METADATA: &str = "dynreg.clock";

/// One instant read on both clocks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockAnchor {
    /// CLOCK_MONOTONIC, ns.
    pub monotonic_ns: u64,
    /// CLOCK_REALTIME, ns since the Unix epoch (UTC).
    pub realtime_unix_ns: u64,
}

impl ClockAnchor {
    /// Reads both clocks now; the monotonic value is the midpoint of two reads around the
    /// wall-clock read, so the pair is off by at most half the read time.
    pub fn now() -> Self {
        let a = now_ns();
        let wall = unix_now_ns();
        let b = now_ns();
        Self {
            monotonic_ns: a + (b.saturating_sub(a)) / 2,
            realtime_unix_ns: wall,
        }
    }

    /// The wall-clock time (Unix ns) of a monotonic stamp, by this anchor.
    pub fn realtime_of(&self, monotonic_ns: u64) -> i128 {
        i128::from(self.realtime_unix_ns) + i128::from(monotonic_ns) - i128::from(self.monotonic_ns)
    }

    /// The anchor as the `dynreg.clock` metadata map.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("clock".into(), "CLOCK_MONOTONIC".into()),
            ("monotonic_ns".into(), self.monotonic_ns.to_string()),
            ("realtime_unix_ns".into(), self.realtime_unix_ns.to_string()),
            (
                "realtime_utc".into(),
                Utc::from_unix_ns(self.realtime_unix_ns).rfc3339_millis(),
            ),
        ])
    }

    /// Reads a `dynreg.clock` map back; `None` when a number is missing or garbled.
    pub fn from_metadata(map: &BTreeMap<String, String>) -> Option<Self> {
        Some(Self {
            monotonic_ns: map.get("monotonic_ns")?.parse().ok()?,
            realtime_unix_ns: map.get("realtime_unix_ns")?.parse().ok()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anchor_round_trip_and_mapping() {
        let a = ClockAnchor::now();
        assert!(a.monotonic_ns > 0 && a.realtime_unix_ns > 1_600_000_000_000_000_000);
        let back = ClockAnchor::from_metadata(&a.to_metadata()).unwrap();
        assert_eq!(back, a);
        assert_eq!(
            a.to_metadata()["realtime_utc"],
            Utc::from_unix_ns(a.realtime_unix_ns).rfc3339_millis()
        );
        assert_eq!(
            a.realtime_of(a.monotonic_ns + 5),
            i128::from(a.realtime_unix_ns) + 5
        );
    }
}
