//! Progress of long interactive work (`dynreg calibrate base`): a bar on a terminal
//! (indicatif), plain lines otherwise, with the step, n of N and the time left
//! (`dynreg_bb::progress`).

use std::io::IsTerminal;

use dynreg_bb::clock::now_ns;
use dynreg_bb::progress::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// The display of one piece of long work.
pub struct Display {
    label: &'static str,
    progress: Progress,
    bar: Option<ProgressBar>,
}

impl Display {
    /// `total` steps of `label` (a bar when stderr is a terminal).
    pub fn new(label: &'static str, total: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total);
            if let Ok(style) = ProgressStyle::with_template("{prefix} [{bar:24}] {pos}/{len} {msg}")
            {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.set_prefix(label);
            bar
        });
        Self {
            label,
            progress: Progress::new(total, now_ns()),
            bar,
        }
    }

    /// Step `what` begins: `label: what (3 of 10, 1m05s elapsed, about 2m10s left)`.
    pub fn begin(&self, what: &str) {
        let state = self.progress.describe(now_ns(), true);
        match &self.bar {
            Some(bar) => bar.set_message(format!("{what} ({state})")),
            None => eprintln!("{}: {what} ({state})", self.label),
        }
    }

    /// A line of the work's own (above the bar on a terminal).
    pub fn say(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }

    /// The step under way is done.
    pub fn done(&mut self) {
        self.progress.advance();
        if let Some(bar) = &self.bar {
            bar.inc(1);
        }
    }
}

impl Drop for Display {
    fn drop(&mut self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
