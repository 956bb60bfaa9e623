//! The commissioning record (docs/commissioning.md): what `dynreg commission robot` and
//! `dynreg commission digitizer` found on the bench, and whether the configured cell may be
//! armed.
//!
//! The record is one TOML file (`[cell] commissioning`, default
//! `<config stem>.commissioning.toml` beside the config) with a `[robot]` and a
//! `[digitizer]` section, each written by its own command: the verdict, the hash of the
//! configured tables it was checked against, when, against which device, and every item's
//! verdict. It is written atomically ([`save`]: a temporary file, fsync, rename, fsync of the
//! folder), so a crash leaves the old record or the new one, never half of one.
//!
//! [`ArmPermit`] is what the gate asks before it arms: the configured cell (the hash of the
//! robot table and the controller's address, and of the digitizer table when the source is
//! a MicroScribe) must have a passing section, unless the configuration names no real
//! controller (`[output] controller = "simulated"`, or the `null` output).

use std::fmt;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use dynreg_kinematics::denso::DENSO_P_ANGLE_CONVENTION;
use dynreg_messages::Source;
use serde::{Deserialize, Serialize};

use crate::CellConfig;
use crate::dh::DhRowConfig;

/// The record's format version.
pub const FORMAT: u32 = 1;

/// Names the FIG bit layout `dynreg_kinematics::ik` implements: part of the robot's hash, so a
/// change of the layout in code invalidates every record made with the old one.
pub const FIG_LAYOUT: &str = "righty1-below2-flip4-j4d8-j6d16-j1d32";

/// A record larger than this is refused unread (a record is a few KiB).
pub const MAX_RECORD_BYTES: u64 = 1 << 20;

/// Pass or fail, for one item or a whole section.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// Within its limit.
    Pass,
    /// Not within its limit (or not measurable).
    Fail,
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "fail",
        })
    }
}

/// One checked item.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Item {
    /// What was checked (`position`, `orientation`, `fig`, `dh[2]`, ...).
    pub name: String,
    /// Its verdict.
    pub verdict: Verdict,
    /// What was measured against what limit, in words with the numbers.
    pub detail: String,
}

/// Values read from the device, for the record (`joints_deg`, `p`, `dh[0]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reading {
    /// What the values are.
    pub name: String,
    /// The values as read.
    pub values: Vec<f64>,
}

/// What one command found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Section {
    /// Pass when every item passed.
    pub verdict: Verdict,
    /// The configured cell it was checked against: [`robot_hash`] / [`digitizer_hash`], 16
    /// hex digits.
    pub cell_hash: String,
    /// When, seconds since 1970 (UTC).
    pub checked_unix_s: u64,
    /// When, `YYYY-MM-DDTHH:MM:SSZ`.
    pub checked_utc: String,
    /// The device: the controller's address, transport and provider, or the arm's product,
    /// model, serial number and port.
    pub device: String,
    /// The configuration file checked.
    pub config: String,
    /// Who ran it: the program and version, and the user id.
    pub by: String,
    /// The values read.
    #[serde(default)]
    pub readings: Vec<Reading>,
    /// Every item's verdict.
    pub items: Vec<Item>,
}

impl Section {
    /// The names of the items that failed.
    pub fn failed_items(&self) -> Vec<&str> {
        self.items
            .iter()
            .filter(|i| i.verdict == Verdict::Fail)
            .map(|i| i.name.as_str())
            .collect()
    }
}

/// The whole record.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Record {
    /// [`FORMAT`].
    pub format: u32,
    /// `dynreg commission robot`'s last result.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<Section>,
    /// `dynreg commission digitizer`'s last result.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub digitizer: Option<Section>,
}

/// Which half of the cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// The robot and its controller.
    Robot,
    /// The digitizer arm.
    Digitizer,
}

impl fmt::Display for Part {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Part::Robot => "robot",
            Part::Digitizer => "digitizer",
        })
    }
}

/// A record that could not be read or written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecordError {
    /// Reading failed (other than "no such file").
    #[error("{path}: cannot read the commissioning record: {detail}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        detail: String,
    },
    /// Not a commissioning record of this format.
    #[error("{path}: not a commissioning record: {detail}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// Writing failed; the old record, if any, is untouched.
    #[error("{path}: cannot write the commissioning record: {detail}")]
    Write {
        /// The file.
        path: String,
        /// Why.
        detail: String,
    },
}

/// Reads `path`: `Ok(None)` when there is no such file.
pub fn load(path: &Path) -> Result<Option<Record>, RecordError> {
    let shown = path.display().to_string();
    let read_err = |detail: String| RecordError::Read {
        path: shown.clone(),
        detail,
    };
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(read_err(e.to_string())),
    };
    if meta.len() > MAX_RECORD_BYTES {
        return Err(RecordError::Format {
            path: shown,
            detail: format!("{} bytes (at most {MAX_RECORD_BYTES})", meta.len()),
        });
    }
    let text = std::fs::read_to_string(path).map_err(|e| read_err(e.to_string()))?;
    let record: Record = toml::from_str(&text).map_err(|e| RecordError::Format {
        path: shown.clone(),
        detail: e.message().trim().to_owned(),
    })?;
    if record.format != FORMAT {
        return Err(RecordError::Format {
            path: shown,
            detail: format!("format {} (this dynreg reads {FORMAT})", record.format),
        });
    }
    Ok(Some(record))
}

/// Writes `record` to `path` atomically: a temporary file in the same folder, fsync, rename
/// over `path`, fsync of the folder (so the rename itself survives a power loss).
pub fn save(path: &Path, record: &Record) -> Result<(), RecordError> {
    let err = |detail: String| RecordError::Write {
        path: path.display().to_string(),
        detail,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| err("not a file path".into()))?
        .to_string_lossy()
        .into_owned();
    std::fs::create_dir_all(&dir).map_err(|e| err(e.to_string()))?;
    let text = toml::to_string(record).map_err(|e| err(e.to_string()))?;
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_file(&tmp);
    let written = (|| -> std::io::Result<()> {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        std::fs::File::open(&dir)?.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(err(e.to_string()));
    }
    Ok(())
}

/// FNV-1a, 64 bits, never 0.
fn fnv(text: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h.max(1)
}

fn rows_text(out: &mut String, rows: &[DhRowConfig]) {
    use fmt::Write as _;
    for r in rows {
        // `{:?}` of an f64 is its shortest exact form: the same value, the same text.
        let _ = write!(
            out,
            "[{:?},{:?},{:?},{:?},{},{:?},{:?},{:?}]",
            r.alpha_deg + 0.0,
            r.a_mm + 0.0,
            r.d_mm + 0.0,
            r.theta_offset_deg + 0.0,
            r.sign,
            r.beta_deg.map(|b| b + 0.0),
            r.min_deg,
            r.max_deg
        );
    }
}

/// The robot half of the configured cell, as the commissioning check sees it: the robot's DH
/// table with its joint mapping and limits, the controller's address, provider, machine,
/// option and robot name, the P angle convention and the FIG layout compiled in.
pub fn robot_hash(cell: &CellConfig) -> u64 {
    let o = &cell.output;
    let mut text = format!(
        "robot;{};{};{};{};{};{:?};{}|",
        o.address,
        o.provider,
        o.machine,
        o.connect_option,
        o.robot,
        DENSO_P_ANGLE_CONVENTION,
        FIG_LAYOUT
    );
    rows_text(&mut text, &cell.robot.dh);
    fnv(&text)
}

/// The digitizer half: its DH table and encoder resolutions.
pub fn digitizer_hash(cell: &CellConfig) -> u64 {
    let mut text = format!("digitizer;{:?}|", cell.digitizer.counts_per_rev);
    rows_text(&mut text, &cell.digitizer.dh);
    fnv(&text)
}

/// A hash as the record writes it.
pub fn hash_text(h: u64) -> String {
    format!("{h:016x}")
}

/// Why the configured cell may not be armed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NotCommissioned {
    /// No record at all.
    #[error("no commissioning record at {path}: run `dynreg commission robot`")]
    NoRecord {
        /// Where it was looked for.
        path: String,
    },
    /// The record cannot be read.
    #[error("{0}")]
    Unreadable(RecordError),
    /// The record has no section for this part.
    #[error("the {part} has not been commissioned: run `dynreg commission {part}`")]
    Missing {
        /// Which part.
        part: Part,
    },
    /// The part's last check failed.
    #[error("the {part} failed its commissioning check of {utc}: {failed}")]
    Failed {
        /// Which part.
        part: Part,
        /// When it was checked.
        utc: String,
        /// The failed items.
        failed: String,
    },
    /// The part was checked against another configuration.
    #[error(
        "the {part} was commissioned on {utc} for another configuration (hash {recorded}, \
         configured {configured}): run `dynreg commission {part}` again"
    )]
    OtherCell {
        /// Which part.
        part: Part,
        /// When it was checked.
        utc: String,
        /// The hash in the record.
        recorded: String,
        /// The configured cell's.
        configured: String,
    },
}

/// What the gate may do.
#[derive(Debug, Clone, PartialEq)]
pub enum Permit {
    /// The configuration names no real controller: no commissioning needed.
    Simulated,
    /// Every part needed passed for the configured cell.
    Passed {
        /// When the robot passed.
        robot_utc: String,
        /// When the digitizer passed, when it is needed.
        digitizer_utc: Option<String>,
    },
    /// Arming is refused.
    Refused(NotCommissioned),
}

impl fmt::Display for Permit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Permit::Simulated => f.write_str("simulated controller (no commissioning needed)"),
            Permit::Passed {
                robot_utc,
                digitizer_utc,
            } => {
                write!(f, "passed {robot_utc} (robot)")?;
                if let Some(d) = digitizer_utc {
                    write!(f, ", {d} (digitizer)")?;
                }
                Ok(())
            }
            Permit::Refused(why) => write!(f, "not commissioned: {why}"),
        }
    }
}

/// What arming the configured cell needs, taken from the configuration once (at the gate's
/// start); [`ArmPermit::evaluate`] reads the record each time it is asked.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmPermit {
    /// The record.
    pub path: PathBuf,
    /// The configured robot half ([`robot_hash`]).
    pub robot_hash: u64,
    /// The configured digitizer half ([`digitizer_hash`]), when the source is a MicroScribe.
    pub digitizer_hash: Option<u64>,
    /// The configuration names no real controller.
    pub simulated: bool,
}

impl ArmPermit {
    /// The permit the configuration asks for.
    pub fn from_cell(cell: &CellConfig) -> ArmPermit {
        ArmPermit {
            path: cell.commissioning_path(),
            robot_hash: robot_hash(cell),
            digitizer_hash: (cell.acquisition.source.0 == Source::Microscribe)
                .then(|| digitizer_hash(cell)),
            simulated: cell.output.is_simulated(),
        }
    }

    /// Whether the configured cell may be armed now (reads the record unless simulated).
    pub fn evaluate(&self) -> Permit {
        if self.simulated {
            return Permit::Simulated;
        }
        let record = match load(&self.path) {
            Ok(Some(r)) => r,
            Ok(None) => {
                return Permit::Refused(NotCommissioned::NoRecord {
                    path: self.path.display().to_string(),
                });
            }
            Err(e) => return Permit::Refused(NotCommissioned::Unreadable(e)),
        };
        let robot_utc = match judge(Part::Robot, record.robot.as_ref(), self.robot_hash) {
            Ok(utc) => utc,
            Err(why) => return Permit::Refused(why),
        };
        let digitizer_utc = match self.digitizer_hash {
            None => None,
            Some(h) => match judge(Part::Digitizer, record.digitizer.as_ref(), h) {
                Ok(utc) => Some(utc),
                Err(why) => return Permit::Refused(why),
            },
        };
        Permit::Passed {
            robot_utc,
            digitizer_utc,
        }
    }
}

fn judge(part: Part, section: Option<&Section>, hash: u64) -> Result<String, NotCommissioned> {
    let Some(s) = section else {
        return Err(NotCommissioned::Missing { part });
    };
    let configured = hash_text(hash);
    if s.cell_hash != configured {
        return Err(NotCommissioned::OtherCell {
            part,
            utc: s.checked_utc.clone(),
            recorded: s.cell_hash.clone(),
            configured,
        });
    }
    // A pass needs every item passed, not only the section's own word.
    if s.verdict != Verdict::Pass || s.items.is_empty() || !s.failed_items().is_empty() {
        let failed = s.failed_items();
        return Err(NotCommissioned::Failed {
            part,
            utc: s.checked_utc.clone(),
            failed: if failed.is_empty() {
                "no item passed".into()
            } else {
                failed.join(", ")
            },
        });
    }
    Ok(s.checked_utc.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(edit: impl FnOnce(String) -> String) -> (tempfile::TempDir, CellConfig) {
        let dir = tempfile::tempdir().unwrap();
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let text = std::fs::read_to_string(repo.join("dynreg.toml")).unwrap();
        let text = edit(text).replace(
            "profile = \"profiles/still.toml\"",
            &format!(
                "profile = \"{}\"",
                repo.join("profiles/still.toml").display()
            ),
        );
        let file = dir.path().join("cell.toml");
        std::fs::write(&file, text).unwrap();
        let c = CellConfig::load(&file).unwrap();
        (dir, c)
    }

    fn real(text: String) -> String {
        text.replace("controller = \"simulated\"", "controller = \"real\"")
    }

    fn section(hash: u64, verdict: Verdict) -> Section {
        Section {
            verdict,
            cell_hash: hash_text(hash),
            checked_unix_s: 1_797_350_400,
            checked_utc: "2026-12-14T00:00:00Z".into(),
            device: "127.0.0.1:5007 tcp".into(),
            config: "cell.toml".into(),
            by: "test".into(),
            readings: vec![Reading {
                name: "joints_deg".into(),
                values: vec![1.0, 2.0],
            }],
            items: vec![Item {
                name: "position".into(),
                verdict,
                detail: "0.01 mm (limit 1 mm)".into(),
            }],
        }
    }

    #[test]
    fn the_shipped_config_names_the_simulated_controller() {
        let (_d, c) = cell(|t| t);
        assert_eq!(ArmPermit::from_cell(&c).evaluate(), Permit::Simulated);
        assert_eq!(
            c.commissioning_path().file_name().unwrap(),
            "cell.commissioning.toml"
        );
    }

    #[test]
    fn a_real_controller_needs_a_passing_record_for_this_cell() {
        let (_d, c) = cell(real);
        let permit = ArmPermit::from_cell(&c);
        assert!(!permit.simulated);
        assert!(matches!(
            permit.evaluate(),
            Permit::Refused(NotCommissioned::NoRecord { .. })
        ));
        // A record without a robot section.
        save(
            &permit.path,
            &Record {
                format: FORMAT,
                ..Record::default()
            },
        )
        .unwrap();
        assert!(matches!(
            permit.evaluate(),
            Permit::Refused(NotCommissioned::Missing { part: Part::Robot })
        ));
        // Failed.
        let mut record = Record {
            format: FORMAT,
            robot: Some(section(permit.robot_hash, Verdict::Fail)),
            digitizer: None,
        };
        save(&permit.path, &record).unwrap();
        assert!(matches!(
            permit.evaluate(),
            Permit::Refused(NotCommissioned::Failed { .. })
        ));
        // A section saying pass with a failed item is a fail.
        let mut s = section(permit.robot_hash, Verdict::Pass);
        s.items[0].verdict = Verdict::Fail;
        record.robot = Some(s);
        save(&permit.path, &record).unwrap();
        assert!(matches!(
            permit.evaluate(),
            Permit::Refused(NotCommissioned::Failed { .. })
        ));
        // Passed for another cell.
        record.robot = Some(section(permit.robot_hash ^ 1, Verdict::Pass));
        save(&permit.path, &record).unwrap();
        assert!(matches!(
            permit.evaluate(),
            Permit::Refused(NotCommissioned::OtherCell { .. })
        ));
        // Passed for this one.
        record.robot = Some(section(permit.robot_hash, Verdict::Pass));
        save(&permit.path, &record).unwrap();
        assert!(matches!(permit.evaluate(), Permit::Passed { .. }));
        assert_eq!(load(&permit.path).unwrap().unwrap(), record);
        // Garbage is refused, never taken as a pass.
        std::fs::write(&permit.path, "format = 1\nrobot = 3\n").unwrap();
        assert!(matches!(
            permit.evaluate(),
            Permit::Refused(NotCommissioned::Unreadable(_))
        ));
    }

    #[test]
    fn the_hash_follows_the_robot_table_and_the_address() {
        let (_a, base) = cell(real);
        let (_b, sign) = cell(|t| {
            real(t).replacen(
                "[[robot.dh]] # J5: theta5 = -J5\nalpha_deg = 90.0\na_mm = 0.0\nd_mm = 0.0\nsign = -1",
                "[[robot.dh]] # J5: theta5 = -J5\nalpha_deg = 90.0\na_mm = 0.0\nd_mm = 0.0\nsign = 1",
                1,
            )
        });
        let (_c, address) = cell(|t| {
            real(t).replace(
                "address = \"127.0.0.1:5007\"",
                "address = \"192.168.0.1:5007\"",
            )
        });
        let (_d, gate) = cell(|t| real(t).replace("max_step_mm = 1.0", "max_step_mm = 0.5"));
        assert_ne!(robot_hash(&base), robot_hash(&sign));
        assert_ne!(robot_hash(&base), robot_hash(&address));
        assert_eq!(robot_hash(&base), robot_hash(&gate));
        assert_eq!(digitizer_hash(&base), digitizer_hash(&sign));
    }

    #[test]
    fn a_microscribe_source_needs_the_digitizer_too() {
        let (_d, c) = cell(|t| real(t).replace("source = \"sim\"", "source = \"microscribe\""));
        let permit = ArmPermit::from_cell(&c);
        assert_eq!(permit.digitizer_hash, Some(digitizer_hash(&c)));
        let mut record = Record {
            format: FORMAT,
            robot: Some(section(permit.robot_hash, Verdict::Pass)),
            digitizer: None,
        };
        save(&permit.path, &record).unwrap();
        assert!(matches!(
            permit.evaluate(),
            Permit::Refused(NotCommissioned::Missing {
                part: Part::Digitizer
            })
        ));
        record.digitizer = Some(section(digitizer_hash(&c), Verdict::Pass));
        save(&permit.path, &record).unwrap();
        assert!(matches!(
            permit.evaluate(),
            Permit::Passed {
                digitizer_utc: Some(_),
                ..
            }
        ));
    }

    #[test]
    fn save_replaces_atomically_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/c.toml");
        let record = Record {
            format: FORMAT,
            robot: Some(section(7, Verdict::Pass)),
            digitizer: None,
        };
        save(&path, &record).unwrap();
        save(&path, &record).unwrap();
        let names: Vec<_> = std::fs::read_dir(path.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("c.toml")]);
        assert_eq!(load(&path).unwrap(), Some(record));
    }
}
