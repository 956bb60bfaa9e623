//! The restart delays the supervisor chose, as its `events.log` says them:
//! `20261215-171203 safety: killed (SIGKILL) after 12.3 s; restart in 200 ms`.

/// The backoff (ms) of every restart of `stage` in `events_log`, in order.
pub fn restart_backoffs_ms(events_log: &str, stage: &str) -> Vec<u64> {
    let prefix = format!("{stage}: ");
    events_log
        .lines()
        .filter_map(|line| {
            // "<stamp> <stage>: ...": the stamp has no spaces.
            let (_, event) = line.split_once(' ')?;
            let rest = event.strip_prefix(&prefix)?;
            let (_, after) = rest.rsplit_once("; restart in ")?;
            after.strip_suffix(" ms")?.trim().parse::<u64>().ok()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOG: &str = "\
20261215-171200 recorder: started pid 100: /b/dynreg-recorder --instance x
20261215-171200 safety: started pid 101: /b/dynreg-safety --instance x
20261215-171203 safety: killed (SIGKILL) after 3.1 s; restart in 200 ms
20261215-171203 registration: killed (SIGKILL) after 3.2 s; restart in 400 ms
20261215-171203 safety: started pid 102: /b/dynreg-safety --instance x
20261215-171209 safety: exited with code 10 (internal error) after 6.0 s; restart in 400 ms
20261215-171210 acquisition: exited with code 6 (end of input) after 1.0 s; not restarted
";

    #[test]
    fn backoffs_of_one_stage_in_order() {
        assert_eq!(restart_backoffs_ms(LOG, "safety"), vec![200, 400]);
        assert_eq!(restart_backoffs_ms(LOG, "registration"), vec![400]);
        assert!(restart_backoffs_ms(LOG, "acquisition").is_empty());
        // "safety" must not match a stage whose name only starts the same.
        assert!(restart_backoffs_ms(LOG, "safe").is_empty());
    }
}
