//! A real-time stage stuck on the CPU (H-71), on the real supervisor: the acquisition,
//! started by `dynreg up` at its `SCHED_FIFO` priority, stops heartbeating because a thread
//! of it busy-loops at that priority on the stage's CPU (the test-only
//! `spinning_acquisition`, swapped in through `--bin-dir`; no fault hook in a production
//! binary). The supervisor's hung-stage watchdog must kill it and start it again; meanwhile
//! the machine is not starved (a normal thread of this test keeps running, and one pinned to
//! the spun CPU still gets the time RT throttling leaves), and the gate holds the arm where
//! it stood, then latches `stale-fault` for an operator: nothing unvetted moves.
//!
//! RT throttling (`/proc/sys/kernel/sched_rt_runtime_us` not -1) is asserted, not skipped:
//! H-71 depends on it, and a cell PC with it off lets one stuck stage take a core for good
//! (docs/realtime.md). On a machine that refuses real-time the stage cannot spin at a
//! priority, and the test says so and checks nothing else.

use std::fs;
use std::path::Path;
use std::time::{Duration, Instant};

use dynreg_analysis::witness::{HostRecord, Witness, WitnessOptions};
use dynreg_config::CellConfig;
use dynreg_messages::service::Topic;
use dynreg_messages::{Command, GateState, ProcessKind, Reasons, Scheduling};
use dynreg_runtime::{Ports, now_ns};
use dynreg_supervision::process::SUPERVISOR_BINARY;
use dynreg_system_tests::{Set, bin, bin_dir};

/// The watchdog's bound in this test: longer than one RT period (1 s), so the spin spans a
/// whole period and throttling must leave the spun CPU's normal threads their share.
const HEARTBEAT_TIMEOUT_MS: u64 = 2500;

/// The kernel's RT bandwidth: (runtime, period) µs; runtime -1 is "no throttling".
fn rt_bandwidth() -> (i64, i64) {
    let read = |name: &str| -> i64 {
        let path = format!("/proc/sys/kernel/{name}");
        fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("{path}: {e}"))
            .trim()
            .parse()
            .unwrap_or_else(|e| panic!("{path}: {e}"))
    };
    (read("sched_rt_runtime_us"), read("sched_rt_period_us"))
}

/// A folder with the supervisor and every binary of the plan, the acquisition's being the
/// spinning one.
fn bin_dir_with_spinner(dir: &Path) {
    fs::create_dir_all(dir).unwrap();
    std::os::unix::fs::symlink(bin(SUPERVISOR_BINARY), dir.join(SUPERVISOR_BINARY)).unwrap();
    for &kind in ProcessKind::ALL.iter() {
        let real = bin_dir().join(kind.binary());
        let link = dir.join(kind.binary());
        let target = if kind == ProcessKind::Acquisition {
            Path::new(env!("CARGO_BIN_EXE_spinning_acquisition")).to_path_buf()
        } else {
            real
        };
        if !link.exists() {
            std::os::unix::fs::symlink(target, link).unwrap();
        }
    }
}

/// `dynreg up`, stopped (SIGTERM: it stops its set in order) however the test ends.
struct Up(std::process::Child);

impl Drop for Up {
    fn drop(&mut self) {
        terminate(&mut self.0);
    }
}

fn terminate(up: &mut std::process::Child) {
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(up.id() as i32, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(10);
    while up.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = up.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = up.wait();
}

#[test]
fn a_spinning_real_time_stage_is_killed_by_the_watchdog_and_the_machine_runs_meanwhile() {
    let (runtime_us, period_us) = rt_bandwidth();
    assert!(
        runtime_us >= 0 && runtime_us < period_us,
        "RT throttling is off (kernel.sched_rt_runtime_us = {runtime_us}, period \
         {period_us}): one stuck real-time stage could take a CPU for good (H-71). Set \
         `sysctl kernel.sched_rt_runtime_us=950000` (the kernel's default; docs/realtime.md)"
    );
    let set = Set::new("spin", |t| {
        t.replace(
            "# heartbeat_timeout_ms = 1200",
            &format!("heartbeat_timeout_ms = {HEARTBEAT_TIMEOUT_MS}"),
        )
    });
    let cell = CellConfig::load(&set.config).unwrap();
    assert_eq!(
        u64::from(cell.supervisor.heartbeat_timeout_ms),
        HEARTBEAT_TIMEOUT_MS
    );
    let bins = set.path("bins");
    bin_dir_with_spinner(&bins);
    let run = set.path("run");
    let _up = Up(set.spawn_up_from(
        &bins,
        &run,
        &[
            "--output",
            "null",
            "--",
            "--source",
            "sim",
            "--profile",
            "sinusoid",
        ],
    ));
    let events = || fs::read_to_string(run.join("events.log")).unwrap_or_default();
    let first = set.wait_for_heartbeat(ProcessKind::Acquisition, Duration::from_secs(30), |_| true);
    if Scheduling::from_code(first.scheduling) != Some(Scheduling::Fifo) {
        eprintln!(
            "SKIPPED: this machine refuses real-time scheduling (the acquisition runs {:?}); a \
             stage cannot spin at a priority here (RLIMIT_RTPRIO, docs/realtime.md)",
            Scheduling::from_code(first.scheduling)
        );
        return;
    }
    let ports = Ports::new(set.instance(), "spintest").unwrap();
    let sub = ports.subscriber::<Command>(Topic::Command, 8192).unwrap();
    set.register();
    set.arm();
    let mut commands: Vec<Command> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while commands
        .iter()
        .rev()
        .take_while(|c| c.state == GateState::Tracking.code())
        .count()
        < 250
    {
        sub.drain(|c| commands.push(*c)).unwrap();
        assert!(
            Instant::now() < deadline,
            "the set never tracked:\n{}",
            events()
        );
        std::thread::sleep(Duration::from_millis(2));
    }

    // The fault: the acquisition spins at its priority on the last CPU.
    let cpu = std::thread::available_parallelism().map_or(0, |n| n.get() - 1);
    // A normal thread free to run on any CPU: the machine was not starved if it ran on time
    // (the system tests' `HostWitness` pins one to each CPU, the spun one included, which is
    // what this test starves on purpose).
    let witness = Witness::start(WitnessOptions::NORMAL);
    let pinned = Witness::start(WitnessOptions {
        cpu: Some(cpu),
        ..WitnessOptions::NORMAL
    });
    let spun_pid = first.pid;
    let spin_ns = now_ns();
    fs::write(set.dir.path().join("spin-now"), b"").unwrap();
    let restarted = set.wait_for_heartbeat(
        ProcessKind::Acquisition,
        Duration::from_millis(HEARTBEAT_TIMEOUT_MS + 15_000),
        |s| s.pid != spun_pid,
    );
    let restarted_ns = now_ns();
    let late = HostRecord {
        cpus: vec![witness.stop()],
    }
    .max_late_ns_within(spin_ns, restarted_ns);
    let pinned = HostRecord {
        cpus: vec![pinned.stop()],
    };
    assert_eq!(
        pinned.cpus[0].cpu,
        Some(cpu),
        "pinning the witness to CPU {cpu}"
    );
    let pinned_wakes = pinned.stalls(spin_ns, restarted_ns).wakeups;
    // The longest it did not run: the millisecond it slept and how late it woke.
    let pinned_gap = pinned.max_late_ns_within(spin_ns, restarted_ns) + 1_000_000;
    // The gate's last word on the old acquisition's samples, and a little after.
    let settle = Instant::now() + Duration::from_millis(300);
    while Instant::now() < settle {
        sub.drain(|c| commands.push(*c)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    let log = events();
    println!(
        "spin to restart {:.0} ms; the test's witness was at most {:.1} ms late; the witness \
         pinned to CPU {cpu} woke {pinned_wakes} times, longest gap {:.0} ms",
        (restarted_ns - spin_ns) as f64 * 1e-6,
        late as f64 * 1e-6,
        pinned_gap as f64 * 1e-6
    );
    let spun = fs::read_to_string(run.join("logs/acquisition.log")).unwrap_or_default();
    assert!(
        spun.contains("spinning-acquisition: spinning on CPU"),
        "the stage never spun:\n{spun}"
    );

    // The watchdog killed the spinning process (not a crash, not the test).
    assert!(
        log.contains("acquisition: hung (no heartbeat for")
            && log.contains(&format!("killing pid {spun_pid} (SIGKILL)")),
        "the watchdog did not kill pid {spun_pid}:\n{log}"
    );
    // SAFETY: kill(pid, 0) only asks whether it exists.
    assert_ne!(
        unsafe { libc::kill(spun_pid as i32, 0) },
        0,
        "the spinning process {spun_pid} is still alive"
    );
    // Within its bound: the timeout from the last heartbeat, the supervisor's tick and the
    // restart's backoff, with a second for a busy machine.
    let bound_ms = HEARTBEAT_TIMEOUT_MS + 20 + u64::from(cell.supervisor.backoff_min_ms) + 1000;
    assert!(
        restarted_ns - spin_ns < bound_ms * 1_000_000,
        "restarted {} ms after the spin began (bound {bound_ms} ms)",
        (restarted_ns - spin_ns) / 1_000_000
    );

    // The machine was not starved: a normal thread ran on time enough to tell (well within
    // the watchdog's bound: it is what lets the supervisor act), and the spun CPU's own
    // normal thread got the share RT throttling leaves at least once a period.
    // (On a single CPU the spun one is all there is: the pinned witness's bound below is
    // the whole claim.)
    assert!(
        cpu == 0 || late < 500_000_000,
        "the test's witness was {} ms late: the machine starved",
        late / 1_000_000
    );
    assert!(
        pinned_gap < (period_us as u64 + 250_000) * 1000,
        "a normal thread on the spun CPU {cpu} did not run for {} ms: RT throttling did not \
         leave it its share",
        pinned_gap / 1_000_000
    );

    // The gate held where the arm stood and latched stale-fault: nothing moved meanwhile.
    let during: Vec<&Command> = commands
        .iter()
        .filter(|c| c.header.timeline.t_gate_send_ns > spin_ns)
        .collect();
    let first_hold = during
        .iter()
        .position(|c| c.state != GateState::Tracking.code())
        .expect("the gate never held");
    let held = during[first_hold].T_D0_D6;
    for c in &during[first_hold..] {
        let state = GateState::from_code(c.state);
        assert!(
            c.state != GateState::Tracking.code(),
            "tracking again without an operator after a spin longer than fault_after_ms"
        );
        if c.motion_allowed != 0 {
            // Equal but for rounding: when the output comes back after the spin starved it,
            // the gate re-seats its safe pose on the pose the output reports, the held pose
            // through the controller's xyz-rpy and back (1e-15 apart, seen beside two loops).
            let moved = c
                .T_D0_D6
                .iter()
                .zip(&held)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(
                moved < 1e-9,
                "a {state:?} command moved the arm ({moved:e} in {:?} against {held:?})",
                c.T_D0_D6
            );
        }
    }
    assert!(
        during[first_hold..]
            .iter()
            .any(|c| Reasons(c.reasons).contains(Reasons::STALE_INPUT)),
        "the gate did not hold on stale input"
    );
    let last = during.last().unwrap();
    assert_eq!(
        last.state,
        GateState::Faulted.code(),
        "a stall of {} ms > fault_after_ms is a fault an operator must see: {}",
        (restarted_ns - spin_ns) / 1_000_000,
        Reasons(last.reasons)
    );
    assert!(Reasons(last.reasons).contains(Reasons::STALE_FAULT));
    assert!(restarted.pid != spun_pid);
}
