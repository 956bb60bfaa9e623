//! `dynreg kin`: forward and inverse kinematics, the effective DH tables and the
//! registration arithmetic, from the cell configuration. Output is JSON (mm, degrees) except
//! `dh` without `--json`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, anyhow, bail};
use dynreg_bb::numbers::{POSE_MEANING, numbers_n};
use dynreg_config::CellConfig;
use dynreg_kinematics::angles::xyz_fixed_from_rotation;
use dynreg_kinematics::denso::pose_to_denso_p;
use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;
use dynreg_kinematics::{Chain, IkSolution, Pose, RobotIk};
use dynreg_registration::registration::Cell;
use serde_json::{Value, json};

/// Which arm of the cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Arm {
    /// The DENSO robot (joint values = DENSO's J1..J6).
    Robot,
    /// The digitizer (joint values = encoder angles).
    Digitizer,
}

impl Arm {
    fn name(self) -> &'static str {
        match self {
            Arm::Robot => "robot",
            Arm::Digitizer => "digitizer",
        }
    }
}

/// `dynreg kin ...`
#[derive(Debug, clap::Subcommand)]
pub enum KinCommand {
    /// Forward kinematics: the last frame (robot wrist frame D6, digitizer tip M6) in the
    /// arm's base, as JSON {"matrix": 4x4 (mm), "xyz_fixed_deg": [rx, ry, rz]}.
    Fk {
        /// The cell configuration.
        #[arg(long, default_value = "config/dynreg.toml")]
        config: PathBuf,
        /// Which arm.
        #[arg(long, value_enum)]
        arm: Arm,
        /// The device's joint values, degrees, comma-separated (sign and offset applied).
        #[arg(
            long,
            allow_hyphen_values = true,
            conflicts_with = "theta_deg",
            required_unless_present = "theta_deg"
        )]
        deg: Option<String>,
        /// Raw DH angles θ, degrees, comma-separated (no sign, no offset).
        #[arg(long, allow_hyphen_values = true)]
        theta_deg: Option<String>,
    },
    /// The effective DH rows forward kinematics uses (a table, or JSON with --json).
    Dh {
        /// The cell configuration.
        #[arg(long, default_value = "config/dynreg.toml")]
        config: PathBuf,
        /// Which arm.
        #[arg(long, value_enum)]
        arm: Arm,
        /// JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// The robot's inverse kinematics for a wrist-frame pose T_D0_D6: every solution and the
    /// chosen one (nearest to --near, or of figure --fig), as JSON.
    Ik {
        /// The cell configuration.
        #[arg(long, default_value = "config/dynreg.toml")]
        config: PathBuf,
        /// x,y,z (mm), rx,ry,rz (X-Y-Z fixed angles, degrees).
        #[arg(long, allow_hyphen_values = true)]
        pose: String,
        /// Joint values (DENSO J, degrees) to choose the nearest solution to; default the
        /// robot's home_deg.
        #[arg(long, allow_hyphen_values = true)]
        near: Option<String>,
        /// DENSO figure to choose (−1 = nearest).
        #[arg(long, allow_hyphen_values = true, default_value_t = -1)]
        fig: i32,
    },
    /// Registration: capture T_implant_tool from the digitizer's and the robot's joints,
    /// then the flange target that keeps it for the digitizer joints now, as JSON.
    Register {
        /// The cell configuration.
        #[arg(long, default_value = "config/dynreg.toml")]
        config: PathBuf,
        /// Digitizer joints at capture, degrees, one per digitizer row.
        #[arg(long, allow_hyphen_values = true)]
        digitizer_deg: String,
        /// Robot joints (DENSO J) at capture, degrees.
        #[arg(long, allow_hyphen_values = true)]
        robot_deg: String,
        /// Digitizer joints now, degrees (default: the capture joints).
        #[arg(long, allow_hyphen_values = true)]
        now_digitizer_deg: Option<String>,
    },
}

pub fn run(command: KinCommand) -> anyhow::Result<ExitCode> {
    let out = match command {
        KinCommand::Fk {
            config,
            arm,
            deg,
            theta_deg,
        } => fk(&config, arm, deg, theta_deg)?,
        KinCommand::Dh { config, arm, json } => {
            let config = load(&config)?;
            let chain = chain(&config, arm);
            if json {
                dh_json(arm, &chain)
            } else {
                write_stdout(&dh_table(arm, &chain))?;
                return Ok(ExitCode::SUCCESS);
            }
        }
        KinCommand::Ik {
            config,
            pose,
            near,
            fig,
        } => ik(&config, &pose, near.as_deref(), fig)?,
        KinCommand::Register {
            config,
            digitizer_deg,
            robot_deg,
            now_digitizer_deg,
        } => register(
            &config,
            &digitizer_deg,
            &robot_deg,
            now_digitizer_deg.as_deref(),
        )?,
    };
    let mut text = String::new();
    json_text(&out, 0, &mut text)?;
    text.push('\n');
    write_stdout(&text)?;
    Ok(ExitCode::SUCCESS)
}

/// Writes to stdout; a closed pipe (`dynreg kin ... | head`) is not an error.
pub(crate) fn write_stdout(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e).context("writing to stdout"),
        _ => Ok(()),
    }
}

/// Pretty JSON that keeps arrays of numbers (joint lists, matrix rows) on one line.
fn json_text(v: &Value, indent: usize, out: &mut String) -> anyhow::Result<()> {
    let pad = |n: usize| "  ".repeat(n);
    match v {
        Value::Array(items) if items.iter().all(|i| !i.is_array() && !i.is_object()) => {
            out.push_str(&serde_json::to_string(v).context("JSON output")?);
        }
        Value::Array(items) => {
            out.push_str("[\n");
            for (k, item) in items.iter().enumerate() {
                out.push_str(&pad(indent + 1));
                json_text(item, indent + 1, out)?;
                out.push_str(if k + 1 < items.len() { ",\n" } else { "\n" });
            }
            out.push_str(&pad(indent));
            out.push(']');
        }
        Value::Object(map) if !map.is_empty() => {
            out.push_str("{\n");
            for (k, (key, item)) in map.iter().enumerate() {
                out.push_str(&pad(indent + 1));
                out.push_str(&serde_json::to_string(key).context("JSON output")?);
                out.push_str(": ");
                json_text(item, indent + 1, out)?;
                out.push_str(if k + 1 < map.len() { ",\n" } else { "\n" });
            }
            out.push_str(&pad(indent));
            out.push('}');
        }
        _ => out.push_str(&serde_json::to_string(v).context("JSON output")?),
    }
    Ok(())
}

fn load(path: &Path) -> anyhow::Result<CellConfig> {
    CellConfig::load(path).map_err(|e| anyhow!("{e}"))
}

fn chain(config: &CellConfig, arm: Arm) -> Chain {
    match arm {
        Arm::Robot => config.robot_chain(),
        Arm::Digitizer => config.digitizer_chain(),
    }
}

/// Rounds to 1e-9 (mm or degrees or matrix elements) and clears −0, so output reads cleanly.
fn clean(v: f64) -> f64 {
    let r = (v * 1e9).round() / 1e9;
    if r == 0.0 { 0.0 } else { r }
}

fn deg(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| clean(x.to_degrees())).collect()
}

/// `{"matrix": 4x4, "xyz_fixed_deg": [...]}` of a pose.
pub(crate) fn pose_json(p: &Pose) -> Value {
    let m = p.to_homogeneous();
    let matrix: Vec<Vec<f64>> = (0..4)
        .map(|i| (0..4).map(|j| clean(m[(i, j)])).collect())
        .collect();
    let a = xyz_fixed_from_rotation(&p.rotation.to_rotation_matrix());
    json!({ "matrix": matrix, "xyz_fixed_deg": deg(&a) })
}

fn fk(
    config: &Path,
    arm: Arm,
    q_deg: Option<String>,
    theta_deg: Option<String>,
) -> anyhow::Result<Value> {
    let config = load(config)?;
    let chain = chain(&config, arm);
    let n = chain.n_joints();
    let what = format!("one per {} joint", arm.name());
    let pose = match (q_deg, theta_deg) {
        (Some(q), None) => {
            let q: Vec<f64> = numbers_n("--deg", &q, n, &what)?
                .iter()
                .map(|d| d.to_radians())
                .collect();
            chain.fk(&q)?
        }
        (None, Some(t)) => {
            let t: Vec<f64> = numbers_n("--theta-deg", &t, n, &what)?
                .iter()
                .map(|d| d.to_radians())
                .collect();
            chain.fk_theta(&t)?
        }
        _ => bail!("give exactly one of --deg and --theta-deg"),
    };
    Ok(pose_json(&pose))
}

fn dh_rows(chain: &Chain) -> Vec<Value> {
    chain
        .rows()
        .iter()
        .map(|r| {
            let mut row = json!({
                "alpha_deg": clean(r.alpha_rad.to_degrees()),
                "a_mm": clean(r.a_mm),
                "d_mm": clean(r.d_mm),
                "theta_offset_deg": clean(r.theta_offset_rad.to_degrees()),
                "sign": r.sign as i32,
            });
            if let Some(b) = r.beta_rad {
                row["beta_deg"] = json!(clean(b.to_degrees()));
            }
            if let Some(l) = r.limits {
                row["min_deg"] = json!(clean(l.min_rad.to_degrees()));
                row["max_deg"] = json!(clean(l.max_rad.to_degrees()));
            }
            row
        })
        .collect()
}

fn dh_json(arm: Arm, chain: &Chain) -> Value {
    json!({ "arm": arm.name(), "rows": dh_rows(chain) })
}

fn dh_table(arm: Arm, chain: &Chain) -> String {
    let mut s = format!(
        "{} DH (Craig modified; theta = sign*q + theta_offset; degrees, mm)\n{:>2} {:>10} {:>10} {:>10} {:>11} {:>4} {:>9} {:>9} {:>9}\n",
        arm.name(),
        "i",
        "alpha_deg",
        "a_mm",
        "d_mm",
        "offset_deg",
        "sign",
        "beta_deg",
        "min_deg",
        "max_deg"
    );
    let opt = |v: Option<f64>| {
        v.map_or_else(
            || "-".to_owned(),
            |x| format!("{:.4}", clean(x.to_degrees())),
        )
    };
    for (i, r) in chain.rows().iter().enumerate() {
        s.push_str(&format!(
            "{:>2} {:>10.4} {:>10.3} {:>10.3} {:>11.4} {:>+4} {:>9} {:>9} {:>9}\n",
            i + 1,
            clean(r.alpha_rad.to_degrees()),
            r.a_mm,
            r.d_mm,
            clean(r.theta_offset_rad.to_degrees()),
            r.sign as i32,
            opt(r.beta_rad),
            opt(r.limits.map(|l| l.min_rad)),
            opt(r.limits.map(|l| l.max_rad)),
        ));
    }
    s
}

fn solution_json(s: &IkSolution) -> Value {
    json!({ "q_deg": deg(&s.q), "fig": s.fig, "within_limits": s.within_limits })
}

fn six(v: &[f64]) -> [f64; 6] {
    let mut a = [0.0; 6];
    for (o, x) in a.iter_mut().zip(v) {
        *o = *x;
    }
    a
}

fn ik(config: &Path, pose: &str, near: Option<&str>, fig: i32) -> anyhow::Result<Value> {
    let config = load(config)?;
    let p = numbers_n("--pose", pose, 6, POSE_MEANING)?;
    let flange = from_translation_xyz_fixed_deg([p[0], p[1], p[2]], [p[3], p[4], p[5]]);
    let near_rad = match near {
        Some(n) => six(&numbers_n("--near", n, 6, "one per robot joint")?
            .iter()
            .map(|d| d.to_radians())
            .collect::<Vec<_>>()),
        None => config.robot_home_rad(),
    };
    let solver = RobotIk::new(config.robot_chain()).map_err(|e| anyhow!("robot chain: {e}"))?;
    let all = solver.solve_all(&flange);
    let chosen = solver
        .solve_fig(&flange, fig, &near_rad)
        .map_err(|e| anyhow!("--pose {pose}: {e}"))?;
    Ok(json!({
        "pose": pose_json(&flange),
        "near_deg": deg(&near_rad),
        "solutions": all.iter().map(solution_json).collect::<Vec<_>>(),
        "chosen": solution_json(&chosen),
    }))
}

#[allow(non_snake_case)]
fn register(
    config: &Path,
    digitizer_deg: &str,
    robot_deg: &str,
    now: Option<&str>,
) -> anyhow::Result<Value> {
    let config = load(config)?;
    let digitizer = config.digitizer_chain();
    let robot = config.robot_chain();
    let n = digitizer.n_joints();
    let per_row = "one per digitizer row";
    let to_rad = |v: Vec<f64>| -> Vec<f64> { v.iter().map(|d| d.to_radians()).collect() };
    let q_capture = to_rad(numbers_n("--digitizer-deg", digitizer_deg, n, per_row)?);
    let q_robot = to_rad(numbers_n(
        "--robot-deg",
        robot_deg,
        6,
        "one per robot joint",
    )?);
    let q_now = match now {
        Some(v) => to_rad(numbers_n("--now-digitizer-deg", v, n, per_row)?),
        None => q_capture.clone(),
    };
    let cell = Cell {
        digitizer,
        T_D0_M0: config.T_D0_M0(),
        T_M6_implant: config.T_M6_implant(),
        T_D6_tool: config.T_D6_tool(),
    };
    let T_D0_D6_actual = robot.fk(&q_robot)?;
    let registration = cell.capture(&q_capture, &T_D0_D6_actual)?;
    let target = cell.flange_target(&registration.T_implant_tool, &q_now)?;
    let solver = RobotIk::new(robot).map_err(|e| anyhow!("robot chain: {e}"))?;
    let mut flange = pose_json(&target);
    match solver.solve_nearest(&target, &six(&q_robot)) {
        Ok(s) => {
            let p = pose_to_denso_p(&target, s.fig);
            flange["denso_p"] = denso_json(&p);
            flange["q_deg"] = json!(deg(&s.q));
            flange["reachable"] = json!(true);
        }
        Err(e) => {
            let p = pose_to_denso_p(&target, dynreg_kinematics::denso::FIG_AUTO);
            flange["denso_p"] = denso_json(&p);
            flange["reachable"] = json!(false);
            flange["ik_error"] = json!(e.to_string());
        }
    }
    Ok(json!({
        "T_D0_implant_at_capture": pose_json(&cell.T_D0_implant(&q_capture)?),
        "T_D0_D6_at_capture": pose_json(&T_D0_D6_actual),
        "T_implant_tool": pose_json(&registration.T_implant_tool),
        "T_D0_implant_now": pose_json(&cell.T_D0_implant(&q_now)?),
        "flange_target": flange,
    }))
}

fn denso_json(p: &dynreg_kinematics::denso::DensoP) -> Value {
    json!({
        "x_mm": clean(p.x_mm), "y_mm": clean(p.y_mm), "z_mm": clean(p.z_mm),
        "rx_deg": clean(p.rx_deg), "ry_deg": clean(p.ry_deg), "rz_deg": clean(p.rz_deg),
        "fig": p.fig,
    })
}
