//! How far long work is, in words: `3 of 10, 1m05s elapsed, about 2m10s left` for counted
//! steps, `23 of 60 s, 37 s left` for work bounded by time. Pure (the caller passes the
//! time), so it is tested without waiting; the CLI draws it as a bar on a terminal.

/// `d_s` seconds as `1h02m`, `3m05s` or `42s`.
pub fn duration_text(d_s: f64) -> String {
    let s = d_s.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s}s"),
        60..=3599 => format!("{}m{:02}s", s / 60, s % 60),
        _ => format!("{}h{:02}m", s / 3600, (s % 3600) / 60),
    }
}

/// Counted steps: `total` of them, from `started_ns` (monotonic ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    total: u64,
    done: u64,
    started_ns: u64,
}

impl Progress {
    /// `total` steps, none done, started at `now_ns`.
    pub fn new(total: u64, now_ns: u64) -> Self {
        Self {
            total,
            done: 0,
            started_ns: now_ns,
        }
    }

    /// One more step done.
    pub fn advance(&mut self) {
        self.done = (self.done + 1).min(self.total);
    }

    /// Steps done.
    pub fn done(&self) -> u64 {
        self.done
    }

    /// Steps in all.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Seconds since the start.
    pub fn elapsed_s(&self, now_ns: u64) -> f64 {
        now_ns.saturating_sub(self.started_ns) as f64 * 1e-9
    }

    /// The time left at the mean pace so far, s (`None` before the first step is done).
    pub fn left_s(&self, now_ns: u64) -> Option<f64> {
        (self.done > 0)
            .then(|| self.elapsed_s(now_ns) / self.done as f64 * (self.total - self.done) as f64)
    }

    /// `3 of 10, 1m05s elapsed, about 2m10s left` (`n` the step under way, 1-based, when
    /// `under_way`; else the steps done).
    pub fn describe(&self, now_ns: u64, under_way: bool) -> String {
        let n = if under_way {
            (self.done + 1).min(self.total)
        } else {
            self.done
        };
        let elapsed = duration_text(self.elapsed_s(now_ns));
        match self.left_s(now_ns) {
            Some(left) if self.done < self.total => format!(
                "{n} of {}, {elapsed} elapsed, about {} left",
                self.total,
                duration_text(left)
            ),
            _ => format!("{n} of {}, {elapsed} elapsed", self.total),
        }
    }
}

/// Work bounded by time: `23 of 60 s, 37 s left`.
pub fn of_time(elapsed_s: f64, total_s: f64) -> String {
    let left = (total_s - elapsed_s).max(0.0);
    format!(
        "{} of {}, {} left",
        duration_text(elapsed_s),
        duration_text(total_s),
        duration_text(left)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn durations_read_as_a_person_says_them() {
        assert_eq!(duration_text(0.4), "0s");
        assert_eq!(duration_text(42.0), "42s");
        assert_eq!(duration_text(65.0), "1m05s");
        assert_eq!(duration_text(3720.0), "1h02m");
        assert_eq!(duration_text(-3.0), "0s");
    }

    #[test]
    fn the_time_left_follows_the_pace_so_far() {
        let mut p = Progress::new(10, 100 * S);
        assert_eq!(p.left_s(100 * S), None);
        assert_eq!(p.describe(110 * S, true), "1 of 10, 10s elapsed");
        // Three poses in 63 s: 21 s each, seven to go.
        for _ in 0..3 {
            p.advance();
        }
        assert!((p.left_s(163 * S).unwrap() - 147.0).abs() < 1e-9);
        assert_eq!(
            p.describe(163 * S, true),
            "4 of 10, 1m03s elapsed, about 2m27s left"
        );
        assert_eq!(
            p.describe(163 * S, false),
            "3 of 10, 1m03s elapsed, about 2m27s left"
        );
        for _ in 0..20 {
            p.advance();
        }
        assert_eq!(p.done(), 10);
        assert_eq!(p.describe(310 * S, false), "10 of 10, 3m30s elapsed");
    }

    #[test]
    fn time_bounded_work_says_what_is_left() {
        assert_eq!(of_time(23.0, 60.0), "23s of 1m00s, 37s left");
        assert_eq!(of_time(70.0, 60.0), "1m10s of 1m00s, 0s left");
    }
}
