//! Files that survive a crash and a power loss: written to a temporary name in the same
//! folder, synced, renamed over the old file, and then the folder synced too.
//!
//! A rename is an entry in the folder, not in the file: until the folder itself is synced, a
//! power loss can leave the old entry (or none, for a new file) although the file's data was
//! on the disk. The calibration files and the saved registration are written only through
//! [`write_atomic`], so either the old file or the whole new one is there after any crash.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The folder a file is in (`.` for a bare name).
pub fn folder_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    }
}

/// Syncs the folder `dir` (its entries: a file created, renamed or removed in it).
pub fn sync_folder(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// Renames `from` to `to` (both in one folder) and syncs that folder, so the rename itself
/// is on the disk when this returns.
pub fn rename_synced(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::rename(from, to)?;
    sync_folder(&folder_of(to))
}

/// Writes `bytes` to `path` atomically and durably: a temporary file in the same folder,
/// synced, renamed over `path`, the folder synced. On an error the old file, if any, is
/// untouched and no temporary file is left.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = folder_of(path);
    let mut tmp = tempfile::NamedTempFile::new_in(&dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    // Keep the temporary's name: on a failed rename it is removed (dropped) here.
    let tmp_path = tmp.into_temp_path();
    std::fs::rename(&tmp_path, path)?;
    // The temporary name no longer exists; forget it without trying to remove it.
    let _ = tmp_path.keep();
    sync_folder(&dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_replaces_the_file_whole_and_leaves_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.toml");
        write_atomic(&path, b"one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.toml");
        write_atomic(&path, b"old").unwrap();
        // A folder in the way: the rename fails.
        let blocked = dir.path().join("sub");
        std::fs::create_dir(&blocked).unwrap();
        std::fs::write(blocked.join("x"), b"x").unwrap();
        assert!(write_atomic(&blocked, b"new").is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn a_rename_is_synced_in_the_target_folder() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::fs::write(&a, b"x").unwrap();
        rename_synced(&a, &b).unwrap();
        assert!(!a.exists() && b.exists());
        // A folder that is gone cannot be synced: the error is reported, not swallowed.
        assert!(sync_folder(&dir.path().join("missing")).is_err());
        assert_eq!(folder_of(Path::new("bare.toml")), PathBuf::from("."));
    }
}
