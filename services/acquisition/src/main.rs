//! `dynreg-acquisition --source sim|microscribe|replay`: one digitizer sample per period on
//! `dynreg/joints`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dynreg_acquisition::microscribe::{MicroscribeOptions, MicroscribeSource};
use dynreg_acquisition::replay::ReplaySource;
use dynreg_acquisition::sim::SimSource;
use dynreg_acquisition::{SampleSource, SourceError, Stamper};
use dynreg_config::CellConfig;
use dynreg_messages::model::model_from_chain;
use dynreg_messages::service::Topic;
use dynreg_messages::{
    DigitizerModel, Health, JointSample, ModelOrigin, ProcessKind, SampleQuality, Source, Truth,
};
use dynreg_runtime::heartbeat::Heartbeat;
use dynreg_runtime::{ExitReason, Failure, Ports, Shutdown, now_ns, run_process, trace};

/// Acquisition stage of dynreg.
#[derive(Debug, Parser)]
#[command(name = "dynreg-acquisition", version)]
struct Args {
    #[command(flatten)]
    stage: dynreg_runtime::args::ProcessArgs,
    /// `sim`, `microscribe` or `replay` (default: the configuration's `acquisition.source`).
    #[arg(long)]
    source: Option<String>,
    /// For `sim`: a profile file, or a name in the configuration's `profiles/` folder
    /// (default: the configuration's `acquisition.profile`).
    #[arg(long)]
    profile: Option<String>,
    /// For `sim`: the sample period in µs (default: the configuration's).
    #[arg(long)]
    period_us: Option<u32>,
    /// For `microscribe`: the serial device (default: the configuration's).
    #[arg(long)]
    port: Option<String>,
    /// For `microscribe`: the baud rate (default: detect).
    #[arg(long)]
    baud: Option<u32>,
    /// For `sim`: follow mode (base calibration): the stylus tip follows the robot's actual
    /// tool tip from `<i>/feedback`, through this TRUE digitizer base in the robot base,
    /// "x,y,z,rx,ry,rz" (mm, degrees XYZ fixed); it must differ from the configured one.
    #[arg(long = "true-T-D0-M0", allow_hyphen_values = true)]
    true_t_d0_m0: Option<String>,
    /// For follow mode: the point noise per axis, mm (one offset per touch).
    #[arg(long, default_value_t = 0.05)]
    point_noise_mm: f64,
    /// For `sim`: pivot mode (stylus pivot calibration): the stylus tip stays on this divot,
    /// "x,y,z" in M0 (mm), while the wrist sweeps; noise per sample (--point-noise-mm).
    #[arg(long, allow_hyphen_values = true)]
    pivot_about: Option<String>,
    /// For pivot mode: the TRUE stylus tip in the last encoder's frame, "x,y,z" mm (default:
    /// the table's own tip).
    #[arg(long, allow_hyphen_values = true)]
    true_stylus_tip: Option<String>,
    /// For `sim`: touch mode (plan registration): the stylus touches this plan file's
    /// fiducials in order, pressing the button at each, then is clamped at the home pose and
    /// pressed once more; needs --true-T-M0-CT.
    #[arg(long)]
    touch_plan: Option<PathBuf>,
    /// For touch mode: the TRUE CT frame in M0, "x,y,z,rx,ry,rz" (mm, degrees XYZ fixed).
    #[arg(long = "true-T-M0-CT", allow_hyphen_values = true)]
    true_t_m0_ct: Option<String>,
    /// For `replay`: speed factor (1 = recorded timing).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// For `replay`: the recording, or a run folder whose segments play in order as one.
    input: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    trace::init("acquisition", args.stage.log_json);
    run_process("acquisition", || run(args))
}

fn open_source(
    args: &Args,
    config: &CellConfig,
    ports: &Ports,
) -> Result<Box<dyn SampleSource>, Failure> {
    let source_name = args
        .source
        .clone()
        .unwrap_or_else(|| config.acquisition.source.0.name().to_owned());
    let source = Source::from_name(&source_name).ok_or_else(|| {
        Failure::new(
            ExitReason::Config,
            format!("--source {source_name:?}: expected sim, microscribe or replay"),
        )
    })?;
    let setup = |e: SourceError| Failure::new(ExitReason::Input, e);
    match source {
        Source::Sim if args.true_t_d0_m0.is_some() => open_follow(args, config, ports),
        Source::Sim if args.pivot_about.is_some() || args.touch_plan.is_some() => {
            open_touch(args, config)
        }
        Source::Sim => {
            let profile_arg = args
                .profile
                .clone()
                .or_else(|| {
                    config
                        .acquisition
                        .profile
                        .as_ref()
                        .map(|p| config.resolve(p).display().to_string())
                })
                .ok_or_else(|| {
                    Failure::new(
                        ExitReason::Config,
                        "no motion profile: give --profile or set acquisition.profile",
                    )
                })?;
            let path = dynreg_motion::profile_path(&args.stage.config, &profile_arg);
            let profile = dynreg_motion::Profile::load(&path)
                .map_err(|e| Failure::new(ExitReason::Input, e))?;
            let generator = dynreg_motion::JointGenerator::new(
                config.digitizer_chain(),
                config.counts_per_rev(),
                config.cell.T_M6_implant.pose(),
                &config.digitizer_home_rad(),
                profile,
            )
            .map_err(|e| Failure::new(ExitReason::Config, format!("simulated digitizer: {e}")))?;
            let period_us = args.period_us.unwrap_or(config.acquisition.period_us);
            if period_us == 0 {
                return Err(Failure::new(
                    ExitReason::Config,
                    "--period-us 0: expected a positive period",
                ));
            }
            tracing::info!(profile = %path.display(), period_us, "simulated digitizer");
            // The truth goes out beside the samples (off their path) for the tracking report.
            Ok(Box::new(
                SimSource::new(generator, period_us as u64 * 1000)
                    .with_truth(config.cell.T_D0_M0.pose(), config.cell.T_M6_implant.pose()),
            ))
        }
        Source::Replay => {
            let Some(input) = &args.input else {
                return Err(Failure::new(
                    ExitReason::Config,
                    "--source replay needs the recording: dynreg-acquisition --source replay FILE.mcap",
                ));
            };
            tracing::info!(recording = %input.display(), speed = args.speed, "replay");
            Ok(Box::new(
                ReplaySource::open(input, args.speed).map_err(setup)?,
            ))
        }
        Source::Microscribe => {
            let mut options = MicroscribeOptions::from_config(config);
            if let Some(port) = &args.port {
                options.port = port.clone();
            }
            if let Some(baud) = args.baud {
                options.prefer_baud(baud);
            }
            if let Some(period_us) = args.period_us {
                options.period = std::time::Duration::from_micros(u64::from(period_us));
            }
            let port = options.port.clone();
            let source = MicroscribeSource::open(options).map_err(|e| match e {
                SourceError::Setup(m) | SourceError::Failed(m) => {
                    Failure::new(ExitReason::Device, m)
                }
            })?;
            let info = source.arm_info();
            tracing::info!(
                port,
                product = %info.product_name,
                model = %info.model_name,
                serial = %info.serial_number,
                firmware = %info.firmware_version,
                comment = %info.comment,
                baud = info.baud,
                period_us = source.effective_period().as_micros() as u64,
                "MicroScribe connected"
            );
            if source.digitizer_model().is_none() {
                tracing::info!(
                    "acquisition.microscribe.use_arm_parameters = false: the configured DH table is pinned"
                );
            }
            Ok(Box::new(source))
        }
    }
}

fn run(args: Args) -> Result<ExitReason, Failure> {
    let config =
        CellConfig::load(&args.stage.config).map_err(|e| Failure::new(ExitReason::Config, e))?;
    let instance = args.stage.instance()?;
    let shutdown = Shutdown::install()?;
    dynreg_runtime::realtime::request("acquisition", 20);
    let ports = Ports::new(instance, ProcessKind::Acquisition.name())?;
    let mut source = open_source(&args, &config, &ports)?;
    let publisher = ports.publisher::<JointSample>(Topic::Joints)?;
    let model_publisher = ports.publisher::<DigitizerModel>(Topic::Digitizer)?;
    let truth_publisher = ports.publisher::<Truth>(Topic::Truth)?;
    let configured_model = model_from_chain(
        &config.digitizer_chain(),
        config.counts_per_rev(),
        ModelOrigin::Configured,
        "configured",
    );
    let mut heartbeat = Heartbeat::new(&ports, ProcessKind::Acquisition)?;
    let mut stamper = Stamper::new(source.kind());
    heartbeat.status_mut().mode = source.kind().code();
    heartbeat.status_mut().session = stamper.session();
    heartbeat.status_mut().period_ns = source.period_ns().unwrap_or(0);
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
        status.input_age_ns = now.saturating_sub(last_sample_ns);
        if heartbeat.maybe_send(now)? {
            let model = source.digitizer_model().unwrap_or(&configured_model);
            send_model(&model_publisher, model, &stamper, last_seq)?;
        }
    }
    heartbeat.set_health(Health::Stopping, "stopped");
    let _ = heartbeat.send_now(now_ns());
    Ok(ExitReason::Stopped)
}

/// The simulated digitizer in follow mode (`--true-T-D0-M0`), reading `<i>/feedback`.
#[allow(non_snake_case)]
fn open_follow(
    args: &Args,
    config: &CellConfig,
    ports: &Ports,
) -> Result<Box<dyn SampleSource>, Failure> {
    use dynreg_acquisition::follow::{FollowOptions, FollowSource, Follower};
    let text = args.true_t_d0_m0.as_deref().unwrap_or_default();
    let bad = |why: String| {
        Failure::new(
            ExitReason::Config,
            format!("--true-T-D0-M0 {text:?}: {why}"),
        )
    };
    let v: Vec<f64> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| bad(format!("{e}; expected x,y,z,rx,ry,rz (mm, degrees)")))?;
    if v.len() != 6 || v.iter().any(|x| !x.is_finite()) {
        return Err(bad(
            "expected six finite numbers x,y,z,rx,ry,rz (mm, degrees)".into(),
        ));
    }
    let T_D0_M0_true = dynreg_kinematics::pose::from_translation_xyz_fixed_deg(
        [v[0], v[1], v[2]],
        [v[3], v[4], v[5]],
    );
    let nominal = config.T_D0_M0();
    let dt = dynreg_kinematics::pose::translation_distance_mm(&T_D0_M0_true, &nominal);
    let dr = dynreg_kinematics::pose::rotation_distance_rad(&T_D0_M0_true, &nominal).to_degrees();
    if dt < 1e-6 && dr < 1e-6 {
        return Err(bad(
            "the same as the configured cell.T_D0_M0: a calibration would have nothing to recover"
                .into(),
        ));
    }
    let mut opts = FollowOptions::new(T_D0_M0_true, config.T_D6_tool());
    opts.noise_mm = args.point_noise_mm;
    let follower = Follower::new(
        config.digitizer_chain(),
        config.counts_per_rev(),
        &config.digitizer_home_rad(),
        opts,
    )
    .map_err(|e| Failure::new(ExitReason::Config, e))?;
    let period_us = args.period_us.unwrap_or(config.acquisition.period_us);
    if period_us == 0 {
        return Err(Failure::new(
            ExitReason::Config,
            "--period-us 0: expected a positive period",
        ));
    }
    let feedback = ports.polled_subscriber::<dynreg_messages::Feedback>(Topic::Feedback, 16)?;
    let poll = Box::new(move || {
        let mut last = None;
        feedback
            .drain(|fb| last = Some(*fb))
            .map_err(|e| e.to_string())?;
        Ok(last)
    });
    tracing::info!(
        period_us,
        noise_mm = args.point_noise_mm,
        from_nominal_mm = dt,
        from_nominal_deg = dr,
        "simulated digitizer following the robot's tool tip"
    );
    Ok(Box::new(FollowSource::new(
        follower,
        period_us as u64 * 1000,
        poll,
    )))
}

/// `n` comma-separated finite numbers given to `flag`.
fn numbers(flag: &str, text: &str, n: usize) -> Result<Vec<f64>, Failure> {
    let v: Vec<f64> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .unwrap_or_default();
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        return Err(Failure::new(
            ExitReason::Config,
            format!("{flag} {text:?}: expected {n} finite comma-separated numbers"),
        ));
    }
    Ok(v)
}

/// The simulated digitizer in pivot mode (`--pivot-about`) or touch mode (`--touch-plan`).
#[allow(non_snake_case)]
fn open_touch(args: &Args, config: &CellConfig) -> Result<Box<dyn SampleSource>, Failure> {
    use dynreg_acquisition::touch::{
        Arm, PivotOptions, Pivoter, Script, TouchOptions, TouchSource, Toucher,
    };
    use nalgebra::{Point3, Vector3};
    let bad = |e: SourceError| Failure::new(ExitReason::Config, e);
    let arm = Arm {
        chain: config.digitizer_chain(),
        counts_per_rev: config.counts_per_rev().to_vec(),
        home: config.digitizer_home_rad(),
    };
    let period_us = args.period_us.unwrap_or(config.acquisition.period_us);
    if period_us == 0 {
        return Err(Failure::new(
            ExitReason::Config,
            "--period-us 0: expected a positive period",
        ));
    }
    let script = match (&args.pivot_about, &args.touch_plan) {
        (Some(divot), None) => {
            let d = numbers("--pivot-about", divot, 3)?;
            let tip = match &args.true_stylus_tip {
                Some(t) => Vector3::from_column_slice(&numbers("--true-stylus-tip", t, 3)?),
                None => arm.table_tip().map_err(bad)?,
            };
            let mut opts = PivotOptions::new(Point3::new(d[0], d[1], d[2]), tip);
            opts.noise_mm = args.point_noise_mm;
            tracing::info!(
                divot_mm = ?d,
                true_tip_mm = ?[tip.x, tip.y, tip.z],
                noise_mm = args.point_noise_mm,
                period_us,
                "simulated digitizer pivoting in a divot"
            );
            Script::Pivot(Box::new(Pivoter::new(arm, opts).map_err(bad)?))
        }
        (None, Some(plan_path)) => {
            let plan = dynreg_calibration::plan::PlanFile::load(plan_path)
                .map_err(|e| Failure::new(ExitReason::Input, e))?;
            let text = args.true_t_m0_ct.as_deref().ok_or_else(|| {
                Failure::new(
                    ExitReason::Config,
                    "--touch-plan needs --true-T-M0-CT x,y,z,rx,ry,rz",
                )
            })?;
            let v = numbers("--true-T-M0-CT", text, 6)?;
            let T_M0_CT = dynreg_kinematics::pose::from_translation_xyz_fixed_deg(
                [v[0], v[1], v[2]],
                [v[3], v[4], v[5]],
            );
            let fiducials: Vec<Point3<f64>> = plan
                .fiducials
                .iter()
                .map(|f| T_M0_CT * Point3::from(f.position_mm))
                .collect();
            let clamp = arm.home.clone();
            let mut opts = TouchOptions::new(fiducials, clamp);
            opts.noise_mm = args.point_noise_mm;
            tracing::info!(
                plan = %plan_path.display(),
                fiducials = plan.fiducials.len(),
                noise_mm = args.point_noise_mm,
                period_us,
                "simulated digitizer touching the plan's fiducials, then clamped at home"
            );
            Script::Plan(Box::new(Toucher::new(arm, opts).map_err(bad)?))
        }
        _ => {
            return Err(Failure::new(
                ExitReason::Config,
                "--pivot-about and --touch-plan: give one",
            ));
        }
    };
    Ok(Box::new(TouchSource::new(script, period_us as u64 * 1000)))
}

/// Publishes `model` for this session (`seq` = the last sample sent before it).
fn send_model(
    publisher: &dynreg_runtime::TopicPublisher<DigitizerModel>,
    model: &DigitizerModel,
    stamper: &Stamper,
    last_seq: u64,
) -> Result<(), dynreg_runtime::PortsError> {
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
