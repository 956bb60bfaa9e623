//! The simulated controller's own record of every motion target it accepted: the robot's
//! side of the wire, written independently of dynreg's recording, so a test (or an engineer)
//! can check what really reached the arm, e.g. that no two consecutive targets differ by
//! more than the gate's step.
//!
//! One JSON object a line, written and flushed as each target is accepted (a controller
//! killed mid-run leaves every line it accepted):
//! `{"t_ns":…,"kind":"p0"|"slvMove"|"move","p":[x,y,z,rx,ry,rz],"fig":…}` with `t_ns` on
//! `CLOCK_MONOTONIC` (the clock of dynreg's timelines), the target as a DENSO P value (mm,
//! degrees).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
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
    fn name(self) -> &'static str {
        match self {
            MotionKind::ProgramVariable => "p0",
            MotionKind::SlaveMove => "slvMove",
            MotionKind::RobotMove => "move",
        }
    }
}

/// The log file; writes after a failed write are dropped (the controller keeps serving).
#[derive(Debug)]
pub struct MotionLog {
    out: Mutex<Option<BufWriter<File>>>,
}

impl MotionLog {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> std::io::Result<MotionLog> {
        Ok(MotionLog {
            out: Mutex::new(Some(BufWriter::new(File::create(path)?))),
        })
    }

    /// Appends one accepted target.
    pub fn record(&self, kind: MotionKind, p: &DensoP) {
        let mut guard = self.out.lock().unwrap_or_else(|e| e.into_inner());
        let Some(out) = guard.as_mut() else {
            return;
        };
        let line = format!(
            "{{\"t_ns\":{},\"kind\":\"{}\",\"p\":[{},{},{},{},{},{}],\"fig\":{}}}\n",
            dynreg_bcap::monotonic_ns(),
            kind.name(),
            json_number(p.x_mm),
            json_number(p.y_mm),
            json_number(p.z_mm),
            json_number(p.rx_deg),
            json_number(p.ry_deg),
            json_number(p.rz_deg),
            p.fig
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
