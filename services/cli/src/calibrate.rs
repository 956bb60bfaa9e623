//! `dynreg calibrate base|pivot|plan`: the cell's calibrations (docs/calibration.md). The
//! mathematics is `dynreg-calibration`'s; the three commands read the measurements (a running
//! set's topics, or a recording, through `calibrate_io`), call it, print the result and write
//! the calibration file the configuration's `[calibration]` then references. This file only
//! dispatches.

use std::process::ExitCode;

#[derive(Debug, clap::Subcommand)]
pub enum CalibrateCommand {
    /// Base to base: the robot's tool tip at each position of `[calibration.base]
    /// pattern_mm` (vetted calibration-pose moves), the stylus on it; writes T_D0_M0.
    Base(crate::calibrate_base::BaseArgs),
    /// A tip offset from pivoting about a fixed point: the stylus in a divot (its tip in the
    /// last encoder's frame) or the drill in a cone (its tip in the wrist frame, T_D6_tool).
    Pivot(crate::calibrate_pivot::PivotArgs),
    /// Plan registration: the fiducials of the plan file touched with the stylus, then the
    /// stylus clamped to the splint; writes T_M6_implant with its FRE and TRE estimate.
    Plan(crate::calibrate_plan::PlanArgs),
}

pub fn run(command: CalibrateCommand) -> anyhow::Result<ExitCode> {
    match command {
        CalibrateCommand::Base(a) => crate::calibrate_base::run(a),
        CalibrateCommand::Pivot(a) => crate::calibrate_pivot::run(a),
        CalibrateCommand::Plan(a) => crate::calibrate_plan::run(a),
    }
}
