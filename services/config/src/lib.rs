//! The cell configuration, `config/dynreg.toml`: both arms' DH tables, the cell's transforms,
//! the treatment plan, the gate's thresholds, the output, acquisition and recorder settings.
//!
//! Parsing is strict: an unknown key, a wrong type, an out-of-range value or a missing section
//! is one [`ConfigError`] naming the file, the key path and what was expected. Key paths are
//! dotted with 0-based array indices, as serde reports them: `robot.dh[2].a_mm` is the third
//! row. The format is documented key by key in `docs/config.md`.
#![deny(missing_docs)]

use std::path::{Path, PathBuf};

use dynreg_kinematics::{Chain, Pose};
use serde::Deserialize;

pub mod acquisition;
pub mod calibration;
pub mod capture;
pub mod cell;
mod check;
pub mod commissioning;
pub mod compensation;
pub mod dh;
pub mod digitizer;
pub mod foxglove;
pub mod gate;
pub mod igtl;
pub mod operator;
pub mod output;
pub mod plan;
pub mod realtime;
pub mod recorder;
pub mod robot;
pub mod supervisor;
pub mod wake;

pub use check::Check;

/// A configuration that could not be used: one precise line.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not valid TOML, or a key is unknown, missing or of the wrong type.
    #[error("{file}: {key}: {message}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// The dotted key path (`gate.hold_after_periods`, `robot.dh[2].a_mm`), or `(root)`.
        key: String,
        /// What was wrong and what was expected (with the line when known).
        message: String,
    },
    /// A value parsed but is out of range or inconsistent.
    #[error("{file}: {key}: {message}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The dotted key path.
        key: String,
        /// What was expected.
        message: String,
    },
}

impl ConfigError {
    /// The dotted key path of a parse or validation error (`None` for a read error).
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Read { .. } => None,
            ConfigError::Parse { key, .. } | ConfigError::Invalid { key, .. } => Some(key),
        }
    }
}

/// The file as written: what serde reads before validation.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCellConfig {
    robot: robot::RobotConfig,
    digitizer: digitizer::DigitizerConfig,
    cell: cell::CellTransforms,
    #[serde(default)]
    plan: plan::PlanConfig,
    acquisition: acquisition::AcquisitionConfig,
    gate: gate::GateConfig,
    output: output::OutputConfig,
    #[serde(default)]
    recorder: recorder::RecorderConfig,
    #[serde(default)]
    supervisor: supervisor::SupervisorConfig,
    #[serde(default)]
    wake: wake::RawWakeConfig,
    #[serde(default)]
    realtime: realtime::RealtimeConfig,
    #[serde(default)]
    calibration: calibration::CalibrationConfig,
    #[serde(default)]
    igtl: igtl::IgtlConfig,
    #[serde(default)]
    foxglove: foxglove::FoxgloveConfig,
    #[serde(default)]
    operator: operator::OperatorConfig,
    #[serde(default)]
    registration: compensation::RegistrationConfig,
}

/// The whole cell, validated. Made only by [`CellConfig::load`] / [`CellConfig::parse`]; the
/// kinematic chains are built once there, from the validated tables.
#[derive(Debug, Clone)]
pub struct CellConfig {
    /// The robot arm.
    pub robot: robot::RobotConfig,
    /// The digitizer arm.
    pub digitizer: digitizer::DigitizerConfig,
    /// The cell's constant transforms.
    pub cell: cell::CellTransforms,
    /// The treatment plan (empty when the section is absent).
    pub plan: plan::PlanConfig,
    /// Acquisition: source, period, simulation and serial settings.
    pub acquisition: acquisition::AcquisitionConfig,
    /// The safety gate's thresholds.
    pub gate: gate::GateConfig,
    /// The robot output and the simulated controller.
    pub output: output::OutputConfig,
    /// The recorder.
    pub recorder: recorder::RecorderConfig,
    /// How `dynreg up` watches and restarts the stages (defaults when absent).
    pub supervisor: supervisor::SupervisorConfig,
    /// How the paced stages wait for their input (defaults when absent).
    pub wake: wake::WakeConfig,
    /// How the pipeline stages are scheduled (real-time where allowed, when absent).
    pub realtime: realtime::RealtimeConfig,
    /// The calibration files in use (their transforms are already in `cell`) and the
    /// thresholds of `dynreg calibrate`.
    pub calibration: calibration::CalibrationConfig,
    /// `[cell]` as written, before the calibration files replaced any of it.
    pub nominal_cell: cell::CellTransforms,
    /// The OpenIGTLink server (off when absent).
    pub igtl: igtl::IgtlConfig,
    /// The Foxglove live view (off when absent).
    pub foxglove: foxglove::FoxgloveConfig,
    /// The operator's page (on, loopback, when absent).
    pub operator: operator::OperatorConfig,
    /// Registration's latency compensation (off when absent).
    pub registration: compensation::RegistrationConfig,
    file: PathBuf,
    robot_chain: Chain,
    digitizer_chain: Chain,
}

impl CellConfig {
    /// Reads, parses and validates `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates `text`, naming `file` in errors (relative paths inside the config,
    /// such as `acquisition.profile`, are resolved against `file`'s folder).
    pub fn parse(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let mut raw: RawCellConfig = parse_strict(text, file)?;
        // The gate judges per-sample rules (the encoder-jump allowance) at the acquisition's
        // period, whatever the period is.
        raw.gate.sample_period_us = raw.acquisition.period_us;
        // Defaults that follow another key (docs/config.md).
        raw.supervisor.resolve(raw.gate.fault_after_ms);
        let mut check = Check::new(file);
        raw.validate(&mut check);
        check.finish()?;
        // The calibration files replace [cell]'s nominal values (relative to this file).
        let nominal_cell = raw.cell.clone();
        let mut check = Check::new(file);
        let dir = file.parent().unwrap_or_else(|| Path::new("")).to_owned();
        raw.calibration.apply(&dir, &mut raw.cell, &mut check);
        check.finish()?;
        let robot_chain = chain(file, "robot.dh", &raw.robot.dh)?;
        let digitizer_chain = chain(file, "digitizer.dh", &raw.digitizer.dh)?;
        let wake = raw.wake.resolve(raw.acquisition.period_us);
        Ok(CellConfig {
            robot: raw.robot,
            digitizer: raw.digitizer,
            cell: raw.cell,
            plan: raw.plan,
            acquisition: raw.acquisition,
            gate: raw.gate,
            output: raw.output,
            recorder: raw.recorder,
            supervisor: raw.supervisor,
            wake,
            realtime: raw.realtime,
            calibration: raw.calibration,
            nominal_cell,
            igtl: raw.igtl,
            foxglove: raw.foxglove,
            operator: raw.operator,
            registration: raw.registration,
            file: file.to_owned(),
            robot_chain,
            digitizer_chain,
        })
    }

    /// The file this configuration was read from (as given).
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// `path` as written in the config, resolved against the config file's folder.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        if path.is_absolute() {
            path.to_owned()
        } else {
            self.file
                .parent()
                .unwrap_or_else(|| Path::new(""))
                .join(path)
        }
    }

    /// The robot's chain (base D0 to wrist frame D6, DENSO joint values, limits set), built
    /// at load time from `robot.dh`.
    pub fn robot_chain(&self) -> Chain {
        self.robot_chain.clone()
    }

    /// The digitizer's chain (base M0 to stylus tip M6, encoder angles), built at load time
    /// from `digitizer.dh`.
    pub fn digitizer_chain(&self) -> Chain {
        self.digitizer_chain.clone()
    }

    /// Encoder counts per revolution of each digitizer joint (0 = no encoder).
    pub fn counts_per_rev(&self) -> &[u32] {
        &self.digitizer.counts_per_rev
    }

    /// The robot's start pose, DENSO joint values in radians.
    pub fn robot_home_rad(&self) -> [f64; robot::ROBOT_JOINTS] {
        self.robot.home_rad()
    }

    /// The digitizer's registered (start) pose in radians, all zeros when `home_deg` is absent.
    pub fn digitizer_home_rad(&self) -> Vec<f64> {
        self.digitizer
            .home_rad()
            .unwrap_or_else(|| vec![0.0; self.digitizer.dh.len()])
    }

    /// `T_D0_M0`: the digitizer's base in the robot's base.
    #[allow(non_snake_case)]
    pub fn T_D0_M0(&self) -> Pose {
        self.cell.T_D0_M0.pose()
    }

    /// `T_M6_implant`: the implant site in the digitizer's tip frame.
    #[allow(non_snake_case)]
    pub fn T_M6_implant(&self) -> Pose {
        self.cell.T_M6_implant.pose()
    }

    /// `T_D6_tool`: the drill tip in the robot's wrist frame.
    #[allow(non_snake_case)]
    pub fn T_D6_tool(&self) -> Pose {
        self.cell.T_D6_tool.pose()
    }

    /// The commissioning record's path (`[cell] commissioning`, default
    /// `<config stem>.commissioning.toml` beside the config file), resolved.
    pub fn commissioning_path(&self) -> PathBuf {
        match &self.nominal_cell.commissioning {
            Some(p) => self.resolve(p),
            None => {
                let stem = self
                    .file
                    .file_stem()
                    .map_or_else(|| "dynreg".into(), |s| s.to_string_lossy().into_owned());
                self.resolve(Path::new(&format!("{stem}.commissioning.toml")))
            }
        }
    }

    /// The simulated motion profile's path, resolved against the config file's folder.
    pub fn profile_path(&self) -> Option<PathBuf> {
        self.acquisition.profile.as_deref().map(|p| self.resolve(p))
    }
}

impl RawCellConfig {
    fn validate(&self, check: &mut Check) {
        self.robot.validate(check);
        self.digitizer.validate(check);
        self.cell.validate(check);
        self.plan.validate(check);
        self.acquisition.validate(check);
        if self.acquisition.source.0 == dynreg_messages::Source::Sim {
            check.require(
                "digitizer.home_deg",
                self.digitizer.home_deg.is_some(),
                "missing: acquisition.source \"sim\" moves the jaw about the digitizer's home_deg",
            );
        }
        self.gate.validate(check);
        self.output.validate(check);
        self.recorder.validate(check);
        self.supervisor.validate(self.gate.fault_after_ms, check);
        self.wake
            .resolve(self.acquisition.period_us)
            .validate(self.acquisition.period_us, check);
        self.realtime.validate(check);
        self.calibration.validate(check);
        // A calibration move must never look like jaw motion to the gate (docs/calibration.md).
        check.require(
            "calibration.base.speed_mm_s",
            self.calibration.base.speed_mm_s < self.gate.motion_speed_mm_s,
            format!(
                "expected below gate.motion_speed_mm_s ({}): the stylus follows the robot's tip",
                self.gate.motion_speed_mm_s
            ),
        );
        check.require(
            "calibration.base.speed_deg_s",
            self.calibration.base.speed_deg_s < self.gate.motion_speed_deg_s,
            format!(
                "expected below gate.motion_speed_deg_s ({})",
                self.gate.motion_speed_deg_s
            ),
        );
        self.igtl.validate(check);
        self.foxglove.validate(check);
        self.operator.validate(check);
        self.registration
            .validate(self.gate.max_step_mm, self.gate.max_step_deg, check);
    }
}

/// Builds a chain from validated rows; a refusal (which validation should have caught) is
/// still reported as one line at `key`.
fn chain(file: &Path, key: &str, rows: &[dh::DhRowConfig]) -> Result<Chain, ConfigError> {
    Chain::new(rows.iter().map(dh::DhRowConfig::to_dh_row).collect()).map_err(|e| {
        ConfigError::Invalid {
            file: file.to_owned(),
            key: key.into(),
            message: e.to_string(),
        }
    })
}

/// Deserializes `text` (TOML) into `T` with serde's strictness (`deny_unknown_fields` on `T`
/// and its parts), turning the first failure into one [`ConfigError::Parse`] with the dotted
/// key path and the line. Used for `config/dynreg.toml` and for other strict TOML files (the
/// motion profiles); range checks come after, through [`Check`].
pub fn parse_strict<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &Path,
) -> Result<T, ConfigError> {
    let de = toml::Deserializer::parse(text).map_err(|e| ConfigError::Parse {
        file: file.to_owned(),
        key: "(root)".into(),
        message: located(text, &e),
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let (key, message) = split_missing(&path, located(text, e.inner()));
        ConfigError::Parse {
            file: file.to_owned(),
            key,
            message,
        }
    })
}

/// serde reports a missing key at its parent (`missing field `x``); name the key itself.
fn split_missing(path: &str, message: String) -> (String, String) {
    let parent = if path == "." || path.is_empty() {
        None
    } else {
        Some(path)
    };
    if let Some(rest) = message.strip_prefix("missing field `")
        && let Some((name, tail)) = rest.split_once('`')
    {
        let key = match parent {
            Some(p) => format!("{p}.{name}"),
            None => name.to_owned(),
        };
        return (key, format!("missing (required){tail}"));
    }
    (parent.unwrap_or("(root)").to_owned(), message)
}

/// toml's message (its own text, one line) with the line and column it points at.
fn located(text: &str, e: &toml::de::Error) -> String {
    let message = e
        .message()
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    match e.span() {
        Some(span) => {
            let (line, column) = line_column(text, span.start);
            format!("{message} (line {line}, column {column})")
        }
        None => message,
    }
}

/// 1-based line and column (in characters) of byte offset `at` in `text`.
fn line_column(text: &str, at: usize) -> (usize, usize) {
    let at = at.min(text.len());
    let before = text.get(..at).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}
