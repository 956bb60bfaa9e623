//! Registration's process: the configuration into a [`RegistrationStage`], the joints
//! into targets, the operator's control service, the heartbeat.

use std::path::PathBuf;
use std::time::Duration;

use dynreg_config::CellConfig;
use dynreg_kinematics::RobotIk;
use dynreg_messages::service::{ControlService, Topic};
use dynreg_messages::{
    Command, ControlOp, DigitizerModel, Feedback, Health, JointSample, ModelOrigin, Target, qos,
};
use dynreg_runtime::process::{Process, Start, enter_realtime, pacing};
use dynreg_runtime::wake::{Flow, STEP_BOUND, paced_loop};
use dynreg_runtime::{ExitReason, Failure, PortsError, now_ns};

use crate::calibration::CalibrationInUse;
use crate::calibration_pose::{CalibrationMotion, MoveLimits};
use crate::registration::Cell;
use crate::stage::{ModelUpdate, RegistrationStage};

/// Runs registration's process until a signal or an IPC error. `store`: where the captured
/// registration is saved and reloaded from (none: not persisted).
pub fn run(start: Start, store: Option<PathBuf>) -> Result<ExitReason, Failure> {
    let config = start.config()?;
    let (mut stage, calibration) = stage_from_config(&config, store)?;
    let mut last_compensation_log_ns = 0u64;

    let Process {
        shutdown,
        ports,
        mut heartbeat,
        realtime,
        ..
    } = start.open_realtime(&config.realtime)?;
    let joints = ports.subscriber::<JointSample>(Topic::Joints, qos::STAGE_SUBSCRIBER_BUFFER)?;
    // Paced by the joints alone: the feedback and the session's model are read on each
    // wake-up (acquisition sends a model before the session's first sample), so they cost no
    // wake-up of their own.
    let feedback =
        ports.polled_subscriber::<Feedback>(Topic::Feedback, qos::STAGE_SUBSCRIBER_BUFFER)?;
    let models = ports
        .polled_subscriber::<DigitizerModel>(Topic::Digitizer, qos::STAGE_SUBSCRIBER_BUFFER)?;
    // The gate's state (no `register` while it tracks): read on every wake-up, never waited
    // for. 64 commands are 128 ms at 500 Hz; only the newest matters.
    let commands = ports.polled_subscriber::<Command>(Topic::Command, 64)?;
    let targets = ports.publisher::<Target>(Topic::Target)?;
    let control = ports.control_server(ControlService::Registration)?;
    // Everything is open: from here on at the plan's priority (opening ran normally
    // scheduled, so a starting stage never held a CPU against the running ones).
    enter_realtime(realtime, &mut heartbeat);
    tracing::info!("running");

    // `[wake]`: the event wait, or the opt-in low-latency poll before each input is due.
    let pacing = pacing(&config);
    let mut last_input_ns = 0u64;
    let mut last_refusal = None;
    paced_loop(
        joints.listener(),
        Duration::from_millis(10),
        STEP_BOUND,
        pacing,
        &shutdown,
        |_wake| -> Result<Flow, PortsError> {
            feedback.drain(|fb| stage.on_feedback(fb))?;
            let t_commands = now_ns();
            commands.drain(|c| stage.on_command(c, t_commands))?;
            // Models first: acquisition sends a session's model before its first sample.
            models.drain(|m| match stage.on_model(m) {
                Ok(ModelUpdate::New { session, model_id }) => tracing::info!(
                    session = format!("{session:016x}"),
                    model = format!("{model_id:016x}"),
                    origin = ModelOrigin::from_code(m.origin).map_or("unknown", |o| o.name()),
                    device = %m.device,
                    "digitizer model in use for the session"
                ),
                Ok(ModelUpdate::Unchanged) => {}
                Err(e) => tracing::warn!(
                    session = format!("{:016x}", m.header.session),
                    "digitizer model refused: {e}"
                ),
            })?;
            let mut send_error = None;
            joints.drain(|sample| {
                let t_recv = now_ns();
                let mut target = stage.on_joints(sample, t_recv);
                target.header.timeline.t_reg_send_ns = now_ns();
                if let Err(e) = targets.send(target) {
                    send_error = Some(e);
                }
                last_input_ns = t_recv;
                heartbeat.count_sample(sample.header.seq, sample.header.session);
            })?;
            if let Some(e) = send_error {
                return Err(e);
            }
            // A filter restart is logged, at most once a second (a stream of NaN would flood).
            if let Some(cause) = stage.take_compensation_reset() {
                let now = now_ns();
                if now.saturating_sub(last_compensation_log_ns) >= 1_000_000_000 {
                    last_compensation_log_ns = now;
                    let delay = stage.compensation().map(|c| c.delay());
                    tracing::info!(
                        horizon_ms = delay.map(|d| d.horizon_ns() as f64 / 1e6),
                        robot_delay_measured = delay.map(|d| d.robot_measured()),
                        "compensation filter restarted: {cause}"
                    );
                }
            }
            if let Some(e) = stage.take_store_error() {
                tracing::warn!(
                    "the end of a plan move was not saved (a restart will refuse it): {e}"
                );
            }
            if stage.last_refusal() != last_refusal {
                last_refusal = stage.last_refusal();
                match last_refusal {
                    Some(why) => tracing::warn!(?why, "no registered targets: {why}"),
                    None => tracing::info!("targets computed again"),
                }
            }
            control.serve(|request| {
                let reply = stage.control(request, now_ns(), dynreg_bb::clock::unix_now_s());
                // Who asked (the pid as iceoryx2 records the client's node, the uid as the
                // client reports it): every request is logged.
                tracing::info!(
                    pid = request.pid,
                    uid = request.uid,
                    peer = request.peer.socket_addr().map(|p| p.to_string()),
                    code = %reply.code(),
                    accepted = reply.is_accepted(),
                    "operator request {}: {reply}",
                    ControlOp::from_code(request.op).map_or("unknown", |op| op.name()),
                );
                reply.to_wire(stage.registration_id())
            })?;
            let now = now_ns();
            heartbeat.status_mut().registration_id = stage.registration_id();
            heartbeat.set_input_age(last_input_ns, now);
            let health = if last_input_ns == 0 {
                Health::Starting
            } else if now.saturating_sub(last_input_ns) < 100_000_000 {
                Health::Ok
            } else {
                // Upstream went quiet: the gate holds; registration itself is fine.
                Health::Degraded
            };
            if heartbeat.due(now) {
                // The detail allocates: made only when a heartbeat goes out.
                let detail = match stage.last_refusal() {
                    Some(why) => why.to_string(),
                    None if stage.plan_move().is_some() => {
                        stage.plan_move_detail().unwrap_or_default()
                    }
                    None if stage.registration_id() == 0 => "not registered".into(),
                    None if stage.reloaded() => "registered (reloaded)".into(),
                    None => "registered".into(),
                };
                let detail = match &calibration {
                    Some(c) => format!("{detail}, {}", c.short()),
                    None => detail,
                };
                heartbeat.set_health(health, &detail);
            }
            heartbeat.maybe_send(now)?;
            Ok(Flow::Continue)
        },
    )
    .map_err(|e| Failure::new(ExitReason::Ipc, e))?;
    Ok(ExitReason::Stopped)
}

/// Registration's stage as the configuration sets it up (cell, plan, feed, plan policy,
/// calibration, calibration moves, capture limits, compensation), each choice logged; and
/// the calibration in use, for the heartbeat's detail.
#[allow(non_snake_case)]
pub fn stage_from_config(
    config: &CellConfig,
    store: Option<PathBuf>,
) -> Result<(RegistrationStage, Option<CalibrationInUse>), Failure> {
    let cell = Cell {
        digitizer: config.digitizer_chain(),
        T_D0_M0: config.cell.T_D0_M0.pose(),
        T_M6_implant: config.cell.T_M6_implant.pose(),
        T_D6_tool: config.cell.T_D6_tool.pose(),
    };
    let plan = config
        .plan
        .steps
        .iter()
        .map(|s| (s.name.clone(), s.T_implant_tool()))
        .collect();
    let mut stage = RegistrationStage::new(cell, plan, store)
        .map_err(|e| Failure::new(ExitReason::Input, e))?;
    // `[plan]`: moves along the plan are fed (docs/gate.md, "Moving along the plan").
    stage.set_feed(crate::plan_move::Feed {
        mm_s: config.plan.feed_mm_s,
        deg_s: config.plan.feed_deg_s,
    });
    // `[igtl] accept_plans`: plans from the network are proposals (docs/slicer.md).
    stage.set_plan_policy(crate::proposal::Policy {
        accept: config.igtl.accept_plans,
        max_mm: config.igtl.max_plan_change_mm,
        max_deg: config.igtl.max_plan_change_deg,
    });
    // Which calibration the cell computes with: every file in the log, its id in replies.
    let calibration = CalibrationInUse::of(config);
    match &calibration {
        Some(c) => {
            for line in &c.lines {
                tracing::info!(calibration = c.short(), "calibration in use: {line}");
            }
        }
        None => tracing::info!("no calibration files: the nominal [cell] transforms are used"),
    }
    stage.set_calibration(calibration.as_ref().map(|c| c.id));
    stage.set_calibration_models(crate::calibration::digitizer_models(config));
    // `dynreg calibrate base`'s moves, vetted with the robot's inverse kinematics.
    let limits = MoveLimits {
        workspace_min_mm: config.gate.workspace_min_mm,
        workspace_max_mm: config.gate.workspace_max_mm,
        max_move_mm: config.calibration.base.max_move_mm,
        speed_mm_s: config.calibration.base.speed_mm_s,
        speed_deg_s: config.calibration.base.speed_deg_s,
    };
    match RobotIk::new(config.robot_chain()) {
        Ok(ik) => stage.set_calibration_motion(CalibrationMotion::new(
            limits,
            ik,
            config.robot_home_rad(),
        )),
        Err(e) => tracing::warn!("no calibration moves: the robot's inverse kinematics: {e}"),
    }
    if stage.registration_id() != 0 {
        tracing::info!(
            registration = format!("{:016x}", stage.registration_id()),
            "resumed the saved registration"
        );
    }
    // `[registration.capture]`: what `register` captures from.
    stage.set_capture_limits(crate::capture::CaptureLimits::from_config(
        &config.registration.capture,
    ));
    // `[registration.compensation]`: the jaw filtered and predicted (docs/tracking.md).
    stage.set_compensation(crate::compensation::Compensation::from_config(config));
    if stage.compensation().is_some() {
        let c = &config.registration.compensation;
        tracing::info!(
            bandwidth_hz = c.bandwidth_hz,
            max_horizon_ms = c.max_horizon_ms,
            max_distance_mm = c.max_distance_mm,
            max_angle_deg = c.max_angle_deg,
            "latency compensation on"
        );
    }
    Ok((stage, calibration))
}
