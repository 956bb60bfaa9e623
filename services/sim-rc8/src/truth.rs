//! The arm's truth on `<instance>/truth`: every 2 ms the arm model's joints and their flange
//! pose (`T_D0_D6`), stamped with the model time they are true at, as a
//! [`dynreg_messages::Truth`] of kind robot. The recorder keeps it beside the pipeline's
//! messages, so the tracking report measures the drill tip where the arm really was, at any
//! time, rather than only where the output's read-backs (every few commands, stamped by the
//! output) say it was. A real controller has no such channel; nothing in dynreg reads it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use dynreg_messages::service::{Instance, Topic};
use dynreg_messages::{MAX_JOINTS, Truth, TruthKind};
use dynreg_runtime::{PeriodicClock, Ports, now_ns};

use crate::SimController;

/// How often the arm's truth is published, ns (the digitizer's period).
pub const TRUTH_PERIOD_NS: u64 = 2_000_000;

/// The publishing thread; stopped and joined by [`TruthPublisher::stop`] (or on drop).
#[derive(Debug)]
pub struct TruthPublisher {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// The truth of `sim` now: the joints and flange pose of the arm model, stamped with the
/// `CLOCK_MONOTONIC` time its model has reached (whole ticks).
pub fn truth_now(sim: &SimController, seq: u64, session: u64) -> Truth {
    let (t_true_ns, q) = sim.true_joints();
    let mut truth = Truth {
        kind: TruthKind::Robot.code(),
        t_true_ns,
        ..Truth::default()
    };
    truth.header.seq = seq;
    truth.header.session = session;
    truth.q_rad[..q.len().min(MAX_JOINTS)].copy_from_slice(&q[..q.len().min(MAX_JOINTS)]);
    if let Ok(pose) = sim.ik().chain().fk(&q) {
        truth.pose = dynreg_kinematics::pose::to_rows(&pose);
    }
    truth
}

impl TruthPublisher {
    /// Starts publishing `sim`'s truth for `instance`. The ports are made on the thread
    /// (iceoryx2 ports stay on the thread that made them); when they cannot be opened the
    /// thread says so on stderr and ends: the controller serves on without a truth.
    pub fn start(sim: SimController, instance: Instance) -> TruthPublisher {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let ports = match Ports::new(instance, "sim-rc8") {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("dynreg-sim-rc8: no truth published: {e}");
                    return;
                }
            };
            let publisher = match ports.publisher::<Truth>(Topic::Truth) {
                Ok(p) => p,
                Err(e) => {
                    eprintln!("dynreg-sim-rc8: no truth published: {e}");
                    return;
                }
            };
            // One id per controller process: the recording counts its seq apart.
            let session = (u64::from(std::process::id()) << 32) | (now_ns() & 0xffff_ffff);
            let mut clock = PeriodicClock::new(TRUTH_PERIOD_NS, now_ns());
            let mut seq = 0u64;
            while !flag.load(Ordering::Relaxed) {
                clock.wait_next();
                seq += 1;
                let mut truth = truth_now(&sim, seq, session);
                truth.header.timeline.t_acq_send_ns = now_ns();
                if let Err(e) = publisher.send(truth) {
                    eprintln!("dynreg-sim-rc8: truth no longer published: {e}");
                    return;
                }
            }
        });
        TruthPublisher {
            stop,
            thread: Some(thread),
        }
    }

    /// Stops the thread and waits for it.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for TruthPublisher {
    fn drop(&mut self) {
        self.halt();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SimConfig;

    #[test]
    fn the_truth_is_the_arm_models_pose_at_its_own_time() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        let cell = dynreg_config::CellConfig::load(&dir.join("dynreg.toml")).unwrap();
        let sim = SimController::new(SimConfig::from_cell(&cell)).unwrap();
        let before = now_ns();
        let truth = truth_now(&sim, 1, 7);
        assert_eq!(truth.kind, TruthKind::Robot.code());
        assert_eq!((truth.header.seq, truth.header.session), (1, 7));
        // The model's time is in whole ticks (1 ms) up to now.
        assert!(truth.t_true_ns <= now_ns() && truth.t_true_ns + 2_000_000 >= before);
        let flange = sim.flange_pose().unwrap();
        let rows = dynreg_kinematics::pose::to_rows(&flange);
        for (a, b) in truth.pose.iter().zip(rows) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
    }
}
