//! `dynreg up --dry-run [--heartbeats | --json]`: the process plan, printed (what the scripts
//! read instead of repeating it).

use std::path::PathBuf;
use std::process::ExitCode;

use dynreg_messages::ProcessKind;
use dynreg_messages::service::Instance;

use dynreg_supervision::RunDir;
use dynreg_supervision::process::SUPERVISOR_BINARY;

use crate::set_args::UpArgs;

/// `dynreg up --dry-run`: the stages `dynreg up` would start, in start order (the run
/// folder is `--run`, else `runs/<instance>`, for display only).
pub fn print(args: &UpArgs) -> anyhow::Result<ExitCode> {
    let instance = Instance::resolve(args.set.instance.as_deref())?;
    let dir = args
        .run
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(instance.as_str()));
    let (_, _, plan) = args.set.plan(&dir)?;
    if args.heartbeats {
        let names: Vec<&str> = plan.with_heartbeat().map(|s| s.kind.name()).collect();
        println!("{}", names.join(","));
    } else if args.json {
        let stages: Vec<serde_json::Value> = plan
            .stages()
            .iter()
            .map(|s| {
                serde_json::json!({
                    "stage": s.kind.name(),
                    "binary": s.kind.binary(),
                    "args": s.args,
                    "heartbeat": s.kind.has_heartbeat(),
                    "realtime_priority": s.kind.realtime_priority(),
                    "source_args": s.kind.takes_source_args(),
                })
            })
            .collect();
        let stop: Vec<&str> = ProcessKind::stop_order()
            .filter(|k| plan.get(*k).is_some())
            .map(ProcessKind::name)
            .collect();
        let run = RunDir::new(&dir);
        let path = |p: PathBuf| p.display().to_string();
        // Every binary the set runs: the supervisor's and the plan's.
        let mut binaries = vec![SUPERVISOR_BINARY];
        binaries.extend(plan.stages().iter().map(|s| s.kind.binary()));
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "output_mode": plan.output_mode().name(),
                "start": stages,
                "stop": stop,
                "binaries": binaries,
                "run_dir": {
                    "path": path(run.path().to_owned()),
                    "supervisor_pid": path(run.supervisor_pid_file()),
                    "supervisor_log": path(run.supervisor_log()),
                    "instance": path(run.instance_file()),
                    "config": path(run.config_copy()),
                    "acquisition_args": path(run.acquisition_args()),
                    "events": path(run.events_log()),
                    "logs": path(run.logs_dir()),
                    "pids": path(run.path().join(RunDir::PIDS)),
                    "recording": path(run.recording()),
                    "registration_store": path(run.registration_store()),
                    "motion_log": path(run.motion_log()),
                },
            }))?
        );
    } else {
        println!("start order (stopped in reverse):");
        for (i, s) in plan.stages().iter().enumerate() {
            let source = if s.kind.takes_source_args() {
                " + acquisition.args"
            } else {
                ""
            };
            println!(
                "{} {:<13} {} {}{source}",
                i + 1,
                s.kind.name(),
                s.kind.binary(),
                s.args.join(" ")
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
