//! The run folder's layout: every file of one run, named once. `dynreg up` writes it,
//! `dynreg down` and `dynreg status` read it, the harness, the fault suite, the benchmark and
//! (through `dynreg up --dry-run --json`) the scripts find their files in it.
//!
//! ```text
//! runs/<date>-<time>-<instance>/
//!   supervisor.pid        the `dynreg up` process (removed when it stops cleanly)
//!   supervisor.log        its output, when a script or a tool starts it in the background
//!   instance              the instance name
//!   config.toml           the configuration the run was started with (a copy)
//!   acquisition.args      the acquisition's arguments, one per line; rewriting it swaps the source
//!   events.log            starts, exits (with code and meaning), hangs, restarts, the stop
//!   logs/<name>.log       each process's stdout and stderr
//!   pids/<name>.pid       each running stage's pid
//!   recording.mcap        the recording (then recording-001.mcap, ... after a recorder restart)
//!   registration.json     the registration store (reloaded by a restarted registration)
//!   sim-rc8-motion.jsonl  the simulated controller's record of what reached it
//! runs/current -> the newest run folder
//! ```

use std::fs;
use std::path::{Path, PathBuf};

use dynreg_messages::ProcessKind;

use crate::process::{RunProcess, SUPERVISOR_BINARY, read_process};

/// The link in the runs folder to the newest run folder.
pub const CURRENT: &str = "current";

/// A run folder.
#[derive(Debug, Clone)]
pub struct RunDir {
    dir: PathBuf,
}

impl RunDir {
    /// `supervisor.pid`.
    pub const SUPERVISOR_PID: &'static str = "supervisor.pid";
    /// `supervisor.log`.
    pub const SUPERVISOR_LOG: &'static str = "supervisor.log";
    /// `instance`.
    pub const INSTANCE: &'static str = "instance";
    /// `config.toml`.
    pub const CONFIG: &'static str = "config.toml";
    /// `acquisition.args`.
    pub const ACQUISITION_ARGS: &'static str = "acquisition.args";
    /// `events.log`.
    pub const EVENTS: &'static str = "events.log";
    /// `logs/`.
    pub const LOGS: &'static str = "logs";
    /// `pids/`.
    pub const PIDS: &'static str = "pids";
    /// `recording.mcap`.
    pub const RECORDING: &'static str = "recording.mcap";
    /// `registration.json`.
    pub const REGISTRATION_STORE: &'static str = "registration.json";
    /// `sim-rc8-motion.jsonl`.
    pub const MOTION_LOG: &'static str = "sim-rc8-motion.jsonl";

    /// The run folder `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The name of a new run folder: `<stamp>-<instance>` (the stamp is the UTC
    /// `YYYYMMDD-HHMMSS` of the start).
    pub fn folder_name(stamp: &str, instance: &str) -> String {
        format!("{stamp}-{instance}")
    }

    /// Creates the folder with its `logs/` and `pids/`.
    pub fn create(&self) -> std::io::Result<()> {
        fs::create_dir_all(self.logs_dir())?;
        fs::create_dir_all(self.dir.join(Self::PIDS))
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// `supervisor.pid`.
    pub fn supervisor_pid_file(&self) -> PathBuf {
        self.dir.join(Self::SUPERVISOR_PID)
    }

    /// `supervisor.log`.
    pub fn supervisor_log(&self) -> PathBuf {
        self.dir.join(Self::SUPERVISOR_LOG)
    }

    /// `instance`.
    pub fn instance_file(&self) -> PathBuf {
        self.dir.join(Self::INSTANCE)
    }

    /// `config.toml`.
    pub fn config_copy(&self) -> PathBuf {
        self.dir.join(Self::CONFIG)
    }

    /// `acquisition.args`.
    pub fn acquisition_args(&self) -> PathBuf {
        self.dir.join(Self::ACQUISITION_ARGS)
    }

    /// `events.log`.
    pub fn events_log(&self) -> PathBuf {
        self.dir.join(Self::EVENTS)
    }

    /// `logs/`.
    pub fn logs_dir(&self) -> PathBuf {
        self.dir.join(Self::LOGS)
    }

    /// `logs/<name>.log`: a process's stdout and stderr.
    pub fn log(&self, name: &str) -> PathBuf {
        self.logs_dir().join(format!("{name}.log"))
    }

    /// `pids/<stage>.pid`.
    pub fn pid_file(&self, kind: ProcessKind) -> PathBuf {
        self.dir
            .join(Self::PIDS)
            .join(format!("{}.pid", kind.name()))
    }

    /// `recording.mcap`: the first segment of the recording.
    pub fn recording(&self) -> PathBuf {
        self.dir.join(Self::RECORDING)
    }

    /// `registration.json`: the registration store.
    pub fn registration_store(&self) -> PathBuf {
        self.dir.join(Self::REGISTRATION_STORE)
    }

    /// `sim-rc8-motion.jsonl`: the simulated controller's motion log.
    pub fn motion_log(&self) -> PathBuf {
        self.dir.join(Self::MOTION_LOG)
    }

    /// The supervisor as `supervisor.pid` names it, if the file is there.
    pub fn supervisor(&self) -> Result<Option<RunProcess>, String> {
        read_process("supervisor", SUPERVISOR_BINARY, &self.supervisor_pid_file())
    }

    /// The stages the `pids/` files name, in stop order.
    pub fn stages(&self) -> Result<Vec<RunProcess>, String> {
        let mut out = Vec::new();
        for kind in ProcessKind::stop_order() {
            if let Some(p) = read_process(kind.name(), kind.binary(), &self.pid_file(kind))? {
                out.push(p);
            }
        }
        Ok(out)
    }

    /// Writes the acquisition's arguments, one per line, by a rename (the supervisor never
    /// reads half a file).
    pub fn write_acquisition_args(&self, args: &[String]) -> std::io::Result<()> {
        let path = self.acquisition_args();
        let tmp = path.with_extension("args.tmp");
        let mut text = String::new();
        for a in args {
            text.push_str(a);
            text.push('\n');
        }
        fs::write(&tmp, text)?;
        fs::rename(&tmp, path)
    }

    /// The acquisition's arguments (blank lines skipped).
    pub fn read_acquisition_args(&self) -> Result<Vec<String>, String> {
        let path = self.acquisition_args();
        let text = fs::read_to_string(&path)
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
        Ok(text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(str::to_owned)
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ProcessState;

    fn temp(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("dynreg-run-{tag}-{}", std::process::id()))
    }

    #[test]
    fn the_layout_names_every_file_of_a_run() {
        let run = RunDir::new("/runs/r1");
        assert_eq!(run.log("safety"), Path::new("/runs/r1/logs/safety.log"));
        assert_eq!(
            run.pid_file(ProcessKind::Output),
            Path::new("/runs/r1/pids/denso-output.pid")
        );
        assert_eq!(run.events_log(), Path::new("/runs/r1/events.log"));
        assert_eq!(run.recording(), Path::new("/runs/r1/recording.mcap"));
        assert_eq!(
            run.registration_store(),
            Path::new("/runs/r1/registration.json")
        );
        assert_eq!(run.motion_log(), Path::new("/runs/r1/sim-rc8-motion.jsonl"));
        assert_eq!(run.config_copy(), Path::new("/runs/r1/config.toml"));
        assert_eq!(run.instance_file(), Path::new("/runs/r1/instance"));
        assert_eq!(
            RunDir::folder_name("20261224-063000", "demo"),
            "20261224-063000-demo"
        );
    }

    #[test]
    fn acquisition_arguments_go_one_per_line_and_come_back() {
        let dir = temp("args");
        let run = RunDir::new(&dir);
        run.create().unwrap();
        assert!(dir.join("logs").is_dir() && dir.join("pids").is_dir());
        assert!(
            run.read_acquisition_args()
                .unwrap_err()
                .contains("cannot read")
        );
        let args = ["--source", "sim", "--profile", "jerk"].map(String::from);
        run.write_acquisition_args(&args).unwrap();
        assert_eq!(
            fs::read_to_string(run.acquisition_args()).unwrap(),
            "--source\nsim\n--profile\njerk\n"
        );
        fs::write(run.acquisition_args(), "--source\n\n  \nreplay\n").unwrap();
        assert_eq!(run.read_acquisition_args().unwrap(), ["--source", "replay"]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn pid_files_name_their_processes_and_garbage_is_an_error() {
        let dir = std::env::temp_dir().join(format!("dynreg-run-{}", std::process::id()));
        fs::create_dir_all(dir.join("pids")).unwrap();
        let run = RunDir::new(&dir);
        assert_eq!(run.supervisor().unwrap(), None);
        fs::write(
            run.supervisor_pid_file(),
            format!("{}\n", std::process::id()),
        )
        .unwrap();
        let sup = run.supervisor().unwrap().unwrap();
        assert_eq!(sup.pid, std::process::id());
        assert!(
            matches!(sup.state, ProcessState::Other { .. }),
            "not dynreg"
        );
        fs::write(run.pid_file(ProcessKind::Safety), "4194303000\n").unwrap();
        fs::write(run.pid_file(ProcessKind::Acquisition), "4194303001\n").unwrap();
        let stages = run.stages().unwrap();
        let names: Vec<&str> = stages.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["acquisition", "safety"], "stop order");
        assert!(stages.iter().all(|p| p.state == ProcessState::Gone));
        fs::write(run.pid_file(ProcessKind::Output), "soon").unwrap();
        assert!(run.stages().unwrap_err().contains("not a pid"));
        fs::remove_dir_all(&dir).unwrap();
    }
}
