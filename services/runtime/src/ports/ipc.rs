//! Where iceoryx2 keeps its files ([`IPC_ROOT`], on tmpfs), the one configuration every
//! dynreg process uses, and the check that no other user can write in those folders.

use iceoryx2::prelude::*;

use super::PortsError;

/// Refuses a folder of iceoryx2's files that another user could write in (and so replace a
/// set's files, which iceoryx2 itself creates owner-only: 0600 or 0400, folders 0750): it
/// must belong to this user (or root) and not be group- or world-writable, unless sticky
/// (like `/dev/shm`, where nobody can replace another's file). A missing folder is fine
/// (iceoryx2 creates it owner-only).
pub fn check_shared_folder(path: &std::path::Path) -> Result<(), PortsError> {
    use std::os::unix::fs::MetadataExt;
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => {
            return Err(PortsError::SharedFolder {
                path: path.display().to_string(),
                detail: format!("cannot inspect it ({e})"),
            });
        }
    };
    let mode = meta.mode();
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    let bad = if meta.uid() != me && meta.uid() != 0 {
        Some(format!(
            "owned by uid {}, this process runs as uid {me}",
            meta.uid()
        ))
    } else if mode & 0o022 != 0 && mode & 0o1000 == 0 {
        Some(format!(
            "writable by group or others (mode {:04o})",
            mode & 0o7777
        ))
    } else {
        None
    };
    match bad {
        Some(detail) => Err(PortsError::SharedFolder {
            path: path.display().to_string(),
            detail,
        }),
        None => Ok(()),
    }
}

pub(super) fn check_shared_folders(config: &Config) -> Result<(), PortsError> {
    let g = &config.global;
    for folder in [*g.root_path(), g.node_dir(), g.service_dir()] {
        let text = String::from_utf8_lossy(folder.as_bytes()).into_owned();
        check_shared_folder(std::path::Path::new(&text))?;
    }
    Ok(())
}

/// Where every dynreg process keeps iceoryx2's node and service files: on tmpfs. iceoryx2
/// `fsync`s each file it creates (a node's details, and a tag per service and port it
/// opens: about twenty for a stage), which on a disk-backed `/tmp` (its default root,
/// `/tmp/iceoryx2/`) cost 2-6 ms each on the development VM: most of a restarted stage's
/// start-up. The shared memory itself is in `/dev/shm` either way. Another program that
/// wants to open dynreg's services must use this root too (docs/payloads.md).
pub const IPC_ROOT: &str = "/dev/shm/iceoryx2/";

/// iceoryx2's default configuration with dynreg's [`IPC_ROOT`]; the same for every process.
pub fn ipc_config() -> &'static Config {
    static CONFIG: std::sync::OnceLock<Config> = std::sync::OnceLock::new();
    CONFIG.get_or_init(|| {
        // iceoryx2's defaults, not a config file looked up per user: every dynreg process
        // (and the Python example, `iox2.config.default()`) must agree on every setting.
        let mut config = Config::default();
        if let Ok(root) = iceoryx2_bb_system_types::path::Path::new(IPC_ROOT.as_bytes()) {
            config.global.set_root_path(&root);
        }
        config
    })
}
