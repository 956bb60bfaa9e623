//! Which CPUs the calling thread may run on, and pinning it to some of them
//! (`sched_getaffinity` / `sched_setaffinity`, thread 0 = the caller).

/// The CPUs the calling thread may run on, in ascending order.
pub fn allowed() -> std::io::Result<Vec<usize>> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity writes at most its size into it,
    // and CPU_ISSET only reads inside it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok((0..libc::CPU_SETSIZE as usize)
            .filter(|&cpu| libc::CPU_ISSET(cpu, &set))
            .collect())
    }
}

/// Pins the calling thread to `cpus` (each below `CPU_SETSIZE`, 1024). For a whole process,
/// call it before any other thread starts: threads started later inherit it.
pub fn pin(cpus: &[usize]) -> std::io::Result<()> {
    if let Some(&cpu) = cpus.iter().find(|&&c| c >= libc::CPU_SETSIZE as usize) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "CPU {cpu} is beyond the {} a CPU set holds",
                libc::CPU_SETSIZE
            ),
        ));
    }
    // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET only write inside it (every index
    // checked above), and sched_setaffinity reads it for the calling thread.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        for &cpu in cpus {
            libc::CPU_SET(cpu, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_pinned_to_one_allowed_cpu_is_allowed_only_that_one() {
        let all = allowed().unwrap();
        assert!(!all.is_empty(), "a running thread may run somewhere");
        let last = *all.last().unwrap();
        let seen = std::thread::spawn(move || {
            pin(&[last]).unwrap();
            allowed().unwrap()
        })
        .join()
        .unwrap();
        assert_eq!(seen, vec![last]);
        // The pin was the spawned thread's alone.
        assert_eq!(allowed().unwrap(), all);
    }

    #[test]
    fn a_cpu_beyond_the_set_is_refused_by_name() {
        let e = pin(&[4096]).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains("CPU 4096"), "{e}");
    }
}
