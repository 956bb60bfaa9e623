//! The `[output]` section: how `dynreg-denso-output` talks to the controller, and
//! `[output.sim_rc8]`: the simulated controller's arm model.
//!
//! Every key has a default, so `[output]` may be empty.

use dynreg_messages::OutputMode;
use serde::Deserialize;

use crate::Check;

/// An output mode named in the config (`null`, `variable`, `slave`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(try_from = "String")]
pub struct OutputModeName(pub OutputMode);

impl TryFrom<String> for OutputModeName {
    type Error = String;
    fn try_from(name: String) -> Result<Self, String> {
        OutputMode::from_name(&name)
            .map(OutputModeName)
            .ok_or_else(|| {
                let names: Vec<&str> = OutputMode::ALL.iter().map(|m| m.name()).collect();
                format!(
                    "unknown output mode `{name}`, expected one of {}",
                    names.join(", ")
                )
            })
    }
}

impl Default for OutputModeName {
    fn default() -> Self {
        OutputModeName(OutputMode::Variable)
    }
}

/// What the configured controller is (`[output] controller`): a real DENSO controller, or the
/// simulated one (`dynreg-sim-rc8`). Arming a real controller needs a passing commissioning
/// record (docs/commissioning.md); the simulated one needs none. Only the null output or a
/// simulated controller (on loopback) may track synthetic data (the `sim` and `replay`
/// sources).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// A real controller (the default: the safe assumption).
    #[default]
    Real,
    /// `dynreg-sim-rc8`.
    Simulated,
}

/// The b-CAP transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputTransport {
    /// TCP (one try per call).
    #[default]
    Tcp,
    /// UDP (retries, 503-byte packets).
    Udp,
}

/// The `[output]` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// `null` (no robot), `variable` (overwrite P0, the paper's way) or `slave` (slvMove).
    pub mode: OutputModeName,
    /// The controller, `host:port`; default `127.0.0.1:5007` (the simulated RC8).
    pub address: String,
    /// `tcp` or `udp`.
    pub transport: OutputTransport,
    /// Per-try reply timeout in variable mode and for connecting, ms, 1..=10000.
    pub timeout_ms: u32,
    /// Per-try reply timeout in slave mode, ms, 1..=1000; absent = DENSO's driver's choice
    /// (16 ms with the 0x200 "wait" flag, 8 ms otherwise).
    pub slave_timeout_ms: Option<u32>,
    /// UDP tries per call, first included, 1..=7.
    pub udp_tries: u8,
    /// Controller_Connect provider (`CaoProv.DENSO.VRC`; RC9: `CaoProv.DENSO.VRC9`).
    pub provider: String,
    /// Controller_Connect machine.
    pub machine: String,
    /// Controller_Connect option (e.g. `Server=192.168.0.1` with `CaoProv.DENSO.RC8`).
    pub connect_option: String,
    /// Robot name for Controller_GetRobot.
    pub robot: String,
    /// The P-type variable the PAC program moves to (`MOVE P, P0`), variable mode.
    pub variable: String,
    /// Variable mode: read the actual pose back every this many commands, 1..=1000.
    pub feedback_every: u32,
    /// The slvChangeMode word: 0x000 / 0x100 / 0x200 (sync, async, sync with waiting) plus
    /// pose type 1 (P) or 2 (J); DENSO's driver uses 0x202.
    pub slave_mode: i64,
    /// The controller's slave-mode cycle, ms, 1..=100 (RC8/RC9: 8).
    pub slave_cycle_ms: u32,
    /// First reconnect delay after a failure, ms, 1..=60000.
    pub reconnect_min_ms: u32,
    /// Largest reconnect delay (doubling from the first), ms, >= reconnect_min_ms, <= 600000.
    pub reconnect_max_ms: u32,
    /// The output refuses a command the gate stamped (`t_gate_send_ns`) longer ago than this
    /// (`too-old`), ms, 1..=1000. Default 20.
    pub max_command_age_ms: u32,
    /// The robot's actual pose is read back at least this often while nothing is commanded,
    /// and a feedback without a command (SYNTHETIC, `command_count` 0) is published when no
    /// other feedback went out for this long, ms, 1..=100. Default 50.
    pub actual_refresh_ms: u32,
    /// The simulated controller (`dynreg-sim-rc8`).
    pub sim_rc8: SimRc8Config,
    /// `real` (default) or `simulated`: whether `address` is a real controller. Arming a
    /// real one needs a passing commissioning record (docs/commissioning.md); synthetic
    /// sources (`sim`, `replay`) are tracked only with the null output or a `simulated` one
    /// (on loopback).
    pub controller: ControllerKind,
    /// The fastest any joint of a command may move (the inverse kinematics of the command in
    /// its FIG, nearest the last joints sent), deg/s, (0, 3600]; over any window with the
    /// fixed tolerance `speed_tolerance_ms` (`joint-step`). Default 90.
    pub max_joint_speed_deg_s: f64,
    /// The sliding speed bound's fixed tolerance, ms, 1..=1000: over any window the commands
    /// on the wire travel at most `speed × window + speed × speed_tolerance_ms` (the gate's
    /// `max_speed_mm_s`, `max_speed_deg_s`, and `max_joint_speed_deg_s` per joint). It covers
    /// the spread of the delay between the gate's decision and the send, so at least
    /// `max_command_age_ms`. Default 25.
    pub speed_tolerance_ms: u32,
    /// `[output.envelope]`: the output's own workspace box for the flange position.
    pub envelope: EnvelopeConfig,
}

/// `[output.envelope]`: the box the flange position of every command sent must lie in,
/// checked by the output on its own (`outside-envelope`), whatever the gate's box says.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvelopeConfig {
    /// Lower corner, mm, robot base frame. Default [150, -600, 100] (the gate's default box).
    pub min_mm: [f64; 3],
    /// Upper corner, mm. Default [1000, 600, 1300].
    pub max_mm: [f64; 3],
}

impl Default for EnvelopeConfig {
    fn default() -> Self {
        Self {
            min_mm: [150.0, -600.0, 100.0],
            max_mm: [1000.0, 600.0, 1300.0],
        }
    }
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self {
            mode: OutputModeName::default(),
            address: "127.0.0.1:5007".into(),
            transport: OutputTransport::Tcp,
            timeout_ms: 100,
            slave_timeout_ms: None,
            udp_tries: 3,
            provider: "CaoProv.DENSO.VRC".into(),
            machine: "localhost".into(),
            connect_option: String::new(),
            robot: "Arm".into(),
            variable: "P0".into(),
            feedback_every: 4,
            slave_mode: 0x202,
            slave_cycle_ms: 8,
            reconnect_min_ms: 100,
            reconnect_max_ms: 5000,
            max_command_age_ms: 20,
            actual_refresh_ms: 50,
            sim_rc8: SimRc8Config::default(),
            controller: ControllerKind::Real,
            max_joint_speed_deg_s: 90.0,
            speed_tolerance_ms: 25,
            envelope: EnvelopeConfig::default(),
        }
    }
}

/// `[output.sim_rc8]`: the simulated controller's arm model.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimRc8Config {
    /// Share of each joint's maximum speed (`robot.max_speed_deg_s`) the arm moves at,
    /// (0, 1]; default 0.5 as in the seed paper.
    pub speed_share: f64,
    /// Servo delay between a target reaching the controller and the joints acting on it,
    /// ms, 0..=1000.
    pub servo_delay_ms: f64,
    /// The arm model's fixed integration step, ms, 0.1..=100.
    pub tick_ms: f64,
    /// The controller cycle for slave mode, ms, 1..=100 (RC8: 8).
    pub cycle_ms: f64,
}

impl Default for SimRc8Config {
    fn default() -> Self {
        Self {
            speed_share: 0.5,
            servo_delay_ms: 8.0,
            tick_ms: 1.0,
            cycle_ms: 8.0,
        }
    }
}

impl OutputConfig {
    /// Whether the configuration names no real controller: `controller = "simulated"`, or
    /// the `null` output (no robot at all).
    pub fn is_simulated(&self) -> bool {
        self.controller == ControllerKind::Simulated || self.mode.0 == OutputMode::Null
    }
}

/// True when `address` looks like `host:port` with a non-empty host and a u16 port.
fn host_port_ok(address: &str) -> bool {
    match address.rsplit_once(':') {
        Some((host, port)) => !host.is_empty() && port.parse::<u16>().is_ok_and(|p| p != 0),
        None => false,
    }
}

/// True for an address on this host (`127.x.y.z:port`, `localhost:port`, `[::1]:port`).
fn is_loopback(address: &str) -> bool {
    address.starts_with("127.")
        || address.starts_with("localhost:")
        || address.starts_with("[::1]:")
}

impl OutputConfig {
    /// Whether the configuration names the controller as simulated (synthetic sources may
    /// be tracked).
    pub fn simulated_controller(&self) -> bool {
        self.controller == ControllerKind::Simulated
    }

    /// The same checks as at load, for a section a process changed after loading (the
    /// output's `--address` and `--mode`): an override cannot point a "simulated"
    /// controller at a remote, real one, which the gate would then let track synthetic data
    /// and arm uncommissioned.
    pub fn recheck(&self, file: &std::path::Path) -> Result<(), crate::ConfigError> {
        let mut check = Check::new(file);
        self.validate(&mut check);
        check.finish()
    }

    pub(crate) fn validate(&self, check: &mut Check) {
        check.require(
            "output.controller",
            self.controller == ControllerKind::Real || is_loopback(&self.address),
            format!(
                "\"simulated\" needs the simulated controller's loopback address (127.0.0.1:PORT), \
                 found `{}`: a remote controller is a real one",
                self.address
            ),
        );
        check.require(
            "output.address",
            host_port_ok(&self.address),
            format!(
                "expected host:port (e.g. 127.0.0.1:5007), found `{}`",
                self.address
            ),
        );
        check.int_range("output.timeout_ms", i64::from(self.timeout_ms), 1, 10_000);
        if let Some(t) = self.slave_timeout_ms {
            check.int_range("output.slave_timeout_ms", i64::from(t), 1, 1000);
        }
        check.int_range("output.udp_tries", i64::from(self.udp_tries), 1, 7);
        check.require(
            "output.robot",
            !self.robot.is_empty(),
            "expected a robot name (e.g. Arm)",
        );
        check.require(
            "output.variable",
            !self.variable.is_empty(),
            "expected a variable name (e.g. P0)",
        );
        check.int_range(
            "output.feedback_every",
            i64::from(self.feedback_every),
            1,
            1000,
        );
        let kind = self.slave_mode & 0xF;
        let flags = self.slave_mode & !0xF;
        check.require(
            "output.slave_mode",
            (kind == 1 || kind == 2) && matches!(flags, 0x000 | 0x100 | 0x200),
            format!(
                "expected 0x000, 0x100 or 0x200 plus pose type 1 (P) or 2 (J), e.g. 0x202; found 0x{:X}",
                self.slave_mode
            ),
        );
        check.int_range(
            "output.slave_cycle_ms",
            i64::from(self.slave_cycle_ms),
            1,
            100,
        );
        check.int_range(
            "output.reconnect_min_ms",
            i64::from(self.reconnect_min_ms),
            1,
            60_000,
        );
        check.int_range(
            "output.reconnect_max_ms",
            i64::from(self.reconnect_max_ms),
            i64::from(self.reconnect_min_ms),
            600_000,
        );
        check.int_range(
            "output.max_command_age_ms",
            i64::from(self.max_command_age_ms),
            1,
            1000,
        );
        check.int_range(
            "output.actual_refresh_ms",
            i64::from(self.actual_refresh_ms),
            1,
            100,
        );
        let s = &self.sim_rc8;
        check.require(
            "output.sim_rc8.speed_share",
            s.speed_share.is_finite() && s.speed_share > 0.0 && s.speed_share <= 1.0,
            format!("expected a share in (0, 1], found {}", s.speed_share),
        );
        check.range(
            "output.sim_rc8.servo_delay_ms",
            s.servo_delay_ms,
            0.0,
            1000.0,
        );
        check.range("output.sim_rc8.tick_ms", s.tick_ms, 0.1, 100.0);
        check.range("output.sim_rc8.cycle_ms", s.cycle_ms, 1.0, 100.0);
        check.positive("output.max_joint_speed_deg_s", self.max_joint_speed_deg_s);
        check.range(
            "output.max_joint_speed_deg_s",
            self.max_joint_speed_deg_s,
            0.0,
            3600.0,
        );
        check.int_range(
            "output.speed_tolerance_ms",
            i64::from(self.speed_tolerance_ms),
            i64::from(self.max_command_age_ms).min(1000),
            1000,
        );
        let e = &self.envelope;
        for axis in 0..3 {
            let (lo, hi) = (e.min_mm[axis], e.max_mm[axis]);
            check.range(
                &format!("output.envelope.min_mm[{axis}]"),
                lo,
                -1.0e5,
                1.0e5,
            );
            check.range(
                &format!("output.envelope.max_mm[{axis}]"),
                hi,
                -1.0e5,
                1.0e5,
            );
            check.require(
                &format!("output.envelope.max_mm[{axis}]"),
                hi > lo,
                format!("must be above output.envelope.min_mm[{axis}] ({lo} mm), found {hi} mm"),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<OutputConfig, String> {
        let de = toml::Deserializer::parse(text).map_err(|e| e.to_string())?;
        let cfg: OutputConfig = serde_path_to_error::deserialize(de)
            .map_err(|e| format!("{}: {}", e.path(), e.inner()))?;
        let mut check = Check::new(std::path::Path::new("t.toml"));
        cfg.validate(&mut check);
        check.finish().map_err(|e| e.to_string())?;
        Ok(cfg)
    }

    #[test]
    fn an_override_that_points_a_simulated_controller_away_from_loopback_is_refused() {
        let mut c = parse("controller = \"simulated\"\naddress = \"127.0.0.1:5007\"").unwrap();
        assert!(c.recheck(std::path::Path::new("t.toml")).is_ok());
        c.address = "192.168.0.10:5007".into();
        let e = c
            .recheck(std::path::Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("output.controller") && e.contains("192.168.0.10:5007"),
            "{e}"
        );
    }

    #[test]
    fn empty_section_takes_the_defaults() {
        let c = parse("").unwrap();
        assert_eq!(c, OutputConfig::default());
        assert_eq!(c.mode.0, OutputMode::Variable);
        assert_eq!(c.slave_mode, 0x202);
        assert_eq!(c.sim_rc8.speed_share, 0.5);
        assert_eq!(c.max_command_age_ms, 20);
        assert_eq!(c.actual_refresh_ms, 50);
        assert_eq!(c.controller, ControllerKind::Real);
        assert!(!c.is_simulated());
        assert_eq!(c.max_joint_speed_deg_s, 90.0);
        assert_eq!(c.speed_tolerance_ms, 25);
        assert_eq!(c.envelope.min_mm, [150.0, -600.0, 100.0]);
    }

    #[test]
    fn controller_kind_parses_and_null_counts_as_simulated() {
        assert!(parse("controller = \"simulated\"").unwrap().is_simulated());
        assert!(!parse("controller = \"real\"").unwrap().is_simulated());
        assert!(parse("mode = \"null\"").unwrap().is_simulated());
        let e = parse("controller = \"fake\"").unwrap_err();
        assert!(e.contains("controller"), "{e}");
    }

    #[test]
    fn keys_parse() {
        let c = parse(
            "mode = \"slave\"\ntransport = \"udp\"\nslave_mode = 0x102\naddress = \"rc8:5007\"\n\
             max_command_age_ms = 30\nactual_refresh_ms = 25\nspeed_tolerance_ms = 40\n\
             [sim_rc8]\nspeed_share = 0.25\ntick_ms = 0.5\n",
        )
        .unwrap();
        assert_eq!(c.mode.0, OutputMode::Slave);
        assert_eq!(c.transport, OutputTransport::Udp);
        assert_eq!(c.slave_mode, 0x102);
        assert_eq!(c.sim_rc8.speed_share, 0.25);
        assert_eq!(c.sim_rc8.tick_ms, 0.5);
        assert_eq!(c.max_command_age_ms, 30);
        assert_eq!(c.actual_refresh_ms, 25);
    }

    #[test]
    fn the_controller_is_real_unless_named_simulated_on_loopback() {
        assert!(!parse("").unwrap().simulated_controller());
        assert!(
            parse("controller = \"simulated\"\naddress = \"127.0.0.1:5007\"")
                .unwrap()
                .simulated_controller()
        );
        let err = parse("controller = \"simulated\"\naddress = \"192.168.0.1:5007\"").unwrap_err();
        assert!(err.contains("output.controller"), "{err}");
        assert!(parse("controller = \"fake\"").is_err());
    }

    #[test]
    fn bad_values_name_their_key() {
        for (text, key) in [
            ("mode = \"fast\"", "mode"),
            ("address = \"nohost\"", "output.address"),
            ("slave_mode = 0x203", "output.slave_mode"),
            ("slave_mode = 0x302", "output.slave_mode"),
            ("udp_tries = 8", "output.udp_tries"),
            (
                "reconnect_min_ms = 500\nreconnect_max_ms = 100",
                "output.reconnect_max_ms",
            ),
            ("max_command_age_ms = 0", "output.max_command_age_ms"),
            ("max_command_age_ms = 1001", "output.max_command_age_ms"),
            ("max_command_age_ms = -5", "max_command_age_ms"),
            ("actual_refresh_ms = 0", "output.actual_refresh_ms"),
            ("actual_refresh_ms = 101", "output.actual_refresh_ms"),
            ("[sim_rc8]\nspeed_share = 0.0", "output.sim_rc8.speed_share"),
            ("[sim_rc8]\nspeed_share = 1.5", "output.sim_rc8.speed_share"),
            ("typo = 1", "typo"),
            (
                "max_joint_speed_deg_s = 0.0",
                "output.max_joint_speed_deg_s",
            ),
            (
                "max_joint_speed_deg_s = 4000.0",
                "output.max_joint_speed_deg_s",
            ),
            ("speed_tolerance_ms = 10", "output.speed_tolerance_ms"),
            ("speed_tolerance_ms = 1001", "output.speed_tolerance_ms"),
            (
                "[envelope]\nmin_mm = [0.0, 0.0, 0.0]\nmax_mm = [1.0, 1.0, 0.0]",
                "output.envelope.max_mm[2]",
            ),
            ("[envelope]\nmin_mm = [0.0, 0.0]", "min_mm"),
            ("[envelope]\nmargin = 1.0", "margin"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(key), "{text}: {e}");
        }
    }
}
