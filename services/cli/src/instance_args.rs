//! The `--instance` option every operator command shares.

use dynreg_messages::service::Instance;

/// Options every operator command shares.
#[derive(Debug, Clone, clap::Args)]
pub struct InstanceArgs {
    /// The instance (prefix of every service); default `$DYNREG_INSTANCE` or `dynreg`.
    #[arg(long, global = true)]
    pub instance: Option<String>,
}

impl InstanceArgs {
    /// The instance named, or the default.
    pub fn instance(&self) -> anyhow::Result<Instance> {
        Ok(Instance::resolve(self.instance.as_deref())?)
    }
}
