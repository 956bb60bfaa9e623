//! The process: its ports, the server and the loop that feeds one from the other.

use std::net::IpAddr;
use std::time::Duration;

use dynreg_messages::service::Topic;
use dynreg_messages::{Command, Feedback, Health, Target, qos};
use dynreg_recording::frames::{CellFrames, STATIC_FRAME_PERIOD_NS};
use dynreg_recording::writer::ClockAnchor;
use dynreg_runtime::process::{Process, Start};
use dynreg_runtime::wake::{Flow, timer_loop};
use dynreg_runtime::{ExitReason, Failure, PortsError};

use crate::server::LiveServer;
use crate::view::{Input, LiveView};

/// How often the view drains its inputs: 100 Hz, twice the frames' rate, a small fraction
/// of what its subscribers buffer (256 samples, half a second).
const DRAIN_PERIOD: Duration = Duration::from_millis(10);

/// Where to listen, overriding `[foxglove]`.
#[derive(Debug, Clone, Default)]
pub struct Listen {
    /// The address.
    pub bind: Option<IpAddr>,
    /// The port (0: any free one, logged).
    pub port: Option<u16>,
}

/// Runs the view until SIGINT/SIGTERM.
pub fn run(start: Start, listen: &Listen) -> Result<ExitReason, Failure> {
    let cell = start.config()?;
    let bind = listen.bind.unwrap_or_else(|| cell.foxglove.bind_ip());
    let port = listen.port.unwrap_or(cell.foxglove.port);
    let Process {
        instance,
        shutdown,
        ports,
        mut heartbeat,
        ..
    } = start.open()?;
    let buffer = qos::STAGE_SUBSCRIBER_BUFFER;
    let target = ports.polled_subscriber::<Target>(Topic::Target, buffer)?;
    let command = ports.polled_subscriber::<Command>(Topic::Command, buffer)?;
    let feedback = ports.polled_subscriber::<Feedback>(Topic::Feedback, buffer)?;
    // A port in use is the configuration's to fix: exit 2, which the supervisor does not
    // restart; the set runs on without the view.
    let server = LiveServer::start(&instance, bind, port)
        .map_err(|e| Failure::new(ExitReason::Config, e))?;
    tracing::info!(url = %format!("ws://{bind}:{}", server.port()), "serving the live view");
    let anchor = ClockAnchor::now();
    let offset = i128::from(anchor.realtime_unix_ns) - i128::from(anchor.monotonic_ns);
    let mut view = LiveView::new(
        // A client may connect at any time: the static frame is repeated for it.
        CellFrames::new(cell.cell.T_D0_M0.pose(), cell.cell.T_D6_tool.pose())
            .repeating_static(STATIC_FRAME_PERIOD_NS),
        offset,
    );
    let mut out = Vec::new();
    let mut last_input_ns = 0u64;
    let result = timer_loop(
        DRAIN_PERIOD,
        &shutdown,
        |wake| -> Result<Flow, PortsError> {
            out.clear();
            let mut n = target.drain(|t| view.process(Input::Target(t), &mut out))?;
            n += command.drain(|c| view.process(Input::Command(c), &mut out))?;
            n += feedback.drain(|f| view.process(Input::Feedback(f), &mut out))?;
            for p in &out {
                server.publish(p);
            }
            if n > 0 {
                last_input_ns = wake.now_ns;
                heartbeat.count_messages(n as u64);
            }
            heartbeat.set_input_age(last_input_ns, wake.now_ns);
            heartbeat.status_mut().health = Health::Ok.code();
            heartbeat.maybe_send(wake.now_ns)?;
            Ok(Flow::Continue)
        },
    );
    server.stop();
    result.map_err(|e| Failure::new(ExitReason::Internal, e))?;
    Ok(ExitReason::Stopped)
}
