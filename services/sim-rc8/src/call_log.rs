//! The simulated controller's record of every b-CAP call it served (`--call-log FILE`), so a
//! test can check from outside the process what a client asked of the controller: that
//! `dynreg commission robot` only read (no write, no motor, no TakeArm, no motion).
//!
//! One JSON object a line, written and flushed as each call is answered:
//! `{"t_ns":…,"function":62,"name":"Robot_GetVariable","command":"…","hresult":0}` with
//! `command` the command of a Robot_Execute / Controller_Execute (absent otherwise).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::Mutex;

use dynreg_bcap::FunctionId;

/// The functions that change nothing on a controller: connecting, getting handles, reading
/// a value, releasing handles, disconnecting.
pub const READ_ONLY: [FunctionId; 11] = [
    FunctionId::SERVICE_START,
    FunctionId::SERVICE_STOP,
    FunctionId::CONTROLLER_CONNECT,
    FunctionId::CONTROLLER_DISCONNECT,
    FunctionId::CONTROLLER_GET_ROBOT,
    FunctionId::CONTROLLER_GET_VARIABLE,
    FunctionId::CONTROLLER_GET_ROBOT_NAMES,
    FunctionId::ROBOT_GET_VARIABLE,
    FunctionId::VARIABLE_GET_VALUE,
    FunctionId::VARIABLE_RELEASE,
    FunctionId::ROBOT_RELEASE,
];

/// One served call, as read back from a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoggedCall {
    /// The function ID.
    pub function: i32,
    /// Robot_Execute's / Controller_Execute's command.
    pub command: Option<String>,
    /// The reply's HRESULT.
    pub hresult: i32,
}

impl LoggedCall {
    /// Whether the call changes nothing on the controller ([`READ_ONLY`]).
    pub fn is_read_only(&self) -> bool {
        READ_ONLY.iter().any(|f| f.0 == self.function)
    }
}

/// Reads every call of the log at `path`, in order (a last line cut off by a kill is
/// dropped).
pub fn read(path: &Path) -> std::io::Result<Vec<LoggedCall>> {
    let text = std::fs::read_to_string(path)?;
    let complete = if text.ends_with('\n') {
        text.as_str()
    } else {
        text.rsplit_once('\n').map_or("", |(done, _)| done)
    };
    complete
        .lines()
        .map(|line| {
            let v: serde_json::Value = serde_json::from_str(line)
                .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
            let bad = || std::io::Error::new(std::io::ErrorKind::InvalidData, line.to_owned());
            Ok(LoggedCall {
                function: v["function"]
                    .as_i64()
                    .and_then(|f| i32::try_from(f).ok())
                    .ok_or_else(bad)?,
                command: v["command"].as_str().map(str::to_owned),
                hresult: v["hresult"]
                    .as_i64()
                    .and_then(|f| i32::try_from(f).ok())
                    .ok_or_else(bad)?,
            })
        })
        .collect()
}

/// The log file; writes after a failed write are dropped (the controller keeps serving).
#[derive(Debug)]
pub struct CallLog {
    out: Mutex<Option<BufWriter<File>>>,
}

impl CallLog {
    /// Opens `path` for appending (creates it).
    pub fn create(path: &Path) -> std::io::Result<CallLog> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        Ok(CallLog {
            out: Mutex::new(Some(BufWriter::new(file))),
        })
    }

    /// Appends one served call.
    pub fn record(&self, function: FunctionId, command: Option<&str>, hresult: i32) {
        let mut guard = self.out.lock().unwrap_or_else(|e| e.into_inner());
        let Some(out) = guard.as_mut() else {
            return;
        };
        let mut line = serde_json::json!({
            "t_ns": dynreg_bb::clock::now_ns(),
            "function": function.0,
            "name": function.name().unwrap_or("unknown"),
            "hresult": hresult,
        });
        if let Some(c) = command {
            line["command"] = serde_json::Value::from(c);
        }
        let text = format!("{line}\n");
        if out
            .write_all(text.as_bytes())
            .and_then(|_| out.flush())
            .is_err()
        {
            *guard = None;
        }
    }
}
