//! `dynreg calibrate pivot`: the stylus tip (from the joints and the model's chain up to the
//! last encoder) or the drill tip (from the robot's reported flange poses) while the tool
//! pivots about a fixed point.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use dynreg_calibration::pivot;
use dynreg_calibration::record::{self, Provenance};
use dynreg_kinematics::{Pose, pose};
use dynreg_messages::{Feedback, JointSample};

use crate::calibrate_io::{self, Digitizer, Sink, SourceArgs};

/// Most poses fitted: a long recording is thinned evenly (the file keeps every pose used).
const MAX_POSES: usize = 2000;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Tool {
    /// The digitizer's stylus in a divot: its tip in the last encoder's frame
    /// (`[calibration] stylus_tip`).
    Stylus,
    /// The robot's drill in a cone, jogged from the pendant: its tip in the wrist frame
    /// (`[calibration] T_D6_tool`).
    Drill,
}

#[derive(Debug, clap::Args)]
pub struct PivotArgs {
    /// Which tool pivots.
    #[arg(long, value_enum)]
    tool: Tool,
    /// The cell configuration.
    #[arg(long, default_value = "config/dynreg.toml")]
    config: PathBuf,
    #[command(flatten)]
    source: SourceArgs,
    /// Live: how long to collect poses, seconds (pivot the tool meanwhile).
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Where to write the calibration (default: calibration/stylus.toml or drill.toml beside
    /// the configuration).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Default)]
struct Poses {
    tool: Option<Tool>,
    poses: Vec<Pose>,
    model: Option<u64>,
    refused: u64,
}

impl Sink for Poses {
    fn joints(&mut self, digitizer: &mut Digitizer, s: &JointSample) -> bool {
        if self.tool == Some(Tool::Stylus)
            && let Some(m) = digitizer.on_joints(s)
        {
            match digitizer.pointer(&m).last_encoder_pose(&m.q) {
                Ok(p) => self.poses.push(p),
                Err(_) => self.refused += 1,
            }
            self.model = Some(m.model_id);
        }
        true
    }
    fn feedback(&mut self, f: &Feedback) -> bool {
        if self.tool == Some(Tool::Drill) && f.pose_valid != 0 {
            match pose::from_rows(&f.T_D0_D6_actual) {
                // The output repeats the last pose while nothing moves: one of each.
                Ok(p) if self.poses.last() != Some(&p) => self.poses.push(p),
                Ok(_) => {}
                Err(_) => self.refused += 1,
            }
        }
        true
    }
}

pub fn run(args: PivotArgs) -> anyhow::Result<ExitCode> {
    let config = calibrate_io::load_config(&args.config)?;
    let mut sink = Poses {
        tool: Some(args.tool),
        ..Poses::default()
    };
    if args.source.recording.is_none() {
        eprintln!(
            "pivot the {} about a fixed point for {:.0} s ...",
            match args.tool {
                Tool::Stylus => "stylus tip in its divot",
                Tool::Drill => "drill tip in its cone (jog the robot from the pendant)",
            },
            args.seconds
        );
    }
    let digitizer = calibrate_io::read(
        &args.source,
        &config,
        Duration::from_secs_f64(args.seconds.max(0.0)),
        &mut sink,
    )?;
    if args.tool == Tool::Stylus {
        digitizer.single_model()?;
    }
    let step = sink.poses.len().div_ceil(MAX_POSES).max(1);
    let poses: Vec<Pose> = sink.poses.iter().step_by(step).copied().collect();
    let c = &config.calibration.pivot;
    let fit = pivot::fit(&poses, &c.limits(), &c.rejection())?;
    let (frames, key, name, tool) = match args.tool {
        Tool::Stylus => {
            let n = digitizer
                .pointers
                .first()
                .map_or(5, |(_, p)| p.encoded_joints());
            (
                (format!("M{n}"), "stylus-tip"),
                "stylus_tip",
                "stylus",
                "stylus",
            )
        }
        Tool::Drill => (("D6".to_owned(), "tool"), "T_D6_tool", "drill", "drill"),
    };
    let t = fit.tip_mm;
    println!(
        "pivot ({name}): tip ({:.3}, {:.3}, {:.3}) mm in {}, rms {:.3} mm, {} of {} poses kept, {:.1}° rotation about the weakest axis",
        t.x,
        t.y,
        t.z,
        frames.0,
        fit.rms_mm,
        fit.kept(),
        poses.len(),
        fit.rotation_spread_deg
    );
    let provenance = Provenance {
        unix_s: dynreg_bb::clock::unix_now_s(),
        digitizer_model_id: sink.model,
        tool: tool.into(),
        source: args.source.describe()?,
        note: format!(
            "algebraic least squares R_i p_tip + t_i = p_pivot over {} poses (every {step}th of {})",
            poses.len(),
            sink.poses.len()
        ),
    };
    let file = record::pivot(&fit, (&frames.0, frames.1), &poses, &provenance);
    let path = calibrate_io::output_path(&config, args.out.as_deref(), name);
    calibrate_io::write(&config, &path, &file, key)?;
    Ok(ExitCode::SUCCESS)
}
