//! The process plan: which processes a set runs, each one's binary and arguments, and the
//! order they start and stop in. Declared here once; `dynreg up`, `dynreg plan` (the
//! scripts) and the system tests' harness read it.

use std::path::{Path, PathBuf};

use dynreg_config::output::OutputConfig;
use dynreg_messages::service::Instance;
use dynreg_messages::{OutputMode, ProcessKind};

use crate::run_dir::RunDir;

/// Whether to run the simulated controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SimRc8Choice {
    /// When the output talks b-CAP (not `null`) to a loopback address.
    #[default]
    Auto,
    /// Always.
    Yes,
    /// Never.
    No,
}

impl std::str::FromStr for SimRc8Choice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(SimRc8Choice::Auto),
            "yes" => Ok(SimRc8Choice::Yes),
            "no" => Ok(SimRc8Choice::No),
            other => Err(format!("{other:?}: expected auto, yes or no")),
        }
    }
}

/// What a plan is made from besides the configuration's `[output]`.
#[derive(Debug, Clone)]
pub struct PlanOptions {
    /// The configuration file every stage reads (absolute: stages start in other folders).
    pub config: PathBuf,
    /// The instance.
    pub instance: Instance,
    /// The run folder (the registration store lives there).
    pub run_dir: PathBuf,
    /// The recording (`None`: `<run folder>/recording.mcap`).
    pub record: Option<PathBuf>,
    /// Run no recorder.
    pub no_record: bool,
    /// Whether to run the simulated controller.
    pub sim_rc8: SimRc8Choice,
    /// The output mode, overriding `[output] mode`.
    pub output: Option<OutputMode>,
    /// Run the OpenIGTLink server (`[igtl] enabled`).
    pub igtl: bool,
    /// Run the Foxglove live view (`[foxglove] enabled`).
    pub foxglove: bool,
    /// Run the operator's page (`[operator] enabled`).
    pub operator: bool,
}

impl PlanOptions {
    /// The options of the set `cell` configures (the viewers as it enables them), every
    /// stage reading `config` (absolute), in `instance` with the run folder `run_dir`: the
    /// recorder on, the simulated controller as `auto` decides, the configured output mode.
    pub fn new(
        cell: &dynreg_config::CellConfig,
        config: PathBuf,
        instance: Instance,
        run_dir: PathBuf,
    ) -> PlanOptions {
        PlanOptions {
            config,
            instance,
            run_dir,
            record: None,
            no_record: false,
            sim_rc8: SimRc8Choice::Auto,
            output: None,
            igtl: cell.igtl.enabled,
            foxglove: cell.foxglove.enabled,
            operator: cell.operator.enabled,
        }
    }
}

/// One process of the plan.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedStage {
    /// What it is.
    pub kind: ProcessKind,
    /// Its arguments (the acquisition's source arguments come on top, from
    /// `acquisition.args`).
    pub args: Vec<String>,
    /// An address the stage serves on: the next stage starts once it accepts connections
    /// (the simulated controller, before the output connects).
    pub listens_on: Option<String>,
}

impl PlannedStage {
    /// The executable in `bin_dir`.
    pub fn program(&self, bin_dir: &Path) -> PathBuf {
        bin_dir.join(self.kind.binary())
    }
}

/// The processes of one set, in start order.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    stages: Vec<PlannedStage>,
    output_mode: OutputMode,
}

/// True for an address on this host's loopback (`127.x.y.z:port`, `localhost:port`).
fn is_loopback(address: &str) -> bool {
    address.starts_with("127.") || address.starts_with("localhost:") || address == "localhost"
}

impl Plan {
    /// The plan for a set with the configuration's `[output]` and `options`.
    pub fn new(output: &OutputConfig, options: &PlanOptions) -> Plan {
        let mode = options.output.unwrap_or(output.mode.0);
        let config = options.config.display().to_string();
        let common = || {
            vec![
                "--config".to_owned(),
                config.clone(),
                "--instance".to_owned(),
                options.instance.as_str().to_owned(),
            ]
        };
        let sim_rc8 = match options.sim_rc8 {
            SimRc8Choice::Yes => true,
            SimRc8Choice::No => false,
            SimRc8Choice::Auto => mode != OutputMode::Null && is_loopback(&output.address),
        };
        let run = RunDir::new(&options.run_dir);
        let mut stages = Vec::new();
        for kind in ProcessKind::START_ORDER {
            let mut args = common();
            let mut listens_on = None;
            match kind {
                ProcessKind::Recorder => {
                    if options.no_record {
                        continue;
                    }
                    let record = options.record.clone().unwrap_or_else(|| run.recording());
                    args.extend(["--out".to_owned(), record.display().to_string()]);
                }
                ProcessKind::SimRc8 => {
                    if !sim_rc8 {
                        continue;
                    }
                    // The simulated controller takes a socket address, not a host name.
                    let listen = output.address.replacen("localhost", "127.0.0.1", 1);
                    args = vec![
                        "--config".into(),
                        config.clone(),
                        "--listen".into(),
                        listen.clone(),
                    ];
                    // A slave-mode cell runs no `MOVE P, P0` program: with one, every
                    // dropped slave connection would hand the arm to the program, which
                    // drives it toward a P0 that slave mode never writes (the home pose).
                    if mode == OutputMode::Slave {
                        args.push("--no-program".into());
                    }
                    // The robot's own record of what reached it, beside the recording.
                    args.extend([
                        "--motion-log".to_owned(),
                        run.motion_log().display().to_string(),
                    ]);
                    // The arm's truth on `<instance>/truth`, recorded for the tracking report.
                    args.extend([
                        "--instance".to_owned(),
                        options.instance.as_str().to_owned(),
                    ]);
                    listens_on = Some(listen);
                }
                ProcessKind::Output => {
                    if let Some(m) = options.output {
                        args.extend(["--mode".to_owned(), m.name().to_owned()]);
                    }
                }
                ProcessKind::Safety | ProcessKind::Acquisition => {}
                ProcessKind::Igtl => {
                    if !options.igtl {
                        continue;
                    }
                }
                ProcessKind::Foxglove => {
                    if !options.foxglove {
                        continue;
                    }
                }
                ProcessKind::Operator => {
                    if !options.operator {
                        continue;
                    }
                }
                ProcessKind::Registration => {
                    args.extend([
                        "--store".to_owned(),
                        run.registration_store().display().to_string(),
                    ]);
                }
            }
            stages.push(PlannedStage {
                kind,
                args,
                listens_on,
            });
        }
        Plan {
            stages,
            output_mode: mode,
        }
    }

    /// The stages in start order.
    pub fn stages(&self) -> &[PlannedStage] {
        &self.stages
    }

    /// The stage of `kind`, if the plan runs one.
    pub fn get(&self, kind: ProcessKind) -> Option<&PlannedStage> {
        self.stages.iter().find(|s| s.kind == kind)
    }

    /// The output mode the set runs.
    pub fn output_mode(&self) -> OutputMode {
        self.output_mode
    }

    /// The planned stages that send heartbeats, in start order (what `dynreg status
    /// --wait-for` waits for).
    pub fn with_heartbeat(&self) -> impl Iterator<Item = &PlannedStage> {
        self.stages.iter().filter(|s| s.kind.has_heartbeat())
    }
}

#[cfg(test)]
mod tests {
    use dynreg_config::output::OutputModeName;

    use super::*;

    fn options() -> PlanOptions {
        PlanOptions {
            config: PathBuf::from("/cell/dynreg.toml"),
            instance: Instance::new("bench").unwrap(),
            run_dir: PathBuf::from("/runs/r1"),
            record: None,
            no_record: false,
            sim_rc8: SimRc8Choice::Auto,
            output: None,
            igtl: true,
            foxglove: true,
            operator: true,
        }
    }

    fn output(mode: OutputMode, address: &str) -> OutputConfig {
        OutputConfig {
            mode: OutputModeName(mode),
            address: address.to_owned(),
            ..OutputConfig::default()
        }
    }

    fn kinds(plan: &Plan) -> Vec<ProcessKind> {
        plan.stages().iter().map(|s| s.kind).collect()
    }

    #[test]
    fn a_loopback_controller_gets_the_simulated_one_before_the_output() {
        let plan = Plan::new(&output(OutputMode::Variable, "127.0.0.1:5007"), &options());
        assert_eq!(kinds(&plan), ProcessKind::START_ORDER);
        let sim = plan.get(ProcessKind::SimRc8).unwrap();
        assert_eq!(sim.listens_on.as_deref(), Some("127.0.0.1:5007"));
        assert!(!sim.args.contains(&"--no-program".to_owned()));
        assert_eq!(
            sim.args,
            [
                "--config",
                "/cell/dynreg.toml",
                "--listen",
                "127.0.0.1:5007",
                "--motion-log",
                "/runs/r1/sim-rc8-motion.jsonl",
                "--instance",
                "bench"
            ]
        );
    }

    #[test]
    fn a_remote_or_null_output_runs_no_simulated_controller() {
        let remote = Plan::new(&output(OutputMode::Slave, "10.0.0.5:5007"), &options());
        assert!(remote.get(ProcessKind::SimRc8).is_none());
        let null = Plan::new(&output(OutputMode::Null, "127.0.0.1:5007"), &options());
        assert!(null.get(ProcessKind::SimRc8).is_none());
        // --output overrides the configured mode, both ways.
        let o = PlanOptions {
            output: Some(OutputMode::Null),
            ..options()
        };
        let plan = Plan::new(&output(OutputMode::Variable, "127.0.0.1:5007"), &o);
        assert!(plan.get(ProcessKind::SimRc8).is_none());
        assert_eq!(plan.output_mode(), OutputMode::Null);
        assert!(
            plan.get(ProcessKind::Output)
                .unwrap()
                .args
                .ends_with(&["--mode".to_owned(), "null".to_owned()])
        );
        let yes = PlanOptions {
            sim_rc8: SimRc8Choice::Yes,
            ..options()
        };
        let plan = Plan::new(&output(OutputMode::Slave, "10.0.0.5:5007"), &yes);
        assert!(plan.get(ProcessKind::SimRc8).is_some());
    }

    #[test]
    fn slave_mode_runs_the_simulated_controller_without_its_program() {
        let plan = Plan::new(&output(OutputMode::Slave, "localhost:5010"), &options());
        let sim = plan.get(ProcessKind::SimRc8).unwrap();
        assert!(sim.args.contains(&"--no-program".to_owned()));
        assert_eq!(sim.listens_on.as_deref(), Some("127.0.0.1:5010"));
    }

    #[test]
    fn every_stage_gets_the_configuration_and_the_instance_and_its_own_files() {
        let plan = Plan::new(&output(OutputMode::Null, "127.0.0.1:5007"), &options());
        for stage in plan
            .stages()
            .iter()
            .filter(|s| s.kind != ProcessKind::SimRc8)
        {
            assert_eq!(
                stage.args[..4],
                ["--config", "/cell/dynreg.toml", "--instance", "bench"],
                "{}",
                stage.kind
            );
        }
        let rec = &plan.get(ProcessKind::Recorder).unwrap().args;
        assert_eq!(rec[4..], ["--out", "/runs/r1/recording.mcap"]);
        let reg = &plan.get(ProcessKind::Registration).unwrap().args;
        assert_eq!(reg[4..], ["--store", "/runs/r1/registration.json"]);
        assert_eq!(
            plan.get(ProcessKind::Output).unwrap().args.len(),
            4,
            "no --mode without an override"
        );
        let no_record = PlanOptions {
            no_record: true,
            ..options()
        };
        let plan = Plan::new(&output(OutputMode::Null, "127.0.0.1:5007"), &no_record);
        assert!(plan.get(ProcessKind::Recorder).is_none());
        let no_igtl = PlanOptions {
            igtl: false,
            ..options()
        };
        let plan = Plan::new(&output(OutputMode::Null, "127.0.0.1:5007"), &no_igtl);
        assert!(plan.get(ProcessKind::Igtl).is_none());
        let no_foxglove = PlanOptions {
            foxglove: false,
            ..options()
        };
        let plan = Plan::new(&output(OutputMode::Null, "127.0.0.1:5007"), &no_foxglove);
        assert!(plan.get(ProcessKind::Foxglove).is_none());
        assert!(plan.get(ProcessKind::Igtl).is_some());
        let no_operator = PlanOptions {
            operator: false,
            ..options()
        };
        let plan = Plan::new(&output(OutputMode::Null, "127.0.0.1:5007"), &no_operator);
        assert!(plan.get(ProcessKind::Operator).is_none());
        assert!(plan.get(ProcessKind::Foxglove).is_some());
    }

    #[test]
    fn the_stop_order_is_upstream_first_and_the_recorder_last() {
        let stop: Vec<&str> = ProcessKind::stop_order().map(ProcessKind::name).collect();
        assert_eq!(
            stop,
            [
                "operator",
                "foxglove",
                "igtl",
                "acquisition",
                "registration",
                "safety",
                "denso-output",
                "sim-rc8",
                "recorder"
            ]
        );
        for kind in ProcessKind::START_ORDER {
            assert_eq!(ProcessKind::from_name(kind.name()), Some(kind));
            assert!(kind.binary().starts_with("dynreg-"));
        }
        assert_eq!(ProcessKind::from_name("supervisor"), None);
    }

    #[test]
    fn heartbeats_name_the_stages_status_knows() {
        let plan = Plan::new(&output(OutputMode::Variable, "127.0.0.1:5007"), &options());
        let names: Vec<&str> = plan.with_heartbeat().map(|s| s.kind.name()).collect();
        assert_eq!(
            names,
            [
                "recorder",
                "denso-output",
                "safety",
                "registration",
                "acquisition",
                "igtl",
                "foxglove",
                "operator"
            ]
        );
    }

    #[test]
    fn the_repository_configuration_plans_the_simulated_set() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
        let cell = dynreg_config::CellConfig::load(&file).unwrap();
        let plan = Plan::new(&cell.output, &options());
        assert_eq!(kinds(&plan), ProcessKind::START_ORDER);
        assert_eq!(plan.output_mode(), OutputMode::Variable);
        let o = options();
        let from_cell = PlanOptions::new(&cell, o.config, o.instance, o.run_dir);
        assert_eq!(from_cell.igtl, cell.igtl.enabled);
        assert_eq!(from_cell.foxglove, cell.foxglove.enabled);
        assert_eq!(from_cell.operator, cell.operator.enabled);
        assert_eq!(from_cell.sim_rc8, SimRc8Choice::Auto);
        assert!(from_cell.output.is_none() && from_cell.record.is_none() && !from_cell.no_record);
    }
}
