//! `config/dynreg.toml` parses, and every way of breaking it gives one precise error.

use std::path::{Path, PathBuf};

use dynreg_config::{CellConfig, ConfigError};

fn config_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml")
}

fn config_text() -> String {
    std::fs::read_to_string(config_path()).expect("config/dynreg.toml is readable")
}

#[test]
fn shipped_config_parses() {
    let config = CellConfig::load(&config_path()).expect("config/dynreg.toml is valid");
    assert_eq!(config.robot.dh.len(), 6);
    assert_eq!(config.digitizer.dh.len(), 6);
    assert_eq!(
        config.counts_per_rev(),
        &[16384, 16384, 8192, 4096, 4096, 0]
    );
    assert_eq!(config.robot_chain().n_joints(), 6);
    assert_eq!(config.digitizer_chain().n_joints(), 6);
    assert_eq!(config.plan.steps.len(), 3);
    assert!(
        config
            .profile_path()
            .is_some_and(|p| p.ends_with("profiles/still.toml"))
    );
    // The DENSO mapping in the file: J = (0, 90, -90, 0, 0, 0) is the paper's theta = 0.
    let q: Vec<f64> = [0.0f64, 90.0, -90.0, 0.0, 0.0, 0.0]
        .iter()
        .map(|d| d.to_radians())
        .collect();
    let flange = config.robot_chain().fk(&q).expect("fk");
    let t = flange.translation.vector;
    assert!(
        (t.x - 600.0).abs() < 1e-9 && t.y.abs() < 1e-9 && (t.z - 1065.0).abs() < 1e-9,
        "{t:?}"
    );
    // The BETA of the elbow reaches the chain.
    assert!(config.digitizer_chain().rows()[2].beta_rad.is_some());
    // T_D0_M0 is a pure translation, as in the paper.
    assert!(config.T_D0_M0().rotation.angle().abs() < 1e-12);
    assert!(config.resolve(Path::new("/abs/x.toml")) == Path::new("/abs/x.toml"));
}

/// One broken variant of the shipped file: replace the first `from` by `to`.
struct Broken {
    from: &'static str,
    to: &'static str,
    key: &'static str,
    message: &'static str,
}

const fn b(
    from: &'static str,
    to: &'static str,
    key: &'static str,
    message: &'static str,
) -> Broken {
    Broken {
        from,
        to,
        key,
        message,
    }
}

const BROKEN: &[Broken] = &[
    // Syntax, unknown keys, missing keys and sections, wrong types.
    b("d_mm = 475.0", "d_mm = 475.0 =", "(root)", "(line "),
    b(
        "name = \"DENSO VM-60B1\"",
        "name = \"DENSO VM-60B1\"\nspeed = 1",
        "robot.speed",
        "unknown field `speed`",
    ),
    b("[cell]", "[cells]", "cells", "unknown field `cells`"),
    b(
        "[cell]",
        "[cell]\nT_D0_M1 = { translation_mm = [0, 0, 0] }",
        "cell.T_D0_M1",
        "unknown field `T_D0_M1`",
    ),
    b(
        "T_D6_tool = { translation_mm",
        "T_D6_tool = { rotation = 1, translation_mm",
        "cell.T_D6_tool.rotation",
        "unknown field `rotation`",
    ),
    b(
        "[robot]\n",
        "extra = 1\n[robot]\n",
        "extra",
        "unknown field `extra`",
    ),
    b(
        "[robot]\n",
        "[robot]\ndh = 3\n",
        "(root)",
        "duplicate key (line ",
    ),
    b(
        "home_deg = [0.0, 30.0, 125.0, 0.0, 25.0, 0.0]",
        "home_deg = \"up\"",
        "robot.home_deg",
        "invalid type: string \"up\", expected a sequence",
    ),
    b(
        "name = \"DENSO VM-60B1\"\n",
        "",
        "robot.name",
        "missing (required)",
    ),
    b(
        "home_deg = [0.0, 30.0, 125.0, 0.0, 25.0, 0.0]",
        "",
        "robot.home_deg",
        "missing (required)",
    ),
    b(
        "[acquisition]",
        "[acquisition_off]",
        "acquisition_off",
        "unknown field",
    ),
    b(
        "a_mm = 520.0",
        "a_mm = \"520\"",
        "robot.dh[2].a_mm",
        "invalid type: string \"520\", expected f64",
    ),
    b(
        "sign = -1\nmin_deg = -90.0",
        "sign = -1.0\nmin_deg = -90.0",
        "robot.dh[1].sign",
        "expected i32",
    ),
    b(
        "d_mm = 210.82",
        "d_mm = true",
        "digitizer.dh[0].d_mm",
        "invalid type: boolean",
    ),
    b(
        "counts_per_rev = [16384, 16384, 8192, 4096, 4096, 0]",
        "counts_per_rev = [16384, 16384, 8192, 4096, 4096, -1]",
        "digitizer.counts_per_rev[5]",
        "expected u32",
    ),
    b(
        "translation_mm = [0.0, 0.0, 210.0]",
        "translation_mm = [0.0, 210.0]",
        "cell.T_D6_tool.translation_mm",
        "invalid length 2",
    ),
    b(
        "source = \"sim\"",
        "source = \"simulated\"",
        "acquisition.source",
        "unknown source `simulated`, expected one of sim, microscribe, replay",
    ),
    b(
        "period_us = 2000",
        "period_us = -5",
        "acquisition.period_us",
        "expected u32",
    ),
    b(
        "name = \"entry\"\n",
        "",
        "plan.steps[1].name",
        "missing (required)",
    ),
    // Robot table.
    b(
        "[[robot.dh]] # J6 (",
        "[[robot.dh]]\nalpha_deg = 0.0\na_mm = 0.0\nd_mm = 0.0\nmin_deg = -1.0\nmax_deg = 1.0\n[[robot.dh]] # (",
        "robot.dh",
        "expected exactly 6 rows, found 7",
    ),
    b(
        "sign = -1\nmin_deg = -80.0",
        "sign = 2\nmin_deg = -80.0",
        "robot.dh[2].sign",
        "expected 1 or -1, found 2",
    ),
    b(
        "sign = -1\nmin_deg = -120.0",
        "sign = 0\nmin_deg = -120.0",
        "robot.dh[4].sign",
        "expected 1 or -1, found 0",
    ),
    b(
        "min_deg = -170.0\nmax_deg = 170.0",
        "min_deg = 170.0\nmax_deg = -170.0",
        "robot.dh[0].max_deg",
        "expected max_deg greater than min_deg (170)",
    ),
    b(
        "min_deg = -185.0\nmax_deg = 185.0",
        "min_deg = 5.0\nmax_deg = 5.0",
        "robot.dh[3].max_deg",
        "expected max_deg greater than min_deg",
    ),
    b(
        "min_deg = -360.0\nmax_deg = 360.0",
        "max_deg = 360.0",
        "robot.dh[5].min_deg",
        "missing: every robot joint needs min_deg and max_deg",
    ),
    b(
        "min_deg = -360.0\nmax_deg = 360.0",
        "min_deg = -360.0",
        "robot.dh[5].max_deg",
        "missing: every robot joint needs",
    ),
    b(
        "min_deg = -360.0\nmax_deg = 360.0",
        "min_deg = -360.0\nmax_deg = 1000.0",
        "robot.dh[5].max_deg",
        "expected a number from -720 to 720, found 1000",
    ),
    b(
        "d_mm = 475.0",
        "d_mm = nan",
        "robot.dh[0].d_mm",
        "found NaN",
    ),
    b(
        "d_mm = 590.0",
        "d_mm = inf",
        "robot.dh[3].d_mm",
        "found inf",
    ),
    b(
        "a_mm = 180.0",
        "a_mm = 90000.0",
        "robot.dh[1].a_mm",
        "expected a number from -5000 to 5000",
    ),
    b(
        "alpha_deg = -90.0\na_mm = -100.0",
        "alpha_deg = -270.0\na_mm = -100.0",
        "robot.dh[3].alpha_deg",
        "expected a number from -180 to 180, found -270",
    ),
    b(
        "theta_offset_deg = 90.0",
        "theta_offset_deg = 400.0",
        "robot.dh[1].theta_offset_deg",
        "expected a number from -360 to 360",
    ),
    b(
        "max_speed_deg_s = [200.0, 170.0, 200.0, 300.0, 300.0, 460.0]",
        "max_speed_deg_s = [200.0, 170.0, 200.0, 300.0, 300.0]",
        "robot.max_speed_deg_s",
        "expected 6 values (one per joint), found 5",
    ),
    b(
        "max_speed_deg_s = [200.0, 170.0, 200.0, 300.0, 300.0, 460.0]",
        "max_speed_deg_s = [200.0, 0.0, 200.0, 300.0, 300.0, 460.0]",
        "robot.max_speed_deg_s[1]",
        "expected a positive number, found 0",
    ),
    b(
        "max_speed_deg_s = [200.0, 170.0, 200.0, 300.0, 300.0, 460.0]",
        "max_speed_deg_s = [200.0, 170.0, 200.0, 300.0, 300.0, 5000.0]",
        "robot.max_speed_deg_s[5]",
        "expected a number from 0 to 3600",
    ),
    b(
        "home_deg = [0.0, 30.0, 125.0, 0.0, 25.0, 0.0]",
        "home_deg = [0.0, 30.0, 125.0, 0.0, 25.0]",
        "robot.home_deg",
        "expected 6 joint values, found 5",
    ),
    b(
        "home_deg = [0.0, 30.0, 125.0, 0.0, 25.0, 0.0]",
        "home_deg = [0.0, 30.0, 170.0, 0.0, 25.0, 0.0]",
        "robot.home_deg[2]",
        "expected a number from -80 to 168, found 170",
    ),
    b(
        "name = \"DENSO VM-60B1\"",
        "name = \"  \"",
        "robot.name",
        "expected a non-empty name",
    ),
    // Digitizer table.
    b(
        "beta_deg = 0.0165",
        "beta_deg = 200.0",
        "digitizer.dh[2].beta_deg",
        "expected a number from -180 to 180, found 200",
    ),
    b(
        "d_mm = -133.96",
        "d_mm = -133.96\nmin_deg = 10.0",
        "digitizer.dh[5].max_deg",
        "missing: give both min_deg and max_deg, or neither",
    ),
    b(
        "d_mm = -133.96",
        "d_mm = -133.96\nmin_deg = 10.0\nmax_deg = -10.0",
        "digitizer.dh[5].max_deg",
        "expected max_deg greater than min_deg",
    ),
    b(
        "counts_per_rev = [16384, 16384, 8192, 4096, 4096, 0]",
        "counts_per_rev = [16384, 16384, 8192, 4096, 4096]",
        "digitizer.counts_per_rev",
        "expected 6 values (one per digitizer.dh row), found 5",
    ),
    b(
        "counts_per_rev = [16384, 16384, 8192, 4096, 4096, 0]",
        "counts_per_rev = [16384, 16384, 8192, 4096, 1, 0]",
        "digitizer.counts_per_rev[4]",
        "expected 0 (no encoder) or 2 to 16777216, found 1",
    ),
    b(
        "counts_per_rev = [16384, 16384, 8192, 4096, 4096, 0]",
        "counts_per_rev = [0, 0, 0, 0, 0, 0]",
        "digitizer.counts_per_rev",
        "at least one joint with an encoder",
    ),
    b(
        "home_deg = [180.0, 75.0, -35.0, 0.0, -40.0, 0.0]",
        "home_deg = [180.0, 75.0, -35.0, 0.0, -40.0]",
        "digitizer.home_deg",
        "expected 6 joint values (one per digitizer.dh row), found 5",
    ),
    b(
        "home_deg = [180.0, 75.0, -35.0, 0.0, -40.0, 0.0]",
        "home_deg = [180.0, 75.0, -35.0, 0.0, nan, 0.0]",
        "digitizer.home_deg[4]",
        "found NaN",
    ),
    b(
        "home_deg = [180.0, 75.0, -35.0, 0.0, -40.0, 0.0]",
        "",
        "digitizer.home_deg",
        "missing: acquisition.source \"sim\" moves the jaw",
    ),
    b(
        "[[digitizer.dh]]\nalpha_deg = 0.0\na_mm = 0.0\nd_mm = 210.82\n",
        "[[digitizer.dh]]\nalpha_deg = 0.0\na_mm = 0.0\nd_mm = 1.0\n[[digitizer.dh]]\nalpha_deg = 0.0\na_mm = 0.0\nd_mm = 1.0\n[[digitizer.dh]]\nalpha_deg = 0.0\na_mm = 0.0\nd_mm = 1.0\n[[digitizer.dh]]\nalpha_deg = 0.0\na_mm = 0.0\nd_mm = 1.0\n",
        "digitizer.dh",
        "expected 1 to 8 rows, found 9",
    ),
    // Cell transforms and plan.
    b(
        "translation_mm = [1035.0, 45.0, 50.0]",
        "translation_mm = [1035.0, 45.0, 50000.0]",
        "cell.T_D0_M0.translation_mm[2]",
        "expected a number from -10000 to 10000, found 50000",
    ),
    b(
        "translation_mm = [0.0, 30.0, -10.0], xyz_fixed_deg = [0.0, 0.0, 0.0]",
        "translation_mm = [0.0, 30.0, -10.0], xyz_fixed_deg = [0.0, 190.0, 0.0]",
        "cell.T_M6_implant.xyz_fixed_deg[1]",
        "expected a number from -180 to 180, found 190",
    ),
    b(
        "T_D6_tool = { translation_mm = [0.0, 0.0, 210.0], xyz_fixed_deg = [0.0, 0.0, 0.0] }",
        "",
        "cell.T_D6_tool",
        "missing (required)",
    ),
    b(
        "name = \"entry\"",
        "name = \"approach\"",
        "plan.steps[1].name",
        "duplicate step name `approach`",
    ),
    b(
        "name = \"entry\"",
        "name = \"\"",
        "plan.steps[1].name",
        "expected a non-empty name",
    ),
    b(
        "translation_mm = [0.0, 0.0, -10.0]",
        "translation_mm = [0.0, 0.0, nan]",
        "plan.steps[2].translation_mm[2]",
        "found NaN",
    ),
    b(
        "xyz_fixed_deg = [180.0, 0.0, 0.0]",
        "xyz_fixed_deg = [180.0, 0.0, -181.0]",
        "plan.steps[0].xyz_fixed_deg[2]",
        "found -181",
    ),
    // Acquisition.
    b(
        "period_us = 2000",
        "period_us = 50",
        "acquisition.period_us",
        "expected an integer from 100 to 1000000, found 50",
    ),
    b(
        "profile = \"profiles/still.toml\"",
        "",
        "acquisition.profile",
        "missing: source \"sim\" needs a motion profile file",
    ),
    b(
        "profile = \"profiles/still.toml\"",
        "profile = \"profiles/still.toml\"\nnoise_counts = -1.0",
        "acquisition.noise_counts",
        "expected a number from 0 to 1000, found -1",
    ),
    // Gate: the sample age check cannot be switched off.
    b(
        "max_sample_age_ms = 20.0",
        "max_sample_age_ms = 0.0",
        "gate.max_sample_age_ms",
        "must be above 0 (the sample age check cannot be turned off), found 0",
    ),
    b(
        "output_timeout_ms = 20.0",
        "output_timeout_ms = 0.0",
        "gate.output_timeout_ms",
        "expected a number from 1 to 1000, found 0",
    ),
    b(
        "robot_max_age_ms = 200.0",
        "robot_max_age_ms = 0.0",
        "registration.capture.robot_max_age_ms",
        "expected a number from 1 to 10000, found 0",
    ),
    b(
        "still_mm = 1.0",
        "still_mm = \"1\"",
        "registration.capture.still_mm",
        "invalid type",
    ),
    b(
        "still_deg = 1.0",
        "still_degrees = 1.0",
        "registration.capture.still_degrees",
        "unknown field `still_degrees`",
    ),
];

#[test]
fn every_broken_variant_gives_one_precise_error() {
    let text = config_text();
    let file = Path::new("config/dynreg.toml");
    let mut failures = Vec::new();
    for (i, case) in BROKEN.iter().enumerate() {
        assert!(
            text.contains(case.from),
            "case {i}: `{}` not found in config/dynreg.toml",
            case.from
        );
        let broken = text.replacen(case.from, case.to, 1);
        match CellConfig::parse(&broken, file) {
            Ok(_) => failures.push(format!("case {i} ({}): parsed", case.key)),
            Err(e) => {
                let line = e.to_string();
                let ok = e.key() == Some(case.key)
                    && line.starts_with(&format!("config/dynreg.toml: {}: ", case.key))
                    && line.contains(case.message)
                    && !line.contains('\n');
                if !ok {
                    failures.push(format!(
                        "case {i}: expected key `{}` with `{}`, got: {line}",
                        case.key, case.message
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// `text` without the section `[name]` and its sub-tables (`[name.x]`, `[[name.x]]`).
fn without_section(text: &str, name: &str) -> String {
    let mut out = String::new();
    let mut skipping = false;
    for line in text.lines() {
        let header = line.trim_start();
        if header.starts_with('[') {
            let inner = header.trim_start_matches('[');
            let table = inner.split(']').next().unwrap_or("").trim();
            skipping = table == name || table.starts_with(&format!("{name}."));
        }
        if !skipping {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

#[test]
fn a_missing_section_is_named() {
    let text = config_text();
    for name in [
        "robot",
        "digitizer",
        "cell",
        "acquisition",
        "gate",
        "output",
    ] {
        let broken = without_section(&text, name);
        assert!(!broken.contains(&format!("\n[{name}]\n")), "{name} removed");
        let e = CellConfig::parse(&broken, Path::new("c.toml")).expect_err(name);
        assert_eq!(e.key(), Some(name), "{e}");
        assert!(
            e.to_string()
                .starts_with(&format!("c.toml: {name}: missing (required)")),
            "{e}"
        );
    }
    // Optional sections.
    for name in ["plan", "recorder"] {
        CellConfig::parse(&without_section(&text, name), Path::new("c.toml"))
            .unwrap_or_else(|e| panic!("without [{name}]: {e}"));
    }
}

#[test]
fn missing_file_is_a_read_error() {
    let e = CellConfig::load(Path::new("/nonexistent/dynreg.toml")).unwrap_err();
    assert!(matches!(e, ConfigError::Read { .. }));
    assert!(
        e.to_string()
            .starts_with("/nonexistent/dynreg.toml: cannot read: "),
        "{e}"
    );
}

#[test]
fn defaults_apply() {
    // theta_offset_deg, sign, xyz_fixed_deg, plan and recorder may be left out.
    let text = config_text()
        .replacen("theta_offset_deg = 90.0\nsign = -1\n", "", 1)
        .replacen(", xyz_fixed_deg = [0.0, 0.0, 0.0] }", " }", 1);
    let plan_start = text.find("[[plan.steps]]").expect("plan in file");
    let acq = text.find("[acquisition]").expect("acquisition in file");
    let text = format!("{}{}", &text[..plan_start], &text[acq..]).replacen("[recorder]\n", "", 1);
    let config = CellConfig::parse(&text, Path::new("x.toml")).expect("parses with defaults");
    assert_eq!(config.robot.dh[1].sign, 1);
    assert_eq!(config.robot.dh[1].theta_offset_deg, 0.0);
    assert_eq!(config.cell.T_D0_M0.xyz_fixed_deg, [0.0; 3]);
    assert!(config.plan.steps.is_empty());
}

/// The shipped cell is usable: every plan step's drill pose at the digitizer's home is
/// reachable by the robot within its limits with a comfortable margin, and the robot's home
/// holds the drill pointing down near the approach pose.
#[test]
#[allow(non_snake_case)]
fn shipped_cell_is_reachable() {
    use dynreg_kinematics::RobotIk;
    let config = CellConfig::load(&config_path()).expect("valid");
    let T_M0_M6 = config
        .digitizer_chain()
        .fk(&config.digitizer_home_rad())
        .expect("fk");
    let T_D0_implant = config.T_D0_M0() * T_M0_M6 * config.T_M6_implant();
    let ik = RobotIk::new(config.robot_chain()).expect("closed-form inverse");
    let home = config.robot_home_rad();
    for step in &config.plan.steps {
        let T_D0_tool = T_D0_implant * step.T_implant_tool();
        // The drill points down (into the jaw).
        let drill = T_D0_tool.rotation * nalgebra::Vector3::z();
        assert!(drill.z < -0.999, "step {}: drill axis {drill:?}", step.name);
        let flange = T_D0_tool * config.T_D6_tool().inverse();
        let sol = ik
            .solve_nearest(&flange, &home)
            .unwrap_or_else(|e| panic!("step {}: {e}", step.name));
        let margin = config.robot_chain().limit_margin_rad(&sol.q).to_degrees();
        assert!(
            margin > 20.0,
            "step {}: only {margin:.1} deg from a limit ({:?})",
            step.name,
            sol.q
        );
    }
    let T_D0_tool_home = config.robot_chain().fk(&home).expect("fk") * config.T_D6_tool();
    let approach = T_D0_implant
        * config
            .plan
            .step("approach")
            .expect("approach")
            .T_implant_tool();
    let gap = (T_D0_tool_home.translation.vector - approach.translation.vector).norm();
    assert!(
        gap < 5.0,
        "robot home is {gap:.1} mm from the approach pose"
    );
    assert!((T_D0_tool_home.rotation * nalgebra::Vector3::z()).z < -0.999);
}

#[test]
fn the_shipped_config_at_250_us_with_only_the_period_changed_is_valid() {
    let text = std::fs::read_to_string(config_path()).expect("config/dynreg.toml");
    let at_250 = text.replacen("period_us = 2000", "period_us = 250", 1);
    assert_ne!(
        at_250, text,
        "the shipped config sets [acquisition] period_us = 2000"
    );
    let config = CellConfig::parse(&at_250, &config_path())
        .unwrap_or_else(|e| panic!("a 250 µs period alone must be a valid cell: {e}"));
    assert_eq!(config.acquisition.period_us, 250);
    assert!(config.wake.window_us <= 250 && config.wake.lead_us <= 250);
}
