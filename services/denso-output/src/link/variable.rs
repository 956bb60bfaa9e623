//! The paper's way: the controller runs a PAC program looping `MOVE P, P0`; the link keeps
//! overwriting P0. The actual pose is `@CURRENT_POSITION` with the joints of `@CURRENT_ANGLE`.

use std::sync::Arc;

use dynreg_bcap::{Client, Handle};
use dynreg_kinematics::denso::DensoP;
use dynreg_messages::OutputMode;

use super::bcap_core::{BcapSettings, Core, Session};
use super::{
    ActualPose, Hold, LinkCommand, LinkError, LinkReply, LinkState, Outcome, PollEvent, RobotLink,
    Skip, p_from_view, q_from_view,
};

/// The variable link's settings.
#[derive(Debug, Clone)]
pub struct VariableSettings {
    /// The controller.
    pub bcap: BcapSettings,
    /// The P variable the program moves to (`P0`).
    pub variable: String,
    /// Read `@CURRENT_POSITION` every this many commands (>= 1).
    pub feedback_every: u32,
}

struct VarSession {
    client: Client,
    controller: Handle,
    target: Handle,
    robot: Handle,
    position: Handle,
    /// `@CURRENT_ANGLE`: the joints, read with every pose (the output vets joint space).
    angle: Handle,
    initial: Option<ActualPose>,
}

impl Session for VarSession {
    fn close(mut self) {
        let c = &mut self.client;
        let _ = c.variable_release(self.angle);
        let _ = c.variable_release(self.position);
        let _ = c.robot_release(self.robot);
        let _ = c.variable_release(self.target);
        let _ = c.controller_disconnect(self.controller);
        let _ = c.service_stop();
    }
}

/// Reads `@CURRENT_POSITION` through `h` and `@CURRENT_ANGLE` through `angle` as an actual
/// pose stamped `t_ns` (0: the position reply's arrival).
fn read_position(
    client: &mut Client,
    h: Handle,
    angle: Handle,
    t_ns: u64,
    step: &'static str,
) -> Result<ActualPose, LinkError> {
    // The replies are read where they lie (nothing allocated unless one is refused).
    let p = client
        .variable_get_value_view(h)
        .map_err(|source| LinkError::Call { step, source })?;
    let p = p_from_view(&p).ok_or_else(|| LinkError::BadReply {
        step,
        found: p.describe(),
    })?;
    let t_reply = client.last_timing().t_reply_ns;
    let angle_step = "Variable_GetValue(@CURRENT_ANGLE)";
    let j = client
        .variable_get_value_view(angle)
        .map_err(|source| LinkError::Call {
            step: angle_step,
            source,
        })?;
    let q_rad = q_from_view(&j);
    if q_rad.is_none() {
        return Err(LinkError::BadReply {
            step: angle_step,
            found: j.describe(),
        });
    }
    Ok(ActualPose {
        p,
        q_rad,
        t_ns: if t_ns != 0 { t_ns } else { t_reply },
    })
}

fn open(s: &VariableSettings) -> Result<VarSession, LinkError> {
    let (mut client, controller) = s.bcap.open_controller()?;
    let step = |step| move |source| LinkError::Connect { step, source };
    let target = client
        .controller_get_variable(controller, &s.variable, "")
        .map_err(step("Controller_GetVariable"))?;
    let robot = client
        .controller_get_robot(controller, &s.bcap.robot, "")
        .map_err(step("Controller_GetRobot"))?;
    let position = client
        .robot_get_variable(robot, "@CURRENT_POSITION", "")
        .map_err(step("Robot_GetVariable(@CURRENT_POSITION)"))?;
    let angle = client
        .robot_get_variable(robot, "@CURRENT_ANGLE", "")
        .map_err(step("Robot_GetVariable(@CURRENT_ANGLE)"))?;
    let t = (s.bcap.clock)();
    let here = read_position(
        &mut client,
        position,
        angle,
        t,
        "Variable_GetValue(@CURRENT_POSITION)",
    )?;
    // A hold at connect: the program's `MOVE P, P0` may be running with whatever P0 held
    // before (a previous session, a pendant edit); P0 = where the arm stands stops it there
    // until the first vetted command.
    client
        .variable_put_r8_array(target, &here.p.to_array())
        .map_err(step("Variable_PutValue (hold at connect)"))?;
    let initial = Some(here);
    Ok(VarSession {
        client,
        controller,
        target,
        robot,
        position,
        angle,
        initial,
    })
}

/// Overwrites the P variable per command (see the module doc of [`super`]).
pub struct VariableLink {
    core: Core<VarSession>,
    feedback_every: u64,
    sent: u64,
    actual: Option<ActualPose>,
    clock: fn() -> u64,
}

impl VariableLink {
    /// A link that connects when told to ([`RobotLink::connect`]).
    pub fn new(settings: VariableSettings) -> Self {
        let feedback_every = u64::from(settings.feedback_every.max(1));
        let s = settings.clone();
        let core = Core::new(&settings.bcap, Arc::new(move || open(&s)));
        Self {
            core,
            feedback_every,
            sent: 0,
            actual: None,
            clock: settings.bcap.clock,
        }
    }

    /// Failures since the last successful connect.
    pub fn failures(&self) -> u32 {
        self.core.reconnect().failures()
    }
}

impl RobotLink for VariableLink {
    fn mode(&self) -> OutputMode {
        OutputMode::Variable
    }

    fn state(&self) -> LinkState {
        self.core.state()
    }

    fn connect(&mut self, now_ns: u64) -> Result<(), LinkError> {
        self.core.connect(now_ns);
        Ok(())
    }

    fn send(&mut self, cmd: &LinkCommand, now_ns: u64) -> Result<Outcome, LinkError> {
        let up_since = self.core.up_since_ns();
        let Some(s) = self.core.session() else {
            return Ok(Outcome::Skipped(Skip::NotConnected));
        };
        if cmd.t_cmd_ns <= up_since {
            return Ok(Outcome::Skipped(Skip::Stale));
        }
        if let Err(source) = s.client.variable_put_r8_array(s.target, &cmd.p.to_array()) {
            self.core.fail(now_ns);
            return Err(LinkError::Call {
                step: "Variable_PutValue",
                source,
            });
        }
        let timing = s.client.last_timing();
        self.sent += 1;
        let mut actual = None;
        if self.sent.is_multiple_of(self.feedback_every) {
            let t = timing.t_reply_ns.max(timing.t_sent_ns);
            match read_position(
                &mut s.client,
                s.position,
                s.angle,
                t,
                "Variable_GetValue(@CURRENT_POSITION)",
            ) {
                Ok(a) => {
                    actual = Some(a);
                    self.actual = actual;
                }
                Err(e) => {
                    self.core.fail(now_ns);
                    return Err(e);
                }
            }
        }
        Ok(Outcome::Sent(LinkReply {
            count: cmd.count,
            t_sent_ns: timing.t_sent_ns,
            t_ack_ns: timing.t_reply_ns,
            hresult: dynreg_bcap::Hresult::S_OK,
            actual,
        }))
    }

    fn poll(&mut self, now_ns: u64) -> Result<PollEvent, LinkError> {
        let ev = self.core.poll(now_ns)?;
        if ev == PollEvent::Connected
            && let Some(s) = self.core.session()
            && let Some(a) = s.initial.take()
        {
            self.actual = Some(a);
        }
        Ok(ev)
    }

    fn next_wake_ns(&self) -> Option<u64> {
        self.core.next_wake_ns()
    }

    fn actual(&self) -> Option<ActualPose> {
        self.actual
    }

    fn read_actual(&mut self, now_ns: u64) -> Result<Option<ActualPose>, LinkError> {
        let clock = self.clock;
        let Some(s) = self.core.session() else {
            return Ok(None);
        };
        let step = "Variable_GetValue(@CURRENT_POSITION)";
        match read_position(&mut s.client, s.position, s.angle, 0, step) {
            Ok(mut a) => {
                if a.t_ns == 0 {
                    a.t_ns = clock();
                }
                self.actual = Some(a);
                Ok(Some(a))
            }
            Err(e) => {
                self.core.fail(now_ns);
                Err(e)
            }
        }
    }

    fn final_hold(&mut self, p: Option<&DensoP>, now_ns: u64) -> Result<Hold, LinkError> {
        let Some(s) = self.core.session() else {
            return Ok(Hold::NotConnected);
        };
        let Some(p) = p else {
            return Ok(Hold::NoPose);
        };
        // P0 = the pose to stay at: the program's `MOVE P, P0` goes there and stops.
        if let Err(source) = s.client.variable_put_r8_array(s.target, &p.to_array()) {
            self.core.fail(now_ns);
            return Err(LinkError::Call {
                step: "Variable_PutValue (final hold)",
                source,
            });
        }
        let timing = s.client.last_timing();
        Ok(Hold::Written(LinkReply {
            count: 0,
            t_sent_ns: timing.t_sent_ns,
            t_ack_ns: timing.t_reply_ns,
            hresult: dynreg_bcap::Hresult::S_OK,
            actual: None,
        }))
    }

    fn hold_off(&mut self, on: bool) {
        self.core.hold_off(on);
    }

    fn held_off(&self) -> bool {
        self.core.held_off()
    }

    fn shutdown(&mut self) {
        self.core.shutdown();
    }
}
