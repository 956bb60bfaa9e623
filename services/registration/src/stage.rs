//! The registration stage without its ports: joint samples in, flange targets out, operator
//! requests answered, the captured registration saved and reloaded. The process shell
//! (`main.rs`) only moves samples between iceoryx2 and this.

use std::path::PathBuf;

use dynreg_kinematics::{Chain, Pose, pose};
use dynreg_messages::model::{ModelError, chain_from_model};
use dynreg_messages::{
    Command, ControlOp, ControlRequest, DigitizerModel, Feedback, JointSample, MAX_JOINTS,
    ModelOrigin, Target, TargetFlags,
};

use crate::gate_watch::{GateView, GateWatch};
use crate::plan_move::{self, Feed, PlanMove};
use crate::plan_update;
use crate::proposal::{self, Policy, Proposals, Sender};
use crate::registration::{Cell, Registration};
use crate::reply::{MoveSummary, Reply, Summary};
use crate::store::{self, STORE_VERSION, SavedRegistration, StoreError};

/// Sessions whose digitizer model is kept (two at once is already a fault at the gate).
const MODELS_KEPT: usize = 4;

/// The digitizer model of one acquisition session.
#[derive(Debug, Clone)]
struct SessionModel {
    session: u64,
    model_id: u64,
    origin: u32,
    chain: Chain,
}

/// What [`RegistrationStage::on_model`] made of a model message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelUpdate {
    /// The session's model, as already known (the periodic republication).
    Unchanged,
    /// A model for a session that had none, or a different one for a known session.
    New {
        /// The session.
        session: u64,
        /// The model's id.
        model_id: u64,
    },
}

/// The stage could not start.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The saved registration exists but cannot be used.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The saved registration's matrix is not a rigid transform.
    #[error("saved registration: {0}")]
    BadMatrix(String),
}

/// The registration stage's state.
#[derive(Debug)]
#[allow(non_snake_case)]
pub struct RegistrationStage {
    cell: Cell,
    /// `T_implant_tool` of each treatment-plan step; step k (1-based) is `plan[k - 1]`.
    plan: Vec<(String, Pose)>,
    registration: Option<Registration>,
    registration_id: u64,
    plan_step: u32,
    reloaded: bool,
    last_q: Option<[f64; MAX_JOINTS]>,
    /// The robot's reported flange pose, from the newest feedback that carried one.
    T_D0_D6_actual: Option<Pose>,
    store: Option<PathBuf>,
    /// The digitizer model of each recent session.
    models: Vec<SessionModel>,
    /// The model `cell.digitizer` currently holds (0 = the configured chain, never used for
    /// a target).
    cell_model_id: u64,
    /// The model the registration in use was captured with.
    registration_model_id: Option<u64>,
    /// Why the last sample got no target, for the heartbeat.
    last_refusal: Option<Refusal>,
    /// The gate's state, from its commands: `register` is refused while it tracks.
    gate: GateWatch,
    /// The latency compensation, when switched on (docs/tracking.md).
    compensation: Option<crate::compensation::Compensation>,
    /// Why the compensation's filter last started again, for the process's log.
    compensation_reset: Option<crate::predict::ResetCause>,
    /// The calibration the cell computes with (`None`: the nominal `[cell]`), as reported.
    calibration: Option<u64>,
    /// [`crate::calibration::cell_id`] of the cell, and of the registration in use when it
    /// was captured (`None`: a save from before the id was kept).
    cell_id: u64,
    registration_cell_id: Option<u64>,
    /// `dynreg calibrate base`'s slow target, when this process offers it.
    calibration_motion: Option<crate::calibration_pose::CalibrationMotion>,
    /// `[cell] T_M6_implant`, the plan placement configured.
    configured_placement: Pose,
    /// A placement a `plan-update` set in its stead (`None`: the configured one).
    placement: Option<Pose>,
    /// When the registration in use was captured (Unix s; saved again by a plan-update).
    captured_unix_s: u64,
    /// The calibration files in use that were measured with the digitizer: the key each
    /// replaced and the digitizer model it was read with.
    calibration_models: Vec<(&'static str, u64)>,
    /// What `register` captures from, and when it refuses ([`crate::capture`]).
    capture: crate::capture::CaptureWatch,
    /// The jaw pose of the sample being handled, when one was computed.
    sample_implant: Option<Pose>,
    /// The move along the plan pending or under way (`dynreg step`), if any.
    plan_move: Option<PlanMove>,
    /// The feed of such moves.
    feed: Feed,
    /// The saved registration was reloaded in the middle of a move: nothing is applied
    /// until registered again.
    move_interrupted: bool,
    /// Why saving the end of a move failed, for the process's log.
    store_error: Option<String>,
    /// Plans from the network: the policy and the pending proposal.
    proposals: Proposals,
}

/// Why a sample was not turned into a registered target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// No digitizer model is known for the sample's session.
    NoModel {
        /// The session.
        session: u64,
    },
    /// The registration was captured under another calibration of `T_D0_M0`,
    /// `T_M6_implant` or `T_D6_tool` ([`crate::calibration::cell_id`]) than the cell's now.
    CellMismatch {
        /// The registration's.
        registered: u64,
        /// The cell's.
        current: u64,
    },
    /// Registration was restarted in the middle of a move along the plan: where the drill
    /// is on the way is unknown.
    MoveInterrupted,
    /// The registration was captured with another digitizer model than the session's.
    ModelMismatch {
        /// The registration's model (`None`: a version 1 save, model unknown).
        registered: Option<u64>,
        /// The session's.
        current: u64,
    },
    /// A calibration file in use (base, plan or stylus tip) was measured with another
    /// digitizer model than the session's: its transform is not this arm's.
    CalibrationModel {
        /// The key the file replaced (`cell.T_D0_M0`, ...).
        key: &'static str,
        /// The model the file was measured with.
        calibrated: u64,
        /// The session's.
        current: u64,
    },
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::NoModel { session } => {
                write!(f, "no digitizer model for session {session:016x} yet")
            }
            Refusal::MoveInterrupted => f.write_str("restarted mid plan move: register again"),
            // Heartbeat details hold 64 bytes: short ids (the log has the whole ones).
            Refusal::ModelMismatch {
                registered: Some(r),
                current,
            } => write!(
                f,
                "model {:08x} ≠ session's {:08x}: register again",
                r >> 32,
                current >> 32
            ),
            Refusal::CellMismatch {
                registered,
                current,
            } => write!(
                f,
                "cell {:08x} ≠ {:08x}: calibration changed, register again",
                registered >> 32,
                current >> 32
            ),
            Refusal::CalibrationModel {
                key,
                calibrated,
                current,
            } => write!(
                f,
                "{} model {:08x} ≠ arm's {:08x}",
                key.rsplit('.').next().unwrap_or(key),
                calibrated >> 32,
                current >> 32
            ),
            Refusal::ModelMismatch {
                registered: None,
                current: _,
            } => write!(
                f,
                "saved registration has no digitizer model: register again"
            ),
        }
    }
}

fn joints_for_chain(sample: &JointSample, n: usize) -> [f64; MAX_JOINTS] {
    // Joints the device does not report (the MicroScribe's fixed stylus row when it has five
    // encoders) are zero.
    let mut q = [0.0; MAX_JOINTS];
    let have = (sample.n_joints as usize).min(n).min(MAX_JOINTS);
    q[..have].copy_from_slice(&sample.q_rad[..have]);
    q
}

#[allow(non_snake_case)]
impl RegistrationStage {
    /// A stage for `cell` with the plan steps `plan`; when `store` names a file holding a
    /// saved registration, it is reloaded.
    pub fn new(
        cell: Cell,
        plan: Vec<(String, Pose)>,
        store: Option<PathBuf>,
    ) -> Result<Self, StageError> {
        let configured_placement = cell.T_M6_implant;
        let cell_id = crate::calibration::cell_id(&cell);
        let mut stage = Self {
            cell,
            plan,
            registration: None,
            registration_id: 0,
            plan_step: 0,
            reloaded: false,
            last_q: None,
            T_D0_D6_actual: None,
            store,
            models: Vec::new(),
            cell_model_id: 0,
            registration_model_id: None,
            last_refusal: None,
            gate: GateWatch::default(),
            compensation: None,
            compensation_reset: None,
            calibration: None,
            cell_id,
            registration_cell_id: None,
            calibration_motion: None,
            configured_placement,
            placement: None,
            captured_unix_s: 0,
            calibration_models: Vec::new(),
            capture: crate::capture::CaptureWatch::new(Default::default()),
            sample_implant: None,
            plan_move: None,
            feed: Feed::default(),
            move_interrupted: false,
            store_error: None,
            proposals: Proposals::default(),
        };
        if let Some(path) = &stage.store
            && let Some(saved) = store::load(path)?
        {
            let T_implant_tool = pose::from_rows(&saved.T_implant_tool)
                .map_err(|e| StageError::BadMatrix(e.to_string()))?;
            stage.registration = Some(Registration { T_implant_tool });
            stage.registration_id = saved.id;
            stage.plan_step = if (saved.plan_step as usize) <= stage.plan.len() {
                saved.plan_step
            } else {
                0
            };
            stage.registration_model_id = saved.digitizer_model_id;
            stage.registration_cell_id = saved.cell_id;
            stage.reloaded = true;
            stage.captured_unix_s = saved.captured_unix_s;
            stage.move_interrupted = saved.planned_move_to.is_some();
            if let Some(rows) = &saved.T_M6_implant {
                let p = pose::from_rows(rows).map_err(|e| StageError::BadMatrix(e.to_string()))?;
                stage.cell.T_M6_implant = p;
                stage.placement = plan_update::as_override(p, &configured_placement);
            }
        }
        Ok(stage)
    }

    /// The calibration files in use that were measured with the digitizer (`key`, model
    /// id): no registered target is computed from a session whose model differs from one.
    pub fn set_calibration_models(&mut self, models: Vec<(&'static str, u64)>) {
        self.calibration_models = models;
    }

    /// Sets how plans from the network are taken (`[igtl] accept_plans`, the bounds).
    pub fn set_plan_policy(&mut self, policy: Policy) {
        self.proposals.policy = policy;
    }

    /// The pending plan proposal, if any.
    pub fn proposal(&self) -> Option<&proposal::Proposal> {
        self.proposals.pending()
    }

    /// Sets the feed of moves along the plan (`[plan] feed_mm_s`, `feed_deg_s`).
    pub fn set_feed(&mut self, feed: Feed) {
        self.feed = feed;
    }

    /// The move along the plan pending or under way, if any.
    pub fn plan_move(&self) -> Option<&PlanMove> {
        self.plan_move.as_ref()
    }

    /// Why saving the end of a move along the plan failed, since the last call.
    pub fn take_store_error(&mut self) -> Option<String> {
        self.store_error.take()
    }

    /// The name of plan step `step` (0: the captured relation).
    pub fn step_name(&self, step: u32) -> &str {
        match step {
            0 => "captured",
            k => self
                .plan
                .get(k as usize - 1)
                .map_or("?", |(name, _)| name.as_str()),
        }
    }

    /// One line for the heartbeat (64 bytes) while a move along the plan is pending or under
    /// way: the step, its depth, the distance to go.
    pub fn plan_move_detail(&self) -> Option<String> {
        let m = self.plan_move.as_ref()?;
        let depth = plan_move::depth_mm(&m.destination());
        let what = if m.started() { "to go" } else { "arm it" };
        Some(format!(
            "step {} {} depth {depth:.1}mm: {:.1}mm {what}",
            m.to_step,
            self.step_name(m.to_step),
            m.remaining_mm()
        ))
    }

    /// Offers calibration moves (`calibration-pose`) with `motion`.
    pub fn set_calibration_motion(&mut self, motion: crate::calibration_pose::CalibrationMotion) {
        self.calibration_motion = Some(motion);
    }

    /// The running calibration's registration id, if one runs.
    pub fn calibration_id(&self) -> Option<u64> {
        self.calibration_motion.as_ref().and_then(|m| m.id())
    }

    /// Notes the calibration the cell was built with
    /// ([`crate::calibration::CalibrationInUse::id`]), for replies.
    pub fn set_calibration(&mut self, id: Option<u64>) {
        self.calibration = id;
    }

    /// The bounds `register` holds its data to (`[registration.capture]`).
    pub fn set_capture_limits(&mut self, limits: crate::capture::CaptureLimits) {
        self.capture = crate::capture::CaptureWatch::new(limits);
    }

    /// Switches the latency compensation on (`Some`) or off.
    pub fn set_compensation(&mut self, compensation: Option<crate::compensation::Compensation>) {
        self.compensation = compensation;
    }

    /// The latency compensation in use, if any.
    pub fn compensation(&self) -> Option<&crate::compensation::Compensation> {
        self.compensation.as_ref()
    }

    /// Why the compensation's filter started again since the last call, if it did.
    pub fn take_compensation_reset(&mut self) -> Option<crate::predict::ResetCause> {
        self.compensation_reset.take()
    }

    /// The registration in use (0 = none).
    pub fn registration_id(&self) -> u64 {
        self.registration_id
    }

    /// True when the registration in use was reloaded from disk.
    pub fn reloaded(&self) -> bool {
        self.reloaded
    }

    /// The selected plan step (0 = the captured relation).
    pub fn plan_step(&self) -> u32 {
        self.plan_step
    }

    /// Takes in a digitizer model (call before the joint samples that arrived with it).
    pub fn on_model(&mut self, m: &DigitizerModel) -> Result<ModelUpdate, ModelError> {
        let session = m.header.session;
        if let Some(known) = self.models.iter().find(|k| k.session == session)
            && known.model_id == m.model_id
        {
            return Ok(ModelUpdate::Unchanged);
        }
        let chain = chain_from_model(m)?;
        self.models.retain(|k| k.session != session);
        if self.models.len() >= MODELS_KEPT {
            self.models.remove(0);
        }
        self.models.push(SessionModel {
            session,
            model_id: m.model_id,
            origin: m.origin,
            chain,
        });
        Ok(ModelUpdate::New {
            session,
            model_id: m.model_id,
        })
    }

    /// The model of `session`: (id, [`ModelOrigin`] code), if known.
    pub fn model_of(&self, session: u64) -> Option<(u64, u32)> {
        self.models
            .iter()
            .find(|k| k.session == session)
            .map(|k| (k.model_id, k.origin))
    }

    /// Why the latest sample got no registered target, if it did not.
    pub fn last_refusal(&self) -> Option<Refusal> {
        self.last_refusal
    }

    /// The target for one joint sample; `t_recv_ns` is stamped as `t_reg_recv_ns`
    /// (`t_reg_send_ns` is the shell's, just before it publishes). The sample is read with
    /// its session's digitizer model; without one nothing is computed
    /// ([`TargetFlags::NO_MODEL`]).
    pub fn on_joints(&mut self, sample: &JointSample, t_recv_ns: u64) -> Target {
        // What `register` may capture from: every sample, with its jaw pose when one was
        // computed (none: no model, not finite), judged by [`crate::capture`].
        self.sample_implant = None;
        let target = self.target_of(sample, t_recv_ns);
        self.capture.on_sample(
            sample.header.session,
            sample.header.timeline.t_sample_ns,
            sample.quality,
            self.sample_implant.as_ref(),
        );
        target
    }

    fn target_of(&mut self, sample: &JointSample, t_recv_ns: u64) -> Target {
        let mut target = Target {
            header: sample.header,
            ..Target::default()
        };
        target.header.timeline.t_reg_recv_ns = t_recv_ns;
        target.q_digitizer_rad = sample.q_rad;
        // The gate judges the reading's quality; registration only carries it.
        target.quality = sample.quality;
        let session = sample.header.session;
        let Some(model) = self.models.iter().find(|k| k.session == session) else {
            self.last_refusal = Some(Refusal::NoModel { session });
            target.flags = TargetFlags::NO_MODEL.bits();
            return target;
        };
        if model.model_id != self.cell_model_id {
            // A new session (or arm): its chain replaces the one in use. Samples of one
            // session keep one model, so this happens once per swap.
            self.cell.digitizer = model.chain.clone();
            self.cell_model_id = model.model_id;
            self.last_q = None;
        }
        self.last_refusal = None;
        let n = self.cell.digitizer.n_joints().min(MAX_JOINTS);
        let q = joints_for_chain(sample, n);
        let mut flags = TargetFlags::empty();
        if q[..n].iter().any(|v| !v.is_finite()) {
            flags.insert(TargetFlags::INVALID_INPUT);
            target.flags = flags.bits();
            return target;
        }
        match self.cell.T_D0_implant(&q[..n]) {
            Ok(T_D0_implant) => {
                target.T_D0_implant = pose::to_rows(&T_D0_implant);
                self.last_q = Some(q);
                self.sample_implant = Some(T_D0_implant);
            }
            Err(_) => {
                flags.insert(TargetFlags::INVALID_INPUT);
                target.flags = flags.bits();
                return target;
            }
        }
        // A running base calibration replaces the target: its own slow trajectory under its
        // own registration id (the jaw pose stays the digitizer's, for the gate's rules).
        if let Some(m) = &self.calibration_motion
            && let Some(id) = m.id()
            && let Some(p) = m.target(sample.header.timeline.t_sample_ns)
        {
            target.T_D0_D6 = pose::to_rows(&p);
            target.T_D0_D6_measured = target.T_D0_D6;
            target.registration_id = id;
            target.plan_step = 0;
            flags.insert(TargetFlags::REGISTERED | TargetFlags::CALIBRATION_MOVE);
            target.flags = flags.bits();
            return target;
        }
        let calibration_model = self
            .calibration_models
            .iter()
            .find(|(_, m)| *m != self.cell_model_id)
            .copied();
        if self.registration.is_some()
            && let Some((key, calibrated)) = calibration_model
        {
            // A calibration measured with another arm (or table): its transform places the
            // jaw elsewhere than this arm's readings say.
            self.last_refusal = Some(Refusal::CalibrationModel {
                key,
                calibrated,
                current: self.cell_model_id,
            });
        } else if self.registration.is_some() && self.move_interrupted {
            self.last_refusal = Some(Refusal::MoveInterrupted);
        } else if self.registration.is_some()
            && self.registration_model_id != Some(self.cell_model_id)
        {
            self.last_refusal = Some(Refusal::ModelMismatch {
                registered: self.registration_model_id,
                current: self.cell_model_id,
            });
        } else if self.registration.is_some()
            && let Some(registered) = self.registration_cell_id
            && registered != self.cell_id
        {
            // Captured under another calibration of the cell's transforms: the relation
            // would place the drill elsewhere than where it was captured.
            self.last_refusal = Some(Refusal::CellMismatch {
                registered,
                current: self.cell_id,
            });
        } else if self.registration.is_some() {
            let relation = self.relation_now(sample.header.timeline.t_sample_ns, t_recv_ns);
            if let Some(m) = &self.plan_move {
                flags.insert(TargetFlags::PLANNED_MOVE);
                target.plan_remaining_um = (m.remaining_mm() * 1000.0).round().max(0.0) as u32;
            }
            match self.cell.flange_target(&relation, &q[..n]) {
                Ok(T_D0_D6) => {
                    target.T_D0_D6 = pose::to_rows(&T_D0_D6);
                    target.T_D0_D6_measured = target.T_D0_D6;
                    if let Some(c) = &mut self.compensation
                        && let Ok(T_D0_implant) = pose::from_rows(&target.T_D0_implant)
                        && let Some(cause) =
                            c.apply(&mut target, &T_D0_implant, &T_D0_D6, t_recv_ns)
                    {
                        self.compensation_reset = Some(cause);
                    }
                    flags.insert(TargetFlags::REGISTERED);
                    if self.reloaded {
                        flags.insert(TargetFlags::RELOADED);
                    }
                    target.registration_id = self.registration_id;
                    target.plan_step = self.plan_step;
                }
                Err(_) => flags.insert(TargetFlags::INVALID_INPUT),
            }
        }
        target.flags = flags.bits();
        target
    }

    /// The relation of step `step` (0: the captured one).
    fn step_relation(&self, step: u32) -> Option<Pose> {
        match step {
            0 => self.registration.map(|r| r.T_implant_tool),
            k => self.plan.get(k as usize - 1).map(|(_, p)| *p),
        }
    }

    /// The relation targets are computed with for the sample read at `t_sample_ns`: the
    /// selected step's, or the move's of the moment (advanced while the gate tracks it; at
    /// its end the step is reached and saved).
    fn relation_now(&mut self, t_sample_ns: u64, now_ns: u64) -> Pose {
        let gate = self.gate.view(now_ns);
        let Some(m) = &mut self.plan_move else {
            return self
                .step_relation(self.plan_step)
                .unwrap_or_else(Pose::identity);
        };
        let running = matches!(
            gate,
            GateView::Known { registration_id, .. } if registration_id == m.id
        ) && gate.is_tracking();
        m.advance(t_sample_ns, running);
        let relation = m.relation();
        if m.done() {
            let (step, id) = (m.to_step, m.id);
            self.plan_move = None;
            self.plan_step = step;
            // The step reached is the registration's now; a failed save leaves the move
            // recorded as under way, so a restart applies nothing (conservative).
            if let Err(e) = self.save(id, step, None) {
                self.store_error = Some(e);
            }
        }
        relation
    }

    /// Saves the registration in use under `id` with step `plan_step` and the move under way
    /// (`None`: none). Without a store, nothing (and no error).
    fn save(&self, id: u64, plan_step: u32, planned_move_to: Option<u32>) -> Result<(), String> {
        let (Some(path), Some(r)) = (&self.store, &self.registration) else {
            return Ok(());
        };
        let saved = SavedRegistration {
            version: STORE_VERSION,
            id,
            T_implant_tool: pose::to_rows(&r.T_implant_tool),
            plan_step,
            captured_unix_s: self.captured_unix_s,
            digitizer_model_id: self.registration_model_id,
            T_M6_implant: self.placement.as_ref().map(pose::to_rows),
            cell_id: self.registration_cell_id,
            planned_move_to,
        };
        store::save(path, &saved).map_err(|e| e.to_string())
    }

    /// Keeps the robot's reported pose for the next capture (and the loop's delay).
    pub fn on_feedback(&mut self, feedback: &Feedback) {
        self.capture.on_feedback(feedback);
        if let Some(c) = &mut self.compensation {
            c.on_feedback(feedback);
        }
        if feedback.pose_valid != 0
            && let Ok(p) = pose::from_rows(&feedback.T_D0_D6_actual)
        {
            self.T_D0_D6_actual = Some(p);
        }
    }

    /// Notes the gate's newest command, received at `now_ns` (monotonic).
    pub fn on_command(&mut self, command: &Command, now_ns: u64) {
        self.gate.on_command(command, now_ns);
        // A move along the plan goes no further than the gate has moved the drill.
        if let Some(m) = &mut self.plan_move {
            m.on_command(command);
        }
    }

    /// The gate's state at `now_ns`, as far as registration knows it.
    pub fn gate_view(&self, now_ns: u64) -> GateView {
        self.gate.view(now_ns)
    }

    /// Answers an operator request at `now_ns` (monotonic; judges how fresh the gate's
    /// state is) and `now_unix_s` (saved with a capture). The wire reply is
    /// [`Reply::to_wire`] with [`RegistrationStage::registration_id`].
    pub fn control(&mut self, request: &ControlRequest, now_ns: u64, now_unix_s: u64) -> Reply {
        match ControlOp::from_code(request.op) {
            Some(ControlOp::Register) => self.register(request.arg, now_ns, now_unix_s),
            Some(ControlOp::PlanStep) => self.select_plan_step(request.arg, now_ns),
            Some(ControlOp::PlanUpdate) => self.plan_update(request),
            Some(ControlOp::PlanShow) => Reply::ProposalShown {
                proposal: self.proposals.pending().copied(),
                line: request.arg,
            },
            Some(ControlOp::PlanAccept) => self.plan_accept(request.arg, now_ns),
            Some(ControlOp::PlanRefuse) => match self.proposals.drop_id(request.arg) {
                true => Reply::ProposalRefused { id: request.arg },
                false => Reply::NoSuchProposal {
                    asked: request.arg,
                    pending: self.proposals.pending().map(|p| p.id),
                },
            },
            Some(ControlOp::CalibrationPose) => self.calibration_pose(request, now_ns),
            Some(ControlOp::Query) => Reply::Report(self.summary()),
            Some(other) => Reply::WrongService(other),
            None => Reply::UnknownRequest(request.op),
        }
    }

    /// The registration in use, if any.
    pub fn summary(&self) -> Option<Summary> {
        let r = self.registration.as_ref()?;
        let t = r.T_implant_tool.translation.vector;
        let origin = self
            .models
            .iter()
            .find(|k| Some(k.model_id) == self.registration_model_id)
            .and_then(|k| ModelOrigin::from_code(k.origin));
        Some(Summary {
            id: self.registration_id,
            T_implant_tool_mm: [t.x, t.y, t.z],
            plan_step: self.plan_step,
            reloaded: self.reloaded,
            model_id: self.registration_model_id,
            origin,
            calibration: self.calibration,
            moving_to: self
                .plan_move
                .as_ref()
                .map(|m| (m.to_step, m.remaining_mm(), m.started())),
        })
    }

    fn register(&mut self, plan_step: u32, now_ns: u64, now_unix_s: u64) -> Reply {
        // Checked first: while the robot follows the target nothing else matters.
        let gate = self.gate.view(now_ns);
        if let GateView::Known {
            registration_id, ..
        } = gate
            && gate.is_tracking()
        {
            return Reply::Tracking {
                armed_registration: registration_id,
            };
        }
        let Some(q) = self.last_q else {
            return Reply::NoDigitizerSample;
        };
        // Fresh data only (`[registration.capture]`): a robot pose from a connected output,
        // read within the bound; the newest sample fresh, unflagged and with a jaw pose
        // (`last_q` is then its joints); the jaw still.
        let T_D0_D6_actual = match self.capture.check(now_ns) {
            Ok(Some(p)) => p,
            Ok(None) => return Reply::NoDigitizerSample,
            Err(why) => return Reply::CaptureRefused(why),
        };
        if plan_step as usize > self.plan.len() {
            return Reply::UnknownPlanStep {
                step: plan_step,
                configured: self.plan.len(),
            };
        }
        let n = self.cell.digitizer.n_joints().min(MAX_JOINTS);
        let registration = match self.cell.capture(&q[..n], &T_D0_D6_actual) {
            Ok(r) => r,
            Err(e) => return Reply::CaptureFailed(e.to_string()),
        };
        let id = plan_update::registration_id(registration.id(), self.placement.as_ref());
        if let Some(path) = &self.store {
            let saved = SavedRegistration {
                version: STORE_VERSION,
                id,
                T_implant_tool: pose::to_rows(&registration.T_implant_tool),
                plan_step: 0,
                captured_unix_s: now_unix_s,
                digitizer_model_id: Some(self.cell_model_id),
                T_M6_implant: self.placement.as_ref().map(pose::to_rows),
                cell_id: Some(self.cell_id),
                planned_move_to: None,
            };
            if let Err(e) = store::save(path, &saved) {
                // Not saved means not resumable: refuse rather than run on an unsaved one.
                return Reply::StoreFailed(e.to_string());
            }
        }
        self.registration = Some(registration);
        self.registration_id = id;
        self.registration_model_id = Some(self.cell_model_id);
        self.registration_cell_id = Some(self.cell_id);
        // The capture is where the drill is: its relation is the one applied. A plan step
        // asked for with it is a move along the plan from there, at the feed, once armed.
        self.plan_step = 0;
        self.plan_move = None;
        self.move_interrupted = false;
        self.captured_unix_s = now_unix_s;
        self.reloaded = false;
        if plan_step != 0 {
            return self.start_move(plan_step, now_ns, true);
        }
        match self.summary() {
            Some(s) => Reply::Registered(s),
            None => Reply::NotRegistered,
        }
    }

    /// `plan-update` (see [`crate::plan_update`]): a new `T_M6_implant`, refused while the
    /// gate tracks or when not rigid; the registration in use gets a new id, saved.
    fn plan_update(&mut self, request: &ControlRequest) -> Reply {
        let sender = Sender {
            peer: request.peer,
            pid: request.pid,
            uid: request.uid,
        };
        let policy = self.proposals.policy;
        if !policy.accept {
            return Reply::PlansNotAccepted { sender };
        }
        let placement = match plan_update::vet(request) {
            Ok(p) => p,
            Err(why) => return Reply::NotRigid(why),
        };
        let change = proposal::change(&self.cell.T_M6_implant, &placement);
        if !change.within(&policy) {
            return Reply::PlanChangeTooLarge {
                change,
                max_mm: policy.max_mm,
                max_deg: policy.max_deg,
                sender,
            };
        }
        let p = self.proposals.propose(placement, change, sender);
        Reply::PlanProposed {
            id: p.id,
            change,
            sender,
        }
    }

    /// `plan-accept`: the pending proposal `id` becomes the plan in use (refused while the
    /// gate tracks; bounded again against the plan in use now).
    fn plan_accept(&mut self, id: u32, now_ns: u64) -> Reply {
        let Some(p) = self.proposals.get(id) else {
            return Reply::NoSuchProposal {
                asked: id,
                pending: self.proposals.pending().map(|p| p.id),
            };
        };
        let gate = self.gate.view(now_ns);
        if let GateView::Known {
            registration_id, ..
        } = gate
            && gate.is_tracking()
        {
            return Reply::AcceptWhileTracking {
                armed_registration: registration_id,
            };
        }
        let policy = self.proposals.policy;
        let change = proposal::change(&self.cell.T_M6_implant, &p.placement);
        if !change.within(&policy) {
            self.proposals.drop_id(id);
            return Reply::PlanChangeTooLarge {
                change,
                max_mm: policy.max_mm,
                max_deg: policy.max_deg,
                sender: p.sender,
            };
        }
        let reply = self.apply_placement(p.placement, Some((p.id, p.sender)), now_ns);
        if reply.is_accepted() {
            self.proposals.drop_id(id);
        }
        reply
    }

    /// Replaces the placement targets are computed with; the registration in use gets a new
    /// id, saved.
    fn apply_placement(
        &mut self,
        placement: Pose,
        proposal: Option<(u32, Sender)>,
        now_ns: u64,
    ) -> Reply {
        let over = plan_update::as_override(placement, &self.configured_placement);
        let previous = self.registration_id;
        let mut now = 0;
        if let Some(r) = &self.registration {
            now = plan_update::registration_id(r.id(), over.as_ref());
            if let Some(path) = &self.store {
                let saved = SavedRegistration {
                    version: STORE_VERSION,
                    id: now,
                    T_implant_tool: pose::to_rows(&r.T_implant_tool),
                    plan_step: self.plan_step,
                    captured_unix_s: self.captured_unix_s,
                    digitizer_model_id: self.registration_model_id,
                    T_M6_implant: over.as_ref().map(pose::to_rows),
                    cell_id: self.registration_cell_id,
                    planned_move_to: self.plan_move.map(|m| m.to_step),
                };
                // Not saved means a restart would return to the old plan: refuse instead.
                if let Err(e) = store::save(path, &saved) {
                    return Reply::StoreFailed(e.to_string());
                }
            }
            self.registration_id = now;
        }
        // A move along the plan pending (or paused) keeps needing an arm: its own new id
        // (never an id the gate may still be armed with).
        if let Some(m) = &mut self.plan_move {
            m.id = plan_move::move_id(now, m.to_step, now_ns);
            self.registration_id = m.id;
            now = m.id;
        }
        self.cell.T_M6_implant = placement;
        self.placement = over;
        let t = placement.translation.vector;
        Reply::PlanUpdated {
            T_M6_implant_mm: [t.x, t.y, t.z],
            previous,
            now,
            proposal,
        }
    }

    /// The plan placement targets are computed with (`T_M6_implant`).
    pub fn plan_placement(&self) -> Pose {
        self.cell.T_M6_implant
    }

    /// `calibration-pose` (see [`crate::calibration_pose`]).
    fn calibration_pose(&mut self, request: &ControlRequest, now_ns: u64) -> Reply {
        let gate = self.gate.view(now_ns);
        let Some(m) = &mut self.calibration_motion else {
            return Reply::PoseRefused(crate::calibration_pose::PoseRefusal::Unavailable);
        };
        if request.arg == 0 {
            return Reply::CalibrationEnded(m.end());
        }
        match m.request(request, self.T_D0_D6_actual.as_ref(), gate, now_ns) {
            Ok(a) => Reply::CalibrationMoving(a),
            Err(r) => Reply::PoseRefused(r),
        }
    }

    /// `plan-step` (see [`crate::plan_move`]): refused while the gate tracks; otherwise a
    /// move along the plan to `step` under a new registration id, pending until the gate
    /// tracks that id.
    fn select_plan_step(&mut self, step: u32, now_ns: u64) -> Reply {
        let gate = self.gate.view(now_ns);
        // Tracking, or holding on a reason that clears by itself (it may track again any
        // moment): the operator holds first.
        if let GateView::Known {
            registration_id, ..
        } = gate
            && self.gate.armed_unheld(now_ns)
        {
            return Reply::StepWhileTracking {
                armed_registration: registration_id,
                step,
            };
        }
        if self.registration.is_none() {
            return Reply::NotRegistered;
        }
        if self.move_interrupted {
            return Reply::MoveInterrupted;
        }
        // Relative to the step selected last (the one a pending move goes to).
        let current = self.plan_move.map_or(self.plan_step, |m| m.to_step);
        let step = match step {
            dynreg_messages::PLAN_STEP_NEXT => current.saturating_add(1),
            dynreg_messages::PLAN_STEP_PREV if current == 0 => {
                return Reply::UnknownPlanStep {
                    step: 0,
                    configured: self.plan.len(),
                };
            }
            dynreg_messages::PLAN_STEP_PREV => current - 1,
            k => k,
        };
        if step as usize > self.plan.len() {
            return Reply::UnknownPlanStep {
                step,
                configured: self.plan.len(),
            };
        }
        self.start_move(step, now_ns, false)
    }

    /// Starts a move to `step` (checked to exist) from the relation of the moment, under a
    /// new id, saved as under way.
    fn start_move(&mut self, step: u32, now_ns: u64, captured: bool) -> Reply {
        let Some(to) = self.step_relation(step) else {
            return Reply::UnknownPlanStep {
                step,
                configured: self.plan.len(),
            };
        };
        let from = match &self.plan_move {
            Some(m) => m.relation(),
            None => match self.step_relation(self.plan_step) {
                Some(r) => r,
                None => return Reply::NotRegistered,
            },
        };
        let previous = self.registration_id;
        let id = plan_move::move_id(previous, step, now_ns);
        let m = PlanMove::new(from, to, step, id, self.feed, &self.cell.T_D6_tool);
        // Saved as under way before it is used: a restart mid-move applies nothing.
        if let Err(e) = self.save(id, self.plan_step, Some(step)) {
            return Reply::StoreFailed(e);
        }
        self.plan_move = Some(m);
        self.registration_id = id;
        Reply::StepSelected(MoveSummary {
            step,
            name: self.step_name(step).to_owned(),
            depth_mm: plan_move::depth_mm(&to),
            distance_mm: m.distance_mm,
            angle_deg: m.angle_deg,
            duration_s: m.duration_s(),
            feed_mm_s: self.feed.mm_s,
            id,
            previous,
            captured,
        })
    }
}
