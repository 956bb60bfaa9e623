//! A motion profile as the emulated arm's joints: the jaw's path through the digitizer's
//! inverse kinematics ([`JointGenerator`]), reported as the counts the generator quantised
//! (noise included), so the emulator's own rounding reproduces them.

use dynreg_motion::JointGenerator;

use crate::{JointMotion, N_ANGLES};

/// The joints of a profile; where the jaw leaves what the arm can follow, the arm holds.
pub struct ProfileMotion {
    generator: JointGenerator,
    counts_per_rev: Vec<u32>,
    last: [f64; N_ANGLES],
    failures: u64,
}

impl ProfileMotion {
    /// The joints of `generator`, quantised by `counts_per_rev` (0: no encoder, the solved
    /// value as is); the arm starts at `home` (rad).
    pub fn new(generator: JointGenerator, counts_per_rev: &[u32], home: &[f64]) -> Self {
        let mut last = [0.0; N_ANGLES];
        for (slot, q) in last.iter_mut().zip(home) {
            *slot = *q;
        }
        ProfileMotion {
            generator,
            counts_per_rev: counts_per_rev.to_vec(),
            last,
            failures: 0,
        }
    }

    /// How many times the profile could not be followed.
    pub fn failures(&self) -> u64 {
        self.failures
    }
}

impl JointMotion for ProfileMotion {
    fn joints_at(&mut self, t_s: f64) -> [f64; N_ANGLES] {
        match self.generator.joints_at(t_s) {
            Ok(r) => {
                for i in 0..N_ANGLES.min(r.n) {
                    let cpr = self.counts_per_rev.get(i).copied().unwrap_or(0);
                    self.last[i] = if cpr > 0 {
                        r.counts[i] as f64 * std::f64::consts::TAU / f64::from(cpr)
                    } else {
                        r.q_rad[i]
                    };
                }
            }
            Err(e) => {
                // the jaw left what the arm can follow: the arm stays where it was
                self.failures += 1;
                if self.failures.is_power_of_two() {
                    eprintln!(
                        "dynreg-microscribe-emu: profile at {t_s:.3} s: {e} (arm held; {} times)",
                        self.failures
                    );
                }
            }
        }
        self.last
    }
}

#[cfg(test)]
mod tests {
    use dynreg_config::CellConfig;
    use dynreg_motion::Profile;

    use super::*;

    fn cell() -> CellConfig {
        CellConfig::load(&crate::options::repo_config()).unwrap()
    }

    fn motion(cell: &CellConfig, profile: Profile) -> ProfileMotion {
        let home = cell.digitizer_home_rad();
        let generator = JointGenerator::new(
            cell.digitizer_chain(),
            cell.counts_per_rev(),
            cell.T_M6_implant(),
            &home,
            profile,
        )
        .unwrap();
        ProfileMotion::new(generator, cell.counts_per_rev(), &home)
    }

    #[test]
    fn a_still_profile_reports_home_in_whole_counts() {
        let cell = cell();
        let home = cell.digitizer_home_rad();
        let cpr = cell.counts_per_rev();
        let mut m = motion(&cell, Profile::still());
        for t_s in [0.0, 0.5, 3.0] {
            let q = m.joints_at(t_s);
            for i in 0..home.len().min(N_ANGLES) {
                if cpr[i] == 0 {
                    assert_eq!(q[i], home[i], "joint {i}");
                    continue;
                }
                let step = std::f64::consts::TAU / f64::from(cpr[i]);
                let counts = q[i] / step;
                // whole counts, near home (noise is a few counts at most)
                assert!(
                    (counts - counts.round()).abs() < 1e-6,
                    "joint {i}: {counts}"
                );
                assert!((q[i] - home[i]).abs() < 20.0 * step, "joint {i}");
            }
        }
        assert_eq!(m.failures(), 0);
    }

    #[test]
    fn the_arm_starts_at_home() {
        let cell = cell();
        let home = cell.digitizer_home_rad();
        let m = motion(&cell, Profile::still());
        for (i, q) in home.iter().enumerate().take(N_ANGLES) {
            assert_eq!(m.last[i], *q);
        }
    }
}
