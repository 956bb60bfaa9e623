//! Each process's CPU share, from the first and last heartbeat that carried its CPU time.

use dynreg_messages::{ProcessKind, StageStatus};

use super::analyse::LagAnalyzer;
use super::report::ProcessCpu;

/// The earliest and latest heartbeat of one process that carried a CPU time.
#[derive(Debug, Clone, Copy)]
pub(super) struct CpuAcc {
    pub(super) first: StageStatus,
    pub(super) last: StageStatus,
    pub(super) heartbeats: u64,
}

impl LagAnalyzer {
    pub(super) fn cpu_shares(&self) -> Vec<ProcessCpu> {
        let mut by_start: Vec<_> = self.cpu.iter().collect();
        by_start.sort_by_key(|((stage, pid), acc)| (*stage, acc.first.t_ns, *pid));
        by_start
            .into_iter()
            .map(|((stage, pid), acc)| {
                let over_ns = acc.last.t_ns - acc.first.t_ns;
                let cpu_ns = acc.last.cpu_ns.saturating_sub(acc.first.cpu_ns);
                ProcessCpu {
                    stage: ProcessKind::from_code(*stage)
                        .map_or("unknown", |v| v.name())
                        .to_owned(),
                    pid: *pid,
                    heartbeats: acc.heartbeats,
                    over_s: over_ns as f64 / 1e9,
                    cpu_ms: cpu_ns as f64 / 1e6,
                    share_pct: acc.last.cpu_share_pct(&acc.first),
                }
            })
            .collect()
    }
}
