//! The cell's frames as Foxglove `foxglove.FrameTransform` messages, so that Foxglove's 3D
//! panel shows the robot base, the digitizer base, the jaw's implant site and the drill tip
//! (target, commanded, actual) with no set-up, in a recording and in the live view
//! (`dynreg-foxglove`) alike.
//!
//! [`CellFrames`] turns the pipeline's payloads into transforms at a bounded rate: each
//! frame at most once per [`FRAME_PERIOD_NS`] of the payload's own time (50 Hz, not every
//! 2 ms sample: a 3D view needs no more, and the frames are 2 % of a recording's message bytes), the
//! constant digitizer base once per acquisition session (a new session, a restarted
//! recorder or view: a new calibration may come with either), and in the live view also
//! every [`STATIC_FRAME_PERIOD_NS`], so that a client that connects later finds it. Each
//! frame's stamps only go forward within a session: target, command and feedback stamp
//! with different clocks of the timeline, and a frame is sent from one of them only when
//! its stamp is newer than the one it was last sent with. Only poses that mean something are sent: the implant site of a target
//! computed from a valid sample, the target tool of a registered one, the commanded tool of
//! a command that allows motion, the actual tool of feedback that read a pose back.
//!
//! Foxglove's conventions (its schema `foxglove.FrameTransform`): translation in metres
//! (dynreg's millimetres / 1000), rotation a unit quaternion `x, y, z, w`, `timestamp`
//! `{sec, nsec}`; dynreg writes the payload's `CLOCK_MONOTONIC` time there, the clock of
//! the recording's log times, so the transforms line up with the rest of the recording.

#![allow(non_snake_case)]

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::from_rows;
use dynreg_messages::{Command, Feedback, Target, TargetFlags};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// The schema name Foxglove recognises.
pub const FRAME_TRANSFORM_SCHEMA: &str = "foxglove.FrameTransform";
/// The channel's suffix: `<instance>/tf` (`dynreg/tf`).
pub const FRAMES_SUFFIX: &str = "tf";
/// A moving frame is sent at most this often (of its payload's time): 50 Hz.
pub const FRAME_PERIOD_NS: u64 = 20_000_000;
/// The live view repeats the constant digitizer base this often (a recording sends it once a
/// session).
pub const STATIC_FRAME_PERIOD_NS: u64 = 1_000_000_000;

/// Frame names (free text for Foxglove; these are docs/frames.md's frames).
pub mod frame {
    /// `D0`, the robot's base: the root of the tree.
    pub const ROBOT_BASE: &str = "robot_base";
    /// `M0`, the digitizer's base (`T_D0_M0`).
    pub const DIGITIZER_BASE: &str = "digitizer_base";
    /// The implant site on the jaw (`Target.T_D0_implant`).
    pub const IMPLANT: &str = "implant";
    /// The drill tip registration asks for (`Target.T_D0_D6 · T_D6_tool`).
    pub const TOOL_TARGET: &str = "tool_target";
    /// The drill tip the gate let through (`Command.T_D0_D6 · T_D6_tool`).
    pub const TOOL_COMMANDED: &str = "tool_commanded";
    /// The drill tip the robot reported (`Feedback.T_D0_D6_actual · T_D6_tool`).
    pub const TOOL_ACTUAL: &str = "tool_actual";
    /// Every child frame, in the order [`super::CellFrames`] tracks them.
    pub const CHILDREN: [&str; 5] = [
        DIGITIZER_BASE,
        IMPLANT,
        TOOL_TARGET,
        TOOL_COMMANDED,
        TOOL_ACTUAL,
    ];
}

/// Foxglove's time: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, below 1e9.
    pub nsec: u32,
}

impl Time {
    /// From nanoseconds (of `CLOCK_MONOTONIC`: far from the 2106 limit of `u32` seconds).
    pub fn from_ns(ns: u64) -> Time {
        Time {
            sec: (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Back to nanoseconds.
    pub fn to_ns(self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nsec)
    }
}

/// A translation, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// A unit quaternion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x (i).
    pub x: f64,
    /// y (j).
    pub y: f64,
    /// z (k).
    pub z: f64,
    /// w (the real part).
    pub w: f64,
}

/// One `foxglove.FrameTransform`: the pose of `child_frame_id` in `parent_frame_id`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameTransform {
    /// When the pose held.
    pub timestamp: Time,
    /// The parent frame (one of [`frame`]'s names when written: borrowed, so a frame costs
    /// no allocation; owned when read back).
    pub parent_frame_id: Cow<'static, str>,
    /// The child frame.
    pub child_frame_id: Cow<'static, str>,
    /// The child's origin in the parent, metres.
    pub translation: Vector3,
    /// The child's orientation in the parent.
    pub rotation: Quaternion,
}

impl FrameTransform {
    /// `T_parent_child` (dynreg's pose, mm) at `t_ns` as Foxglove's message (m).
    pub fn from_pose(
        parent: &'static str,
        child: &'static str,
        t_ns: u64,
        T_parent_child: &Pose,
    ) -> Self {
        let t = &T_parent_child.translation.vector;
        let q = T_parent_child.rotation.coords;
        FrameTransform {
            timestamp: Time::from_ns(t_ns),
            parent_frame_id: Cow::Borrowed(parent),
            child_frame_id: Cow::Borrowed(child),
            translation: Vector3 {
                x: t[0] / 1000.0,
                y: t[1] / 1000.0,
                z: t[2] / 1000.0,
            },
            rotation: Quaternion {
                x: q[0],
                y: q[1],
                z: q[2],
                w: q[3],
            },
        }
    }
}

/// Which clock a [`FrameTransform`]'s `timestamp` is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StampClock {
    /// `CLOCK_MONOTONIC`, the recording's log times.
    Monotonic,
    /// `CLOCK_REALTIME` (wall clock), what a live Foxglove connection places messages by.
    Realtime,
}

impl StampClock {
    fn describe(self) -> &'static str {
        match self {
            StampClock::Monotonic => {
                "When the pose held (CLOCK_MONOTONIC, as the recording's log times)"
            }
            StampClock::Realtime => {
                "When the pose held (CLOCK_REALTIME, wall clock: the live view's timeline)"
            }
        }
    }
}

/// The JSON schema of [`FrameTransform`] (encoding `jsonschema`) as a recording writes it,
/// with Foxglove's field names and types.
pub fn frame_transform_schema() -> String {
    frame_transform_schema_on(StampClock::Monotonic)
}

/// The same, its timestamps described as on `clock`.
pub fn frame_transform_schema_on(clock: StampClock) -> String {
    let number = |d: &str| serde_json::json!({ "type": "number", "description": d });
    let schema = serde_json::json!({
        "title": FRAME_TRANSFORM_SCHEMA,
        "description": "The pose of a child frame in its parent frame (dynreg: the cell's frames, docs/foxglove.md)",
        "type": "object",
        "properties": {
            "timestamp": {
                "type": "object",
                "title": "time",
                "description": clock.describe(),
                "properties": {
                    "sec": { "type": "integer", "minimum": 0 },
                    "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 }
                }
            },
            "parent_frame_id": { "type": "string", "description": "The parent frame" },
            "child_frame_id": { "type": "string", "description": "The child frame" },
            "translation": {
                "title": "foxglove.Vector3",
                "description": "The child's origin in the parent frame, metres",
                "type": "object",
                "properties": { "x": number("x, m"), "y": number("y, m"), "z": number("z, m") },
                "required": ["x", "y", "z"]
            },
            "rotation": {
                "title": "foxglove.Quaternion",
                "description": "The child's orientation in the parent frame, a unit quaternion",
                "type": "object",
                "properties": {
                    "x": number("x"), "y": number("y"), "z": number("z"), "w": number("w")
                },
                "required": ["x", "y", "z", "w"]
            }
        },
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]
    });
    schema.to_string()
}

/// Which frames to send when, from the pipeline's payloads (a pure function of them: the
/// rate is measured on the payloads' own stamps).
#[derive(Debug, Clone)]
pub struct CellFrames {
    T_D0_M0: Pose,
    T_D6_tool: Pose,
    /// Per child of [`frame::CHILDREN`]: the stamp it was last sent with (this session).
    last_ns: [Option<u64>; frame::CHILDREN.len()],
    /// The acquisition session of the payloads (`None` until one names its session).
    session: Option<u64>,
    /// How often the static frame is repeated within a session (`None`: never).
    static_repeat_ns: Option<u64>,
}

impl CellFrames {
    /// The cell's constant transforms: the digitizer base and the tool (`[cell]`).
    pub fn new(T_D0_M0: Pose, T_D6_tool: Pose) -> Self {
        Self {
            T_D0_M0,
            T_D6_tool,
            last_ns: [None; frame::CHILDREN.len()],
            session: None,
            static_repeat_ns: None,
        }
    }

    /// The same, repeating the static frame every `period_ns` (the live view: a client that
    /// connects later must find it).
    pub fn repeating_static(mut self, period_ns: u64) -> Self {
        self.static_repeat_ns = Some(period_ns);
        self
    }

    /// The payloads now come from acquisition session `session` (0: the payload does not
    /// say, as the output's idle feedback): another session starts every frame afresh, its
    /// stamps may begin anywhere (a replay, a restarted acquisition).
    fn enter(&mut self, session: u64) {
        if session == 0 {
            return;
        }
        match self.session {
            Some(s) if s == session => {}
            Some(_) => {
                self.session = Some(session);
                self.last_ns = [None; frame::CHILDREN.len()];
            }
            None => self.session = Some(session),
        }
    }

    /// True when frame `i` is due at `t_ns` (and marks it sent): the first time in the
    /// session, or a period after the last; never with a stamp older than the last.
    fn due(&mut self, i: usize, t_ns: u64, period_ns: u64) -> bool {
        let due = match self.last_ns[i] {
            None => true,
            Some(last) => t_ns > last && t_ns - last >= period_ns,
        };
        if due {
            self.last_ns[i] = Some(t_ns);
        }
        due
    }

    fn push(&mut self, out: &mut Vec<FrameTransform>, i: usize, t_ns: u64, pose: Pose) {
        let period = if i == 0 {
            self.static_repeat_ns.unwrap_or(u64::MAX)
        } else {
            FRAME_PERIOD_NS
        };
        if t_ns != 0 && self.due(i, t_ns, period) {
            out.push(FrameTransform::from_pose(
                frame::ROBOT_BASE,
                frame::CHILDREN[i],
                t_ns,
                &pose,
            ));
        }
    }

    fn base(&mut self, out: &mut Vec<FrameTransform>, t_ns: u64) {
        let T_D0_M0 = self.T_D0_M0;
        self.push(out, 0, t_ns, T_D0_M0);
    }

    /// A target: the implant site (unless the sample was invalid or had no model) and the
    /// drill tip it asks for (when registered), at the sample's time.
    pub fn target(&mut self, t: &Target, out: &mut Vec<FrameTransform>) {
        let at = t.header.timeline.t_sample_ns;
        self.enter(t.header.session);
        self.base(out, at);
        let flags = TargetFlags(t.flags);
        if flags.intersects(TargetFlags::INVALID_INPUT | TargetFlags::NO_MODEL) {
            return;
        }
        if let Ok(T_D0_implant) = from_rows(&t.T_D0_implant) {
            self.push(out, 1, at, T_D0_implant);
        }
        if flags.contains(TargetFlags::REGISTERED)
            && let Ok(T_D0_D6) = from_rows(&t.T_D0_D6)
        {
            self.push(out, 2, at, T_D0_D6 * self.T_D6_tool);
        }
    }

    /// A command that allows motion: the drill tip commanded, at the gate's send time.
    pub fn command(&mut self, c: &Command, out: &mut Vec<FrameTransform>) {
        let at = c.header.timeline.t_gate_send_ns;
        self.enter(c.header.session);
        self.base(out, at);
        if c.motion_allowed != 0
            && let Ok(T_D0_D6) = from_rows(&c.T_D0_D6)
        {
            self.push(out, 3, at, T_D0_D6 * self.T_D6_tool);
        }
    }

    /// Feedback with a pose read back: the actual drill tip, when it was read.
    pub fn feedback(&mut self, f: &Feedback, out: &mut Vec<FrameTransform>) {
        let at = f.t_feedback_ns;
        self.enter(f.header.session);
        self.base(out, at);
        if f.pose_valid != 0
            && let Ok(T_D0_D6) = from_rows(&f.T_D0_D6_actual)
        {
            self.push(out, 4, at, T_D0_D6 * self.T_D6_tool);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::pose::{from_translation_xyz_fixed_deg, to_rows};

    fn cell() -> CellFrames {
        CellFrames::new(
            from_translation_xyz_fixed_deg([400.0, -200.0, 0.0], [0.0, 0.0, 90.0]),
            from_translation_xyz_fixed_deg([0.0, 0.0, 150.0], [0.0, 0.0, 0.0]),
        )
    }

    fn target(t_ns: u64, registered: bool) -> Target {
        let mut t = Target::default();
        t.header.session = 1;
        t.header.timeline.t_sample_ns = t_ns;
        t.T_D0_implant = to_rows(&from_translation_xyz_fixed_deg(
            [600.0, 0.0, 300.0],
            [10.0, 0.0, 0.0],
        ));
        t.T_D0_D6 = to_rows(&from_translation_xyz_fixed_deg(
            [600.0, 0.0, 500.0],
            [180.0, 0.0, 0.0],
        ));
        t.flags = if registered {
            TargetFlags::REGISTERED.bits()
        } else {
            0
        };
        t
    }

    fn children(out: &[FrameTransform]) -> Vec<&str> {
        out.iter().map(|f| &*f.child_frame_id).collect()
    }

    #[test]
    fn a_registered_target_gives_the_base_the_implant_and_the_target_tool() {
        let mut frames = cell();
        let mut out = Vec::new();
        frames.target(&target(5_000_000_000, true), &mut out);
        assert_eq!(children(&out), ["digitizer_base", "implant", "tool_target"]);
        let implant = &out[1];
        assert_eq!(implant.parent_frame_id, "robot_base");
        assert_eq!(implant.timestamp, Time { sec: 5, nsec: 0 });
        // Millimetres to metres; the x-rotation of 10 degrees as a quaternion.
        assert_eq!(
            (
                implant.translation.x,
                implant.translation.y,
                implant.translation.z
            ),
            (0.6, 0.0, 0.3)
        );
        let half = 5f64.to_radians();
        assert!((implant.rotation.x - half.sin()).abs() < 1e-12);
        assert!((implant.rotation.w - half.cos()).abs() < 1e-12);
        // The tool: 150 mm along the flange's z, which the 180-degree roll points down.
        let tool = &out[2];
        assert!((tool.translation.z - 0.35).abs() < 1e-12, "{tool:?}");
    }

    #[test]
    fn each_moving_frame_is_sent_at_most_every_20_ms_of_its_own_time() {
        let mut frames = cell();
        let mut out = Vec::new();
        // One second of targets at 500 Hz.
        for i in 0..500u64 {
            frames.target(&target(1_000_000_000 + i * 2_000_000, true), &mut out);
        }
        let count = |c: &str| out.iter().filter(|f| f.child_frame_id == c).count();
        assert_eq!(count("implant"), 50);
        assert_eq!(count("tool_target"), 50);
        assert_eq!(count("digitizer_base"), 1);
        // A stamp going backwards in the session is not sent: stamps only go forward.
        out.clear();
        frames.target(&target(1_000_000, true), &mut out);
        assert!(out.is_empty(), "{out:?}");
        // Another session (a replay, a restarted acquisition) starts afresh, static frame
        // included, wherever its stamps begin.
        let mut replay = target(1_000_000, true);
        replay.header.session = 77;
        frames.target(&replay, &mut out);
        assert_eq!(children(&out), ["digitizer_base", "implant", "tool_target"]);
    }

    #[test]
    fn the_static_frame_goes_once_a_session_with_stamps_that_only_go_forward() {
        let mut frames = cell();
        let mut out = Vec::new();
        // 10 s of targets, commands and feedback of one session, each stamped on its own
        // clock of the timeline (the feedback's read time lags the sample by up to 10 ms).
        for i in 0..5000u64 {
            let t = 1_000_000_000 + i * 2_000_000;
            let mut tg = target(t, true);
            tg.header.session = 5;
            frames.target(&tg, &mut out);
            let mut c = Command {
                header: tg.header,
                motion_allowed: 1,
                T_D0_D6: tg.T_D0_D6,
                ..Command::default()
            };
            c.header.timeline.t_gate_send_ns = t + 100_000;
            frames.command(&c, &mut out);
            let f = Feedback {
                header: c.header,
                t_feedback_ns: t.saturating_sub(10_000_000),
                pose_valid: 1,
                T_D0_D6_actual: tg.T_D0_D6,
                ..Feedback::default()
            };
            frames.feedback(&f, &mut out);
        }
        let base: Vec<_> = out
            .iter()
            .filter(|f| f.child_frame_id == "digitizer_base")
            .collect();
        assert_eq!(base.len(), 1, "once in the session");
        for child in frame::CHILDREN {
            let stamps: Vec<u64> = out
                .iter()
                .filter(|f| f.child_frame_id == child)
                .map(|f| f.timestamp.to_ns())
                .collect();
            assert!(
                stamps.windows(2).all(|w| w[0] < w[1]),
                "{child}: stamps go backwards"
            );
        }
        // The live view repeats it once a second of its stamps.
        let mut live = cell().repeating_static(STATIC_FRAME_PERIOD_NS);
        let mut out = Vec::new();
        for i in 0..5000u64 {
            let mut tg = target(1_000_000_000 + i * 2_000_000, true);
            tg.header.session = 5;
            live.target(&tg, &mut out);
        }
        let base = out
            .iter()
            .filter(|f| f.child_frame_id == "digitizer_base")
            .count();
        assert_eq!(base, 10);
    }

    #[test]
    fn meaningless_poses_are_not_sent() {
        let mut frames = cell();
        let mut out = Vec::new();
        // Not registered: the implant site, but no target tool.
        frames.target(&target(1_000, false), &mut out);
        assert_eq!(children(&out), ["digitizer_base", "implant"]);
        // A NaN pose (the gate rejects it; Foxglove must not draw it).
        let mut bad = target(100_000_000, true);
        bad.T_D0_implant[3] = f64::NAN;
        bad.T_D0_D6[0] = 2.0;
        out.clear();
        frames.target(&bad, &mut out);
        assert!(out.is_empty(), "{out:?}");
        // Invalid input: nothing from that target.
        let mut invalid = target(200_000_000, true);
        invalid.flags |= TargetFlags::INVALID_INPUT.bits();
        frames.target(&invalid, &mut out);
        assert!(out.is_empty(), "{out:?}");
        // A command that allows no motion, feedback without a pose read back.
        let mut c = Command::default();
        c.header.timeline.t_gate_send_ns = 300_000_000;
        c.T_D0_D6 = to_rows(&Pose::identity());
        frames.command(&c, &mut out);
        let mut f = Feedback {
            t_feedback_ns: 300_000_000,
            T_D0_D6_actual: to_rows(&Pose::identity()),
            ..Feedback::default()
        };
        frames.feedback(&f, &mut out);
        assert!(out.is_empty(), "{out:?}");
        c.motion_allowed = 1;
        f.pose_valid = 1;
        frames.command(&c, &mut out);
        frames.feedback(&f, &mut out);
        assert_eq!(children(&out), ["tool_commanded", "tool_actual"]);
        // An unstamped payload is not placed in time.
        out.clear();
        let mut unstamped = target(0, true);
        unstamped.header.timeline.t_sample_ns = 0;
        frames.target(&unstamped, &mut out);
        assert!(out.is_empty(), "{out:?}");
    }

    #[test]
    fn each_schema_names_the_clock_of_its_stamps() {
        let on = |clock| -> String {
            let schema: serde_json::Value =
                serde_json::from_str(&frame_transform_schema_on(clock)).unwrap();
            schema["properties"]["timestamp"]["description"]
                .as_str()
                .unwrap()
                .to_owned()
        };
        assert!(on(StampClock::Monotonic).contains("CLOCK_MONOTONIC"));
        assert!(on(StampClock::Realtime).contains("CLOCK_REALTIME"));
        assert_eq!(
            frame_transform_schema(),
            frame_transform_schema_on(StampClock::Monotonic)
        );
    }

    #[test]
    fn the_schema_names_foxglove_s_fields() {
        let schema: serde_json::Value = serde_json::from_str(&frame_transform_schema()).unwrap();
        assert_eq!(schema["title"], FRAME_TRANSFORM_SCHEMA);
        let encoded =
            serde_json::to_value(FrameTransform::from_pose("a", "b", 1, &Pose::identity()))
                .unwrap();
        let fields: Vec<&String> = encoded.as_object().unwrap().keys().collect();
        let required: Vec<&str> = schema["required"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        let mut fields: Vec<&str> = fields.iter().map(|s| s.as_str()).collect();
        fields.sort();
        let mut required = required.clone();
        required.sort();
        assert_eq!(fields, required);
        assert_eq!(
            encoded["rotation"],
            serde_json::json!({"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0})
        );
        assert_eq!(
            encoded["timestamp"],
            serde_json::json!({"sec": 0, "nsec": 1})
        );
    }
}
