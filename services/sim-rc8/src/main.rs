//! `dynreg-sim-rc8`: a simulated DENSO RC8 speaking b-CAP.
//!
//! `dynreg-sim-rc8 [--listen ADDR:PORT] [--udp | --udp-only] [--config FILE] [--no-program]
//! [--motion-log FILE] [--call-log FILE] [--flip-joint J] [--p-angles xyz-fixed|zyx-fixed]`
//! serves TCP on ADDR:PORT (default 127.0.0.1:5007); `--udp` serves UDP on the same port as
//! well, `--udp-only` UDP instead of TCP. Prints `listening on ADDR (tcp|udp)` per socket and
//! stops cleanly on SIGINT/SIGTERM. SIGUSR1 drops every connection (a controller-side
//! disconnect, for the fault suite): the sockets are closed and served again on the same
//! address, the arm keeps its state, the client must reconnect. SIGUSR2 injects a servo error
//! (a controller error, for tests and fault drills): slave mode ends, the motors go off, the
//! arm halts and an error is recorded; the client's next slvMove is refused.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::Parser;
use dynreg_kinematics::denso::AngleConvention;
use dynreg_sim_rc8::ControllerConvention;
use dynreg_sim_rc8::options::{Options, Transports};

#[derive(Parser, Debug)]
#[command(
    name = "dynreg-sim-rc8",
    about = "A simulated DENSO RC8 controller speaking b-CAP"
)]
struct Args {
    /// Address to serve on.
    #[arg(long, default_value = "127.0.0.1:5007")]
    listen: SocketAddr,
    /// Serve UDP on the same port as well as TCP.
    #[arg(long, conflicts_with = "udp_only")]
    udp: bool,
    /// Serve UDP only.
    #[arg(long)]
    udp_only: bool,
    /// The cell configuration (robot DH table, speeds, home pose, [output.sim_rc8]).
    #[arg(long, default_value = "config/dynreg.toml")]
    config: PathBuf,
    /// No PAC program: P0 does not move the arm (only Robot_Move and slave mode do).
    #[arg(long)]
    no_program: bool,
    /// Log every accepted motion target to this file, one JSON line each (the robot's
    /// side of the wire; see the library's `motion_log`).
    #[arg(long)]
    motion_log: Option<PathBuf>,
    /// Log every b-CAP call served to this file, one JSON line each (what a client asked
    /// of the controller; see the library's `call_log`).
    #[arg(long)]
    call_log: Option<PathBuf>,
    /// Report and read this joint (1..6 or J1..J6) with the other sign than the configured
    /// table's: a controller the configured joint mapping is wrong for (commissioning tests).
    #[arg(long, value_name = "J", value_parser = ControllerConvention::joint_from_name)]
    flip_joint: Option<usize>,
    /// The P angle convention reported and read: `xyz-fixed` (dynreg's reading of DENSO's,
    /// the default) or `zyx-fixed` (commissioning tests).
    #[arg(long, value_name = "NAME", value_parser = ControllerConvention::angles_from_name)]
    p_angles: Option<AngleConvention>,
    /// Publish the arm's true pose every 2 ms on `<INSTANCE>/truth` (recorded for the
    /// tracking report; `dynreg up` passes its instance).
    #[arg(long)]
    instance: Option<String>,
}

impl Args {
    fn into_options(self) -> Options {
        Options {
            listen: self.listen,
            transports: Transports::from_flags(self.udp, self.udp_only),
            config: self.config,
            no_program: self.no_program,
            motion_log: self.motion_log,
            call_log: self.call_log,
            flip_joint: self.flip_joint,
            p_angles: self.p_angles,
            instance: self.instance,
        }
    }
}

fn main() {
    let options = Args::parse().into_options();
    if let Err(e) = dynreg_sim_rc8::process::run(&options) {
        eprintln!("dynreg-sim-rc8: {}", one_line(&e));
        std::process::exit(1);
    }
}

/// The error and its causes on one line, skipping a cause its parent already quotes.
fn one_line(e: &dyn std::error::Error) -> String {
    let mut out = String::new();
    let mut cause = Some(e);
    while let Some(e) = cause {
        let text = e.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
        cause = e.source();
    }
    out
}
