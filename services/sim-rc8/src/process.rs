//! The `dynreg-sim-rc8` process: tied to its supervisor, the controller built from the
//! settings, served until SIGINT/SIGTERM; SIGUSR1 drops every connection, SIGUSR2 injects a
//! servo error; the arm's truth published while it runs.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use dynreg_bcap::server::ServerHandle;
use dynreg_runtime::parent::{self, ParentError};

use crate::options::{Options, OptionsError, Transports};
use crate::truth::TruthPublisher;
use crate::{SimController, SimError};

/// How often the loop looks for a stop, a disconnect or a servo error.
const POLL: Duration = Duration::from_millis(20);

/// How long the controller keeps serving after its supervisor died (see [`run`]).
const STOP_GRACE: Duration = Duration::from_millis(300);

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

/// Why the process stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// It cannot be tied to its supervisor.
    #[error(transparent)]
    Parent(#[from] ParentError),
    /// The command line cannot be run.
    #[error(transparent)]
    Options(#[from] OptionsError),
    /// The settings do not make a controller.
    #[error("cannot build the simulated controller")]
    Build(#[source] SimError),
    /// The SIGINT/SIGTERM handler cannot be installed.
    #[error("cannot install the signal handler")]
    Shutdown(#[source] ctrlc::Error),
    /// The SIGUSR1 or SIGUSR2 handler cannot be installed.
    #[error("cannot install the {0} handler")]
    Signal(&'static str),
    /// A socket cannot be bound.
    #[error("cannot listen on {addr} ({transport})")]
    Listen {
        /// The address.
        addr: SocketAddr,
        /// `tcp` or `udp`.
        transport: &'static str,
        /// Why.
        source: std::io::Error,
    },
}

/// Runs the process until SIGINT/SIGTERM.
pub fn run(options: &Options) -> Result<(), ProcessError> {
    // Under `dynreg up`: SIGTERM (the clean stop below) when the supervisor dies.
    let supervisor = parent::exit_with_supervisor()?;
    let settings = options.load()?;
    // Prepared (memory locked) at normal priority before any thread starts; real time is
    // entered once the server is up, for every thread (docs/realtime.md).
    let realtime = dynreg_messages::ProcessKind::SimRc8
        .realtime_priority()
        .map(|priority| dynreg_runtime::realtime::prepare("sim-rc8", priority, &settings.realtime));
    let sim = SimController::new(settings.sim).map_err(ProcessError::Build)?;
    let (tx, rx) = mpsc::channel();
    ctrlc::set_handler(move || {
        let _ = tx.send(());
    })
    .map_err(ProcessError::Shutdown)?;
    install_fault_signals()?;
    let truth = settings
        .truth
        .map(|instance| TruthPublisher::start(sim.clone(), instance));
    let mut serving = Serving::start(sim, settings.transports, settings.listen)?;
    if let Some(realtime) = realtime {
        // Its own log has no tracing subscriber: the one warning goes to stderr.
        if realtime.enter().scheduling == dynreg_messages::Scheduling::Refused {
            eprintln!(
                "dynreg-sim-rc8: real-time scheduling refused; running with normal priority \
                 (docs/realtime.md)"
            );
        }
    }
    // Until SIGINT/SIGTERM, checking for a servo error and a disconnect every 20 ms.
    while let Err(mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(POLL) {
        if SERVO_ERROR.swap(false, Ordering::SeqCst) {
            let was = serving.servo_error();
            eprintln!(
                "dynreg-sim-rc8: SIGUSR2: servo error (slave mode {}, motors off)",
                if was { "ended" } else { "was off" }
            );
        }
        if DISCONNECT.swap(false, Ordering::SeqCst) {
            serving.drop_connections(|| {
                eprintln!("dynreg-sim-rc8: SIGUSR1: dropped every connection");
            })?;
        }
    }
    // A real controller outlives the set. When the supervisor died, every stage got SIGTERM
    // at once: keep serving a moment so the output's final hold still reaches the arm.
    if supervisor.is_some_and(parent::supervisor_gone) {
        std::thread::sleep(STOP_GRACE);
    }
    serving.stop();
    if let Some(t) = truth {
        t.stop();
    }
    Ok(())
}

/// SIGUSR1 and SIGUSR2 set their flags.
fn install_fault_signals() -> Result<(), ProcessError> {
    let handlers: [(libc::c_int, &'static str, extern "C" fn(libc::c_int)); 2] = [
        (libc::SIGUSR1, "SIGUSR1", on_sigusr1),
        (libc::SIGUSR2, "SIGUSR2", on_sigusr2),
    ];
    for (signal, name, handler) in handlers {
        // SAFETY: the handler only stores to an atomic.
        if unsafe { libc::signal(signal, handler as libc::sighandler_t) } == libc::SIG_ERR {
            return Err(ProcessError::Signal(name));
        }
    }
    Ok(())
}

/// The controller served on its sockets.
pub struct Serving {
    sim: SimController,
    transports: Transports,
    /// The address served: after a port-0 bind, the port actually bound, so a disconnect
    /// serves that one again.
    listen: SocketAddr,
    servers: Vec<ServerHandle>,
}

impl Serving {
    /// Serves `sim` on `listen`; prints `listening on ADDR (tcp|udp)` per socket.
    pub fn start(
        sim: SimController,
        transports: Transports,
        listen: SocketAddr,
    ) -> Result<Serving, ProcessError> {
        let servers = serve(&sim, transports, listen)?;
        let listen = servers.first().map_or(listen, |s| s.local_addr());
        Ok(Serving {
            sim,
            transports,
            listen,
            servers,
        })
    }

    /// The address served (the bound port after a port-0 bind).
    pub fn local_addr(&self) -> SocketAddr {
        self.listen
    }

    /// A servo error (SIGUSR2); returns whether slave mode was on.
    pub fn servo_error(&self) -> bool {
        self.sim.servo_error()
    }

    /// A controller-side disconnect (SIGUSR1): every socket closed, `dropped` called, then
    /// the same address served again. The arm keeps its state.
    pub fn drop_connections(&mut self, dropped: impl FnOnce()) -> Result<(), ProcessError> {
        for s in self.servers.drain(..) {
            s.stop();
        }
        dropped();
        self.servers = serve(&self.sim, self.transports, self.listen)?;
        Ok(())
    }

    /// Closes every socket.
    pub fn stop(self) {
        for s in self.servers {
            s.stop();
        }
    }
}

/// Serves TCP and UDP, as `transports` says, on `listen`.
fn serve(
    sim: &SimController,
    transports: Transports,
    listen: SocketAddr,
) -> Result<Vec<ServerHandle>, ProcessError> {
    let mut servers = Vec::new();
    if transports.tcp() {
        let s = sim
            .serve_tcp(listen)
            .map_err(|source| ProcessError::Listen {
                addr: listen,
                transport: "tcp",
                source,
            })?;
        println!("listening on {} (tcp)", s.local_addr());
        servers.push(s);
    }
    if transports.udp() {
        // Same port as TCP (after a port-0 TCP bind, the port TCP got).
        let addr = servers.first().map_or(listen, |s| s.local_addr());
        let s = sim.serve_udp(addr).map_err(|source| ProcessError::Listen {
            addr,
            transport: "udp",
            source,
        })?;
        println!("listening on {} (udp)", s.local_addr());
        servers.push(s);
    }
    Ok(servers)
}

#[cfg(test)]
mod tests {
    use std::io::Read;
    use std::net::{TcpListener, TcpStream, UdpSocket};
    use std::path::Path;

    use dynreg_config::CellConfig;

    use super::*;
    use crate::SimConfig;

    fn sim() -> SimController {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
        SimController::new(SimConfig::from_cell(&CellConfig::load(&path).unwrap())).unwrap()
    }

    fn any_port() -> SocketAddr {
        "127.0.0.1:0".parse().unwrap()
    }

    #[test]
    fn tcp_and_udp_share_the_port_tcp_got() {
        let serving = Serving::start(sim(), Transports::TcpAndUdp, any_port()).unwrap();
        let addr = serving.local_addr();
        assert_ne!(addr.port(), 0);
        assert_eq!(serving.servers.len(), 2);
        assert!(serving.servers.iter().all(|s| s.local_addr() == addr));
        // Both sockets are taken: binding either again fails.
        assert!(TcpListener::bind(addr).is_err());
        assert!(UdpSocket::bind(addr).is_err());
        serving.stop();
    }

    #[test]
    fn a_disconnect_closes_the_connections_and_serves_the_same_port_again() {
        let mut serving = Serving::start(sim(), Transports::Tcp, any_port()).unwrap();
        let addr = serving.local_addr();
        let mut client = TcpStream::connect(addr).unwrap();
        client
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut called = false;
        serving.drop_connections(|| called = true).unwrap();
        assert!(called);
        // The old connection is closed by the controller: end of stream or a reset.
        let mut buf = [0u8; 16];
        assert!(matches!(client.read(&mut buf), Ok(0) | Err(_)));
        assert_eq!(serving.local_addr(), addr);
        assert!(TcpStream::connect(addr).is_ok());
        serving.stop();
    }

    #[test]
    fn a_taken_address_is_named() {
        let taken = TcpListener::bind(any_port()).unwrap();
        let addr = taken.local_addr().unwrap();
        let e = Serving::start(sim(), Transports::Tcp, addr)
            .err()
            .expect("the address is taken");
        assert!(
            matches!(
                e,
                ProcessError::Listen {
                    transport: "tcp",
                    ..
                }
            ),
            "{e:?}"
        );
        assert_eq!(e.to_string(), format!("cannot listen on {addr} (tcp)"));
    }
}
