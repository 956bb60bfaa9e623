//! Real-time by default (`[realtime]`, docs/realtime.md): the pipeline stages run with
//! `SCHED_FIFO` at the process plan's priorities where the machine allows it, the recorder
//! at normal priority, and each heartbeat says what the kernel says of the process. With
//! `[realtime] enabled = false` every stage runs normally and says so. On a machine that
//! refuses real-time the heartbeats must say `refused` and the kernel `SCHED_OTHER`: the test
//! checks the heartbeat against the kernel, whichever it is.

use std::time::Duration;

use dynreg_messages::{ProcessKind, Scheduling};
use dynreg_system_tests::Set;

const PIPELINE: [ProcessKind; 4] = [
    ProcessKind::Output,
    ProcessKind::Safety,
    ProcessKind::Registration,
    ProcessKind::Acquisition,
];

/// The kernel's policy and priority of `pid`.
fn kernel_scheduling(pid: u32) -> (i32, i32) {
    let pid = pid as libc::pid_t;
    // SAFETY: plain syscalls on a child of this process; sched_param is written by the kernel.
    unsafe {
        let policy = libc::sched_getscheduler(pid);
        let mut param = libc::sched_param { sched_priority: 0 };
        assert_eq!(
            libc::sched_getparam(pid, &mut param),
            0,
            "sched_getparam {pid}"
        );
        (policy, param.sched_priority)
    }
}

fn start(set: &mut Set) {
    let recording = set.path("recording.mcap").display().to_string();
    set.start_kind(ProcessKind::Recorder, &["--out", &recording]);
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &[]);
    set.start_kind(ProcessKind::Acquisition, &["--source", "sim"]);
}

#[test]
fn pipeline_stages_run_real_time_by_default_and_their_heartbeats_say_what_the_kernel_says() {
    let mut set = Set::new("rt", |t| t);
    start(&mut set);
    for kind in PIPELINE {
        let beat = set.wait_for_heartbeat(kind, Duration::from_secs(20), |_| true);
        let (policy, priority) = kernel_scheduling(beat.pid);
        let plan = kind
            .realtime_priority()
            .expect("a pipeline stage has a priority");
        match Scheduling::from_code(beat.scheduling) {
            Some(Scheduling::Fifo) => {
                assert_eq!(policy, libc::SCHED_FIFO, "{kind}: the kernel's policy");
                assert_eq!(priority, plan, "{kind}: the kernel's priority");
                assert_eq!(
                    beat.rt_priority, plan as u32,
                    "{kind}: the heartbeat's priority"
                );
            }
            Some(Scheduling::Refused) => {
                assert_eq!(policy, libc::SCHED_OTHER, "{kind}: refused yet real-time");
                assert_eq!(beat.rt_priority, 0);
            }
            other => panic!("{kind}: real-time is on by default, the heartbeat says {other:?}"),
        }
    }
    let recorder = set.wait_for_heartbeat(ProcessKind::Recorder, Duration::from_secs(20), |_| true);
    assert_eq!(
        Scheduling::from_code(recorder.scheduling),
        Some(Scheduling::Normal)
    );
    assert_eq!(kernel_scheduling(recorder.pid).0, libc::SCHED_OTHER);
    set.stop_all();
}

#[test]
fn with_realtime_off_every_stage_runs_normally_and_says_so() {
    let mut set = Set::new("rtoff", |t| format!("{t}\n[realtime]\nenabled = false\n"));
    start(&mut set);
    for kind in PIPELINE {
        let beat = set.wait_for_heartbeat(kind, Duration::from_secs(20), |_| true);
        assert_eq!(
            Scheduling::from_code(beat.scheduling),
            Some(Scheduling::Normal),
            "{kind}"
        );
        assert_eq!(kernel_scheduling(beat.pid).0, libc::SCHED_OTHER, "{kind}");
    }
    set.stop_all();
}
