//! What decides a set: `dynreg up`'s command line, and the process plan it makes from the
//! configuration (shared by `up` and `up --dry-run`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use dynreg_messages::OutputMode;
use dynreg_messages::service::Instance;
use dynreg_supervision::{Plan, PlanOptions, SimRc8Choice};

/// `dynreg up` options.
#[derive(Debug, Clone, clap::Args)]
pub struct UpArgs {
    #[command(flatten)]
    pub set: SetArgs,
    /// Where run folders are created.
    #[arg(long, default_value = "runs")]
    pub runs: PathBuf,
    /// Use exactly this run folder (created if missing).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Directory of the dynreg binaries (default: beside this `dynreg`).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Arguments for the acquisition after `--`, e.g. `-- --source sim --profile jerk`
    /// (default: what the configuration says).
    #[arg(last = true)]
    pub acquisition: Vec<String>,
    /// Start nothing: print the stages `up` would start (binary, arguments), in start order.
    #[arg(long)]
    pub dry_run: bool,
    /// With `--dry-run`: only the names of the stages that send heartbeats, comma-separated
    /// (what `dynreg status --wait-for` takes).
    #[arg(long, requires = "dry_run", conflicts_with = "json")]
    pub heartbeats: bool,
    /// With `--dry-run`: JSON.
    #[arg(long, requires = "dry_run")]
    pub json: bool,
}

/// What decides the stage plan: shared by `up` and `up --dry-run`.
#[derive(Debug, Clone, clap::Args)]
pub struct SetArgs {
    /// The cell configuration.
    #[arg(long, default_value = "config/dynreg.toml")]
    pub config: PathBuf,
    /// The instance (prefix of every service); default `$DYNREG_INSTANCE` or `dynreg`.
    #[arg(long)]
    pub instance: Option<String>,
    /// Record to this MCAP file (default: `<run folder>/recording.mcap`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Do not start the recorder.
    #[arg(long)]
    pub no_record: bool,
    /// Start the simulated controller: `auto` (when the output talks b-CAP to a loopback
    /// address), `yes` or `no`.
    #[arg(long, default_value = "auto")]
    pub sim_rc8: SimRc8Choice,
    /// Output mode override for `dynreg-denso-output` (`null`, `variable`, `slave`).
    #[arg(long)]
    pub output: Option<String>,
}

impl SetArgs {
    /// The configuration (checked), the instance and the plan for run folder `dir`.
    pub fn plan(&self, dir: &Path) -> anyhow::Result<(dynreg_config::CellConfig, Instance, Plan)> {
        let instance = Instance::resolve(self.instance.as_deref())?;
        let cell =
            dynreg_config::CellConfig::load(&self.config).map_err(|e| anyhow::anyhow!("{e}"))?;
        let output =
            match &self.output {
                None => None,
                Some(name) => Some(OutputMode::from_name(name).with_context(|| {
                    format!("--output {name:?}: expected null, variable or slave")
                })?),
            };
        let config = self
            .config
            .canonicalize()
            .with_context(|| format!("cannot find {}", self.config.display()))?;
        let options = PlanOptions {
            record: self.record.clone(),
            no_record: self.no_record,
            sim_rc8: self.sim_rc8,
            output,
            ..PlanOptions::new(&cell, config, instance.clone(), dir.to_owned())
        };
        let plan = Plan::new(&cell.output, &options);
        Ok((cell, instance, plan))
    }
}

impl UpArgs {
    /// `--bin-dir`, else the folder of this `dynreg`.
    pub fn bin_dir(&self) -> anyhow::Result<PathBuf> {
        if let Some(dir) = &self.bin_dir {
            return Ok(dir.clone());
        }
        let exe = std::env::current_exe().context("cannot find the dynreg executable")?;
        Ok(exe
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from(".")))
    }
}
