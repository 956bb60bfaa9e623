//! The compensation's back-off: the prediction judged by its own record against not
//! predicting at all, and the fade that follows (docs/tracking.md, "Where prediction cannot
//! help").
//!
//! Each prediction is kept until its horizon has passed; the flange target measured then
//! (interpolated between the two samples around that time) judges it. A prediction made at
//! `t0` with offset `o` (before the fade) for the horizon `h` aims at where the measurement
//! will be at `t0 + h`, which is what the arm, `h` behind, should be at: its residual is
//! `m(t0 + h) − (m(t0) + o)`; not predicting leaves `m(t0 + h) − m(t0)`. Their squares are
//! summed over a sliding window (exponential in the samples' time, `window`); the ratio
//! `r = Σ predicted / Σ none` sets the gain the offset is published with: whole at or below
//! [`WHOLE_RATIO`], none at or above [`NONE_RATIO`], linear between. The gain moves toward
//! it by at most 1 per `fade`, so the fade never makes the target step.
//!
//! - The judge reads the prediction before the fade: the fade does not judge itself, and a
//!   faded prediction can earn its way back.
//! - The measurement's own noise at `t0 + h` is in both sums alike: it pulls the ratio toward
//!   1, so the prediction must beat none clearly to stay whole.
//! - Judged on the flange's position: the jaw's rotation enters it by its lever (the flange
//!   is some 240 mm from the jaw). While the residuals are below [`MIN_RESIDUAL_MM`] rms
//!   there is nothing to judge and the gain stays.
//! - Sample time only (the stamps): the same samples give the same gain.

use std::collections::VecDeque;

use nalgebra::Vector3;

/// At or below this ratio of residuals the prediction is published whole.
pub const WHOLE_RATIO: f64 = 0.8;
/// At or above this ratio (the prediction no better than none) it is not published at all.
pub const NONE_RATIO: f64 = 1.0;
/// Residuals below this rms (mm) say nothing either way: the gain stays.
pub const MIN_RESIDUAL_MM: f64 = 1e-3;
/// Predictions waiting for their horizon to pass (30 ms at 4 kHz is 120).
const PENDING_KEPT: usize = 256;

/// One prediction waiting to be judged.
#[derive(Debug, Clone, Copy)]
struct Pending {
    /// When its horizon has passed, sample time ns.
    due_ns: u64,
    /// The measured flange position it was made from.
    measured: Vector3<f64>,
    /// Its offset before the fade.
    offset: Vector3<f64>,
}

/// The back-off of one predictor.
#[derive(Debug, Clone)]
pub struct Fade {
    enabled: bool,
    window_ns: f64,
    fade_ns: f64,
    pending: VecDeque<Pending>,
    /// The previous sample (time, measured flange position) since the last restart.
    prev: Option<(u64, Vector3<f64>)>,
    /// Windowed sums of squared residuals, mm²: predicted and none.
    sum_predicted: f64,
    sum_none: f64,
    /// Windowed count of judgements (the sums' weight).
    weight: f64,
    /// Sample time judged since the session started, ns (evidence before the gain moves).
    judged_ns: u64,
    last_judged_ns: u64,
    gain: f64,
}

impl Fade {
    /// A back-off judging over `window_ns` and fading at most whole per `fade_ns`; when not
    /// `enabled` the gain is always 1.
    pub fn new(enabled: bool, window_ns: u64, fade_ns: u64) -> Fade {
        Fade {
            enabled,
            window_ns: window_ns.max(1) as f64,
            fade_ns: fade_ns.max(1) as f64,
            pending: VecDeque::with_capacity(PENDING_KEPT),
            prev: None,
            sum_predicted: 0.0,
            sum_none: 0.0,
            weight: 0.0,
            judged_ns: 0,
            last_judged_ns: 0,
            gain: 1.0,
        }
    }

    /// A new session: the record is forgotten and the prediction starts whole.
    pub fn reset(&mut self) {
        *self = Fade::new(self.enabled, self.window_ns as u64, self.fade_ns as u64);
    }

    /// The filter started again (a gap, a jump, a bad sample): the predictions waiting are
    /// dropped (the measurement across a jump or a gap would judge them unfairly), the
    /// record and the gain are kept.
    pub fn restart(&mut self) {
        self.pending.clear();
        self.prev = None;
        self.last_judged_ns = 0;
    }

    /// The gain the prediction is published with, 0..=1.
    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// The windowed ratio of the prediction's residual to none's, once there is something to
    /// judge.
    pub fn ratio(&self) -> Option<f64> {
        let min = MIN_RESIDUAL_MM * MIN_RESIDUAL_MM * self.weight;
        (self.weight > 0.0 && self.sum_none > min).then(|| self.sum_predicted / self.sum_none)
    }

    /// One good sample at `t_ns` (sample time) whose measured flange position is `measured`:
    /// judges the predictions whose horizon has passed and moves the gain. Returns the gain
    /// to publish this sample's prediction with.
    pub fn observe(&mut self, t_ns: u64, measured: Vector3<f64>) -> f64 {
        if !self.enabled {
            return 1.0;
        }
        let Some((t_prev, m_prev)) = self.prev.replace((t_ns, measured)) else {
            return self.gain;
        };
        if t_ns <= t_prev || !measured.iter().all(|v| v.is_finite()) {
            self.restart();
            return self.gain;
        }
        let span = (t_ns - t_prev) as f64;
        // The window slides in the samples' time.
        let decay = (-span / self.window_ns).exp();
        self.sum_predicted *= decay;
        self.sum_none *= decay;
        self.weight *= decay;
        while let Some(p) = self.pending.front().copied() {
            if p.due_ns > t_ns {
                break;
            }
            self.pending.pop_front();
            let s = p.due_ns.saturating_sub(t_prev) as f64 / span;
            let then = m_prev + (measured - m_prev) * s.clamp(0.0, 1.0);
            let none = then - p.measured;
            self.sum_none += none.norm_squared();
            self.sum_predicted += (none - p.offset).norm_squared();
            self.weight += 1.0;
        }
        if self.last_judged_ns != 0 {
            self.judged_ns = self
                .judged_ns
                .saturating_add(t_ns.saturating_sub(self.last_judged_ns));
        }
        self.last_judged_ns = t_ns;
        // Evidence for a quarter of the window before the gain moves.
        if let Some(r) = self.ratio()
            && self.judged_ns as f64 >= self.window_ns / 4.0
        {
            let wanted = ((NONE_RATIO - r) / (NONE_RATIO - WHOLE_RATIO)).clamp(0.0, 1.0);
            let wanted = if wanted.is_finite() { wanted } else { 0.0 };
            let step = span / self.fade_ns;
            self.gain += (wanted - self.gain).clamp(-step, step);
            self.gain = self.gain.clamp(0.0, 1.0);
        }
        self.gain
    }

    /// Keeps this sample's prediction (made at `t_ns` from the measured flange position
    /// `measured`, with `offset` before the fade, for `horizon_ns`) to be judged when its
    /// horizon has passed. A prediction of no horizon is not kept: it would judge nothing.
    pub fn remember(
        &mut self,
        t_ns: u64,
        measured: Vector3<f64>,
        offset: Vector3<f64>,
        horizon_ns: u64,
    ) {
        if !self.enabled
            || horizon_ns == 0
            || !offset.iter().chain(measured.iter()).all(|v| v.is_finite())
        {
            return;
        }
        if self.pending.len() == PENDING_KEPT {
            self.pending.pop_front();
        }
        // Horizons may shrink between samples: keep the queue in order of due time.
        let due_ns = t_ns.saturating_add(horizon_ns);
        if self.pending.back().is_some_and(|b| b.due_ns > due_ns) {
            return;
        }
        self.pending.push_back(Pending {
            due_ns,
            measured,
            offset,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// A perfect prediction keeps the gain whole; one that only adds error fades it to none,
    /// at the configured pace, and a good one brings it back.
    #[test]
    fn a_useless_prediction_fades_and_a_good_one_comes_back() {
        let mut f = Fade::new(true, 1000 * MS, 250 * MS);
        let speed = 20.0; // mm/s along x
        let h = 10 * MS;
        let mut t = 1000 * MS;
        let at = |t: u64| Vector3::new(speed * t as f64 * 1e-9, 0.0, 0.0);
        for _ in 0..1000 {
            f.observe(t, at(t));
            f.remember(t, at(t), Vector3::new(speed * 0.010, 0.0, 0.0), h);
            t += 2 * MS;
        }
        assert_eq!(f.gain(), 1.0);
        assert!(f.ratio().unwrap() < 1e-6, "{:?}", f.ratio());
        // Now the prediction points the wrong way.
        let mut gains = Vec::new();
        for _ in 0..1000 {
            gains.push(f.observe(t, at(t)));
            f.remember(t, at(t), Vector3::new(-speed * 0.010, 0.0, 0.0), h);
            t += 2 * MS;
        }
        assert_eq!(f.gain(), 0.0);
        // Never faster than whole per 250 ms: 2 ms of it per sample.
        for w in gains.windows(2) {
            assert!((w[1] - w[0]).abs() <= 2.0 / 250.0 + 1e-12);
        }
        for _ in 0..1500 {
            f.observe(t, at(t));
            f.remember(t, at(t), Vector3::new(speed * 0.010, 0.0, 0.0), h);
            t += 2 * MS;
        }
        assert_eq!(
            f.gain(),
            1.0,
            "judged before the fade, it earns its way back"
        );
    }

    #[test]
    fn nothing_to_judge_keeps_the_gain_and_off_is_always_whole() {
        let mut f = Fade::new(true, 1000 * MS, 250 * MS);
        let mut t = 1000 * MS;
        for _ in 0..2000 {
            f.observe(t, Vector3::new(1.0, 2.0, 3.0));
            f.remember(t, Vector3::new(1.0, 2.0, 3.0), Vector3::zeros(), 10 * MS);
            t += 2 * MS;
        }
        assert_eq!(f.ratio(), None);
        assert_eq!(f.gain(), 1.0);
        let mut off = Fade::new(false, 1000 * MS, 250 * MS);
        for i in 0..2000u64 {
            let m = Vector3::new(i as f64, 0.0, 0.0);
            assert_eq!(off.observe(t, m), 1.0);
            off.remember(t, m, Vector3::new(-5.0, 0.0, 0.0), 10 * MS);
            t += 2 * MS;
        }
    }

    /// A NaN or a stamp going backwards judges nothing and starts the judging again.
    #[test]
    fn a_bad_sample_judges_nothing() {
        let mut f = Fade::new(true, 1000 * MS, 250 * MS);
        let mut t = 1000 * MS;
        for i in 0..100u64 {
            let m = Vector3::new(i as f64 * 0.04, 0.0, 0.0);
            f.observe(t, m);
            f.remember(t, m, Vector3::new(0.2, 0.0, 0.0), 10 * MS);
            t += 2 * MS;
        }
        let before = (f.sum_none, f.sum_predicted);
        f.observe(t, Vector3::new(f64::NAN, 0.0, 0.0));
        assert!(f.pending.is_empty() && f.prev.is_none());
        f.observe(t - 10 * MS, Vector3::zeros());
        assert!(f.gain().is_finite());
        assert!(f.sum_none.is_finite() && f.sum_none <= before.0);
        assert!(f.sum_predicted.is_finite() && f.sum_predicted <= before.1);
    }
}
