//! The process: its subscriptions, the loop that turns them into the published state
//! document, the page's server and the buttons' thread.
//!
//! The loop drains polled subscribers every [`DRAIN_PERIOD`] (no publisher ever waits on
//! it: dynreg's publishers drop a full subscriber's oldest sample) into fixed-size rings,
//! and publishes the document every [`PUBLISH_PERIOD`]; it never waits on HTTP, which runs
//! on the server's own threads ([`crate::server`]).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use dynreg_messages::service::{Instance, Topic};
use dynreg_messages::{Feedback, Health, ProcessKind, StageStatus, Target, qos};
use dynreg_runtime::ports::{Svc, ipc_config};
use dynreg_runtime::process::{Process, Start};
use dynreg_runtime::wake::{Flow, timer_loop};
use dynreg_runtime::{ExitReason, Failure, PortsError};
use dynreg_safety::gate::jaw::JawLimits;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::control::ControlThread;
use crate::plots::Plots;
use crate::server::{PageServer, Published};
use crate::snapshot::{CalibrationView, Heard, NodeSeen};

/// How often the loop drains its inputs: 100 Hz, a small fraction of what its subscribers
/// buffer (256 samples, half a second at 500 Hz).
const DRAIN_PERIOD: Duration = Duration::from_millis(10);

/// How often the state document is remade: 5 Hz (the page polls at 4 Hz).
const PUBLISH_PERIOD_NS: u64 = 200_000_000;

/// How often the node list is read (liveness, as `dynreg status` reads it): 1 Hz.
const NODES_PERIOD_NS: u64 = 1_000_000_000;

/// Where to serve, overriding `[operator] bind`.
#[derive(Debug, Clone, Default)]
pub struct Listen {
    /// The address and port (port 0: any free one).
    pub bind: Option<SocketAddr>,
}

/// The processes of `instance` in iceoryx2's node list.
fn list_nodes(instance: &Instance, out: &mut Vec<NodeSeen>) {
    out.clear();
    let prefix = format!("dynreg.{}.", instance.as_str());
    let listed = Node::<Svc>::list(ipc_config(), |state| {
        let (details, alive) = match &state {
            NodeState::Alive(view) => (view.details().clone(), true),
            NodeState::Dead(view) => (view.details().clone(), false),
            _ => (None, false),
        };
        if let Some(details) = details
            && let Some(stage) = details.name().to_string().strip_prefix(&prefix)
        {
            out.push(NodeSeen {
                stage: stage.to_owned(),
                pid: details.process_id().value() as u32,
                alive,
            });
        }
        CallbackProgression::Continue
    });
    if let Err(e) = listed {
        tracing::warn!("cannot list iceoryx2 nodes: {e:?}");
    }
}

/// Runs the page until SIGINT/SIGTERM.
pub fn run(start: Start, listen: &Listen) -> Result<ExitReason, Failure> {
    let cell = start.config()?;
    let bind = listen.bind.unwrap_or_else(|| cell.operator.bind_addr());
    if listen.bind.is_some() && !bind.ip().is_loopback() && !cell.operator.allow_remote {
        return Err(Failure::new(
            ExitReason::Config,
            format!("--bind {bind} is not a loopback address and [operator] allow_remote is off"),
        ));
    }
    let calibration: Vec<CalibrationView> = cell
        .calibration
        .applied
        .iter()
        .map(CalibrationView::of)
        .collect();
    let Process {
        instance,
        shutdown,
        ports,
        mut heartbeat,
        ..
    } = start.open()?;
    let buffer = qos::STAGE_SUBSCRIBER_BUFFER;
    let status = ports.polled_subscriber::<StageStatus>(Topic::Status, buffer)?;
    let target = ports.polled_subscriber::<Target>(Topic::Target, buffer)?;
    let feedback = ports.polled_subscriber::<Feedback>(Topic::Feedback, buffer)?;
    let (control, buttons) = ControlThread::start(instance.clone())
        .map_err(|e| Failure::new(ExitReason::Internal, e))?;
    let published = Arc::new(Published::default());
    // A port in use is the configuration's to fix: exit 2, which the supervisor does not
    // restart; the set runs on without the page.
    let server = match PageServer::start(bind, Arc::clone(&published), buttons) {
        Ok(s) => s,
        Err(e) => {
            control.stop();
            return Err(Failure::new(ExitReason::Config, e));
        }
    };
    let url = format!("http://{}/", server.addr());
    tracing::info!(%url, "serving the operator page");

    let mut heard = Heard::new();
    let mut plots = Plots::new(JawLimits::from_config(&cell.gate));
    let mut nodes = Vec::with_capacity(16);
    let (mut next_publish, mut next_nodes) = (0u64, 0u64);
    let mut last_input_ns = 0u64;
    let result = timer_loop(
        DRAIN_PERIOD,
        &shutdown,
        |wake| -> Result<Flow, PortsError> {
            let now = wake.now_ns;
            let mut n = status.drain(|s| heard.heartbeat(s))?;
            n += target.drain(|t| plots.target(t))?;
            n += feedback.drain(|f| plots.feedback(f))?;
            if n > 0 {
                last_input_ns = now;
                heartbeat.count_messages(n as u64);
            }
            if now >= next_nodes {
                list_nodes(&instance, &mut nodes);
                heard.nodes(&nodes);
                next_nodes = now + NODES_PERIOD_NS;
            }
            if now >= next_publish {
                let snapshot = heard.snapshot(instance.as_str(), &calibration, &plots, now);
                match serde_json::to_string(&snapshot) {
                    Ok(json) => published.set(json),
                    Err(e) => tracing::error!("cannot encode the page's state: {e}"),
                }
                next_publish = now + PUBLISH_PERIOD_NS;
            }
            heartbeat.set_input_age(last_input_ns, now);
            // The page's address in the heartbeat: `dynreg status` shows where it is.
            heartbeat.set_health(Health::Ok, &url);
            heartbeat.maybe_send(now)?;
            Ok(Flow::Continue)
        },
    );
    server.stop();
    control.stop();
    result.map_err(|e| Failure::new(ExitReason::Internal, e))?;
    Ok(ExitReason::Stopped)
}

/// The process kind this crate runs.
pub const KIND: ProcessKind = ProcessKind::Operator;
