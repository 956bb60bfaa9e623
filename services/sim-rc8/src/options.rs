//! The process's command line as settings: what `dynreg-sim-rc8`'s arguments say, turned
//! into the controller's [`SimConfig`], the sockets to serve and the truth's instance.
//! `main.rs` holds the argument parser; this module holds what the arguments mean.

use std::net::SocketAddr;
use std::path::PathBuf;

use dynreg_config::{CellConfig, ConfigError};
use dynreg_kinematics::denso::AngleConvention;
use dynreg_messages::service::{Instance, InvalidInstance};

use crate::SimConfig;

/// Which sockets serve b-CAP (all on one port).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transports {
    /// TCP only (the default).
    Tcp,
    /// TCP and UDP on the same port (`--udp`).
    TcpAndUdp,
    /// UDP only (`--udp-only`).
    Udp,
}

impl Transports {
    /// The transports `--udp` and `--udp-only` ask for (the parser refuses both at once;
    /// `--udp-only` wins here).
    pub fn from_flags(udp: bool, udp_only: bool) -> Transports {
        match (udp, udp_only) {
            (_, true) => Transports::Udp,
            (true, false) => Transports::TcpAndUdp,
            (false, false) => Transports::Tcp,
        }
    }

    /// Whether TCP is served.
    pub fn tcp(self) -> bool {
        self != Transports::Udp
    }

    /// Whether UDP is served.
    pub fn udp(self) -> bool {
        self != Transports::Tcp
    }
}

/// The command line, as parsed (see `dynreg-sim-rc8 --help`).
#[derive(Debug, Clone)]
pub struct Options {
    /// The address to serve on (port 0: a free one).
    pub listen: SocketAddr,
    /// Which sockets serve.
    pub transports: Transports,
    /// The cell configuration.
    pub config: PathBuf,
    /// No PAC program: P0 does not move the arm.
    pub no_program: bool,
    /// Where to log every accepted motion target.
    pub motion_log: Option<PathBuf>,
    /// Where to log every served b-CAP call.
    pub call_log: Option<PathBuf>,
    /// The joint (0-based) reported and read with the other sign.
    pub flip_joint: Option<usize>,
    /// The P angle convention reported and read, when not DENSO's.
    pub p_angles: Option<AngleConvention>,
    /// The instance to publish the arm's truth for, if any.
    pub instance: Option<String>,
}

/// What the process runs with.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The address to serve on.
    pub listen: SocketAddr,
    /// Which sockets serve.
    pub transports: Transports,
    /// The controller.
    pub sim: SimConfig,
    /// The instance the arm's truth is published for, if any.
    pub truth: Option<Instance>,
    /// `[realtime]`: how it is scheduled.
    pub realtime: dynreg_config::realtime::RealtimeConfig,
}

/// Why the command line cannot be run.
#[derive(Debug, thiserror::Error)]
pub enum OptionsError {
    /// The cell configuration cannot be loaded.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// `--instance` is not an instance name.
    #[error("--instance: {0}")]
    Instance(#[source] InvalidInstance),
}

impl Options {
    /// Loads `--config` and applies the rest of the command line to it.
    pub fn load(&self) -> Result<Settings, OptionsError> {
        let cell = CellConfig::load(&self.config)?;
        self.settings(&cell)
    }

    /// The settings for `cell`: its robot and `[output.sim_rc8]`, with the command line's
    /// program, logs and convention.
    pub fn settings(&self, cell: &CellConfig) -> Result<Settings, OptionsError> {
        let mut sim = SimConfig::from_cell(cell);
        if self.no_program {
            sim.program_variable = None;
        }
        sim.motion_log = self.motion_log.clone();
        sim.call_log = self.call_log.clone();
        sim.convention.flip_joint = self.flip_joint;
        sim.instance = self.instance.clone();
        if let Some(angles) = self.p_angles {
            sim.convention.p_angles = angles;
        }
        let truth = self
            .instance
            .as_deref()
            .map(Instance::new)
            .transpose()
            .map_err(OptionsError::Instance)?;
        Ok(Settings {
            listen: self.listen,
            transports: self.transports,
            sim,
            truth,
            realtime: cell.realtime.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use dynreg_kinematics::denso::DENSO_P_ANGLE_CONVENTION;

    use super::*;

    fn repo_config() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml")
    }

    fn options() -> Options {
        Options {
            listen: "127.0.0.1:5007".parse().unwrap(),
            transports: Transports::Tcp,
            config: repo_config(),
            no_program: false,
            motion_log: None,
            call_log: None,
            flip_joint: None,
            p_angles: None,
            instance: None,
        }
    }

    #[test]
    fn the_flags_choose_the_transports() {
        assert_eq!(Transports::from_flags(false, false), Transports::Tcp);
        assert_eq!(Transports::from_flags(true, false), Transports::TcpAndUdp);
        assert_eq!(Transports::from_flags(false, true), Transports::Udp);
        let served = |t: Transports| (t.tcp(), t.udp());
        assert_eq!(served(Transports::Tcp), (true, false));
        assert_eq!(served(Transports::TcpAndUdp), (true, true));
        assert_eq!(served(Transports::Udp), (false, true));
    }

    #[test]
    fn without_flags_the_controller_is_the_configured_one() {
        let cell = CellConfig::load(&repo_config()).unwrap();
        let settings = options().settings(&cell).unwrap();
        let want = SimConfig::from_cell(&cell);
        assert_eq!(settings.sim.program_variable, Some(0));
        assert_eq!(settings.sim.convention, want.convention);
        assert_eq!(settings.sim.convention.p_angles, DENSO_P_ANGLE_CONVENTION);
        assert_eq!(settings.sim.robot_name, want.robot_name);
        assert!(settings.sim.motion_log.is_none() && settings.sim.call_log.is_none());
        assert!(settings.truth.is_none());
        assert_eq!(settings.listen, options().listen);
        assert_eq!(settings.transports, Transports::Tcp);
    }

    #[test]
    fn the_flags_reach_the_controller() {
        let cell = CellConfig::load(&repo_config()).unwrap();
        let options = Options {
            no_program: true,
            motion_log: Some("motion.jsonl".into()),
            call_log: Some("calls.jsonl".into()),
            flip_joint: Some(2),
            p_angles: Some(AngleConvention::ZyxFixed),
            instance: Some("run-7".into()),
            transports: Transports::Udp,
            ..options()
        };
        let settings = options.settings(&cell).unwrap();
        assert_eq!(settings.sim.program_variable, None);
        assert_eq!(settings.sim.motion_log, Some(PathBuf::from("motion.jsonl")));
        assert_eq!(settings.sim.call_log, Some(PathBuf::from("calls.jsonl")));
        assert_eq!(settings.sim.convention.flip_joint, Some(2));
        assert_eq!(settings.sim.convention.p_angles, AngleConvention::ZyxFixed);
        assert_eq!(settings.truth, Some(Instance::new("run-7").unwrap()));
        assert_eq!(settings.transports, Transports::Udp);
    }

    #[test]
    fn a_bad_instance_is_named() {
        let cell = CellConfig::load(&repo_config()).unwrap();
        let options = Options {
            instance: Some("no spaces".into()),
            ..options()
        };
        let e = options.settings(&cell).unwrap_err();
        assert!(matches!(e, OptionsError::Instance(_)), "{e:?}");
        assert!(e.to_string().starts_with("--instance: "), "{e}");
        assert!(e.to_string().contains("\"no spaces\""), "{e}");
    }

    #[test]
    fn a_missing_configuration_is_named() {
        let options = Options {
            config: "/nonexistent/dynreg.toml".into(),
            ..options()
        };
        let e = options.load().unwrap_err();
        assert!(matches!(e, OptionsError::Config(_)), "{e:?}");
        assert!(e.to_string().contains("/nonexistent/dynreg.toml"), "{e}");
    }
}
