//! The acquisition's process: the selected source ([`crate::source_select`]) read sample by
//! sample, each stamped ([`Stamper`]) and published, the session's digitizer model before
//! the first sample read with it and with every heartbeat, the truth after the sample.

use dynreg_messages::model::model_from_chain;
use dynreg_messages::service::Topic;
use dynreg_messages::{DigitizerModel, Health, JointSample, ModelOrigin, SampleQuality, Truth};
use dynreg_runtime::process::{Process, Start, enter_realtime};
use dynreg_runtime::{ExitReason, Failure, PortsError, TopicPublisher, now_ns};

use crate::source_select::{SourceArgs, open_source};
use crate::{SourceError, Stamper};

/// Runs the acquisition until a signal, the end of its input (exit 6) or a device failure.
pub fn run(start: Start, args: &SourceArgs) -> Result<ExitReason, Failure> {
    let config = start.config()?;
    let Process {
        shutdown,
        ports,
        mut heartbeat,
        realtime,
        ..
    } = start.open_realtime(&config.realtime)?;
    let mut source = open_source(args, start.config_path(), &config, &ports)?;
    let publisher = ports.publisher::<JointSample>(Topic::Joints)?;
    let model_publisher = ports.publisher::<DigitizerModel>(Topic::Digitizer)?;
    let truth_publisher = ports.publisher::<Truth>(Topic::Truth)?;
    let configured_model = model_from_chain(
        &config.digitizer_chain(),
        config.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    let mut stamper = Stamper::new(source.kind());
    heartbeat.status_mut().mode = source.kind().code();
    heartbeat.status_mut().session = stamper.session();
    heartbeat.status_mut().period_ns = source.period_ns().unwrap_or(0);
    // Everything is open: from here on at the plan's priority (opening ran normally
    // scheduled, so a starting stage never held a CPU against the running ones).
    enter_realtime(realtime, &mut heartbeat);
    tracing::info!(
        session = format!("{:016x}", stamper.session()),
        source = source.kind().name(),
        "running"
    );
    let mut last_sample_ns;
    let mut published_model_id = 0u64;
    let mut last_seq = 0u64;
    while !shutdown.requested() {
        match source.next_sample() {
            Ok(Some(mut sample)) => {
                // The session's model goes out before the first sample read with it
                // (registration drains models first), and again with every heartbeat.
                let model = source.digitizer_model().unwrap_or(&configured_model);
                if model.model_id != published_model_id {
                    log_model(model, stamper.session());
                    send_model(&model_publisher, model, &stamper, last_seq)?;
                    published_model_id = model.model_id;
                }
                // A registration or recorder that (re)started since gets the session's model
                // from the topic's history before this sample, not at the next heartbeat.
                model_publisher.update_connections()?;
                let seq = stamper.stamp(&mut sample);
                last_seq = seq;
                sample.header.timeline.t_acq_send_ns = now_ns();
                publisher.send(sample)?;
                // After the sample: the truth never delays what the pipeline reads.
                if let Some(mut truth) = source.truth() {
                    truth.header = sample.header;
                    truth.header.timeline.t_acq_send_ns = now_ns();
                    truth_publisher.send(truth)?;
                }
                last_sample_ns = sample.header.timeline.t_sample_ns;
                heartbeat.count_sample(seq, stamper.session());
                let quality = SampleQuality(sample.quality);
                heartbeat.status_mut().reasons = quality.bits();
                let health = if quality
                    .intersects(SampleQuality::DEVICE_STALE | SampleQuality::OUT_OF_RANGE)
                {
                    Health::Degraded
                } else {
                    Health::Ok
                };
                heartbeat.status_mut().health = health.code();
            }
            Ok(None) => {
                tracing::info!("end of input");
                heartbeat.set_health(Health::Stopping, "end of input");
                heartbeat.send_now(now_ns())?;
                return Ok(ExitReason::EndOfInput);
            }
            Err(SourceError::Setup(e)) => return Err(Failure::new(ExitReason::Input, e)),
            Err(SourceError::Failed(e)) => {
                heartbeat.set_health(Health::Failed, &e);
                let _ = heartbeat.send_now(now_ns());
                return Err(Failure::new(ExitReason::Device, e));
            }
        }
        let now = now_ns();
        let status = heartbeat.status_mut();
        status.late_periods = source.late_periods();
        status.period_ns = source.period_ns().unwrap_or(0);
        heartbeat.set_input_age(last_sample_ns, now);
        if heartbeat.maybe_send(now)? {
            let model = source.digitizer_model().unwrap_or(&configured_model);
            send_model(&model_publisher, model, &stamper, last_seq)?;
        }
    }
    heartbeat.set_health(Health::Stopping, "stopped");
    let _ = heartbeat.send_now(now_ns());
    Ok(ExitReason::Stopped)
}

/// Publishes `model` for this session (`seq` = the last sample sent before it).
fn send_model(
    publisher: &TopicPublisher<DigitizerModel>,
    model: &DigitizerModel,
    stamper: &Stamper,
    last_seq: u64,
) -> Result<(), PortsError> {
    let mut m = *model;
    m.header.session = stamper.session();
    m.header.source = stamper.kind().code();
    m.header.seq = last_seq;
    m.header.timeline.t_acq_send_ns = now_ns();
    publisher.send(m).map(|_| ())
}

/// Logs the table a session's samples are to be read with.
fn log_model(model: &DigitizerModel, session: u64) {
    tracing::info!(
        session = format!("{session:016x}"),
        model = format!("{:016x}", model.model_id),
        origin = ModelOrigin::from_code(model.origin).map_or("unknown", |o| o.name()),
        device = %model.device,
        "digitizer model"
    );
    for (i, row) in model.rows().iter().enumerate() {
        tracing::info!(
            joint = i + 1,
            alpha_deg = row.alpha_rad.to_degrees(),
            a_mm = row.a_mm,
            d_mm = row.d_mm,
            beta_deg = (row.has_beta != 0).then(|| row.beta_rad.to_degrees()),
            "DH row in use"
        );
    }
}
