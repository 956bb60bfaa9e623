//! The emulator's command line as settings: the configuration's `[digitizer]` as the arm's
//! [`ArmSpec`], the motion profile as its joints, the faults asked for. `main.rs` holds the
//! argument parser; this module holds what the arguments mean.

use std::path::PathBuf;
use std::time::Duration;

use dynreg_config::{CellConfig, ConfigError};
use dynreg_hci::{BETA_ROW, HciError};
use dynreg_motion::{JointGenerator, MotionError, Profile, ProfileError};

use crate::profile_motion::ProfileMotion;
use crate::pty::PtyOptions;
use crate::{ArmSpec, Faults};

/// The command line, as parsed (see `dynreg-microscribe-emu --help`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Options {
    /// The cell configuration.
    pub config: PathBuf,
    /// The motion profile: a file, or a name in the configuration's `profiles/` folder
    /// (default: the configuration's `acquisition.profile`, else still).
    pub profile: Option<PathBuf>,
    /// A symlink kept pointing at the current pty.
    pub link: Option<PathBuf>,
    /// The serial number the arm reports.
    pub serial: String,
    /// Random bytes before every N-th data packet.
    pub garbage_every: Option<u32>,
    /// Drop every N-th byte of data packets.
    pub drop_every: Option<u32>,
    /// Stop answering this many ms after start ...
    pub stall_after_ms: Option<u64>,
    /// ... for this many ms.
    pub stall_ms: Option<u64>,
    /// Unplug this many ms after start ...
    pub unplug_after_ms: Option<u64>,
    /// ... for this many ms.
    pub unplug_ms: Option<u64>,
    /// How long SIGUSR1 unplugs the arm, ms.
    pub signal_unplug_ms: u64,
    /// How many random bytes SIGUSR2 sends.
    pub signal_garbage_bytes: usize,
}

/// What the emulator runs with.
pub struct Settings {
    /// What the arm says about itself.
    pub spec: ArmSpec,
    /// How its joints move.
    pub motion: ProfileMotion,
    /// The faults of its data packets.
    pub faults: Faults,
    /// Its pty: the link and a timed unplug.
    pub pty: PtyOptions,
    /// How long a SIGUSR1 unplug lasts.
    pub signal_unplug: Duration,
    /// The size of a SIGUSR2 burst.
    pub signal_garbage_bytes: usize,
}

/// Why the command line cannot be run; each names the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum OptionsError {
    /// The cell configuration cannot be loaded.
    #[error("{0}")]
    Config(ConfigError),
    /// The digitizer's table has not the six rows HCI carries.
    #[error("{file}: digitizer.dh: the HCI protocol carries exactly 6 rows, the table has {rows}")]
    Rows {
        /// The configuration.
        file: PathBuf,
        /// How many rows it has.
        rows: usize,
    },
    /// A row other than the elbow has a BETA.
    #[error(
        "{file}: digitizer.dh[{row}].beta_deg: the HCI protocol carries BETA only on row {elbow} (the elbow)",
        elbow = BETA_ROW
    )]
    Beta {
        /// The configuration.
        file: PathBuf,
        /// The row.
        row: usize,
    },
    /// The table's values do not fit the wire's fields.
    #[error("{file}: digitizer: the table does not fit the HCI wire")]
    Wire {
        /// The configuration.
        file: PathBuf,
        /// Which value.
        source: HciError,
    },
    /// The motion profile cannot be loaded.
    #[error("{0}")]
    Profile(ProfileError),
    /// The profile cannot move this digitizer.
    #[error("{file}: digitizer: {error}")]
    Motion {
        /// The configuration.
        file: PathBuf,
        /// Why.
        error: MotionError,
    },
}

impl Options {
    /// Loads `--config` and the profile, and applies the rest of the command line.
    pub fn load(&self) -> Result<Settings, OptionsError> {
        let cell = CellConfig::load(&self.config).map_err(OptionsError::Config)?;
        self.settings(&cell)
    }

    /// The settings for `cell` (the profile is loaded from its file).
    pub fn settings(&self, cell: &CellConfig) -> Result<Settings, OptionsError> {
        let spec = arm_spec(cell, &self.serial)?;
        let profile_arg = self
            .profile
            .as_ref()
            .map(|p| dynreg_motion::profile_path(&self.config, &p.to_string_lossy()));
        let profile = match profile_arg.or_else(|| cell.profile_path()) {
            Some(p) => Profile::load(&p).map_err(OptionsError::Profile)?,
            None => Profile::still(),
        };
        let home = cell.digitizer_home_rad();
        let generator = JointGenerator::new(
            cell.digitizer_chain(),
            cell.counts_per_rev(),
            cell.T_M6_implant(),
            &home,
            profile,
        )
        .map_err(|error| OptionsError::Motion {
            file: cell.file().to_owned(),
            error,
        })?;
        Ok(Settings {
            spec,
            motion: ProfileMotion::new(generator, cell.counts_per_rev(), &home),
            faults: Faults {
                garbage_every: self.garbage_every,
                drop_every: self.drop_every,
                stall: after_for(self.stall_after_ms, self.stall_ms),
            },
            pty: PtyOptions {
                link: self.link.clone(),
                unplug: after_for(self.unplug_after_ms, self.unplug_ms),
            },
            signal_unplug: Duration::from_millis(self.signal_unplug_ms),
            signal_garbage_bytes: self.signal_garbage_bytes,
        })
    }
}

/// `(after, for)` when both are given (the parser requires them together).
fn after_for(after_ms: Option<u64>, for_ms: Option<u64>) -> Option<(Duration, Duration)> {
    after_ms
        .zip(for_ms)
        .map(|(t, d)| (Duration::from_millis(t), Duration::from_millis(d)))
}

/// The configuration's digitizer as the arm would hold it: its DH table and resolutions in
/// the wire's units, reporting `serial`.
pub fn arm_spec(cell: &CellConfig, serial: &str) -> Result<ArmSpec, OptionsError> {
    let file = || cell.file().to_owned();
    let chain = cell.digitizer_chain();
    let rows = chain.rows();
    if rows.len() != 6 {
        return Err(OptionsError::Rows {
            file: file(),
            rows: rows.len(),
        });
    }
    if let Some(row) = rows
        .iter()
        .enumerate()
        .position(|(i, r)| r.beta_rad.is_some() && i != BETA_ROW)
    {
        return Err(OptionsError::Beta { file: file(), row });
    }
    let table: [(f64, f64, f64); 6] =
        std::array::from_fn(|i| (rows[i].alpha_rad, rows[i].a_mm, rows[i].d_mm));
    let cpr = cell.counts_per_rev();
    let counts: [u32; 6] = std::array::from_fn(|i| cpr.get(i).copied().unwrap_or(0));
    let mut spec =
        ArmSpec::from_table(&table, rows[BETA_ROW].beta_rad, counts).map_err(|source| {
            OptionsError::Wire {
                file: file(),
                source,
            }
        })?;
    spec.serial_number = serial.to_owned();
    Ok(spec)
}

/// The repository's configuration, for the tests of this crate.
#[cfg(test)]
pub(crate) fn repo_config() -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options() -> Options {
        Options {
            config: repo_config(),
            profile: None,
            link: None,
            serial: "EMU-0001".into(),
            garbage_every: None,
            drop_every: None,
            stall_after_ms: None,
            stall_ms: None,
            unplug_after_ms: None,
            unplug_ms: None,
            signal_unplug_ms: 500,
            signal_garbage_bytes: 64,
        }
    }

    #[test]
    fn the_configured_digitizer_is_the_arms_spec() {
        let cell = CellConfig::load(&repo_config()).unwrap();
        let spec = arm_spec(&cell, "SN-42").unwrap();
        assert_eq!(spec.serial_number, "SN-42");
        let rows = cell.digitizer_chain().rows().to_vec();
        let table: [(f64, f64, f64); 6] =
            std::array::from_fn(|i| (rows[i].alpha_rad, rows[i].a_mm, rows[i].d_mm));
        let cpr = cell.counts_per_rev();
        let counts: [u32; 6] = std::array::from_fn(|i| cpr[i]);
        let mut want = ArmSpec::from_table(&table, rows[BETA_ROW].beta_rad, counts).unwrap();
        want.serial_number = "SN-42".into();
        assert_eq!(spec, want);
    }

    #[test]
    fn the_flags_become_faults_and_pty_options() {
        let options = Options {
            link: Some("/tmp/arm".into()),
            garbage_every: Some(7),
            drop_every: Some(9),
            stall_after_ms: Some(100),
            stall_ms: Some(200),
            unplug_after_ms: Some(300),
            unplug_ms: Some(400),
            signal_unplug_ms: 250,
            signal_garbage_bytes: 16,
            ..options()
        };
        let s = options.load().unwrap();
        let ms = Duration::from_millis;
        assert_eq!(
            s.faults,
            Faults {
                garbage_every: Some(7),
                drop_every: Some(9),
                stall: Some((ms(100), ms(200))),
            }
        );
        assert_eq!(
            s.pty,
            PtyOptions {
                link: Some("/tmp/arm".into()),
                unplug: Some((ms(300), ms(400))),
            }
        );
        assert_eq!(s.signal_unplug, ms(250));
        assert_eq!(s.signal_garbage_bytes, 16);
        assert_eq!(s.spec.serial_number, "EMU-0001");
    }

    #[test]
    fn no_flags_no_faults() {
        let s = options().load().unwrap();
        assert_eq!(s.faults, Faults::default());
        assert_eq!(s.pty, PtyOptions::default());
        // half a pair is no pair
        assert_eq!(after_for(Some(1), None), None);
        assert_eq!(after_for(None, Some(1)), None);
    }

    #[test]
    fn a_named_profile_is_looked_up_beside_the_configuration() {
        let named = Options {
            profile: Some("sinusoid".into()),
            ..options()
        };
        assert!(named.load().is_ok());
        let missing = Options {
            profile: Some("no-such-profile".into()),
            ..options()
        };
        let e = missing.load().err().expect("no such profile");
        assert!(matches!(e, OptionsError::Profile(_)), "{e:?}");
        assert!(e.to_string().contains("no-such-profile"), "{e}");
    }

    #[test]
    fn a_beta_off_the_elbow_is_named() {
        // BETA on the first row: the configuration allows it, the HCI wire does not
        assert_ne!(BETA_ROW, 0);
        let file = repo_config();
        let text = std::fs::read_to_string(&file).unwrap().replacen(
            "[[digitizer.dh]]",
            "[[digitizer.dh]]\nbeta_deg = 0.5",
            1,
        );
        let cell = CellConfig::parse(&text, &file).unwrap();
        let e = arm_spec(&cell, "EMU-0001").unwrap_err();
        assert!(matches!(e, OptionsError::Beta { row: 0, .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            format!(
                "{}: digitizer.dh[0].beta_deg: the HCI protocol carries BETA only on row {BETA_ROW} (the elbow)",
                file.display()
            )
        );
    }

    #[test]
    fn a_missing_configuration_is_named_once() {
        let options = Options {
            config: "/nonexistent/dynreg.toml".into(),
            ..options()
        };
        let e = options.load().err().expect("no configuration");
        assert!(matches!(e, OptionsError::Config(_)), "{e:?}");
        assert!(e.to_string().contains("/nonexistent/dynreg.toml"), "{e}");
        // the configuration's message already says why: no second cause to print
        assert!(std::error::Error::source(&e).is_none());
    }
}
