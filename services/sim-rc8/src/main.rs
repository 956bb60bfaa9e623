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
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use dynreg_config::CellConfig;
use dynreg_kinematics::denso::AngleConvention;
use dynreg_sim_rc8::{ControllerConvention, SimConfig, SimController};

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

/// Set by SIGUSR1: drop every connection.
static DISCONNECT: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigusr1(_: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    DISCONNECT.store(true, Ordering::SeqCst);
}

/// Set by SIGUSR2: a servo error.
static SERVO_ERROR: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigusr2(_: libc::c_int) {
    // Only an atomic store: async-signal-safe.
    SERVO_ERROR.store(true, Ordering::SeqCst);
}

/// How long the controller keeps serving after its supervisor died (see `run`).
const STOP_GRACE: std::time::Duration = std::time::Duration::from_millis(300);

fn main() {
    if let Err(e) = run() {
        eprintln!("dynreg-sim-rc8: {}", one_line(&e));
        std::process::exit(1);
    }
}

/// The error and its causes on one line, skipping a cause its parent already quotes.
fn one_line(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    // Under `dynreg up`: SIGTERM (the clean stop below) when the supervisor dies.
    let supervisor = dynreg_runtime::parent::exit_with_supervisor()?;
    let cell = CellConfig::load(&args.config)?;
    let mut config = SimConfig::from_cell(&cell);
    if args.no_program {
        config.program_variable = None;
    }
    config.motion_log = args.motion_log.clone();
    config.call_log = args.call_log.clone();
    config.convention.flip_joint = args.flip_joint;
    if let Some(angles) = args.p_angles {
        config.convention.p_angles = angles;
    }
    let sim = SimController::new(config).context("cannot build the simulated controller")?;
    let (tx, rx) = mpsc::channel();
    ctrlc::set_handler(move || {
        let _ = tx.send(());
    })
    .context("cannot install the signal handler")?;
    // SAFETY: the handler only stores to an atomic.
    let handler = on_sigusr1 as extern "C" fn(libc::c_int) as libc::sighandler_t;
    if unsafe { libc::signal(libc::SIGUSR1, handler) } == libc::SIG_ERR {
        anyhow::bail!("cannot install the SIGUSR1 handler");
    }
    let handler2 = on_sigusr2 as extern "C" fn(libc::c_int) as libc::sighandler_t;
    // SAFETY: the handler only stores to an atomic.
    if unsafe { libc::signal(libc::SIGUSR2, handler2) } == libc::SIG_ERR {
        anyhow::bail!("cannot install the SIGUSR2 handler");
    }
    let truth = match &args.instance {
        Some(name) => {
            let instance = dynreg_messages::service::Instance::new(name)
                .map_err(|e| anyhow::anyhow!("--instance: {e}"))?;
            Some(dynreg_sim_rc8::truth::TruthPublisher::start(
                sim.clone(),
                instance,
            ))
        }
        None => None,
    };
    let mut servers = serve(&sim, &args, args.listen)?;
    // The port actually bound (after a port-0 bind): a disconnect serves that one again.
    let listen = servers.first().map_or(args.listen, |s| s.local_addr());
    // Until SIGINT/SIGTERM, checking for a disconnect every 20 ms.
    // Until SIGINT/SIGTERM, checking for a servo error every 20 ms too.
    while let Err(mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(Duration::from_millis(20)) {
        if SERVO_ERROR.swap(false, Ordering::SeqCst) {
            let was = sim.servo_error();
            eprintln!(
                "dynreg-sim-rc8: SIGUSR2: servo error (slave mode {}, motors off)",
                if was { "ended" } else { "was off" }
            );
        }
        if DISCONNECT.swap(false, Ordering::SeqCst) {
            for s in servers.drain(..) {
                s.stop();
            }
            eprintln!("dynreg-sim-rc8: SIGUSR1: dropped every connection");
            servers = serve(&sim, &args, listen)?;
        }
    }
    // A real controller outlives the set. When the supervisor died, every stage got SIGTERM
    // at once: keep serving a moment so the output's final hold still reaches the arm.
    if supervisor.is_some_and(dynreg_runtime::parent::supervisor_gone) {
        std::thread::sleep(STOP_GRACE);
    }
    for s in servers {
        s.stop();
    }
    if let Some(t) = truth {
        t.stop();
    }
    Ok(())
}

/// Serves TCP (unless `--udp-only`) and UDP (with `--udp`/`--udp-only`) on `listen`.
fn serve(
    sim: &SimController,
    args: &Args,
    listen: SocketAddr,
) -> anyhow::Result<Vec<dynreg_bcap::server::ServerHandle>> {
    let mut servers = Vec::new();
    if !args.udp_only {
        let s = sim
            .serve_tcp(listen)
            .with_context(|| format!("cannot listen on {listen} (tcp)"))?;
        println!("listening on {} (tcp)", s.local_addr());
        servers.push(s);
    }
    if args.udp || args.udp_only {
        // Same port as TCP (after a port-0 TCP bind, the port TCP got).
        let addr = servers.first().map_or(listen, |s| s.local_addr());
        let s = sim
            .serve_udp(addr)
            .with_context(|| format!("cannot listen on {addr} (udp)"))?;
        println!("listening on {} (udp)", s.local_addr());
        servers.push(s);
    }
    Ok(servers)
}
