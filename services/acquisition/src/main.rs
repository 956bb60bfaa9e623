//! `dynreg-acquisition --source sim|microscribe|replay`: one digitizer sample per period on
//! `dynreg/joints`. The source is chosen by `dynreg_acquisition::source_select`, the loop is
//! `dynreg_acquisition::process`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dynreg_acquisition::source_select::SourceArgs;
use dynreg_messages::ProcessKind;
use dynreg_runtime::args::ProcessArgs;

/// Acquisition stage of dynreg.
#[derive(Debug, Parser)]
#[command(name = "dynreg-acquisition", version)]
struct Args {
    #[command(flatten)]
    process: ProcessArgs,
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
    let source = SourceArgs {
        source: args.source,
        profile: args.profile,
        period_us: args.period_us,
        port: args.port,
        baud: args.baud,
        true_t_d0_m0: args.true_t_d0_m0,
        point_noise_mm: args.point_noise_mm,
        pivot_about: args.pivot_about,
        true_stylus_tip: args.true_stylus_tip,
        touch_plan: args.touch_plan,
        true_t_m0_ct: args.true_t_m0_ct,
        speed: args.speed,
        input: args.input,
    };
    dynreg_runtime::process::run(ProcessKind::Acquisition, args.process, |start| {
        dynreg_acquisition::process::run(start, &source)
    })
}
