//! The clocks dynreg reads: `CLOCK_MONOTONIC` for every stamp, the process's CPU time for
//! heartbeats, and `CLOCK_REALTIME` where a wall-clock time is written down.

/// `CLOCK_MONOTONIC` now, in nanoseconds: the time base of every timeline slot (0 if the
/// clock cannot be read, which Linux never does; 0 reads as "not stamped" downstream).
pub fn now_ns() -> u64 {
    read_clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time this process has used so far (all its threads), in nanoseconds: heartbeats
/// carry it so a recording shows each process's CPU share.
pub fn process_cpu_ns() -> u64 {
    read_clock_ns(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// Wall-clock time now, ns since the Unix epoch (UTC; 0 if the clock cannot be read).
pub fn unix_now_ns() -> u64 {
    read_clock_ns(libc::CLOCK_REALTIME)
}

/// Wall-clock time now, whole seconds since the Unix epoch (UTC).
pub fn unix_now_s() -> u64 {
    unix_now_ns() / 1_000_000_000
}

fn read_clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the valid, writable timespec passed to it.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    if rc != 0 || ts.tv_sec < 0 || ts.tv_nsec < 0 {
        return 0;
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_advances() {
        let a = now_ns();
        let b = now_ns();
        assert!(b >= a && a > 0);
    }

    #[test]
    fn the_process_cpu_clock_advances_with_work() {
        let start = process_cpu_ns();
        let wall = now_ns();
        // Work until a millisecond of CPU has been used (bounded by 10 s of wall time).
        let mut x = 0u64;
        while process_cpu_ns() < start + 1_000_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            assert!(
                now_ns() < wall + 10_000_000_000,
                "the CPU clock did not advance"
            );
        }
        assert!(process_cpu_ns() >= start + 1_000_000);
    }

    #[test]
    fn unix_time_agrees_with_the_standard_library() {
        let std_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs();
        let ours = unix_now_s();
        assert!(ours.abs_diff(std_s) <= 1, "{ours} vs {std_s}");
        // After 2020: a clock read as 0 would fail here.
        assert!(unix_now_ns() > 1_577_836_800_000_000_000);
    }
}
