//! A stage opens normally scheduled and enters real time only when it says so, as its loop
//! begins (docs/realtime.md, "whose miss"): opening (locking memory, mapping the ports'
//! segments) costs tens of milliseconds in the kernel, and at `SCHED_FIFO` it held a CPU
//! against the running stages of equal priority, stalling a running acquisition up to
//! 99 ms. One test in its own binary: it changes this process's scheduling.

use std::path::Path;

use dynreg_config::realtime::RealtimeConfig;
use dynreg_messages::{ProcessKind, Scheduling};
use dynreg_runtime::args::ProcessArgs;
use dynreg_runtime::process::{Process, Start, enter_realtime};

fn policy_of(tid: libc::pid_t) -> i32 {
    // SAFETY: plain syscall on a thread of this process.
    unsafe { libc::sched_getscheduler(tid) }
}

#[test]
fn a_stage_opens_normally_scheduled_and_every_thread_enters_real_time_at_the_loop() {
    let start = Start::new(
        ProcessKind::Registration,
        ProcessArgs {
            config: Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml"),
            instance: Some(format!("rtentry{}", std::process::id())),
            log_json: false,
        },
    );
    // A thread started while the stage opens (as the MicroScribe reader is).
    let (tid_tx, tid_rx) = std::sync::mpsc::channel();
    let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
    let opened_thread = std::thread::spawn(move || {
        // SAFETY: gettid takes no arguments.
        tid_tx.send(unsafe { libc::gettid() }).unwrap();
        let _ = stop_rx.recv();
    });
    let opened_tid = tid_rx.recv().unwrap();

    let Process {
        mut heartbeat,
        realtime,
        ..
    } = start
        .open_realtime(&RealtimeConfig::default())
        .expect("the stage opens");
    assert_eq!(policy_of(0), libc::SCHED_OTHER, "opened at real time");
    assert_eq!(
        Scheduling::from_code(heartbeat.status_mut().scheduling),
        Some(Scheduling::Normal),
        "the heartbeat must not claim real time before it is entered"
    );

    let scheduled = enter_realtime(realtime, &mut heartbeat);
    let status = heartbeat.status_mut();
    assert_eq!(status.scheduling, scheduled.scheduling.code());
    match scheduled.scheduling {
        Scheduling::Fifo => {
            let plan = ProcessKind::Registration.realtime_priority().unwrap();
            assert_eq!(status.rt_priority, plan as u32);
            assert_eq!(policy_of(0), libc::SCHED_FIFO);
            assert_eq!(
                policy_of(opened_tid),
                libc::SCHED_FIFO,
                "a thread started before the loop stayed normally scheduled"
            );
        }
        // A machine that refuses real time: the stage runs on normally and says so.
        Scheduling::Refused => {
            assert_eq!(status.rt_priority, 0);
            assert_eq!(policy_of(0), libc::SCHED_OTHER);
        }
        Scheduling::Normal => panic!("real time is on by default"),
    }
    stop_tx.send(()).unwrap();
    opened_thread.join().unwrap();
}
