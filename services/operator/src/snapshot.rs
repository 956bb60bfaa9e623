//! What the page shows, as one JSON document (`GET /api/state`): built by the process's
//! loop from the heartbeats, the node list, the plots and the configuration, a pure
//! function of them and the clock it is given.
//!
//! Each stage's figures are the ones `dynreg status` prints from the same heartbeats
//! (`services/cli/src/status.rs`): alive (its iceoryx2 node), health, rate, input age,
//! scheduling, heartbeat age; the registration in use is registration's heartbeat's, the
//! one the gate is armed with the gate's while it tracks or holds.

use dynreg_config::calibration::Applied;
use dynreg_messages::{
    GateMode, GateState, Health, OutputMode, OutputStatus, ProcessKind, Reasons, SampleQuality,
    Source, StageStatus,
};
use serde::Serialize;

use crate::plots::Plots;
use crate::words::{ReasonView, reasons_in_words};

/// A heartbeat older than this is not the stage's present: 1 s (ten periods).
pub const HEARTBEAT_STALE_NS: u64 = 1_000_000_000;

/// How a registration id is printed everywhere (`dynreg status`, `dynreg arm`).
pub fn registration_text(id: u64) -> String {
    format!("{id:016x}")
}

/// The document.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// The instance.
    pub instance: String,
    /// When it was made, monotonic ns.
    pub t_ns: u64,
    /// The gate.
    pub gate: GateView,
    /// The registration registration uses now: what `dynreg arm --registration` takes.
    pub registration_to_arm: Option<String>,
    /// The registration the gate's heartbeat carries while it tracks or holds.
    pub gate_armed_with: Option<String>,
    /// The calibration files the configuration applies (empty: `[cell]`'s nominal values).
    pub calibration: Vec<CalibrationView>,
    /// Each process with a heartbeat, in `dynreg status`'s order.
    pub stages: Vec<StageView>,
    /// The live plots: `[seconds before t_ns, value]` points.
    pub plots: PlotsView,
}

/// The gate's state as its heartbeat says it.
#[derive(Debug, Clone, Serialize)]
pub struct GateView {
    /// `disarmed`, `tracking`, `holding`, `faulted`, or `unknown` (no fresh heartbeat).
    pub state: String,
    /// The gate mode.
    pub mode: String,
    /// Why it holds, faults or is not armed, in words (the limiter's bits apart).
    pub reasons: Vec<ReasonView>,
    /// The limiter's bits active now (`speed-limit`, `accel-limit`): informational.
    pub limiter: Vec<&'static str>,
    /// Holds begun since the gate started.
    pub holds: u64,
}

/// One calibration file in use.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationView {
    /// The key it replaced (`cell.T_D0_M0`, ...).
    pub key: String,
    /// The file.
    pub path: String,
    /// `base`, `pivot`, `plan`.
    pub kind: String,
    /// Its result's id.
    pub id: String,
    /// When it was made (UTC).
    pub created: String,
    /// RMS residual, mm.
    pub rms_mm: f64,
    /// Measurements kept.
    pub kept: usize,
}

impl CalibrationView {
    /// The view of one applied file.
    pub fn of(a: &Applied) -> Self {
        Self {
            key: a.key.to_owned(),
            path: a.path.display().to_string(),
            kind: a.file.kind.name().to_owned(),
            id: format!("{:016x}", a.file.id()),
            created: a.file.created_utc.clone(),
            rms_mm: a.file.quality.rms_mm,
            kept: a.file.quality.kept,
        }
    }
}

/// One stage, as `dynreg status` shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StageView {
    /// The process kind's name.
    pub stage: String,
    /// Its pid (node, else heartbeat).
    pub pid: Option<u32>,
    /// Its iceoryx2 node is alive.
    pub alive: bool,
    /// The heartbeat's health, `silent` (alive, no heartbeat) or `not running`.
    pub health: String,
    /// Samples per second over the last second.
    pub rate_hz: f64,
    /// `normal`, `fifo N`, `refused`, `-`.
    pub scheduling: String,
    /// Age of its newest input at its heartbeat, ms.
    pub input_age_ms: Option<f64>,
    /// Age of its newest heartbeat, ms.
    pub heartbeat_age_ms: Option<f64>,
    /// Samples handled.
    pub samples: u64,
    /// Errors.
    pub errors: u64,
    /// Stage-specific state (the gate's state and mode, the output's mode and status, the
    /// acquisition's source).
    pub state: String,
    /// Its note (e.g. the last error; the operator's URL).
    pub detail: String,
}

/// The plots' points.
#[derive(Debug, Clone, Serialize)]
pub struct PlotsView {
    /// Actual flange vs the measured jaw's flange target at the same time, mm.
    pub tracking_error_mm: Vec<[f32; 2]>,
    /// Encoder read to command on the wire, ms.
    pub e2e_lag_ms: Vec<[f32; 2]>,
    /// The implant site's speed, mm/s.
    pub jaw_speed_mm_s: Vec<[f32; 2]>,
}

/// A process as iceoryx2's node list names it: kind name, pid, alive.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeSeen {
    /// The node's stage name (`safety`, ...).
    pub stage: String,
    /// Its pid.
    pub pid: u32,
    /// Alive (not a dead node's leftovers).
    pub alive: bool,
}

/// What the loop knows: the newest heartbeat of each kind and the nodes.
#[derive(Debug, Clone)]
pub struct Heard {
    beats: Vec<Option<StageStatus>>,
    nodes: Vec<NodeSeen>,
}

impl Default for Heard {
    fn default() -> Self {
        Self::new()
    }
}

impl Heard {
    /// Nothing heard.
    pub fn new() -> Self {
        Self {
            beats: vec![None; ProcessKind::ALL.len()],
            nodes: Vec::new(),
        }
    }

    /// A heartbeat: kept when it is newer than the one of its kind held.
    pub fn heartbeat(&mut self, s: &StageStatus) {
        let Some(i) = ProcessKind::ALL.iter().position(|k| k.code() == s.stage) else {
            return;
        };
        let slot = &mut self.beats[i];
        if slot.is_none_or(|old| old.pid != s.pid || s.t_ns >= old.t_ns) {
            *slot = Some(*s);
        }
    }

    /// The node list, replaced whole.
    pub fn nodes(&mut self, nodes: &[NodeSeen]) {
        self.nodes.clear();
        self.nodes.extend_from_slice(nodes);
    }

    fn beat(&self, kind: ProcessKind, now_ns: u64) -> Option<&StageStatus> {
        let i = ProcessKind::ALL.iter().position(|k| *k == kind)?;
        self.beats[i]
            .as_ref()
            .filter(|b| now_ns.saturating_sub(b.t_ns) <= HEARTBEAT_STALE_NS)
    }

    /// The snapshot at `now_ns`.
    pub fn snapshot(
        &self,
        instance: &str,
        calibration: &[CalibrationView],
        plots: &Plots,
        now_ns: u64,
    ) -> Snapshot {
        let gate = self.beat(ProcessKind::Safety, now_ns);
        let gate_state = gate.and_then(|b| GateState::from_code(b.state));
        let reasons = gate.map_or(Reasons::empty(), |b| Reasons(b.reasons));
        let mut shown = reasons;
        shown.remove(Reasons::LIMITER);
        let limiter = Reasons(reasons.0 & Reasons::LIMITER.0).names();
        let registration_to_arm = self
            .beat(ProcessKind::Registration, now_ns)
            .filter(|b| b.registration_id != 0)
            .map(|b| registration_text(b.registration_id));
        let gate_armed_with = gate
            .filter(|b| {
                b.registration_id != 0
                    && matches!(gate_state, Some(GateState::Tracking | GateState::Holding))
            })
            .map(|b| registration_text(b.registration_id));
        let stages = ProcessKind::ALL
            .iter()
            .filter(|k| k.has_heartbeat())
            .map(|k| self.stage_view(*k, now_ns))
            .collect();
        Snapshot {
            instance: instance.to_owned(),
            t_ns: now_ns,
            gate: GateView {
                state: gate_state.map_or("unknown", |s| s.name()).to_owned(),
                mode: gate
                    .and_then(|b| GateMode::from_code(b.mode))
                    .map_or("unknown", |m| m.name())
                    .to_owned(),
                reasons: reasons_in_words(shown),
                limiter,
                holds: gate.map_or(0, |b| b.holds),
            },
            registration_to_arm,
            gate_armed_with,
            calibration: calibration.to_vec(),
            stages,
            plots: PlotsView {
                tracking_error_mm: plots.tracking_error_mm.window(now_ns),
                e2e_lag_ms: plots.e2e_lag_ms.window(now_ns),
                jaw_speed_mm_s: plots.jaw_speed_mm_s.window(now_ns),
            },
        }
    }

    fn stage_view(&self, kind: ProcessKind, now_ns: u64) -> StageView {
        let node = self
            .nodes
            .iter()
            .find(|n| n.stage == kind.name() && n.alive);
        let alive = node.is_some();
        let Some(b) = self.beat(kind, now_ns) else {
            return StageView {
                stage: kind.name().into(),
                pid: node.map(|n| n.pid),
                alive,
                health: if alive { "silent" } else { "not running" }.into(),
                rate_hz: 0.0,
                scheduling: "-".into(),
                input_age_ms: None,
                heartbeat_age_ms: None,
                samples: 0,
                errors: 0,
                state: String::new(),
                detail: String::new(),
            };
        };
        let state = match kind {
            ProcessKind::Safety => GateState::from_code(b.state).map_or("?".into(), |s| {
                let mode = GateMode::from_code(b.mode).map_or("?", |m| m.name());
                format!("{s} ({mode})")
            }),
            ProcessKind::Output => format!(
                "{} {}",
                OutputMode::from_code(b.mode).map_or("?", |m| m.name()),
                OutputStatus::from_code(b.state).map_or("?", |s| s.name())
            ),
            ProcessKind::Acquisition => {
                let quality = SampleQuality(b.reasons);
                let source = Source::from_code(b.mode).map_or("?", |s| s.name());
                if quality.is_empty() {
                    source.into()
                } else {
                    format!("{source} [{quality}]")
                }
            }
            _ => String::new(),
        };
        StageView {
            stage: kind.name().into(),
            pid: node.map(|n| n.pid).or(Some(b.pid)),
            alive,
            health: Health::from_code(b.health).map_or("?", |h| h.name()).into(),
            rate_hz: b.rate_hz,
            scheduling: b.scheduling_text(),
            input_age_ms: b.input_age_ms(),
            heartbeat_age_ms: Some(now_ns.saturating_sub(b.t_ns) as f64 / 1e6),
            samples: b.samples,
            errors: b.errors,
            state,
            detail: b.detail.as_str().to_owned(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn plots() -> Plots {
        Plots::new(dynreg_safety::gate::jaw::JawLimits::from_config(
            &dynreg_config::gate::GateConfig::default(),
        ))
    }

    fn beat(kind: ProcessKind, t_ns: u64) -> StageStatus {
        StageStatus {
            stage: kind.code(),
            pid: 100 + kind.code(),
            t_ns,
            health: Health::Ok.code(),
            rate_hz: 500.0,
            input_age_ns: 2_000_000,
            ..StageStatus::default()
        }
    }

    fn node(kind: ProcessKind) -> NodeSeen {
        NodeSeen {
            stage: kind.name().into(),
            pid: 100 + kind.code(),
            alive: true,
        }
    }

    #[test]
    fn the_gate_is_read_from_its_heartbeat_with_the_limiter_apart() {
        let mut heard = Heard::new();
        let mut gate = beat(ProcessKind::Safety, 10 * S);
        gate.state = GateState::Holding.code();
        gate.mode = GateMode::Track.code();
        gate.reasons = (Reasons::OPERATOR_HOLD | Reasons::SPEED_LIMIT).bits();
        gate.registration_id = 0xabc;
        heard.heartbeat(&gate);
        let mut reg = beat(ProcessKind::Registration, 10 * S);
        reg.registration_id = 0xabd;
        heard.heartbeat(&reg);
        let s = heard.snapshot("x", &[], &plots(), 10 * S + 50_000_000);
        assert_eq!(s.gate.state, "holding");
        assert_eq!(s.gate.reasons.len(), 1);
        assert_eq!(s.gate.reasons[0].name, "operator-hold");
        assert_eq!(s.gate.limiter, ["speed-limit"]);
        assert_eq!(s.gate_armed_with.as_deref(), Some("0000000000000abc"));
        assert_eq!(s.registration_to_arm.as_deref(), Some("0000000000000abd"));
    }

    #[test]
    fn a_disarmed_gate_is_armed_with_nothing_and_a_stale_heartbeat_is_unknown() {
        let mut heard = Heard::new();
        let mut gate = beat(ProcessKind::Safety, 10 * S);
        gate.state = GateState::Disarmed.code();
        gate.registration_id = 0xabc;
        heard.heartbeat(&gate);
        let s = heard.snapshot("x", &[], &plots(), 10 * S);
        assert_eq!(
            (s.gate.state.as_str(), s.gate_armed_with),
            ("disarmed", None)
        );
        let s = heard.snapshot("x", &[], &plots(), 12 * S);
        assert_eq!(s.gate.state, "unknown", "2 s without a heartbeat");
    }

    #[test]
    fn each_stage_shows_what_dynreg_status_shows() {
        let mut heard = Heard::new();
        heard.heartbeat(&beat(ProcessKind::Registration, 10 * S));
        // An older heartbeat of the same process does not replace a newer one.
        heard.heartbeat(&beat(ProcessKind::Registration, 9 * S));
        heard.nodes(&[node(ProcessKind::Registration), node(ProcessKind::Recorder)]);
        let s = heard.snapshot("x", &[], &plots(), 10 * S + 30_000_000);
        let names: Vec<&str> = s.stages.iter().map(|v| v.stage.as_str()).collect();
        let expected: Vec<&str> = ProcessKind::ALL
            .iter()
            .filter(|k| k.has_heartbeat())
            .map(|k| k.name())
            .collect();
        assert_eq!(names, expected);
        let reg = s.stages.iter().find(|v| v.stage == "registration").unwrap();
        assert!(reg.alive);
        assert_eq!(reg.health, "ok");
        assert_eq!(reg.scheduling, "normal");
        assert_eq!(reg.input_age_ms, Some(2.0));
        assert_eq!(reg.heartbeat_age_ms, Some(30.0));
        let rec = s.stages.iter().find(|v| v.stage == "recorder").unwrap();
        assert_eq!((rec.alive, rec.health.as_str()), (true, "silent"));
        let acq = s.stages.iter().find(|v| v.stage == "acquisition").unwrap();
        assert_eq!((acq.alive, acq.health.as_str()), (false, "not running"));
    }
}
