//! The UTC wall-clock stamp of event lines and run-folder names (`YYYYMMDD-HHMMSS`).

/// The UTC time now as `YYYYMMDD-HHMMSS`.
pub fn wall_stamp() -> String {
    dynreg_bb::Utc::now().compact()
}
