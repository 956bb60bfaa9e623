//! The simulated controller's b-CAP functions (a [`Handler`] for the bcap server core):
//! its state, the function table and the sessions' handles. Each group of functions has
//! its own file below `controller/`.

mod args;
mod execute;
mod moves;
mod pose_text;
mod slave;
mod solve;
mod variables;

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use dynreg_bcap::server::{Handler, Reply};
use dynreg_bcap::{FunctionId, Hresult, Transport, Variant};
use dynreg_kinematics::RobotIk;
use dynreg_kinematics::denso::DensoP;

use self::args::{arg, arg_handle, arg_str, p_from, want_args};
use self::variables::{VarRef, parse_var};
use crate::ControllerConvention;
use crate::arm::{ArmModel, JOINTS};
use crate::call_log::CallLog;
use crate::motion_log::{MotionKind, MotionLog};

/// Handles one session may hold at once (more is E_MAX_OBJECT).
pub const MAX_HANDLES_PER_SESSION: usize = 256;
/// Highest P / J variable index.
pub const MAX_VARIABLE_INDEX: u32 = 99;
/// Providers Controller_Connect accepts.
pub const PROVIDERS: [&str; 3] = [
    "CaoProv.DENSO.VRC",
    "CaoProv.DENSO.VRC9",
    "CaoProv.DENSO.RC8",
];
/// Longest a blocking Robot_Move waits for the arm to arrive.
pub const MOVE_WAIT_LIMIT: Duration = Duration::from_secs(60);

/// Slave-mode flags (the word's bits above the pose type).
const SLV_ASYNC: i32 = 0x100;
const SLV_WAIT: i32 = 0x200;

/// What a handle refers to.
#[derive(Debug, Clone, PartialEq)]
enum Obj {
    Controller,
    Robot,
    Variable(VarRef),
}

/// One client's state: its handles.
#[derive(Debug)]
pub struct Session {
    id: u64,
    handles: HashMap<u32, Obj>,
}

/// The controller's shared state.
pub(crate) struct State {
    pub(crate) arm: ArmModel,
    p_vars: BTreeMap<u32, [f32; 7]>,
    j_vars: BTreeMap<u32, [f32; 8]>,
    pub(crate) motor_on: bool,
    /// The session holding the arm (TakeArm).
    arm_owner: Option<u64>,
    /// slvChangeMode word; 0 = not in slave mode.
    pub(crate) slave_mode: i32,
    send_format: i32,
    recv_format: i32,
    /// Errors since the last ClearError: (code, text).
    errors: Vec<(Hresult, String)>,
}

/// The controller: settings, the arm, the handle counter, call statistics.
pub(crate) struct Controller {
    pub(crate) ik: RobotIk,
    pub(crate) robot_name: String,
    /// The variable the PAC program `MOVE P, <var>` loops on, if that program runs.
    pub(crate) program_variable: Option<u32>,
    pub(crate) epoch: Instant,
    /// How joints and P values are reported and read (DENSO's as dynreg reads it, or a
    /// deliberately different one for the commissioning tests).
    pub(crate) convention: ControllerConvention,
    /// The set it serves: Controller_Connect claiming another (`dynreg:<instance>`) is
    /// refused.
    pub(crate) instance: Option<String>,
    pub(crate) state: Mutex<State>,
    /// Every accepted motion target, when asked for (`--motion-log`).
    pub(crate) motion_log: Option<MotionLog>,
    /// Every served call, when asked for (`--call-log`).
    pub(crate) call_log: Option<CallLog>,
    calls: Mutex<HashMap<i32, u64>>,
    executes: Mutex<HashMap<String, u64>>,
    next_handle: AtomicU32,
    next_session: AtomicU64,
}

type CallResult = Result<Option<Variant>, Hresult>;

impl Controller {
    pub(crate) fn new(
        ik: RobotIk,
        arm: ArmModel,
        robot_name: String,
        program_variable: Option<u32>,
        epoch: Instant,
        (motion_log, call_log): (Option<MotionLog>, Option<CallLog>),
        convention: ControllerConvention,
    ) -> Self {
        let q0 = arm.q();
        let mut c = Controller {
            ik,
            robot_name,
            program_variable,
            epoch,
            convention,
            instance: None,
            state: Mutex::new(State {
                arm,
                p_vars: BTreeMap::new(),
                j_vars: BTreeMap::new(),
                motor_on: false,
                arm_owner: None,
                slave_mode: 0,
                send_format: 0,
                recv_format: 1,
                errors: Vec::new(),
            }),
            motion_log,
            call_log,
            calls: Mutex::new(HashMap::new()),
            executes: Mutex::new(HashMap::new()),
            next_handle: AtomicU32::new(1),
            next_session: AtomicU64::new(1),
        };
        // The program variable starts at the arm's pose, so the program holds still at start.
        if let Some(index) = program_variable {
            let p = c.current_p_of(&q0);
            if let Ok(st) = c.state.get_mut() {
                st.p_vars.insert(index, p.to_array().map(|x| x as f32));
            }
        }
        c
    }

    pub(crate) fn now_ns(&self) -> u64 {
        u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }

    /// The state, advanced to now. A poisoned lock (a panic elsewhere) is still usable: the
    /// state is plain data.
    pub(crate) fn lock(&self) -> MutexGuard<'_, State> {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let now = self.now_ns();
        st.arm.advance_to(now);
        st
    }

    pub(crate) fn call_count(&self, f: FunctionId) -> u64 {
        let calls = self.calls.lock().unwrap_or_else(|p| p.into_inner());
        calls.get(&f.0).copied().unwrap_or(0)
    }

    pub(crate) fn execute_count(&self, command: &str) -> u64 {
        let ex = self.executes.lock().unwrap_or_else(|p| p.into_inner());
        ex.get(&command.to_ascii_lowercase()).copied().unwrap_or(0)
    }

    pub(crate) fn current_p_of(&self, q: &[f64; JOINTS]) -> DensoP {
        match self.ik.chain().fk(q) {
            Ok(pose) => self.p_of_pose(&pose, self.ik.fig_of(q)),
            Err(_) => DensoP {
                x_mm: f64::NAN,
                y_mm: f64::NAN,
                z_mm: f64::NAN,
                rx_deg: f64::NAN,
                ry_deg: f64::NAN,
                rz_deg: f64::NAN,
                fig: -1,
            },
        }
    }

    fn log_motion(&self, kind: MotionKind, p: &DensoP) {
        if let Some(log) = &self.motion_log {
            log.record(kind, p);
        }
    }

    fn record_error(st: &mut State, h: Hresult, text: String) {
        if st.errors.len() >= 64 {
            st.errors.remove(0);
        }
        st.errors.push((h, text));
    }

    /// The PAC program (`MOVE P, P0` in a loop) drives the arm when it runs and no client
    /// holds the arm: then the arm keeps moving toward the program variable's value.
    fn program_follow(&self, st: &mut State) {
        let Some(index) = self.program_variable else {
            return;
        };
        if st.arm_owner.is_some() {
            return;
        }
        let Some(p) = st.p_vars.get(&index) else {
            return;
        };
        let vals: Vec<f64> = p.iter().map(|&x| f64::from(x)).collect();
        let target = p_from(&vals, 7);
        let near = st.arm.last_commanded();
        match self.solve_p(&target, &near) {
            Ok(q) => {
                let now = st.arm.time_ns();
                st.arm.command(q, now);
            }
            Err(h) => Self::record_error(st, h, format!("P{index} unreachable")),
        }
    }

    // ---- functions ---------------------------------------------------------------------

    fn dispatch(&self, s: &mut Session, f: FunctionId, args: &[Variant]) -> CallResult {
        match f {
            FunctionId::SERVICE_START => {
                want_args(args, 0, 1)?;
                Ok(None)
            }
            FunctionId::SERVICE_STOP => {
                self.release_session(s);
                Ok(None)
            }
            FunctionId::CONTROLLER_CONNECT => {
                want_args(args, 4, 4)?;
                for i in 0..4 {
                    arg_str(args, i)?;
                }
                if !PROVIDERS
                    .iter()
                    .any(|p| p.eq_ignore_ascii_case(arg_str(args, 1).unwrap_or("")))
                {
                    return Err(Hresult::E_INVALIDARG);
                }
                // dynreg's output names its set when it expects a simulated controller; one
                // started for a set (`--instance`) serves no other set's.
                let claimed = arg_str(args, 0)?.strip_prefix(dynreg_bcap::DYNREG_SET_NAME_PREFIX);
                if let (Some(own), Some(claimed)) = (self.instance.as_deref(), claimed)
                    && own != claimed
                {
                    return Err(Hresult::E_ACCESSDENIED);
                }
                self.new_handle(s, Obj::Controller)
            }
            FunctionId::CONTROLLER_DISCONNECT => {
                want_args(args, 1, 1)?;
                self.expect(s, args, 0, |o| *o == Obj::Controller)?;
                s.handles.retain(|_, _| false);
                self.release_arm(s);
                Ok(None)
            }
            FunctionId::CONTROLLER_GET_ROBOT => {
                want_args(args, 2, 3)?;
                self.expect(s, args, 0, |o| *o == Obj::Controller)?;
                arg_str(args, 1)?;
                self.new_handle(s, Obj::Robot)
            }
            FunctionId::CONTROLLER_GET_VARIABLE => {
                want_args(args, 2, 3)?;
                self.expect(s, args, 0, |o| *o == Obj::Controller)?;
                let v = parse_var(arg_str(args, 1)?, false).ok_or(Hresult::E_INVALIDARG)?;
                self.new_handle(s, Obj::Variable(v))
            }
            FunctionId::CONTROLLER_GET_ROBOT_NAMES => {
                want_args(args, 1, 2)?;
                self.expect(s, args, 0, |o| *o == Obj::Controller)?;
                Ok(Some(Variant::BstrArray(vec![self.robot_name.clone()])))
            }
            FunctionId::CONTROLLER_EXECUTE => {
                want_args(args, 2, 3)?;
                self.expect(s, args, 0, |o| *o == Obj::Controller)?;
                self.controller_execute(arg_str(args, 1)?)
            }
            FunctionId::ROBOT_GET_VARIABLE => {
                want_args(args, 2, 3)?;
                self.expect(s, args, 0, |o| *o == Obj::Robot)?;
                let v = parse_var(arg_str(args, 1)?, true).ok_or(Hresult::E_INVALIDARG)?;
                self.new_handle(s, Obj::Variable(v))
            }
            FunctionId::ROBOT_EXECUTE => {
                want_args(args, 2, 3)?;
                self.expect(s, args, 0, |o| *o == Obj::Robot)?;
                let command = arg_str(args, 1)?;
                {
                    let mut ex = self.executes.lock().unwrap_or_else(|p| p.into_inner());
                    *ex.entry(command.to_ascii_lowercase()).or_default() += 1;
                }
                let param = args.get(2).cloned().unwrap_or(Variant::Empty);
                self.robot_execute(s, command, &param)
            }
            FunctionId::ROBOT_HALT => {
                want_args(args, 1, 2)?;
                self.expect(s, args, 0, |o| *o == Obj::Robot)?;
                self.lock().arm.halt();
                Ok(None)
            }
            FunctionId::ROBOT_MOVE => {
                want_args(args, 3, 4)?;
                self.expect(s, args, 0, |o| *o == Obj::Robot)?;
                let comp = arg(args, 1)?.as_i32().ok_or(Hresult::E_INVALIDARG)?;
                let option = match args.get(3) {
                    Some(v) => v.as_str().ok_or(Hresult::E_INVALIDARG)?,
                    None => "",
                };
                self.robot_move(s, comp, arg(args, 2)?, option)
            }
            FunctionId::ROBOT_SPEED => {
                want_args(args, 3, 3)?;
                self.expect(s, args, 0, |o| *o == Obj::Robot)?;
                let axis = arg(args, 1)?.as_i32().ok_or(Hresult::E_INVALIDARG)?;
                let speed = arg(args, 2)?.as_f64().ok_or(Hresult::E_INVALIDARG)?;
                if !(axis == -1 || axis == 0) || !(speed > 0.0 && speed <= 100.0) {
                    return Err(Hresult::E_INVALIDARG);
                }
                self.lock().arm.set_speed_percent(speed);
                Ok(None)
            }
            FunctionId::ROBOT_RELEASE => {
                want_args(args, 1, 1)?;
                let h = self.expect(s, args, 0, |o| *o == Obj::Robot)?;
                s.handles.remove(&h);
                Ok(None)
            }
            FunctionId::VARIABLE_GET_VALUE => {
                want_args(args, 1, 1)?;
                let v = self.variable(s, args)?;
                self.get_value(v).map(Some)
            }
            FunctionId::VARIABLE_PUT_VALUE => {
                want_args(args, 2, 2)?;
                let v = self.variable(s, args)?;
                self.put_value(s, v, arg(args, 1)?)?;
                Ok(None)
            }
            FunctionId::VARIABLE_RELEASE => {
                want_args(args, 1, 1)?;
                let h = self.expect(s, args, 0, |o| matches!(o, Obj::Variable(_)))?;
                s.handles.remove(&h);
                Ok(None)
            }
            _ => Err(Hresult::E_NOTIMPL),
        }
    }

    fn new_handle(&self, s: &mut Session, obj: Obj) -> CallResult {
        if s.handles.len() >= MAX_HANDLES_PER_SESSION {
            return Err(Hresult::E_MAX_OBJECT);
        }
        let h = self.next_handle.fetch_add(1, Ordering::Relaxed);
        s.handles.insert(h, obj);
        Ok(Some(Variant::I4(h as i32)))
    }

    /// The handle argument `i`, which must exist in this session and satisfy `ok`.
    fn expect(
        &self,
        s: &Session,
        args: &[Variant],
        i: usize,
        ok: impl Fn(&Obj) -> bool,
    ) -> Result<u32, Hresult> {
        let h = arg_handle(args, i)?;
        match s.handles.get(&h) {
            Some(o) if ok(o) => Ok(h),
            _ => Err(Hresult::E_HANDLE),
        }
    }

    /// Releases what a session held: the arm (leaving slave mode) and its handles.
    fn release_session(&self, s: &mut Session) {
        s.handles.clear();
        self.release_arm(s);
    }

    fn release_arm(&self, s: &Session) {
        let mut st = self.lock();
        if st.arm_owner == Some(s.id) {
            st.arm_owner = None;
            Self::leave_slave_mode(&mut st);
            st.arm.halt();
            self.program_follow(&mut st);
        }
    }
}

impl Handler for Controller {
    type Session = Session;

    fn open_session(&self, _peer: SocketAddr, _transport: Transport) -> Session {
        Session {
            id: self.next_session.fetch_add(1, Ordering::Relaxed),
            handles: HashMap::new(),
        }
    }

    fn call(&self, session: &mut Session, function: FunctionId, args: &[Variant]) -> Reply {
        {
            let mut calls = self.calls.lock().unwrap_or_else(|p| p.into_inner());
            *calls.entry(function.0).or_default() += 1;
        }
        let result = self.dispatch(session, function, args);
        if let Some(log) = &self.call_log {
            let command = if function == FunctionId::ROBOT_EXECUTE
                || function == FunctionId::CONTROLLER_EXECUTE
            {
                args.get(1).and_then(Variant::as_str)
            } else {
                None
            };
            let hresult = match &result {
                Ok(_) => 0,
                Err(h) => h.0,
            };
            log.record(function, command, hresult);
        }
        result.into()
    }

    fn close_session(&self, mut session: Session) {
        self.release_session(&mut session);
    }
}
