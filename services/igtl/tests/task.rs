//! The server's logic on a mock clock: what it streams, how often, what it makes of a
//! client's messages.
#![allow(non_snake_case)]

use dynreg_igtl::frame::Frame;
use dynreg_igtl::status::code;
use dynreg_igtl::task::{
    ClientId, Devices, Ignored, IgtlTask, Input, Note, Output, PLAN_MIN_INTERVAL_NS, PlanAnswer,
    TaskConfig,
};
use dynreg_igtl::wire::{Content, DeviceName, Message, decode, unix_ns_from_timestamp};
use dynreg_kinematics::pose;
use dynreg_messages::{
    Command, ControlReply, Feedback, GateState, Reasons, ReplyCode, Target, Text,
};

const MS: u64 = 1_000_000;
const T0: u64 = 10_000 * MS;
const UNIX0: u64 = 1_800_000_000_000_000_000;

fn name(s: &str) -> DeviceName {
    DeviceName::new(s).unwrap()
}

fn config(plan_updates: bool) -> TaskConfig {
    TaskConfig {
        devices: Devices {
            target: name("ImplantTarget"),
            commanded: name("DrillCommanded"),
            actual: name("DrillActual"),
            status: name("GateStatus"),
            plan: name("ImplantPlan"),
        },
        period_ns: 1_000_000_000 / 60,
        T_D6_tool: pose::from_translation_xyz_fixed_deg([0.0, 0.0, 150.0], [0.0, 0.0, 0.0]),
        plan_updates,
    }
}

fn rows(x: f64, y: f64, z: f64) -> [f64; 12] {
    [1.0, 0.0, 0.0, x, 0.0, 1.0, 0.0, y, 0.0, 0.0, 1.0, z]
}

fn target(seq: u64, t: u64) -> Target {
    let mut target = Target::default();
    target.header.seq = seq;
    target.header.timeline.t_sample_ns = t;
    target.T_D0_implant = rows(600.0, seq as f64, 900.0);
    target
}

fn command(seq: u64, t: u64, state: GateState, motion: bool) -> Command {
    let mut c = Command::default();
    c.header.seq = seq;
    c.header.timeline.t_gate_send_ns = t;
    c.state = state.code();
    c.motion_allowed = u32::from(motion);
    c.T_D0_D6 = rows(500.0, 0.0, 800.0);
    c
}

#[derive(Default)]
struct Rig {
    t: Vec<Target>,
    c: Vec<Command>,
    f: Vec<Feedback>,
    received: Vec<(ClientId, Message)>,
    new_clients: Vec<ClientId>,
}

impl Rig {
    fn tick(&mut self, task: &mut IgtlTask, now: u64) -> Output {
        let mut out = Output::default();
        task.process(
            &Input {
                now_ns: now,
                unix_ns: UNIX0 + (now - T0),
                targets: &self.t,
                commands: &self.c,
                feedback: &self.f,
                heartbeats: &[],
                received: &self.received,
                new_clients: &self.new_clients,
            },
            &mut out,
        );
        self.t.clear();
        self.c.clear();
        self.f.clear();
        self.received.clear();
        self.new_clients.clear();
        out
    }
}

/// The frames as a client that speaks version 2 reads them (with the message ids).
fn decoded(frames: &[Frame]) -> Vec<Message> {
    frames
        .iter()
        .map(|f| decode(f.for_version(2), 1 << 16).unwrap().0)
        .collect()
}

fn of<'a>(messages: &'a [Message], device: &str) -> Vec<&'a Message> {
    messages
        .iter()
        .filter(|m| m.device.as_str() == device)
        .collect()
}

#[test]
fn streams_at_the_rate_whatever_the_input_rate() {
    let mut task = IgtlTask::new(config(true));
    let mut rig = Rig::default();
    let mut targets = 0;
    // One second of 500 Hz targets, the loop ticking every millisecond.
    for k in 0..1000u64 {
        let now = T0 + k * MS;
        if k % 2 == 0 {
            rig.t.push(target(k / 2 + 1, now));
        }
        let out = rig.tick(&mut task, now);
        targets += of(&decoded(&out.broadcast), "ImplantTarget").len();
    }
    assert_eq!(targets, 60, "one a period of 1/60 s");
}

#[test]
fn the_target_and_the_drill_carry_their_poses_seq_and_stamp() {
    let mut task = IgtlTask::new(config(true));
    let mut rig = Rig::default();
    rig.t.push(target(42, T0 - 3 * MS));
    rig.c.push(command(41, T0 - MS, GateState::Tracking, true));
    let mut fb = Feedback::default();
    fb.header.seq = 40;
    fb.pose_valid = 1;
    fb.t_feedback_ns = T0 - 2 * MS;
    fb.T_D0_D6_actual = rows(500.0, 1.0, 800.0);
    rig.f.push(fb);
    let out = rig.tick(&mut task, T0);
    let m = decoded(&out.broadcast);
    let t = of(&m, "ImplantTarget")[0];
    assert_eq!(t.message_id, 42);
    assert_eq!(
        t.content,
        Content::Transform([
            1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 600.0, 42.0, 900.0
        ])
    );
    // Stamped with the sample's time, on the Unix clock.
    assert!(unix_ns_from_timestamp(t.timestamp).abs_diff(UNIX0 - 3 * MS) <= 1);
    // The drill tip: the flange composed with T_D6_tool (150 mm along z).
    let c = of(&m, "DrillCommanded")[0];
    assert_eq!(c.message_id, 41);
    let Content::Transform(cm) = c.content else {
        panic!()
    };
    assert_eq!(&cm[9..], &[500.0, 0.0, 950.0]);
    let a = of(&m, "DrillActual")[0];
    let Content::Transform(am) = a.content else {
        panic!()
    };
    assert_eq!((a.message_id, &am[9..]), (40, &[500.0f32, 1.0, 950.0][..]));
    let s = of(&m, "GateStatus")[0];
    let Content::Status(st) = &s.content else {
        panic!()
    };
    assert_eq!((st.code, st.error_name.as_str()), (code::OK, "tracking"));
}

#[test]
fn nothing_stale_is_resent_and_a_silent_gate_is_a_time_out() {
    let mut task = IgtlTask::new(config(true));
    let mut rig = Rig::default();
    rig.t.push(target(1, T0));
    // A command that moves nothing has no pose to show.
    rig.c.push(command(1, T0, GateState::Disarmed, false));
    let first = decoded(&rig.tick(&mut task, T0).broadcast);
    assert_eq!(of(&first, "ImplantTarget").len(), 1);
    assert!(of(&first, "DrillCommanded").is_empty());
    let Content::Status(st) = &of(&first, "GateStatus")[0].content else {
        panic!()
    };
    assert_eq!(
        (st.code, st.error_name.as_str()),
        (code::DISABLED, "disarmed")
    );
    // The pipeline stops: no transform again, and after 500 ms the status says so.
    let mut statuses = Vec::new();
    for k in 1..=2000u64 {
        let m = decoded(&rig.tick(&mut task, T0 + k * MS).broadcast);
        assert!(of(&m, "ImplantTarget").is_empty(), "resent at {k} ms");
        for s in of(&m, "GateStatus") {
            let Content::Status(st) = &s.content else {
                panic!()
            };
            statuses.push((k, st.code));
        }
    }
    assert_eq!(statuses.first().map(|s| s.1), Some(code::TIME_OUT));
    assert!(statuses[0].0 >= 500 && statuses[0].0 < 520, "{statuses:?}");
    // Then once a second.
    assert_eq!(statuses.len(), 2, "{statuses:?}");
}

#[test]
fn a_new_client_gets_the_status_at_once() {
    let mut task = IgtlTask::new(config(true));
    let mut rig = Rig::default();
    rig.c.push(command(1, T0, GateState::Holding, true));
    rig.tick(&mut task, T0);
    rig.new_clients.push(7);
    let out = rig.tick(&mut task, T0 + 20 * MS);
    assert_eq!(out.to_client.len(), 1);
    let (client, frame) = &out.to_client[0];
    let m = decode(frame.for_version(2), 1 << 16).unwrap().0;
    assert_eq!((*client, m.device.as_str()), (7, "GateStatus"));
}

fn plan(client: ClientId, x: f32) -> (ClientId, Message) {
    (
        client,
        Message {
            version: 1,
            device: name("ImplantPlan"),
            timestamp: 0,
            message_id: 0,
            content: Content::Transform([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, x, 2.0, 3.0]),
        },
    )
}

#[test]
fn a_plan_transform_is_forwarded_as_sent_at_most_every_200_ms() {
    let mut task = IgtlTask::new(config(true));
    let mut rig = Rig::default();
    rig.received.push(plan(3, 1.0));
    let out = rig.tick(&mut task, T0);
    let update = out.plan_update.expect("forwarded");
    assert_eq!((update.client, update.pose), (3, rows(1.0, 2.0, 3.0)));
    // Dragged in Slicer: two more within 200 ms; only the newest goes, once allowed.
    rig.received.push(plan(3, 5.0));
    assert!(rig.tick(&mut task, T0 + 50 * MS).plan_update.is_none());
    rig.received.push(plan(4, 6.0));
    let out = rig.tick(&mut task, T0 + 100 * MS);
    assert!(out.plan_update.is_none());
    assert!(out.notes.contains(&Note::Ignored {
        client: 3,
        why: Ignored::Superseded
    }));
    let later = rig.tick(&mut task, T0 + PLAN_MIN_INTERVAL_NS);
    assert_eq!(
        later.plan_update.map(|p| (p.client, p.pose[3])),
        Some((4, 6.0))
    );
}

#[test]
fn nothing_else_a_client_sends_has_an_effect() {
    let mut task = IgtlTask::new(config(true));
    let mut rig = Rig::default();
    // Slicer may push back the transforms it shows.
    let (_, mut echo) = plan(3, 1.0);
    echo.device = name("DrillCommanded");
    rig.received.push((3, echo));
    let out = rig.tick(&mut task, T0);
    assert!(out.plan_update.is_none());
    assert!(matches!(
        &out.notes[0],
        Note::Ignored { client: 3, why: Ignored::NotAPlan { device, .. } } if device == "DrillCommanded"
    ));
}

#[test]
fn with_plan_updates_off_a_plan_is_refused_at_the_server() {
    let mut task = IgtlTask::new(config(false));
    let mut rig = Rig::default();
    rig.received.push(plan(3, 1.0));
    let out = rig.tick(&mut task, T0);
    assert!(out.plan_update.is_none());
    let (client, frame) = &out.to_client[0];
    let m = decode(frame.for_version(2), 1 << 16).unwrap().0;
    let Content::Status(st) = &m.content else {
        panic!()
    };
    assert_eq!(
        (*client, m.device.as_str(), st.code),
        (3, "ImplantPlan", code::CONFIG_ERROR)
    );
}

#[test]
fn registrations_answer_goes_back_as_a_status_of_the_plan() {
    let task = IgtlTask::new(config(true));
    let answer = |code: ReplyCode, accepted: bool| {
        let frame = task.plan_answer(
            &PlanAnswer::Reply(ControlReply {
                accepted: u32::from(accepted),
                code: code.code(),
                message: Text::new("words"),
                ..ControlReply::default()
            }),
            UNIX0,
        );
        let m = decode(frame.for_version(2), 1 << 16).unwrap().0;
        assert_eq!(m.device.as_str(), "ImplantPlan");
        let Content::Status(st) = m.content else {
            panic!()
        };
        (st.code, st.error_name.as_str().to_owned(), st.message)
    };
    assert_eq!(
        answer(ReplyCode::PlanUpdated, true),
        (code::OK, "plan-updated".into(), "words".into())
    );
    assert_eq!(answer(ReplyCode::Tracking, false).0, code::NOT_READY);
    assert_eq!(answer(ReplyCode::NotRigid, false).0, code::INVALID);
    let frame = task.plan_answer(&PlanAnswer::NoAnswer("no server".into()), UNIX0);
    let Content::Status(st) = decode(frame.for_version(2), 1 << 16).unwrap().0.content else {
        panic!()
    };
    assert_eq!(st.code, code::TIME_OUT);
}

#[test]
fn the_status_changes_with_the_state_not_with_the_limiter_whose_share_it_reports() {
    let mut task = IgtlTask::new(config(true));
    let mut rig = Rig::default();
    let mut statuses = Vec::new();
    // Tracking for 3 s, the limiter slowing every other command (as on a sinusoid).
    for k in 0..1500u64 {
        let now = T0 + k * 2 * MS;
        let mut c = command(k, now, GateState::Tracking, true);
        if k % 2 == 1 {
            c.reasons = (Reasons::ACCEL_LIMIT | Reasons::SPEED_LIMIT).bits();
        }
        rig.c.push(c);
        let out = rig.tick(&mut task, now);
        statuses.extend(
            decoded(&out.broadcast)
                .into_iter()
                .filter(|m| m.device.as_str() == "GateStatus"),
        );
    }
    // The first, then once a second: not 20 times a second.
    assert!(
        (3..=4).contains(&statuses.len()),
        "{} STATUS in 3 s",
        statuses.len()
    );
    for m in &statuses {
        let Content::Status(s) = &m.content else {
            panic!("{m:?}")
        };
        assert_eq!((s.code, s.subcode), (code::OK, 0), "{s:?}");
        assert!(s.message.starts_with("tracking (track): none"), "{s:?}");
    }
    let Content::Status(last) = &statuses.last().unwrap().content else {
        unreachable!()
    };
    assert!(
        last.message
            .contains("limiter 50% of the commands in the last 1000 ms"),
        "{last:?}"
    );

    // A hold is a change: sent at once, whatever the repeat.
    let now = T0 + 3001 * MS;
    let mut c = command(9999, now, GateState::Holding, false);
    c.reasons = (Reasons::OPERATOR_HOLD | Reasons::ACCEL_LIMIT).bits();
    rig.c.push(c);
    let out = rig.tick(&mut task, now + 20 * MS);
    let held: Vec<_> = decoded(&out.broadcast)
        .into_iter()
        .filter(|m| m.device.as_str() == "GateStatus")
        .collect();
    let Content::Status(s) = &held[0].content else {
        panic!("{held:?}")
    };
    assert_eq!(
        (s.code, s.subcode),
        (code::NOT_READY, i64::from(Reasons::OPERATOR_HOLD.bits()))
    );
}
