//! Shared fixtures: the DENSO VM-60B1 robot (docs/frames.md, "The robot chain"), a synthetic
//! jaw and its target stream, and a rig that drives a gate with them.
#![allow(dead_code)]

use dynreg_kinematics::ik::RobotIk;
use dynreg_kinematics::pose::{from_rows, rotation_distance_rad, to_rows, translation_distance_mm};
use dynreg_kinematics::{Chain, Pose};
use dynreg_messages::{
    Command, ControlOp, ControlRequest, Feedback, GateState, Header, OutputMode, OutputRefusal,
    OutputStatus, Reasons, Source, Target, TargetFlags, Timeline,
};
use dynreg_safety::gate::{Decision, Gate, GateConfig, GateReply};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

pub const MS: u64 = 1_000_000;
/// The acquisition period.
pub const PERIOD: u64 = 2 * MS;

/// A comfortable home: flange at about (859, 0, 879) mm, tool pointing down, 60° from every
/// joint limit, conditioning 0.26.
pub const HOME_Q_DEG: [f64; 6] = [0.0, 10.0, 100.0, 0.0, 60.0, 0.0];

/// The VM-60B1 with DENSO's joint mapping and limits (`dynreg-testkit`).
pub fn chain() -> Chain {
    dynreg_testkit::chains::denso_chain()
}

pub fn robot() -> RobotIk {
    RobotIk::new(chain()).expect("VM-60B1 is supported")
}

pub fn home_q() -> [f64; 6] {
    HOME_Q_DEG.map(f64::to_radians)
}

pub fn home_pose() -> Pose {
    chain().fk(&home_q()).expect("home is finite")
}

/// The drill: the implant site lies 250 mm along the flange's z axis (so a jaw rotation about
/// the implant swings the flange on a 250 mm radius).
pub fn t_d6_implant() -> Pose {
    Pose::from_parts(
        Translation3::new(0.0, 0.0, 250.0),
        UnitQuaternion::identity(),
    )
}

pub fn config() -> GateConfig {
    GateConfig::default()
}

pub fn gate(config: &GateConfig) -> Gate {
    Gate::new(config, robot(), home_q()).expect("valid gate")
}

/// Distance between two poses as (mm, rad).
pub fn dist(a: &Pose, b: &Pose) -> (f64, f64) {
    (translation_distance_mm(a, b), rotation_distance_rad(a, b))
}

pub fn pose_of(rows: &[f64; 12]) -> Pose {
    from_rows(rows).expect("valid rows")
}

/// A synthetic acquisition + registration: the jaw (implant) pose, the flange target that
/// keeps the registered relation, digitizer joints that follow the jaw.
#[derive(Debug, Clone)]
pub struct Stream {
    pub session: u64,
    pub seq: u64,
    pub registration_id: u64,
    pub flags: u32,
    /// Current jaw pose `T_D0_implant`.
    pub implant: Pose,
    /// `T_implant_D6` captured at registration.
    pub implant_d6: Pose,
    /// Extra digitizer joint offsets (to fake encoder jumps).
    pub q_offset: [f64; 8],
    /// Sample age at arrival, ns (t_sample_ns = now − age).
    pub age_ns: u64,
    /// The jaw's orientation at the start (the fake wrist encoders read rotation from it).
    pub implant_rotation0: UnitQuaternion<f64>,
}

impl Stream {
    /// Registered at home: the flange target equals the robot's home pose.
    pub fn at_home(session: u64) -> Stream {
        Stream::at(session, &home_pose())
    }

    /// Registered with the robot's flange at `flange`.
    pub fn at(session: u64, flange: &Pose) -> Stream {
        let implant = flange * t_d6_implant();
        Stream {
            session,
            seq: 0,
            registration_id: 7,
            flags: TargetFlags::REGISTERED.bits(),
            implant,
            implant_d6: t_d6_implant().inverse(),
            q_offset: [0.0; 8],
            age_ns: 100_000,
            implant_rotation0: implant.rotation,
        }
    }

    pub fn flange(&self) -> Pose {
        self.implant * self.implant_d6
    }

    /// Move the jaw by `d_mm` (base frame).
    pub fn translate(&mut self, d_mm: [f64; 3]) {
        self.implant.translation.vector += Vector3::new(d_mm[0], d_mm[1], d_mm[2]);
    }

    /// Turn the jaw about its own origin by `angle_rad` about the base-frame `axis`.
    pub fn rotate(&mut self, axis: [f64; 3], angle_rad: f64) {
        let r = UnitQuaternion::from_scaled_axis(
            Vector3::new(axis[0], axis[1], axis[2]).normalize() * angle_rad,
        );
        self.implant.rotation = r * self.implant.rotation;
    }

    /// The next target, read at `now`.
    pub fn next(&mut self, now: u64) -> Target {
        self.seq += 1;
        let t = self.implant.translation.vector;
        let a = (self.implant.rotation * self.implant_rotation0.inverse()).scaled_axis();
        let mut q = [0.0; 8];
        // Digitizer joints that move with the jaw (about 1 rad per 200 mm or per rad).
        for k in 0..3 {
            q[k] = t[k] / 200.0 + self.q_offset[k];
            q[k + 3] = a[k] + self.q_offset[k + 3];
        }
        Target {
            header: Header {
                seq: self.seq,
                session: self.session,
                // A live digitizer (tests of synthetic sources set their own).
                source: Source::Microscribe.code(),
                flags: 0,
                timeline: Timeline {
                    t_sample_ns: now.saturating_sub(self.age_ns),
                    ..Timeline::default()
                },
            },
            T_D0_D6: to_rows(&self.flange()),
            T_D0_implant: to_rows(&self.implant),
            q_digitizer_rad: q,
            registration_id: self.registration_id,
            flags: self.flags,
            plan_step: 0,
            ..Target::default()
        }
    }
}

/// How often the simulated output publishes feedback on its own while nothing is commanded
/// (the output publishes at least every ~50 ms; more often keeps long silences fresh).
pub const OUTPUT_IDLE_FEEDBACK: u64 = 10 * MS;

/// A gate, a stream, a clock, a simulated output, and what came out.
pub struct Rig {
    pub gate: Gate,
    pub stream: Stream,
    pub now: u64,
    pub last: Option<Decision>,
    /// Every decision, in order.
    pub log: Vec<Decision>,
    /// The simulated output answers every command (the `null` output: the robot goes where
    /// it is told) and publishes feedback on its own while nothing is commanded.
    pub mirror: bool,
    /// The simulated output is stopped (SIGSTOP): it answers nothing.
    pub mute: bool,
    /// Refuse this many of the next motion commands (they move nothing).
    pub refuse_next: usize,
    /// Where the simulated robot is (the output's reference: the last pose sent).
    pub robot: Pose,
    /// Feedback the gate was given: (command count, refusal code, the pose the output
    /// measures from).
    pub feedbacks: Vec<(u64, u32, [f64; 12])>,
    /// What reached the simulated wire, in order.
    pub sent: Vec<Pose>,
    last_feedback_ns: u64,
}

impl Rig {
    pub fn new(config: &GateConfig) -> Rig {
        Rig {
            gate: gate(config),
            stream: Stream::at_home(0xA11CE),
            now: 1_000 * MS,
            last: None,
            log: Vec::new(),
            mirror: true,
            mute: false,
            refuse_next: 0,
            robot: home_pose(),
            feedbacks: Vec::new(),
            sent: Vec::new(),
            last_feedback_ns: 0,
        }
    }

    /// An armed rig, tracking at home, with feedback mirroring the commands.
    pub fn tracking(config: &GateConfig) -> Rig {
        Rig::tracking_from(config, HOME_Q_DEG)
    }

    /// An armed rig, registered and tracking with the robot at joints `q_deg`.
    pub fn tracking_from(config: &GateConfig, q_deg: [f64; 6]) -> Rig {
        let mut rig = Rig::new(config);
        let pose = chain()
            .fk(&q_deg.map(f64::to_radians))
            .expect("finite joints");
        rig.stream = Stream::at(0xA11CE, &pose);
        rig.feedback_pose(&pose, OutputStatus::Ok);
        // Enough samples for the jaw speed to be measurable (half a speed window).
        let warm_up = (config.speed_window_ms / 2.0 / (PERIOD as f64 * 1e-6)).ceil() as usize;
        rig.samples(warm_up.max(2) + 3);
        let out = rig.control(ControlOp::Arm, 0);
        assert!(
            matches!(out, GateReply::Armed { .. }),
            "arm: {out} ({out:?})"
        );
        rig.samples(3);
        assert_eq!(
            rig.state(),
            GateState::Tracking,
            "reasons {}",
            rig.reasons()
        );
        rig
    }

    pub fn record(&mut self, d: Decision) -> Decision {
        self.last = Some(d);
        self.log.push(d);
        if self.mirror && !self.mute {
            self.answer(&d.command);
        }
        d
    }

    /// The simulated output answers a command: sends it (the robot goes there), refuses it
    /// (nothing moves), or only reports the robot when nothing may move.
    fn answer(&mut self, c: &Command) {
        let mut fb = Feedback {
            header: c.header,
            output_mode: OutputMode::Null.code(),
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            t_feedback_ns: self.now,
            command_count: c.command_count,
            reference_valid: 1,
            ..Feedback::default()
        };
        if c.motion_allowed != 0 {
            if self.refuse_next > 0 {
                self.refuse_next -= 1;
                fb.refusal = OutputRefusal::StepFromSent.code();
            } else {
                self.robot = pose_of(&c.T_D0_D6);
                self.sent.push(self.robot);
                fb.q_actual_rad = c.q_robot_rad;
                fb.joints_valid = 1;
                fb.header.timeline.t_out_sent_ns = self.now;
            }
        }
        if fb.header.timeline.t_out_sent_ns == 0 {
            fb.q_actual_rad = [f64::NAN; 6];
            fb.joints_valid = 0;
        }
        fb.T_D0_D6_actual = to_rows(&self.robot);
        fb.T_D0_D6_reference = to_rows(&self.robot);
        self.publish(fb);
    }

    /// Give the gate `fb` now, and remember it (with the pose the output measures from: the
    /// reference, or the actual pose without one).
    pub fn publish(&mut self, mut fb: Feedback) {
        // The output reports the arm's FIG with every pose it read (docs/output.md): the
        // figure of the arm at the pose, nearest home, unless the test set one.
        if fb.fig_actual == -1 && fb.pose_valid != 0 {
            fb.fig_actual = robot()
                .solve_nearest(&pose_of(&fb.T_D0_D6_actual), &home_q())
                .map_or(-1, |s| s.fig);
        }
        self.last_feedback_ns = self.now;
        let start = if fb.reference_valid != 0 {
            fb.T_D0_D6_reference
        } else {
            fb.T_D0_D6_actual
        };
        self.feedbacks.push((fb.command_count, fb.refusal, start));
        self.gate.on_feedback(&fb, self.now);
    }

    /// The simulated output's own feedback while nothing is commanded.
    fn idle_output(&mut self) {
        if self.mirror
            && !self.mute
            && self.now.saturating_sub(self.last_feedback_ns) >= OUTPUT_IDLE_FEEDBACK
        {
            let fb = Feedback {
                output_mode: OutputMode::Null.code(),
                status: OutputStatus::Ok.code(),
                pose_valid: 1,
                T_D0_D6_actual: to_rows(&self.robot),
                q_actual_rad: [f64::NAN; 6],
                t_feedback_ns: self.now,
                reference_valid: 1,
                T_D0_D6_reference: to_rows(&self.robot),
                ..Feedback::default()
            };
            self.publish(fb);
        }
    }

    /// Feedback reporting `pose` (actual and reference: the robot is there) with `status`.
    pub fn feedback_pose(&mut self, pose: &Pose, status: OutputStatus) {
        self.robot = *pose;
        let fb = Feedback {
            status: status.code(),
            pose_valid: 1,
            T_D0_D6_actual: to_rows(pose),
            q_actual_rad: [f64::NAN; 6],
            t_feedback_ns: self.now,
            reference_valid: 1,
            T_D0_D6_reference: to_rows(pose),
            ..Feedback::default()
        };
        self.publish(fb);
    }

    /// Feedback with only a status.
    pub fn feedback_status(&mut self, status: OutputStatus) {
        let fb = Feedback {
            status: status.code(),
            pose_valid: 0,
            ..Feedback::default()
        };
        self.publish(fb);
    }

    /// Advance time by one period and send the stream's next target.
    pub fn sample(&mut self) -> Decision {
        self.now += PERIOD;
        self.idle_output();
        let t = self.stream.next(self.now);
        let d = self.gate.on_target(&t, self.now);
        self.record(d)
    }

    /// Send a prepared target one period later.
    pub fn send(&mut self, t: &Target) -> Decision {
        self.now += PERIOD;
        self.idle_output();
        let d = self.gate.on_target(t, self.now);
        self.record(d)
    }

    pub fn samples(&mut self, n: usize) -> Decision {
        let mut d = None;
        for _ in 0..n {
            d = Some(self.sample());
        }
        d.expect("n > 0")
    }

    /// Move the jaw by `v_mm_s` (base frame) for `n` samples.
    pub fn move_jaw(&mut self, v_mm_s: [f64; 3], n: usize) -> Decision {
        let dt = PERIOD as f64 * 1e-9;
        let mut d = None;
        for _ in 0..n {
            self.stream.translate(v_mm_s.map(|v| v * dt));
            d = Some(self.sample());
        }
        d.expect("n > 0")
    }

    /// Turn the jaw at `w_rad_s` about `axis` for `n` samples.
    pub fn turn_jaw(&mut self, axis: [f64; 3], w_rad_s: f64, n: usize) -> Decision {
        let dt = PERIOD as f64 * 1e-9;
        let mut d = None;
        for _ in 0..n {
            self.stream.rotate(axis, w_rad_s * dt);
            d = Some(self.sample());
        }
        d.expect("n > 0")
    }

    /// Let `ms` pass with wake-ups every period and no target.
    pub fn silence(&mut self, ms: u64) -> Vec<Decision> {
        let mut out = Vec::new();
        for _ in 0..(ms * MS / PERIOD) {
            self.now += PERIOD;
            self.idle_output();
            if let Some(d) = self.gate.on_tick(self.now) {
                out.push(self.record(d));
            }
        }
        out
    }

    pub fn control(&mut self, op: ControlOp, arg: u32) -> GateReply {
        self.gate.control(op, arg, self.now)
    }

    /// A wire request (for `Arm` with a registration id).
    pub fn request(&mut self, op: ControlOp, registration_id: u64) -> GateReply {
        let req = ControlRequest {
            op: op.code(),
            token: 1,
            registration_id,
            pid: 4242,
            uid: 1000,
            ..ControlRequest::default()
        };
        self.gate.request(&req, self.now)
    }

    pub fn state(&self) -> GateState {
        self.gate.state()
    }

    pub fn reasons(&self) -> Reasons {
        self.gate.reasons()
    }

    /// The pose of the last command.
    pub fn commanded(&self) -> Pose {
        pose_of(&self.last.expect("a decision").command.T_D0_D6)
    }

    /// Run samples until `pred` holds on a decision (at most `limit`); returns how many.
    pub fn until(
        &mut self,
        limit: usize,
        mut pred: impl FnMut(&Decision) -> bool,
    ) -> Option<usize> {
        for k in 1..=limit {
            let d = self.sample();
            if pred(&d) {
                return Some(k);
            }
        }
        None
    }
}
