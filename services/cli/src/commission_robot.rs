//! `dynreg commission robot`: the controller's joints and P against the configured table.
//!
//! Read-only: `Service_Start`, `Controller_Connect`, `Controller_GetRobot`,
//! `Robot_GetVariable(@CURRENT_ANGLE / @CURRENT_POSITION)`, `Variable_GetValue` twice each,
//! the releases, `Controller_Disconnect`, `Service_Stop`. No motor, no TakeArm, no slave
//! mode, no variable written, no motion. Whatever program the controller runs goes on.
//!
//! The items ([`check`]): the arm was still while read; the joints are within the configured
//! limits; FK(joints) of the configured table is within `--tolerance-mm` of P's position and
//! `--tolerance-deg` of P's rotation read with dynreg's P angle convention; the FIG dynreg
//! computes for the joints equals the controller's; and the pose is informative: a wrong
//! sign of any joint, or the other P angle convention, would move the comparison by more
//! than four tolerances (a joint at 0°, or a pose with one non-zero angle, proves nothing).

use std::net::ToSocketAddrs;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, anyhow, bail};
use dynreg_bcap::{Client, ClientOptions, Handle, Transport};
use dynreg_config::CellConfig;
use dynreg_config::commissioning::{Item, Part, Reading, robot_hash};
use dynreg_config::output::OutputTransport;
use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::{
    AngleConvention, DENSO_P_ANGLE_CONVENTION, DensoP, rotation_from_angles,
};
use dynreg_kinematics::ik::{FIG_BELOW, FIG_FLIP, FIG_RIGHTY, RobotIk};
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};
use nalgebra::{Translation3, UnitQuaternion};

use crate::commission::{ConfigArg, finish, item, section};

/// `dynreg commission robot`.
#[derive(Debug, clap::Args)]
pub struct RobotArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Largest distance between FK(joints) and P's position, mm.
    #[arg(long, default_value_t = 1.0)]
    pub tolerance_mm: f64,
    /// Largest angle between FK(joints) and P's rotation, degrees.
    #[arg(long, default_value_t = 0.5)]
    pub tolerance_deg: f64,
}

/// Joint readings farther apart than this (degrees) mean the arm moved during the check.
pub const STILL_DEG: f64 = 0.01;
/// P readings farther apart than this (mm) mean the arm moved during the check.
pub const STILL_MM: f64 = 0.05;
/// A pose is informative when a wrong sign / the other convention would move the
/// comparison by more than this many tolerances.
pub const INFORMATIVE_FACTOR: f64 = 4.0;

/// What was read from the controller: joints (degrees, J1..J6) and P, twice each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotReading {
    /// `@CURRENT_ANGLE`, first read.
    pub joints_deg: [f64; 6],
    /// `@CURRENT_POSITION`, first read.
    pub p: DensoP,
    /// `@CURRENT_ANGLE`, second read.
    pub joints_again_deg: [f64; 6],
    /// `@CURRENT_POSITION`, second read.
    pub p_again: DensoP,
}

fn rad(q_deg: &[f64; 6]) -> [f64; 6] {
    q_deg.map(f64::to_radians)
}

fn p_pose(p: &DensoP, convention: AngleConvention) -> Pose {
    let r = rotation_from_angles(
        [
            p.rx_deg.to_radians(),
            p.ry_deg.to_radians(),
            p.rz_deg.to_radians(),
        ],
        convention,
    );
    Pose::from_parts(
        Translation3::new(p.x_mm, p.y_mm, p.z_mm),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

fn other(c: AngleConvention) -> AngleConvention {
    match c {
        AngleConvention::XyzFixed => AngleConvention::ZyxFixed,
        AngleConvention::ZyxFixed => AngleConvention::XyzFixed,
    }
}

fn fig_text(fig: i32) -> String {
    if fig < 0 {
        return format!("{fig} (automatic)");
    }
    format!(
        "{fig} ({}, {}, {})",
        if fig & FIG_RIGHTY != 0 {
            "RIGHTY"
        } else {
            "LEFTY"
        },
        if fig & FIG_BELOW != 0 {
            "BELOW"
        } else {
            "ABOVE"
        },
        if fig & FIG_FLIP != 0 {
            "FLIP"
        } else {
            "NONFLIP"
        },
    )
}

fn xyz(p: &Pose) -> String {
    let t = p.translation.vector;
    format!("({:.3}, {:.3}, {:.3})", t[0], t[1], t[2])
}

/// The joints that, with the other sign, would make FK(joints) match P (a diagnosis).
fn flipped_matches(ik: &RobotIk, q: &[f64; 6], p: &Pose, tol_mm: f64, tol_rad: f64) -> Vec<usize> {
    (0..6)
        .filter(|&i| {
            let mut f = *q;
            f[i] = -f[i];
            ik.chain().fk(&f).is_ok_and(|fk| {
                translation_distance_mm(&fk, p) <= tol_mm
                    && rotation_distance_rad(&fk, p) <= tol_rad
            })
        })
        .collect()
}

/// The items of the check, in order.
pub fn check(ik: &RobotIk, r: &RobotReading, tol_mm: f64, tol_deg: f64) -> Vec<Item> {
    let tol_rad = tol_deg.to_radians();
    let mut items = Vec::new();
    let q = rad(&r.joints_deg);

    // The arm was still.
    let dq = r
        .joints_deg
        .iter()
        .zip(&r.joints_again_deg)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let dp = translation_distance_mm(
        &p_pose(&r.p, DENSO_P_ANGLE_CONVENTION),
        &p_pose(&r.p_again, DENSO_P_ANGLE_CONVENTION),
    );
    items.push(item(
        "still",
        dq <= STILL_DEG && dp <= STILL_MM,
        format!(
            "joints moved {dq:.4} deg, P {dp:.4} mm between two reads (limits {STILL_DEG} deg, \
             {STILL_MM} mm): stop the arm and run again if not"
        ),
    ));

    // Within the configured limits.
    let limits = ik.chain().check_limits(&q);
    items.push(item(
        "joint-limits",
        limits.is_ok(),
        match &limits {
            Ok(()) => format!(
                "J = {:?} deg within robot.dh's limits",
                r.joints_deg.map(|v| (v * 1000.0).round() / 1000.0)
            ),
            Err(e) => format!("{e}: the limits or the joint mapping of robot.dh are wrong"),
        },
    ));

    let fk = match ik.chain().fk(&q) {
        Ok(p) => p,
        Err(e) => {
            items.push(item("position", false, format!("FK of the joints: {e}")));
            return items;
        }
    };
    let p = p_pose(&r.p, DENSO_P_ANGLE_CONVENTION);
    let flips = flipped_matches(ik, &q, &p, tol_mm, tol_rad);
    let flip_hint = if flips.is_empty() {
        String::new()
    } else {
        let names: Vec<String> = flips.iter().map(|i| format!("J{}", i + 1)).collect();
        let rows: Vec<String> = flips
            .iter()
            .map(|i| format!("robot.dh[{i}].sign"))
            .collect();
        format!(
            "; with {} of the other sign FK matches P: check {}",
            names.join(", "),
            rows.join(", ")
        )
    };

    // Position.
    let d_mm = translation_distance_mm(&fk, &p);
    items.push(item(
        "position",
        d_mm <= tol_mm,
        format!(
            "FK(joints) {} is {d_mm:.3} mm from P {} (limit {tol_mm} mm){}",
            xyz(&fk),
            xyz(&p),
            if d_mm > tol_mm {
                flip_hint.as_str()
            } else {
                ""
            }
        ),
    ));

    // Orientation, in dynreg's convention; the other one named when it would match.
    let d_rad = rotation_distance_rad(&fk, &p);
    let alt = other(DENSO_P_ANGLE_CONVENTION);
    let d_alt = rotation_distance_rad(&fk, &p_pose(&r.p, alt));
    let mut detail = format!(
        "FK(joints) is {:.3} deg from P's rotation (RX, RY, RZ) = ({:.3}, {:.3}, {:.3}) read as \
         {DENSO_P_ANGLE_CONVENTION:?} (limit {tol_deg} deg)",
        d_rad.to_degrees(),
        r.p.rx_deg,
        r.p.ry_deg,
        r.p.rz_deg
    );
    if d_rad > tol_rad {
        if d_alt <= tol_rad {
            detail.push_str(&format!(
                "; read as {alt:?} it is {:.3} deg: the controller composes P's angles the other \
                 way (DENSO_P_ANGLE_CONVENTION, services/kinematics/src/denso.rs)",
                d_alt.to_degrees()
            ));
        }
        detail.push_str(&flip_hint);
    }
    items.push(item("orientation", d_rad <= tol_rad, detail));

    // FIG.
    let fig = ik.fig_of(&q);
    items.push(item(
        "fig",
        r.p.fig >= 0 && fig == r.p.fig,
        format!(
            "dynreg computes FIG {} for the joints, the controller reports {}",
            fig_text(fig),
            fig_text(r.p.fig)
        ),
    ));

    // The pose tells a wrong sign apart.
    let blind: Vec<String> = (0..6)
        .filter(|&i| {
            let mut f = q;
            f[i] = -f[i];
            match ik.chain().fk(&f) {
                Ok(other) => {
                    translation_distance_mm(&other, &fk) <= INFORMATIVE_FACTOR * tol_mm
                        && rotation_distance_rad(&other, &fk) <= INFORMATIVE_FACTOR * tol_rad
                }
                Err(_) => true,
            }
        })
        .map(|i| format!("J{} = {:.2}", i + 1, r.joints_deg[i]))
        .collect();
    items.push(item(
        "informative-joints",
        blind.is_empty(),
        if blind.is_empty() {
            format!(
                "a wrong sign of any joint would move FK by more than {INFORMATIVE_FACTOR} \
                 tolerances"
            )
        } else {
            format!(
                "a wrong sign of {} deg would not show at this pose: jog each joint well away \
                 from 0 (10 deg or more) and run again",
                blind.join(", ")
            )
        },
    ));

    // The pose tells the angle conventions apart.
    let conv = rotation_distance_rad(&p, &p_pose(&r.p, alt));
    items.push(item(
        "informative-angles",
        conv > INFORMATIVE_FACTOR * tol_rad,
        format!(
            "P's angles read as {DENSO_P_ANGLE_CONVENTION:?} or {alt:?} differ by {:.2} deg \
             (needed > {:.2}){}",
            conv.to_degrees(),
            INFORMATIVE_FACTOR * tol_deg,
            if conv > INFORMATIVE_FACTOR * tol_rad {
                ""
            } else {
                ": jog so that at least two of RX, RY, RZ are well away from 0 and 180"
            }
        ),
    ));
    items
}

/// `@CURRENT_ANGLE`: J1..J6, degrees (6 or more finite values).
fn read_joints(c: &mut Client, h: Handle) -> anyhow::Result<[f64; 6]> {
    let v = c.variable_get_value(h).context("@CURRENT_ANGLE")?;
    let vals = v
        .as_f64_vec()
        .ok_or_else(|| anyhow!("@CURRENT_ANGLE: not a number array: {v:?}"))?;
    if vals.len() < 6 || vals.iter().take(6).any(|x| !x.is_finite()) {
        bail!("@CURRENT_ANGLE: expected 6 or more finite values, got {vals:?}");
    }
    Ok(std::array::from_fn(|i| vals[i]))
}

/// `@CURRENT_POSITION`: X, Y, Z, RX, RY, RZ and FIG (−1 when absent).
fn read_p(c: &mut Client, h: Handle) -> anyhow::Result<DensoP> {
    let v = c.variable_get_value(h).context("@CURRENT_POSITION")?;
    let vals = v
        .as_f64_vec()
        .ok_or_else(|| anyhow!("@CURRENT_POSITION: not a number array: {v:?}"))?;
    if vals.len() < 6 || vals.iter().take(7).any(|x| !x.is_finite()) {
        bail!("@CURRENT_POSITION: expected 6 or 7 finite values, got {vals:?}");
    }
    Ok(DensoP {
        x_mm: vals[0],
        y_mm: vals[1],
        z_mm: vals[2],
        rx_deg: vals[3],
        ry_deg: vals[4],
        rz_deg: vals[5],
        fig: vals.get(6).map_or(-1, |f| f.round() as i32),
    })
}

/// Connects, reads joints and P twice each, and leaves; nothing is written.
pub fn read(cell: &CellConfig) -> anyhow::Result<RobotReading> {
    let o = &cell.output;
    let addr = o
        .address
        .to_socket_addrs()
        .with_context(|| format!("output.address {}", o.address))?
        .next()
        .ok_or_else(|| anyhow!("output.address {}: no address", o.address))?;
    let timeout = Duration::from_millis(u64::from(o.timeout_ms)).max(Duration::from_millis(500));
    let opts = ClientOptions {
        transport: match o.transport {
            OutputTransport::Tcp => Transport::Tcp,
            OutputTransport::Udp => Transport::Udp,
        },
        timeout,
        connect_timeout: timeout.max(Duration::from_secs(1)),
        udp_tries: o.udp_tries,
        ..ClientOptions::default()
    };
    let mut c = Client::connect(addr, opts).with_context(|| format!("connect {addr}"))?;
    c.service_start("").context("Service_Start")?;
    let hc = c
        .controller_connect("", &o.provider, &o.machine, &o.connect_option)
        .context("Controller_Connect")?;
    let result = (|| -> anyhow::Result<RobotReading> {
        let hr = c
            .controller_get_robot(hc, &o.robot, "")
            .context("Controller_GetRobot")?;
        let hj = c
            .robot_get_variable(hr, "@CURRENT_ANGLE", "")
            .context("Robot_GetVariable(@CURRENT_ANGLE)")?;
        let hp = c
            .robot_get_variable(hr, "@CURRENT_POSITION", "")
            .context("Robot_GetVariable(@CURRENT_POSITION)")?;
        let j1 = read_joints(&mut c, hj)?;
        let p1 = read_p(&mut c, hp)?;
        let j2 = read_joints(&mut c, hj)?;
        let p2 = read_p(&mut c, hp)?;
        let _ = c.variable_release(hj);
        let _ = c.variable_release(hp);
        let _ = c.robot_release(hr);
        Ok(RobotReading {
            joints_deg: j1,
            p: p1,
            joints_again_deg: j2,
            p_again: p2,
        })
    })();
    let _ = c.controller_disconnect(hc);
    let _ = c.service_stop();
    result
}

pub fn run(args: RobotArgs) -> anyhow::Result<ExitCode> {
    for (name, v) in [
        ("--tolerance-mm", args.tolerance_mm),
        ("--tolerance-deg", args.tolerance_deg),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name}: expected a positive number, found {v}");
        }
    }
    let cell = args.config.load()?;
    let ik = RobotIk::new(cell.robot_chain()).map_err(|e| anyhow!("robot.dh: {e}"))?;
    let o = &cell.output;
    println!(
        "commission robot: {} at {} ({:?}, {}), configured table {}",
        cell.robot.name,
        o.address,
        o.transport,
        o.provider,
        cell.file().display()
    );
    let r = read(&cell)?;
    let items = check(&ik, &r, args.tolerance_mm, args.tolerance_deg);
    let readings = vec![
        Reading {
            name: "joints_deg".into(),
            values: r.joints_deg.to_vec(),
        },
        Reading {
            name: "p".into(),
            values: r.p.to_array().to_vec(),
        },
        Reading {
            name: "joints_again_deg".into(),
            values: r.joints_again_deg.to_vec(),
        },
        Reading {
            name: "p_again".into(),
            values: r.p_again.to_array().to_vec(),
        },
    ];
    let device = format!(
        "{} ({:?}, provider {}, robot {})",
        o.address, o.transport, o.provider, o.robot
    );
    let s = section(&cell, robot_hash(&cell), device, readings, items);
    finish(&cell, Part::Robot, s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_config::commissioning::Verdict;
    use dynreg_kinematics::denso::{angles_from_rotation, pose_to_denso_p};

    fn ik() -> RobotIk {
        RobotIk::new(dynreg_testkit::chains::denso_chain()).unwrap()
    }

    /// What a controller with this chain reports at `q_deg`, one joint flipped and P in
    /// `convention`.
    fn reading(q_deg: [f64; 6], flip: Option<usize>, convention: AngleConvention) -> RobotReading {
        let ik = ik();
        let q = rad(&q_deg);
        let pose = ik.chain().fk(&q).unwrap();
        let mut p = pose_to_denso_p(&pose, ik.fig_of(&q));
        let a = angles_from_rotation(&pose.rotation.to_rotation_matrix(), convention);
        p.rx_deg = a[0].to_degrees();
        p.ry_deg = a[1].to_degrees();
        p.rz_deg = a[2].to_degrees();
        let mut j = q_deg;
        if let Some(i) = flip {
            j[i] = -j[i];
        }
        RobotReading {
            joints_deg: j,
            p,
            joints_again_deg: j,
            p_again: p,
        }
    }

    const POSE: [f64; 6] = [15.0, 20.0, 110.0, 25.0, 40.0, 30.0];

    fn failed(items: &[Item]) -> Vec<&str> {
        items
            .iter()
            .filter(|i| i.verdict == Verdict::Fail)
            .map(|i| i.name.as_str())
            .collect()
    }

    #[test]
    fn a_controller_that_agrees_passes_at_an_informative_pose() {
        let items = check(
            &ik(),
            &reading(POSE, None, DENSO_P_ANGLE_CONVENTION),
            1.0,
            0.5,
        );
        assert!(failed(&items).is_empty(), "{items:#?}");
    }

    #[test]
    fn a_flipped_joint_fails_and_is_named() {
        for j in 0..6 {
            let items = check(
                &ik(),
                &reading(POSE, Some(j), DENSO_P_ANGLE_CONVENTION),
                1.0,
                0.5,
            );
            let f = failed(&items);
            assert!(
                f.contains(&"orientation") || f.contains(&"position"),
                "J{}: {items:#?}",
                j + 1
            );
            let name = format!("J{}", j + 1);
            assert!(
                items
                    .iter()
                    .any(|i| i.detail.contains(&format!("with {name} of the other sign"))),
                "{name}: {items:#?}"
            );
        }
        // J5's sign is the FLIP bit.
        let items = check(
            &ik(),
            &reading(POSE, Some(4), DENSO_P_ANGLE_CONVENTION),
            1.0,
            0.5,
        );
        assert!(failed(&items).contains(&"fig"), "{items:#?}");
    }

    #[test]
    fn the_other_angle_convention_fails_and_is_named() {
        let items = check(
            &ik(),
            &reading(POSE, None, other(DENSO_P_ANGLE_CONVENTION)),
            1.0,
            0.5,
        );
        assert_eq!(failed(&items), vec!["orientation"], "{items:#?}");
        assert!(
            items[3]
                .detail
                .contains("composes P's angles the other way")
        );
    }

    #[test]
    fn an_uninformative_pose_fails() {
        // The shipped home: J1 = J4 = J6 = 0 and the drill straight down.
        let items = check(
            &ik(),
            &reading(
                [0.0, 30.0, 125.0, 0.0, 25.0, 0.0],
                None,
                DENSO_P_ANGLE_CONVENTION,
            ),
            1.0,
            0.5,
        );
        let f = failed(&items);
        assert!(f.contains(&"informative-joints"), "{items:#?}");
        let joints = items
            .iter()
            .find(|i| i.name == "informative-joints")
            .unwrap();
        assert!(joints.detail.contains("J1") && joints.detail.contains("J4"));
    }

    #[test]
    fn a_moving_arm_fails_still() {
        let mut r = reading(POSE, None, DENSO_P_ANGLE_CONVENTION);
        r.joints_again_deg[1] += 0.5;
        assert!(failed(&check(&ik(), &r, 1.0, 0.5)).contains(&"still"));
    }
}
