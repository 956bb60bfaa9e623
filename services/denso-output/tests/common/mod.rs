//! A scripted [`RobotLink`] and a mock clock for the stage's tests: no controller, no IPC.
//! The link records every wire action, so a test can check what would have reached the
//! robot.
#![allow(dead_code)]

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, LazyLock};

use dynreg_bcap::Hresult;
use dynreg_config::CellConfig;
use dynreg_config::gate::GateConfig;
use dynreg_config::output::OutputConfig;
use dynreg_denso_output::link::{
    ActualPose, Hold, LinkCommand, LinkError, LinkReply, LinkState, Outcome, PollEvent, RobotLink,
    Skip,
};
use dynreg_denso_output::stage::{OutputSettings, OutputStage, StageOutput};
use dynreg_denso_output::vet::{ArmModel, VetLimits};
use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::{DensoP, denso_p_to_pose, pose_to_denso_p};
use dynreg_kinematics::ik::{IkSolution, RobotIk};
use dynreg_kinematics::pose::{self, from_translation_xyz_fixed_deg};
use dynreg_messages::{Command, Feedback, OutputMode};

pub const MS: u64 = 1_000_000;

/// A monotonic clock the test moves.
#[derive(Debug, Clone, Default)]
pub struct MockClock(Arc<AtomicU64>);

impl MockClock {
    pub fn at(t_ns: u64) -> MockClock {
        MockClock(Arc::new(AtomicU64::new(t_ns)))
    }
    pub fn now(&self) -> u64 {
        self.0.load(Ordering::SeqCst)
    }
    pub fn advance(&self, ns: u64) {
        self.0.fetch_add(ns, Ordering::SeqCst);
    }
    pub fn reader(&self) -> impl Fn() -> u64 + use<> {
        let c = self.0.clone();
        move || c.load(Ordering::SeqCst)
    }
}

/// What reached the (fake) wire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wire {
    /// A command: the P value (and joints) the robot got.
    Sent { cmd: LinkCommand, t_ns: u64 },
    /// The final hold.
    Hold { p: DensoP, t_ns: u64 },
}

/// A link whose connection, actual pose and failures the test scripts.
#[derive(Debug)]
pub struct FakeLink {
    pub clock: MockClock,
    pub state: LinkState,
    pub actual: Option<ActualPose>,
    pub wire: Vec<Wire>,
    /// The next poll reports Connected with this actual pose (None: no pose read).
    pub reconnect: Option<Option<DensoP>>,
    /// Slave-like: `send` defers, the next `poll` sends.
    pub deferring: bool,
    pub pending: Option<LinkCommand>,
    /// The next `send` fails (the link drops).
    pub fail_next_send: bool,
    /// Sends make the actual pose follow (the null link's mirror).
    pub mirror: bool,
    /// How the final hold behaves: `true` = written (variable), `false` = on shutdown (slave).
    pub hold_writes: bool,
    pub reads: u64,
    pub up_since_ns: u64,
    pub shut_down: bool,
    /// The next `send` fails with a controller error (the controller left slave mode).
    pub controller_error_next_send: bool,
    /// The output holds the link off: no reconnect while set.
    pub held_off: bool,
}

impl FakeLink {
    /// A link that is up at once with the robot at `actual`.
    pub fn up_at(clock: &MockClock, actual: &DensoP) -> FakeLink {
        FakeLink {
            clock: clock.clone(),
            state: LinkState::Idle,
            actual: Some(ActualPose {
                p: *actual,
                q_rad: None,
                t_ns: clock.now(),
            }),
            wire: Vec::new(),
            reconnect: None,
            deferring: false,
            pending: None,
            fail_next_send: false,
            mirror: false,
            hold_writes: true,
            reads: 0,
            up_since_ns: 0,
            shut_down: false,
            controller_error_next_send: false,
            held_off: false,
        }
    }

    /// The connection drops (as after a timeout).
    pub fn drop_link(&mut self) {
        self.state = LinkState::Backoff;
        self.pending = None;
    }

    /// The next poll reconnects, the robot found at `actual` (None: not read).
    pub fn reconnect_at(&mut self, actual: Option<DensoP>) {
        self.reconnect = Some(actual);
    }

    /// The poses that reached the wire, in order.
    pub fn sent(&self) -> Vec<LinkCommand> {
        self.wire
            .iter()
            .filter_map(|w| match w {
                Wire::Sent { cmd, .. } => Some(*cmd),
                _ => None,
            })
            .collect()
    }

    fn reply(&mut self, cmd: &LinkCommand) -> LinkReply {
        let t = self.clock.now();
        self.wire.push(Wire::Sent { cmd: *cmd, t_ns: t });
        if self.mirror {
            self.actual = Some(ActualPose {
                p: cmd.p,
                q_rad: Some(cmd.q_rad),
                t_ns: t,
            });
        }
        LinkReply {
            count: cmd.count,
            t_sent_ns: t,
            t_ack_ns: t,
            hresult: Hresult::S_OK,
            actual: if self.mirror { self.actual } else { None },
        }
    }
}

impl RobotLink for FakeLink {
    fn mode(&self) -> OutputMode {
        OutputMode::Variable
    }
    fn state(&self) -> LinkState {
        self.state
    }
    fn connect(&mut self, now_ns: u64) -> Result<(), LinkError> {
        if self.state == LinkState::Idle {
            self.state = LinkState::Up;
            self.up_since_ns = now_ns;
        }
        Ok(())
    }
    fn send(&mut self, cmd: &LinkCommand, _now_ns: u64) -> Result<Outcome, LinkError> {
        self.pending = None;
        if self.state != LinkState::Up {
            return Ok(Outcome::Skipped(Skip::NotConnected));
        }
        if cmd.t_cmd_ns <= self.up_since_ns {
            return Ok(Outcome::Skipped(Skip::Stale));
        }
        if self.fail_next_send {
            self.fail_next_send = false;
            self.state = LinkState::Backoff;
            return Err(LinkError::ConnectorGone);
        }
        if self.controller_error_next_send {
            self.controller_error_next_send = false;
            self.state = LinkState::Backoff;
            return Err(LinkError::BadReply {
                step: "slvMove",
                found: "slave mode left".into(),
            });
        }
        if self.deferring {
            self.pending = Some(*cmd);
            return Ok(Outcome::Deferred);
        }
        Ok(Outcome::Sent(self.reply(cmd)))
    }
    fn poll(&mut self, now_ns: u64) -> Result<PollEvent, LinkError> {
        if !self.held_off
            && let Some(actual) = self.reconnect.take()
        {
            self.state = LinkState::Up;
            self.up_since_ns = now_ns;
            self.actual = actual.map(|p| ActualPose {
                p,
                q_rad: None,
                t_ns: now_ns,
            });
            return Ok(PollEvent::Connected);
        }
        if self.state == LinkState::Up
            && let Some(cmd) = self.pending.take()
        {
            return Ok(PollEvent::Sent(self.reply(&cmd)));
        }
        Ok(PollEvent::Idle)
    }
    fn next_wake_ns(&self) -> Option<u64> {
        None
    }
    fn actual(&self) -> Option<ActualPose> {
        self.actual
    }
    fn read_actual(&mut self, _now_ns: u64) -> Result<Option<ActualPose>, LinkError> {
        if self.state != LinkState::Up {
            return Ok(None);
        }
        self.reads += 1;
        if let Some(a) = &mut self.actual {
            a.t_ns = self.clock.now();
        }
        Ok(self.actual)
    }
    fn discard_pending(&mut self) {
        self.pending = None;
    }
    fn hold_off(&mut self, on: bool) {
        self.held_off = on;
    }
    fn held_off(&self) -> bool {
        self.held_off
    }
    fn final_hold(&mut self, p: Option<&DensoP>, _now_ns: u64) -> Result<Hold, LinkError> {
        if self.state != LinkState::Up {
            return Ok(Hold::NotConnected);
        }
        if !self.hold_writes {
            return Ok(Hold::OnShutdown);
        }
        let Some(p) = p else {
            return Ok(Hold::NoPose);
        };
        let t = self.clock.now();
        self.wire.push(Wire::Hold { p: *p, t_ns: t });
        Ok(Hold::Written(LinkReply {
            count: 0,
            t_sent_ns: t,
            t_ack_ns: t,
            hresult: Hresult::S_OK,
            actual: None,
        }))
    }
    fn shutdown(&mut self) {
        self.state = LinkState::Idle;
        self.shut_down = true;
    }
}

/// The shipped limits (gate defaults: 1 mm, 1°, 50 mm/s, 30°/s; 20 ms age; 50 ms refresh).
pub fn settings() -> OutputSettings {
    let gate = GateConfig::default();
    let output = OutputConfig::default();
    OutputSettings {
        mode: OutputMode::Variable,
        limits: VetLimits::from_config(&gate, &output),
        actual_refresh_ns: u64::from(output.actual_refresh_ms) * MS,
        arm: arm(),
    }
}

/// The shipped robot's joint space (P values sent, not joints).
pub fn arm() -> ArmModel {
    let cell = cell();
    ArmModel {
        ik: RobotIk::new(cell.robot_chain()).unwrap(),
        sends_joints: false,
        home_q: cell.robot_home_rad(),
    }
}

static JOINTS_AT_START: LazyLock<IkSolution> = LazyLock::new(|| {
    let cell = cell();
    let ik = RobotIk::new(cell.robot_chain()).unwrap();
    let s = ik
        .solve_nearest(&at(0.0, 0.0), &cell.robot_home_rad())
        .unwrap();
    assert!(s.within_limits);
    s
});

/// The arm's FIG around the start pose [`at`]`(0, 0)`.
pub fn fig() -> i32 {
    JOINTS_AT_START.fig
}

/// The arm's joints at `pose` (near the start pose, in its figure).
pub fn joints_at(pose: &Pose) -> [f64; 6] {
    let ik = RobotIk::new(cell().robot_chain()).unwrap();
    ik.solve_fig(pose, fig(), &JOINTS_AT_START.q).unwrap().q
}

pub fn cell() -> CellConfig {
    static CELL: LazyLock<CellConfig> = LazyLock::new(|| {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
        CellConfig::load(&path).unwrap()
    });
    CELL.clone()
}

/// A flange pose `x` mm along X and `rz` degrees about Z from a fixed start (inside the
/// shipped envelope, reachable in one figure around it).
pub fn at(x: f64, rz_deg: f64) -> Pose {
    from_translation_xyz_fixed_deg([700.0 + x, 0.0, 500.0], [180.0, 0.0, rz_deg])
}

pub fn p_at(x: f64, rz_deg: f64) -> DensoP {
    pose_to_denso_p(&at(x, rz_deg), fig())
}

/// A motion-allowed command to `pose`, stamped by the gate at `t_gate_send_ns`, with the
/// arm's FIG and the joints of that figure (as the gate sends them).
pub fn command(pose: &Pose, count: u64, t_gate_send_ns: u64) -> Command {
    let p = pose_to_denso_p(pose, fig());
    let q = if pose.translation.vector.iter().all(|v| v.is_finite()) {
        RobotIk::new(cell().robot_chain())
            .unwrap()
            .solve_fig(pose, fig(), &JOINTS_AT_START.q)
            .map_or([0.0; 6], |s| s.q)
    } else {
        [0.0; 6]
    };
    let mut c = Command {
        motion_allowed: 1,
        T_D0_D6: pose::to_rows(pose),
        p_denso: [p.x_mm, p.y_mm, p.z_mm, p.rx_deg, p.ry_deg, p.rz_deg],
        fig: fig(),
        q_robot_rad: q,
        command_count: count,
        ..Command::default()
    };
    c.header.seq = count;
    c.header.session = 7;
    c.header.timeline.t_gate_send_ns = t_gate_send_ns;
    c
}

pub fn pose_of(p: &DensoP) -> Pose {
    denso_p_to_pose(p).unwrap()
}

pub fn reference_of(fb: &Feedback) -> Option<Pose> {
    (fb.reference_valid != 0).then(|| pose::from_rows(&fb.T_D0_D6_reference).unwrap())
}

/// A stage, a link up with the robot at `actual`, and the clock at 1 s.
pub fn started(actual: &DensoP) -> (OutputStage, FakeLink, MockClock, StageOutput) {
    let clock = MockClock::at(1000 * MS);
    let mut link = FakeLink::up_at(&clock, actual);
    let mut stage = OutputStage::new(settings());
    let mut out = StageOutput::default();
    stage.start(&mut link, &clock.reader(), &mut out);
    (stage, link, clock, out)
}

/// One wake-up with `batch`: on_wake, on_commands, on_idle.
pub fn wake(
    stage: &mut OutputStage,
    link: &mut FakeLink,
    clock: &MockClock,
    batch: &[Command],
    out: &mut StageOutput,
) {
    let read = clock.reader();
    stage.on_wake(link, &read, out);
    stage.on_commands(link, batch, &read, out);
    stage.on_idle(link, &read, out);
}
