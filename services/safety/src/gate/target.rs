//! The per-target checks: the input gap, the session, values, stamps, sample quality,
//! continuity within the session, freshness, jaw motion, registration and what the robot
//! can do with the target. Each check adds its reason; the decision is `decide`'s.

use dynreg_kinematics::Pose;
use dynreg_kinematics::pose::{from_rows, rotation_distance_rad, translation_distance_mm};
use dynreg_messages::{
    CompensationFlags, GateMode, MAX_JOINTS, Reasons, SampleQuality, Target, TargetFlags,
};

use super::input::{self, InvalidInput, SessionEvent};
use super::{DEGRADED_QUALITY, Decision, Gate, Latest, PrevSample};

/// The plan-feed rule allows the feed with this margin (a move is fed at the feed exactly).
const PLAN_FEED_MARGIN: f64 = 1.05;
/// And this much change per sample whatever the time: the rounding of the relation's
/// computation (about 1e-13 mm at 1 m from the base) with a wide margin.
const PLAN_SLACK_MM: f64 = 1e-4;
const PLAN_SLACK_RAD: f64 = 1e-7;

/// The tool-in-implant relation a registered target carries: `T_D0_implant⁻¹ · T_D0_D6`
/// of the measured target (`T_D0_D6_measured` with the latency compensation on, whose
/// prediction moves `T_D0_D6` ahead of the measured jaw). `None` for an unregistered target
/// and a calibration move (a fixed robot trajectory, no relation to the jaw).
fn relation_of(target: &Target, implant: &Pose, flange: &Pose) -> Option<Pose> {
    let flags = TargetFlags(target.flags);
    if !flags.contains(TargetFlags::REGISTERED)
        || target.registration_id == 0
        || flags.contains(TargetFlags::CALIBRATION_MOVE)
    {
        return None;
    }
    let measured = if CompensationFlags(target.compensation).contains(CompensationFlags::ON) {
        // A measured pose that is no pose is judged by the flange target (never skipped).
        from_rows(&target.T_D0_D6_measured).unwrap_or(*flange)
    } else {
        *flange
    };
    Some(implant.inverse() * measured)
}

impl Gate {
    /// Decide for one received target (call once per target, in arrival order).
    pub fn on_target(&mut self, target: &Target, now_ns: u64) -> Decision {
        self.last_header = target.header;
        self.watch_output(now_ns);
        let mut transient = Reasons::empty();

        // A gap in the input: fault when long; otherwise this sample only re-establishes
        // continuity and tracking resumes with the next.
        if self.armed && self.fault.is_empty() {
            let age = self.input_age_ns(now_ns);
            if age >= self.p.fault_after_ns {
                self.latch_fault(Reasons::STALE_FAULT);
            } else if age >= self.p.hold_after_ns {
                transient.insert(Reasons::STALE_INPUT);
            }
        }

        let session = target.header.session;
        let source = target.header.source;
        let previous_source = self.last_source;
        self.last_source = source;
        match self
            .sessions
            .observe(session, now_ns, self.p.session_overlap_ns)
        {
            SessionEvent::Interleave => self.latch_fault(Reasons::TWO_SESSIONS),
            SessionEvent::Swap => {
                // Another acquisition took over: disarm (re-arm needed), then a new chain.
                self.source_changed(previous_source, source);
                transient.insert(Reasons::NEW_SESSION);
                self.begin_session();
            }
            SessionEvent::Same if previous_source != source => {
                // The same session claims another source: as a swap.
                self.source_changed(previous_source, source);
                transient.insert(Reasons::NEW_SESSION);
                self.begin_session();
            }
            SessionEvent::First | SessionEvent::Same => {}
        }
        // Synthetic data moves only a simulated controller (or nothing: the null output).
        if !self.source_trackable(source) {
            transient.insert(Reasons::NOT_LIVE_SOURCE);
        }

        let parsed = match input::parse(target, self.p.max_abs_position_mm) {
            Ok(p) => p,
            Err(e) => return self.refuse_input(e, transient, now_ns),
        };

        // The read time: never zero, never from the future, never backwards in the session.
        // A refused stamp is not fresh and never reaches the jaw-motion monitor (a future
        // stamp would freeze its window).
        let t_sample = target.header.timeline.t_sample_ns;
        let mut prev = self.prev.filter(|p| p.session == session);
        if let Err(e) = input::check_stamp(t_sample, prev.map(|p| p.t_ns), now_ns) {
            return self.refuse_input(e, transient, now_ns);
        }

        // Sample quality. A reconnected device starts a new continuity chain (it may have
        // moved while disconnected): as a session swap does, it holds while armed until the
        // new chain has settled.
        let quality = SampleQuality(target.quality);
        if quality.contains(SampleQuality::RECONNECTED) && prev.is_some() {
            self.begin_session();
            prev = None;
        }
        if quality.intersects(DEGRADED_QUALITY) {
            // Not a fresh good reading (a repeat of the last good one, bytes lost before it,
            // an impossible encoder step): hold, do not count it fresh, keep it away from
            // the continuity checks and the jaw-motion monitor.
            self.last_degraded = quality;
            transient.insert(Reasons::DEGRADED_SAMPLE);
            return self.decide(now_ns, transient, None, false);
        }

        // Continuity within the session: seq order, encoder jumps, target jumps. A repeated
        // reading (the previous sample's stamp again, under a new seq) is continuous but not
        // new: it is not fresh and tells the jaw-motion monitor nothing.
        let seq = target.header.seq;
        let repeated = prev.is_some_and(|p| p.t_ns == t_sample);
        let relation = relation_of(target, &parsed.implant, &parsed.flange);
        self.last_sample_jumped = false;
        self.target_speed = (0.0, 0.0);
        if let Some(prev) = prev {
            if seq <= prev.seq {
                let e = InvalidInput::SeqNotIncreasing {
                    previous: prev.seq,
                    seq,
                };
                return self.refuse_input(e, transient, now_ns);
            }
            // A joint may move `max_joint_step_deg` per period the step spans: the seq gap
            // where samples were lost, or the time between the stamps where the host stalled
            // the acquisition without a gap. A stall shorter than `fault_after_ms` is then a
            // stale-input hold and a bounded re-approach, not an encoder jump for motion the
            // jaw could make meanwhile; a glitch within one period still faults.
            let periods_by_time =
                (t_sample.saturating_sub(prev.t_ns)) as f64 / self.p.sample_period_ns as f64;
            let periods = ((seq - prev.seq) as f64).max(periods_by_time);
            let allowed = self.p.max_joint_step_rad * periods;
            for joint in 0..MAX_JOINTS {
                let step = (target.q_digitizer_rad[joint] - prev.q[joint]).abs();
                if step > allowed {
                    self.last_jump = Some((joint, step, allowed));
                    self.last_sample_jumped = true;
                    self.latch_fault(Reasons::ENCODER_JUMP);
                    break;
                }
            }
            let (step_mm, step_rad) = (
                translation_distance_mm(&prev.flange, &parsed.flange),
                rotation_distance_rad(&prev.flange, &parsed.flange),
            );
            if t_sample > prev.t_ns {
                let dt_s = (t_sample - prev.t_ns) as f64 * 1e-9;
                self.target_speed = (step_mm / dt_s, step_rad / dt_s);
            }
            if step_mm > self.p.lin.max_step || step_rad > self.p.rot.max_step {
                transient.insert(Reasons::STEP_LIMIT);
                self.step_since_ns = Some(now_ns);
                if self.armed {
                    self.latched.insert(Reasons::STEP_LIMIT);
                }
            }
            // The plan-feed rule: under one registration the tool-in-implant relation
            // changes only along the plan, at the feed. Faster is a step that would reach the
            // robot as a fast move into bone: hold until an operator arms again.
            if prev.registration_id == target.registration_id
                && let (Some(a), Some(b)) = (prev.relation, relation)
            {
                let dt_s = t_sample.saturating_sub(prev.t_ns) as f64 * 1e-9;
                let (mm, rad) = (
                    translation_distance_mm(&a, &b),
                    rotation_distance_rad(&a, &b),
                );
                let allowed_mm = self.p.plan_feed_mm_s * PLAN_FEED_MARGIN * dt_s + PLAN_SLACK_MM;
                let allowed_rad = self.p.plan_feed_rad_s * PLAN_FEED_MARGIN * dt_s + PLAN_SLACK_RAD;
                if mm > allowed_mm || rad > allowed_rad {
                    self.last_plan_jump = Some((mm, rad.to_degrees(), allowed_mm));
                    transient.insert(Reasons::PLAN_JUMP);
                    if self.armed {
                        self.latched.insert(Reasons::PLAN_JUMP);
                    }
                }
            }
        }
        if TargetFlags(target.flags).contains(TargetFlags::PLANNED_MOVE) {
            transient.insert(Reasons::PLANNED_MOVE);
        }
        self.prev = Some(PrevSample {
            session,
            seq,
            t_ns: t_sample,
            q: target.q_digitizer_rad,
            flange: parsed.flange,
            registration_id: target.registration_id,
            relation,
        });

        // Freshness: a sample that took too long to get here is stale data; a repeated
        // reading is no new data (the stale-input hold comes `hold_after_ms` after the last
        // new one).
        let late = now_ns.saturating_sub(t_sample) > self.p.max_sample_age_ns;
        if late {
            transient.insert(Reasons::STALE_INPUT);
        } else if !repeated {
            self.last_fresh_ns = Some(now_ns);
        }

        // Jaw motion.
        let holding_on_motion = self.latched.contains(Reasons::JAW_MOTION);
        let use_displacement = self.mode == GateMode::StopAndReplan && !holding_on_motion;
        let jaw = if repeated {
            self.jaw.last()
        } else {
            self.jaw
                .push(t_sample, &parsed.implant, use_displacement, &self.p.jaw)
        };
        if !jaw.known {
            transient.insert(Reasons::STALE_INPUT);
        }
        if jaw.moving {
            transient.insert(Reasons::JAW_MOTION);
        }
        if self.armed && !repeated {
            if jaw.moving {
                self.latched.insert(Reasons::JAW_MOTION);
            } else if holding_on_motion {
                let settled = match self.mode {
                    GateMode::Track => jaw.followable_for_ns >= self.p.still_time_ns,
                    GateMode::StopAndReplan => jaw.still_for_ns >= self.p.still_time_ns,
                };
                if settled {
                    // The release: the plan is valid for the jaw where it is now.
                    self.latched.remove(Reasons::JAW_MOTION);
                    self.jaw.set_reference(&parsed.implant);
                }
            }
        }

        // Registration: the target must carry one, and the one the gate was armed with.
        let registered = TargetFlags(target.flags).contains(TargetFlags::REGISTERED)
            && target.registration_id != 0;
        if !registered {
            transient.insert(Reasons::NOT_REGISTERED);
        } else if self.armed {
            if target.registration_id == self.armed_registration {
                self.latched.remove(Reasons::NOT_REGISTERED);
            } else {
                self.latched.insert(Reasons::NOT_REGISTERED);
            }
        }

        // A target step settles once no further jump came for the still time.
        if self.latched.contains(Reasons::STEP_LIMIT)
            && self
                .step_since_ns
                .is_some_and(|t| now_ns.saturating_sub(t) >= self.p.still_time_ns)
        {
            self.latched.remove(Reasons::STEP_LIMIT);
        }

        // A new session resumes once it has delivered a few continuous new samples and its
        // target is one step from the last safe pose, or the jaw has been still (then the
        // limiter carries the command there: a bounded approach).
        if self.latched.contains(Reasons::NEW_SESSION) && !repeated {
            self.new_session_samples = self.new_session_samples.saturating_add(1);
            if self.new_session_samples > self.p.jaw.debounce && jaw.known {
                let near = self
                    .safe
                    .is_some_and(|s| self.within_step(&s.pose, &parsed.flange));
                if near || jaw.still_for_ns >= self.p.still_time_ns {
                    self.latched.remove(Reasons::NEW_SESSION);
                    self.jaw.set_reference(&parsed.implant);
                }
            }
        }

        // What the robot can do with the target.
        let (seed, fig) = self.ik_seed();
        let check = self.robot.check(&parsed.flange, &seed, fig);
        transient |= check.reasons;

        self.latest = Some(Latest {
            flange: parsed.flange,
            implant: parsed.implant,
            registration_id: target.registration_id,
            registered,
            check,
        });
        self.decide(now_ns, transient, Some((parsed.flange, check)), false)
    }

    /// A target whose values or stamp are refused: hold (`invalid-value`), not fresh.
    fn refuse_input(&mut self, e: InvalidInput, transient: Reasons, now_ns: u64) -> Decision {
        self.last_invalid = Some(e);
        self.decide(now_ns, transient | Reasons::INVALID_VALUE, None, false)
    }
}
