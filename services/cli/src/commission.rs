//! `dynreg commission robot|digitizer|show`: the first bench day's check that the configured
//! kinematics agree with the devices (docs/commissioning.md).
//!
//! - `robot` connects to the controller read-only, reads its joints (`@CURRENT_ANGLE`) and
//!   its P (`@CURRENT_POSITION`), and compares FK(joints) of the configured table with P
//!   (position, orientation in dynreg's P angle convention) and the FIG dynreg computes with
//!   the controller's ([`crate::commission_robot`]);
//! - `digitizer` reads the MicroScribe's own DH table over HCI and compares it with the
//!   configured one ([`crate::commission_digitizer`]);
//! - `show` prints the record and whether the configured cell may be armed.
//!
//! Each prints a verdict per item, writes its section of the record atomically (the gate
//! reads it before arming a real controller) and exits 1 when anything failed.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::anyhow;
use dynreg_config::CellConfig;
use dynreg_config::commissioning::{
    self, ArmPermit, FORMAT, Item, Part, Reading, Record, Section, Verdict,
};

use crate::{commission_digitizer, commission_robot};

/// `dynreg commission ...`
#[derive(Debug, clap::Subcommand)]
pub enum CommissionCommand {
    /// Read the controller's joints and P (read-only: no motor, no TakeArm, no write) and
    /// compare them with the configured robot table, the P angle convention and the FIG.
    Robot(commission_robot::RobotArgs),
    /// Read the MicroScribe's own DH table over HCI and compare it with the configured one.
    Digitizer(commission_digitizer::DigitizerArgs),
    /// Print the commissioning record and whether the configured cell may be armed.
    Show(ShowArgs),
}

/// The configuration every commissioning command reads.
#[derive(Debug, Clone, clap::Args)]
pub struct ConfigArg {
    /// The cell configuration.
    #[arg(long, default_value = "config/dynreg.toml")]
    pub config: PathBuf,
}

impl ConfigArg {
    pub fn load(&self) -> anyhow::Result<CellConfig> {
        CellConfig::load(&self.config).map_err(|e| anyhow!("{e}"))
    }
}

/// `dynreg commission show`.
#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    #[command(flatten)]
    pub config: ConfigArg,
}

pub fn run(command: CommissionCommand) -> anyhow::Result<ExitCode> {
    match command {
        CommissionCommand::Robot(a) => commission_robot::run(a),
        CommissionCommand::Digitizer(a) => commission_digitizer::run(a),
        CommissionCommand::Show(a) => show(a),
    }
}

fn show(args: ShowArgs) -> anyhow::Result<ExitCode> {
    let cell = args.config.load()?;
    let path = cell.commissioning_path();
    println!("record: {}", path.display());
    match commissioning::load(&path).map_err(|e| anyhow!("{e}"))? {
        None => println!("(no record)"),
        Some(record) => {
            for (part, section) in [
                (Part::Robot, record.robot.as_ref()),
                (Part::Digitizer, record.digitizer.as_ref()),
            ] {
                match section {
                    None => println!("{part}: not checked"),
                    Some(s) => {
                        println!(
                            "{part}: {} on {} ({}), configured hash {}",
                            s.verdict, s.checked_utc, s.device, s.cell_hash
                        );
                        print_items(&s.items);
                    }
                }
            }
        }
    }
    let permit = ArmPermit::from_cell(&cell).evaluate();
    println!("arming: {permit}");
    Ok(ExitCode::SUCCESS)
}

/// Prints one line per item: `pass  position  ...`.
pub fn print_items(items: &[Item]) {
    let width = items.iter().map(|i| i.name.len()).max().unwrap_or(0);
    for i in items {
        println!("  {}  {:width$}  {}", i.verdict, i.name, i.detail);
    }
}

/// The section of a finished check, stamped now.
pub fn section(
    cell: &CellConfig,
    cell_hash: u64,
    device: String,
    readings: Vec<Reading>,
    items: Vec<Item>,
) -> Section {
    let now = dynreg_bb::clock::unix_now_s();
    let verdict = if !items.is_empty() && items.iter().all(|i| i.verdict == Verdict::Pass) {
        Verdict::Pass
    } else {
        Verdict::Fail
    };
    let uid = dynreg_bb::Identity::this_process().uid;
    Section {
        verdict,
        cell_hash: commissioning::hash_text(cell_hash),
        checked_unix_s: now,
        checked_utc: dynreg_calibration::file::utc_text(now),
        device,
        config: absolute(cell.file()),
        by: format!("dynreg {} (uid {uid})", env!("CARGO_PKG_VERSION")),
        readings,
        items,
    }
}

fn absolute(p: &Path) -> String {
    std::fs::canonicalize(p)
        .unwrap_or_else(|_| p.to_owned())
        .display()
        .to_string()
}

/// Replaces `part`'s section of the cell's record (the other section is kept), atomically;
/// prints the verdicts and where the record went; exit code 0 on pass, 1 on fail.
pub fn finish(cell: &CellConfig, part: Part, section: Section) -> anyhow::Result<ExitCode> {
    let path = cell.commissioning_path();
    // An unreadable old record is replaced: the new check is what counts.
    let mut record = match commissioning::load(&path) {
        Ok(Some(r)) => r,
        Ok(None) => Record::default(),
        Err(e) => {
            eprintln!("dynreg: warning: {e}; writing a new record");
            Record::default()
        }
    };
    record.format = FORMAT;
    let verdict = section.verdict;
    print_items(&section.items);
    match part {
        Part::Robot => record.robot = Some(section),
        Part::Digitizer => record.digitizer = Some(section),
    }
    commissioning::save(&path, &record).map_err(|e| anyhow!("{e}"))?;
    println!("{part}: {verdict} (recorded in {})", path.display());
    println!("arming: {}", ArmPermit::from_cell(cell).evaluate());
    Ok(match verdict {
        Verdict::Pass => ExitCode::SUCCESS,
        Verdict::Fail => ExitCode::FAILURE,
    })
}

/// An item from a measured value and its limit.
pub fn item(name: &str, pass: bool, detail: String) -> Item {
    Item {
        name: name.to_owned(),
        verdict: if pass { Verdict::Pass } else { Verdict::Fail },
        detail,
    }
}
