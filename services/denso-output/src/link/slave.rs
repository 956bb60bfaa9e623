//! b-CAP slave mode: slvMove once per controller cycle with the newest command.

use std::sync::Arc;
use std::time::Duration;

use dynreg_bcap::variant::vt;
use dynreg_bcap::{Arg, BcapError, Client, Handle, Hresult, Variant, VariantView};
use dynreg_kinematics::denso::DensoP;
use dynreg_messages::OutputMode;

use super::bcap_core::{BcapSettings, Core, Session};
use super::{
    ActualPose, Hold, LinkCommand, LinkError, LinkReply, LinkState, Outcome, PollEvent, RobotLink,
    Skip, p_from_values, p_from_view, q_from_degrees, q_from_view,
};

/// slvRecvFormat asked for: P and J values (pose codes 4), no timestamp.
const RECV_FORMAT_P_AND_J: i32 = 4;

/// The slave link's settings.
#[derive(Debug, Clone)]
pub struct SlaveSettings {
    /// The controller.
    pub bcap: BcapSettings,
    /// The slvChangeMode word: 0x000/0x100/0x200 plus pose type 1 (P) or 2 (J).
    pub mode_word: i32,
    /// The controller cycle (8 ms on RC8/RC9): at most one slvMove per cycle.
    pub cycle: Duration,
    /// Per-call timeout in slave mode; None = DENSO's driver's (16 ms with 0x200, else 8 ms).
    pub slave_timeout: Option<Duration>,
}

struct SlvSession {
    client: Client,
    controller: Handle,
    robot: Handle,
    /// `@CURRENT_POSITION`, kept for reading the pose back while nothing is commanded.
    position: Handle,
    /// `@CURRENT_ANGLE`, read with it: the joints (the output vets joint space).
    angle: Handle,
    initial: Option<ActualPose>,
}

impl Session for SlvSession {
    fn close(mut self) {
        let (c, r) = (&mut self.client, self.robot);
        c.set_timeout(Duration::from_millis(500));
        let _ = c.robot_execute(r, "slvChangeMode", Variant::I4(0));
        let _ = c.robot_execute(r, "GiveArm", Variant::Empty);
        let _ = c.variable_release(self.angle);
        let _ = c.variable_release(self.position);
        let _ = c.robot_release(r);
        let _ = c.controller_disconnect(self.controller);
        let _ = c.service_stop();
    }
}

fn open(s: &SlaveSettings) -> Result<SlvSession, LinkError> {
    let (mut client, controller) = s.bcap.open_controller()?;
    let step = |step| move |source| LinkError::Connect { step, source };
    let robot = client
        .controller_get_robot(controller, &s.bcap.robot, "")
        .map_err(step("Controller_GetRobot"))?;
    // The pose before entering slave mode (the controller's own view).
    let h = client
        .robot_get_variable(robot, "@CURRENT_POSITION", "")
        .map_err(step("Robot_GetVariable(@CURRENT_POSITION)"))?;
    let v = client
        .variable_get_value(h)
        .map_err(step("Variable_GetValue(@CURRENT_POSITION)"))?;
    let t_read = (s.bcap.clock)();
    let angle = client
        .robot_get_variable(robot, "@CURRENT_ANGLE", "")
        .map_err(step("Robot_GetVariable(@CURRENT_ANGLE)"))?;
    let j = client
        .variable_get_value(angle)
        .map_err(step("Variable_GetValue(@CURRENT_ANGLE)"))?;
    let q_rad = j.as_f64_vec().and_then(|vals| q_from_degrees(&vals));
    let initial = v
        .as_f64_vec()
        .and_then(|vals| p_from_values(&vals))
        .map(|p| ActualPose {
            p,
            q_rad,
            t_ns: t_read,
        });
    let exec = |c: &mut Client, cmd: &'static str, param: Variant| {
        c.robot_execute(robot, cmd, param)
            .map(|_| ())
            .map_err(step(cmd))
    };
    exec(&mut client, "Motor", Variant::I4Array(vec![1, 0]))?;
    exec(&mut client, "slvSendFormat", Variant::I4(0))?;
    exec(
        &mut client,
        "slvRecvFormat",
        Variant::I4(RECV_FORMAT_P_AND_J),
    )?;
    exec(&mut client, "TakeArm", Variant::I4Array(vec![0, 1]))?;
    exec(&mut client, "slvChangeMode", Variant::I4(s.mode_word))?;
    client.set_timeout(
        s.slave_timeout
            .unwrap_or_else(|| dynreg_bcap::slave_timeout(s.mode_word)),
    );
    Ok(SlvSession {
        client,
        controller,
        robot,
        position: h,
        angle,
        initial,
    })
}

/// The actual pose in a slvMove reply: `[P, J]` as a VARIANT array (what the link asks for),
/// or a bare R8 array of a P (7) value; read where it lies, stamped later.
fn parse_reply(v: &VariantView<'_>) -> Option<ActualPose> {
    match *v {
        VariantView::VariantArray { .. } => {
            let mut parts = v.elements();
            let p = p_from_view(&parts.next()?)?;
            let q = parts.next().and_then(|j| q_from_view(&j));
            Some(ActualPose {
                p,
                q_rad: q,
                t_ns: 0,
            })
        }
        VariantView::Fixed {
            elem: vt::R8,
            count: 7,
            ..
        } => Some(ActualPose {
            p: p_from_view(v)?,
            q_rad: None,
            t_ns: 0,
        }),
        _ => None,
    }
}

/// Streams the newest command once per controller cycle (see the module doc of [`super`]).
pub struct SlaveLink {
    core: Core<SlvSession>,
    mode_word: i32,
    cycle_ns: u64,
    pending: Option<LinkCommand>,
    last_sent_count: Option<u64>,
    next_due_ns: Option<u64>,
    actual: Option<ActualPose>,
    buf_full: u64,
    clock: fn() -> u64,
}

impl SlaveLink {
    /// A link that connects when told to ([`RobotLink::connect`]).
    pub fn new(settings: SlaveSettings) -> Self {
        let s = settings.clone();
        let core = Core::new(&settings.bcap, Arc::new(move || open(&s)));
        Self {
            core,
            mode_word: settings.mode_word,
            cycle_ns: u64::try_from(settings.cycle.as_nanos())
                .unwrap_or(8_000_000)
                .max(1),
            pending: None,
            last_sent_count: None,
            next_due_ns: None,
            actual: None,
            buf_full: 0,
            clock: settings.bcap.clock,
        }
    }

    /// slvMove calls the controller refused with E_BUF_FULL (tolerated; retried next cycle).
    pub fn buf_full_count(&self) -> u64 {
        self.buf_full
    }

    /// Failures since the last successful connect.
    pub fn failures(&self) -> u32 {
        self.core.reconnect().failures()
    }

    fn due(&self, now_ns: u64) -> bool {
        self.next_due_ns.is_none_or(|d| now_ns >= d)
    }

    /// The pending command, if it is fresh (newer than the connection) and not sent yet.
    fn fresh_pending(&self) -> Option<LinkCommand> {
        let cmd = self.pending?;
        let fresh = cmd.t_cmd_ns > self.core.up_since_ns();
        let new = self.last_sent_count != Some(cmd.count);
        (fresh && new).then_some(cmd)
    }

    /// One slvMove with `cmd`; `Ok(None)` when the controller's buffer was full.
    fn cycle(&mut self, cmd: LinkCommand, now_ns: u64) -> Result<Option<LinkReply>, LinkError> {
        // A J value: the six joints in degrees and two zeros (8 values); a P value: 7.
        let mut j = [0.0; 8];
        for (o, q) in j.iter_mut().zip(&cmd.q_rad) {
            *o = q.to_degrees();
        }
        let p = cmd.p.to_array();
        let value: &[f64] = if self.mode_word & 0xF == 2 { &j } else { &p };
        let Some(s) = self.core.session() else {
            return Ok(None);
        };
        // The reply is read where it lies: its description is made only when it is refused.
        let result = s
            .client
            .robot_execute_view(s.robot, "slvMove", Arg::R8Array(value))
            .map(|v| parse_reply(&v).ok_or_else(|| v.describe()));
        let timing = s.client.last_timing();
        let parsed = match result {
            Ok(v) => v,
            Err(BcapError::Controller { hresult, .. }) if hresult == Hresult::E_BUF_FULL => {
                // DENSO's driver tolerates this: the target was not taken; try next cycle.
                self.buf_full += 1;
                self.next_due_ns = Some(now_ns.saturating_add(self.cycle_ns / 4));
                return Ok(None);
            }
            Err(source) => {
                let err = if source.is_link_lost() {
                    LinkError::Call {
                        step: "slvMove",
                        source,
                    }
                } else {
                    // The connection lives: did the controller leave slave mode?
                    match s
                        .client
                        .robot_execute(s.robot, "slvGetMode", Variant::Empty)
                    {
                        Ok(m) if m.as_i32() == Some(0) => {
                            LinkError::SlaveModeLost { mode: 0, source }
                        }
                        _ => LinkError::Call {
                            step: "slvMove",
                            source,
                        },
                    }
                };
                self.core.fail(now_ns);
                self.next_due_ns = None;
                return Err(err);
            }
        };
        let t_ack = timing.t_reply_ns;
        let actual = match parsed {
            Ok(a) => Some(ActualPose { t_ns: t_ack, ..a }),
            Err(found) => {
                self.core.fail(now_ns);
                self.next_due_ns = None;
                return Err(LinkError::BadReply {
                    step: "slvMove",
                    found,
                });
            }
        };
        self.actual = actual;
        self.last_sent_count = Some(cmd.count);
        // Keep the cycle grid; restart it when more than a cycle late.
        let next = match self.next_due_ns {
            Some(d) if d.saturating_add(self.cycle_ns) > now_ns => d.saturating_add(self.cycle_ns),
            _ => now_ns.saturating_add(self.cycle_ns),
        };
        self.next_due_ns = Some(next);
        Ok(Some(LinkReply {
            count: cmd.count,
            t_sent_ns: timing.t_sent_ns,
            t_ack_ns: t_ack,
            hresult: Hresult::S_OK,
            actual,
        }))
    }
}

impl RobotLink for SlaveLink {
    fn mode(&self) -> OutputMode {
        OutputMode::Slave
    }

    fn state(&self) -> LinkState {
        self.core.state()
    }

    fn connect(&mut self, now_ns: u64) -> Result<(), LinkError> {
        self.core.connect(now_ns);
        Ok(())
    }

    fn send(&mut self, cmd: &LinkCommand, now_ns: u64) -> Result<Outcome, LinkError> {
        // The command handed last is the one to send (the output vetted it against what was
        // sent; an older one kept here would not have been): it replaces any deferred one.
        self.pending = None;
        if self.core.state() != LinkState::Up {
            return Ok(Outcome::Skipped(Skip::NotConnected));
        }
        if cmd.t_cmd_ns <= self.core.up_since_ns() {
            return Ok(Outcome::Skipped(Skip::Stale));
        }
        self.pending = Some(*cmd);
        if !self.due(now_ns) {
            return Ok(Outcome::Deferred);
        }
        match self.fresh_pending() {
            Some(c) => Ok(match self.cycle(c, now_ns)? {
                Some(r) => Outcome::Sent(r),
                None => Outcome::Deferred,
            }),
            None => Ok(Outcome::Deferred),
        }
    }

    fn poll(&mut self, now_ns: u64) -> Result<PollEvent, LinkError> {
        let ev = self.core.poll(now_ns)?;
        if ev == PollEvent::Connected {
            self.next_due_ns = None;
            self.last_sent_count = None;
            if let Some(s) = self.core.session()
                && let Some(a) = s.initial.take()
            {
                self.actual = Some(a);
            }
            return Ok(ev);
        }
        if self.core.state() == LinkState::Up
            && self.due(now_ns)
            && let Some(c) = self.fresh_pending()
            && let Some(r) = self.cycle(c, now_ns)?
        {
            return Ok(PollEvent::Sent(r));
        }
        Ok(PollEvent::Idle)
    }

    fn next_wake_ns(&self) -> Option<u64> {
        match self.core.state() {
            LinkState::Up => self.fresh_pending().map(|_| self.next_due_ns.unwrap_or(0)),
            _ => self.core.next_wake_ns(),
        }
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
        let read = s
            .client
            .variable_get_value_view(s.position)
            .map(|v| p_from_view(&v).ok_or_else(|| v.describe()));
        let p = match read {
            Ok(p) => p,
            Err(source) => {
                self.core.fail(now_ns);
                self.next_due_ns = None;
                return Err(LinkError::Call { step, source });
            }
        };
        let t_reply = s.client.last_timing().t_reply_ns;
        let p = match p {
            Ok(p) => p,
            Err(found) => {
                self.core.fail(now_ns);
                self.next_due_ns = None;
                return Err(LinkError::BadReply { step, found });
            }
        };
        let q_rad = match s.client.variable_get_value_view(s.angle) {
            Ok(j) => q_from_view(&j),
            Err(source) => {
                self.core.fail(now_ns);
                self.next_due_ns = None;
                return Err(LinkError::Call {
                    step: "Variable_GetValue(@CURRENT_ANGLE)",
                    source,
                });
            }
        };
        let a = ActualPose {
            p,
            q_rad,
            t_ns: if t_reply != 0 { t_reply } else { clock() },
        };
        self.actual = Some(a);
        Ok(Some(a))
    }

    fn discard_pending(&mut self) {
        self.pending = None;
    }

    fn final_hold(&mut self, _p: Option<&DensoP>, _now_ns: u64) -> Result<Hold, LinkError> {
        // Leaving slave mode (on shutdown) halts the arm where it is; a last slvMove would only
        // add motion.
        self.pending = None;
        Ok(match self.core.state() {
            LinkState::Up => Hold::OnShutdown,
            _ => Hold::NotConnected,
        })
    }

    fn hold_off(&mut self, on: bool) {
        self.core.hold_off(on);
    }

    fn held_off(&self) -> bool {
        self.core.held_off()
    }

    fn shutdown(&mut self) {
        self.core.shutdown();
        self.pending = None;
    }
}
