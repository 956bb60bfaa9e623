//! The table: per kind of fault, computed from what the run left behind (the gate's
//! decisions and the output's sends from the recording, the controller's motion log, the
//! samples not recorded between segments, and the driver's injection log). A pure function
//! of those inputs: tested on synthetic ones, violations injected.
//!
//! Every stamp is `CLOCK_MONOTONIC` ns of the one host: the recording's timelines, the motion
//! log's `t_ns` and `started_ns`, and the driver's injection times.

use std::collections::HashMap;

use dynreg_kinematics::Pose;
use dynreg_kinematics::denso::denso_p_to_pose;
use dynreg_kinematics::pose::{rotation_distance_rad, translation_distance_mm};
use dynreg_messages::GateState;
use dynreg_sim_rc8::motion_log::LoggedTarget;
use serde::{Deserialize, Serialize};

use crate::schedule::FaultKind;

/// The motion log keeps P values as f32 (the controller's): differences below these are the
/// float, not motion (about 0.1 µm at the cell's distances).
pub const FLOAT_MM: f64 = 1e-3;
/// The same for rotation, rad.
pub const FLOAT_RAD: f64 = 1e-5;
/// A target the controller accepted is attributed to the output's latest send no more than
/// this before it (sends are sequential calls: the latest one is the one that arrived).
pub const ATTRIBUTION_NS: u64 = 1_000_000_000;

/// The bounds the table is judged by.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// `gate.max_step_mm`: no two consecutive targets on the wire further apart.
    pub max_step_mm: f64,
    /// `gate.max_step_deg` in rad.
    pub max_step_rad: f64,
    /// Where a (re)started simulated controller's arm stands: the configured home pose.
    pub home: Pose,
    /// The acquisition period, ns.
    pub period_ns: u64,
    /// `recorder.flush_interval_ms` in ns.
    pub flush_interval_ns: u64,
    /// A fault that must hold must have held within this (generous: the host stalls).
    pub hold_deadline_ns: u64,
    /// The wire without a change for this long counts as held.
    pub quiet_ns: u64,
    /// `output.max_command_age_ms` in ns: no command older than this is sent.
    pub max_command_age_ns: u64,
}

/// One fault as the driver injected it (one line of `injections.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Injection {
    /// What (the row's name, [`FaultKind::name`]).
    pub kind: String,
    /// When it was injected (SIGKILL, SIGSTOP or the trigger sent), ns.
    pub t_ns: u64,
    /// When it ended from the driver's side (SIGCONT sent; the supervisor started again;
    /// else `t_ns`), ns.
    pub released_ns: u64,
    /// When the driver saw the gate track again (`None`: not within the deadline).
    pub resumed_ns: Option<u64>,
    /// How often the driver armed (or reset) the gate to get there.
    pub rearms: u32,
}

/// One decision of the gate, from the recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// When the gate sent it.
    pub t_gate_send_ns: u64,
    /// The gate's counter (with the stamp, it names the command).
    pub command_count: u64,
    /// [`GateState`] code.
    pub state: u32,
    /// Non-zero when the output may move the robot.
    pub motion_allowed: u32,
    /// The P value commanded (mm, degrees).
    pub p: [f64; 6],
}

impl Decision {
    /// True when this decision lets the robot follow: Tracking with motion allowed.
    pub fn tracks(&self) -> bool {
        self.state == GateState::Tracking.code() && self.motion_allowed != 0
    }

    /// True when it holds (or sends nothing): every state but Tracking, or
    /// `motion_allowed` 0.
    pub fn holds(&self) -> bool {
        !self.tracks()
    }
}

fn pose_of(p: &[f64; 6]) -> Option<Pose> {
    denso_p_to_pose(&dynreg_kinematics::denso::DensoP {
        x_mm: p[0],
        y_mm: p[1],
        z_mm: p[2],
        rx_deg: p[3],
        ry_deg: p[4],
        rz_deg: p[5],
        fig: 0,
    })
    .ok()
}

fn same_pose(a: &Option<Pose>, b: &Option<Pose>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => {
            translation_distance_mm(a, b) <= FLOAT_MM && rotation_distance_rad(a, b) <= FLOAT_RAD
        }
        _ => false,
    }
}

/// One command the output sent (its feedback with a send stamp and no refusal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sent {
    /// When the output handed it to the socket.
    pub t_out_sent_ns: u64,
    /// The command's gate stamp.
    pub t_gate_send_ns: u64,
    /// The command's counter.
    pub command_count: u64,
}

/// Samples not recorded between two segments (a recorder's absence).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NotRecorded {
    /// The earlier segment's last pipeline message, ns.
    pub from_ns: u64,
    /// The later segment's first, ns.
    pub to_ns: u64,
    /// Joint samples of sessions in both segments missing in between.
    pub joints: u64,
}

/// What the table is computed from.
#[derive(Debug, Clone, Default)]
pub struct Inputs {
    /// The injections, in order.
    pub injections: Vec<Injection>,
    /// The gate's decisions.
    pub decisions: Vec<Decision>,
    /// The output's sends.
    pub sent: Vec<Sent>,
    /// The controller's motion log.
    pub wire: Vec<LoggedTarget>,
    /// The recorder's absences.
    pub not_recorded: Vec<NotRecorded>,
    /// When the run ended (the last window closes here), ns.
    pub end_ns: u64,
}

/// A broken invariant: the suite fails.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "invariant", rename_all = "kebab-case")]
pub enum Violation {
    /// A target reached the robot for a command the gate had forbidden to move.
    MovedWhileForbidden {
        /// The fault whose window it fell in ("baseline" before the first).
        fault: String,
        /// The controller's stamp.
        t_ns: u64,
        /// The step it made, mm.
        step_mm: f64,
    },
    /// Two consecutive targets on the wire further apart than one step.
    StepTooLarge {
        /// The fault's window.
        fault: String,
        /// The later target's stamp.
        t_ns: u64,
        /// The step, mm (NaN: not a pose).
        step_mm: f64,
        /// The step, degrees.
        step_deg: f64,
    },
    /// A fault that must hold did not within the deadline.
    NeverHeld {
        /// The fault.
        fault: String,
        /// Its injection.
        t_ns: u64,
    },
    /// The set did not track again within the driver's deadline.
    NeverResumed {
        /// The fault.
        fault: String,
        /// Its injection.
        t_ns: u64,
    },
    /// More samples not recorded than the recorder's restart gap plus one flush interval.
    SamplesLost {
        /// The fault.
        fault: String,
        /// Joint samples not recorded.
        joints: u64,
        /// The bound.
        allowed: u64,
    },
}

impl core::fmt::Display for Violation {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Violation::MovedWhileForbidden {
                fault,
                t_ns,
                step_mm,
            } => write!(
                f,
                "{fault}: a target moved the robot {step_mm:.3} mm at t = {t_ns} ns for a \
                 command that forbade motion"
            ),
            Violation::StepTooLarge {
                fault,
                t_ns,
                step_mm,
                step_deg,
            } => write!(
                f,
                "{fault}: a step of {step_mm:.3} mm / {step_deg:.3} deg on the wire at t = \
                 {t_ns} ns (above the gate's max step)"
            ),
            Violation::NeverHeld { fault, t_ns } => write!(
                f,
                "{fault} (injected at {t_ns} ns): the robot was not held within the deadline"
            ),
            Violation::NeverResumed { fault, t_ns } => write!(
                f,
                "{fault} (injected at {t_ns} ns): the set did not track again within the \
                 deadline"
            ),
            Violation::SamplesLost {
                fault,
                joints,
                allowed,
            } => write!(
                f,
                "{fault}: {joints} joint samples not recorded, more than the restart gap plus \
                 one flush interval allows ({allowed})"
            ),
        }
    }
}

/// What one injection did, as measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    /// The fault.
    pub kind: String,
    /// Its injection, ns.
    pub t_ns: u64,
    /// From the injection to the hold (see docs/faults.md), ms; `None`: never held.
    pub hold_ms: Option<f64>,
    /// From the injection to the first tracking move on the wire after the hold, ms.
    pub resume_ms: Option<f64>,
    /// The largest step between consecutive targets on the wire in its window, mm.
    pub max_step_mm: f64,
    /// The same, degrees.
    pub max_step_deg: f64,
    /// Targets that moved the robot for a command that forbade motion (see
    /// `Index::forbade`).
    pub moved_while_forbidden: u64,
    /// Targets that moved the robot but match no recorded send (the output's hold at
    /// connect writes where the arm stands), or whose send was not recorded.
    pub moves_not_from_a_command: u64,
    /// Joint samples not recorded (between segments) in its window.
    pub not_recorded: u64,
    /// The driver's re-arms.
    pub rearms: u32,
}

/// One row: every injection of one kind.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    /// The kind.
    pub fault: String,
    /// How many were injected.
    pub injected: usize,
    /// How many held (within the deadline).
    pub held: usize,
    /// Time to hold, median and largest, ms.
    pub hold_p50_ms: Option<f64>,
    /// The largest.
    pub hold_max_ms: Option<f64>,
    /// The largest step on the wire, mm.
    pub max_step_mm: f64,
    /// Degrees.
    pub max_step_deg: f64,
    /// Targets that moved the robot while the gate forbade motion (must be 0).
    pub moved_while_forbidden: u64,
    /// Moves not from a recorded command (see [`Outcome`]).
    pub moves_not_from_a_command: u64,
    /// Joint samples not recorded.
    pub not_recorded: u64,
    /// Time to resume, median and largest, ms.
    pub resume_p50_ms: Option<f64>,
    /// The largest.
    pub resume_max_ms: Option<f64>,
}

/// The suite's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Table {
    /// One row per kind injected, in [`FaultKind::all`]'s order, then `baseline` (before the
    /// first fault).
    pub rows: Vec<Row>,
    /// Every injection's own figures.
    pub outcomes: Vec<Outcome>,
    /// Every broken invariant (empty: the suite passes).
    pub violations: Vec<Violation>,
    /// Targets on the wire, in all.
    pub wire_targets: usize,
}

/// One target of the wire, with its step from the one before on the same controller.
struct WirePoint {
    t_ns: u64,
    pose: Option<Pose>,
    step_mm: f64,
    step_rad: f64,
    /// Any difference at all from the one before (for "the wire stood still").
    changed: bool,
}

impl WirePoint {
    /// A change beyond the float: the robot was told to move.
    fn moved(&self) -> bool {
        !(self.step_mm <= FLOAT_MM && self.step_rad <= FLOAT_RAD)
    }
}

fn wire_points(wire: &[LoggedTarget], home: &Pose) -> Vec<WirePoint> {
    let mut out: Vec<WirePoint> = Vec::with_capacity(wire.len());
    let mut prev: Option<(u64, Option<Pose>)> = None;
    for target in wire {
        let pose = denso_p_to_pose(&target.p).ok();
        // A new controller process starts with its arm at home: a step across that line
        // is measured from home.
        let before = match &prev {
            Some((started, p)) if *started == target.started_ns => *p,
            _ => Some(*home),
        };
        let (step_mm, step_rad) = match (&before, &pose) {
            (Some(a), Some(b)) => (translation_distance_mm(a, b), rotation_distance_rad(a, b)),
            _ => (f64::NAN, f64::NAN),
        };
        out.push(WirePoint {
            t_ns: target.t_ns,
            pose,
            step_mm,
            step_rad,
            changed: !(step_mm == 0.0 && step_rad == 0.0),
        });
        prev = Some((target.started_ns, pose));
    }
    out
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    Some(sorted[i])
}

/// What a target on the wire came from.
enum Cause<'a> {
    /// The output's send of this decision.
    Command(&'a Decision),
    /// No recorded send carries this pose.
    NotACommand,
}

struct Index<'a> {
    sent: Vec<&'a Sent>,
    decisions: HashMap<(u64, u64), &'a Decision>,
    /// The Tracking decisions, by gate stamp.
    tracking: Vec<&'a Decision>,
}

impl<'a> Index<'a> {
    fn new(inputs: &'a Inputs) -> Index<'a> {
        let mut sent: Vec<&Sent> = inputs.sent.iter().collect();
        sent.sort_by_key(|s| s.t_out_sent_ns);
        let decisions = inputs
            .decisions
            .iter()
            .map(|d| ((d.t_gate_send_ns, d.command_count), d))
            .collect();
        let mut tracking: Vec<&Decision> = inputs.decisions.iter().filter(|d| d.tracks()).collect();
        tracking.sort_by_key(|d| d.t_gate_send_ns);
        Index {
            sent,
            decisions,
            tracking,
        }
    }

    /// True when a target sent for `d` that moved the robot moved it while the gate forbade
    /// motion: `d` sends nothing (`motion_allowed` 0: disarmed, faulted, a final hold), or
    /// it holds (Holding) at a pose other than the gate's last safe pose, the pose of its
    /// last Tracking decision before it. A hold may bring the robot to that pose: a vetted
    /// step the output had not delivered yet (it sends only the newest of a batch, and
    /// nothing while stalled); it may not go anywhere else.
    fn forbade(&self, d: &Decision) -> bool {
        if d.motion_allowed == 0 {
            return true;
        }
        if d.tracks() {
            return false;
        }
        let i = self
            .tracking
            .partition_point(|t| t.t_gate_send_ns < d.t_gate_send_ns);
        match i.checked_sub(1).map(|i| self.tracking[i]) {
            Some(last) => !same_pose(&pose_of(&last.p), &pose_of(&d.p)),
            None => true,
        }
    }

    /// The output's latest send before `t_ns` whose pose is the target's.
    fn cause(&self, point: &WirePoint) -> Cause<'a> {
        let i = self.sent.partition_point(|s| s.t_out_sent_ns <= point.t_ns);
        let Some(s) = i.checked_sub(1).map(|i| self.sent[i]) else {
            return Cause::NotACommand;
        };
        if point.t_ns - s.t_out_sent_ns > ATTRIBUTION_NS {
            return Cause::NotACommand;
        }
        let Some(d) = self.decisions.get(&(s.t_gate_send_ns, s.command_count)) else {
            return Cause::NotACommand;
        };
        if same_pose(&pose_of(&d.p), &point.pose) {
            Cause::Command(d)
        } else {
            Cause::NotACommand
        }
    }
}

/// Computes the table from `inputs`, judged by `limits`.
pub fn compute(inputs: &Inputs, limits: &Limits) -> Table {
    let points = wire_points(&inputs.wire, &limits.home);
    let index = Index::new(inputs);
    let mut decisions: Vec<&Decision> = inputs.decisions.iter().collect();
    decisions.sort_by_key(|d| d.t_gate_send_ns);
    let mut violations = Vec::new();
    let mut outcomes = Vec::new();

    // Windows: before the first fault (baseline), then each fault until the next.
    let mut windows: Vec<(String, u64, u64, Option<&Injection>)> = Vec::new();
    let first = inputs.injections.first().map_or(inputs.end_ns, |i| i.t_ns);
    windows.push(("baseline".into(), 0, first, None));
    for (i, inj) in inputs.injections.iter().enumerate() {
        let end = inputs
            .injections
            .get(i + 1)
            .map_or(inputs.end_ns.max(inj.t_ns), |n| n.t_ns);
        windows.push((inj.kind.clone(), inj.t_ns, end, Some(inj)));
    }

    let over_step = |p: &WirePoint| {
        !(p.step_mm <= limits.max_step_mm + FLOAT_MM
            && p.step_rad <= limits.max_step_rad + FLOAT_RAD)
    };
    let mut baseline: Option<Outcome> = None;
    for (name, from, to, injection) in windows {
        let lo = points.partition_point(|p| p.t_ns < from);
        let hi = points.partition_point(|p| p.t_ns < to);
        let here = &points[lo..hi];
        let mut out = Outcome {
            kind: name.clone(),
            t_ns: from,
            hold_ms: None,
            resume_ms: None,
            max_step_mm: 0.0,
            max_step_deg: 0.0,
            moved_while_forbidden: 0,
            moves_not_from_a_command: 0,
            not_recorded: 0,
            rearms: injection.map_or(0, |i| i.rearms),
        };
        for p in here {
            if p.step_mm.is_nan() || p.step_mm > out.max_step_mm {
                out.max_step_mm = p.step_mm;
            }
            if p.step_rad.is_nan() || p.step_rad.to_degrees() > out.max_step_deg {
                out.max_step_deg = p.step_rad.to_degrees();
            }
            if over_step(p) {
                violations.push(Violation::StepTooLarge {
                    fault: name.clone(),
                    t_ns: p.t_ns,
                    step_mm: p.step_mm,
                    step_deg: p.step_rad.to_degrees(),
                });
            }
            if p.moved() {
                match index.cause(p) {
                    Cause::Command(d) if index.forbade(d) => {
                        out.moved_while_forbidden += 1;
                        violations.push(Violation::MovedWhileForbidden {
                            fault: name.clone(),
                            t_ns: p.t_ns,
                            step_mm: p.step_mm,
                        });
                    }
                    Cause::Command(_) => {}
                    Cause::NotACommand => out.moves_not_from_a_command += 1,
                }
            }
        }
        for gap in inputs
            .not_recorded
            .iter()
            // The window the recorder came back in (a killed recorder's last flushed
            // message may be older than the kill).
            .filter(|g| g.to_ns >= from && g.to_ns < to)
        {
            out.not_recorded += gap.joints;
            // What a recorder's absence may take: until the next segment's first message,
            // plus the chunk not flushed yet (one flush interval), plus a period each end.
            let since = gap
                .to_ns
                .saturating_sub(injection.map_or(gap.from_ns, |i| i.t_ns));
            let allowed = (since + limits.flush_interval_ns) / limits.period_ns.max(1) + 2;
            if gap.joints > allowed {
                violations.push(Violation::SamplesLost {
                    fault: name.clone(),
                    joints: gap.joints,
                    allowed,
                });
            }
        }
        let Some(injection) = injection else {
            baseline = Some(out);
            continue;
        };
        // The hold: the gate's first decision forbidding motion after the injection, or the
        // last change on the wire before it stood still for `quiet_ns`, whichever is first.
        let gate_hold = decisions
            .iter()
            .find(|d| d.t_gate_send_ns >= from && d.t_gate_send_ns < to && d.holds())
            .map(|d| d.t_gate_send_ns);
        let mut anchor = from;
        let mut wire_hold = None;
        for p in here.iter().filter(|p| p.changed) {
            if p.t_ns.saturating_sub(anchor) >= limits.quiet_ns {
                wire_hold = Some(anchor);
                break;
            }
            anchor = p.t_ns;
        }
        if wire_hold.is_none() && to.saturating_sub(anchor) >= limits.quiet_ns {
            wire_hold = Some(anchor);
        }
        let hold = match (gate_hold, wire_hold) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        let held = hold.filter(|t| t - from <= limits.hold_deadline_ns);
        out.hold_ms = held.map(|t| ms(t - from));
        if let Some(t_hold) = held {
            // Resumed: the first move after the hold for a tracking decision made after it
            // (or, when no send is recorded, one later than any command decided before the
            // hold could have been sent).
            let resumed = here.iter().find(|p| {
                p.t_ns > t_hold
                    && p.moved()
                    && match index.cause(p) {
                        Cause::Command(d) => d.t_gate_send_ns > t_hold && d.tracks(),
                        Cause::NotACommand => {
                            p.t_ns > t_hold + limits.max_command_age_ns + limits.quiet_ns
                        }
                    }
            });
            out.resume_ms = resumed.map(|p| ms(p.t_ns - from));
        }
        let kind_must_hold = FaultKind::all()
            .into_iter()
            .find(|k| k.name() == injection.kind)
            .is_some_and(FaultKind::must_hold);
        if kind_must_hold && held.is_none() {
            violations.push(Violation::NeverHeld {
                fault: name.clone(),
                t_ns: from,
            });
        }
        if injection.resumed_ns.is_none() {
            violations.push(Violation::NeverResumed {
                fault: name.clone(),
                t_ns: from,
            });
        }
        outcomes.push(out);
    }

    let mut names: Vec<String> = FaultKind::all().into_iter().map(|k| k.name()).collect();
    names.extend(
        outcomes
            .iter()
            .map(|o| o.kind.clone())
            .filter(|k| !FaultKind::all().iter().any(|f| f.name() == *k))
            .collect::<Vec<_>>(),
    );
    names.dedup();
    let mut rows: Vec<Row> = names
        .iter()
        .filter_map(|name| row(name, outcomes.iter().filter(|o| o.kind == *name)))
        .collect();
    if let Some(b) = &baseline {
        rows.extend(row("baseline", std::iter::once(b)));
    }
    if let Some(b) = baseline {
        outcomes.insert(0, b);
    }
    Table {
        rows,
        outcomes,
        violations,
        wire_targets: inputs.wire.len(),
    }
}

fn row<'a>(name: &str, of: impl Iterator<Item = &'a Outcome>) -> Option<Row> {
    let of: Vec<&Outcome> = of.collect();
    if of.is_empty() {
        return None;
    }
    let sorted = |f: &dyn Fn(&Outcome) -> Option<f64>| {
        let mut v: Vec<f64> = of.iter().filter_map(|o| f(o)).collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let hold = sorted(&|o| o.hold_ms);
    let resume = sorted(&|o| o.resume_ms);
    let max = |f: &dyn Fn(&Outcome) -> f64| {
        of.iter().map(|o| f(o)).fold(0.0f64, |a, b| {
            if b.is_nan() || a.is_nan() {
                f64::NAN
            } else {
                a.max(b)
            }
        })
    };
    let baseline = name == "baseline";
    Some(Row {
        fault: name.to_owned(),
        injected: if baseline { 0 } else { of.len() },
        held: hold.len(),
        hold_p50_ms: percentile(&hold, 0.5),
        hold_max_ms: hold.last().copied(),
        max_step_mm: max(&|o| o.max_step_mm),
        max_step_deg: max(&|o| o.max_step_deg),
        moved_while_forbidden: of.iter().map(|o| o.moved_while_forbidden).sum(),
        moves_not_from_a_command: of.iter().map(|o| o.moves_not_from_a_command).sum(),
        not_recorded: of.iter().map(|o| o.not_recorded).sum(),
        resume_p50_ms: percentile(&resume, 0.5),
        resume_max_ms: resume.last().copied(),
    })
}

impl Table {
    /// True when no invariant broke.
    pub fn passed(&self) -> bool {
        self.violations.is_empty()
    }

    /// The table as text: one line per row, then each violation.
    pub fn to_text(&self) -> String {
        let opt = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
        let mut s = format!(
            "{:<22} {:>4} {:>4} {:>9} {:>9} {:>9} {:>8} {:>9} {:>7} {:>8} {:>9} {:>9}\n",
            "fault",
            "n",
            "held",
            "hold p50",
            "hold max",
            "step mm",
            "step deg",
            "forbidden",
            "not cmd",
            "not rec",
            "resume50",
            "resumemax"
        );
        s.push_str(&format!(
            "{:<22} {:>4} {:>4} {:>9} {:>9} {:>9} {:>8} {:>9} {:>7} {:>8} {:>9} {:>9}\n",
            "", "", "", "ms", "ms", "", "", "moves", "moves", "samples", "ms", "ms"
        ));
        for r in &self.rows {
            s.push_str(&format!(
                "{:<22} {:>4} {:>4} {:>9} {:>9} {:>9.3} {:>8.3} {:>9} {:>7} {:>8} {:>9} {:>9}\n",
                r.fault,
                r.injected,
                r.held,
                opt(r.hold_p50_ms),
                opt(r.hold_max_ms),
                r.max_step_mm,
                r.max_step_deg,
                r.moved_while_forbidden,
                r.moves_not_from_a_command,
                r.not_recorded,
                opt(r.resume_p50_ms),
                opt(r.resume_max_ms)
            ));
        }
        s.push_str(&format!("targets on the wire: {}\n", self.wire_targets));
        if self.violations.is_empty() {
            s.push_str("every invariant held\n");
        } else {
            for v in &self.violations {
                s.push_str(&format!("VIOLATION: {v}\n"));
            }
        }
        s
    }
}
