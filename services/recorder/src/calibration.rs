//! The calibration files a run computes with, for the recording's `dynreg.calibration`
//! metadata: which file replaced which `[cell]` value, with its provenance and quality, so a
//! recording says by itself what the cell was calibrated with.

use std::collections::BTreeMap;

use dynreg_config::calibration::Applied;

/// One entry per file in use, keyed by what it replaced (`cell.T_D0_M0`, ...): a JSON object
/// with the file's path, kind, id, creation time, digitizer model, tool, source, transform
/// and quality figures. Empty when the cell uses its nominal values.
pub fn metadata(applied: &[Applied]) -> BTreeMap<String, String> {
    applied
        .iter()
        .map(|a| {
            let f = &a.file;
            let q = &f.quality;
            let value = serde_json::json!({
                "path": a.path.display().to_string(),
                "kind": f.kind.name(),
                "id": format!("{:016x}", f.id()),
                "created_utc": f.created_utc,
                "digitizer_model_id": f.digitizer_model_id,
                "tool": f.tool,
                "source": f.source,
                "to_frame": f.transform.to_frame,
                "from_frame": f.transform.from_frame,
                "translation_mm": f.transform.translation_mm,
                "xyz_fixed_deg": f.transform.xyz_fixed_deg,
                "rms_mm": q.rms_mm,
                "max_mm": q.max_mm,
                "kept": q.kept,
                "rejected": q.rejected,
                "spread": q.spread,
                "tre_mm": q.tre_mm,
            });
            (a.key.to_owned(), value.to_string())
        })
        .collect()
}
