//! The simulated controller's own record of every motion target it accepted: the robot's
//! side of the wire, written independently of dynreg's recording, so a test (or an engineer)
//! can check what really reached the arm, e.g. that no two consecutive targets differ by
//! more than the gate's step.
//!
//! One JSON object a line, written and flushed as each target is accepted (a controller
//! killed mid-run leaves every line it accepted):
//! `{"t_ns":…,"kind":"p0"|"slvMove"|"move","p":[x,y,z,rx,ry,rz],"fig":…,"started_ns":…}`
//! with `t_ns` on `CLOCK_MONOTONIC` (the clock of dynreg's timelines), the target as a DENSO
//! P value (mm, degrees), and `started_ns` when this controller process started (same
//! clock). A restarted controller appends to the log of its run: `started_ns` changes where
//! a new controller, its arm at the home pose again, took over (a step across that line is
//! not a step the arm made).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use dynreg_kinematics::denso::DensoP;

/// Which call set the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionKind {
    /// The PAC program's variable (`MOVE P, P0`) was written.
    ProgramVariable,
    /// A slvMove filled the slave-mode slot.
    SlaveMove,
    /// Robot_Move.
    RobotMove,
}

impl MotionKind {
    /// The name written to the log.
    pub fn name(self) -> &'static str {
        match self {
            MotionKind::ProgramVariable => "p0",
            MotionKind::SlaveMove => "slvMove",
            MotionKind::RobotMove => "move",
        }
    }

    fn from_name(name: &str) -> Option<MotionKind> {
        [
            MotionKind::ProgramVariable,
            MotionKind::SlaveMove,
            MotionKind::RobotMove,
        ]
        .into_iter()
        .find(|k| k.name() == name)
    }
}

/// One accepted target, as read back from a log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoggedTarget {
    /// When it was accepted (`CLOCK_MONOTONIC` ns).
    pub t_ns: u64,
    /// Which call set it.
    pub kind: MotionKind,
    /// The target (a P value, mm and degrees).
    pub p: DensoP,
    /// When the controller that accepted it started (`CLOCK_MONOTONIC` ns; 0 in logs
    /// written before the field existed).
    pub started_ns: u64,
}

/// Why a motion log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The log.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line is not a logged target.
    #[error("{path}:{line}: not a motion-log line: {why}")]
    Line {
        /// The log.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        why: String,
    },
}

/// Reads every target of the log at `path`, in order. A last line cut off by a kill is
/// dropped (each line is flushed whole, so only the very last can be partial).
pub fn read(path: &Path) -> Result<Vec<LoggedTarget>, ReadError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReadError::Io {
        path: path.to_owned(),
        source,
    })?;
    let complete = if text.ends_with('\n') {
        text.as_str()
    } else {
        text.rsplit_once('\n').map_or("", |(done, _)| done)
    };
    complete
        .lines()
        .enumerate()
        .map(|(i, line)| {
            parse_line(line).map_err(|why| ReadError::Line {
                path: path.to_owned(),
                line: i + 1,
                why,
            })
        })
        .collect()
}

fn parse_line(line: &str) -> Result<LoggedTarget, String> {
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let t_ns = v["t_ns"].as_u64().ok_or("no t_ns")?;
    let kind = v["kind"]
        .as_str()
        .and_then(MotionKind::from_name)
        .ok_or("no known kind")?;
    let p = v["p"].as_array().ok_or("no p")?;
    if p.len() != 6 {
        return Err(format!("p has {} values, expected 6", p.len()));
    }
    // A non-finite value was written as null: read it back as NaN.
    let x = |i: usize| p[i].as_f64().unwrap_or(f64::NAN);
    let fig = v["fig"].as_i64().ok_or("no fig")?;
    Ok(LoggedTarget {
        t_ns,
        kind,
        started_ns: v["started_ns"].as_u64().unwrap_or(0),
        p: DensoP {
            x_mm: x(0),
            y_mm: x(1),
            z_mm: x(2),
            rx_deg: x(3),
            ry_deg: x(4),
            rz_deg: x(5),
            fig: i32::try_from(fig).map_err(|_| format!("fig {fig} out of range"))?,
        },
    })
}

/// The log file; writes after a failed write are dropped (the controller keeps serving).
#[derive(Debug)]
pub struct MotionLog {
    out: Mutex<Option<BufWriter<File>>>,
    started_ns: u64,
}

impl MotionLog {
    /// Opens `path` for appending (creates it): a controller restarted in the same run
    /// continues its predecessor's log instead of erasing what reached the arm before.
    pub fn create(path: &Path) -> std::io::Result<MotionLog> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        Ok(MotionLog {
            out: Mutex::new(Some(BufWriter::new(file))),
            started_ns: dynreg_bb::clock::now_ns(),
        })
    }

    /// Appends one accepted target.
    pub fn record(&self, kind: MotionKind, p: &DensoP) {
        let mut guard = self.out.lock().unwrap_or_else(|e| e.into_inner());
        let Some(out) = guard.as_mut() else {
            return;
        };
        let line = format!(
            "{{\"t_ns\":{},\"kind\":\"{}\",\"p\":[{},{},{},{},{},{}],\"fig\":{},\"started_ns\":{}}}\n",
            dynreg_bb::clock::now_ns(),
            kind.name(),
            json_number(p.x_mm),
            json_number(p.y_mm),
            json_number(p.z_mm),
            json_number(p.rx_deg),
            json_number(p.ry_deg),
            json_number(p.rz_deg),
            p.fig,
            self.started_ns
        );
        if out
            .write_all(line.as_bytes())
            .and_then(|_| out.flush())
            .is_err()
        {
            *guard = None;
        }
    }
}

/// JSON has no NaN: a non-finite value is written as null.
fn json_number(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        "null".into()
    }
}
