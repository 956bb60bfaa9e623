//! The simulated controller's b-CAP functions (a [`Handler`] for the bcap server core).

use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use dynreg_bcap::server::{Handler, Reply};
use dynreg_bcap::{FunctionId, Hresult, Transport, Variant};
use dynreg_kinematics::denso::{DensoP, denso_p_to_pose_in, pose_to_denso_p_in};
use dynreg_kinematics::{Pose, RobotIk};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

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

/// A variable the controller knows.
#[derive(Debug, Clone, Copy, PartialEq)]
enum VarRef {
    P(u32),
    J(u32),
    CurrentPosition,
    CurrentAngle,
    ServoOn,
}

fn parse_var(name: &str, robot_scope: bool) -> Option<VarRef> {
    let upper = name.trim().to_ascii_uppercase();
    match upper.as_str() {
        "@CURRENT_POSITION" => return Some(VarRef::CurrentPosition),
        "@CURRENT_ANGLE" => return Some(VarRef::CurrentAngle),
        "@SERVO_ON" => return Some(VarRef::ServoOn),
        _ => {}
    }
    if robot_scope {
        return None;
    }
    let (kind, digits) = upper.split_at_checked(1)?;
    let index: u32 = digits.parse().ok()?;
    if index > MAX_VARIABLE_INDEX || digits.is_empty() {
        return None;
    }
    match kind {
        "P" => Some(VarRef::P(index)),
        "J" => Some(VarRef::J(index)),
        _ => None,
    }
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

fn arg(args: &[Variant], i: usize) -> Result<&Variant, Hresult> {
    args.get(i).ok_or(Hresult::E_INVALIDARG)
}

fn arg_str(args: &[Variant], i: usize) -> Result<&str, Hresult> {
    arg(args, i)?.as_str().ok_or(Hresult::E_INVALIDARG)
}

fn arg_handle(args: &[Variant], i: usize) -> Result<u32, Hresult> {
    arg(args, i)?.as_handle().ok_or(Hresult::E_INVALIDARG)
}

fn want_args(args: &[Variant], min: usize, max: usize) -> Result<(), Hresult> {
    if args.len() < min || args.len() > max {
        Err(Hresult::E_INVALIDARG)
    } else {
        Ok(())
    }
}

/// `n` finite numbers from an R4 / R8 / I4 / VARIANT array, zero-padded when shorter; more
/// than `n` is refused.
fn numbers(v: &Variant, n: usize) -> Result<Vec<f64>, Hresult> {
    let mut vals = v.as_f64_vec().ok_or(Hresult::E_INVALIDARG)?;
    if vals.len() > n || vals.is_empty() || vals.iter().any(|x| !x.is_finite()) {
        return Err(Hresult::E_INVALIDARG);
    }
    vals.resize(n, 0.0);
    Ok(vals)
}

fn to_deg(q: &[f64; JOINTS]) -> [f64; JOINTS] {
    q.map(f64::to_degrees)
}

/// A P value (7 numbers) as a DensoP. A missing FIG (6 numbers given) means automatic (−1).
fn p_from(vals: &[f64], given: usize) -> DensoP {
    DensoP {
        x_mm: vals[0],
        y_mm: vals[1],
        z_mm: vals[2],
        rx_deg: vals[3],
        ry_deg: vals[4],
        rz_deg: vals[5],
        fig: if given >= 7 {
            vals[6].round() as i32
        } else {
            -1
        },
    }
}

/// A T value (X, Y, Z, Ox, Oy, Oz, Ax, Ay, Az, FIG): position, orientation (y) and approach (z)
/// vectors.
fn pose_from_t(vals: &[f64]) -> Result<(Pose, i32), Hresult> {
    let o = Vector3::new(vals[3], vals[4], vals[5]);
    let a = Vector3::new(vals[6], vals[7], vals[8]);
    let (Some(a), Some(o)) = (a.try_normalize(1e-9), o.try_normalize(1e-9)) else {
        return Err(Hresult::E_INVALIDARG);
    };
    let n = o
        .cross(&a)
        .try_normalize(1e-9)
        .ok_or(Hresult::E_INVALIDARG)?;
    let o = a.cross(&n);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[n, o, a]));
    let pose = Pose::from_parts(
        Translation3::new(vals[0], vals[1], vals[2]),
        UnitQuaternion::from_rotation_matrix(&r),
    );
    Ok((pose, vals[9].round() as i32))
}

fn t_values(pose: &Pose, fig: i32) -> Vec<f64> {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = pose.translation.vector;
    vec![
        t[0],
        t[1],
        t[2],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
        m[(0, 2)],
        m[(1, 2)],
        m[(2, 2)],
        f64::from(fig),
    ]
}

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

    /// Joints for a P target (IK with its FIG, nearest to `near`), or E_INVALIDARG.
    fn solve_p(&self, p: &DensoP, near: &[f64; JOINTS]) -> Result<[f64; JOINTS], Hresult> {
        let pose = self.pose_of_p(p)?;
        self.solve_pose(&pose, p.fig, near)
    }

    fn solve_pose(
        &self,
        pose: &Pose,
        fig: i32,
        near: &[f64; JOINTS],
    ) -> Result<[f64; JOINTS], Hresult> {
        match self.ik.solve_fig(pose, fig, near) {
            Ok(sol) if sol.within_limits => Ok(sol.q),
            _ => Err(Hresult::E_INVALIDARG),
        }
    }

    /// The P value of flange pose `pose` with `fig`, in the controller's angle convention.
    fn p_of_pose(&self, pose: &Pose, fig: i32) -> DensoP {
        pose_to_denso_p_in(pose, fig, self.convention.p_angles)
    }

    /// The flange pose of a P value in the controller's angle convention, or E_INVALIDARG.
    fn pose_of_p(&self, p: &DensoP) -> Result<Pose, Hresult> {
        denso_p_to_pose_in(p, self.convention.p_angles).map_err(|_| Hresult::E_INVALIDARG)
    }

    /// The joints `q` (the arm's, in the configured chain's convention) as this controller
    /// reports them, degrees: one joint's sign flipped in the `flip_joint` mode.
    fn reported_deg(&self, q: &[f64; JOINTS]) -> [f64; JOINTS] {
        let mut d = to_deg(q);
        if let Some(i) = self.convention.flip_joint
            && let Some(v) = d.get_mut(i)
        {
            *v = -*v;
        }
        d
    }

    /// Joints from J values (degrees, the controller's convention), checked against the
    /// limits.
    fn solve_j(&self, vals: &[f64]) -> Result<[f64; JOINTS], Hresult> {
        let mut q = [0.0; JOINTS];
        for (out, v) in q.iter_mut().zip(vals) {
            *out = v.to_radians();
        }
        if let Some(i) = self.convention.flip_joint
            && let Some(v) = q.get_mut(i)
        {
            *v = -*v;
        }
        self.ik
            .chain()
            .check_limits(&q)
            .map_err(|_| Hresult::E_INVALIDARG)?;
        Ok(q)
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

    fn leave_slave_mode(st: &mut State) {
        st.slave_mode = 0;
        st.arm.clear_slot();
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

    fn variable(&self, s: &Session, args: &[Variant]) -> Result<VarRef, Hresult> {
        let h = self.expect(s, args, 0, |o| matches!(o, Obj::Variable(_)))?;
        match s.handles.get(&h) {
            Some(Obj::Variable(v)) => Ok(*v),
            _ => Err(Hresult::E_HANDLE),
        }
    }

    fn get_value(&self, v: VarRef) -> Result<Variant, Hresult> {
        let st = self.lock();
        let q = st.arm.q();
        Ok(match v {
            VarRef::CurrentPosition => Variant::R8Array(self.current_p_of(&q).to_array().to_vec()),
            VarRef::CurrentAngle => {
                let mut j = self.reported_deg(&q).to_vec();
                j.resize(8, 0.0);
                Variant::R8Array(j)
            }
            VarRef::ServoOn => Variant::Bool(st.motor_on),
            VarRef::P(i) => {
                Variant::R4Array(st.p_vars.get(&i).copied().unwrap_or([0.0; 7]).to_vec())
            }
            VarRef::J(i) => {
                Variant::R4Array(st.j_vars.get(&i).copied().unwrap_or([0.0; 8]).to_vec())
            }
        })
    }

    fn put_value(&self, s: &Session, v: VarRef, value: &Variant) -> Result<(), Hresult> {
        match v {
            VarRef::CurrentPosition | VarRef::CurrentAngle => Err(Hresult::E_ACCESSDENIED),
            VarRef::ServoOn => {
                let on = value.as_bool().ok_or(Hresult::E_INVALIDARG)?;
                let mut st = self.lock();
                self.set_motor(&mut st, s, on);
                Ok(())
            }
            VarRef::P(index) => {
                let given = value.as_f64_vec().map(|v| v.len()).unwrap_or(0);
                if given < 6 {
                    return Err(Hresult::E_INVALIDARG);
                }
                let vals = numbers(value, 7)?;
                let p = p_from(&vals, given);
                let stored = p.to_array().map(|x| x as f32);
                let mut st = self.lock();
                if Some(index) == self.program_variable {
                    // The program moves there: refuse a target the arm cannot reach (checked
                    // on the value as stored, f32 like DENSO's P variables).
                    let as_stored: Vec<f64> = stored.iter().map(|&x| f64::from(x)).collect();
                    let near = st.arm.last_commanded();
                    let accepted = p_from(&as_stored, 7);
                    self.solve_p(&accepted, &near)?;
                    self.log_motion(MotionKind::ProgramVariable, &accepted);
                    st.p_vars.insert(index, stored);
                    self.program_follow(&mut st);
                } else {
                    st.p_vars.insert(index, stored);
                }
                Ok(())
            }
            VarRef::J(index) => {
                let given = value.as_f64_vec().map(|v| v.len()).unwrap_or(0);
                if given < 6 {
                    return Err(Hresult::E_INVALIDARG);
                }
                let vals = numbers(value, 8)?;
                let mut j = [0f32; 8];
                for (o, v) in j.iter_mut().zip(&vals) {
                    *o = *v as f32;
                }
                self.lock().j_vars.insert(index, j);
                Ok(())
            }
        }
    }

    fn controller_execute(&self, command: &str) -> CallResult {
        let mut st = self.lock();
        match command.to_ascii_lowercase().as_str() {
            "clearerror" => {
                st.errors.clear();
                Ok(None)
            }
            "getcurerrorcount" => Ok(Some(Variant::I4(st.errors.len() as i32))),
            "getcurerrorinfo" => match st.errors.last() {
                Some((h, text)) => Ok(Some(Variant::VariantArray(vec![
                    Variant::I4(h.0),
                    Variant::Bstr(text.clone()),
                ]))),
                None => Ok(Some(Variant::VariantArray(vec![
                    Variant::I4(0),
                    Variant::Bstr(String::new()),
                ]))),
            },
            _ => Err(Hresult::E_NOTIMPL),
        }
    }

    fn set_motor(&self, st: &mut State, _s: &Session, on: bool) {
        st.motor_on = on;
        if !on {
            Self::leave_slave_mode(st);
            st.arm.halt();
        }
    }

    fn holds_arm(st: &State, s: &Session) -> bool {
        st.arm_owner == Some(s.id)
    }

    fn robot_execute(&self, s: &Session, command: &str, param: &Variant) -> CallResult {
        match command.to_ascii_lowercase().as_str() {
            "takearm" => {
                // [arm group, keep] as an I4 array, a single I4, or nothing.
                if !matches!(param, Variant::Empty) && param.as_i32_vec().is_none() {
                    return Err(Hresult::E_INVALIDARG);
                }
                let mut st = self.lock();
                match st.arm_owner {
                    Some(o) if o != s.id => Err(Hresult::E_ACCESSDENIED),
                    _ => {
                        st.arm_owner = Some(s.id);
                        // The PAC program no longer drives the arm: hold where it is.
                        st.arm.halt();
                        Ok(None)
                    }
                }
            }
            "givearm" => {
                let mut st = self.lock();
                match st.arm_owner {
                    Some(o) if o != s.id => Err(Hresult::E_ACCESSDENIED),
                    _ => {
                        st.arm_owner = None;
                        Self::leave_slave_mode(&mut st);
                        st.arm.halt();
                        self.program_follow(&mut st);
                        Ok(None)
                    }
                }
            }
            "motor" => {
                let on = param
                    .as_i32_vec()
                    .and_then(|v| v.first().copied())
                    .ok_or(Hresult::E_INVALIDARG)?;
                let mut st = self.lock();
                self.set_motor(&mut st, s, on != 0);
                Ok(None)
            }
            "slvchangemode" => {
                let mode = param.as_i32().ok_or(Hresult::E_INVALIDARG)?;
                let mut st = self.lock();
                if mode == 0 {
                    Self::leave_slave_mode(&mut st);
                    return Ok(None);
                }
                let kind = mode & 0xF;
                let flags = mode & !0xF;
                if !(1..=3).contains(&kind) || !matches!(flags, 0 | SLV_ASYNC | SLV_WAIT) {
                    return Err(Hresult::E_INVALIDARG);
                }
                if !Self::holds_arm(&st, s) || !st.motor_on {
                    return Err(Hresult::E_ACCESSDENIED);
                }
                st.arm.halt();
                st.slave_mode = mode;
                Ok(None)
            }
            "slvgetmode" => Ok(Some(Variant::I4(self.lock().slave_mode))),
            "slvsendformat" => {
                let fmt = param.as_i32().ok_or(Hresult::E_INVALIDARG)?;
                if fmt != 0 {
                    // I/O fields in slvMove are not simulated.
                    return Err(Hresult::E_NOTIMPL);
                }
                self.lock().send_format = fmt;
                Ok(None)
            }
            "slvrecvformat" => {
                let fmt = match param {
                    Variant::I4Array(_) | Variant::VariantArray(_) | Variant::I2Array(_) => param
                        .as_i32_vec()
                        .and_then(|v| v.first().copied())
                        .ok_or(Hresult::E_INVALIDARG)?,
                    other => other.as_i32().ok_or(Hresult::E_INVALIDARG)?,
                };
                if !(1..=5).contains(&(fmt & 0xF)) || fmt & !0x1F != 0 {
                    return Err(Hresult::E_NOTIMPL);
                }
                self.lock().recv_format = fmt;
                Ok(None)
            }
            "slvmove" => self.slv_move(s, param),
            "curpos" => {
                let q = self.lock().arm.q();
                Ok(Some(Variant::R8Array(
                    self.current_p_of(&q).to_array().to_vec(),
                )))
            }
            "curjnt" => {
                let q = self.lock().arm.q();
                let mut j = self.reported_deg(&q).to_vec();
                j.resize(8, 0.0);
                Ok(Some(Variant::R8Array(j)))
            }
            _ => Err(Hresult::E_NOTIMPL),
        }
    }

    fn slv_move(&self, s: &Session, param: &Variant) -> CallResult {
        let mut st = self.lock();
        let mode = st.slave_mode;
        if mode == 0 || !Self::holds_arm(&st, s) {
            return Err(Hresult::E_ACCESSDENIED);
        }
        let near = st.arm.last_commanded();
        let target = match mode & 0xF {
            1 => {
                let given = param.as_f64_vec().map(|v| v.len()).unwrap_or(0);
                numbers(param, 7).and_then(|v| self.solve_p(&p_from(&v, given), &near))
            }
            2 => numbers(param, 8).and_then(|v| self.solve_j(&v[..JOINTS])),
            _ => numbers(param, 10)
                .and_then(|v| pose_from_t(&v))
                .and_then(|(pose, fig)| self.solve_pose(&pose, fig, &near)),
        };
        let q = match target {
            Ok(q) => q,
            Err(h) => {
                // Like a controller error: slave mode ends; the client must re-enter.
                Self::leave_slave_mode(&mut st);
                st.arm.halt();
                Self::record_error(&mut st, h, "slvMove target refused".into());
                return Err(h);
            }
        };
        if st.arm.slot_full() {
            if mode & SLV_WAIT != 0 {
                // Synchronous with waiting: wait for the cycle to consume the slot.
                let boundary = st
                    .arm
                    .next_cycle_ns()
                    .saturating_add(st.arm.params().tick_ns);
                drop(st);
                let now = self.now_ns();
                if boundary > now {
                    std::thread::sleep(Duration::from_nanos(boundary - now));
                }
                st = self.lock();
                if st.slave_mode == 0 {
                    return Err(Hresult::E_ACCESSDENIED);
                }
            } else if mode & SLV_ASYNC == 0 {
                return Err(Hresult::E_BUF_FULL);
            }
        }
        st.arm.put_slot(q);
        self.log_motion(MotionKind::SlaveMove, &self.current_p_of(&q));
        Ok(Some(self.slave_reply(&st)))
    }

    /// The current pose per slvRecvFormat: a bare R8 array for a single pose, else a VARIANT
    /// array (poses, then the I4 timestamp in ms with flag 0x10).
    fn slave_reply(&self, st: &State) -> Variant {
        let q = st.arm.q();
        let p = self.current_p_of(&q);
        let mut j = self.reported_deg(&q).to_vec();
        j.resize(8, 0.0);
        let t = || -> Vec<f64> {
            match self.ik.chain().fk(&q) {
                Ok(pose) => t_values(&pose, p.fig),
                Err(_) => vec![f64::NAN; 10],
            }
        };
        let fmt = st.recv_format;
        let mut parts = match fmt & 0xF {
            1 => vec![Variant::R8Array(p.to_array().to_vec())],
            2 => vec![Variant::R8Array(j)],
            3 => vec![Variant::R8Array(t())],
            4 => vec![Variant::R8Array(p.to_array().to_vec()), Variant::R8Array(j)],
            _ => vec![Variant::R8Array(t()), Variant::R8Array(j)],
        };
        if fmt & 0x10 != 0 {
            let ms = (st.arm.time_ns() / 1_000_000) as u32 as i32;
            parts.push(Variant::I4(ms));
        }
        if parts.len() == 1 {
            parts.pop().unwrap_or(Variant::Empty)
        } else {
            Variant::VariantArray(parts)
        }
    }

    fn robot_move(&self, s: &Session, comp: i32, pose: &Variant, option: &str) -> CallResult {
        if !(comp == 1 || comp == 2) {
            return Err(Hresult::E_NOTIMPL); // C and S interpolation are not simulated
        }
        let target = self.move_target(pose)?;
        let mut st = self.lock();
        if !Self::holds_arm(&st, s) || !st.motor_on || st.slave_mode != 0 {
            return Err(Hresult::E_ACCESSDENIED);
        }
        let near = st.arm.last_commanded();
        let now = st.arm.time_ns();
        match (comp, target) {
            (_, Target::J(vals)) => {
                let q = self.solve_j(&vals)?;
                st.arm.command(q, now);
            }
            (1, Target::P(p)) => {
                let q = self.solve_p(&p, &near)?;
                st.arm.command(q, now);
            }
            (_, Target::P(p)) => {
                let goal = self.pose_of_p(&p)?;
                let path = self.line(&near, &goal, p.fig)?;
                st.arm.command_path(path, now);
            }
        }
        let target_q = st.arm.last_commanded();
        drop(st);
        self.log_motion(MotionKind::RobotMove, &self.current_p_of(&target_q));
        if option.to_ascii_uppercase().contains("NEXT") {
            return Ok(None);
        }
        // Synchronous (DENSO's default): return once the arm has arrived.
        let start = Instant::now();
        loop {
            std::thread::sleep(Duration::from_millis(2));
            let st = self.lock();
            if st.arm.is_settled() || st.arm_owner != Some(s.id) {
                return Ok(None);
            }
            if start.elapsed() > MOVE_WAIT_LIMIT {
                return Err(Hresult::E_TIMEOUT);
            }
        }
    }

    /// Waypoints of a straight line from the pose at `q0` to `goal` (about every 1 mm / 1°),
    /// each solved nearest to the previous; any unreachable waypoint refuses the whole move.
    fn line(
        &self,
        q0: &[f64; JOINTS],
        goal: &Pose,
        fig: i32,
    ) -> Result<Vec<[f64; JOINTS]>, Hresult> {
        let start = self.ik.chain().fk(q0).map_err(|_| Hresult::E_INVALIDARG)?;
        let dist = (goal.translation.vector - start.translation.vector).norm();
        let angle = start.rotation.angle_to(&goal.rotation).to_degrees();
        let n = (dist.max(angle).ceil() as usize).clamp(1, 5000);
        let mut out = Vec::with_capacity(n);
        let mut near = *q0;
        for k in 1..=n {
            let s = k as f64 / n as f64;
            let t = start.translation.vector.lerp(&goal.translation.vector, s);
            let r = start.rotation.slerp(&goal.rotation, s);
            let pose = Pose::from_parts(Translation3::from(t), r);
            // Intermediate points keep the branch of the previous one; the end honours FIG.
            let q = self.solve_pose(&pose, if k == n { fig } else { -1 }, &near)?;
            out.push(q);
            near = q;
        }
        Ok(out)
    }

    fn move_target(&self, pose: &Variant) -> Result<Target, Hresult> {
        match pose {
            Variant::Bstr(text) => self.parse_pose_text(text),
            Variant::VariantArray(items)
                if items
                    .first()
                    .is_some_and(|v| v.as_f64_vec().is_some() && !matches!(v, Variant::R8(_)))
                    && items.len() >= 2 =>
            {
                // [values, "P" | "J", optional pass option]
                let kind = items[1].as_str().ok_or(Hresult::E_INVALIDARG)?;
                self.values_target(&items[0], kind)
            }
            other => self.values_target(other, "P"),
        }
    }

    fn values_target(&self, v: &Variant, kind: &str) -> Result<Target, Hresult> {
        let given = v.as_f64_vec().map(|x| x.len()).unwrap_or(0);
        match kind.trim().to_ascii_uppercase().as_str() {
            "P" => {
                if given < 6 {
                    return Err(Hresult::E_INVALIDARG);
                }
                Ok(Target::P(p_from(&numbers(v, 7)?, given)))
            }
            "J" => {
                if given < 6 {
                    return Err(Hresult::E_INVALIDARG);
                }
                Ok(Target::J(numbers(v, 8)?[..JOINTS].to_vec()))
            }
            _ => Err(Hresult::E_INVALIDARG),
        }
    }

    /// `"@P P1"`, `"P1"`, `"@E J2"`, `"P(300, 0, 400, 180, 0, 180, -1)"`, `"@0 J(0,0,90,0,90,0)"`.
    fn parse_pose_text(&self, text: &str) -> Result<Target, Hresult> {
        let mut t = text.trim();
        if let Some(rest) = t.strip_prefix('@') {
            // The pass option (@P, @E, @0, @n): the sim moves to the end point either way.
            t = rest
                .trim_start_matches(|c: char| c.is_ascii_alphanumeric())
                .trim();
        }
        let upper = t.to_ascii_uppercase();
        if let Some(inner) = upper
            .strip_prefix("P(")
            .or_else(|| upper.strip_prefix("J("))
            .and_then(|r| r.strip_suffix(')'))
        {
            let vals: Result<Vec<f64>, _> =
                inner.split(',').map(|x| x.trim().parse::<f64>()).collect();
            let vals = vals.map_err(|_| Hresult::E_INVALIDARG)?;
            let kind = &upper[..1];
            return self.values_target(&Variant::R8Array(vals), kind);
        }
        let st = self.lock();
        match parse_var(t, false) {
            Some(VarRef::P(i)) => {
                let vals: Vec<f64> = st
                    .p_vars
                    .get(&i)
                    .copied()
                    .unwrap_or([0.0; 7])
                    .iter()
                    .map(|&x| f64::from(x))
                    .collect();
                Ok(Target::P(p_from(&vals, 7)))
            }
            Some(VarRef::J(i)) => {
                let vals: Vec<f64> = st
                    .j_vars
                    .get(&i)
                    .copied()
                    .unwrap_or([0.0; 8])
                    .iter()
                    .map(|&x| f64::from(x))
                    .collect();
                Ok(Target::J(vals[..JOINTS].to_vec()))
            }
            _ => Err(Hresult::E_INVALIDARG),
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

    /// Fault drill: a servo error. The controller leaves slave mode, turns the motors off,
    /// halts the arm and records an error (whoever holds the arm keeps it; the next slvMove
    /// is E_ACCESSDENIED). Returns whether the controller was in slave mode.
    pub(crate) fn servo_error(&self) -> bool {
        let mut st = self.lock();
        let was = st.slave_mode != 0;
        Self::leave_slave_mode(&mut st);
        st.motor_on = false;
        st.arm.halt();
        Self::record_error(&mut st, Hresult::E_FAIL, "servo error (injected)".into());
        was
    }

    /// Test hook: the controller drops out of slave mode (as after a servo error).
    pub(crate) fn force_leave_slave_mode(&self) {
        let mut st = self.lock();
        if st.slave_mode != 0 {
            Self::leave_slave_mode(&mut st);
            st.arm.halt();
            Self::record_error(&mut st, Hresult::E_FAIL, "slave mode ended (forced)".into());
        }
    }
}

enum Target {
    P(DensoP),
    J(Vec<f64>),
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
