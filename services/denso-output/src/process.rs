//! The output's process: the configuration (and the command line's overrides) into a link
//! and an [`OutputStage`], the gate's commands to the robot, the robot's pose back as
//! feedback; and the final hold on the way out, whatever ended the loop.

use std::time::Duration;

use dynreg_kinematics::denso::pose_to_denso_p;
use dynreg_kinematics::ik::RobotIk;
use dynreg_messages::service::Topic;
use dynreg_messages::{Command, Feedback, Health, OutputMode, OutputStatus, qos};
use dynreg_runtime::heartbeat::Heartbeat;
use dynreg_runtime::process::{Process, Start, enter_realtime, pacing};
use dynreg_runtime::wake::{Flow, paced_loop};
use dynreg_runtime::{ExitReason, Failure, PortsError, TopicPublisher, now_ns};

use crate::link::{self, ActualPose, Hold};
use crate::stage::{Event, OutputSettings, OutputStage, StageOutput};

/// The command line's choices over `[output]`.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// `null`, `variable` or `slave` (none: `output.mode`).
    pub mode: Option<String>,
    /// The controller's address (none: `output.address`).
    pub address: Option<String>,
}

/// The output wakes at least this often in slave mode, where the controller's 8 ms cycle is
/// met from the wake-ups.
const SLAVE_TICK: Duration = Duration::from_millis(1);

/// The output wakes at least this often otherwise, between commands: reconnection, the idle
/// read-back (`actual_refresh_ms`) and the aging of a deferred command are driven from the
/// wake-ups, none of them finer than this. While tracking, every command wakes it.
const TICK: Duration = Duration::from_millis(5);

/// Runs the output's process until a signal or an IPC error; the final hold is written
/// either way once the link is started. The link is built before any port opens.
pub fn run(start: Start, overrides: &Overrides) -> Result<ExitReason, Failure> {
    let config = start.config()?;
    let mut output_config = config.output.clone();
    if let Some(mode) = &overrides.mode {
        output_config.mode.0 = OutputMode::from_name(mode).ok_or_else(|| {
            Failure::new(
                ExitReason::Config,
                format!("--mode {mode:?}: expected null, variable or slave"),
            )
        })?;
    }
    if let Some(address) = &overrides.address {
        output_config.address = address.clone();
    }
    output_config
        .recheck(config.file())
        .map_err(|e| Failure::new(ExitReason::Config, format!("after the command line: {e}")))?;
    let mode = output_config.mode.0;

    // The null sink starts at the robot's home pose, as the simulated controller does.
    let home_q = config.robot_home_rad();
    let robot = RobotIk::new(config.robot_chain())
        .map_err(|e| Failure::new(ExitReason::Config, format!("robot kinematics: {e}")))?;
    let home_flange = config
        .robot_chain()
        .fk(&home_q)
        .map_err(|e| Failure::new(ExitReason::Config, format!("robot home pose: {e}")))?;
    let home = ActualPose {
        p: pose_to_denso_p(&home_flange, robot.fig_of(&home_q)),
        q_rad: Some(home_q),
        t_ns: now_ns(),
    };
    let mut link = link::from_config(&output_config, start.instance()?.as_str(), home);
    let settings = OutputSettings::from_config(&config, &output_config)
        .map_err(|e| Failure::new(ExitReason::Config, format!("robot kinematics: {e}")))?;
    let mut stage = OutputStage::new(settings);

    let Process {
        shutdown,
        ports,
        mut heartbeat,
        realtime,
        ..
    } = start.open_realtime(&config.realtime)?;
    let commands = ports.subscriber::<Command>(Topic::Command, qos::STAGE_SUBSCRIBER_BUFFER)?;
    let feedback = ports.publisher::<Feedback>(Topic::Feedback)?;
    heartbeat.status_mut().mode = mode.code();
    let mut out = StageOutput::with_capacity(qos::STAGE_SUBSCRIBER_BUFFER + 4);
    stage.start(link.as_mut(), &now_ns, &mut out);
    publish(&feedback, &mut out, &mut heartbeat)?;
    // Everything is open: from here on at the plan's priority (opening ran normally
    // scheduled, so a starting stage never held a CPU against the running ones).
    enter_realtime(realtime, &mut heartbeat);
    tracing::info!(mode = mode.name(), address = %output_config.address, "running");

    let mut last_input_ns = 0u64;
    // Reused every wake-up: no allocation on the 2 ms path.
    let mut received: Vec<Command> = Vec::with_capacity(qos::STAGE_SUBSCRIBER_BUFFER);
    // slvMove is answered on the controller's cycle: a step that waits for it is normal, not a
    // stall, up to a cycle.
    let step_bound = match mode {
        OutputMode::Slave => Duration::from_millis(u64::from(output_config.slave_cycle_ms) + 5),
        _ => Duration::from_millis(5),
    };
    // `[wake]`: the event wait, or the opt-in low-latency poll before each input is due.
    let pacing = pacing(&config);
    let tick = match mode {
        OutputMode::Slave => SLAVE_TICK,
        _ => TICK,
    };
    let result = paced_loop(
        commands.listener(),
        tick,
        step_bound,
        pacing,
        &shutdown,
        |wake| -> Result<Flow, PortsError> {
            stage.on_wake(link.as_mut(), &now_ns, &mut out);
            received.clear();
            commands.drain(|c| received.push(*c))?;
            for command in &received {
                heartbeat.count_sample(command.header.seq, command.header.session);
            }
            if !received.is_empty() {
                last_input_ns = now_ns();
            }
            stage.on_commands(link.as_mut(), &received, &now_ns, &mut out);
            stage.on_idle(link.as_mut(), &now_ns, &mut out);
            publish(&feedback, &mut out, &mut heartbeat)?;

            heartbeat.set_input_age(last_input_ns, wake.now_ns);
            let status = heartbeat.status_mut();
            status.state = stage.status().code();
            if stage.status() == OutputStatus::Ok || mode == OutputMode::Null {
                status.health = Health::Ok.code();
            }
            heartbeat.maybe_send(wake.now_ns)?;
            Ok(Flow::Continue)
        },
    );
    // Whatever stopped the loop (a signal, an IPC error): a hold on the wire, then leave
    // (slave mode off, the arm given back).
    stage.final_hold(link.as_mut(), &now_ns, &mut out);
    if let Err(e) = publish(&feedback, &mut out, &mut heartbeat) {
        tracing::warn!("the final feedback could not be published: {e}");
    }
    result.map_err(|e| Failure::new(ExitReason::Ipc, e))?;
    Ok(ExitReason::Stopped)
}

/// Publishes the stage's feedback and logs its events (refusals once per run, not per
/// command).
fn publish(
    feedback: &TopicPublisher<Feedback>,
    out: &mut StageOutput,
    heartbeat: &mut Heartbeat,
) -> Result<(), PortsError> {
    for event in out.events.drain(..) {
        match event {
            Event::Connected => {
                tracing::info!("connected to the controller");
                heartbeat.set_health(Health::Ok, "connected");
            }
            Event::LinkFailed(e) => {
                tracing::error!("{e}");
                heartbeat.count_error(&e.to_string());
                heartbeat.status_mut().health = Health::Degraded.code();
            }
            Event::Refusing(why) => {
                tracing::warn!(refusal = %why.code, "refusing commands: {why}");
                heartbeat.set_health(Health::Degraded, &format!("refusing: {}", why.code));
            }
            Event::ControllerErrorLatched => {
                tracing::error!(
                    "controller error latched: not reconnecting, nothing sent until the gate \
                     has seen it (then reset and arm)"
                );
                heartbeat.set_health(Health::Failed, "controller error latched");
            }
            Event::ControllerErrorAcknowledged => {
                tracing::warn!(
                    "the gate saw the controller error: reconnecting; motion after reset and arm"
                );
                heartbeat.set_health(Health::Degraded, "controller error acknowledged");
            }
            Event::Resumed { refused } => {
                tracing::info!(refused, "commands pass vetting again");
                heartbeat.set_health(Health::Ok, "commands pass vetting");
            }
            Event::FinalHold(hold) => match hold {
                Hold::Written(_) => {
                    tracing::info!("final hold written: the robot stays at the reference pose")
                }
                Hold::OnShutdown => tracing::info!("final hold: leaving slave mode halts the arm"),
                Hold::NotConnected => tracing::warn!(
                    "no final hold: not connected (the controller keeps its last, vetted target)"
                ),
                Hold::NoPose => tracing::warn!("no final hold: no pose known to hold at"),
            },
        }
    }
    let mut result = Ok(());
    for fb in out.feedback.drain(..) {
        if let Err(e) = feedback.send(fb) {
            result = Err(e);
        }
    }
    result
}
