//! Which source the acquisition reads, from the command line over `[acquisition]`: the
//! simulated digitizer (a motion profile, or following the robot, pivoting in a divot,
//! touching a plan's fiducials), a MicroScribe, or a recording; each opened with its
//! options merged, every number checked once with an error naming the flag.

use std::path::PathBuf;

use dynreg_config::CellConfig;
use dynreg_messages::Source;
use dynreg_messages::service::Topic;
use dynreg_runtime::{ExitReason, Failure, Ports};

use crate::microscribe::{MicroscribeOptions, MicroscribeSource};
use crate::replay::ReplaySource;
use crate::sim::SimSource;
use crate::{SampleSource, SourceError};

/// The source options of `dynreg-acquisition`'s command line (none given: the
/// configuration's).
#[derive(Debug, Clone)]
pub struct SourceArgs {
    /// `sim`, `microscribe` or `replay`.
    pub source: Option<String>,
    /// For `sim`: a profile file, or a name in the configuration's `profiles/` folder.
    pub profile: Option<String>,
    /// For `sim` (and `microscribe`): the sample period in µs.
    pub period_us: Option<u32>,
    /// For `microscribe`: the serial device.
    pub port: Option<String>,
    /// For `microscribe`: the baud rate (none: detect).
    pub baud: Option<u32>,
    /// Follow mode: the TRUE digitizer base in the robot base, "x,y,z,rx,ry,rz".
    pub true_t_d0_m0: Option<String>,
    /// Follow, pivot and touch modes: the point noise per axis, mm.
    pub point_noise_mm: f64,
    /// Pivot mode: the divot, "x,y,z" in M0 (mm).
    pub pivot_about: Option<String>,
    /// Pivot mode: the TRUE stylus tip in the last encoder's frame, "x,y,z" mm.
    pub true_stylus_tip: Option<String>,
    /// Touch mode: the plan file whose fiducials are touched.
    pub touch_plan: Option<PathBuf>,
    /// Touch mode: the TRUE CT frame in M0, "x,y,z,rx,ry,rz".
    pub true_t_m0_ct: Option<String>,
    /// For `replay`: the speed factor.
    pub speed: f64,
    /// For `replay`: the recording or run folder.
    pub input: Option<PathBuf>,
}

impl Default for SourceArgs {
    /// Nothing given: the configuration's source, the command line's defaults.
    fn default() -> Self {
        Self {
            source: None,
            profile: None,
            period_us: None,
            port: None,
            baud: None,
            true_t_d0_m0: None,
            point_noise_mm: 0.05,
            pivot_about: None,
            true_stylus_tip: None,
            touch_plan: None,
            true_t_m0_ct: None,
            speed: 1.0,
            input: None,
        }
    }
}

/// The source to read: `--source`, else `acquisition.source`.
pub fn source_kind(args: &SourceArgs, config: &CellConfig) -> Result<Source, Failure> {
    let name = args
        .source
        .clone()
        .unwrap_or_else(|| config.acquisition.source.0.name().to_owned());
    Source::from_name(&name).ok_or_else(|| {
        Failure::new(
            ExitReason::Config,
            format!("--source {name:?}: expected sim, microscribe or replay"),
        )
    })
}

/// The simulated digitizer's period, ns: `--period-us`, else `acquisition.period_us`;
/// zero is refused.
pub fn sim_period_ns(args: &SourceArgs, config: &CellConfig) -> Result<u64, Failure> {
    let period_us = args.period_us.unwrap_or(config.acquisition.period_us);
    if period_us == 0 {
        return Err(Failure::new(
            ExitReason::Config,
            "--period-us 0: expected a positive period",
        ));
    }
    Ok(u64::from(period_us) * 1000)
}

/// `n` comma-separated finite numbers given to `flag` (`shape` names them for the error).
pub fn numbers(flag: &str, text: &str, n: usize, shape: &str) -> Result<Vec<f64>, Failure> {
    dynreg_bb::numbers::numbers_n(flag, text, n, shape)
        .map_err(|e| Failure::new(ExitReason::Config, e))
}

/// A pose given as "x,y,z,rx,ry,rz" to `flag` (mm, degrees XYZ fixed).
fn pose_arg(flag: &str, text: &str) -> Result<nalgebra::Isometry3<f64>, Failure> {
    let v = numbers(flag, text, 6, "x,y,z,rx,ry,rz (mm, degrees)")?;
    Ok(dynreg_kinematics::pose::from_translation_xyz_fixed_deg(
        [v[0], v[1], v[2]],
        [v[3], v[4], v[5]],
    ))
}

/// Opens the source `args` and `config` select. `config_path` resolves a profile's name;
/// `ports` gives follow mode the robot's feedback.
pub fn open_source(
    args: &SourceArgs,
    config_path: &std::path::Path,
    config: &CellConfig,
    ports: &Ports,
) -> Result<Box<dyn SampleSource>, Failure> {
    let source = source_kind(args, config)?;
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
            let path = dynreg_motion::profile_path(config_path, &profile_arg);
            let profile = dynreg_motion::Profile::load(&path)
                .map_err(|e| Failure::new(ExitReason::Input, e))?;
            let generator =
                dynreg_motion::JointGenerator::for_cell(config, profile).map_err(|e| {
                    Failure::new(ExitReason::Config, format!("simulated digitizer: {e}"))
                })?;
            let period_ns = sim_period_ns(args, config)?;
            tracing::info!(
                profile = %path.display(),
                period_us = period_ns / 1000,
                "simulated digitizer"
            );
            // The truth goes out beside the samples (off their path) for the tracking report.
            Ok(Box::new(SimSource::new(generator, period_ns).with_truth(
                config.cell.T_D0_M0.pose(),
                config.cell.T_M6_implant.pose(),
            )))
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

/// Follow mode's TRUE digitizer base (`--true-T-D0-M0`) and how far it is from the
/// configured one (mm, degrees); the configured one itself is refused: a calibration would
/// have nothing to recover.
#[allow(non_snake_case)]
pub fn follow_base(
    args: &SourceArgs,
    config: &CellConfig,
) -> Result<(nalgebra::Isometry3<f64>, f64, f64), Failure> {
    let text = args.true_t_d0_m0.as_deref().unwrap_or_default();
    let T_D0_M0_true = pose_arg("--true-T-D0-M0", text)?;
    let nominal = config.T_D0_M0();
    let dt = dynreg_kinematics::pose::translation_distance_mm(&T_D0_M0_true, &nominal);
    let dr = dynreg_kinematics::pose::rotation_distance_rad(&T_D0_M0_true, &nominal).to_degrees();
    if dt < 1e-6 && dr < 1e-6 {
        return Err(Failure::new(
            ExitReason::Config,
            format!(
                "--true-T-D0-M0 {text:?}: the same as the configured cell.T_D0_M0: a \
                 calibration would have nothing to recover"
            ),
        ));
    }
    Ok((T_D0_M0_true, dt, dr))
}

/// The simulated digitizer in follow mode (`--true-T-D0-M0`), reading `<i>/feedback`.
#[allow(non_snake_case)]
fn open_follow(
    args: &SourceArgs,
    config: &CellConfig,
    ports: &Ports,
) -> Result<Box<dyn SampleSource>, Failure> {
    use crate::follow::{FollowOptions, FollowSource, Follower};
    let (T_D0_M0_true, dt, dr) = follow_base(args, config)?;
    let mut opts = FollowOptions::new(T_D0_M0_true, config.T_D6_tool());
    opts.noise_mm = args.point_noise_mm;
    let follower = Follower::new(
        config.digitizer_chain(),
        config.counts_per_rev(),
        &config.digitizer_home_rad(),
        opts,
    )
    .map_err(|e| Failure::new(ExitReason::Config, e))?;
    let period_ns = sim_period_ns(args, config)?;
    let feedback = ports.polled_subscriber::<dynreg_messages::Feedback>(Topic::Feedback, 16)?;
    let poll = Box::new(move || {
        let mut last = None;
        feedback
            .drain(|fb| last = Some(*fb))
            .map_err(|e| e.to_string())?;
        Ok(last)
    });
    tracing::info!(
        period_us = period_ns / 1000,
        noise_mm = args.point_noise_mm,
        from_nominal_mm = dt,
        from_nominal_deg = dr,
        "simulated digitizer following the robot's tool tip"
    );
    Ok(Box::new(FollowSource::new(follower, period_ns, poll)))
}

/// The simulated digitizer in pivot mode (`--pivot-about`) or touch mode (`--touch-plan`).
#[allow(non_snake_case)]
fn open_touch(args: &SourceArgs, config: &CellConfig) -> Result<Box<dyn SampleSource>, Failure> {
    use crate::touch::{Arm, PivotOptions, Pivoter, Script, TouchOptions, TouchSource, Toucher};
    use nalgebra::{Point3, Vector3};
    let bad = |e: SourceError| Failure::new(ExitReason::Config, e);
    let arm = Arm {
        chain: config.digitizer_chain(),
        counts_per_rev: config.counts_per_rev().to_vec(),
        home: config.digitizer_home_rad(),
    };
    let period_ns = sim_period_ns(args, config)?;
    let script = match (&args.pivot_about, &args.touch_plan) {
        (Some(divot), None) => {
            let d = numbers("--pivot-about", divot, 3, "x,y,z (mm)")?;
            let tip = match &args.true_stylus_tip {
                Some(t) => {
                    Vector3::from_column_slice(&numbers("--true-stylus-tip", t, 3, "x,y,z (mm)")?)
                }
                None => arm.table_tip().map_err(bad)?,
            };
            let mut opts = PivotOptions::new(Point3::new(d[0], d[1], d[2]), tip);
            opts.noise_mm = args.point_noise_mm;
            tracing::info!(
                divot_mm = ?d,
                true_tip_mm = ?[tip.x, tip.y, tip.z],
                noise_mm = args.point_noise_mm,
                period_us = period_ns / 1000,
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
            let T_M0_CT = pose_arg("--true-T-M0-CT", text)?;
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
                period_us = period_ns / 1000,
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
    Ok(Box::new(TouchSource::new(script, period_ns)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell() -> CellConfig {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        CellConfig::load(&dir.join("dynreg.toml")).expect("the shipped configuration")
    }

    fn refused(r: Result<impl std::fmt::Debug, Failure>) -> String {
        let e = r.expect_err("refused");
        assert_eq!(e.reason, ExitReason::Config);
        e.message
    }

    #[test]
    fn numbers_take_exactly_n_finite_values_and_name_the_flag() {
        assert_eq!(
            numbers("--pivot-about", " 1, -2.5,3 ", 3, "x,y,z (mm)").unwrap(),
            vec![1.0, -2.5, 3.0]
        );
        for (bad, says) in [
            (
                "1,2",
                "expected 3 comma-separated values (x,y,z (mm)), got 2",
            ),
            ("1,2,3,4", "got 4"),
            ("1,x,3", "value 2 `x` is not a number"),
            ("1,inf,3", "value 2 is not finite"),
            ("", "value 1 `` is not a number"),
            ("1,,3", "value 2 `` is not a number"),
        ] {
            let m = refused(numbers("--pivot-about", bad, 3, "x,y,z (mm)"));
            assert!(m.starts_with("--pivot-about"), "{m}");
            assert!(m.contains(says), "{bad:?}: {m}");
        }
        let m = refused(pose_arg("--true-T-M0-CT", "1,2,3"));
        assert!(m.contains("x,y,z,rx,ry,rz"), "{m}");
    }

    #[test]
    fn a_pose_argument_is_millimetres_and_fixed_xyz_degrees() {
        let p = pose_arg("--true-T-D0-M0", "10,20,30,0,0,90").unwrap();
        assert!((p.translation.vector - nalgebra::Vector3::new(10.0, 20.0, 30.0)).norm() < 1e-12);
        let x = p.rotation * nalgebra::Vector3::x();
        assert!((x - nalgebra::Vector3::y()).norm() < 1e-12, "{x}");
    }

    #[test]
    fn the_period_comes_from_the_command_line_over_the_configuration_and_is_never_zero() {
        let config = cell();
        let mut args = SourceArgs::default();
        assert_eq!(
            sim_period_ns(&args, &config).unwrap(),
            u64::from(config.acquisition.period_us) * 1000
        );
        args.period_us = Some(4000);
        assert_eq!(sim_period_ns(&args, &config).unwrap(), 4_000_000);
        args.period_us = Some(0);
        assert!(refused(sim_period_ns(&args, &config)).contains("--period-us 0"));
    }

    #[test]
    fn the_source_comes_from_the_command_line_over_the_configuration() {
        let config = cell();
        let mut args = SourceArgs::default();
        assert_eq!(
            source_kind(&args, &config).unwrap(),
            config.acquisition.source.0
        );
        args.source = Some("replay".into());
        assert_eq!(source_kind(&args, &config).unwrap(), Source::Replay);
        args.source = Some("camera".into());
        assert!(refused(source_kind(&args, &config)).contains("\"camera\""));
    }

    #[test]
    fn a_follow_base_equal_to_the_configured_one_is_refused() {
        let config = cell();
        let p = config.T_D0_M0();
        let t = p.translation.vector;
        let (rx, ry, rz) = p.rotation.euler_angles();
        let text = |dx: f64| {
            format!(
                "{},{},{},{},{},{}",
                t.x + dx,
                t.y,
                t.z,
                rx.to_degrees(),
                ry.to_degrees(),
                rz.to_degrees()
            )
        };
        let args = SourceArgs {
            true_t_d0_m0: Some(text(0.0)),
            ..SourceArgs::default()
        };
        assert!(refused(follow_base(&args, &config)).contains("nothing to recover"));
        let args = SourceArgs {
            true_t_d0_m0: Some(text(2.0)),
            ..SourceArgs::default()
        };
        let (_, dt, dr) = follow_base(&args, &config).unwrap();
        assert!((dt - 2.0).abs() < 1e-6 && dr < 1e-6, "{dt} mm {dr} deg");
    }
}
