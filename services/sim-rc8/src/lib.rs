//! A simulated DENSO RC8 controller speaking b-CAP, with an arm model.
//!
//! [`SimController::new`] builds the controller from a [`SimConfig`] (usually
//! [`SimConfig::from_cell`] on `config/dynreg.toml`); [`SimController::serve_tcp`] and
//! [`SimController::serve_udp`] serve it (port 0 picks a free port; the returned handle tells
//! the bound address). Several servers and clients may share one controller.
//!
//! # What it implements
//! Service_Start/Stop, Controller_Connect (providers `CaoProv.DENSO.VRC`, `.VRC9`, `.RC8`),
//! Controller_Disconnect, Controller_GetRobot (any name), Controller_GetVariable (`P0`..`P99`,
//! `J0`..`J99`, `@CURRENT_POSITION`, `@CURRENT_ANGLE`, `@SERVO_ON`), Controller_GetRobotNames,
//! Controller_Execute (`ClearError`, `GetCurErrorCount`, `GetCurErrorInfo`),
//! Robot_GetVariable (`@CURRENT_POSITION`, `@CURRENT_ANGLE`, `@SERVO_ON`), Robot_Execute
//! (`TakeArm`, `GiveArm`, `Motor`, `slvChangeMode`, `slvGetMode`, `slvMove`, `slvSendFormat`,
//! `slvRecvFormat`, `CurPos`, `CurJnt`), Robot_Move (comp 1 = P, 2 = L; pose as an array, a
//! `[values, "P"|"J", pass]` VARIANT array, or text such as `"@P P1"`, `"J(0,0,90,0,90,0)"`;
//! blocking until the arm arrives unless the option contains `NEXT`), Robot_Halt, Robot_Speed,
//! Variable_GetValue/PutValue, the releases. Anything else is E_NOTIMPL; a malformed packet is
//! E_INVALIDPACKET (see `dynreg_bcap::server`). Handles are accepted as VT_I4 or VT_UI4 and
//! returned as VT_I4; P values as R4, R8 or VARIANT arrays. P/J variables read back as
//! `VT_ARRAY|VT_R4` (stored as f32, as DENSO declares them), `@CURRENT_POSITION` as
//! `VT_ARRAY|VT_R8`.
//!
//! # The arm model
//! See [`arm`]: joints move toward a goal under per-joint speed limits
//! (`robot.max_speed_deg_s × speed_share × Robot_Speed%`), behind a servo delay, stepped on a
//! fixed tick from real time (lazily: the model catches up whenever a call or a query looks at
//! it, so no thread spins). A P target goes through the robot's closed-form inverse
//! ([`dynreg_kinematics::RobotIk`], FIG honoured, −1 = nearest to the last goal); a J target is
//! checked against the joint limits. **An unreachable target or one outside the limits is
//! refused with E_INVALIDARG** (0x80070057; not a DENSO error number).
//!
//! Who drives the arm:
//! - the PAC program `MOVE P, P0` in a loop (on unless [`SimConfig::program_variable`] is
//!   `None`): whenever no client holds the arm, the arm keeps moving toward P0's current value
//!   (each PutValue on P0 retargets it; the motor state is not checked: the program turns it
//!   on itself). P0 starts at the home pose, so nothing moves until P0 is written;
//! - a client holding the arm (TakeArm; the program is then suspended and the arm holds):
//!   Robot_Move (motor on), or slave mode (motor on, slvChangeMode): slvMove puts the target in a
//!   one-slot buffer the controller consumes at each `cycle` boundary. Modes 0x00n: a second
//!   target in the same cycle is E_BUF_FULL; 0x10n: overwritten; 0x20n: the call waits for the
//!   cycle (at most one cycle). The reply is the current pose per slvRecvFormat. A refused
//!   slvMove target (unreachable, limits) also ends slave mode, like a controller error: the
//!   client must re-enter. State violations (not holding the arm, motor off, not in slave mode,
//!   the arm held by another client, writing @CURRENT_POSITION) are E_ACCESSDENIED.
//! - GiveArm, Motor off, or the client's connection closing ends slave mode and halts; after a
//!   release the program resumes toward P0.
//!
//! # Another convention (for `dynreg commission robot`'s tests)
//! [`ControllerConvention`] (`--flip-joint N`, `--p-angles zyx-fixed`): one joint reported and
//! read with the other sign than the configured table's, or P angles composed in the other
//! order. The arm itself moves as before; only what the controller says differs, as a real
//! controller would if the configuration had its joint mapping or angle convention wrong.
//!
//! Not simulated: acceleration limits, the controller's own speed-limit errors on large slave
//! targets, I/O in slave mode (slvSendFormat other than 0 is E_NOTIMPL), C/S interpolation,
//! S_EXECUTING keep-alives.
#![deny(missing_docs)]

pub mod arm;
pub mod call_log;
mod controller;
pub mod motion_log;
pub mod options;
pub mod process;
pub mod truth;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use dynreg_bcap::FunctionId;
use dynreg_bcap::server::{self, ServerHandle};
use dynreg_config::CellConfig;
use dynreg_kinematics::denso::{AngleConvention, DENSO_P_ANGLE_CONVENTION, DensoP};
use dynreg_kinematics::{Chain, IkError, Pose, RobotIk};

use arm::{ArmModel, ArmParams, JOINTS};
use controller::Controller;
use motion_log::MotionLog;

/// What the simulated controller is built from.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The robot's chain (base to wrist frame, DENSO joint values, limits).
    pub chain: Chain,
    /// Each joint's maximum speed, rad/s.
    pub max_speed_rad_s: [f64; JOINTS],
    /// The joints at start, rad.
    pub home_rad: [f64; JOINTS],
    /// Share of the maximum speed, (0, 1].
    pub speed_share: f64,
    /// Servo delay, ms (>= 0).
    pub servo_delay_ms: f64,
    /// Integration step, ms (> 0).
    pub tick_ms: f64,
    /// Slave-mode cycle, ms (> 0).
    pub cycle_ms: f64,
    /// The name Controller_GetRobotNames reports.
    pub robot_name: String,
    /// The P variable index the PAC program loops `MOVE P, P<n>` on (Some(0) = P0, the
    /// paper's), or None for no program.
    pub program_variable: Option<u32>,
    /// Where to log every accepted motion target (see [`motion_log`]), if anywhere.
    pub motion_log: Option<PathBuf>,
    /// How joints and P values are reported (default: as dynreg reads DENSO's).
    pub convention: ControllerConvention,
    /// Where to log every served b-CAP call (see [`call_log`]), if anywhere.
    pub call_log: Option<PathBuf>,
    /// The instance of the set it serves (`--instance`): a client claiming another set's
    /// instance in Controller_Connect (`dynreg:<instance>`) is refused, so a set whose own
    /// simulated controller could not listen never drives another set's arm.
    pub instance: Option<String>,
}

/// How the simulated controller reports and reads joints and P values. The default is
/// DENSO's convention as dynreg reads it (docs/bcap.md); the others are the mistakes
/// `dynreg commission robot` must catch (docs/commissioning.md): a controller whose joint
/// turns the other way than the configured table says, or whose P angles are composed in
/// the other order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControllerConvention {
    /// This joint (0-based) is reported (`@CURRENT_ANGLE`, `CurJnt`, slave replies) and read
    /// (J targets) with the opposite sign of the configured chain's.
    pub flip_joint: Option<usize>,
    /// The angle convention of P values reported and read.
    pub p_angles: AngleConvention,
}

impl ControllerConvention {
    /// `xyz-fixed` (`R = Rz·Ry·Rx`) or `zyx-fixed` (`R = Rx·Ry·Rz`).
    pub fn angles_from_name(name: &str) -> Result<AngleConvention, String> {
        match name {
            "xyz-fixed" => Ok(AngleConvention::XyzFixed),
            "zyx-fixed" => Ok(AngleConvention::ZyxFixed),
            other => Err(format!(
                "unknown angle convention `{other}`: expected xyz-fixed or zyx-fixed"
            )),
        }
    }

    /// A joint named 1..=6 (J1..J6) as its 0-based index.
    pub fn joint_from_name(name: &str) -> Result<usize, String> {
        let n: usize = name.trim_start_matches(['J', 'j']).parse().map_err(|_| {
            format!("expected a joint 1 to {JOINTS} (or J1..J{JOINTS}), found `{name}`")
        })?;
        if (1..=JOINTS).contains(&n) {
            Ok(n - 1)
        } else {
            Err(format!("expected a joint 1 to {JOINTS}, found {n}"))
        }
    }
}

impl Default for ControllerConvention {
    fn default() -> Self {
        ControllerConvention {
            flip_joint: None,
            p_angles: DENSO_P_ANGLE_CONVENTION,
        }
    }
}

impl SimConfig {
    /// The robot and `[output.sim_rc8]` of a cell configuration; P0 program on.
    pub fn from_cell(cell: &CellConfig) -> SimConfig {
        let s = &cell.output.sim_rc8;
        SimConfig {
            chain: cell.robot_chain(),
            max_speed_rad_s: cell.robot.max_speed_rad_s(),
            home_rad: cell.robot_home_rad(),
            speed_share: s.speed_share,
            servo_delay_ms: s.servo_delay_ms,
            tick_ms: s.tick_ms,
            cycle_ms: s.cycle_ms,
            robot_name: cell.output.robot.clone(),
            program_variable: Some(0),
            motion_log: None,
            convention: ControllerConvention::default(),
            call_log: None,
            instance: None,
        }
    }
}

/// Why a controller could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The chain has no closed-form inverse.
    #[error("robot chain: {0}")]
    Ik(#[from] IkError),
    /// The motion log cannot be created.
    #[error("motion log {path}: {source}")]
    MotionLog {
        /// The path asked for.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The call log cannot be created.
    #[error("call log {path}: {source}")]
    CallLog {
        /// The path asked for.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A parameter is out of range.
    #[error("{what}: {why}")]
    Param {
        /// Which parameter.
        what: &'static str,
        /// What was expected.
        why: String,
    },
}

fn ms_to_ns(ms: f64) -> u64 {
    (ms * 1e6).round() as u64
}

/// A simulated controller. Cheap to clone (shared state).
#[derive(Clone)]
pub struct SimController {
    inner: Arc<Controller>,
}

impl SimController {
    /// Builds the controller, the arm at `config.home_rad`, at rest.
    pub fn new(config: SimConfig) -> Result<SimController, SimError> {
        let param = |what: &'static str, why: String| Err(SimError::Param { what, why });
        if !(config.speed_share.is_finite()
            && config.speed_share > 0.0
            && config.speed_share <= 1.0)
        {
            return param(
                "speed_share",
                format!("expected (0, 1], found {}", config.speed_share),
            );
        }
        if !(config.servo_delay_ms.is_finite() && config.servo_delay_ms >= 0.0) {
            return param(
                "servo_delay_ms",
                format!("expected >= 0, found {}", config.servo_delay_ms),
            );
        }
        if !(config.tick_ms.is_finite() && config.tick_ms >= 0.001) {
            return param(
                "tick_ms",
                format!("expected >= 0.001, found {}", config.tick_ms),
            );
        }
        if !(config.cycle_ms.is_finite() && config.cycle_ms >= 0.001) {
            return param(
                "cycle_ms",
                format!("expected >= 0.001, found {}", config.cycle_ms),
            );
        }
        if config
            .max_speed_rad_s
            .iter()
            .any(|v| !(v.is_finite() && *v > 0.0))
        {
            return param("max_speed_rad_s", "expected positive speeds".into());
        }
        if config.home_rad.iter().any(|v| !v.is_finite()) {
            return param("home_rad", "expected finite joint values".into());
        }
        if let Some(i) = config.convention.flip_joint
            && i >= JOINTS
        {
            return param(
                "convention.flip_joint",
                format!("expected a joint index below {JOINTS}, found {i}"),
            );
        }
        if let Some(i) = config.program_variable
            && i > controller::MAX_VARIABLE_INDEX
        {
            return param(
                "program_variable",
                format!("P{i} is beyond P{}", controller::MAX_VARIABLE_INDEX),
            );
        }
        let ik = RobotIk::new(config.chain.clone())?;
        let arm = ArmModel::new(
            ArmParams {
                max_speed_rad_s: config.max_speed_rad_s,
                speed_share: config.speed_share,
                servo_delay_ns: ms_to_ns(config.servo_delay_ms),
                tick_ns: ms_to_ns(config.tick_ms).max(1),
                cycle_ns: ms_to_ns(config.cycle_ms).max(1),
            },
            config.home_rad,
            0,
        );
        let motion_log = match &config.motion_log {
            Some(path) => Some(
                MotionLog::create(path).map_err(|source| SimError::MotionLog {
                    path: path.clone(),
                    source,
                })?,
            ),
            None => None,
        };
        let call_log = match &config.call_log {
            Some(path) => {
                Some(
                    call_log::CallLog::create(path).map_err(|source| SimError::CallLog {
                        path: path.clone(),
                        source,
                    })?,
                )
            }
            None => None,
        };
        let mut inner = Controller::new(
            ik,
            arm,
            config.robot_name,
            config.program_variable,
            Instant::now(),
            (motion_log, call_log),
            config.convention,
        );
        inner.instance = config.instance;
        Ok(SimController {
            inner: Arc::new(inner),
        })
    }

    /// Serves b-CAP over TCP (a thread per connection).
    pub fn serve_tcp(&self, addr: SocketAddr) -> std::io::Result<ServerHandle> {
        server::serve_tcp(self.inner.clone(), addr)
    }

    /// Serves b-CAP over UDP (one thread; a session per peer; retries from the cache).
    pub fn serve_udp(&self, addr: SocketAddr) -> std::io::Result<ServerHandle> {
        server::serve_udp(self.inner.clone(), addr)
    }

    /// The joints now, rad.
    pub fn joints(&self) -> [f64; JOINTS] {
        self.inner.lock().arm.q()
    }

    /// The goal the joints move toward now (after the servo delay), rad.
    pub fn goal_joints(&self) -> [f64; JOINTS] {
        self.inner.lock().arm.goal()
    }

    /// The joints now, rad, with the `CLOCK_MONOTONIC` time the model has reached (whole
    /// ticks, at most one tick before now): the arm's truth ([`truth`]).
    pub fn true_joints(&self) -> (u64, [f64; JOINTS]) {
        let mono = dynreg_runtime::now_ns();
        let model = self.inner.now_ns();
        // The model's clock is the epoch's Instant, which is CLOCK_MONOTONIC on Linux.
        let epoch_mono = mono.saturating_sub(model);
        let st = self.inner.lock();
        (epoch_mono + st.arm.time_ns(), st.arm.q())
    }

    /// The flange (chain end) pose now.
    pub fn flange_pose(&self) -> Option<Pose> {
        self.inner.ik.chain().fk(&self.joints()).ok()
    }

    /// The current P value (what @CURRENT_POSITION reads).
    pub fn current_p(&self) -> DensoP {
        let q = self.joints();
        self.inner.current_p_of(&q)
    }

    /// The slvChangeMode word in force (0 = not in slave mode).
    pub fn slave_mode(&self) -> i32 {
        self.inner.lock().slave_mode
    }

    /// Whether the motor is on.
    pub fn motor_on(&self) -> bool {
        self.inner.lock().motor_on
    }

    /// How many times `function` was called (any outcome).
    pub fn call_count(&self, function: FunctionId) -> u64 {
        self.inner.call_count(function)
    }

    /// How many times Robot_Execute ran `command` (case-insensitive).
    pub fn execute_count(&self, command: &str) -> u64 {
        self.inner.execute_count(command)
    }

    /// Controller cycles elapsed since start.
    pub fn cycles(&self) -> u64 {
        self.inner.lock().arm.cycles()
    }

    /// Makes the controller drop out of slave mode, as after a servo error (for tests and
    /// fault drills); the next slvMove is refused with E_ACCESSDENIED.
    pub fn force_leave_slave_mode(&self) {
        self.inner.force_leave_slave_mode();
    }

    /// A servo error, as a fault drill (SIGUSR2 to `dynreg-sim-rc8`): slave mode ends, the
    /// motors go off, the arm halts and an error is recorded (`GetCurErrorInfo`). The client
    /// keeps the arm; its next slvMove is E_ACCESSDENIED. Returns whether slave mode was on.
    pub fn servo_error(&self) -> bool {
        self.inner.servo_error()
    }

    /// The inverse kinematics in use.
    pub fn ik(&self) -> &RobotIk {
        &self.inner.ik
    }
}
