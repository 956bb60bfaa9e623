//! Acquisition period jitter: consecutive `t_sample_ns` within each session, against the
//! session's nominal period.

use super::analyse::LagAnalyzer;
use super::report::Jitter;
use crate::dist::Dist;

impl LagAnalyzer {
    pub(super) fn jitter(&mut self, nominal: u64) -> Jitter {
        let mut dev = Dist::new();
        let mut sum: u128 = 0;
        let mut backwards = 0;
        let nominals: Vec<u64> = self
            .sessions
            .iter()
            .map(|(id, _)| self.period_of(*id))
            .collect();
        for ((_, s), &session_nominal) in self.sessions.iter_mut().zip(&nominals) {
            s.joint_times.sort_unstable();
            for pair in s.joint_times.windows(2) {
                let ((a_seq, a_t), (b_seq, b_t)) = (pair[0], pair[1]);
                if a_seq.checked_add(1) != Some(b_seq) || a_t == 0 || b_t == 0 {
                    continue;
                }
                if b_t < a_t {
                    backwards += 1;
                    continue;
                }
                let period = b_t - a_t;
                sum += u128::from(period);
                dev.add(period.abs_diff(session_nominal));
            }
        }
        let n = dev.count();
        Jitter {
            nominal_period_us: nominal as f64 / 1000.0,
            intervals: n,
            mean_period_us: (n > 0).then(|| sum as f64 / n as f64 / 1000.0),
            p50: dev.quantile_us(0.50),
            p99: dev.quantile_us(0.99),
            max: (n > 0).then_some(dev.max as f64 / 1000.0),
            backwards,
            skipped_periods: self.acquisition_late.values().sum(),
        }
    }
}
