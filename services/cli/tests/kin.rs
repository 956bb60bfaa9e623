//! `dynreg kin` and `dynreg config check`, run as the built binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn config() -> String {
    root().join("config/dynreg.toml").display().to_string()
}

fn dynreg(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args(args)
        .output()
        .expect("run dynreg")
}

fn ok_json(args: &[&str]) -> Value {
    let out = dynreg(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{args:?}: {e}: {}", String::from_utf8_lossy(&out.stdout)))
}

fn err_line(args: &[&str]) -> String {
    let out = dynreg(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    stderr.trim_end().to_owned()
}

fn translation(v: &Value) -> [f64; 3] {
    let m = &v["matrix"];
    [0, 1, 2].map(|i| m[i][3].as_f64().expect("number"))
}

fn matrix(v: &Value) -> [[f64; 4]; 4] {
    let m = &v["matrix"];
    [0, 1, 2, 3].map(|i| [0, 1, 2, 3].map(|j| m[i][j].as_f64().expect("number")))
}

#[test]
fn fk_at_theta_zero_is_the_papers_pose() {
    let c = config();
    let theta = ok_json(&[
        "kin",
        "fk",
        "--config",
        &c,
        "--arm",
        "robot",
        "--theta-deg",
        "0,0,0,0,0,0",
    ]);
    assert_eq!(translation(&theta), [600.0, 0.0, 1065.0]);
    assert_eq!(theta["xyz_fixed_deg"], serde_json::json!([0.0, 0.0, 0.0]));
    let denso = ok_json(&[
        "kin",
        "fk",
        "--config",
        &c,
        "--arm",
        "robot",
        "--deg",
        "0,90,-90,0,0,0",
    ]);
    assert_eq!(translation(&denso), [600.0, 0.0, 1065.0]);
    assert_eq!(matrix(&denso)[3], [0.0, 0.0, 0.0, 1.0]);
}

#[test]
fn fk_matches_the_papers_second_check_and_the_library() {
    // docs/frames.md ("The robot chain"): θ = (10, 20, 30, 40, 50, 60)° gives this pose.
    let c = config();
    let v = ok_json(&[
        "kin",
        "fk",
        "--config",
        &c,
        "--arm",
        "robot",
        "--theta-deg",
        "10,20,30,40,50,60",
    ]);
    let t = translation(&v);
    for (got, want) in t.iter().zip([150.079955, 26.463145, 955.490720]) {
        assert!((got - want).abs() < 1e-5, "{t:?}");
    }
    let a: Vec<f64> = v["xyz_fixed_deg"]
        .as_array()
        .expect("angles")
        .iter()
        .map(|x| x.as_f64().expect("f64"))
        .collect();
    for (got, want) in a.iter().zip([-92.083659, -0.479531, 129.537598]) {
        assert!((got - want).abs() < 1e-5, "{a:?}");
    }
    // The same through the library, for both arms and an arbitrary joint vector.
    let config = dynreg_config::CellConfig::load(Path::new(&c)).expect("config");
    for (arm, chain, q) in [
        (
            "robot",
            config.robot_chain(),
            vec![12.5, 40.0, 100.0, -30.0, 45.0, 170.0],
        ),
        (
            "digitizer",
            config.digitizer_chain(),
            vec![170.0, 70.0, -40.0, 10.0, -35.0, 0.0],
        ),
    ] {
        let list: Vec<String> = q.iter().map(|x| x.to_string()).collect();
        let v = ok_json(&[
            "kin",
            "fk",
            "--config",
            &c,
            "--arm",
            arm,
            "--deg",
            &list.join(","),
        ]);
        let rad: Vec<f64> = q.iter().map(|d: &f64| d.to_radians()).collect();
        let want = chain.fk(&rad).expect("fk").to_homogeneous();
        let got = matrix(&v);
        for i in 0..4 {
            for j in 0..4 {
                assert!((got[i][j] - want[(i, j)]).abs() < 1e-8, "{arm} [{i}][{j}]");
            }
        }
    }
}

#[test]
fn dh_prints_the_effective_rows() {
    let c = config();
    let v = ok_json(&["kin", "dh", "--config", &c, "--arm", "robot", "--json"]);
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 6);
    assert_eq!(rows[1]["sign"], -1);
    assert_eq!(rows[1]["theta_offset_deg"], 90.0);
    assert_eq!(rows[3]["d_mm"], 590.0);
    assert!(rows[0].get("beta_deg").is_none());
    let d = ok_json(&["kin", "dh", "--config", &c, "--arm", "digitizer", "--json"]);
    assert_eq!(d["rows"][2]["beta_deg"], 0.0165);
    let out = dynreg(&["kin", "dh", "--config", &c, "--arm", "robot"]);
    assert!(out.status.success());
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("alpha_deg") && table.lines().count() == 8,
        "{table}"
    );
}

#[test]
fn ik_round_trips_fk_and_names_unreachable_poses() {
    let c = config();
    let fk = ok_json(&[
        "kin",
        "fk",
        "--config",
        &c,
        "--arm",
        "robot",
        "--deg",
        "10,35,110,20,40,-30",
    ]);
    let t = translation(&fk);
    let a: Vec<f64> = fk["xyz_fixed_deg"]
        .as_array()
        .expect("a")
        .iter()
        .map(|x| x.as_f64().expect("f"))
        .collect();
    let pose = format!("{},{},{},{},{},{}", t[0], t[1], t[2], a[0], a[1], a[2]);
    let ik = ok_json(&[
        "kin",
        "ik",
        "--config",
        &c,
        "--pose",
        &pose,
        "--near",
        "0,30,100,0,30,0",
    ]);
    let chosen: Vec<f64> = ik["chosen"]["q_deg"]
        .as_array()
        .expect("q")
        .iter()
        .map(|x| x.as_f64().expect("f"))
        .collect();
    for (got, want) in chosen.iter().zip([10.0, 35.0, 110.0, 20.0, 40.0, -30.0]) {
        assert!((got - want).abs() < 1e-6, "{chosen:?}");
    }
    assert_eq!(ik["chosen"]["within_limits"], true);
    assert!(ik["solutions"].as_array().expect("all").len() >= 2);
    let e = err_line(&["kin", "ik", "--config", &c, "--pose", "5000,0,0,0,0,0"]);
    assert!(
        e.starts_with("dynreg: error: --pose 5000,0,0,0,0,0: pose unreachable"),
        "{e}"
    );
}

#[test]
fn register_keeps_the_relation() {
    let c = config();
    let home_d = "180,75,-35,0,-40,0";
    let home_r = "0,30,125,0,25,0";
    // Unmoved jaw: the flange target is the robot's own pose.
    let v = ok_json(&[
        "kin",
        "register",
        "--config",
        &c,
        "--digitizer-deg",
        home_d,
        "--robot-deg",
        home_r,
    ]);
    let target = matrix(&v["flange_target"]);
    let actual = matrix(&v["T_D0_D6_at_capture"]);
    for i in 0..4 {
        for j in 0..4 {
            assert!((target[i][j] - actual[i][j]).abs() < 1e-6);
        }
    }
    assert_eq!(v["flange_target"]["reachable"], true);
    let q: Vec<f64> = v["flange_target"]["q_deg"]
        .as_array()
        .expect("q")
        .iter()
        .map(|x| x.as_f64().expect("f"))
        .collect();
    for (got, want) in q.iter().zip([0.0, 30.0, 125.0, 0.0, 25.0, 0.0]) {
        assert!((got - want).abs() < 1e-6, "{q:?}");
    }
    // Moved jaw: the flange moves by the implant's motion (a translation here: joint 1 of
    // the digitizer turned moves the implant about M0's z axis, so compare through T_implant_tool).
    let moved = ok_json(&[
        "kin",
        "register",
        "--config",
        &c,
        "--digitizer-deg",
        home_d,
        "--robot-deg",
        home_r,
        "--now-digitizer-deg",
        "178,76,-36,0,-40,0",
    ]);
    assert_eq!(moved["T_implant_tool"], v["T_implant_tool"]);
    let before = translation(&v["flange_target"]);
    let after = translation(&moved["flange_target"]);
    let d_implant: Vec<f64> = (0..3)
        .map(|i| {
            translation(&moved["T_D0_implant_now"])[i] - translation(&v["T_D0_implant_now"])[i]
        })
        .collect();
    assert!(d_implant.iter().any(|d| d.abs() > 1.0), "the implant moved");
    assert!(
        (0..3).any(|i| (after[i] - before[i]).abs() > 1.0),
        "the flange target moved"
    );
    assert!(
        moved["flange_target"]["denso_p"]["fig"]
            .as_i64()
            .expect("fig")
            >= 0
    );
}

#[test]
fn bad_joint_arguments_are_one_clear_line() {
    let c = config();
    let e = err_line(&[
        "kin",
        "fk",
        "--config",
        &c,
        "--arm",
        "robot",
        "--deg",
        "0,90,-90,0,0",
    ]);
    assert_eq!(
        e,
        "dynreg: error: --deg: expected 6 comma-separated values (one per robot joint), got 5"
    );
    let e = err_line(&[
        "kin",
        "fk",
        "--config",
        &c,
        "--arm",
        "digitizer",
        "--deg",
        "0,1,2,x,4,5",
    ]);
    assert_eq!(e, "dynreg: error: --deg: value 4 `x` is not a number");
    let e = err_line(&[
        "kin",
        "fk",
        "--config",
        &c,
        "--arm",
        "robot",
        "--theta-deg",
        "0,0,NaN,0,0,0",
    ]);
    assert_eq!(e, "dynreg: error: --theta-deg: value 3 is not finite (NaN)");
    let e = err_line(&[
        "kin",
        "register",
        "--config",
        &c,
        "--digitizer-deg",
        "0,0,0,0,0,0",
        "--robot-deg",
        "0,0,0",
    ]);
    assert_eq!(
        e,
        "dynreg: error: --robot-deg: expected 6 comma-separated values (one per robot joint), got 3"
    );
    let e = err_line(&[
        "kin",
        "ik",
        "--config",
        &c,
        "--pose",
        "1,2,3",
        "--near",
        "0,0,0,0,0,0",
    ]);
    assert!(
        e.contains("--pose: expected 6 comma-separated values"),
        "{e}"
    );
}

#[test]
fn config_check_ok_and_broken() {
    let c = config();
    let out = dynreg(&["config", "check", &c]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.starts_with(&format!("ok: {c}\n")), "{stdout}");
    assert!(
        stdout.contains("robot: DENSO VM-60B1, 6 joints"),
        "{stdout}"
    );
    assert!(stdout.contains("5 encoders"), "{stdout}");

    let dir = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(&c).expect("config");
    let broken = dir.path().join("broken.toml");
    std::fs::write(
        &broken,
        text.replacen("sign = -1\nmin_deg = -80.0", "sign = 3\nmin_deg = -80.0", 1),
    )
    .expect("write");
    let b = broken.display().to_string();
    let e = err_line(&["config", "check", &b]);
    assert_eq!(
        e,
        format!("dynreg: error: {b}: robot.dh[2].sign: expected 1 or -1, found 3")
    );
    assert!(dynreg(&["config", "check", &b]).stdout.is_empty());

    // The profile named by a sim config is checked too (relative to the config's folder).
    let missing = dir.path().join("sim.toml");
    std::fs::write(&missing, &text).expect("write");
    let e = err_line(&["config", "check", &missing.display().to_string()]);
    assert!(e.contains("profiles/still.toml: cannot read"), "{e}");

    let e = err_line(&["config", "check", "/nonexistent.toml"]);
    assert!(
        e.starts_with("dynreg: error: /nonexistent.toml: cannot read: "),
        "{e}"
    );
}
