//! The captured registration on disk: saved atomically (a temporary file in the same folder,
//! synced, renamed over the old one, the folder synced: `dynreg_calibration::durable`), so
//! a restarted registration process resumes it and neither a crash mid-write nor a power
//! loss leaves half a file.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// What is saved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
#[serde(deny_unknown_fields)]
pub struct SavedRegistration {
    /// Format version (2; version 1 files, which have no model id, still load).
    pub version: u32,
    /// The registration's id (a hash of the relation; non-zero).
    pub id: u64,
    /// `T_implant_tool`, rows of the 3x4 matrix (mm).
    pub T_implant_tool: [f64; 12],
    /// The plan step selected when saved.
    pub plan_step: u32,
    /// Seconds since the Unix epoch when it was captured.
    pub captured_unix_s: u64,
    /// The digitizer model (`DigitizerModel::model_id`) the relation was captured with: it
    /// is applied only to samples read with the same model. `None` in version 1 files
    /// (such a registration is never applied: capture again).
    #[serde(default)]
    pub digitizer_model_id: Option<u64>,
    /// The plan placement `T_M6_implant` (rows, mm) a `plan-update` set, when it is not the
    /// configured one; the id above is computed with it. Absent in older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub T_M6_implant: Option<[f64; 12]>,
    /// The cell's configured `T_D0_M0`, `T_M6_implant`, `T_D6_tool` it was captured with
    /// ([`crate::calibration::cell_id`]): a relation captured under another calibration is
    /// not applied. Absent in older files (applied as before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cell_id: Option<u64>,
    /// A move along the plan to this step was selected and had not ended when saved: a
    /// restarted registration does not know where on the way the drill is and applies
    /// nothing until registered again. Absent when no move is under way.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planned_move_to: Option<u32>,
}

/// The format version [`save`] writes.
pub const STORE_VERSION: u32 = 2;

/// Saving or loading failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The file exists but cannot be read.
    #[error("{path}: cannot read the saved registration: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not a saved registration.
    #[error("{path}: not a saved registration: {detail}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// Writing failed (nothing was replaced).
    #[error("{path}: cannot save the registration: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Loads `path`; `Ok(None)` when there is no saved registration yet.
pub fn load(path: &Path) -> Result<Option<SavedRegistration>, StoreError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(StoreError::Read {
                path: path.to_owned(),
                source,
            });
        }
    };
    let saved: SavedRegistration = serde_json::from_str(&text).map_err(|e| StoreError::Format {
        path: path.to_owned(),
        detail: e.to_string(),
    })?;
    if saved.version == 0 || saved.version > STORE_VERSION {
        return Err(StoreError::Format {
            path: path.to_owned(),
            detail: format!("version {} (expected 1 to {STORE_VERSION})", saved.version),
        });
    }
    if saved.id == 0 || saved.T_implant_tool.iter().any(|v| !v.is_finite()) {
        return Err(StoreError::Format {
            path: path.to_owned(),
            detail: "zero id or non-finite matrix".into(),
        });
    }
    Ok(Some(saved))
}

/// Saves `saved` to `path` atomically.
pub fn save(path: &Path, saved: &SavedRegistration) -> Result<(), StoreError> {
    let err = |source| StoreError::Write {
        path: path.to_owned(),
        source,
    };
    let text = serde_json::to_string_pretty(saved)
        .map_err(|e| err(std::io::Error::other(e.to_string())))?;
    // Renamed over the old file, then the folder synced: the rename survives a power loss.
    dynreg_calibration::durable::write_atomic(path, text.as_bytes()).map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> SavedRegistration {
        SavedRegistration {
            version: STORE_VERSION,
            id: 42,
            T_implant_tool: [1.0, 0.0, 0.0, 5.0, 0.0, 1.0, 0.0, 6.0, 0.0, 0.0, 1.0, 7.0],
            plan_step: 0,
            captured_unix_s: 1,
            digitizer_model_id: Some(0xfeed),
            T_M6_implant: None,
            cell_id: Some(0xcafe),
            planned_move_to: None,
        }
    }

    #[test]
    fn save_then_load_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("registration.json");
        assert_eq!(load(&path).unwrap(), None);
        save(&path, &sample()).unwrap();
        assert_eq!(load(&path).unwrap(), Some(sample()));
        // Saving again replaces it whole.
        let mut next = sample();
        next.id = 43;
        save(&path, &next).unwrap();
        assert_eq!(load(&path).unwrap().unwrap().id, 43);
    }

    #[test]
    fn a_version_1_file_loads_without_a_model_and_a_future_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("registration.json");
        std::fs::write(
            &path,
            r#"{"version": 1, "id": 7, "T_implant_tool": [1,0,0,0, 0,1,0,0, 0,0,1,0],
                "plan_step": 0, "captured_unix_s": 5}"#,
        )
        .unwrap();
        let v1 = load(&path).unwrap().unwrap();
        assert_eq!((v1.id, v1.digitizer_model_id), (7, None));
        std::fs::write(
            &path,
            r#"{"version": 3, "id": 7, "T_implant_tool": [1,0,0,0, 0,1,0,0, 0,0,1,0],
                "plan_step": 0, "captured_unix_s": 5}"#,
        )
        .unwrap();
        let e = load(&path).unwrap_err().to_string();
        assert!(e.contains("version 3"), "{e}");
    }

    #[test]
    fn a_broken_file_is_refused_with_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("registration.json");
        std::fs::write(&path, "{\"version\": 1, \"id\": ").unwrap();
        let e = load(&path).unwrap_err().to_string();
        assert!(
            e.contains("registration.json") && e.contains("not a saved registration"),
            "{e}"
        );
    }

    #[test]
    fn a_failed_save_leaves_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("registration.json");
        save(&path, &sample()).unwrap();
        // The target is a directory now: persist fails, nothing half-written remains.
        let bad = dir.path().join("sub");
        std::fs::create_dir(&bad).unwrap();
        assert!(save(&bad, &sample()).is_err());
        assert_eq!(load(&path).unwrap(), Some(sample()));
        let leftovers = std::fs::read_dir(dir.path()).unwrap().count();
        assert_eq!(leftovers, 2, "a temporary file was left behind");
    }
}
