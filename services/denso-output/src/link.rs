//! Links to the robot: what the output process drives every cycle (pure library, no IPC).
//!
//! A [`RobotLink`] is told every command ([`RobotLink::send`]) and polled between commands
//! ([`RobotLink::poll`], at the latest by [`RobotLink::next_wake_ns`]); neither blocks on
//! connecting: the b-CAP links connect on a background thread and report the outcome through
//! `poll`. Implementations:
//! - [`NullLink`]: no robot; stamps `t_sent`, mirrors the command as the actual pose (starting
//!   at the robot's home pose);
//! - [`VariableLink`]: the seed paper's way: Controller_GetVariable("P0") once, then
//!   Variable_PutValue(X, Y, Z, RX, RY, RZ, FIG) per command while the controller's PAC program
//!   loops `MOVE P, P0`; the actual pose is read from `@CURRENT_POSITION` every
//!   `feedback_every`-th command;
//! - [`SlaveLink`]: b-CAP slave mode: Motor on, TakeArm, slvChangeMode, then slvMove on the
//!   controller's cycle (8 ms) with the NEWEST command (commands arriving every 2 ms are kept,
//!   only the newest is sent when a cycle is due); the actual pose comes in the slvMove reply.
//!
//! # Faults
//! A lost connection, a timeout or a controller error makes `send`/`poll` return a
//! [`LinkError`] once (the process publishes the fault); the link then stops commanding,
//! drops the connection and reconnects with exponential backoff ([`Reconnect`]). After every
//! (re)connect the link sends nothing until a command newer than the connection arrives
//! ([`LinkCommand::t_cmd_ns`] later than the moment the link came up): a target queued before
//! or during the outage is never sent ([`Skip::Stale`]).

mod bcap_core;
mod null;
mod reconnect;
mod slave;
mod variable;

use std::net::{SocketAddr, ToSocketAddrs};
use std::time::Duration;

use dynreg_bcap::{BcapError, FunctionId, Hresult, Transport, VariantView};
use dynreg_config::output::{OutputConfig, OutputTransport};
use dynreg_kinematics::denso::DensoP;
use dynreg_messages::{OutputMode, OutputStatus};

pub use bcap_core::BcapSettings;
pub use null::NullLink;
pub use reconnect::Reconnect;
pub use slave::{SlaveLink, SlaveSettings};
pub use variable::{VariableLink, VariableSettings};

/// Joints of the robot.
pub const JOINTS: usize = 6;

/// One command for the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkCommand {
    /// The flange target as a DENSO P value (FIG of the checked IK branch, or −1).
    pub p: DensoP,
    /// The joints of the checked inverse-kinematics solution, rad (DENSO's J convention);
    /// slave mode with J-type poses sends these.
    pub q_rad: [f64; JOINTS],
    /// The gate's command count (what the reply answers).
    pub count: u64,
    /// When the command was made (monotonic ns, the same clock as `now_ns`), e.g. the gate's
    /// send time: the stale-target rule compares it with the time the link came up.
    pub t_cmd_ns: u64,
}

/// The robot's actual pose, read back (or mirrored by the null link).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActualPose {
    /// As a P value.
    pub p: DensoP,
    /// The joints, rad, when the reply carries them.
    pub q_rad: Option<[f64; JOINTS]>,
    /// When it was read (monotonic ns).
    pub t_ns: u64,
}

/// What a sent command got back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkReply {
    /// The command count this answers.
    pub count: u64,
    /// When the command was handed to the socket (monotonic ns).
    pub t_sent_ns: u64,
    /// When the controller's reply arrived (0 when none, e.g. the null link).
    pub t_ack_ns: u64,
    /// The controller's HRESULT (S_OK, or a tolerated success code).
    pub hresult: Hresult,
    /// The actual pose, when this exchange read it.
    pub actual: Option<ActualPose>,
}

/// Why a command was not sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Skip {
    /// Not connected (connecting, or waiting to reconnect).
    NotConnected,
    /// Older than the current connection: never sent after a (re)connect.
    Stale,
}

/// What [`RobotLink::send`] did with a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// Sent; the reply.
    Sent(LinkReply),
    /// Kept as the newest command; it goes out when the controller cycle is due (slave mode),
    /// from [`RobotLink::poll`] or a later `send`.
    Deferred,
    /// Not sent.
    Skipped(Skip),
}

/// What [`RobotLink::poll`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PollEvent {
    /// Nothing to report.
    Idle,
    /// The link came up (first connect or a reconnect).
    Connected,
    /// A deferred command was sent (slave mode); the reply.
    Sent(LinkReply),
}

/// What [`RobotLink::final_hold`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Hold {
    /// The hold pose was written (variable mode: P0; the null link: mirrored); the reply.
    Written(LinkReply),
    /// The link holds by leaving: [`RobotLink::shutdown`] takes the controller out of slave
    /// mode, which halts the arm where it is.
    OnShutdown,
    /// Not connected: nothing can be written (the controller keeps the last target it got,
    /// which was vetted).
    NotConnected,
    /// Connected, but no pose is known to hold at (nothing sent, no actual pose read back):
    /// nothing written.
    NoPose,
}

/// The link's connection state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// Not started, or shut down.
    Idle,
    /// A connection attempt is running.
    Connecting,
    /// Waiting for the next reconnect attempt after a failure.
    Backoff,
    /// Connected and commanding.
    Up,
}

impl LinkState {
    /// The wire status for feedback and heartbeats.
    pub fn status(self) -> OutputStatus {
        match self {
            LinkState::Idle => OutputStatus::Idle,
            LinkState::Connecting | LinkState::Backoff => OutputStatus::Connecting,
            LinkState::Up => OutputStatus::Ok,
        }
    }
}

/// A link failure (reported once; the link then reconnects by itself).
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The configured address cannot be resolved.
    #[error("controller address `{address}`: {why}")]
    Address {
        /// As configured.
        address: String,
        /// Why.
        why: String,
    },
    /// A connection attempt failed at `step`.
    #[error("connecting to the controller, {step}: {source}")]
    Connect {
        /// Which step (`Controller_Connect`, `TakeArm`, ...).
        step: &'static str,
        /// The b-CAP error.
        source: BcapError,
    },
    /// A call while commanding failed.
    #[error("{step}: {source}")]
    Call {
        /// Which call (`Variable_PutValue`, `slvMove`, ...).
        step: &'static str,
        /// The b-CAP error.
        source: BcapError,
    },
    /// The controller left slave mode by itself (slvGetMode reported `mode`).
    #[error("the controller left slave mode (slvGetMode = 0x{mode:X}) after {source}")]
    SlaveModeLost {
        /// What slvGetMode said.
        mode: i32,
        /// The error that revealed it.
        source: BcapError,
    },
    /// A reply carried something the link cannot use.
    #[error("{step}: unexpected reply: {found}")]
    BadReply {
        /// Which call.
        step: &'static str,
        /// What came.
        found: String,
    },
    /// The background connection thread ended without an answer.
    #[error("the connection thread ended unexpectedly")]
    ConnectorGone,
}

impl LinkError {
    /// The HRESULT behind the error, when the controller (or the local UDP limit) gave one.
    pub fn hresult(&self) -> Option<Hresult> {
        match self {
            LinkError::Connect { source, .. }
            | LinkError::Call { source, .. }
            | LinkError::SlaveModeLost { source, .. } => source.hresult(),
            _ => None,
        }
    }

    /// The wire status: a controller's refusal, or a lost link.
    pub fn status(&self) -> OutputStatus {
        match self {
            LinkError::Connect { source, .. } | LinkError::Call { source, .. }
                if matches!(source, BcapError::Controller { .. }) =>
            {
                OutputStatus::ControllerError
            }
            LinkError::SlaveModeLost { .. } | LinkError::BadReply { .. } => {
                OutputStatus::ControllerError
            }
            _ => OutputStatus::LinkLost,
        }
    }

    /// The b-CAP function that failed, when known.
    pub fn function(&self) -> Option<FunctionId> {
        match self {
            LinkError::Connect { source, .. }
            | LinkError::Call { source, .. }
            | LinkError::SlaveModeLost { source, .. } => source.function(),
            _ => None,
        }
    }
}

/// What the output process drives.
pub trait RobotLink: Send {
    /// Which mode this link implements.
    fn mode(&self) -> OutputMode;
    /// The connection state.
    fn state(&self) -> LinkState;
    /// Starts connecting (returns at once; the outcome comes through [`RobotLink::poll`]).
    /// Calling it while connected or connecting does nothing.
    fn connect(&mut self, now_ns: u64) -> Result<(), LinkError>;
    /// Tells the link the newest command. Sends it now (variable mode, null), keeps it for the
    /// next due controller cycle (slave mode), or skips it (not connected, stale). On a
    /// failure the link drops the connection and schedules a reconnect.
    fn send(&mut self, cmd: &LinkCommand, now_ns: u64) -> Result<Outcome, LinkError>;
    /// Progresses the connection (finishes or starts an attempt when due) and sends a due
    /// deferred command. Call it whenever the process wakes, and by `next_wake_ns`.
    fn poll(&mut self, now_ns: u64) -> Result<PollEvent, LinkError>;
    /// When the link next needs a `poll` (a reconnect attempt or a controller cycle), if ever.
    fn next_wake_ns(&self) -> Option<u64>;
    /// The last actual pose known.
    fn actual(&self) -> Option<ActualPose>;
    /// Reads the robot's actual pose back now (a read only: moves nothing) and returns it
    /// (also what [`RobotLink::actual`] gives from then on). `Ok(None)` when not connected.
    /// The output calls it when the last actual pose is older than `output.actual_refresh_ms`
    /// (nothing commanded). On a failure the link drops the connection and reconnects.
    fn read_actual(&mut self, now_ns: u64) -> Result<Option<ActualPose>, LinkError>;
    /// Forgets a deferred command (slave mode): the output refused a newer one, so nothing
    /// older may go out after the refusal. Other links defer nothing.
    fn discard_pending(&mut self) {}
    /// After a controller error the output holds the link off (`true`): no connection
    /// attempt starts (nothing reconnects, turns the motors on or enters slave mode) until
    /// it is released (`false`) once the gate has seen the error. The null link has no
    /// controller.
    fn hold_off(&mut self, _on: bool) {}
    /// Whether the link is held off (see [`RobotLink::hold_off`]).
    fn held_off(&self) -> bool {
        false
    }
    /// Commands a hold on the wire before the output exits: the robot is to stay at `p`
    /// (the output's reference pose, or `None` when it has none). Call before
    /// [`RobotLink::shutdown`].
    fn final_hold(&mut self, p: Option<&DensoP>, now_ns: u64) -> Result<Hold, LinkError>;
    /// Leaves cleanly (slave mode off, GiveArm, releases, Service_Stop: best effort) and stops.
    fn shutdown(&mut self);
}

/// Resolves `host:port` (first address).
pub(crate) fn resolve(address: &str) -> Result<SocketAddr, LinkError> {
    let err = |why: String| LinkError::Address {
        address: address.to_owned(),
        why,
    };
    let mut addrs = address.to_socket_addrs().map_err(|e| err(e.to_string()))?;
    addrs
        .next()
        .ok_or_else(|| err("resolves to no address".into()))
}

/// Builds the configured link for the set `instance`. `home` is the robot's start pose (the
/// null link reports it until the first command).
pub fn from_config(cfg: &OutputConfig, instance: &str, home: ActualPose) -> Box<dyn RobotLink> {
    let mut bcap = BcapSettings::from_config(cfg);
    if cfg.simulated_controller() {
        bcap.controller_name = format!("{}{instance}", dynreg_bcap::DYNREG_SET_NAME_PREFIX);
    }
    match cfg.mode.0 {
        OutputMode::Null => Box::new(NullLink::new(home)),
        OutputMode::Variable => Box::new(VariableLink::new(VariableSettings {
            bcap,
            variable: cfg.variable.clone(),
            feedback_every: cfg.feedback_every.max(1),
        })),
        OutputMode::Slave => Box::new(SlaveLink::new(SlaveSettings {
            bcap,
            mode_word: cfg.slave_mode as i32,
            cycle: Duration::from_millis(u64::from(cfg.slave_cycle_ms)),
            slave_timeout: cfg
                .slave_timeout_ms
                .map(|ms| Duration::from_millis(u64::from(ms))),
        })),
    }
}

impl BcapSettings {
    /// The b-CAP part of `[output]`.
    pub fn from_config(cfg: &OutputConfig) -> BcapSettings {
        BcapSettings {
            address: cfg.address.clone(),
            transport: match cfg.transport {
                OutputTransport::Tcp => Transport::Tcp,
                OutputTransport::Udp => Transport::Udp,
            },
            timeout: Duration::from_millis(u64::from(cfg.timeout_ms)),
            udp_tries: cfg.udp_tries,
            controller_name: String::new(),
            provider: cfg.provider.clone(),
            machine: cfg.machine.clone(),
            connect_option: cfg.connect_option.clone(),
            robot: cfg.robot.clone(),
            reconnect_min: Duration::from_millis(u64::from(cfg.reconnect_min_ms)),
            reconnect_max: Duration::from_millis(u64::from(cfg.reconnect_max_ms)),
            clock: dynreg_bb::clock::now_ns,
        }
    }
}

/// A P value from a reply's 7 (or more) numbers.
pub(crate) fn p_from_values(v: &[f64]) -> Option<DensoP> {
    if v.len() < 6 || v.iter().take(7).any(|x| !x.is_finite()) {
        return None;
    }
    Some(DensoP {
        x_mm: v[0],
        y_mm: v[1],
        z_mm: v[2],
        rx_deg: v[3],
        ry_deg: v[4],
        rz_deg: v[5],
        fig: v.get(6).map_or(-1, |f| f.round() as i32),
    })
}

/// The numbers of a reply's value as [`dynreg_bcap::Variant::as_f64_vec`] reads them, the
/// first 8 kept (a P value has 7, a J value 8): read in place, nothing allocated.
fn reply_values(v: &VariantView<'_>) -> Option<([f64; 8], usize)> {
    v.f64_prefix::<8>()
}

/// [`p_from_values`] of a reply's value (what the owned path read through `as_f64_vec`:
/// it looks at the first 7 numbers and the count only).
pub(crate) fn p_from_view(v: &VariantView<'_>) -> Option<DensoP> {
    let (values, n) = reply_values(v)?;
    p_from_values(&values[..n.min(values.len())])
}

/// [`q_from_degrees`] of a reply's value (the first 6 numbers and the count only).
pub(crate) fn q_from_view(v: &VariantView<'_>) -> Option<[f64; JOINTS]> {
    let (values, n) = reply_values(v)?;
    q_from_degrees(&values[..n.min(values.len())])
}

/// Joints (rad) from a reply's J values (degrees, 6 or more).
pub(crate) fn q_from_degrees(v: &[f64]) -> Option<[f64; JOINTS]> {
    if v.len() < JOINTS || v.iter().take(JOINTS).any(|x| !x.is_finite()) {
        return None;
    }
    let mut q = [0.0; JOINTS];
    for (o, d) in q.iter_mut().zip(v) {
        *o = d.to_radians();
    }
    Some(q)
}
