//! Starting and stopping the processes of a set: `dynreg up`, the system-test harness, the
//! fault suite and the benchmark all start theirs here, so a process runs the same way
//! whoever starts it.
//!
//! A [`Launcher`] knows the binaries' folder and the run folder; [`Launcher::planned`] and
//! [`Launcher::stage`] describe a stage of the plan (its binary, its name, its log
//! `logs/<name>.log`, its pid file, its real-time priority), [`Launcher::tool`] any other
//! program. [`Launch::spawn`] starts it with stdin closed and stdout and stderr appended to
//! its log; [`Launched::stop`] stops it with grace (SIGTERM, wait, SIGKILL).
//!
//! A launched process does not outlive its launcher ([`ParentDeath`]): a stage is started
//! with `DYNREG_SUPERVISOR_PID` (see `dynreg_runtime::parent`) and gets SIGTERM when the
//! launcher dies, however it dies. Linux sends that signal when the *thread* that forked
//! ends: launch from a thread that lives as long as the set (the main thread).

use std::fs;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use dynreg_messages::ProcessKind;
use dynreg_runtime::parent::SUPERVISOR_PID_ENV;

use crate::plan::PlannedStage;
use crate::process::SUPERVISOR_BINARY;
use crate::run_dir::RunDir;

/// The environment variable that carries a stage's `SCHED_FIFO` priority
/// ([`ProcessKind::realtime_priority`]), as `dynreg_runtime::realtime` reads it.
pub use dynreg_runtime::realtime::RT_PRIORITY_ENV;

/// How often a stop looks whether the process has exited.
const STOP_POLL: Duration = Duration::from_millis(10);
/// How often a wait for a listening address tries to connect.
const CONNECT_POLL: Duration = Duration::from_millis(20);

/// How a launched process learns that its launcher died.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParentDeath {
    /// `DYNREG_SUPERVISOR_PID` names the launcher: the stage ties itself to it after its
    /// start (`dynreg_runtime::parent`), which a binary with file capabilities keeps (the
    /// kernel clears a death signal set before such an exec).
    Tie,
    /// SIGTERM on the launcher's death, asked for in the child before the exec: for a program
    /// that does not read the variable (`dynreg up` itself, the MicroScribe emulator).
    Signal,
    /// Nothing: the caller stops it (a supervisor a test kills on purpose).
    Outlive,
}

/// Why a process could not be started.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A binary is not in the binaries' folder.
    #[error("{0} not found (build first: cargo build --release)")]
    Missing(PathBuf),
    /// Its log cannot be opened.
    #[error("cannot open {path}: {source}")]
    Log {
        /// The log.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The exec failed.
    #[error("cannot start {program}: {source}")]
    Spawn {
        /// The program.
        program: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Its pid file cannot be written (the process was stopped again).
    #[error("cannot write {path}: {source}")]
    PidFile {
        /// The pid file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// One process to start: what [`Launch::spawn`] runs.
#[derive(Debug, Clone)]
pub struct Launch {
    /// Its name (a stage's [`ProcessKind::name`]) in events and errors.
    pub name: String,
    /// The executable.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<String>,
    /// Where its stdout and stderr are appended.
    pub log: PathBuf,
    /// Written with its pid once it runs, removed when it stops (`None`: no file).
    pub pid_file: Option<PathBuf>,
    /// Its `SCHED_FIFO` priority, passed as [`RT_PRIORITY_ENV`].
    pub realtime_priority: Option<i32>,
    /// How it learns of the launcher's death.
    pub parent_death: ParentDeath,
    /// Variables set in its environment.
    pub env: Vec<(String, String)>,
    /// Start it in a process group of its own, so a terminal's Ctrl-C reaches only the
    /// launcher, which then stops the set in order.
    pub own_process_group: bool,
}

impl Launch {
    /// The program and its arguments, as one line (for an event log).
    pub fn command_line(&self) -> String {
        format!("{} {}", self.program.display(), self.args.join(" "))
    }

    /// Starts the process.
    pub fn spawn(&self) -> Result<Launched, LaunchError> {
        let log = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .map_err(|source| LaunchError::Log {
                path: self.log.clone(),
                source,
            })?;
        let log_err = log.try_clone().map_err(|source| LaunchError::Log {
            path: self.log.clone(),
            source,
        })?;
        let mut command = Command::new(&self.program);
        command
            .args(&self.args)
            .envs(self.env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(log_err);
        if self.own_process_group {
            command.process_group(0);
        }
        if let Some(priority) = self.realtime_priority {
            command.env(RT_PRIORITY_ENV, priority.to_string());
        }
        match self.parent_death {
            ParentDeath::Tie => {
                command.env(SUPERVISOR_PID_ENV, std::process::id().to_string());
            }
            ParentDeath::Signal => {
                // SAFETY: prctl is async-signal-safe and touches nothing of the parent.
                unsafe {
                    command.pre_exec(|| {
                        if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                            return Err(std::io::Error::last_os_error());
                        }
                        Ok(())
                    });
                }
            }
            ParentDeath::Outlive => {}
        }
        let child = command.spawn().map_err(|source| LaunchError::Spawn {
            program: self.program.clone(),
            source,
        })?;
        let launched = Launched {
            name: self.name.clone(),
            child,
            pid_file: self.pid_file.clone(),
            started: Instant::now(),
        };
        if let Some(path) = &self.pid_file
            && let Err(source) = fs::write(path, format!("{}\n", launched.pid()))
        {
            launched.stop(Duration::from_secs(3));
            return Err(LaunchError::PidFile {
                path: path.clone(),
                source,
            });
        }
        Ok(launched)
    }
}

/// How a stop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stopped {
    /// It exited within the grace (on the SIGTERM, or before).
    Exited(ExitStatus),
    /// It did not: killed (SIGKILL) and reaped.
    Killed,
}

/// A started process. Dropping it leaves the process running: stop it, or rely on its
/// [`ParentDeath`].
#[derive(Debug)]
pub struct Launched {
    name: String,
    child: Child,
    pid_file: Option<PathBuf>,
    started: Instant,
}

impl Launched {
    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Its pid.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// How long since it started.
    pub fn ran(&self) -> Duration {
        self.started.elapsed()
    }

    /// Its exit status once it has exited (reaped; its pid file removed), `None` while it
    /// runs.
    pub fn try_wait(&mut self) -> std::io::Result<Option<ExitStatus>> {
        let status = self.child.try_wait()?;
        if status.is_some() {
            self.remove_pid_file();
        }
        Ok(status)
    }

    /// True while it runs.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Sends `signal` to it.
    pub fn signal(&self, signal: libc::c_int) {
        // SAFETY: kill(2) on our own child's pid, not yet reaped (so not reused).
        unsafe { libc::kill(self.pid() as libc::pid_t, signal) };
    }

    /// Kills it (SIGKILL: a crash, nothing is cleaned up) and reaps it.
    pub fn kill(mut self) -> std::io::Result<ExitStatus> {
        let _ = self.child.kill();
        let status = self.child.wait();
        self.remove_pid_file();
        status
    }

    /// Stops it with grace: SIGTERM, up to `grace` for it to exit, then SIGKILL.
    pub fn stop(mut self, grace: Duration) -> Stopped {
        self.signal(libc::SIGTERM);
        let deadline = Instant::now() + grace;
        let status = loop {
            match self.child.try_wait() {
                Ok(Some(status)) => break Some(status),
                Ok(None) if Instant::now() < deadline => std::thread::sleep(STOP_POLL),
                _ => break None,
            }
        };
        let stopped = match status {
            Some(status) => Stopped::Exited(status),
            None => {
                let _ = self.child.kill();
                let _ = self.child.wait();
                Stopped::Killed
            }
        };
        self.remove_pid_file();
        stopped
    }

    /// The child itself, for a caller that owns it from now on (its pid file stays).
    pub fn into_child(self) -> Child {
        self.child
    }

    fn remove_pid_file(&self) {
        if let Some(path) = &self.pid_file {
            let _ = fs::remove_file(path);
        }
    }
}

/// Makes the [`Launch`]es of one set: the binaries' folder, the run folder, and what every
/// process of the set shares.
#[derive(Debug, Clone)]
pub struct Launcher {
    bin_dir: PathBuf,
    run: RunDir,
    env: Vec<(String, String)>,
    own_process_groups: bool,
    pid_files: bool,
}

impl Launcher {
    /// A launcher of the binaries in `bin_dir` into the run folder `run`: logs in
    /// `logs/<name>.log`, no pid files, the launcher's process group.
    pub fn new(bin_dir: impl Into<PathBuf>, run: RunDir) -> Launcher {
        Launcher {
            bin_dir: bin_dir.into(),
            run,
            env: Vec::new(),
            own_process_groups: false,
            pid_files: false,
        }
    }

    /// Every process gets `key=value` in its environment.
    pub fn env(mut self, key: &str, value: &str) -> Launcher {
        self.env.push((key.to_owned(), value.to_owned()));
        self
    }

    /// Every stage in a process group of its own (see [`Launch::own_process_group`]).
    pub fn own_process_groups(mut self) -> Launcher {
        self.own_process_groups = true;
        self
    }

    /// Every stage writes `pids/<name>.pid` (what `dynreg down` and `dynreg status` read).
    pub fn pid_files(mut self) -> Launcher {
        self.pid_files = true;
        self
    }

    /// The binaries' folder.
    pub fn bin_dir(&self) -> &Path {
        &self.bin_dir
    }

    /// The run folder.
    pub fn run_dir(&self) -> &RunDir {
        &self.run
    }

    /// The executable `binary` in the binaries' folder.
    pub fn program(&self, binary: &str) -> PathBuf {
        self.bin_dir.join(binary)
    }

    /// Fails naming the first of `kinds` whose binary is missing.
    pub fn check(&self, kinds: impl IntoIterator<Item = ProcessKind>) -> Result<(), LaunchError> {
        for kind in kinds {
            let program = self.program(kind.binary());
            if !program.exists() {
                return Err(LaunchError::Missing(program));
            }
        }
        Ok(())
    }

    /// The stage `kind` with exactly `args`: the plan's binary, name, log, pid file and
    /// real-time priority.
    pub fn stage(&self, kind: ProcessKind, args: Vec<String>) -> Launch {
        Launch {
            pid_file: self.pid_files.then(|| self.run.pid_file(kind)),
            realtime_priority: kind.realtime_priority(),
            own_process_group: self.own_process_groups,
            ..self.tool(kind.name(), kind.binary(), args)
        }
    }

    /// The planned stage with its arguments and `extra` after them (the acquisition's
    /// source arguments).
    pub fn planned(&self, stage: &PlannedStage, extra: &[String]) -> Launch {
        let mut args = stage.args.clone();
        args.extend_from_slice(extra);
        self.stage(stage.kind, args)
    }

    /// `dynreg up` for this launcher's run folder and binaries, with `config`, `instance`
    /// and `extra` (`--output M -- ACQUISITION ARGS`) after them; its log is the run
    /// folder's `supervisor.log` and it outlives the launcher (it does not read
    /// `DYNREG_SUPERVISOR_PID`: a caller that wants it stopped on its death asks for
    /// [`ParentDeath::Signal`]).
    pub fn supervisor(&self, config: &Path, instance: &str, extra: &[String]) -> Launch {
        let mut args = vec![
            "up".to_owned(),
            "--config".to_owned(),
            config.display().to_string(),
            "--instance".to_owned(),
            instance.to_owned(),
            "--run".to_owned(),
            self.run.path().display().to_string(),
            "--bin-dir".to_owned(),
            self.bin_dir.display().to_string(),
        ];
        args.extend_from_slice(extra);
        Launch {
            log: self.run.supervisor_log(),
            parent_death: ParentDeath::Outlive,
            ..self.tool("supervisor", SUPERVISOR_BINARY, args)
        }
    }

    /// A program that is not a stage (an emulator, `dynreg up`), as `name`: its log is
    /// `logs/<name>.log`, it has no pid file and no real-time priority.
    pub fn tool(&self, name: &str, binary: &str, args: Vec<String>) -> Launch {
        Launch {
            name: name.to_owned(),
            program: self.program(binary),
            args,
            log: self.run.log(name),
            pid_file: None,
            realtime_priority: None,
            parent_death: ParentDeath::Tie,
            env: self.env.clone(),
            own_process_group: false,
        }
    }
}

/// Waits until something accepts TCP connections at `address` (a stage the plan says
/// listens, before the next one connects to it); false at `timeout`.
pub fn wait_listening(address: &str, timeout: Duration) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if std::net::TcpStream::connect(address).is_ok() {
            return true;
        }
        std::thread::sleep(CONNECT_POLL);
    }
    false
}

#[cfg(test)]
mod tests {
    use std::os::unix::process::ExitStatusExt;

    use super::*;

    fn temp(tag: &str) -> RunDir {
        let dir = std::env::temp_dir().join(format!("dynreg-launch-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let run = RunDir::new(dir);
        run.create().unwrap();
        run
    }

    fn shell(launcher: &Launcher, name: &str, script: &str) -> Launch {
        launcher.tool(name, "sh", vec!["-c".into(), script.into()])
    }

    #[test]
    fn a_stage_gets_the_plans_binary_name_log_pid_file_and_priority() {
        let run = RunDir::new("/runs/r1");
        let launcher = Launcher::new("/bins", run)
            .env("RUST_LOG", "info")
            .pid_files()
            .own_process_groups();
        let safety = launcher.stage(ProcessKind::Safety, vec!["--x".into()]);
        assert_eq!(safety.name, "safety");
        assert_eq!(safety.program, Path::new("/bins/dynreg-safety"));
        assert_eq!(safety.log, Path::new("/runs/r1/logs/safety.log"));
        assert_eq!(
            safety.pid_file.as_deref(),
            Some(Path::new("/runs/r1/pids/safety.pid"))
        );
        assert_eq!(safety.realtime_priority, Some(30));
        assert_eq!(safety.parent_death, ParentDeath::Tie);
        assert!(safety.own_process_group);
        assert_eq!(safety.env, [("RUST_LOG".to_owned(), "info".to_owned())]);
        let recorder = launcher.stage(ProcessKind::Recorder, Vec::new());
        assert_eq!(recorder.realtime_priority, None);
        let planned = PlannedStage {
            kind: ProcessKind::Acquisition,
            args: vec!["--config".into(), "c".into()],
            listens_on: None,
        };
        let acq = launcher.planned(&planned, &["--source".into(), "sim".into()]);
        assert_eq!(acq.args, ["--config", "c", "--source", "sim"]);
        let up = launcher.supervisor(
            Path::new("/c.toml"),
            "i1",
            &["--output".into(), "null".into()],
        );
        assert_eq!(up.program, Path::new("/bins/dynreg"));
        assert_eq!(
            up.args,
            [
                "up",
                "--config",
                "/c.toml",
                "--instance",
                "i1",
                "--run",
                "/runs/r1",
                "--bin-dir",
                "/bins",
                "--output",
                "null"
            ]
        );
        assert_eq!(up.log, Path::new("/runs/r1/supervisor.log"));
        assert_eq!(up.parent_death, ParentDeath::Outlive);
        assert_eq!(up.pid_file, None);
        let emu = launcher.tool("microscribe-emu", "dynreg-microscribe-emu", Vec::new());
        assert_eq!(emu.pid_file, None);
        assert!(!emu.own_process_group);
        assert!(matches!(
            Launcher::new("/nowhere", RunDir::new("/r")).check([ProcessKind::Safety]),
            Err(LaunchError::Missing(p)) if p == Path::new("/nowhere/dynreg-safety")
        ));
    }

    #[test]
    fn a_launched_process_logs_has_its_environment_and_pid_file_and_stops_on_sigterm() {
        let run = temp("env");
        let launcher = Launcher::new("/bin", run.clone()).env("DYNREG_TEST_VAR", "seen");
        let mut launch = shell(
            &launcher,
            "safety",
            "echo \"$DYNREG_TEST_VAR $DYNREG_RT_PRIORITY $DYNREG_SUPERVISOR_PID\"; \
             trap 'exit 7' TERM; while :; do sleep 0.01; done",
        );
        launch.realtime_priority = Some(30);
        launch.pid_file = Some(run.pid_file(ProcessKind::Safety));
        let mut launched = launch.spawn().unwrap();
        let pid_file = run.pid_file(ProcessKind::Safety);
        assert_eq!(
            fs::read_to_string(&pid_file).unwrap(),
            format!("{}\n", launched.pid())
        );
        let log = run.log("safety");
        let deadline = Instant::now() + Duration::from_secs(10);
        while fs::read_to_string(&log).unwrap_or_default().is_empty() {
            assert!(Instant::now() < deadline, "no output in {}", log.display());
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(
            fs::read_to_string(&log).unwrap().trim(),
            format!("seen 30 {}", std::process::id())
        );
        assert!(launched.running());
        match launched.stop(Duration::from_secs(10)) {
            Stopped::Exited(status) => assert_eq!(status.code(), Some(7)),
            Stopped::Killed => panic!("the shell ignored SIGTERM"),
        }
        assert!(!pid_file.exists(), "the pid file goes with the process");
        fs::remove_dir_all(run.path()).unwrap();
    }

    #[test]
    fn a_process_that_ignores_sigterm_is_killed_after_the_grace() {
        let run = temp("grace");
        let launcher = Launcher::new("/bin", run.clone());
        // The shell says it ignores SIGTERM only once the trap is set.
        let launched = shell(
            &launcher,
            "stubborn",
            "trap '' TERM; echo ready; while :; do sleep 0.01; done",
        )
        .spawn()
        .unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while !fs::read_to_string(run.log("stubborn"))
            .unwrap_or_default()
            .contains("ready")
        {
            assert!(Instant::now() < deadline, "the shell never started");
            std::thread::sleep(Duration::from_millis(5));
        }
        let t = Instant::now();
        assert_eq!(launched.stop(Duration::from_millis(200)), Stopped::Killed);
        assert!(t.elapsed() >= Duration::from_millis(200));
        fs::remove_dir_all(run.path()).unwrap();
    }

    #[test]
    fn a_kill_reaps_and_an_exit_is_seen_and_a_missing_program_is_a_spawn_error() {
        let run = temp("kill");
        let launcher = Launcher::new("/bin", run.clone());
        let launched = shell(&launcher, "sleeper", "sleep 30").spawn().unwrap();
        let status = launched.kill().unwrap();
        assert_eq!(status.signal(), Some(libc::SIGKILL));
        let mut quick = shell(&launcher, "quick", "exit 3").spawn().unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let status = loop {
            if let Some(s) = quick.try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline);
            std::thread::sleep(Duration::from_millis(5));
        };
        assert_eq!(status.code(), Some(3));
        let missing = launcher.stage(ProcessKind::Igtl, Vec::new());
        assert!(matches!(missing.spawn(), Err(LaunchError::Spawn { .. })));
        let mut no_log = launcher.tool("x", "sh", Vec::new());
        no_log.log = run.path().join("no/such/folder/x.log");
        assert!(matches!(no_log.spawn(), Err(LaunchError::Log { .. })));
        fs::remove_dir_all(run.path()).unwrap();
    }

    #[test]
    fn a_listening_address_is_waited_for_and_a_closed_one_times_out() {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let address = listener.local_addr().unwrap().to_string();
        assert!(wait_listening(&address, Duration::from_secs(5)));
        drop(listener);
        let t = Instant::now();
        assert!(!wait_listening(&address, Duration::from_millis(100)));
        assert!(t.elapsed() >= Duration::from_millis(100));
    }
}
