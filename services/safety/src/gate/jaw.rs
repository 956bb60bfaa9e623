//! Jaw motion: speed of `T_D0_implant` over a short window, displacement from a reference
//! pose, the debounced "moving" verdict and how long the jaw has been still / followable.
//! Public so that a display of the jaw's speed (dynreg-operator) measures it as the gate does.

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};
use nalgebra::Vector3;

/// Samples kept for the speed window (100 ms at 1 kHz; the config caps the window at 100 ms).
const RING: usize = 128;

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
    /// Distance from the reference pose, mm (0 without a reference).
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

/// The jaw-motion detector of one session.
#[derive(Debug, Clone)]
pub struct JawMonitor {
    t_ns: [u64; RING],
    pose: [Pose; RING],
    /// The jaw's rotation integrated sample by sample as a rotation vector (rad): its slope
    /// is the angular velocity, with one logarithm per sample instead of one per sample
    /// per window.
    turned: [Vector3<f64>; RING],
    head: usize,
    len: usize,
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
            t_ns: [0; RING],
            pose: [Pose::identity(); RING],
            turned: [Vector3::zeros(); RING],
            head: 0,
            len: 0,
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
        (self.len > 0).then(|| &self.pose[(self.head + RING - 1) % RING])
    }

    /// The reading of the last sample pushed (what a repeated reading still says).
    pub fn last(&self) -> JawReading {
        self.last
    }

    /// Add the implant pose read at `t_ns`. `use_displacement` selects the stop-and-replan
    /// criterion (speed or displacement) over track's (speed only).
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
            .map(|_| self.t_ns[(self.head + RING - 1) % RING])
            && t_ns <= newest
        {
            // Time did not advance (duplicate stamp): nothing new to measure.
            return self.last;
        }
        self.turned[self.head] = match self.latest() {
            Some(prev) => {
                let prev_turned = self.turned[(self.head + RING - 1) % RING];
                prev_turned + (prev.rotation.inverse() * implant.rotation).scaled_axis()
            }
            None => Vector3::zeros(),
        };
        self.t_ns[self.head] = t_ns;
        self.pose[self.head] = *implant;
        self.head = (self.head + 1) % RING;
        self.len = (self.len + 1).min(RING);

        // The oldest sample still inside the window (other than this one).
        let mut oldest = None;
        for k in 1..self.len {
            let i = (self.head + RING - 1 - k) % RING;
            if t_ns - self.t_ns[i] > l.window_ns {
                break;
            }
            oldest = Some(i);
        }
        let mut r = JawReading::default();
        // A speed over less than half the window is mostly encoder quantisation: measure only
        // once the span is long enough. The speed is the least-squares slope over every
        // sample in the window, not the difference of its ends: one encoder count flipping
        // at the window's edge (0.4 mm at the jaw on the MicroScribe's elbow) would otherwise
        // read as motion.
        let oldest = oldest.filter(|&i| t_ns - self.t_ns[i] >= l.window_ns / 2);
        if let Some(i0) = oldest {
            let (speed_mm_s, speed_rad_s) = self.regression_speed(i0);
            r.known = true;
            r.speed_mm_s = speed_mm_s;
            r.speed_rad_s = speed_rad_s;
        }
        if let Some(reference) = &self.reference {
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
    /// Least-squares translational (mm/s) and rotational (rad/s) speed over the samples from
    /// ring index `i0` to the newest. Rotation is the integrated rotation vector (`turned`).
    fn regression_speed(&self, i0: usize) -> (f64, f64) {
        let newest = (self.head + RING - 1) % RING;
        let n = (newest + RING - i0) % RING + 1;
        let t0 = self.t_ns[i0];
        let p0 = self.pose[i0].translation.vector;
        let w0 = self.turned[i0];
        let (mut st, mut stt) = (0.0, 0.0);
        let mut sx = Vector3::zeros();
        let mut stx = Vector3::zeros();
        let mut sw = Vector3::zeros();
        let mut stw = Vector3::zeros();
        for k in 0..n {
            let i = (i0 + k) % RING;
            let t = (self.t_ns[i] - t0) as f64 * 1e-9;
            let x = self.pose[i].translation.vector - p0;
            let w = self.turned[i] - w0;
            st += t;
            stt += t * t;
            sx += x;
            stx += x * t;
            sw += w;
            stw += w * t;
        }
        let nf = n as f64;
        let var = stt - st * st / nf;
        if var <= 0.0 {
            return (0.0, 0.0);
        }
        let vx = (stx - sx * (st / nf)) / var;
        let vw = (stw - sw * (st / nf)) / var;
        (vx.norm(), vw.norm())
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
