//! `dynreg up`: make the run folder, start the set through the plan's launcher and
//! supervise it, stop it in order.
//!
//! The run folder's layout is `dynreg_supervision::RunDir`'s. Each stage runs in its own
//! process group so that a Ctrl-C on the terminal reaches only the supervisor, which then
//! stops the stages upstream first (the plan's stop order). Each is started with
//! `DYNREG_SUPERVISOR_PID` (see `dynreg_runtime::parent`): if the supervisor dies, however it
//! dies, every stage gets SIGTERM and stops cleanly. The stages are spawned from this (main)
//! thread: Linux sends that signal when the thread that forked ends.

use std::fs;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use dynreg_messages::service::{Instance, Topic};
use dynreg_messages::{StageStatus, qos};
use dynreg_runtime::Ports;
use dynreg_runtime::signals::Shutdown;
use dynreg_supervision::{Launcher, RestartPolicy, RunDir, StageLife, run_dir};

use crate::event_log::Run;
use crate::set_args::UpArgs;
use crate::supervise::supervise;
use crate::supervised::{Set, Supervised};
use crate::wall_clock::wall_stamp;

pub fn up(args: UpArgs) -> anyhow::Result<ExitCode> {
    if args.dry_run {
        return crate::plan_print::print(&args);
    }
    let instance = Instance::resolve(args.set.instance.as_deref())?;
    let config_text = fs::read_to_string(&args.set.config)
        .with_context(|| format!("cannot read {}", args.set.config.display()))?;
    let bins = args.bin_dir()?;
    let dir = match &args.run {
        Some(dir) => dir.clone(),
        None => args
            .runs
            .join(RunDir::folder_name(&wall_stamp(), instance.as_str())),
    };
    RunDir::new(&dir)
        .create()
        .with_context(|| format!("cannot create the run folder {}", dir.display()))?;
    let dir = dir.canonicalize()?;
    let (cell, instance, plan) = args.set.plan(&dir)?;
    let run_dir = RunDir::new(&dir);
    let launcher = Launcher::new(bins, run_dir.clone())
        .own_process_groups()
        .pid_files();
    launcher.check(plan.stages().iter().map(|s| s.kind))?;
    fs::write(
        run_dir.supervisor_pid_file(),
        format!("{}\n", std::process::id()),
    )?;
    fs::write(run_dir.instance_file(), format!("{instance}\n"))?;
    fs::write(run_dir.config_copy(), &config_text)?;
    run_dir.write_acquisition_args(&args.acquisition)?;
    if args.run.is_none() {
        let current = args.runs.join(run_dir::CURRENT);
        let _ = fs::remove_file(&current);
        if let Some(name) = dir.file_name() {
            let _ = std::os::unix::fs::symlink(name, &current);
        }
    }
    let run = Run::open(run_dir)?;
    println!("run folder: {}", dir.display());

    let shutdown = Shutdown::install()?;
    // Heartbeats tell a hung stage from a working one.
    let ports = Ports::new(instance.clone(), "supervisor")?;
    let status =
        ports.polled_subscriber::<StageStatus>(Topic::Status, qos::STAGE_SUBSCRIBER_BUFFER)?;
    let policy = RestartPolicy::from_config(&cell.supervisor);
    let stages = plan
        .stages()
        .iter()
        .map(|planned| Supervised {
            planned: planned.clone(),
            process: None,
            exit_fd: None,
            life: StageLife::new(policy, planned.kind.has_heartbeat()),
            ever_started: false,
        })
        .collect();
    let mut set = Set {
        run,
        launcher,
        stages,
        stop_grace: Duration::from_millis(u64::from(cell.supervisor.stop_grace_ms)),
    };

    // From the first start on, every way out goes through the stop below (or `Set`'s drop).
    let outcome = supervise(&mut set, &shutdown, &status);
    match &outcome {
        Ok(()) => set.run.event("stopping the set"),
        Err(e) => set.run.event(&format!("stopping the set: {e:#}")),
    }
    set.stop_all();
    set.run.event("stopped");
    let _ = fs::remove_file(set.run.dir.supervisor_pid_file());
    outcome.map(|()| ExitCode::SUCCESS)
}
