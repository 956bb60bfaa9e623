//! Shared fixtures: the DENSO VM-60B1 robot (reference/kinematics.md), a synthetic jaw and
//! its target stream, and a rig that drives a gate with them.
#![allow(dead_code)]

use dynreg_kinematics::ik::RobotIk;
use dynreg_kinematics::pose::{from_rows, rotation_distance_rad, to_rows, translation_distance_mm};
use dynreg_kinematics::{Chain, DhRow, JointLimits, Pose};
use dynreg_messages::{
    Command, ControlOp, Feedback, GateState, Header, OutputMode, OutputStatus, Reasons, Target,
    TargetFlags, Timeline,
};
use dynreg_safety::gate::{Decision, Gate, GateConfig};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

pub const MS: u64 = 1_000_000;
/// The acquisition period.
pub const PERIOD: u64 = 2 * MS;

/// The seed paper's Table I (α_{i-1} deg, a_{i-1} mm, d_i mm).
pub const TABLE: [(f64, f64, f64); 6] = [
    (0.0, 0.0, 475.0),
    (90.0, 180.0, 0.0),
    (0.0, 520.0, 0.0),
    (-90.0, -100.0, 590.0),
    (90.0, 0.0, 0.0),
    (-90.0, 0.0, 0.0),
];
/// DENSO's mapping θ2 = 90° − J2, θ3 = −90° − J3, θ5 = −J5.
pub const OFFSETS_DEG: [f64; 6] = [0.0, 90.0, -90.0, 0.0, 0.0, 0.0];
pub const SIGNS: [f64; 6] = [1.0, -1.0, -1.0, 1.0, -1.0, 1.0];
pub const LIMITS_DEG: [(f64, f64); 6] = [
    (-170.0, 170.0),
    (-90.0, 135.0),
    (-80.0, 168.0),
    (-185.0, 185.0),
    (-120.0, 120.0),
    (-360.0, 360.0),
];
/// A comfortable home: flange at about (859, 0, 879) mm, tool pointing down, 60° from every
/// joint limit, conditioning 0.26.
pub const HOME_Q_DEG: [f64; 6] = [0.0, 10.0, 100.0, 0.0, 60.0, 0.0];

pub fn chain() -> Chain {
    Chain::new(
        (0..6)
            .map(|i| DhRow {
                theta_offset_rad: OFFSETS_DEG[i].to_radians(),
                sign: SIGNS[i],
                limits: Some(JointLimits::from_deg(LIMITS_DEG[i].0, LIMITS_DEG[i].1)),
                ..DhRow::from_deg_mm(TABLE[i].0, TABLE[i].1, TABLE[i].2)
            })
            .collect(),
    )
    .expect("valid table")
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
                source: 1,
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

/// A gate, a stream, a clock, and what came out.
pub struct Rig {
    pub gate: Gate,
    pub stream: Stream,
    pub now: u64,
    pub last: Option<Decision>,
    /// Every decision, in order.
    pub log: Vec<Decision>,
    /// Answer every command with feedback mirroring it (the `null` output).
    pub mirror: bool,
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
        assert!(out.accepted, "arm: {}", out.message);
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
        if self.mirror && d.motion_allowed() {
            self.mirror_feedback(&d.command);
        }
        d
    }

    fn mirror_feedback(&mut self, c: &Command) {
        let fb = Feedback {
            header: c.header,
            output_mode: OutputMode::Null.code(),
            status: OutputStatus::Ok.code(),
            pose_valid: 1,
            T_D0_D6_actual: c.T_D0_D6,
            q_actual_rad: c.q_robot_rad,
            t_feedback_ns: self.now,
            command_count: c.command_count,
            ..Feedback::default()
        };
        self.gate.on_feedback(&fb, self.now);
    }

    /// Feedback reporting `pose` with `status`.
    pub fn feedback_pose(&mut self, pose: &Pose, status: OutputStatus) {
        let fb = Feedback {
            status: status.code(),
            pose_valid: 1,
            T_D0_D6_actual: to_rows(pose),
            q_actual_rad: [f64::NAN; 6],
            t_feedback_ns: self.now,
            ..Feedback::default()
        };
        self.gate.on_feedback(&fb, self.now);
    }

    /// Feedback with only a status.
    pub fn feedback_status(&mut self, status: OutputStatus) {
        let fb = Feedback {
            status: status.code(),
            pose_valid: 0,
            ..Feedback::default()
        };
        self.gate.on_feedback(&fb, self.now);
    }

    /// Advance time by one period and send the stream's next target.
    pub fn sample(&mut self) -> Decision {
        self.now += PERIOD;
        let t = self.stream.next(self.now);
        let d = self.gate.on_target(&t, self.now);
        self.record(d)
    }

    /// Send a prepared target one period later.
    pub fn send(&mut self, t: &Target) -> Decision {
        self.now += PERIOD;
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
            if let Some(d) = self.gate.on_tick(self.now) {
                out.push(self.record(d));
            }
        }
        out
    }

    pub fn control(&mut self, op: ControlOp, arg: u32) -> dynreg_safety::gate::ControlOutcome {
        self.gate.control(op, arg, self.now)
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
