//! A move along the treatment plan (`dynreg step`): the tool-in-implant relation carried from
//! where it is to a plan step's at the feed `[plan] feed_mm_s` / `feed_deg_s`, never as a jump.
//!
//! The interaction (docs/gate.md, "Moving along the plan"):
//! - a step is selected only while the gate does not track (held or disarmed): while it
//!   tracks the request is refused (`step-while-tracking`);
//! - the selection gives the registration a **new id**: the gate holds (`not-registered`)
//!   until an operator arms exactly that id (`dynreg arm --registration ID`), having read the
//!   step, its depth and the distance the drill will travel in the reply;
//! - the move is **pending** until registration sees the gate track that id; then the
//!   relation advances at the feed from the relation of the moment to the step's along a
//!   straight line (drill tip) and the shortest arc, by no more time than the gate's own
//!   commands show it moving the drill under the move ([`PlanMove::on_command`]: tracking,
//!   motion allowed, not approaching, in an unbroken run). Registration's view of the gate
//!   lags it (a hold is heard a sample or more later, and a burst of late samples is
//!   computed before the gate's hold on them is heard): paced by its own clock alone, the
//!   move went on while the drill stood, and the gate's limiter then closed that gap faster
//!   than the feed. Paced by the gate's consent, a hold of any length and cause stops the
//!   relation where the drill was held, give or take the sample or two registration hears
//!   late;
//! - the jaw is tracked meanwhile: every target is the jaw's pose of its sample times the
//!   relation of the moment, so only the along-plan offset is fed slowly;
//! - while pending or under way the targets carry [`dynreg_messages::TargetFlags::PLANNED_MOVE`]
//!   and the distance still to go (`plan_remaining_um`); the gate bounds the relation's rate
//!   of change by the same feed (`plan-jump`).
//!
//! The duration is chosen so that both the drill tip and the flange (`T_D6_tool` away from
//! it) move no faster than the feed: `max((d + θ·L) / feed_mm_s, θ / feed_rad_s)`, with `d`
//! the tip's distance, `θ` the rotation, `L` the tool's length from the flange.

#![allow(non_snake_case)]

use dynreg_kinematics::{Pose, pose};
use dynreg_messages::{Command, GateState, Reasons};

/// The feed of moves along the plan (`[plan] feed_mm_s`, `feed_deg_s`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feed {
    /// mm/s.
    pub mm_s: f64,
    /// deg/s.
    pub deg_s: f64,
}

impl Default for Feed {
    fn default() -> Self {
        Self {
            mm_s: dynreg_config::plan::DEFAULT_FEED_MM_S,
            deg_s: dynreg_config::plan::DEFAULT_FEED_DEG_S,
        }
    }
}

/// The longest stretch of time one sample advances a move: a gap in the samples (lost,
/// late) is not made up in one go.
pub const MAX_ADVANCE_NS: u64 = 20_000_000;

/// The depth of a drill-tip relation: how far below the implant site (the implant frame's
/// origin, its z pointing out of the jaw) the tip lies, mm; negative above it.
pub fn depth_mm(T_implant_tool: &Pose) -> f64 {
    // +0.0: at the implant site the depth is 0, never "-0.0".
    0.0 - T_implant_tool.translation.vector.z
}

/// One move along the plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanMove {
    from: Pose,
    to: Pose,
    /// The step it goes to (0 = the captured relation).
    pub to_step: u32,
    /// The registration id it runs under (the gate must be armed with it).
    pub id: u64,
    duration_ns: u64,
    elapsed_ns: u64,
    last_t_ns: Option<u64>,
    /// The time the gate's commands show it moving the drill under this move: the move
    /// never runs ahead of it.
    consented_ns: u64,
    /// The sample stamp of the gate's previous command, while its run of moving commands
    /// under this move is unbroken.
    last_moving_t_ns: Option<u64>,
    /// The drill tip's distance to travel relative to the jaw, mm.
    pub distance_mm: f64,
    /// The rotation to turn, degrees.
    pub angle_deg: f64,
}

impl PlanMove {
    /// A move from relation `from` to `to` (both `T_implant_tool`) for step `to_step`, under
    /// registration `id`, at `feed`, with the tool `T_D6_tool` (its length bounds the
    /// flange's speed).
    pub fn new(from: Pose, to: Pose, to_step: u32, id: u64, feed: Feed, T_D6_tool: &Pose) -> Self {
        let distance_mm = pose::translation_distance_mm(&from, &to);
        let angle = pose::rotation_distance_rad(&from, &to);
        let lever_mm = T_D6_tool.translation.vector.norm();
        let feed_rad_s = feed.deg_s.to_radians();
        let duration_s = ((distance_mm + angle * lever_mm) / feed.mm_s).max(angle / feed_rad_s);
        Self {
            from,
            to,
            to_step,
            id,
            duration_ns: (duration_s * 1e9).ceil() as u64,
            elapsed_ns: 0,
            last_t_ns: None,
            consented_ns: 0,
            last_moving_t_ns: None,
            distance_mm,
            angle_deg: angle.to_degrees(),
        }
    }

    /// How long the move takes once under way, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_ns as f64 * 1e-9
    }

    /// The fraction done, 0..=1.
    pub fn fraction(&self) -> f64 {
        if self.duration_ns == 0 {
            1.0
        } else {
            (self.elapsed_ns as f64 / self.duration_ns as f64).min(1.0)
        }
    }

    /// True once the gate has tracked it for a while (it left the start).
    pub fn started(&self) -> bool {
        self.elapsed_ns > 0
    }

    /// True at the end.
    pub fn done(&self) -> bool {
        self.elapsed_ns >= self.duration_ns
    }

    /// The drill tip's distance still to travel, mm.
    pub fn remaining_mm(&self) -> f64 {
        self.distance_mm * (1.0 - self.fraction())
    }

    /// The relation now.
    pub fn relation(&self) -> Pose {
        self.from.lerp_slerp(&self.to, self.fraction())
    }

    /// The step's relation (where the move ends).
    pub fn destination(&self) -> Pose {
        self.to
    }

    /// Notes one of the gate's commands, in the order they came. A command that moves the
    /// drill under this move (tracking, motion allowed, not approaching) right after another
    /// such one consents to the time between their samples (at most [`MAX_ADVANCE_NS`]);
    /// anything else (a hold, another registration, an approach that retakes the drill's
    /// place on the jaw after a hold) breaks the run: the time it spans is never consented.
    pub fn on_command(&mut self, command: &Command) {
        let moving = command.registration_id == self.id
            && command.state == GateState::Tracking.code()
            && command.motion_allowed != 0
            && !Reasons(command.reasons).contains(Reasons::APPROACHING);
        let t = command.header.timeline.t_sample_ns;
        if !moving {
            self.last_moving_t_ns = None;
            return;
        }
        if let Some(last) = self.last_moving_t_ns {
            // A repeat of the same sample (a synthetic command) consents to nothing; a
            // stamp going back (a new session) starts the count again.
            let dt = t.saturating_sub(last).min(MAX_ADVANCE_NS);
            self.consented_ns = self.consented_ns.saturating_add(dt);
        }
        self.last_moving_t_ns = Some(t);
    }

    /// Advances to the sample read at `t_sample_ns`; `running` when the gate tracks this
    /// move's registration (otherwise the move waits where it is). It advances by the time
    /// between the samples, never beyond the time the gate consented to
    /// ([`PlanMove::on_command`]), so the relation changes no faster than the feed between
    /// samples and never runs ahead of the drill.
    pub fn advance(&mut self, t_sample_ns: u64, running: bool) {
        if running && let Some(last) = self.last_t_ns {
            let dt = t_sample_ns.saturating_sub(last).min(MAX_ADVANCE_NS);
            // `elapsed ≤ consented` held before, and consent only grows: never backwards.
            self.elapsed_ns = self
                .elapsed_ns
                .saturating_add(dt)
                .min(self.duration_ns)
                .min(self.consented_ns);
        }
        // Stamps go back only across a session change: start the count again from there.
        self.last_t_ns = Some(t_sample_ns);
    }
}

/// The id of a move to `step` from registration `previous`, asked for at `now_ns`: new for
/// every selection (so the gate never takes it for the one it was armed with), never 0.
pub fn move_id(previous: u64, step: u32, now_ns: u64) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in previous
        .to_le_bytes()
        .into_iter()
        .chain(step.to_le_bytes())
        .chain(now_ns.to_le_bytes())
        .chain(*b"plan-move")
    {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    if h == 0 || h == previous { 1 } else { h }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_kinematics::pose::from_translation_xyz_fixed_deg;

    const MS: u64 = 1_000_000;

    fn step(z: f64) -> Pose {
        from_translation_xyz_fixed_deg([0.0, 0.0, z], [180.0, 0.0, 0.0])
    }

    fn tool() -> Pose {
        from_translation_xyz_fixed_deg([0.0, 0.0, 210.0], [0.0, 0.0, 0.0])
    }

    /// The gate's command for the sample read at `t`: `state` under `id`, moving the drill
    /// when tracking.
    fn command(state: GateState, id: u64, t: u64) -> Command {
        let mut c = Command {
            state: state.code(),
            registration_id: id,
            motion_allowed: u32::from(state == GateState::Tracking),
            ..Command::default()
        };
        c.header.timeline.t_sample_ns = t;
        c
    }

    /// One sample at `t` of a gate that tracks the move: its command for the previous
    /// sample heard, then the advance.
    fn tracked(m: &mut PlanMove, t: u64) {
        m.on_command(&command(GateState::Tracking, m.id, t - 2 * MS));
        m.advance(t, true);
    }

    #[test]
    fn a_move_waits_until_running_then_feeds_at_the_feed() {
        let feed = Feed::default();
        let mut m = PlanMove::new(step(30.0), step(-10.0), 3, 7, feed, &tool());
        assert_eq!(m.distance_mm, 40.0);
        assert!((m.duration_s() - 40.0).abs() < 1e-6);
        // Pending: not running, nothing moves however long.
        for k in 0..100 {
            m.advance(k * 2 * MS, false);
        }
        assert_eq!(m.fraction(), 0.0);
        assert!(!m.started());
        let mut prev = m.relation();
        let mut t = 198 * MS;
        for _ in 0..1000 {
            t += 2 * MS;
            tracked(&mut m, t);
            let r = m.relation();
            let d = pose::translation_distance_mm(&prev, &r);
            assert!(d <= feed.mm_s * 0.002 + 1e-9, "{d} mm in 2 ms");
            // The flange relation moves no faster either.
            let (fa, fb) = (prev * tool().inverse(), r * tool().inverse());
            assert!(pose::translation_distance_mm(&fa, &fb) <= feed.mm_s * 0.002 + 1e-9);
            prev = r;
        }
        // 1000 samples; the gate's first command starts its run and consents to nothing:
        // 999 × 2 ms at 1 mm/s.
        assert!(
            (m.remaining_mm() - (40.0 - 1.998)).abs() < 1e-6,
            "{}",
            m.remaining_mm()
        );
        assert!((depth_mm(&m.destination()) - 10.0).abs() < 1e-12);
    }

    #[test]
    fn a_gap_is_not_made_up_and_a_pause_holds_the_relation() {
        let mut m = PlanMove::new(step(0.0), step(-10.0), 3, 7, Feed::default(), &tool());
        m.on_command(&command(GateState::Tracking, 7, 0));
        m.on_command(&command(GateState::Tracking, 7, 1_000 * MS));
        m.advance(0, true);
        m.advance(1_000 * MS, true);
        assert!((m.remaining_mm() - (10.0 - 0.02)).abs() < 1e-9);
        let r = m.relation();
        m.advance(2_000 * MS, false);
        m.advance(3_000 * MS, false);
        assert_eq!(m.relation(), r);
        // Stamps going back (a new session) advance nothing.
        m.advance(5 * MS, true);
        assert_eq!(m.relation(), r);
    }

    #[test]
    fn without_the_gates_consent_the_move_does_not_advance() {
        let mut m = PlanMove::new(step(0.0), step(-10.0), 3, 7, Feed::default(), &tool());
        // Registration believes the gate tracks, but no command shows the drill moving:
        // holds, another registration, an approach, a command without motion.
        let mut approaching = command(GateState::Tracking, 7, 0);
        approaching.reasons = Reasons::APPROACHING.bits();
        let mut still = command(GateState::Tracking, 7, 0);
        still.motion_allowed = 0;
        for k in 0..100u64 {
            let t = k * 2 * MS;
            let mut c = match k % 4 {
                0 => command(GateState::Holding, 7, t),
                1 => command(GateState::Tracking, 8, t),
                2 => approaching,
                _ => still,
            };
            c.header.timeline.t_sample_ns = t;
            m.on_command(&c);
            m.advance(t, true);
        }
        assert_eq!(m.fraction(), 0.0);
    }

    /// The defect of issue 18: the gate holds (a late burst of samples, stale input) while
    /// registration still believes it tracks; the drill stands, so the move must too, and
    /// go on from there at the feed once the gate moves the drill again.
    #[test]
    fn a_hold_registration_has_not_heard_of_stops_the_move_where_the_drill_stood() {
        let feed = Feed {
            mm_s: 4.0,
            deg_s: 1.0,
        };
        let mut m = PlanMove::new(step(30.0), step(0.0), 2, 7, feed, &tool());
        let mut t = 0;
        m.advance(t, true);
        // 100 ms tracked.
        for _ in 0..50 {
            t += 2 * MS;
            tracked(&mut m, t);
        }
        let before = m.relation();
        let moved_mm = pose::translation_distance_mm(&step(30.0), &before);
        assert!((moved_mm - 4.0 * 0.098).abs() < 1e-9, "{moved_mm}");
        // 60 ms of samples registration computes while the gate holds each of them (its
        // view still says tracking: `running`).
        for _ in 0..30 {
            m.on_command(&command(GateState::Holding, 7, t));
            t += 2 * MS;
            m.advance(t, true);
        }
        let held = m.relation();
        // At most one sample's feed: never the time the drill stood.
        let ahead = pose::translation_distance_mm(&before, &held);
        assert!(
            ahead <= 4.0 * 0.002 + 1e-9,
            "{ahead} mm while the drill stood"
        );
        // The gate tracks again: the first command of the new run consents to nothing,
        // then each to its 2 ms; the relation moves at most the feed per sample.
        let mut prev = held;
        for _ in 0..50 {
            t += 2 * MS;
            tracked(&mut m, t);
            let r = m.relation();
            let d = pose::translation_distance_mm(&prev, &r);
            assert!(d <= 4.0 * 0.002 + 1e-9, "{d} mm in 2 ms");
            prev = r;
        }
        // Over the whole stretch: only the tracked time, never the 60 ms held.
        let total = pose::translation_distance_mm(&step(30.0), &m.relation());
        assert!((total - 4.0 * (0.098 + 0.098)).abs() < 1e-9, "{total}");
    }

    #[test]
    fn a_rotation_is_fed_at_the_angular_feed_and_the_flange_at_the_feed() {
        let from = from_translation_xyz_fixed_deg([0.0, 0.0, 0.0], [180.0, 0.0, 0.0]);
        let to = from_translation_xyz_fixed_deg([0.0, 0.0, 0.0], [170.0, 0.0, 0.0]);
        let m = PlanMove::new(from, to, 1, 2, Feed::default(), &tool());
        // 10° with a 210 mm lever: the flange travels ~36.7 mm; at 1 mm/s that takes longer
        // than 10 s at 1 °/s.
        assert!(m.duration_s() > 36.0, "{}", m.duration_s());
    }

    #[test]
    fn move_ids_are_new_and_never_zero() {
        let a = move_id(5, 1, 100);
        let b = move_id(5, 1, 101);
        assert_ne!(a, b);
        assert_ne!(a, 5);
        assert_ne!(move_id(0, 0, 0), 0);
    }
}
