//! Jaw motion: speed of `T_D0_implant` over a short window, displacement from a reference
//! pose, the debounced "moving" verdict and how long the jaw has been still / followable.
//! Public so that a display of the jaw's speed (dynreg-operator) measures it as the gate does.

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};
use nalgebra::Vector3;

/// Samples kept for the speed window (100 ms at 1 kHz; the config caps the window at 100 ms).
const RING: usize = 128;

/// The window's sums are recomputed from the samples (and re-anchored at its oldest) after
/// this many samples: adding and removing one sample at a time costs O(1) per sample, and
/// the rounding that accumulates meanwhile never outgrows a few ulps of the window's values.
const REANCHOR_EVERY: u32 = 64;

/// The least-squares sums over the speed window, relative to an anchor sample so that they
/// stay small: time in s, translation in mm, integrated rotation in rad.
#[derive(Debug, Clone, Copy)]
struct WindowSums {
    t0_ns: u64,
    p0: Vector3<f64>,
    w0: Vector3<f64>,
    st: f64,
    stt: f64,
    sx: Vector3<f64>,
    stx: Vector3<f64>,
    sw: Vector3<f64>,
    stw: Vector3<f64>,
}

impl WindowSums {
    fn anchored(t0_ns: u64, p0: Vector3<f64>, w0: Vector3<f64>) -> WindowSums {
        WindowSums {
            t0_ns,
            p0,
            w0,
            st: 0.0,
            stt: 0.0,
            sx: Vector3::zeros(),
            stx: Vector3::zeros(),
            sw: Vector3::zeros(),
            stw: Vector3::zeros(),
        }
    }

    /// Adds (`sign` 1) or removes (`sign` -1) one sample.
    fn add(&mut self, t_ns: u64, p: &Vector3<f64>, w: &Vector3<f64>, sign: f64) {
        // Signed: a sample older than the anchor (never expected) still counts correctly.
        let t = (t_ns as i128 - self.t0_ns as i128) as f64 * 1e-9;
        let x = p - self.p0;
        let w = w - self.w0;
        self.st += sign * t;
        self.stt += sign * t * t;
        self.sx += x * sign;
        self.stx += x * (sign * t);
        self.sw += w * sign;
        self.stw += w * (sign * t);
    }

    /// The least-squares translational (mm/s) and rotational (rad/s) speed of `n` samples.
    fn speed(&self, n: usize) -> (f64, f64) {
        let nf = n as f64;
        let var = self.stt - self.st * self.st / nf;
        if var <= 0.0 {
            return (0.0, 0.0);
        }
        let vx = (self.stx - self.sx * (self.st / nf)) / var;
        let vw = (self.stw - self.sw * (self.st / nf)) / var;
        (vx.norm(), vw.norm())
    }
}

/// Thresholds in internal units (mm, rad, s, ns).
#[derive(Debug, Clone, Copy)]
pub struct JawLimits {
    /// The speed window (`speed_window_ms`), ns.
    pub window_ns: u64,
    /// The speed that is motion, mm/s.
    pub motion_speed_mm_s: f64,
    /// The angular speed that is motion, rad/s.
    pub motion_speed_rad_s: f64,
    /// The displacement that is motion (stop-and-replan), mm.
    pub displacement_mm: f64,
    /// The rotation that is motion (stop-and-replan), rad.
    pub displacement_rad: f64,
    /// Below this speed the jaw is still, mm/s.
    pub still_speed_mm_s: f64,
    /// Below this angular speed the jaw is still, rad/s.
    pub still_speed_rad_s: f64,
    /// Samples over a threshold in a row before a motion verdict.
    pub debounce: u32,
}

impl JawLimits {
    /// The limits `[gate]` configures.
    pub fn from_config(c: &dynreg_config::gate::GateConfig) -> JawLimits {
        JawLimits {
            window_ns: (c.speed_window_ms * 1e6).round() as u64,
            motion_speed_mm_s: c.motion_speed_mm_s,
            motion_speed_rad_s: c.motion_speed_deg_s.to_radians(),
            displacement_mm: c.motion_displacement_mm,
            displacement_rad: c.motion_displacement_deg.to_radians(),
            still_speed_mm_s: c.still_speed_mm_s,
            still_speed_rad_s: c.still_speed_deg_s.to_radians(),
            debounce: c.motion_debounce_samples,
        }
    }
}

/// What one sample says about the jaw.
#[derive(Debug, Clone, Copy, Default)]
pub struct JawReading {
    /// A speed could be measured (two samples within the window).
    pub known: bool,
    /// Translational speed, mm/s.
    pub speed_mm_s: f64,
    /// Rotational speed, rad/s.
    pub speed_rad_s: f64,
    /// Distance from the reference pose, mm (0 without a reference, or when the push did
    /// not judge displacement).
    pub displacement_mm: f64,
    /// Rotation from the reference pose, rad.
    pub displacement_rad: f64,
    /// The motion criterion held for `debounce` consecutive samples.
    pub moving: bool,
    /// How long the jaw has been below the still speeds, ns (0 = not still now).
    pub still_for_ns: u64,
    /// How long the jaw has been below the motion speeds (followable), ns.
    pub followable_for_ns: u64,
}

/// One sample of the ring, kept together: a push reads the newest and the window's oldest
/// and writes one, so a sample's fields share cache lines (88 bytes) instead of lying in
/// three arrays kilobytes apart.
#[derive(Debug, Clone, Copy)]
struct JawSample {
    t_ns: u64,
    pose: Pose,
    /// The jaw's rotation integrated sample by sample as a rotation vector (rad): its slope
    /// is the angular velocity, with one logarithm per sample instead of one per sample
    /// per window.
    turned: Vector3<f64>,
}

/// The jaw-motion detector of one session.
#[derive(Debug, Clone)]
pub struct JawMonitor {
    ring: [JawSample; RING],
    head: usize,
    len: usize,
    /// The speed window: its oldest sample's ring index and its sample count (the newest
    /// included), with the sums of its least-squares fit kept sample by sample.
    window_start: usize,
    window_len: usize,
    sums: WindowSums,
    since_reanchor: u32,
    reference: Option<Pose>,
    over_count: u32,
    still_since: Option<u64>,
    followable_since: Option<u64>,
    last: JawReading,
}

impl Default for JawMonitor {
    fn default() -> Self {
        Self::new()
    }
}

impl JawMonitor {
    /// A monitor that has seen nothing.
    pub fn new() -> JawMonitor {
        JawMonitor {
            ring: [JawSample {
                t_ns: 0,
                pose: Pose::identity(),
                turned: Vector3::zeros(),
            }; RING],
            head: 0,
            len: 0,
            window_start: 0,
            window_len: 0,
            sums: WindowSums::anchored(0, Vector3::zeros(), Vector3::zeros()),
            since_reanchor: 0,
            reference: None,
            over_count: 0,
            still_since: None,
            followable_since: None,
            last: JawReading::default(),
        }
    }

    /// Forget everything (a new acquisition session).
    pub fn reset(&mut self) {
        self.len = 0;
        self.head = 0;
        self.window_start = 0;
        self.window_len = 0;
        self.since_reanchor = 0;
        self.reference = None;
        self.over_count = 0;
        self.still_since = None;
        self.followable_since = None;
        self.last = JawReading::default();
    }

    /// Measure displacement from `pose` from now on (arming, a stop-and-replan release).
    pub fn set_reference(&mut self, pose: &Pose) {
        self.reference = Some(*pose);
        self.over_count = 0;
    }

    /// The newest jaw pose, if any.
    pub fn latest(&self) -> Option<&Pose> {
        (self.len > 0).then(|| &self.ring[(self.head + RING - 1) % RING].pose)
    }

    /// The reading of the last sample pushed (what a repeated reading still says).
    pub fn last(&self) -> JawReading {
        self.last
    }

    /// Add the implant pose read at `t_ns`. `use_displacement` selects the stop-and-replan
    /// criterion (speed or displacement) over track's (speed only); the reading's
    /// displacement is measured only then (0 otherwise: nothing judges it).
    pub fn push(
        &mut self,
        t_ns: u64,
        implant: &Pose,
        use_displacement: bool,
        l: &JawLimits,
    ) -> JawReading {
        if let Some(newest) = self
            .len
            .checked_sub(1)
            .map(|_| self.ring[(self.head + RING - 1) % RING].t_ns)
            && t_ns <= newest
        {
            // Time did not advance (duplicate stamp): nothing new to measure.
            return self.last;
        }
        let turned = match self.len {
            0 => Vector3::zeros(),
            _ => {
                let prev = &self.ring[(self.head + RING - 1) % RING];
                prev.turned + (prev.pose.rotation.inverse() * implant.rotation).scaled_axis()
            }
        };
        // The slot about to be overwritten leaves the window first (a full ring).
        if self.window_len == RING {
            self.drop_oldest();
        }
        self.ring[self.head] = JawSample {
            t_ns,
            pose: *implant,
            turned,
        };
        let newest = self.head;
        self.head = (self.head + 1) % RING;
        self.len = (self.len + 1).min(RING);
        if self.window_len == 0 {
            self.window_start = newest;
        }
        self.window_len += 1;
        self.sums
            .add(t_ns, &implant.translation.vector, &turned, 1.0);
        // The window: every sample within `window_ns` of this one.
        while self.window_len > 1 && t_ns - self.ring[self.window_start].t_ns > l.window_ns {
            self.drop_oldest();
        }
        self.since_reanchor += 1;
        if self.window_len == 1 || self.since_reanchor >= REANCHOR_EVERY {
            self.reanchor();
        }

        // The oldest sample still inside the window (other than this one).
        let oldest = (self.window_len > 1).then_some(self.window_start);
        let mut r = JawReading::default();
        // A speed over less than half the window is mostly encoder quantisation: measure only
        // once the span is long enough. The speed is the least-squares slope over every
        // sample in the window, not the difference of its ends: one encoder count flipping
        // at the window's edge (0.4 mm at the jaw on the MicroScribe's elbow) would otherwise
        // read as motion.
        let oldest = oldest.filter(|&i| t_ns - self.ring[i].t_ns >= l.window_ns / 2);
        if oldest.is_some() {
            let (speed_mm_s, speed_rad_s) = self.sums.speed(self.window_len);
            r.known = true;
            r.speed_mm_s = speed_mm_s;
            r.speed_rad_s = speed_rad_s;
        }
        // Only stop-and-replan judges the displacement (a rotation distance per sample).
        if use_displacement && let Some(reference) = &self.reference {
            r.displacement_mm = translation_distance_mm(reference, implant);
            r.displacement_rad = rotation_distance_rad(reference, implant);
        }
        let fast =
            r.known && (r.speed_mm_s > l.motion_speed_mm_s || r.speed_rad_s > l.motion_speed_rad_s);
        let displaced = use_displacement
            && self.reference.is_some()
            && (r.displacement_mm > l.displacement_mm || r.displacement_rad > l.displacement_rad);
        self.over_count = if fast || displaced {
            self.over_count.saturating_add(1)
        } else {
            0
        };
        r.moving = self.over_count >= l.debounce;
        let still =
            r.known && r.speed_mm_s < l.still_speed_mm_s && r.speed_rad_s < l.still_speed_rad_s;
        self.still_since = if still {
            self.still_since.or(Some(t_ns))
        } else {
            None
        };
        r.still_for_ns = self.still_since.map_or(0, |s| t_ns - s);
        let followable = r.known && !fast;
        self.followable_since = if followable {
            self.followable_since.or(Some(t_ns))
        } else {
            None
        };
        r.followable_for_ns = self.followable_since.map_or(0, |s| t_ns - s);
        self.last = r;
        r
    }
}

impl JawMonitor {
    /// Removes the window's oldest sample from the window and its sums.
    fn drop_oldest(&mut self) {
        let s = self.ring[self.window_start];
        self.sums
            .add(s.t_ns, &s.pose.translation.vector, &s.turned, -1.0);
        let i = self.window_start;
        self.window_start = (i + 1) % RING;
        self.window_len -= 1;
    }

    /// Recomputes the window's sums from its samples, anchored at its oldest.
    fn reanchor(&mut self) {
        let i0 = self.window_start;
        let first = &self.ring[i0];
        let mut sums =
            WindowSums::anchored(first.t_ns, first.pose.translation.vector, first.turned);
        for k in 0..self.window_len {
            let s = &self.ring[(i0 + k) % RING];
            sums.add(s.t_ns, &s.pose.translation.vector, &s.turned, 1.0);
        }
        self.sums = sums;
        self.since_reanchor = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;

    const L: JawLimits = JawLimits {
        window_ns: 10_000_000,
        motion_speed_mm_s: 20.0,
        motion_speed_rad_s: 0.35,
        displacement_mm: 1.0,
        displacement_rad: 0.017,
        still_speed_mm_s: 2.0,
        still_speed_rad_s: 0.035,
        debounce: 2,
    };

    fn at(x: f64) -> Pose {
        from_translation_xyz_fixed_deg([x, 0.0, 0.0], [0.0, 0.0, 0.0])
    }

    #[test]
    fn speed_over_the_window_and_debounce() {
        let mut j = JawMonitor::new();
        let mut t = 0;
        for _ in 0..10 {
            t += 2_000_000;
            let r = j.push(t, &at(0.0), false, &L);
            assert!(!r.moving);
        }
        // 10 mm/s: followable, not still. The least-squares speed over the window ramps up
        // while the window still holds samples from before the motion, then reads exactly.
        let mut x = 0.0;
        let mut last = 0.0;
        for k in 1..=10 {
            t += 2_000_000;
            x += 0.02;
            let r = j.push(t, &at(x), false, &L);
            assert!(!r.moving && r.followable_for_ns > 0, "{k}");
            assert!(
                r.speed_mm_s > last - 1e-9 && r.speed_mm_s <= 10.0 + 1e-9,
                "{k}: {}",
                r.speed_mm_s
            );
            if k >= 6 {
                assert!((r.speed_mm_s - 10.0).abs() < 1e-6, "{k}: {}", r.speed_mm_s);
                assert_eq!(r.still_for_ns, 0, "{k}");
            }
            last = r.speed_mm_s;
        }
        // A 1 mm jerk: fast at once, moving one sample later.
        t += 2_000_000;
        x += 1.0;
        let r = j.push(t, &at(x), false, &L);
        assert!(r.speed_mm_s > 20.0 && !r.moving, "{}", r.speed_mm_s);
        t += 2_000_000;
        let r = j.push(t, &at(x), false, &L);
        assert!(r.moving);
    }

    #[test]
    fn angular_speed_is_the_slope_of_the_integrated_rotation() {
        let mut j = JawMonitor::new();
        let mut t = 0;
        let w = 0.3; // rad/s about a tilted axis, starting from a turned pose
        let axis = nalgebra::Unit::new_normalize(Vector3::new(1.0, 2.0, -0.5));
        let start = nalgebra::UnitQuaternion::from_euler_angles(3.0, -0.4, 1.2);
        let mut r = JawReading::default();
        for k in 0..40 {
            t += 2_000_000;
            let q = nalgebra::UnitQuaternion::from_axis_angle(&axis, w * k as f64 * 0.002) * start;
            r = j.push(
                t,
                &Pose::from_parts(nalgebra::Translation3::new(0.0, 0.0, 0.0), q),
                false,
                &L,
            );
        }
        assert!((r.speed_rad_s - w).abs() < 1e-9, "{}", r.speed_rad_s);
        assert!(r.speed_mm_s.abs() < 1e-9);
    }

    #[test]
    fn speed_needs_half_a_window_and_ignores_a_lone_outlier() {
        let mut j = JawMonitor::new();
        // Right after a start, fewer than half a window of samples: unknown.
        let r = j.push(2_000_000, &at(0.0), false, &L);
        assert!(!r.known);
        let r = j.push(4_000_000, &at(0.0), false, &L);
        assert!(!r.known);
        let mut t = 4_000_000;
        for _ in 0..10 {
            t += 2_000_000;
            j.push(t, &at(0.0), false, &L);
        }
        // One sample off by 0.2 mm and back: the slope through the window stays low.
        t += 2_000_000;
        let spike = j.push(t, &at(0.2), false, &L);
        t += 2_000_000;
        let back = j.push(t, &at(0.0), false, &L);
        assert!(
            spike.known && spike.speed_mm_s < 20.0 && back.speed_mm_s < 20.0,
            "{spike:?} {back:?}"
        );
        assert!(!spike.moving && !back.moving);
    }

    /// The speed as the window's least-squares fit computed afresh from its samples.
    fn direct_speed(j: &JawMonitor) -> (f64, f64) {
        let mut sums = WindowSums::anchored(0, Vector3::zeros(), Vector3::zeros());
        let i0 = j.window_start;
        sums.t0_ns = j.ring[i0].t_ns;
        sums.p0 = j.ring[i0].pose.translation.vector;
        sums.w0 = j.ring[i0].turned;
        for k in 0..j.window_len {
            let s = &j.ring[(i0 + k) % RING];
            sums.add(s.t_ns, &s.pose.translation.vector, &s.turned, 1.0);
        }
        sums.speed(j.window_len)
    }

    #[test]
    fn the_kept_sums_give_the_fit_of_the_samples_in_the_window() {
        // 0.25 ms samples (a full ring is shorter than the window), 2 ms, and gaps longer
        // than the window, while the jaw turns and moves by a wobbling speed.
        for (period_ns, gaps) in [(250_000u64, false), (2_000_000, false), (2_000_000, true)] {
            let mut j = JawMonitor::new();
            let mut t = 1_000_000_000_000u64;
            let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -1.0, 0.4));
            let mut checked = 0;
            for k in 0..3000u64 {
                t += if gaps && k % 97 == 0 {
                    30_000_000
                } else {
                    period_ns
                };
                let s = k as f64 * 1e-3;
                let x = [
                    40.0 * s.sin(),
                    10.0 * (3.0 * s).cos(),
                    0.01 * (k % 7) as f64,
                ];
                let q = nalgebra::UnitQuaternion::from_axis_angle(&axis, 0.5 * (2.0 * s).sin());
                let pose = Pose::from_parts(nalgebra::Translation3::new(x[0], x[1], x[2]), q);
                let r = j.push(t, &pose, false, &L);
                // The window never holds a sample older than the window or than the ring.
                assert!(j.window_len <= RING && j.window_len <= j.len);
                assert!(t - j.ring[j.window_start].t_ns <= L.window_ns);
                if r.known {
                    let (mm, rad) = direct_speed(&j);
                    assert!((r.speed_mm_s - mm).abs() <= 1e-9 * (1.0 + mm), "{k}");
                    assert!((r.speed_rad_s - rad).abs() <= 1e-9 * (1.0 + rad), "{k}");
                    checked += 1;
                }
            }
            assert!(checked > 1000, "{checked}");
        }
    }

    #[test]
    fn displacement_counts_only_when_asked_and_duplicates_are_ignored() {
        let mut j = JawMonitor::new();
        j.set_reference(&at(0.0));
        let mut t = 0;
        let mut x = 0.0;
        let mut moved = (false, false);
        for _ in 0..200 {
            t += 2_000_000;
            x += 0.01; // 5 mm/s: never fast
            let a = j.clone().push(t, &at(x), false, &L);
            let b = j.push(t, &at(x), true, &L);
            moved.0 |= a.moving;
            moved.1 |= b.moving;
        }
        assert!(!moved.0 && moved.1);
        let before = j.last();
        let again = j.push(t, &at(x + 5.0), true, &L);
        assert_eq!(again.speed_mm_s, before.speed_mm_s);
    }
}
