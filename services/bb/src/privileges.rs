//! What this process may do that real-time scheduling needs: its resource limits and its
//! effective capabilities (read from `/proc/<pid>/status`).

/// `CAP_IPC_LOCK`: lock memory beyond `RLIMIT_MEMLOCK`.
pub const CAP_IPC_LOCK: u32 = 14;
/// `CAP_SYS_NICE`: real-time priorities beyond `RLIMIT_RTPRIO`.
pub const CAP_SYS_NICE: u32 = 23;

/// The soft limit of `resource` (`libc::RLIMIT_*`): `u64::MAX` when unlimited, `None` when
/// it cannot be read.
pub fn soft_limit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct it is given.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return None;
    }
    Some(if r.rlim_cur == libc::RLIM_INFINITY {
        u64::MAX
    } else {
        r.rlim_cur
    })
}

/// The effective capability set in a `/proc/<pid>/status` text (its `CapEff:` line; 0 when
/// there is none).
pub fn effective_capabilities(status: &str) -> u64 {
    status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .unwrap_or(0)
}

/// Whether capability `cap` is in the set `caps`.
pub fn has(caps: u64, cap: u32) -> bool {
    caps & (1 << cap) != 0
}

/// This process's effective capabilities.
pub fn this_process_capabilities() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .map(|s| effective_capabilities(&s))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capabilities_are_read_from_the_status_text() {
        let status = "Name:\tx\nCapInh:\t0000000000000000\nCapEff:\t0000000000804000\n";
        let caps = effective_capabilities(status);
        assert!(has(caps, CAP_IPC_LOCK) && has(caps, CAP_SYS_NICE));
        assert!(!has(
            effective_capabilities("CapEff:\t0000000000004000"),
            CAP_SYS_NICE
        ));
        assert_eq!(effective_capabilities("Name:\tx\n"), 0);
    }

    #[test]
    fn a_limit_is_read_or_said_to_be_unlimited() {
        assert!(soft_limit(libc::RLIMIT_MEMLOCK).is_some());
    }
}
