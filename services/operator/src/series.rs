//! The plots' data: fixed-size rings of one point per bucket, sized once, so the 500 Hz
//! subscriber path never allocates.

/// How long a bucket is: 20 ms, 50 points a second.
pub const BUCKET_NS: u64 = 20_000_000;

/// How far back the plots reach: 20 s.
pub const WINDOW_NS: u64 = 20_000_000_000;

/// Points a series keeps: the window's buckets.
pub const CAPACITY: usize = (WINDOW_NS / BUCKET_NS) as usize;

/// One plotted quantity: for each [`BUCKET_NS`] of its own stamps, the largest value seen
/// in it (the worst, which is what an operator watching lag or error must see).
#[derive(Debug, Clone)]
pub struct Series {
    points: Vec<(u64, f64)>,
    /// Index of the oldest point once the ring is full.
    head: usize,
    /// The bucket being filled: its start and its largest value so far.
    open: Option<(u64, f64)>,
}

impl Default for Series {
    fn default() -> Self {
        Self::new()
    }
}

impl Series {
    /// An empty series, its ring allocated once.
    pub fn new() -> Self {
        Self {
            points: Vec::with_capacity(CAPACITY),
            head: 0,
            open: None,
        }
    }

    /// Adds `value` stamped `t_ns` (monotonic). Non-finite values are not plotted; a stamp
    /// older than the open bucket (a new session, a restarted stage) closes it and starts
    /// again from there.
    pub fn push(&mut self, t_ns: u64, value: f64) {
        if !value.is_finite() {
            return;
        }
        let bucket = t_ns - t_ns % BUCKET_NS;
        match &mut self.open {
            Some((start, max)) if *start == bucket => {
                if value > *max {
                    *max = value;
                }
                return;
            }
            _ => {}
        }
        self.close();
        self.open = Some((bucket, value));
    }

    fn close(&mut self) {
        let Some(point) = self.open.take() else {
            return;
        };
        if self.points.len() < CAPACITY {
            self.points.push(point);
        } else {
            self.points[self.head] = point;
            self.head = (self.head + 1) % CAPACITY;
        }
    }

    /// The points within [`WINDOW_NS`] before `now_ns`, oldest first, as (seconds relative
    /// to `now_ns`, value): what the page draws, in single precision (a shorter document;
    /// the page draws a few hundred pixels). The open bucket is included.
    pub fn window(&self, now_ns: u64) -> Vec<[f32; 2]> {
        let from = now_ns.saturating_sub(WINDOW_NS);
        let (newer, older) = self.points.split_at(self.head);
        older
            .iter()
            .chain(newer)
            .chain(self.open.as_ref())
            .filter(|(t, _)| *t > from && *t <= now_ns)
            .map(|(t, v)| [-((now_ns - t) as f64 / 1e9) as f32, *v as f32])
            .collect()
    }

    /// The newest value, if any.
    pub fn last(&self) -> Option<f64> {
        self.open.map(|(_, v)| v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    #[test]
    fn each_bucket_keeps_its_largest_value() {
        let mut s = Series::new();
        s.push(100 * S, 1.0);
        s.push(100 * S + 5_000_000, 3.0);
        s.push(100 * S + 10_000_000, 2.0);
        s.push(100 * S + 20_000_000, 0.5);
        assert_eq!(
            s.window(100 * S + 20_000_000),
            vec![[-0.02, 3.0], [0.0, 0.5]]
        );
        assert_eq!(s.last(), Some(0.5));
    }

    #[test]
    fn the_window_is_the_last_20_s_oldest_first_and_the_ring_never_grows() {
        let mut s = Series::new();
        let n = CAPACITY as u64 * 3;
        for i in 0..n {
            s.push(10 * S + i * BUCKET_NS, i as f64);
        }
        assert_eq!(s.points.capacity(), CAPACITY, "allocated once");
        let now = 10 * S + (n - 1) * BUCKET_NS;
        let w = s.window(now);
        assert_eq!(w.len(), CAPACITY);
        assert_eq!(w.last(), Some(&[0.0, (n - 1) as f32]));
        assert!(w.windows(2).all(|p| p[0][0] < p[1][0]), "oldest first");
        assert!(w[0][0] >= -20.0);
        // 10 s later without samples: only what is still within 20 s.
        assert_eq!(s.window(now + 10 * S).len(), CAPACITY - 500);
    }

    #[test]
    fn non_finite_values_are_not_plotted_and_an_older_stamp_restarts() {
        let mut s = Series::new();
        s.push(50 * S, f64::NAN);
        s.push(50 * S, f64::INFINITY);
        assert!(s.window(50 * S).is_empty());
        s.push(50 * S, 1.0);
        s.push(20 * S, 2.0);
        assert_eq!(s.window(20 * S), vec![[0.0, 2.0]]);
        assert_eq!(s.window(50 * S), vec![[0.0, 1.0]]);
    }
}
