//! The gate's process: the configuration into a [`Gate`], the gate between the targets and
//! the commands, the operator's control service, the heartbeat; and the final hold on the
//! way out, whatever ended the loop.

use std::time::Duration;

use dynreg_config::CellConfig;
use dynreg_config::commissioning::ArmPermit;
use dynreg_kinematics::ik::RobotIk;
use dynreg_messages::service::{ControlService, Topic};
use dynreg_messages::{Command, ControlOp, Feedback, GateState, Health, Target, Text, qos};
use dynreg_runtime::process::{Process, Start, enter_realtime, pacing};
use dynreg_runtime::wake::{Flow, STEP_BOUND, paced_loop};
use dynreg_runtime::{ExitReason, Failure, PortsError, now_ns};

use crate::gate::Gate;

/// The gate wakes at least this often when no target and no timed rule wakes it: for the
/// operator's requests and the heartbeat. Every timed rule has its own deadline
/// ([`Gate::next_wake_ns`]), met to the microsecond, so the tick bounds no hold.
const TICK: Duration = Duration::from_millis(10);

/// The gate as the configuration sets it up: the robot's kinematics, `[gate]`, the
/// commissioning permit, whether a simulated controller's synthetic feedback is allowed,
/// the plan's feed.
pub fn gate_from_config(config: &CellConfig) -> Result<Gate, Failure> {
    let robot = RobotIk::new(config.robot_chain())
        .map_err(|e| Failure::new(ExitReason::Config, format!("robot kinematics: {e}")))?;
    let mut gate = Gate::new(&config.gate, robot, config.robot_home_rad())
        .map_err(|e| Failure::new(ExitReason::Config, e))?;
    gate.allow_synthetic(config.output.simulated_controller());
    gate.set_commissioning(ArmPermit::from_cell(config));
    gate.set_plan_feed(config.plan.feed_mm_s, config.plan.feed_deg_s);
    Ok(gate)
}

/// Runs the gate's process until a signal or an IPC error; the final hold is sent either
/// way. The gate is built before any port opens: a refused configuration opens nothing.
pub fn run(start: Start) -> Result<ExitReason, Failure> {
    let config = start.config()?;
    let mut gate = gate_from_config(&config)?;
    let Process {
        shutdown,
        ports,
        mut heartbeat,
        realtime,
        ..
    } = start.open_realtime(&config.realtime)?;
    let targets = ports.subscriber::<Target>(Topic::Target, qos::STAGE_SUBSCRIBER_BUFFER)?;
    // Paced by the targets: the output's feedback is read on every wake-up, and its
    // timeout is a deadline of the loop (`next_deadline_ns`), so it needs no wake-up.
    let feedback =
        ports.polled_subscriber::<Feedback>(Topic::Feedback, qos::STAGE_SUBSCRIBER_BUFFER)?;
    let commands = ports.publisher::<Command>(Topic::Command)?;
    let control = ports.control_server(ControlService::Gate)?;
    // Everything is open: from here on at the plan's priority (opening ran normally
    // scheduled, so a starting stage never held a CPU against the running ones).
    enter_realtime(realtime, &mut heartbeat);
    tracing::info!(state = %gate.state(), mode = %gate.mode(), "running");

    // `[wake]`: the event wait, or the opt-in low-latency poll before each input is due.
    let pacing = pacing(&config);
    let mut last_state = gate.state();
    let mut last_reasons = gate.reasons();
    let result = paced_loop(
        targets.listener(),
        TICK,
        STEP_BOUND,
        pacing,
        &shutdown,
        |wake| -> Result<Flow, PortsError> {
            feedback.drain(|fb| gate.on_feedback(fb, now_ns()))?;
            let mut send_error = None;
            targets.drain(|target| {
                let t_recv = now_ns();
                let mut decision = gate.on_target(target, t_recv);
                decision.command.header.timeline.t_gate_recv_ns = t_recv;
                decision.command.header.timeline.t_gate_send_ns = now_ns();
                if let Err(e) = commands.send(decision.command) {
                    send_error = Some(e);
                }
                heartbeat.count_sample(target.header.seq, target.header.session);
            })?;
            if let Some(e) = send_error {
                return Err(e);
            }
            control.serve(|request| {
                let reply = gate.request(request, now_ns());
                // Who asked, for the record (the pid as iceoryx2 records the client's node,
                // the uid as the client reports it).
                tracing::info!(
                    op = %op_name(request.op),
                    pid = request.pid,
                    uid = request.uid,
                    requested_registration = request.registration_id,
                    code = %reply.code(),
                    armed_registration = gate.registration_id(),
                    "operator request: {reply}"
                );
                gate.reply(&reply, request.token)
            })?;
            let now = now_ns();
            if let Some(mut decision) = gate.on_tick(now) {
                decision.command.header.timeline.t_gate_send_ns = now_ns();
                commands.send(decision.command)?;
            }
            // State changes are logged; reason changes (limiter bits can change every sample)
            // only at debug level, so the 2 ms loop never floods the log.
            if gate.state() != last_state {
                tracing::info!(reasons = %gate.reasons(), "gate {} → {}", last_state, gate.state());
                last_state = gate.state();
                last_reasons = gate.reasons();
            } else if gate.reasons() != last_reasons {
                tracing::debug!(reasons = %gate.reasons(), "gate reasons changed");
                last_reasons = gate.reasons();
            }
            let status = heartbeat.status_mut();
            status.state = gate.state().code();
            status.reasons = gate.reasons().bits();
            status.mode = gate.mode().code();
            status.holds = gate.holds().count;
            status.registration_id = gate.registration_id();
            status.input_age_ns = gate.input_age_ns(now);
            status.health = match gate.state() {
                GateState::Faulted => Health::Degraded,
                _ => Health::Ok,
            }
            .code();
            if heartbeat.due(now) {
                // The summary allocates: made only when a heartbeat goes out.
                heartbeat.status_mut().detail = Text::new(&gate.summary(now));
                heartbeat.maybe_send(now)?;
            }
            let _ = wake;
            // Wake exactly when a timed rule falls due (stale input, its repeat and fault,
            // the output's timeout), if before the next tick.
            Ok(match gate.next_wake_ns(now_ns()) {
                Some(due) => Flow::ContinueUntil(due),
                None => Flow::Continue,
            })
        },
    );
    // Whatever ended the loop (a signal, an IPC error), the last command lets nothing move:
    // a restarted gate, or none, must not find the output following a stale command.
    let mut last = gate.final_hold(now_ns());
    last.command.header.timeline.t_gate_send_ns = now_ns();
    match commands.send(last.command) {
        Ok(_) => tracing::info!(state = %last.state(), "final hold sent: nothing moves"),
        Err(e) => tracing::error!("the final hold could not be sent: {e}"),
    }
    result.map_err(|e| Failure::new(ExitReason::Ipc, e))?;
    Ok(ExitReason::Stopped)
}

/// A request's op for the log (its code when unknown).
fn op_name(code: u32) -> String {
    ControlOp::from_code(code).map_or_else(|| format!("op {code}"), |op| op.to_string())
}
