//! A Unix time as a UTC calendar date and time, without a date library, and the text forms
//! dynreg writes: in recordings, calibration files, run folders and reports.

/// A UTC calendar date and time (proleptic Gregorian; Unix time has no leap seconds).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Utc {
    /// The year, e.g. 2026.
    pub year: i64,
    /// 1..=12.
    pub month: u32,
    /// 1..=31.
    pub day: u32,
    /// 0..=23.
    pub hour: u32,
    /// 0..=59.
    pub minute: u32,
    /// 0..=59.
    pub second: u32,
    /// Milliseconds into the second, 0..=999.
    pub millis: u32,
}

impl Utc {
    /// The date and time of `unix_ns` ns since the Unix epoch.
    pub fn from_unix_ns(unix_ns: u64) -> Self {
        let millis = ((unix_ns % 1_000_000_000) / 1_000_000) as u32;
        Self {
            millis,
            ..Self::from_unix_s(unix_ns / 1_000_000_000)
        }
    }

    /// The date and time of `unix_s` seconds since the Unix epoch.
    pub fn from_unix_s(unix_s: u64) -> Self {
        let (year, month, day) = civil_from_days((unix_s / 86_400) as i64);
        let rem = (unix_s % 86_400) as u32;
        Self {
            year,
            month,
            day,
            hour: rem / 3600,
            minute: rem % 3600 / 60,
            second: rem % 60,
            millis: 0,
        }
    }

    /// Now, by the wall clock.
    pub fn now() -> Self {
        Self::from_unix_ns(crate::clock::unix_now_ns())
    }

    /// `YYYY-MM-DDTHH:MM:SSZ` (RFC 3339, whole seconds).
    pub fn rfc3339(&self) -> String {
        format!("{}T{}Z", self.date(), self.time())
    }

    /// `YYYY-MM-DDTHH:MM:SS.mmmZ` (RFC 3339 with milliseconds).
    pub fn rfc3339_millis(&self) -> String {
        format!("{}T{}.{:03}Z", self.date(), self.time(), self.millis)
    }

    /// `YYYYMMDDTHHMMSSZ` (ISO 8601 basic format): a stamp fit for a file name.
    pub fn basic(&self) -> String {
        format!(
            "{:04}{:02}{:02}T{:02}{:02}{:02}Z",
            self.year, self.month, self.day, self.hour, self.minute, self.second
        )
    }

    /// `YYYYMMDD-HHMMSS`: the short stamp of a run folder's name and event log.
    pub fn compact(&self) -> String {
        format!(
            "{:04}{:02}{:02}-{:02}{:02}{:02}",
            self.year, self.month, self.day, self.hour, self.minute, self.second
        )
    }

    /// `YYYY-MM-DD HH:MM:SS`: for people (reports).
    pub fn readable(&self) -> String {
        format!("{} {}", self.date(), self.time())
    }

    fn date(&self) -> String {
        format!("{:04}-{:02}-{:02}", self.year, self.month, self.day)
    }

    fn time(&self) -> String {
        format!("{:02}:{:02}:{:02}", self.hour, self.minute, self.second)
    }
}

/// The date `(year, month, day)` of day `days` since 1970-01-01 (negative: before it), by
/// Howard Hinnant's days-to-civil algorithm (proleptic Gregorian calendar).
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates_are_right() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(20_800), (2026, 12, 13));
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
        assert_eq!(civil_from_days(59), (1970, 3, 1));
    }

    #[test]
    fn every_day_follows_the_one_before() {
        // 1970 to 2100: the next day is the day after, across months, years and leap days.
        let mut prev = civil_from_days(0);
        for days in 1..47_482 {
            let d = civil_from_days(days);
            let next_in_month = (prev.0, prev.1, prev.2 + 1);
            let next_month = if prev.1 == 12 {
                (prev.0 + 1, 1, 1)
            } else {
                (prev.0, prev.1 + 1, 1)
            };
            assert!(d == next_in_month || d == next_month, "{prev:?} -> {d:?}");
            prev = d;
        }
        assert_eq!(prev, (2099, 12, 31));
    }

    #[test]
    fn the_text_forms() {
        // 2024-02-29T12:34:56.789Z, a leap day.
        let t = Utc::from_unix_ns(1_709_210_096_789_000_000);
        assert_eq!(t.rfc3339_millis(), "2024-02-29T12:34:56.789Z");
        assert_eq!(t.rfc3339(), "2024-02-29T12:34:56Z");
        assert_eq!(t.basic(), "20240229T123456Z");
        assert_eq!(t.compact(), "20240229-123456");
        assert_eq!(t.readable(), "2024-02-29 12:34:56");
        assert_eq!(
            Utc::from_unix_ns(0).rfc3339_millis(),
            "1970-01-01T00:00:00.000Z"
        );
        assert_eq!(Utc::from_unix_s(0).rfc3339(), "1970-01-01T00:00:00Z");
        assert_eq!(
            Utc::from_unix_s(951_782_400).rfc3339(),
            "2000-02-29T00:00:00Z"
        );
        assert_eq!(
            Utc::from_unix_s(1_797_359_405).rfc3339(),
            "2026-12-15T18:30:05Z"
        );
    }

    #[test]
    fn now_is_after_2020() {
        assert!(Utc::now().year >= 2020);
    }
}
