//! The mapping from the pipeline's CLOCK_MONOTONIC time to wall-clock time, written once at
//! the start of a recording so its monotonic stamps can be placed in calendar time.

use std::collections::BTreeMap;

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

fn read_clock(clock: libc::clockid_t) -> Option<u64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec to a valid pointer; it has no other effect.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    if rc != 0 || ts.tv_sec < 0 || ts.tv_nsec < 0 {
        return None;
    }
    Some((ts.tv_sec as u64).saturating_mul(1_000_000_000) + ts.tv_nsec as u64)
}

/// CLOCK_MONOTONIC now, ns (0 if the clock cannot be read, which Linux never does).
pub fn monotonic_now_ns() -> u64 {
    read_clock(libc::CLOCK_MONOTONIC).unwrap_or(0)
}

impl ClockAnchor {
    /// Reads both clocks now; the monotonic value is the midpoint of two reads around the
    /// wall-clock read, so the pair is off by at most half the read time.
    pub fn now() -> Self {
        let a = monotonic_now_ns();
        let wall = read_clock(libc::CLOCK_REALTIME).unwrap_or(0);
        let b = monotonic_now_ns();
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
            ("realtime_utc".into(), rfc3339_utc(self.realtime_unix_ns)),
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

/// `YYYY-MM-DDTHH:MM:SS.mmmZ` for Unix ns.
pub fn rfc3339_utc(unix_ns: u64) -> String {
    let (date, (h, m, s), ms) = civil(unix_ns);
    format!("{}T{h:02}:{m:02}:{s:02}.{ms:03}Z", date)
}

/// `YYYYMMDDTHHMMSSZ` for Unix ns: a stamp fit for a file name.
pub fn file_stamp_utc(unix_ns: u64) -> String {
    let (date, (h, m, s), _) = civil(unix_ns);
    format!("{}T{h:02}{m:02}{s:02}Z", date.replace('-', ""))
}

fn civil(unix_ns: u64) -> (String, (u64, u64, u64), u64) {
    let secs = unix_ns / 1_000_000_000;
    let ms = (unix_ns % 1_000_000_000) / 1_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Howard Hinnant's days-to-civil algorithm (proleptic Gregorian calendar).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    (
        format!("{year:04}-{month:02}-{d:02}"),
        (rem / 3600, (rem % 3600) / 60, rem % 60),
        ms,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates() {
        assert_eq!(rfc3339_utc(0), "1970-01-01T00:00:00.000Z");
        // 2024-02-29T12:34:56.789Z, a leap day.
        assert_eq!(
            rfc3339_utc(1_709_210_096_789_000_000),
            "2024-02-29T12:34:56.789Z"
        );
        assert_eq!(
            file_stamp_utc(1_709_210_096_789_000_000),
            "20240229T123456Z"
        );
    }

    #[test]
    fn anchor_round_trip_and_mapping() {
        let a = ClockAnchor::now();
        assert!(a.monotonic_ns > 0 && a.realtime_unix_ns > 1_600_000_000_000_000_000);
        let back = ClockAnchor::from_metadata(&a.to_metadata()).unwrap();
        assert_eq!(back, a);
        assert_eq!(
            a.realtime_of(a.monotonic_ns + 5),
            i128::from(a.realtime_unix_ns) + 5
        );
    }
}
