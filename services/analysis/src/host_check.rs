//! `dynreg host-check`: the deployment facts of this machine that decide the pipeline's lag,
//! each with a verdict and what to change (docs/realtime.md says why each matters).
//!
//! Every fact is read from a file under `/proc` or `/sys` (relative to a root, so a test can
//! give a tree of its own) or from this process's limits; a file that is not there is
//! `unknown`, never an error: a VM or a container shows less of the machine.

use std::path::{Path, PathBuf};

use serde::Serialize;

/// How a fact stands for a real-time cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// As a cell PC should have it.
    Good,
    /// Works, but costs latency or safety margin: change it on a cell PC.
    Change,
    /// Not readable here.
    Unknown,
}

impl core::fmt::Display for Verdict {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.pad(match self {
            Verdict::Good => "good",
            Verdict::Change => "change",
            Verdict::Unknown => "unknown",
        })
    }
}

/// One fact.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Check {
    /// What is checked (`real-time kernel`, `rt throttling`, ...).
    pub fact: &'static str,
    /// What was found.
    pub found: String,
    /// The verdict.
    pub verdict: Verdict,
    /// What to change (empty when good).
    pub advice: String,
}

/// This process's limits and privileges, which decide whether the stages get `SCHED_FIFO`
/// and locked memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// `RLIMIT_RTPRIO` soft limit (`u64::MAX`: unlimited).
    pub rtprio: u64,
    /// `RLIMIT_MEMLOCK` soft limit in bytes (`u64::MAX`: unlimited).
    pub memlock_bytes: u64,
    /// Whether the process has `CAP_SYS_NICE` (root has it), which overrides `RLIMIT_RTPRIO`.
    pub cap_sys_nice: bool,
    /// Whether it has `CAP_IPC_LOCK`, which overrides `RLIMIT_MEMLOCK`.
    pub cap_ipc_lock: bool,
}

impl Limits {
    /// This process's.
    pub fn of_this_process(root: &Path) -> Limits {
        use dynreg_bb::privileges::{
            CAP_IPC_LOCK, CAP_SYS_NICE, effective_capabilities, has, soft_limit,
        };
        let caps = read(root, "proc/self/status")
            .map(|s| effective_capabilities(&s))
            .unwrap_or(0);
        Limits {
            rtprio: soft_limit(libc::RLIMIT_RTPRIO).unwrap_or(0),
            memlock_bytes: soft_limit(libc::RLIMIT_MEMLOCK).unwrap_or(0),
            cap_sys_nice: has(caps, CAP_SYS_NICE),
            cap_ipc_lock: has(caps, CAP_IPC_LOCK),
        }
    }
}

fn read(root: &Path, file: &str) -> Option<String> {
    std::fs::read_to_string(root.join(file))
        .ok()
        .map(|s| s.trim().to_owned())
}

fn check(fact: &'static str, found: String, verdict: Verdict, advice: &str) -> Check {
    Check {
        fact,
        found,
        verdict,
        advice: if verdict == Verdict::Good {
            String::new()
        } else {
            advice.to_owned()
        },
    }
}

/// `good`, or to change with `advice`.
fn judged(fact: &'static str, found: String, good: bool, advice: &str) -> Check {
    let verdict = if good { Verdict::Good } else { Verdict::Change };
    check(fact, found, verdict, advice)
}

fn unknown(fact: &'static str, what: &str) -> Check {
    Check {
        fact,
        found: format!("{what} not readable"),
        verdict: Verdict::Unknown,
        advice: String::new(),
    }
}

/// A CPU list as the kernel writes it (`0-3,8,10-11`); `None` when it is not one.
pub fn parse_cpu_list(text: &str) -> Option<Vec<u32>> {
    let text = text.trim();
    let mut cpus = Vec::new();
    if text.is_empty() {
        return Some(cpus);
    }
    for part in text.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u32, u32) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
                if a > b {
                    return None;
                }
                cpus.extend(a..=b);
            }
            None => cpus.push(part.trim().parse().ok()?),
        }
    }
    Some(cpus)
}

/// Every check, from the files under `root` (`/` for this machine) and `limits`.
pub fn host_check(root: &Path, limits: Limits) -> Vec<Check> {
    vec![
        kernel(root),
        throttling(root),
        rt_priority(limits),
        memlock(limits),
        cpus(root),
        governor(root),
        idle(root),
        swap(root),
        clocksource(root),
        transparent_hugepages(root),
    ]
}

fn kernel(root: &Path) -> Check {
    const FACT: &str = "real-time kernel";
    let realtime = read(root, "sys/kernel/realtime").is_some_and(|v| v == "1");
    let Some(version) = read(root, "proc/sys/kernel/version") else {
        return unknown(FACT, "/proc/sys/kernel/version");
    };
    let release = read(root, "proc/sys/kernel/osrelease").unwrap_or_default();
    let found = format!("{release} {version}").trim().to_owned();
    judged(
        FACT,
        found,
        realtime || version.contains("PREEMPT_RT"),
        "boot a PREEMPT_RT kernel (Debian: linux-image-rt-amd64): without it a real-time stage still waits for non-preemptible kernel sections",
    )
}

fn throttling(root: &Path) -> Check {
    const FACT: &str = "rt throttling";
    let Some(runtime) = read(root, "proc/sys/kernel/sched_rt_runtime_us") else {
        return unknown(FACT, "/proc/sys/kernel/sched_rt_runtime_us");
    };
    let period = read(root, "proc/sys/kernel/sched_rt_period_us").unwrap_or_else(|| "?".into());
    let found = format!("sched_rt_runtime_us {runtime} of sched_rt_period_us {period}");
    match runtime.parse::<i64>() {
        Ok(r) if r > 0 => check(FACT, found, Verdict::Good, ""),
        _ => check(
            FACT,
            found,
            Verdict::Change,
            "keep RT throttling on (sysctl kernel.sched_rt_runtime_us=950000): a stuck real-time stage must not starve the supervisor that kills it",
        ),
    }
}

fn rt_priority(l: Limits) -> Check {
    const FACT: &str = "rt priority";
    let rtprio = if l.rtprio == u64::MAX {
        "unlimited".to_owned()
    } else {
        l.rtprio.to_string()
    };
    let found = format!(
        "RLIMIT_RTPRIO {rtprio}, CAP_SYS_NICE {}",
        if l.cap_sys_nice { "yes" } else { "no" }
    );
    // The gate asks for 30, the highest of the plan's priorities.
    judged(
        FACT,
        found,
        l.cap_sys_nice || l.rtprio >= 30,
        "let the operator's group use SCHED_FIFO up to 30 (/etc/security/limits.d: `@dynreg - rtprio 30`), or the stages run at normal priority",
    )
}

fn memlock(l: Limits) -> Check {
    const FACT: &str = "memory locking";
    let found = format!(
        "RLIMIT_MEMLOCK {}, CAP_IPC_LOCK {}",
        if l.memlock_bytes == u64::MAX {
            "unlimited".to_owned()
        } else {
            format!("{} KiB", l.memlock_bytes / 1024)
        },
        if l.cap_ipc_lock { "yes" } else { "no" }
    );
    // A stage's resident set is a few tens of MiB (iceoryx2's segments included).
    judged(
        FACT,
        found,
        l.cap_ipc_lock || l.memlock_bytes >= 256 << 20,
        "allow locking memory (/etc/security/limits.d: `@dynreg - memlock unlimited`), so no page of a stage is paged out or faulted in at run time",
    )
}

fn cpus(root: &Path) -> Check {
    const FACT: &str = "cpus";
    let Some(online) = read(root, "sys/devices/system/cpu/online").and_then(|s| parse_cpu_list(&s))
    else {
        return unknown(FACT, "/sys/devices/system/cpu/online");
    };
    let isolated = read(root, "sys/devices/system/cpu/isolated")
        .and_then(|s| parse_cpu_list(&s))
        .unwrap_or_default();
    let nohz = read(root, "sys/devices/system/cpu/nohz_full")
        .filter(|s| s != "(null)")
        .and_then(|s| parse_cpu_list(&s))
        .unwrap_or_default();
    let found = format!(
        "{} online, isolated {:?}, nohz_full {:?}",
        online.len(),
        isolated,
        nohz
    );
    // Acquisition, registration, gate and output, and one core for everything else.
    judged(
        FACT,
        found,
        online.len() >= 5 && isolated.len() >= 4,
        "give the four pipeline stages cores of their own: at least 5 CPUs, 4 isolated (isolcpus=managed_irq,domain,1-4 nohz_full=1-4 rcu_nocbs=1-4), the stages pinned there (`[realtime] cpus`)",
    )
}

fn governor(root: &Path) -> Check {
    const FACT: &str = "cpu frequency governor";
    let mut governors: Vec<String> = Vec::new();
    let dir = root.join("sys/devices/system/cpu");
    if let Ok(entries) = std::fs::read_dir(&dir) {
        let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
        paths.sort();
        for p in paths {
            let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.starts_with("cpu")
                && name[3..].chars().all(|c| c.is_ascii_digit())
                && name.len() > 3
                && let Ok(g) = std::fs::read_to_string(p.join("cpufreq/scaling_governor"))
            {
                let g = g.trim().to_owned();
                if !governors.contains(&g) {
                    governors.push(g);
                }
            }
        }
    }
    if governors.is_empty() {
        return check(
            FACT,
            "no cpufreq (a VM, or a fixed clock)".into(),
            Verdict::Unknown,
            "",
        );
    }
    let found = governors.join(", ");
    judged(
        FACT,
        found,
        governors.iter().all(|g| g == "performance"),
        "set the governor to performance (cpupower frequency-set -g performance): a core that clocks down wakes up slower",
    )
}

fn idle(root: &Path) -> Check {
    const FACT: &str = "cpu idle states";
    let driver = read(root, "sys/devices/system/cpu/cpuidle/current_driver");
    let mut deepest: Option<(String, u64)> = None;
    if let Ok(entries) = std::fs::read_dir(root.join("sys/devices/system/cpu/cpu0/cpuidle")) {
        for e in entries.flatten() {
            let p = e.path();
            let disabled = read(root, &rel(root, &p.join("disable"))).is_some_and(|v| v == "1");
            let latency = read(root, &rel(root, &p.join("latency")))
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0);
            let name = read(root, &rel(root, &p.join("name"))).unwrap_or_default();
            if !disabled && deepest.as_ref().is_none_or(|(_, l)| latency > *l) {
                deepest = Some((name, latency));
            }
        }
    }
    let Some(driver) = driver else {
        return unknown(FACT, "/sys/devices/system/cpu/cpuidle/current_driver");
    };
    let (found, verdict) = match &deepest {
        Some((name, latency)) => (
            format!("driver {driver}, deepest enabled state {name} (exit latency {latency} µs)"),
            if *latency <= 10 {
                Verdict::Good
            } else {
                Verdict::Change
            },
        ),
        None => (format!("driver {driver}, no states listed"), Verdict::Good),
    };
    check(
        FACT,
        found,
        verdict,
        "limit the idle states the pipeline's cores may enter (kernel: intel_idle.max_cstate=1 or processor.max_cstate=1; or hold /dev/cpu_dma_latency at 0): a deep state adds its exit latency to every wake-up",
    )
}

/// `path` relative to `root` (for [`read`]).
fn rel(root: &Path, path: &Path) -> String {
    path.strip_prefix(root)
        .unwrap_or(path)
        .display()
        .to_string()
}

fn swap(root: &Path) -> Check {
    const FACT: &str = "swap";
    let Some(swaps) = read(root, "proc/swaps") else {
        return unknown(FACT, "/proc/swaps");
    };
    let devices: Vec<&str> = swaps
        .lines()
        .skip(1)
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    if devices.is_empty() {
        check(FACT, "off".into(), Verdict::Good, "")
    } else {
        check(
            FACT,
            format!("on: {}", devices.join(", ")),
            Verdict::Change,
            "turn swap off on a cell PC (swapoff -a), or make sure the stages lock their memory: a page swapped out is a stall of milliseconds",
        )
    }
}

fn clocksource(root: &Path) -> Check {
    const FACT: &str = "clock source";
    let Some(current) = read(
        root,
        "sys/devices/system/clocksource/clocksource0/current_clocksource",
    ) else {
        return unknown(FACT, "current_clocksource");
    };
    // The TSC (and a hypervisor's paravirtual clock) is read without a system call; hpet and
    // acpi_pm cost a microsecond or more per clock_gettime, which every stamp pays.
    let good = matches!(
        current.as_str(),
        "tsc" | "kvm-clock" | "hyperv_clocksource_tsc_page"
    );
    check(
        FACT,
        current,
        if good { Verdict::Good } else { Verdict::Change },
        "use the TSC (kernel: tsc=reliable clocksource=tsc, if the CPU's TSC is invariant): every timeline stamp reads the clock",
    )
}

fn transparent_hugepages(root: &Path) -> Check {
    const FACT: &str = "transparent huge pages";
    let Some(text) = read(root, "sys/kernel/mm/transparent_hugepage/enabled") else {
        return unknown(FACT, "transparent_hugepage/enabled");
    };
    // The kernel marks the mode in use with brackets: `always [madvise] never`.
    let mode = text
        .split_whitespace()
        .find(|w| w.starts_with('['))
        .map(|w| w.trim_matches(['[', ']']).to_owned())
        .unwrap_or(text.clone());
    let good = mode != "always";
    check(
        FACT,
        mode,
        if good { Verdict::Good } else { Verdict::Change },
        "set transparent huge pages to madvise (transparent_hugepage=madvise): compaction for `always` stalls whoever faults a page",
    )
}

/// The checks as a table for a person.
pub fn to_text(checks: &[Check]) -> String {
    let mut out = String::new();
    for c in checks {
        out.push_str(&format!("{:<24} {:<8} {}\n", c.fact, c.verdict, c.found));
        if !c.advice.is_empty() {
            out.push_str(&format!("{:<24} {:<8} → {}\n", "", "", c.advice));
        }
    }
    let change = checks
        .iter()
        .filter(|c| c.verdict == Verdict::Change)
        .count();
    out.push_str(&format!(
        "{change} of {} facts to change for a real-time cell (docs/realtime.md)\n",
        checks.len()
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(root: &Path, file: &str, text: &str) {
        let p = root.join(file);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }

    const ROOTLESS: Limits = Limits {
        rtprio: 0,
        memlock_bytes: 8 << 20,
        cap_sys_nice: false,
        cap_ipc_lock: false,
    };

    #[test]
    fn cpu_lists_read_as_the_kernel_writes_them() {
        assert_eq!(
            parse_cpu_list("0-3,8,10-11"),
            Some(vec![0, 1, 2, 3, 8, 10, 11])
        );
        assert_eq!(parse_cpu_list(""), Some(vec![]));
        assert_eq!(parse_cpu_list("3-1"), None);
        assert_eq!(parse_cpu_list("x"), None);
    }

    #[test]
    fn a_prepared_cell_pc_is_good_throughout() {
        let dir = tempfile::tempdir().unwrap();
        let r = dir.path();
        write(r, "sys/kernel/realtime", "1\n");
        write(
            r,
            "proc/sys/kernel/version",
            "#1 SMP PREEMPT_RT Debian 6.1.0\n",
        );
        write(r, "proc/sys/kernel/osrelease", "6.1.0-rt-amd64\n");
        write(r, "proc/sys/kernel/sched_rt_runtime_us", "950000\n");
        write(r, "proc/sys/kernel/sched_rt_period_us", "1000000\n");
        write(r, "sys/devices/system/cpu/online", "0-5\n");
        write(r, "sys/devices/system/cpu/isolated", "1-4\n");
        write(r, "sys/devices/system/cpu/nohz_full", "1-4\n");
        for cpu in 0..6 {
            write(
                r,
                &format!("sys/devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor"),
                "performance\n",
            );
        }
        write(
            r,
            "sys/devices/system/cpu/cpuidle/current_driver",
            "intel_idle\n",
        );
        for (i, (name, latency, disable)) in [("POLL", 0, 0), ("C1", 2, 0), ("C6", 133, 1)]
            .iter()
            .enumerate()
        {
            let s = format!("sys/devices/system/cpu/cpu0/cpuidle/state{i}");
            write(r, &format!("{s}/name"), name);
            write(r, &format!("{s}/latency"), &latency.to_string());
            write(r, &format!("{s}/disable"), &disable.to_string());
        }
        write(r, "proc/swaps", "Filename Type Size Used Priority\n");
        write(
            r,
            "sys/devices/system/clocksource/clocksource0/current_clocksource",
            "tsc\n",
        );
        write(
            r,
            "sys/kernel/mm/transparent_hugepage/enabled",
            "always [madvise] never\n",
        );
        let limits = Limits {
            rtprio: 30,
            memlock_bytes: u64::MAX,
            cap_sys_nice: false,
            cap_ipc_lock: false,
        };
        let checks = host_check(r, limits);
        let bad: Vec<_> = checks
            .iter()
            .filter(|c| c.verdict != Verdict::Good)
            .collect();
        assert!(bad.is_empty(), "{bad:#?}");
        assert!(to_text(&checks).contains("0 of 10 facts to change"));
    }

    #[test]
    fn a_development_vm_is_told_what_to_change_and_what_is_unknown() {
        let dir = tempfile::tempdir().unwrap();
        let r = dir.path();
        write(
            r,
            "proc/sys/kernel/version",
            "#1 SMP PREEMPT_DYNAMIC Debian 6.1.0\n",
        );
        write(r, "proc/sys/kernel/sched_rt_runtime_us", "-1\n");
        write(r, "sys/devices/system/cpu/online", "0-1\n");
        write(r, "sys/devices/system/cpu/isolated", "\n");
        write(
            r,
            "sys/devices/system/cpu/cpuidle/current_driver",
            "acpi_idle\n",
        );
        let s = "sys/devices/system/cpu/cpu0/cpuidle/state1";
        write(r, &format!("{s}/name"), "C3");
        write(r, &format!("{s}/latency"), "100");
        write(r, &format!("{s}/disable"), "0");
        write(
            r,
            "proc/swaps",
            "Filename Type Size Used Priority\n/swapfile file 1048572 0 -2\n",
        );
        write(
            r,
            "sys/devices/system/clocksource/clocksource0/current_clocksource",
            "hpet\n",
        );
        write(
            r,
            "sys/kernel/mm/transparent_hugepage/enabled",
            "[always] madvise never\n",
        );
        let checks = host_check(r, ROOTLESS);
        let verdict = |fact: &str| {
            checks
                .iter()
                .find(|c| c.fact == fact)
                .unwrap_or_else(|| panic!("{fact}"))
                .verdict
        };
        for fact in [
            "real-time kernel",
            "rt throttling",
            "rt priority",
            "memory locking",
            "cpus",
            "cpu idle states",
            "swap",
            "clock source",
            "transparent huge pages",
        ] {
            assert_eq!(verdict(fact), Verdict::Change, "{fact}: {checks:#?}");
        }
        assert_eq!(verdict("cpu frequency governor"), Verdict::Unknown);
        assert!(
            checks
                .iter()
                .filter(|c| c.verdict == Verdict::Change)
                .all(|c| !c.advice.is_empty())
        );
        // Nothing there at all: every fact unknown or judged from this process, no error.
        let empty = tempfile::tempdir().unwrap();
        let checks = host_check(empty.path(), ROOTLESS);
        assert_eq!(checks.len(), 10);
        assert_eq!(
            checks
                .iter()
                .filter(|c| c.verdict == Verdict::Unknown)
                .count(),
            8
        );
    }
}
