//! `dynreg calibrate base`: `T_D0_M0`, the digitizer's base in the robot's base
//! (docs/calibration.md). Against a running set in `track` mode: for each position of
//! `[calibration.base] pattern_mm` the robot's tool tip is sent there through registration's
//! vetted `calibration-pose` op (the gate decides as for any target; the command arms the
//! gate with exactly the calibration's own registration id, which it prints), the command
//! waits until the robot's reported tip is still there, then for the digitizer's button
//! (the stylus tip on the tool tip) and takes the pair: the tool tip in D0 from feedback,
//! the stylus tip in M0 from the joints through the session's digitizer model. The
//! calibration is ended (the gate holds again) however the command ends. The Umeyama fit
//! M0 → D0 is `T_D0_M0`.

#![allow(non_snake_case)]

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use dynreg_calibration::file::Kind;
use dynreg_calibration::record::{self, Provenance};
use dynreg_calibration::rigid;
use dynreg_kinematics::{Pose, pose};

use crate::progress_display::Display;
use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{
    ControlOp, ControlReply, ControlRequest, DigitizerModel, Feedback, JointSample, ReplyCode,
    SampleQuality,
};
use dynreg_runtime::{ControlClient, PolledSubscriber, Ports, Shutdown, now_ns};
use nalgebra::{Point3, Vector3};

use crate::calibrate_io::{self, Digitizer};
use crate::instance_args::InstanceArgs;

/// Feedback older than this is not the robot's pose now.
const FEEDBACK_STALE: Duration = Duration::from_millis(200);
/// How long a control request waits for its answer.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(3);

#[derive(Debug, clap::Args)]
pub struct BaseArgs {
    /// The cell configuration.
    #[arg(long, default_value = "config/dynreg.toml")]
    config: PathBuf,
    #[command(flatten)]
    instance: InstanceArgs,
    /// The robot is at a pose when its reported tool tip is within this of it, mm ...
    #[arg(long, default_value_t = 1.0)]
    arrive_mm: f64,
    /// ... and has stayed within `still_mm` for `still_s`.
    #[arg(long, default_value_t = 0.02)]
    still_mm: f64,
    #[arg(long, default_value_t = 0.5)]
    still_s: f64,
    /// Joint samples averaged per press (the button held, the stylus on the tool tip).
    #[arg(long, default_value_t = 200)]
    press_samples: usize,
    /// How long to wait for the button at a pose, seconds.
    #[arg(long, default_value_t = 120.0)]
    press_timeout_s: f64,
    /// Use only the first N positions of the pattern (at least `min_points`).
    #[arg(long)]
    points: Option<usize>,
    /// Where to write the result (default: calibration/base.toml beside the configuration).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Why a base calibration stopped, each printed once.
#[derive(Debug, thiserror::Error)]
pub enum BaseError {
    #[error("no fresh robot feedback on <instance>/feedback within {0:.0} s (is the set running?)")]
    NoFeedback(f64),
    #[error("pose {index} ({name}): registration refused it: {message}")]
    Refused {
        index: usize,
        name: String,
        message: String,
    },
    #[error("registration's reply names no calibration id: {0:?}")]
    NoCalibrationId(String),
    #[error("the gate refused to arm calibration {id:016x}: {message}")]
    ArmRefused { id: u64, message: String },
    #[error(
        "pose {index} ({name}): the robot's tool tip did not come to rest within {arrive_mm} mm of it in {waited_s:.0} s (last {distance_mm:.2} mm away; is the gate in track mode and armed?)"
    )]
    NotArrived {
        index: usize,
        name: String,
        arrive_mm: f64,
        waited_s: f64,
        distance_mm: f64,
    },
    #[error("pose {index} ({name}): no button press within {waited_s:.0} s")]
    NoPress {
        index: usize,
        name: String,
        waited_s: f64,
    },
    #[error(
        "pose {index} ({name}): the robot moved {moved_mm:.3} mm while the button was held; take the point again"
    )]
    MovedDuringPress {
        index: usize,
        name: String,
        moved_mm: f64,
    },
    #[error("{0} digitizer models while measuring: measure with one arm and one table")]
    ModelChanged(usize),
    #[error("interrupted (SIGINT/SIGTERM)")]
    Interrupted,
    #[error("only {have} pattern positions for at least {need} points")]
    TooFewPositions { have: usize, need: usize },
}

/// The flange pose that puts the tool tip at `tip_D0` with the orientation `R_from`'s.
pub fn flange_for_tip(tip_D0: &Point3<f64>, orientation: &Pose, T_D6_tool: &Pose) -> Pose {
    let mut flange = *orientation;
    let tool = flange.rotation * T_D6_tool.translation.vector;
    flange.translation.vector = tip_D0.coords - tool;
    flange
}

/// The id in registration's `calibration-moving` message (`calibration <16 hex>: moving …`).
pub fn calibration_id(message: &str) -> Option<u64> {
    let rest = message.strip_prefix("calibration ")?;
    let hex = rest.get(..16)?;
    let id = u64::from_str_radix(hex, 16).ok()?;
    (id != 0 && rest[16..].starts_with(':')).then_some(id)
}

/// The running set as the command sees it.
struct Live {
    instance: Instance,
    /// The node the ports below belong to, kept for as long as they are used.
    _ports: Ports,
    models: PolledSubscriber<DigitizerModel>,
    joints: PolledSubscriber<JointSample>,
    feedback: PolledSubscriber<Feedback>,
    registration: ControlClient,
    gate: ControlClient,
    digitizer: Digitizer,
    T_D6_tool: Pose,
    /// The newest valid feedback: the flange, the tool tip, when it arrived.
    robot: Option<(Pose, Point3<f64>, Instant)>,
    /// Joint samples since the last drain: buttons, quality, the stylus tip in M0.
    samples: Vec<(u32, u32, Point3<f64>)>,
    /// Ctrl-C or SIGTERM: stop measuring, and still end the calibration.
    shutdown: Shutdown,
}

impl Live {
    fn pump(&mut self) -> anyhow::Result<()> {
        if self.shutdown.requested() {
            return Err(BaseError::Interrupted.into());
        }
        let mut error = None;
        let digitizer = &mut self.digitizer;
        self.models.drain(|m| {
            if let Err(e) = digitizer.on_model(m) {
                error = Some(e);
            }
        })?;
        if let Some(e) = error {
            return Err(e);
        }
        let samples = &mut self.samples;
        self.joints.drain(|j| {
            if let Some(m) = digitizer.on_joints(j)
                && let Ok(tip) = digitizer.pointer(&m).tip(&m.q)
            {
                samples.push((j.buttons, j.quality, tip));
            }
        })?;
        let mut newest = None;
        self.feedback.drain(|f| {
            if f.pose_valid != 0 {
                newest = Some(*f);
            }
        })?;
        if let Some(f) = newest
            && let Ok(flange) = pose::from_rows(&f.T_D0_D6_actual)
        {
            let tip = flange * self.T_D6_tool * Point3::origin();
            self.robot = Some((flange, tip, Instant::now()));
        }
        if self.digitizer.pointers.len() > 1 {
            return Err(BaseError::ModelChanged(self.digitizer.pointers.len()).into());
        }
        Ok(())
    }

    /// The robot's flange and tool tip now, if the feedback is fresh.
    fn robot_now(&self) -> Option<(Pose, Point3<f64>)> {
        self.robot
            .filter(|(_, _, at)| at.elapsed() < FEEDBACK_STALE)
            .map(|(f, t, _)| (f, t))
    }

    fn request(&self, client: &ControlClient, req: ControlRequest) -> anyhow::Result<ControlReply> {
        Ok(client.request(
            ControlRequest {
                token: now_ns(),
                ..req
            }
            .signed_by_this_process(),
            REQUEST_TIMEOUT,
        )?)
    }

    fn end_calibration(&self) -> anyhow::Result<ControlReply> {
        self.request(
            &self.registration,
            ControlRequest {
                op: ControlOp::CalibrationPose.code(),
                arg: 0,
                ..ControlRequest::default()
            },
        )
    }

    fn sleep(&self) {
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// One pair: the stylus tip in M0 and the tool tip in D0.
struct Pair {
    stylus_M0: Point3<f64>,
    tool_D0: Point3<f64>,
    samples: usize,
}

pub fn run(args: BaseArgs) -> anyhow::Result<ExitCode> {
    let config = calibrate_io::load_config(&args.config)?;
    let base = &config.calibration.base;
    let n = args.points.unwrap_or(base.pattern_mm.len());
    if n < base.min_points || n > base.pattern_mm.len() {
        return Err(BaseError::TooFewPositions {
            have: n.min(base.pattern_mm.len()),
            need: base.min_points,
        }
        .into());
    }
    let pattern: Vec<Point3<f64>> = base.pattern_mm[..n]
        .iter()
        .map(|p| Point3::new(p[0], p[1], p[2]))
        .collect();
    let names: Vec<String> = (1..=n).map(|i| format!("P{i}")).collect();
    let instance = args.instance.instance()?;
    let ports = Ports::new(
        instance.clone(),
        &format!("calibrate-base-{}", std::process::id()),
    )?;
    let mut live = Live {
        models: ports.polled_subscriber::<DigitizerModel>(Topic::Digitizer, 16)?,
        joints: ports.polled_subscriber::<JointSample>(Topic::Joints, 1024)?,
        feedback: ports.polled_subscriber::<Feedback>(Topic::Feedback, 1024)?,
        registration: ports.control_client(ControlService::Registration)?,
        gate: ports.control_client(ControlService::Gate)?,
        digitizer: Digitizer::new(&config),
        T_D6_tool: config.T_D6_tool(),
        robot: None,
        samples: Vec::new(),
        shutdown: Shutdown::install()?,
        instance,
        _ports: ports,
    };
    let measured = measure(&mut live, &args, base.speed_mm_s, &pattern, &names);
    // However it went: the calibration ends, the targets return to the registration in use
    // and the gate holds until armed again.
    match live.end_calibration() {
        Ok(r) => eprintln!("{}", r.message),
        Err(e) => eprintln!("dynreg: ending the calibration failed: {e:#}"),
    }
    let pairs = measured?;
    let model = live.digitizer.single_model()?;
    let from: Vec<Point3<f64>> = pairs.iter().map(|p| p.stylus_M0).collect();
    let to: Vec<Point3<f64>> = pairs.iter().map(|p| p.tool_D0).collect();
    let fit = rigid::fit(&from, &to, &base.limits(), &base.rejection())?;
    for (i, name) in names.iter().enumerate() {
        println!(
            "  {name}: residual {:.3} mm ({} samples){}",
            fit.residuals_mm[i],
            pairs[i].samples,
            if fit.inliers[i] { "" } else { " (rejected)" }
        );
    }
    let T = fit.transform;
    let t = T.translation.vector;
    let r = dynreg_kinematics::angles::xyz_fixed_from_rotation(&T.rotation.to_rotation_matrix())
        .map(f64::to_degrees);
    let nominal = config.T_D0_M0();
    println!(
        "base: T_D0_M0 ({:.3}, {:.3}, {:.3}) mm, ({:.4}, {:.4}, {:.4})°, RMS {:.3} mm over {} points; {:.3} mm, {:.3}° from the nominal [cell] value",
        t.x,
        t.y,
        t.z,
        r[0],
        r[1],
        r[2],
        fit.rms_mm,
        fit.kept(),
        pose::translation_distance_mm(&T, &nominal),
        pose::rotation_distance_rad(&T, &nominal).to_degrees(),
    );
    let provenance = Provenance {
        unix_s: dynreg_bb::clock::unix_now_s(),
        digitizer_model_id: Some(model),
        tool: if live.digitizer.pointers[0].1.calibrated() {
            "stylus (pivot-calibrated tip) on the drill tip (T_D6_tool)".into()
        } else {
            "stylus (the table's tip) on the drill tip (T_D6_tool)".into()
        },
        source: format!("live, instance {}", live.instance),
        note: format!(
            "{n} poses of [calibration.base] pattern_mm through calibration-pose; Umeyama fit of the stylus tips (M0) to the tool tips T_D0_D6_actual T_D6_tool (D0)"
        ),
    };
    let file = record::point_fit(
        Kind::Base,
        &T,
        ("D0", "M0"),
        &fit,
        &names,
        &from,
        &to,
        &provenance,
    );
    let path = calibrate_io::output_path(&config, args.out.as_deref(), "base");
    calibrate_io::write(&config, &path, &file, "T_D0_M0")?;
    Ok(ExitCode::SUCCESS)
}

fn measure(
    live: &mut Live,
    args: &BaseArgs,
    speed_mm_s: f64,
    pattern: &[Point3<f64>],
    names: &[String],
) -> anyhow::Result<Vec<Pair>> {
    let mut armed: Option<u64> = None;
    let mut pairs = Vec::new();
    let mut display = Display::new("calibrate base", pattern.len() as u64);
    for (index, (wanted, name)) in pattern.iter().zip(names).enumerate() {
        let index = index + 1;
        display.begin(&format!("pose {index} ({name}): moving"));
        // The orientation the robot has now; the tip goes to the pattern's position.
        let start = Instant::now();
        let (flange_now, tip_now) = loop {
            live.pump()?;
            if let Some(r) = live.robot_now() {
                break r;
            }
            if start.elapsed() > Duration::from_secs(5) {
                return Err(BaseError::NoFeedback(5.0).into());
            }
            live.sleep();
        };
        let target = flange_for_tip(wanted, &flange_now, &live.T_D6_tool);
        let reply = live.request(
            &live.registration,
            ControlRequest {
                op: ControlOp::CalibrationPose.code(),
                arg: 1,
                pose: pose::to_rows(&target),
                has_pose: 1,
                ..ControlRequest::default()
            },
        )?;
        let message = reply.message.to_string();
        if ReplyCode::from_code(reply.code) != Some(ReplyCode::CalibrationMoving) {
            return Err(BaseError::Refused {
                index,
                name: name.clone(),
                message,
            }
            .into());
        }
        display.say(&format!("{name}: {message}"));
        if armed.is_none() {
            let id = calibration_id(&message).ok_or(BaseError::NoCalibrationId(message))?;
            arm(live, id)?;
            armed = Some(id);
        }
        // At rest at the pose: within arrive_mm, and within still_mm for still_s.
        let start = Instant::now();
        // Three times the move's minimum-jerk duration, and 30 s for the gate and the robot.
        let limit =
            Duration::from_secs_f64(30.0 + 3.0 * 1.875 * (wanted - tip_now).norm() / speed_mm_s);
        let mut anchor: Option<(Point3<f64>, Instant)> = None;
        let mut distance_mm = f64::INFINITY;
        loop {
            live.pump()?;
            live.samples.clear();
            if let Some((_, tip)) = live.robot_now() {
                distance_mm = (tip - wanted).norm();
                match anchor {
                    Some((p, _)) if (tip - p).norm() <= args.still_mm => {}
                    _ => anchor = Some((tip, Instant::now())),
                }
                if distance_mm <= args.arrive_mm
                    && anchor.is_some_and(|(_, t)| t.elapsed().as_secs_f64() >= args.still_s)
                {
                    break;
                }
            } else {
                anchor = None;
            }
            if start.elapsed() > limit {
                return Err(BaseError::NotArrived {
                    index,
                    name: name.clone(),
                    arrive_mm: args.arrive_mm,
                    waited_s: limit.as_secs_f64(),
                    distance_mm,
                }
                .into());
            }
            live.sleep();
        }
        // The press: samples with the button held and nothing wrong with them.
        display.begin(&format!(
            "pose {index} ({name}): press the stylus button on the tool tip"
        ));
        let start = Instant::now();
        let mut held: Vec<Point3<f64>> = Vec::new();
        let mut robot: Vec<Point3<f64>> = Vec::new();
        while held.len() < args.press_samples {
            live.pump()?;
            for (buttons, quality, tip) in live.samples.drain(..) {
                let clean = quality
                    & (SampleQuality::DEVICE_STALE.0
                        | SampleQuality::OUT_OF_RANGE.0
                        | SampleQuality::RESYNCED.0)
                    == 0;
                if buttons != 0 && clean {
                    held.push(tip);
                } else if !held.is_empty() {
                    // Released (or a bad sample) before enough: start the press again.
                    held.clear();
                    robot.clear();
                }
            }
            if !held.is_empty()
                && let Some((_, tip)) = live.robot_now()
            {
                robot.push(tip);
            }
            if start.elapsed().as_secs_f64() > args.press_timeout_s {
                return Err(BaseError::NoPress {
                    index,
                    name: name.clone(),
                    waited_s: args.press_timeout_s,
                }
                .into());
            }
            live.sleep();
        }
        let mean = |v: &[Point3<f64>]| {
            Point3::from(v.iter().map(|p| p.coords).sum::<Vector3<f64>>() / v.len() as f64)
        };
        let stylus_M0 = mean(&held);
        let tool_D0 = if robot.is_empty() {
            return Err(BaseError::NoFeedback(args.press_timeout_s).into());
        } else {
            mean(&robot)
        };
        let moved_mm = robot
            .iter()
            .map(|p| (p - tool_D0).norm())
            .fold(0.0, f64::max);
        if moved_mm > args.still_mm.max(0.05) {
            return Err(BaseError::MovedDuringPress {
                index,
                name: name.clone(),
                moved_mm,
            }
            .into());
        }
        println!(
            "{name}: tool tip ({:.3}, {:.3}, {:.3}) mm in D0, stylus tip ({:.3}, {:.3}, {:.3}) mm in M0",
            tool_D0.x, tool_D0.y, tool_D0.z, stylus_M0.x, stylus_M0.y, stylus_M0.z
        );
        pairs.push(Pair {
            stylus_M0,
            tool_D0,
            samples: held.len(),
        });
        display.done();
    }
    Ok(pairs)
}

/// Arms the gate with exactly the calibration's id, once its newest target carries it.
fn arm(live: &mut Live, id: u64) -> anyhow::Result<()> {
    let start = Instant::now();
    loop {
        let reply = live.request(
            &live.gate,
            ControlRequest {
                op: ControlOp::Arm.code(),
                registration_id: id,
                ..ControlRequest::default()
            },
        )?;
        if crate::request::accepted(&reply) && reply.registration_id == id {
            eprintln!("calibration {id:016x}: armed ({})", reply.message);
            return Ok(());
        }
        if start.elapsed() > Duration::from_secs(3) {
            return Err(BaseError::ArmRefused {
                id,
                message: reply.message.to_string(),
            }
            .into());
        }
        live.pump()?;
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_calibration_id_is_read_from_the_moving_reply() {
        assert_eq!(
            calibration_id(
                "calibration 00ca1b0012345678: moving 12.0 mm in 2.2 s (arm exactly this id)"
            ),
            Some(0x00ca_1b00_1234_5678)
        );
        assert_eq!(calibration_id("calibration ended"), None);
        assert_eq!(calibration_id("calibration 0000000000000000: moving"), None);
        assert_eq!(
            calibration_id("calibration 00ca1b00123456789: moving"),
            None
        );
    }

    #[test]
    fn the_flange_puts_the_tool_tip_at_the_position_keeping_the_orientation() {
        let tool = pose::from_translation_xyz_fixed_deg([1.0, 2.0, 150.0], [0.0, 10.0, 0.0]);
        let now = pose::from_translation_xyz_fixed_deg([600.0, 0.0, 300.0], [180.0, 0.0, 30.0]);
        let tip = Point3::new(780.0, 30.0, 240.0);
        let f = flange_for_tip(&tip, &now, &tool);
        assert!(((f * tool * Point3::origin()) - tip).norm() < 1e-9);
        assert!(pose::rotation_distance_rad(&f, &now) < 1e-12);
    }
}
