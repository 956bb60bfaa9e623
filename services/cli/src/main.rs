//! `dynreg`: the operator and analysis command line. Each subcommand lives in its own module;
//! this file only parses and dispatches, and turns an error into one line and an exit code.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod calibrate;
mod calibrate_base;
mod calibrate_io;
mod calibrate_pivot;
mod calibrate_plan;
mod commission;
mod commission_digitizer;
mod commission_robot;
mod config_cmd;
mod down;
mod event_log;
mod host_check;
mod host_jitter;
mod instance_args;
mod kin;
mod lag;
mod ops;
mod plan_cmd;
mod plan_print;
mod plot;
mod progress_display;
mod request;
mod set_args;
mod status;
mod supervise;
mod supervised;
mod up;
mod wall_clock;

/// dynreg keeps a robot-held dental drill locked to a moving jaw.
#[derive(Debug, Parser)]
#[command(name = "dynreg", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Calibrate the cell: base (T_D0_M0), pivot (a tool tip), plan (the implant plan on the jaw).
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateCommand),
    /// Check a configuration file.
    #[command(subcommand)]
    Config(config_cmd::ConfigCommand),
    /// The first bench day: check the configured kinematics against the controller and the
    /// digitizer (read-only), and record it; arming a real controller needs a pass.
    #[command(subcommand)]
    Commission(commission::CommissionCommand),
    /// Kinematics: forward, inverse, DH tables, registration.
    #[command(subcommand)]
    Kin(kin::KinCommand),
    /// Lag report of a recording.
    Lag(lag::LagArgs),
    /// Plots of a recording (tracking per axis, lag histogram) as PNG.
    Plot(plot::PlotArgs),
    /// How late this host wakes a bare periodic sleeper (the floor under any lag figure).
    HostJitter(host_jitter::HostJitterArgs),
    /// This machine's real-time facts (kernel, throttling, limits, CPUs, idle states, swap,
    /// clock source), each with what to change for a cell PC.
    HostCheck(host_check::HostCheckArgs),
    #[command(flatten)]
    Ops(ops::OpsCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    dynreg_runtime::trace::quiet_iceoryx2();
    let result = match cli.command {
        Command::Calibrate(c) => calibrate::run(c),
        Command::Config(c) => config_cmd::run(c),
        Command::Commission(c) => commission::run(c),
        Command::Kin(c) => kin::run(c),
        Command::Lag(a) => lag::run(a),
        Command::Plot(a) => plot::run(a),
        Command::HostJitter(a) => host_jitter::run(a),
        Command::HostCheck(a) => host_check::run(a),
        Command::Ops(c) => ops::run(c),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("dynreg: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
