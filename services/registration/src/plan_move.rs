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
//!   relation advances at the feed, only while the gate tracks it (a hold pauses it, so the
//!   target never runs ahead of a held robot), from the relation of the moment to the step's
//!   along a straight line (drill tip) and the shortest arc;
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

    /// Advances to the sample read at `t_sample_ns`; `running` when the gate tracks this
    /// move's registration (otherwise the move waits where it is).
    pub fn advance(&mut self, t_sample_ns: u64, running: bool) {
        if running && let Some(last) = self.last_t_ns {
            let dt = t_sample_ns.saturating_sub(last).min(MAX_ADVANCE_NS);
            self.elapsed_ns = self.elapsed_ns.saturating_add(dt).min(self.duration_ns);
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
            m.advance(t, true);
            let r = m.relation();
            let d = pose::translation_distance_mm(&prev, &r);
            assert!(d <= feed.mm_s * 0.002 + 1e-9, "{d} mm in 2 ms");
            // The flange relation moves no faster either.
            let (fa, fb) = (prev * tool().inverse(), r * tool().inverse());
            assert!(pose::translation_distance_mm(&fa, &fb) <= feed.mm_s * 0.002 + 1e-9);
            prev = r;
        }
        assert!(
            (m.remaining_mm() - 38.0).abs() < 1e-6,
            "{}",
            m.remaining_mm()
        );
        assert!((depth_mm(&m.destination()) - 10.0).abs() < 1e-12);
    }

    #[test]
    fn a_gap_is_not_made_up_and_a_pause_holds_the_relation() {
        let mut m = PlanMove::new(step(0.0), step(-10.0), 3, 7, Feed::default(), &tool());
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
