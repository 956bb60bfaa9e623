//! `[calibration]`: a referenced calibration file replaces `[cell]`'s nominal transform; every
//! wrong reference is one line at its key.

use std::path::{Path, PathBuf};

use dynreg_calibration::file::{self, CalibrationFile, FORMAT, Kind, Quality, Transform};
use dynreg_config::CellConfig;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;

fn shipped() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    std::fs::read_to_string(path).unwrap()
}

fn calibration(kind: Kind, to: &str, from: &str, t: [f64; 3], r: [f64; 3]) -> CalibrationFile {
    CalibrationFile {
        format: FORMAT,
        kind,
        created_unix_s: 0,
        created_utc: file::utc_text(0),
        digitizer_model_id: None,
        tool: "stylus".into(),
        source: "test".into(),
        note: String::new(),
        transform: Transform::of(&from_translation_xyz_fixed_deg(t, r), to, from),
        quality: Quality {
            rms_mm: 0.04,
            max_mm: 0.08,
            // Enough points (poses) for any kind's limits.
            kept: 25,
            rejected: 0,
            spread: [60.0, 50.0, 30.0],
            tre_mm: None,
            tre_target_mm: None,
            fle_mm: None,
        },
        points: vec![],
        poses: vec![],
    }
}

/// The shipped file in `dir` with `section` appended (the profile path made absolute).
fn config_with(dir: &Path, section: &str) -> PathBuf {
    let profiles = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/profiles/still.toml");
    // The shipped file ends with its (all commented) [calibration] section: replaced.
    let shipped = shipped();
    let head = shipped
        .split("\n[calibration]\n")
        .next()
        .unwrap_or(&shipped);
    let text = head.replace(
        "profile = \"profiles/still.toml\"",
        &format!("profile = {:?}", profiles.display().to_string()),
    ) + section;
    let path = dir.join("dynreg.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_base_and_a_drill_pivot_replace_the_nominal_transforms() {
    let dir = tempfile::tempdir().unwrap();
    let base = calibration(
        Kind::Base,
        "D0",
        "M0",
        [1035.3, 44.8, 50.1],
        [0.2, -0.1, 0.3],
    );
    file::save(&dir.path().join("calibration/base.toml"), &base).unwrap();
    let drill = calibration(Kind::Pivot, "D6", "tool", [0.1, -0.2, 209.6], [0.0; 3]);
    file::save(&dir.path().join("calibration/drill.toml"), &drill).unwrap();
    let path = config_with(
        dir.path(),
        "\n[calibration]\nT_D0_M0 = \"calibration/base.toml\"\nT_D6_tool = \"calibration/drill.toml\"\n",
    );
    let c = CellConfig::load(&path).unwrap();
    let t = c.T_D0_M0().translation.vector;
    assert!(
        (t.x - 1035.3).abs() < 1e-9 && (t.y - 44.8).abs() < 1e-9,
        "{t:?}"
    );
    assert!((c.T_D0_M0().rotation.angle().to_degrees() - 0.374).abs() < 0.005);
    // The pivot gives the drill tip's position; the rotation stays [cell]'s.
    assert_eq!(c.cell.T_D6_tool.translation_mm, [0.1, -0.2, 209.6]);
    assert_eq!(
        c.cell.T_D6_tool.xyz_fixed_deg,
        c.nominal_cell.T_D6_tool.xyz_fixed_deg
    );
    assert_eq!(c.nominal_cell.T_D0_M0.translation_mm, [1035.0, 45.0, 50.0]);
    let keys: Vec<_> = c.calibration.applied.iter().map(|a| a.key).collect();
    assert_eq!(keys, ["cell.T_D0_M0", "cell.T_D6_tool"]);
    let line = c.calibration.applied[0].summary();
    assert!(
        line.starts_with("cell.T_D0_M0 from ") && line.contains("base.toml: base "),
        "{line}"
    );
    // Without the section nothing is replaced and the thresholds take their defaults.
    let plain = CellConfig::load(&config_with(dir.path(), "")).unwrap();
    assert!(plain.calibration.applied.is_empty());
    assert_eq!(plain.calibration.base.min_points, 6);
    assert!(plain.calibration.base.pattern_mm.len() >= 8);
}

#[test]
fn every_wrong_reference_is_one_line_at_its_key() {
    let dir = tempfile::tempdir().unwrap();
    let plan = calibration(Kind::Plan, "M6", "implant", [0.0, 30.0, -10.0], [0.0; 3]);
    file::save(&dir.path().join("plan.toml"), &plan).unwrap();
    std::fs::write(dir.path().join("junk.toml"), "format = 1\n").unwrap();
    let cases = [
        (
            "T_D0_M0 = \"missing.toml\"",
            "calibration.T_D0_M0",
            "missing.toml: cannot read the calibration",
        ),
        (
            "T_D0_M0 = \"plan.toml\"",
            "calibration.T_D0_M0",
            "a plan calibration of T_M6_implant, expected a base calibration of T_D0_M0",
        ),
        (
            "stylus_tip = \"junk.toml\"",
            "calibration.stylus_tip",
            "junk.toml: not a calibration file",
        ),
        (
            "T_D0_M1 = \"plan.toml\"",
            "calibration.T_D0_M1",
            "unknown field `T_D0_M1`",
        ),
        (
            "[calibration.base]\nmin_points = 4",
            "calibration.base.min_points",
            "expected an integer from 6 to 1000, found 4",
        ),
        (
            "[calibration.base]\npattern_mm = [[700.0, 0.0, 200.0]]",
            "calibration.base.pattern_mm",
            "expected at least calibration.base.min_points = 6 positions, found 1",
        ),
        (
            "[calibration.base]\nspeed_mm_s = 40.0",
            "calibration.base.speed_mm_s",
            "expected below gate.motion_speed_mm_s (30): the stylus follows the robot's tip",
        ),
        (
            "[calibration.pivot]\nmin_rotation_deg = 0.0",
            "calibration.pivot.min_rotation_deg",
            "expected a number from 1 to 90",
        ),
    ];
    for (section, key, message) in cases {
        let path = config_with(dir.path(), &format!("\n[calibration]\n{section}\n"));
        let e = CellConfig::load(&path).unwrap_err();
        assert_eq!(e.key(), Some(key), "{section}: {e}");
        let line = e.to_string();
        assert!(line.contains(message), "{section}: {line}");
        assert_eq!(line.lines().count(), 1, "{line}");
    }
    // The plan registration is accepted where it belongs.
    let path = config_with(
        dir.path(),
        "\n[calibration]\nT_M6_implant = \"plan.toml\"\n",
    );
    let c = CellConfig::load(&path).unwrap();
    assert_eq!(c.cell.T_M6_implant.translation_mm, [0.0, 30.0, -10.0]);
}

#[test]
fn a_file_worse_than_the_limits_of_its_kind_is_refused_at_its_key() {
    let dir = tempfile::tempdir().unwrap();
    let mut loose = calibration(Kind::Base, "D0", "M0", [1035.0, 45.0, 50.0], [0.0; 3]);
    loose.quality.rms_mm = 0.9;
    file::save(&dir.path().join("loose.toml"), &loose).unwrap();
    let mut few = calibration(Kind::Pivot, "D6", "tool", [0.0, 0.0, 209.6], [0.0; 3]);
    few.quality.kept = 12;
    file::save(&dir.path().join("few.toml"), &few).unwrap();
    let mut line = calibration(Kind::Plan, "M6", "implant", [0.0, 30.0, -10.0], [0.0; 3]);
    line.quality.spread = [20.0, 1.0, 0.5];
    file::save(&dir.path().join("line.toml"), &line).unwrap();
    let cases = [
        (
            "T_D0_M0 = \"loose.toml\"",
            "calibration.T_D0_M0",
            "loose.toml: a base calibration worse than its limits: RMS residual 0.900 mm above the maximum 0.500 mm",
        ),
        (
            "T_D6_tool = \"few.toml\"",
            "calibration.T_D6_tool",
            "few.toml: a pivot calibration worse than its limits: 12 points, at least 20 needed",
        ),
        (
            "T_M6_implant = \"line.toml\"",
            "calibration.T_M6_implant",
            "line.toml: a plan calibration worse than its limits: points collinear",
        ),
    ];
    for (section, key, message) in cases {
        let path = config_with(dir.path(), &format!("\n[calibration]\n{section}\n"));
        let e = CellConfig::load(&path).unwrap_err();
        assert_eq!(e.key(), Some(key), "{section}: {e}");
        let text = e.to_string();
        assert!(text.contains(message), "{section}: {text}");
        assert_eq!(text.lines().count(), 1, "{text}");
    }
    // The same base file passes once its kind's limit allows it.
    let path = config_with(
        dir.path(),
        "\n[calibration]\nT_D0_M0 = \"loose.toml\"\n[calibration.base]\nmax_rms_mm = 1.0\n",
    );
    CellConfig::load(&path).unwrap();
}
