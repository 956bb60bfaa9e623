//! Unknown joints are unknown: the gate arms in the figure of the arm as the output reports
//! it (its joints read back, or the FIG read with its pose), never seeded from joints the
//! output did not read (zeros, say), and refuses to arm when it knows neither.

mod common;

use common::*;
use dynreg_kinematics::ik::{FIG_FLIP, RobotIk};
use dynreg_kinematics::pose::to_rows;
use dynreg_messages::{ControlOp, Feedback, OutputStatus};
use dynreg_safety::gate::GateReply;

/// The arm at joints `q_deg`; the output reports its pose with `q_actual_rad` zeros (not
/// read: `joints_valid` 0) and `fig_actual` = `fig`.
fn arm_reported(q_deg: [f64; 6], fig: i32) -> (GateReply, Option<i32>) {
    let mut rig = Rig::new(&config());
    rig.mirror = false;
    let pose = chain().fk(&q_deg.map(f64::to_radians)).unwrap();
    rig.stream = Stream::at(0xA11CE, &pose);
    rig.robot = pose;
    let report = |rig: &mut Rig| {
        let fb = Feedback {
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: to_rows(&pose),
            reference_valid: 1,
            T_D0_D6_reference: to_rows(&pose),
            q_actual_rad: [0.0; 6],
            joints_valid: 0,
            fig_actual: fig,
            t_feedback_ns: rig.now,
            ..Feedback::default()
        };
        let now = rig.now;
        rig.gate.on_feedback(&fb, now);
    };
    for _ in 0..40 {
        rig.sample();
        report(&mut rig);
    }
    let reply = rig.control(ControlOp::Arm, 0);
    let d = rig.sample();
    (reply, (d.command.fig >= 0).then_some(d.command.fig))
}

#[test]
fn the_gate_never_arms_from_unknown_joints() {
    let robot: RobotIk = robot();
    let q = [0.0, 30.0, 125.0, 30.0, 25.0, 0.0];
    let fig = robot.fig_of(&q.map(f64::to_radians));
    // Neither joints nor figure: refused, typed.
    let (reply, _) = arm_reported(q, -1);
    assert!(
        matches!(
            reply,
            GateReply::RobotPoseUnknown(dynreg_safety::gate::PoseUnknown::NoJoints)
        ),
        "{reply:?}"
    );
    // The figure read with the pose: armed in it (not in the zeros' figure).
    let (reply, armed_fig) = arm_reported(q, fig);
    assert!(matches!(reply, GateReply::Armed { .. }), "{reply}");
    assert_eq!(armed_fig.map(|f| f & 7), Some(fig & 7));
    // The same flange pose with the wrist flipped (J4 − 180°, −J5, J6 + 180°): the gate arms
    // in the flipped figure the output reports, so its first command keeps the arm's wrist.
    let flipped = [0.0, 30.0, 125.0, 30.0 - 180.0, -25.0, 180.0];
    let fig_flipped = robot.fig_of(&flipped.map(f64::to_radians));
    assert_eq!(fig_flipped & 7, (fig ^ FIG_FLIP) & 7);
    let a = chain().fk(&q.map(f64::to_radians)).unwrap();
    let b = chain().fk(&flipped.map(f64::to_radians)).unwrap();
    assert!(dynreg_kinematics::pose::translation_distance_mm(&a, &b) < 1e-6);
    let (reply, armed_fig) = arm_reported(flipped, fig_flipped);
    assert!(matches!(reply, GateReply::Armed { .. }), "{reply}");
    assert_eq!(armed_fig.map(|f| f & 7), Some(fig_flipped & 7));
}
