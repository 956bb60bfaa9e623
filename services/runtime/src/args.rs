//! The command-line arguments every stage process takes, in one place.

use std::path::PathBuf;

use dynreg_messages::service::{Instance, InvalidInstance};

/// `--config`, `--instance` and `--log-json`: flatten into a stage's own arguments with
/// `#[command(flatten)]`.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// The cell configuration.
    #[arg(long, default_value = "config/dynreg.toml")]
    pub config: PathBuf,
    /// The instance (service prefix); default `$DYNREG_INSTANCE` or `dynreg`.
    #[arg(long)]
    pub instance: Option<String>,
    /// Log JSON lines.
    #[arg(long)]
    pub log_json: bool,
}

impl ProcessArgs {
    /// `--instance`, else `$DYNREG_INSTANCE`, else the default.
    pub fn instance(&self) -> Result<Instance, InvalidInstance> {
        Instance::resolve(self.instance.as_deref())
    }
}
