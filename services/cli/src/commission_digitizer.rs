//! `dynreg commission digitizer`: the MicroScribe's own DH table against the configured one.
//!
//! Opens the arm over HCI as the acquisition does (baud detection, then the arm's strings,
//! its DH table 0xC0 with BETA 0xD3 and its resolutions 0xC6), ends the session, and
//! compares row for row: α, a, d and BETA of each row the arm reports (six), and the encoder
//! resolutions. Signs, θ offsets and limits are the configuration's own (the arm does not
//! report them). On a mismatch it prints the arm's table as `[[digitizer.dh]]` rows.

use std::process::ExitCode;

use anyhow::{anyhow, bail};
use dynreg_config::CellConfig;
use dynreg_config::commissioning::{Item, Part, Reading, digitizer_hash};
use dynreg_config::dh::DhRowConfig;
use dynreg_hci::{ArmDhRow, Microscribe, Timeouts};

use crate::commission::{ConfigArg, finish, item, section};

/// `dynreg commission digitizer`.
#[derive(Debug, clap::Args)]
pub struct DigitizerArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// The serial port (default: `acquisition.microscribe.port`).
    #[arg(long)]
    pub port: Option<String>,
    /// Largest difference of a link length or offset (a, d), mm (the wire's unit is
    /// 0.0254 mm).
    #[arg(long, default_value_t = 0.05)]
    pub tolerance_mm: f64,
    /// Largest difference of a twist or BETA, degrees (the wire's unit is 0.0055 deg).
    #[arg(long, default_value_t = 0.01)]
    pub tolerance_deg: f64,
}

/// Rates tried after the configured one.
const BAUDS: [u32; 5] = [115_200, 57_600, 38_400, 19_200, 9_600];

/// The items: one per row the arm reports, and the resolutions.
pub fn check(
    configured: &[DhRowConfig],
    configured_cpr: &[u32],
    arm: &[ArmDhRow],
    arm_cpr: &[u32],
    tol_mm: f64,
    tol_deg: f64,
) -> Vec<Item> {
    let mut items = Vec::new();
    if configured.len() < arm.len() {
        items.push(item(
            "rows",
            false,
            format!(
                "the arm reports {} rows, digitizer.dh has {}",
                arm.len(),
                configured.len()
            ),
        ));
    }
    for (i, (c, a)) in configured.iter().zip(arm).enumerate() {
        let alpha = a.alpha_rad.to_degrees();
        let beta = a.beta_rad.map_or(0.0, f64::to_degrees);
        let d_alpha = (c.alpha_deg - alpha).abs();
        let d_a = (c.a_mm - a.a_mm).abs();
        let d_d = (c.d_mm - a.d_mm).abs();
        let d_beta = (c.beta_deg.unwrap_or(0.0) - beta).abs();
        let pass = d_alpha <= tol_deg && d_a <= tol_mm && d_d <= tol_mm && d_beta <= tol_deg;
        items.push(item(
            &format!("dh[{i}]"),
            pass,
            format!(
                "arm: alpha {alpha:.4} deg, a {:.4} mm, d {:.4} mm, beta {beta:.4} deg; \
                 configured differs by {d_alpha:.4} deg, {d_a:.4} mm, {d_d:.4} mm, \
                 {d_beta:.4} deg (limits {tol_deg} deg, {tol_mm} mm)",
                a.a_mm, a.d_mm
            ),
        ));
    }
    let n = arm_cpr.len().min(configured_cpr.len());
    items.push(item(
        "counts-per-rev",
        arm_cpr[..n] == configured_cpr[..n],
        format!(
            "arm {:?}, configured {:?}",
            &arm_cpr[..n],
            &configured_cpr[..n]
        ),
    ));
    items
}

/// The arm's rows as `[[digitizer.dh]]` TOML (signs, offsets and limits are not the arm's:
/// keep the configured ones).
fn arm_toml(arm: &[ArmDhRow]) -> String {
    let mut out = String::new();
    for r in arm {
        out.push_str(&format!(
            "[[digitizer.dh]]\nalpha_deg = {:.4}\na_mm = {:.4}\nd_mm = {:.4}\n",
            r.alpha_rad.to_degrees(),
            r.a_mm,
            r.d_mm
        ));
        if let Some(b) = r.beta_rad {
            out.push_str(&format!("beta_deg = {:.4}\n", b.to_degrees()));
        }
        out.push('\n');
    }
    out
}

pub fn run(args: DigitizerArgs) -> anyhow::Result<ExitCode> {
    for (name, v) in [
        ("--tolerance-mm", args.tolerance_mm),
        ("--tolerance-deg", args.tolerance_deg),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name}: expected a positive number, found {v}");
        }
    }
    let cell: CellConfig = args.config.load()?;
    let m = &cell.acquisition.microscribe;
    let port = args
        .port
        .clone()
        .unwrap_or_else(|| m.port.to_string_lossy().into_owned());
    let mut bauds = vec![m.baud];
    bauds.extend(BAUDS.iter().filter(|&&b| b != m.baud));
    println!(
        "commission digitizer: the arm on {port}, configured table {}",
        cell.file().display()
    );
    let arm = Microscribe::connect(&port, &bauds, &Timeouts::default())
        .map_err(|e| anyhow!("cannot open the MicroScribe on {port}: {e}"))?;
    let info = arm.info().clone();
    // The session ends; the arm goes back to baud detection, as the acquisition expects.
    let _ = arm.end();
    let rows = info.dh_rows();
    let cpr = info.counts_per_rev();
    let items = check(
        &cell.digitizer.dh,
        &cell.digitizer.counts_per_rev,
        &rows,
        &cpr,
        args.tolerance_mm,
        args.tolerance_deg,
    );
    let failed = items
        .iter()
        .any(|i| i.verdict != dynreg_config::commissioning::Verdict::Pass);
    let mut readings: Vec<Reading> = rows
        .iter()
        .enumerate()
        .map(|(i, r)| Reading {
            name: format!("dh[{i}]"),
            values: vec![
                r.alpha_rad.to_degrees(),
                r.a_mm,
                r.d_mm,
                r.beta_rad.map_or(0.0, f64::to_degrees),
            ],
        })
        .collect();
    readings.push(Reading {
        name: "counts_per_rev".into(),
        values: cpr.iter().map(|&c| f64::from(c)).collect(),
    });
    let device = format!(
        "{} {} {} firmware {} on {port} at {} baud",
        info.product_name.trim(),
        info.model_name.trim(),
        info.serial_number.trim(),
        info.firmware_version.trim(),
        info.baud
    );
    let s = section(&cell, digitizer_hash(&cell), device, readings, items);
    if failed {
        println!(
            "the arm's own table (alpha, a, d, beta; keep the configured sign, \
             theta_offset_deg and limits):\n{}",
            arm_toml(&rows)
        );
    }
    finish(&cell, Part::Digitizer, s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_config::commissioning::Verdict;

    fn row(alpha: f64, a: f64, d: f64, beta: Option<f64>) -> DhRowConfig {
        DhRowConfig {
            alpha_deg: alpha,
            a_mm: a,
            d_mm: d,
            theta_offset_deg: 0.0,
            sign: 1,
            beta_deg: beta,
            min_deg: None,
            max_deg: None,
        }
    }

    fn arm_row(c: &DhRowConfig) -> ArmDhRow {
        ArmDhRow {
            alpha_rad: c.alpha_deg.to_radians(),
            a_mm: c.a_mm,
            d_mm: c.d_mm,
            beta_rad: c.beta_deg.map(f64::to_radians),
        }
    }

    #[test]
    fn rows_are_compared_within_the_tolerances() {
        let cfg = vec![
            row(0.0, 0.0, 210.82, None),
            row(89.94, 24.38, -22.30, None),
            row(-0.04, 260.5, -0.08, Some(0.0165)),
        ];
        let arm: Vec<ArmDhRow> = cfg.iter().map(arm_row).collect();
        let items = check(&cfg, &[16384; 3], &arm, &[16384; 3], 0.05, 0.01);
        assert!(
            items.iter().all(|i| i.verdict == Verdict::Pass),
            "{items:#?}"
        );
        let mut off = arm.clone();
        off[2].a_mm += 1.0;
        let items = check(&cfg, &[16384; 3], &off, &[16384; 3], 0.05, 0.01);
        let failed: Vec<&str> = items
            .iter()
            .filter(|i| i.verdict == Verdict::Fail)
            .map(|i| i.name.as_str())
            .collect();
        assert_eq!(failed, vec!["dh[2]"]);
        let items = check(&cfg, &[16384; 3], &arm, &[16384, 8192, 16384], 0.05, 0.01);
        assert_eq!(items.last().unwrap().verdict, Verdict::Fail);
    }
}
