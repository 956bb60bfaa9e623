//! Harness for the system tests: the real dynreg processes, started in an isolated instance
//! (their own service names) with their own run folder, stopped (or killed) by the test.
//!
//! The binaries are the workspace's, built beforehand by `scripts/test.sh`
//! (`cargo build --workspace --bins`); cargo cannot build them from inside a running test.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{ControlOp, ControlReply, ControlRequest, ProcessKind, StageStatus};
use dynreg_runtime::Ports;
use dynreg_supervision::process::SUPERVISOR_BINARY;
use dynreg_supervision::{Launch, Launched, Launcher, RunDir, Stopped};

/// The folder of the workspace's binaries for the profile the tests were built with.
pub fn bin_dir() -> PathBuf {
    // target/<profile>/deps/<test binary>
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf()
}

/// The path of one binary; fails the test with the remedy when it is missing.
pub fn bin(name: &str) -> PathBuf {
    let path = bin_dir().join(name);
    assert!(
        path.exists(),
        "{} is missing: build the binaries first (scripts/test.sh runs `cargo build --workspace --bins`)",
        path.display()
    );
    path
}

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("repo root")
        .to_path_buf()
}

/// One set at a time per test binary: the timing assertions (a hold within 3 periods) are
/// about dynreg, not about how many sets share the machine's two cores.
static ONE_SET_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// A running set of processes in one instance, started through the plan's launcher
/// (`dynreg_supervision::Launcher`) as `dynreg up` starts its stages; each process's log is
/// `logs/<name>.log` of the run folder.
pub struct Set {
    /// The instance every process of this set uses.
    pub instance: String,
    /// The run folder (logs, recording, registration).
    pub dir: tempfile::TempDir,
    /// The configuration file the processes read.
    pub config: PathBuf,
    launcher: Launcher,
    children: Vec<Launched>,
    /// The registration the last [`Set::register`] captured: what [`Set::arm`] names.
    registered: std::cell::Cell<u64>,
    _turn: std::sync::MutexGuard<'static, ()>,
}

impl Set {
    /// A new set named after `tag`, with the repository's configuration edited by `edit`
    /// (a function of the TOML text).
    pub fn new(tag: &str, edit: impl FnOnce(String) -> String) -> Set {
        // A test that panicked while holding the turn poisons the lock; the next may go on.
        let turn = ONE_SET_AT_A_TIME
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let instance = format!("st{}{}", std::process::id(), tag);
        let dir = tempfile::Builder::new()
            .prefix(&format!("dynreg-{tag}-"))
            .tempdir()
            .expect("tempdir");
        let text = fs::read_to_string(repo().join("config/dynreg.toml")).expect("config");
        // Relative paths in the configuration (profiles) resolve from the config's folder:
        // point the copy at the repository's profiles.
        let text = edit(text);
        let config_dir = dir.path().join("config");
        fs::create_dir_all(&config_dir).unwrap();
        let config = config_dir.join("dynreg.toml");
        fs::write(&config, text).unwrap();
        let profiles = config_dir.join("profiles");
        std::os::unix::fs::symlink(repo().join("config/profiles"), &profiles).unwrap();
        let run = RunDir::new(dir.path());
        run.create().expect("the run folder's logs/");
        let launcher = Launcher::new(bin_dir(), run).env("RUST_LOG", "info");
        Set {
            instance,
            dir,
            config,
            launcher,
            children: Vec::new(),
            registered: std::cell::Cell::new(0),
            _turn: turn,
        }
    }

    /// The instance as the messages crate's type.
    pub fn instance(&self) -> Instance {
        Instance::new(&self.instance).unwrap()
    }

    /// The run folder's layout.
    pub fn run_dir(&self) -> &RunDir {
        self.launcher.run_dir()
    }

    /// `--config` and `--instance` of this set.
    fn common_args(&self) -> Vec<String> {
        vec![
            "--config".to_owned(),
            self.config.display().to_string(),
            "--instance".to_owned(),
            self.instance.clone(),
        ]
    }

    /// Starts the plan's process `kind` (its binary, named as `dynreg up` names it, with its
    /// real-time priority) with `--config`, `--instance` and `args`.
    pub fn start_kind(&mut self, kind: ProcessKind, args: &[&str]) {
        self.start_kind_as(kind, kind.name(), args)
    }

    /// As [`Set::start_kind`], named `name` (a second process of one kind).
    pub fn start_kind_as(&mut self, kind: ProcessKind, name: &str, args: &[&str]) {
        let mut all = self.common_args();
        all.extend(args.iter().map(|a| (*a).to_owned()));
        self.launch_kind(kind, name, all);
    }

    /// Starts `kind` as `name` with exactly `args`.
    ///
    /// Every process is started as `dynreg up` starts its stages, with this test process
    /// as its supervisor (`DYNREG_SUPERVISOR_PID`): a test binary that is killed leaves no
    /// stage running. Linux signals the stage when the spawning *thread* ends, so a `Set`
    /// must start its processes from the thread that keeps it (the test's).
    fn launch_kind(&mut self, kind: ProcessKind, name: &str, args: Vec<String>) {
        bin(kind.binary());
        let mut launch = self.launcher.stage(kind, args);
        launch.name = name.to_owned();
        launch.log = self.log_path(name);
        self.launch(launch);
    }

    fn launch(&mut self, launch: Launch) {
        let child = launch
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", launch.name));
        self.children.push(child);
    }

    /// Starts `program` (a dynreg binary that is not a process of the plan, e.g. an
    /// emulator) as `name`, with `args` (and `--config`/`--instance` before them when
    /// `common`), tied to this test process as a stage is.
    pub fn start_with(&mut self, name: &str, program: &str, args: &[&str], common: bool) {
        bin(program);
        let mut all = if common {
            self.common_args()
        } else {
            Vec::new()
        };
        all.extend(args.iter().map(|a| (*a).to_owned()));
        let launch = self.launcher.tool(name, program, all);
        self.launch(launch);
    }

    /// Starts `dynreg-microscribe-emu` (as `microscribe-emu`) with `args` (its `--config`,
    /// `--profile`) and its pseudo-terminal's link at `<dir>/arm`, and waits until the link
    /// exists; returns the link, the port an acquisition opens.
    pub fn start_microscribe_emu(&mut self, args: &[&str]) -> PathBuf {
        let link = self.path("arm");
        let link_s = link.display().to_string();
        let mut all = args.to_vec();
        all.extend(["--link", link_s.as_str()]);
        self.start_with("microscribe-emu", "dynreg-microscribe-emu", &all, false);
        let until = Instant::now() + Duration::from_secs(10);
        while !link.exists() {
            assert!(
                Instant::now() < until,
                "the emulator made no pty link:\n{}",
                self.log("microscribe-emu")
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        link
    }

    /// Starts the simulated controller (as `sim-rc8`) on a free loopback port with
    /// `extra` arguments (`--no-program`, `--motion-log FILE`), and waits until it listens;
    /// returns its address.
    pub fn start_sim_rc8(&mut self, extra: &[&str]) -> String {
        let address = format!("127.0.0.1:{}", free_port());
        let mut args = vec![
            "--config".to_owned(),
            self.config.display().to_string(),
            "--listen".to_owned(),
            address.clone(),
        ];
        // The arm's truth on this set's `<instance>/truth` (recorded, for tracking figures).
        args.extend(["--instance".to_owned(), self.instance.clone()]);
        args.extend(extra.iter().map(|a| (*a).to_owned()));
        self.launch_kind(ProcessKind::SimRc8, ProcessKind::SimRc8.name(), args);
        assert!(
            wait_for_tcp(&address, Duration::from_secs(10)),
            "dynreg-sim-rc8 did not listen on {address}:\n{}",
            self.log("sim-rc8")
        );
        address
    }

    /// Starts the closed-loop set in the plan's start order: the recorder (into
    /// `recording.mcap`, returned), the simulated controller, the output in variable mode
    /// against it, the gate, registration and the acquisition with `acquisition` arguments
    /// (no viewers).
    pub fn start_closed_loop(&mut self, acquisition: &[&str]) -> PathBuf {
        let recording = self.run_dir().recording();
        let out = recording.display().to_string();
        let mut address = String::new();
        for kind in ProcessKind::START_ORDER {
            match kind {
                ProcessKind::Recorder => self.start_kind(kind, &["--out", &out]),
                ProcessKind::SimRc8 => address = self.start_sim_rc8(&[]),
                ProcessKind::Output => {
                    self.start_kind(kind, &["--mode", "variable", "--address", &address])
                }
                ProcessKind::Safety | ProcessKind::Registration => self.start_kind(kind, &[]),
                ProcessKind::Acquisition => self.start_kind(kind, acquisition),
                ProcessKind::Igtl | ProcessKind::Foxglove | ProcessKind::Operator => {}
            }
        }
        recording
    }

    /// Starts `dynreg up` for this set's configuration and instance in the run folder
    /// `run`, with `args` after them (e.g. `--output null -- --source sim`), its output in
    /// `up.log`. The caller owns the supervisor: it stops or kills it.
    pub fn spawn_up(&self, run: &Path, args: &[&str]) -> Child {
        bin(SUPERVISOR_BINARY);
        self.spawn_up_from(&bin_dir(), run, args)
    }

    /// As [`Set::spawn_up`], with the supervisor and the stages' binaries from `bins`
    /// (`--bin-dir`): a test swaps one stage's binary for a test-only one there.
    pub fn spawn_up_from(&self, bins: &Path, run: &Path, args: &[&str]) -> Child {
        let args: Vec<String> = args.iter().map(|a| (*a).to_owned()).collect();
        let mut launch = Launcher::new(bins.to_path_buf(), RunDir::new(run))
            .env("RUST_LOG", "info")
            .supervisor(&self.config, &self.instance, &args);
        // A new log each time.
        launch.log = self.path("up.log");
        let _ = fs::remove_file(&launch.log);
        launch.spawn().expect("dynreg up").into_child()
    }

    /// The pid of a running child.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.children
            .iter()
            .find(|c| c.name() == name)
            .map(Launched::pid)
    }

    /// Sends SIGTERM to `name` and waits for it; returns its exit code.
    pub fn stop(&mut self, name: &str) -> Option<i32> {
        let i = self.children.iter().position(|c| c.name() == name)?;
        match self.children.remove(i).stop(Duration::from_secs(10)) {
            Stopped::Exited(status) => status.code(),
            Stopped::Killed => panic!(
                "{name} did not stop within 10 s of SIGTERM:\n{}",
                self.log(name)
            ),
        }
    }

    /// Kills `name` with SIGKILL (a crash: nothing is cleaned up).
    pub fn kill(&mut self, name: &str) {
        if let Some(i) = self.children.iter().position(|c| c.name() == name) {
            let _ = self.children.remove(i).kill();
        }
    }

    /// True while `name` runs.
    pub fn running(&mut self, name: &str) -> bool {
        self.children
            .iter_mut()
            .find(|c| c.name() == name)
            .is_some_and(Launched::running)
    }

    /// The log of `name` (`logs/<name>.log` of the run folder).
    pub fn log_path(&self, name: &str) -> PathBuf {
        self.run_dir().log(name)
    }

    /// The log of `name` so far.
    pub fn log(&self, name: &str) -> String {
        fs::read_to_string(self.log_path(name)).unwrap_or_default()
    }

    /// The stall warnings every stage of the set logged so far (see `dynreg_runtime::wake`),
    /// each line prefixed with its stage.
    pub fn stalls(&self) -> String {
        let mut out = String::new();
        for child in &self.children {
            let name = child.name();
            for line in self.log(name).lines().filter(|l| l.contains("stall:")) {
                out.push_str(&format!("{name}: {line}\n"));
            }
        }
        out
    }

    /// Waits until a heartbeat of `stage` satisfies `done`, and returns it; fails the test
    /// with the stage's log at `timeout`. A stage sends its first heartbeat once every port
    /// it opens is open (its subscribers too), then one every 100 ms, counting the samples
    /// it handled: this is how a test waits for a stage to be ready or to have done work.
    pub fn wait_for_heartbeat(
        &self,
        stage: ProcessKind,
        timeout: Duration,
        done: impl Fn(&StageStatus) -> bool,
    ) -> StageStatus {
        let ports =
            Ports::new(self.instance(), &format!("test{}beat", std::process::id())).unwrap();
        let status = ports.subscriber::<StageStatus>(Topic::Status, 256).unwrap();
        let deadline = Instant::now() + timeout;
        let mut last = None;
        loop {
            let mut found = None;
            status
                .drain(|s| {
                    if s.stage == stage.code() {
                        last = Some(*s);
                        if found.is_none() && done(s) {
                            found = Some(*s);
                        }
                    }
                })
                .unwrap();
            if let Some(s) = found {
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "{stage}: no heartbeat as awaited within {timeout:?} (last heard: {last:?}):\n{}",
                self.log(&stage.to_string())
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits until `stage` has handled `n` samples more than its next heartbeat counts (the
    /// run lasts that long, whatever the host's speed), and returns the heartbeat that
    /// showed it.
    pub fn wait_for_samples(&self, stage: ProcessKind, n: u64, timeout: Duration) -> StageStatus {
        let from = self.wait_for_heartbeat(stage, timeout, |_| true).samples;
        self.wait_for_heartbeat(stage, timeout, |s| s.samples >= from + n)
    }

    /// Waits for the first heartbeat of each of `stages` (see [`Set::wait_for_heartbeat`]):
    /// their ports are open, so nothing published from now on misses their subscribers.
    pub fn wait_until_up(&self, stages: &[ProcessKind], timeout: Duration) {
        for &stage in stages {
            self.wait_for_heartbeat(stage, timeout, |_| true);
        }
    }

    /// A path inside the run folder.
    pub fn path(&self, file: &str) -> PathBuf {
        self.dir.path().join(file)
    }

    /// Sends an operator request, retrying until the stage answers (it may still be
    /// starting) or `timeout` passes.
    pub fn control(
        &self,
        service: ControlService,
        op: ControlOp,
        arg: u32,
        timeout: Duration,
    ) -> ControlReply {
        self.control_naming(service, op, arg, 0, timeout)
    }

    /// As [`Set::control`], with `ControlRequest::registration_id` (for `arm`: the
    /// registration meant; 0 = the newest target's).
    pub fn control_naming(
        &self,
        service: ControlService,
        op: ControlOp,
        arg: u32,
        registration_id: u64,
        timeout: Duration,
    ) -> ControlReply {
        self.control_every(
            service,
            op,
            arg,
            registration_id,
            timeout,
            Duration::from_millis(100),
        )
    }

    /// As [`Set::control_naming`], retrying every `every`.
    fn control_every(
        &self,
        service: ControlService,
        op: ControlOp,
        arg: u32,
        registration_id: u64,
        timeout: Duration,
        every: Duration,
    ) -> ControlReply {
        let ports = Ports::new(self.instance(), &format!("test{}", std::process::id())).unwrap();
        let client = ports.control_client(service).unwrap();
        let deadline = Instant::now() + timeout;
        let request = ControlRequest {
            arg,
            registration_id,
            ..ControlRequest::from_this_process(op, 1)
        };
        loop {
            let result = client.request(request, Duration::from_secs(2));
            match result {
                Ok(reply) if reply.accepted != 0 => return reply,
                _ if Instant::now() < deadline => std::thread::sleep(every),
                Ok(reply) => return reply,
                Err(e) => panic!("{op} on {service:?}: {e}"),
            }
        }
    }

    /// Sends `op` as [`Set::control`] does and fails the test when it is refused, with the
    /// reply and the logs of the stages named in `logs`.
    pub fn require(
        &self,
        service: ControlService,
        op: ControlOp,
        timeout: Duration,
        logs: &[&str],
    ) -> ControlReply {
        self.require_naming(service, op, 0, timeout, logs)
    }

    /// As [`Set::require`], naming `registration_id` in the request.
    pub fn require_naming(
        &self,
        service: ControlService,
        op: ControlOp,
        registration_id: u64,
        timeout: Duration,
        logs: &[&str],
    ) -> ControlReply {
        let reply = self.control_naming(service, op, 0, registration_id, timeout);
        if reply.accepted == 0 {
            let mut text = String::new();
            for name in logs {
                text.push_str(&format!("--- {name} log:\n{}", self.log(name)));
            }
            panic!("{op} refused: {}\n{text}", reply.message);
        }
        reply
    }

    /// Captures the registration (retrying while the stages start) and remembers its id
    /// for [`Set::arm`].
    ///
    /// `register` is refused until the jaw has been still for `[registration.capture]
    /// still_ms`: on a moving profile (the sinusoid) that is near its turning points, a
    /// window of a few hundred ms every few seconds, so this asks every 20 ms for up to 30 s.
    pub fn register(&self) -> ControlReply {
        let reply = self.control_every(
            ControlService::Registration,
            ControlOp::Register,
            0,
            0,
            Duration::from_secs(30),
            Duration::from_millis(20),
        );
        if reply.accepted == 0 {
            let mut text = String::new();
            for name in ["registration", "acquisition", "denso-output"] {
                text.push_str(&format!("--- {name} log:\n{}", self.log(name)));
            }
            panic!("register refused: {}\n{text}", reply.message);
        }
        self.registered.set(reply.registration_id);
        reply
    }

    /// The registration registration uses now (a query; 0 = none).
    pub fn registration_in_use(&self) -> u64 {
        self.require(
            ControlService::Registration,
            ControlOp::Query,
            Duration::from_secs(10),
            &["registration"],
        )
        .registration_id
    }

    /// Arms the gate with the registration the last [`Set::register`] captured (as an
    /// operator arms the id `dynreg register` printed), or, when this set never registered
    /// (a reloaded registration), the one registration reports in use. Fails the test when
    /// refused; retries while the gate starts.
    pub fn arm(&self) -> ControlReply {
        let id = match self.registered.get() {
            0 => self.registration_in_use(),
            id => id,
        };
        assert_ne!(id, 0, "arm: nothing is registered");
        self.require_naming(
            ControlService::Gate,
            ControlOp::Arm,
            id,
            Duration::from_secs(10),
            &["safety"],
        )
    }

    /// One `arm` naming `registration_id`, refused or not (one attempt; fails the test when
    /// no gate answers): for tests of the refusal.
    pub fn arm_naming(&self, registration_id: u64) -> ControlReply {
        self.control_naming(
            ControlService::Gate,
            ControlOp::Arm,
            0,
            registration_id,
            Duration::ZERO,
        )
    }

    /// Stops every child in the plan's stop order (acquisition first, recorder last), then
    /// any other.
    pub fn stop_all(&mut self) {
        for kind in ProcessKind::stop_order() {
            self.stop(kind.name());
        }
        let rest: Vec<String> = self.children.iter().map(|c| c.name().to_owned()).collect();
        for name in rest {
            self.stop(&name);
        }
    }
}

impl Drop for Set {
    fn drop(&mut self) {
        for child in self.children.drain(..) {
            let _ = child.kill();
        }
    }
}

/// The processes a supervised run folder names: the supervisor (`None`) and each stage
/// of `pids/`, with their pids (read once: after a kill the files are what is left).
pub fn run_processes(run: &Path) -> Vec<(Option<ProcessKind>, u32)> {
    let dir = RunDir::new(run);
    let mut out = Vec::new();
    if let Some(sup) = dir.supervisor().expect("supervisor.pid") {
        out.push((None, sup.pid));
    }
    for p in dir.stages().expect("pids/") {
        out.push((ProcessKind::from_name(&p.name), p.pid));
    }
    out
}

/// Waits until none of `processes` (as [`run_processes`] gives them) runs any more (gone,
/// or a zombie nobody reaps: an orphan's parent here may not reap it); how long that took,
/// or the ones still running at `timeout`.
pub fn wait_until_exited(
    processes: &[(Option<ProcessKind>, u32)],
    timeout: Duration,
) -> Result<Duration, Vec<(Option<ProcessKind>, u32)>> {
    let start = Instant::now();
    loop {
        let running: Vec<(Option<ProcessKind>, u32)> = processes
            .iter()
            .filter(|(kind, pid)| {
                let binary = kind.map_or(dynreg_supervision::process::SUPERVISOR_BINARY, |k| {
                    k.binary()
                });
                dynreg_supervision::process::state(*pid, binary).alive()
            })
            .copied()
            .collect();
        if running.is_empty() {
            return Ok(start.elapsed());
        }
        if start.elapsed() >= timeout {
            return Err(running);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// A TCP port on 127.0.0.1 that was free a moment ago (for a simulated controller).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Waits until something accepts TCP connections at `address`.
pub fn wait_for_tcp(address: &str, timeout: Duration) -> bool {
    dynreg_supervision::wait_listening(address, timeout)
}

/// CPU-bound processes beside a test, as a busy cell PC has (`sh -c 'while :; do :; done'`,
/// normally scheduled), killed when dropped.
pub struct CpuLoad(Vec<Child>);

impl CpuLoad {
    /// Starts `n` CPU-bound loops.
    pub fn start(n: usize) -> CpuLoad {
        CpuLoad(
            (0..n)
                .map(|_| {
                    Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .spawn()
                        .expect("a CPU-bound loop")
                })
                .collect(),
        )
    }
}

impl Drop for CpuLoad {
    fn drop(&mut self) {
        for child in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// A witness of the host's punctuality: a thread of the test process on each CPU, pinned
/// there, that sleeps to 1 ms absolute deadlines and records how late it woke
/// (`dynreg_analysis::witness`). A timing bound on a stage is about dynreg only when the host
/// ran things on time; the witnesses say when it did not, on any CPU, from the same
/// monotonic clock the recordings use.
pub struct HostWitness(dynreg_analysis::witness::HostWitness);

impl HostWitness {
    /// Starts the witnesses.
    pub fn start() -> HostWitness {
        HostWitness(dynreg_analysis::witness::HostWitness::start(
            dynreg_analysis::witness::WitnessOptions::NORMAL,
        ))
    }

    /// Stops the witnesses and returns the largest lateness (ns) of a wake-up one was due to
    /// make within `[from_ns, to_ns]`, or of a sleep that spanned into it.
    pub fn max_late_ns_within(self, from_ns: u64, to_ns: u64) -> u64 {
        self.0.stop().max_late_ns_within(from_ns, to_ns)
    }
}

/// `python3` with the test's Python packages importable (`target/pydeps`, where
/// scripts/test.sh installs `mcap` and `iceoryx2`); `DYNREG_PYTHON` and `DYNREG_PYDEPS`
/// override the interpreter and the folder. A test that uses it fails, naming
/// scripts/test.sh, when a package is missing: it never skips.
pub fn python() -> Command {
    let exe = std::env::var("DYNREG_PYTHON").unwrap_or_else(|_| "python3".into());
    let pydeps = std::env::var("DYNREG_PYDEPS")
        .map(PathBuf::from)
        .unwrap_or_else(|_| repo().join("target/pydeps"));
    let mut command = Command::new(exe);
    command.env("PYTHONPATH", pydeps);
    command
}

/// Points `config`'s `[output] address` (the shipped `127.0.0.1:5007`) at `address`: the
/// controller a test started on a free port. Before the stages start: the commissioning
/// record's hash covers the address.
pub fn point_config_at(config: &Path, address: &str) {
    let text = std::fs::read_to_string(config).unwrap();
    let from = "address = \"127.0.0.1:5007\"";
    assert!(text.contains(from), "the shipped controller address moved");
    std::fs::write(
        config,
        text.replace(from, &format!("address = \"{address}\"")),
    )
    .unwrap();
}

/// Runs `dynreg args...`; its exit code and everything it printed.
pub fn dynreg_cli(args: &[&str]) -> (i32, String) {
    let out = Command::new(bin("dynreg"))
        .args(args)
        .output()
        .expect("run dynreg");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code().unwrap_or(-1), text)
}

/// `dynreg commission robot --config CONFIG`: its exit code and output.
pub fn commission_robot(config: &Path) -> (i32, String) {
    let c = config.display().to_string();
    dynreg_cli(&["commission", "robot", "--config", &c])
}
