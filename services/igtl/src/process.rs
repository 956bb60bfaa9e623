//! The OpenIGTLink server's process: the pipeline's topics and the TCP clients into
//! [`IgtlTask`], its frames out to the clients, its plan-updates to registration's control
//! service.

use std::net::SocketAddr;
use std::time::Duration;

use dynreg_config::CellConfig;
use dynreg_messages::service::{ControlService, Topic};
use dynreg_messages::{Command, Feedback, Health, StageStatus, Target};
use dynreg_runtime::process::{Process, Start};
use dynreg_runtime::wake::{Flow, timer_loop};
use dynreg_runtime::{ExitReason, Failure, PortsError, now_ns};

use crate::clients::{Clients, DropReason, Limits, Polled};
use crate::task::{Devices, IgtlTask, Input, Note, Output, PlanAnswer, TaskConfig};
use crate::wire::{DeviceName, HEADER_SIZE};

/// How long a plan-update may wait for registration's answer (it answers within its 10 ms
/// wake-up; the loop is off the hot path).
const PLAN_ANSWER_TIMEOUT: Duration = Duration::from_millis(300);

/// A port that cannot be listened on is tried again this often.
const REBIND_EVERY_NS: u64 = 1_000_000_000;

fn device(name: &str) -> Result<DeviceName, Failure> {
    DeviceName::new(name).map_err(|e| Failure::new(ExitReason::Config, e))
}

/// The task as `[igtl]` sets it up; a device name that OpenIGTLink cannot carry is refused.
pub fn task_from_config(config: &CellConfig) -> Result<IgtlTask, Failure> {
    let igtl = &config.igtl;
    let d = &igtl.devices;
    Ok(IgtlTask::new(TaskConfig {
        devices: Devices {
            target: device(&d.target)?,
            commanded: device(&d.commanded)?,
            actual: device(&d.actual)?,
            status: device(&d.status)?,
            plan: device(&d.plan)?,
        },
        period_ns: igtl.period_ns(),
        T_D6_tool: config.T_D6_tool(),
        plan_updates: igtl.plan_updates,
    }))
}

/// Runs the server's process until a signal or an IPC error. The task is built before any
/// port opens; a port that cannot be listened on is retried every second meanwhile.
pub fn run(start: Start) -> Result<ExitReason, Failure> {
    let config = start.config()?;
    let mut task = task_from_config(&config)?;
    let igtl = &config.igtl;
    let address = SocketAddr::new(igtl.bind_ip(), igtl.port);
    let limits = Limits {
        max_clients: igtl.max_clients as usize,
        queue_bytes: igtl.client_queue_kib as usize * 1024,
        stall_timeout_ns: u64::from(igtl.client_stall_ms) * 1_000_000,
        // A TRANSFORM is 120 bytes; anything near this is not for dynreg.
        max_body: 64 * 1024 - HEADER_SIZE as u64,
    };

    let Process {
        shutdown,
        ports,
        mut heartbeat,
        ..
    } = start.open()?;
    // Polled, never waited on: the pipeline's publishers wake no one for this process.
    let targets = ports.polled_subscriber::<Target>(Topic::Target, 64)?;
    let commands = ports.polled_subscriber::<Command>(Topic::Command, 64)?;
    let feedback = ports.polled_subscriber::<Feedback>(Topic::Feedback, 64)?;
    let status = ports.polled_subscriber::<StageStatus>(Topic::Status, 64)?;
    let control = ports.control_client(ControlService::Registration)?;

    let mut clients: Option<Clients> = None;
    let mut bind_error = String::new();
    let mut last_bind_ns = 0u64;
    let (mut t, mut c, mut f, mut h) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut polled = Polled::default();
    let mut output = Output::default();
    let mut dropped = Vec::new();
    let mut new_clients = Vec::new();
    let mut last_input_ns = 0u64;
    let period = Duration::from_nanos(igtl.period_ns().min(10_000_000));
    tracing::info!(%address, rate_hz = igtl.rate_hz, "running");
    timer_loop(period, &shutdown, |wake| -> Result<Flow, PortsError> {
        let now = wake.now_ns;
        if clients.is_none() && (last_bind_ns == 0 || now >= last_bind_ns + REBIND_EVERY_NS) {
            last_bind_ns = now;
            match Clients::bind(address, limits) {
                Ok(c) => {
                    tracing::info!(%address, "listening for OpenIGTLink clients");
                    clients = Some(c);
                    bind_error.clear();
                }
                Err(e) => {
                    let text = format!("cannot listen on {address}: {e}");
                    if text != bind_error {
                        tracing::error!("{text}; retrying every second");
                        heartbeat.count_error(&text);
                        bind_error = text;
                    }
                }
            }
        }
        t.clear();
        c.clear();
        f.clear();
        h.clear();
        targets.drain(|x| t.push(*x))?;
        commands.drain(|x| c.push(*x))?;
        feedback.drain(|x| f.push(*x))?;
        status.drain(|x| h.push(*x))?;
        if !(t.is_empty() && c.is_empty() && f.is_empty()) {
            last_input_ns = now;
        }
        polled.accepted.clear();
        polled.received.clear();
        polled.dropped.clear();
        polled.skipped.clear();
        new_clients.clear();
        if let Some(clients) = clients.as_mut() {
            clients.poll(now, &mut polled);
        }
        for (id, e) in &polled.skipped {
            tracing::warn!(client = id, "message skipped: {e}");
        }
        for (id, peer) in &polled.accepted {
            tracing::info!(client = id, %peer, "client connected");
            new_clients.push(*id);
        }
        output.clear();
        task.process(
            &Input {
                now_ns: now,
                unix_ns: dynreg_bb::clock::unix_now_ns(),
                targets: &t,
                commands: &c,
                feedback: &f,
                heartbeats: &h,
                received: &polled.received,
                new_clients: &new_clients,
            },
            &mut output,
        );
        // The heartbeat's samples and rate: messages produced for every client.
        heartbeat.count_messages(output.broadcast.len() as u64);
        for note in &output.notes {
            match note {
                Note::PlanReceived { client } => {
                    tracing::info!(client, "plan transform received")
                }
                Note::Ignored { client, why } => {
                    tracing::debug!(client, ?why, "client message ignored")
                }
                Note::BadPose { device, detail } => {
                    tracing::warn!(%device, "not sent: {detail}");
                    heartbeat.count_error(detail);
                }
            }
        }
        if let Some(plan) = output.plan_update {
            let peer = clients.as_ref().and_then(|c| c.peer(plan.client));
            let me = dynreg_bb::Identity::this_process();
            let request = plan.request(peer, me.pid, me.uid, now);
            let peer = peer.map(|p| p.to_string());
            let answer = match control.request(request, PLAN_ANSWER_TIMEOUT) {
                Ok(reply) => {
                    tracing::info!(
                        client = plan.client,
                        peer,
                        accepted = reply.accepted != 0,
                        "plan-update: {}",
                        reply.message
                    );
                    PlanAnswer::Reply(reply)
                }
                Err(e) => {
                    tracing::warn!(client = plan.client, peer, "plan-update: {e}");
                    PlanAnswer::NoAnswer(e.to_string())
                }
            };
            output.to_client.push((
                plan.client,
                task.plan_answer(&answer, dynreg_bb::clock::unix_now_ns()),
            ));
        }
        if let Some(clients) = clients.as_mut() {
            for frame in &output.broadcast {
                clients.broadcast(frame);
            }
            for (id, frame) in &output.to_client {
                clients.send_to(*id, frame);
            }
            clients.flush(now_ns(), &mut dropped);
        }
        for (id, peer, why) in polled.dropped.iter().chain(dropped.iter()) {
            match why {
                DropReason::Closed => tracing::info!(client = id, %peer, "client left"),
                _ => tracing::warn!(client = id, %peer, "client dropped: {why}"),
            }
        }
        dropped.clear();
        let now = now_ns();
        if heartbeat.due(now) {
            let (health, detail) = match &clients {
                None => (Health::Degraded, bind_error.clone()),
                Some(cl) => {
                    let k = cl.counters();
                    (
                        Health::Ok,
                        format!(
                            "{} clients, {} dropped, {} frames lost",
                            cl.len(),
                            k.dropped_clients,
                            k.dropped_frames
                        ),
                    )
                }
            };
            heartbeat.set_health(health, &detail);
            heartbeat.set_input_age(last_input_ns, now);
        }
        heartbeat.maybe_send(now)?;
        Ok(Flow::Continue)
    })
    .map_err(|e| Failure::new(ExitReason::Ipc, e))?;
    Ok(ExitReason::Stopped)
}
