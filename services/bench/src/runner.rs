//! The run: latency rounds interleaved (baseline, pipeline, baseline, pipeline, ...), then
//! system calls per sample (strace, separate rounds: strace slows what it traces), then the
//! rate sweep, then restart-to-first-sample per stage. Every round starts its chain afresh
//! and stops it, so neither runs while the other is measured.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use dynreg_analysis::witness::{HostRecord, HostWitness, WitnessOptions};
use dynreg_messages::ProcessKind;
use dynreg_runtime::clock::now_ns;

use crate::baseline::{self, UdpChain};
use crate::error::{BenchError, io};
use crate::events::restart_backoffs_ms;
use crate::host::{HostAttribution, WITNESS_PRIORITY, attribute};
use crate::pipeline::{Output, PipelineOptions, PipelineSet};
use crate::procstat;
use crate::recorded;
use crate::report::{
    Report, Restart, Round, Side, StageCpu, StageSyscalls, SweepPoint, TrackingRound,
};
use crate::set_plan::SetPlan;
use crate::stats::Latencies;
use crate::strace;
use crate::trace::{Trace, Window, WindowResult};

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// The dynreg binaries measured (`dynreg`, `dynreg-acquisition`, ...).
    pub bin_dir: PathBuf,
    /// The baseline's `dynreg-bench-udp`.
    pub udp_bin: PathBuf,
    /// The cell configuration.
    pub config: PathBuf,
    /// The simulated digitizer's profile.
    pub profile: String,
    /// Where the JSON, the PNG, the table and every round's folder go.
    pub out: PathBuf,
    /// What is measured (a commit), printed and written.
    pub label: String,
    /// Latency rounds per side.
    pub rounds: usize,
    /// Measured length of a latency round, s.
    pub round_seconds: f64,
    /// Run before each measured window, s (after the set is armed).
    pub warmup_seconds: f64,
    /// strace window per stage, s (0: no system call rounds).
    pub strace_seconds: f64,
    /// The strace binary.
    pub strace: PathBuf,
    /// Sweep periods, µs (empty: no sweep).
    pub sweep_periods_us: Vec<u32>,
    /// Measured length of a sweep round, s.
    pub sweep_seconds: f64,
    /// Measure restart-to-first-sample.
    pub restarts: bool,
    /// Measured length of the tracking round, s (0: none).
    pub tracking_seconds: f64,
    /// The simulated jaw's profile in the tracking round.
    pub tracking_profile: String,
}

/// The period of the latency rounds (the acquisition's configured 500 Hz).
pub const LATENCY_PERIOD_US: u32 = 2000;

/// Progress lines go to stderr, the table to stdout.
fn say(line: &str) {
    eprintln!("bench: {line}");
}

fn sleep_s(s: f64) {
    std::thread::sleep(Duration::from_secs_f64(s.max(0.0)));
}

/// A witness of the host on each CPU for a window of about `seconds` (docs/realtime.md:
/// whose miss).
fn witness(seconds: f64) -> HostWitness {
    HostWitness::start(WitnessOptions {
        period_ns: 1_000_000,
        fifo_priority: Some(WITNESS_PRIORITY),
        cpu: None,
        expected_ns: ((seconds + 5.0) * 1e9) as u64,
    })
}

/// Named processes' CPU ticks over a window of `seconds` from now.
fn cpu_window(pids: &[(String, u32)], seconds: f64) -> (Window, Vec<StageUse>) {
    let read = |pid: u32| (procstat::read(pid), procstat::read_switches(pid));
    let before: Vec<_> = pids.iter().map(|(_, p)| read(*p)).collect();
    let start_ns = now_ns();
    sleep_s(seconds);
    let end_ns = now_ns();
    let used = pids
        .iter()
        .zip(before)
        .map(|((name, pid), (b, bs))| {
            let (a, a_s) = read(*pid);
            let ticks = match (b, a) {
                (Some(b), Some(a)) => a.since(&b).total(),
                _ => 0,
            };
            let switches = match (bs, a_s) {
                (Some(b), Some(a)) => a.saturating_sub(b),
                _ => 0,
            };
            StageUse {
                name: name.clone(),
                ticks,
                switches,
            }
        })
        .collect();
    (Window { start_ns, end_ns }, used)
}

/// What one process used over one window: CPU ticks and context switches.
#[derive(Debug, Clone)]
struct StageUse {
    name: String,
    ticks: u64,
    switches: u64,
}

/// CPU ticks and context switches summed per process name over several windows.
#[derive(Debug, Default)]
struct CpuSum {
    ticks: BTreeMap<String, u64>,
    switches: BTreeMap<String, u64>,
    order: Vec<String>,
    seconds: f64,
}

impl CpuSum {
    fn add(&mut self, w: Window, used: &[StageUse]) {
        self.seconds += w.len_ns() as f64 / 1e9;
        for u in used {
            if !self.ticks.contains_key(&u.name) {
                self.order.push(u.name.clone());
            }
            *self.ticks.entry(u.name.clone()).or_default() += u.ticks;
            *self.switches.entry(u.name.clone()).or_default() += u.switches;
        }
    }

    /// One row per process; `period_us`: the sample period of the windows, for the
    /// switches per sample.
    fn rows(&self, period_us: u32) -> Vec<StageCpu> {
        let hz = procstat::ticks_per_second();
        let ns = (self.seconds * 1e9) as u64;
        let samples = self.seconds * 1e6 / f64::from(period_us.max(1));
        self.order
            .iter()
            .map(|name| {
                let ticks = self.ticks[name];
                let switches = self.switches.get(name).copied().unwrap_or(0);
                StageCpu {
                    stage: name.clone(),
                    percent: procstat::percent_of_core(ticks, hz, ns),
                    ticks,
                    seconds: self.seconds,
                    switches_per_sample: if samples > 0.0 {
                        switches as f64 / samples
                    } else {
                        0.0
                    },
                }
            })
            .collect()
    }
}

/// One stage's strace window and counts, or why there are none.
type Traced = (String, Result<(Window, strace::SyscallCounts), String>);

/// One measured round of either chain.
struct RoundData {
    result: WindowResult,
    window: Window,
    cpu: Vec<StageUse>,
    /// The gate's commands held for stale input in the window (0 for the UDP chain).
    stale_holds: u64,
    /// Its misses set against the host's stalls.
    host: HostAttribution,
}

/// The runner.
pub struct Runner {
    options: Options,
    pipeline: PipelineOptions,
    rounds_dir: PathBuf,
    tag: u32,
    /// How long the gate's input is missing before it holds for stale input: its
    /// `hold_after_ms` and its 1 ms wake-up tick.
    hold_span_ns: u64,
}

impl Runner {
    /// A runner for `options` (the out folder is created).
    pub fn new(options: Options) -> Result<Runner, BenchError> {
        let rounds_dir = options.out.join("rounds");
        std::fs::create_dir_all(&rounds_dir).map_err(io(&rounds_dir))?;
        let config = options.config.canonicalize().map_err(io(&options.config))?;
        let bin_dir = options
            .bin_dir
            .canonicalize()
            .map_err(io(&options.bin_dir))?;
        let cell = dynreg_config::CellConfig::load(&config)
            .map_err(|e| BenchError::Step(e.to_string()))?;
        let hold_span_ns = ((cell.gate.hold_after_ms + 1.0) * 1e6) as u64;
        let plan = SetPlan::read(&bin_dir, &config, Output::Null.name())?;
        let tracking_plan = if options.tracking_seconds > 0.0 {
            Some(SetPlan::read(&bin_dir, &config, Output::Variable.name())?)
        } else {
            None
        };
        for binary in plan
            .binaries
            .iter()
            .chain(tracking_plan.iter().flat_map(|p| &p.binaries))
        {
            let p = bin_dir.join(binary);
            if !p.is_file() {
                return Err(BenchError::Missing(p));
            }
        }
        Ok(Runner {
            pipeline: PipelineOptions {
                bin_dir,
                config,
                profile: options.profile.clone(),
                plan,
                tracking_plan,
            },
            options,
            rounds_dir,
            tag: 0,
            hold_span_ns,
        })
    }

    fn next_dir(&mut self, what: &str) -> (PathBuf, String) {
        self.tag += 1;
        let name = format!("{:02}-{what}", self.tag);
        // Instance names: letters, digits, '-' and '_'; unique per round and per run.
        let instance = format!("bench{}r{}", std::process::id(), self.tag);
        (self.rounds_dir.join(name), instance)
    }

    fn pipeline_pids(set: &PipelineSet) -> Vec<(String, u32)> {
        let mut pids: Vec<(String, u32)> = set
            .plan()
            .measured
            .iter()
            .filter_map(|k| set.pid(*k).map(|p| (k.name().to_owned(), p)))
            .collect();
        pids.push(("supervisor".into(), set.supervisor_pid()));
        pids
    }

    fn pipeline_round(&mut self, period_us: u32, seconds: f64) -> Result<RoundData, BenchError> {
        let (dir, instance) = self.next_dir(&format!("pipeline-{period_us}us"));
        let set = PipelineSet::start(&self.pipeline, &dir, &instance, period_us)?;
        set.register_and_arm()?;
        sleep_s(self.options.warmup_seconds);
        let host = witness(seconds);
        let (window, cpu) = cpu_window(&Self::pipeline_pids(&set), seconds);
        let host = host.stop();
        set.stop()?;
        let run = recorded::read_run(&dir)?;
        Ok(RoundData {
            result: run.trace.window(window),
            window,
            cpu,
            stale_holds: run.stale_holds_in(window),
            host: self.attribute(&host, window, &run, period_us),
        })
    }

    /// The pipeline in variable mode against the simulated controller for `seconds`: the
    /// lag and the drill tip against the truth, under whatever load runs beside it.
    fn tracking_round(&mut self, seconds: f64) -> Result<TrackingRound, BenchError> {
        // The simulated controller listens on the configuration's address: a controller of
        // another set there would answer this set's output instead, and the figures would be
        // another set's.
        let config = dynreg_config::CellConfig::load(&self.pipeline.config)
            .map_err(|e| BenchError::Step(e.to_string()))?;
        let address = config.output.address.clone();
        if std::net::TcpListener::bind(&address).is_err() {
            return Err(BenchError::Step(format!(
                "the tracking round's simulated controller needs {address} (output.address), \
                 which is in use: stop the set or dynreg-sim-rc8 there, or pass --tracking-seconds 0"
            )));
        }
        let (dir, instance) = self.next_dir("tracking");
        let profile = self.options.tracking_profile.clone();
        let set = PipelineSet::start_with(
            &self.pipeline,
            Output::Variable,
            &profile,
            &dir,
            &instance,
            LATENCY_PERIOD_US,
        )?;
        set.register_and_arm()?;
        sleep_s(self.options.warmup_seconds);
        let host = witness(seconds);
        let start_ns = now_ns();
        sleep_s(seconds);
        let window = Window {
            start_ns,
            end_ns: now_ns(),
        };
        let host = host.stop();
        set.stop()?;
        let run = recorded::read_run(&dir)?;
        let r = run.trace.window(window);
        let host = self.attribute(&host, window, &run, LATENCY_PERIOD_US);
        Ok(TrackingRound {
            profile,
            seconds: window.len_ns() as f64 / 1e9,
            e2e_us: r.latencies.summary(),
            over_period: r
                .latencies
                .count_above_ns(u64::from(LATENCY_PERIOD_US) * 1000),
            expected: r.expected,
            lost: r.lost,
            held: r.held,
            superseded: r.superseded,
            stale_holds: run.stale_holds_in(window),
            truth: crate::tracking::truth_error(&dir, window)?,
            host: Some(host),
        })
    }

    fn baseline_round(&mut self, period_us: u32, seconds: f64) -> Result<RoundData, BenchError> {
        let (dir, _) = self.next_dir(&format!("baseline-{period_us}us"));
        let warmup = self.options.warmup_seconds;
        let chain = UdpChain::start(
            &self.options.udp_bin,
            &self.options.config,
            &dir,
            period_us,
            warmup + seconds + 0.5,
        )?;
        sleep_s(warmup);
        let pids: Vec<(String, u32)> = chain
            .pids()
            .into_iter()
            .map(|(n, p)| (n.to_owned(), p))
            .collect();
        let host = witness(seconds);
        let (window, cpu) = cpu_window(&pids, seconds);
        let host = host.stop();
        let trace = chain.finish(Duration::from_secs(20))?;
        let late = trace.late_spans(window, u64::from(period_us) * 1000);
        Ok(RoundData {
            result: trace.window(window),
            window,
            cpu,
            stale_holds: 0,
            host: attribute(&host, window, &late, &[], self.hold_span_ns),
        })
    }

    /// A pipeline round's misses against the witness.
    fn attribute(
        &self,
        host: &HostRecord,
        window: Window,
        run: &recorded::RecordedRun,
        period_us: u32,
    ) -> HostAttribution {
        let late = run.trace.late_spans(window, u64::from(period_us) * 1000);
        attribute(host, window, &late, &run.stale_hold_ns, self.hold_span_ns)
    }

    fn round(&mut self, side: Side, period_us: u32, seconds: f64) -> Result<RoundData, BenchError> {
        match side {
            Side::Baseline => self.baseline_round(period_us, seconds),
            Side::Pipeline => self.pipeline_round(period_us, seconds),
        }
    }

    /// Traces `pid` with `strace -c -f` for `seconds`; the window it watched and its counts.
    fn strace_window(
        &self,
        pid: u32,
        seconds: f64,
        file: &Path,
    ) -> Result<(Window, strace::SyscallCounts), String> {
        let mut child = Command::new(&self.options.strace)
            .args(["-c", "-f", "-p", &pid.to_string(), "-o"])
            .arg(file)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", self.options.strace.display()))?;
        let stderr = child.stderr.take();
        let (tx, rx) = mpsc::channel::<String>();
        // strace says "Process N attached" once it traces; until then the window has not
        // started. A reader thread, so that the wait has a deadline.
        let reader = std::thread::spawn(move || {
            let Some(stderr) = stderr else {
                return Vec::new();
            };
            let mut rest = Vec::new();
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if line.contains("attached") {
                    let _ = tx.send(line.clone());
                }
                rest.push(line);
            }
            rest
        });
        let attached = rx.recv_timeout(Duration::from_secs(10)).is_ok();
        if !attached {
            crate::procs::kill(&mut child);
            let said = reader.join().unwrap_or_default();
            return Err(format!("strace did not attach: {}", said.join(" | ")));
        }
        let start_ns = now_ns();
        sleep_s(seconds);
        let end_ns = now_ns();
        crate::procs::signal(child.id(), libc::SIGINT);
        let done = crate::procs::wait_for(&mut child, Duration::from_secs(10))
            .map_err(|e| e.to_string())?;
        if done.is_none() {
            crate::procs::kill(&mut child);
        }
        let _ = reader.join();
        let text = std::fs::read_to_string(file).map_err(|e| format!("{}: {e}", file.display()))?;
        let counts = strace::parse(&text).map_err(|e| e.to_string())?;
        Ok((Window { start_ns, end_ns }, counts))
    }

    fn trace_each(&self, pids: &[(String, u32)], dir: &Path) -> Vec<Traced> {
        pids.iter()
            .map(|(name, pid)| {
                say(&format!(
                    "  strace {name} (pid {pid}) for {} s",
                    self.options.strace_seconds
                ));
                let file = dir.join(format!("strace-{name}.txt"));
                (
                    name.clone(),
                    self.strace_window(*pid, self.options.strace_seconds, &file),
                )
            })
            .collect()
    }

    fn per_sample(traced: Vec<Traced>, trace: &Trace) -> Vec<StageSyscalls> {
        traced
            .into_iter()
            .map(|(stage, r)| match r {
                Ok((w, counts)) => StageSyscalls {
                    stage,
                    seconds: w.len_ns() as f64 / 1e9,
                    per_sample: counts.per_sample(trace.arrived_in(w)),
                    error: None,
                },
                Err(e) => StageSyscalls {
                    stage,
                    seconds: 0.0,
                    per_sample: None,
                    error: Some(e),
                },
            })
            .collect()
    }

    fn syscalls_baseline(&mut self) -> Result<Vec<StageSyscalls>, BenchError> {
        let (dir, _) = self.next_dir("baseline-strace");
        let o = &self.options;
        let seconds =
            o.warmup_seconds + baseline::STAGES.len() as f64 * (o.strace_seconds + 1.5) + 1.0;
        let chain = UdpChain::start(&o.udp_bin, &o.config, &dir, LATENCY_PERIOD_US, seconds)?;
        sleep_s(o.warmup_seconds);
        let pids: Vec<(String, u32)> = chain
            .pids()
            .into_iter()
            .map(|(n, p)| (n.to_owned(), p))
            .collect();
        let traced = self.trace_each(&pids, &dir);
        let trace = chain.finish(Duration::from_secs(30))?;
        Ok(Self::per_sample(traced, &trace))
    }

    fn syscalls_pipeline(&mut self) -> Result<Vec<StageSyscalls>, BenchError> {
        let (dir, instance) = self.next_dir("pipeline-strace");
        let set = PipelineSet::start(&self.pipeline, &dir, &instance, LATENCY_PERIOD_US)?;
        set.register_and_arm()?;
        sleep_s(self.options.warmup_seconds);
        let pids: Vec<(String, u32)> = Self::pipeline_pids(&set)
            .into_iter()
            .filter(|(n, _)| n != "supervisor")
            .collect();
        let traced = self.trace_each(&pids, &dir);
        set.stop()?;
        let run = recorded::read_run(&dir)?;
        Ok(Self::per_sample(traced, &run.trace))
    }

    fn restarts(&mut self) -> Result<Vec<Restart>, BenchError> {
        let (dir, instance) = self.next_dir("pipeline-restarts");
        let set = PipelineSet::start(&self.pipeline, &dir, &instance, LATENCY_PERIOD_US)?;
        let registration = set.register_and_arm()?;
        sleep_s(self.options.warmup_seconds);
        // The gate restarts disarmed: it goes after the stages whose "first sent" needs an
        // armed gate, and the recorder last (its restart starts a new segment).
        let order = set.plan().restart_order();
        let mut kills: Vec<(ProcessKind, u64)> = Vec::new();
        for kind in order {
            let Some(old) = set.pid(kind) else {
                say(&format!("  {}: no pid file, not killed", kind.name()));
                continue;
            };
            say(&format!("  kill -9 {} (pid {old})", kind.name()));
            let t_kill = now_ns();
            crate::procs::signal(old, libc::SIGKILL);
            kills.push((kind, t_kill));
            let back = crate::procs::wait_until(Duration::from_secs(15), || {
                set.pid(kind).is_some_and(|p| p != old)
            });
            if !back {
                say(&format!("  {} was not restarted within 15 s", kind.name()));
            }
            if kind == ProcessKind::Safety {
                // Re-armed so that the stages after it run tracking again.
                crate::procs::wait_until(Duration::from_secs(5), || set.arm(&registration));
            }
            sleep_s(2.0);
        }
        set.stop()?;
        let run = recorded::read_run(&dir)?;
        let events_path = dynreg_supervision::RunDir::new(&dir).events_log();
        let events = std::fs::read_to_string(&events_path).map_err(io(&events_path))?;
        let ms = |from: u64, to: u64| to.saturating_sub(from) as f64 / 1e6;
        Ok(kills
            .into_iter()
            .map(|(kind, t_kill)| {
                let name = kind.name();
                let backoff_ms = restart_backoffs_ms(&events, name).first().copied();
                let (first, first_sent, note) = if kind == ProcessKind::Recorder {
                    let first = run
                        .segment_first_joint_log_ns
                        .get(1)
                        .copied()
                        .flatten()
                        .map(|t| ms(t_kill, t));
                    (
                        first,
                        None,
                        Some("first joint sample in recording-001.mcap".to_owned()),
                    )
                } else {
                    let first = run
                        .trace
                        .first_through_after(t_kill, false)
                        .map(|a| ms(t_kill, a.t_end_ns));
                    let sent = run
                        .trace
                        .first_through_after(t_kill, true)
                        .map(|a| ms(t_kill, a.t_end_ns));
                    let note = (kind == ProcessKind::Safety).then(|| {
                        "restarts disarmed; first sent after the runner re-armed it".to_owned()
                    });
                    (first, sent, note)
                };
                Restart {
                    stage: name.to_owned(),
                    to_first_sample_ms: first,
                    to_first_sent_ms: first_sent,
                    backoff_ms,
                    net_ms: first.zip(backoff_ms).map(|(f, b)| f - b as f64),
                    note,
                }
            })
            .collect())
    }

    /// Runs everything and returns the report (also written to the out folder).
    pub fn run(mut self) -> Result<Report, BenchError> {
        let started_utc = utc_now();
        let o = self.options.clone();
        let mut rounds = Vec::new();
        let mut paired_ratios = Vec::new();
        let mut lat = [Latencies::new(), Latencies::new()];
        let mut cpu = [CpuSum::default(), CpuSum::default()];
        for k in 0..o.rounds {
            let mut pair = [None, None];
            for side in [Side::Baseline, Side::Pipeline] {
                say(&format!(
                    "latency round {}/{} {} ({} s)",
                    k + 1,
                    o.rounds,
                    side.name(),
                    o.round_seconds
                ));
                let r = self.round(side, LATENCY_PERIOD_US, o.round_seconds)?;
                let i = side as usize;
                lat[i].merge(&r.result.latencies);
                pair[i] = r.result.latencies.summary();
                cpu[i].add(r.window, &r.cpu);
                rounds.push(Round {
                    side,
                    index: rounds.len() + 1,
                    period_us: LATENCY_PERIOD_US,
                    periods: r.window.len_ns() / (u64::from(LATENCY_PERIOD_US) * 1000),
                    e2e_us: r.result.latencies.summary(),
                    expected: r.result.expected,
                    lost: r.result.lost,
                    held: r.result.held,
                    over_period: r
                        .result
                        .latencies
                        .count_above_ns(u64::from(LATENCY_PERIOD_US) * 1000),
                    stale_holds: r.stale_holds,
                    host: Some(r.host),
                });
            }
            if let [Some(b), Some(p)] = pair {
                paired_ratios.push(p.ratio_to(&b));
            }
        }
        let (baseline_syscalls, pipeline_syscalls) = if o.strace_seconds > 0.0 {
            say("system calls: baseline");
            let b = self.syscalls_baseline()?;
            say("system calls: pipeline");
            let p = self.syscalls_pipeline()?;
            (b, p)
        } else {
            (Vec::new(), Vec::new())
        };
        let mut sweep = Vec::new();
        for &period_us in &o.sweep_periods_us {
            for side in [Side::Baseline, Side::Pipeline] {
                say(&format!(
                    "sweep {} Hz {} ({} s)",
                    1_000_000 / period_us.max(1),
                    side.name(),
                    o.sweep_seconds
                ));
                let r = self.round(side, period_us, o.sweep_seconds)?;
                let mut c = CpuSum::default();
                c.add(r.window, &r.cpu);
                sweep.push(SweepPoint {
                    side,
                    rate_hz: 1e6 / f64::from(period_us.max(1)),
                    period_us,
                    periods: r.window.len_ns() / (u64::from(period_us.max(1)) * 1000),
                    expected: r.result.expected,
                    lost: r.result.lost,
                    e2e_us: r.result.latencies.summary(),
                    cpu: c.rows(period_us),
                });
            }
        }
        let restarts = if o.restarts {
            say("restart to first sample");
            self.restarts()?
        } else {
            Vec::new()
        };
        let tracking = if o.tracking_seconds > 0.0 {
            say(&format!(
                "tracking round: variable mode against dynreg-sim-rc8, {} ({} s)",
                o.tracking_profile, o.tracking_seconds
            ));
            Some(self.tracking_round(o.tracking_seconds)?)
        } else {
            None
        };
        let b = lat[0].summary();
        let p = lat[1].summary();
        let report = Report {
            label: o.label.clone(),
            bin_dir: self.pipeline.bin_dir.display().to_string(),
            started_utc,
            cores: std::thread::available_parallelism().map_or(0, |n| n.get()),
            round_seconds: o.round_seconds,
            rounds_per_side: o.rounds,
            rounds,
            baseline_e2e_us: b,
            pipeline_e2e_us: p,
            ratio: p.zip(b).map(|(p, b)| p.ratio_to(&b)),
            paired_ratios,
            baseline_cpu: cpu[0].rows(LATENCY_PERIOD_US),
            pipeline_cpu: cpu[1].rows(LATENCY_PERIOD_US),
            baseline_syscalls,
            pipeline_syscalls,
            sweep,
            restarts,
            tracking,
        };
        let json = o.out.join("bench.json");
        std::fs::write(&json, serde_json::to_string_pretty(&report)?).map_err(io(&json))?;
        let text = o.out.join("bench.txt");
        std::fs::write(&text, report.to_text()).map_err(io(&text))?;
        crate::plot::draw(&report, &o.out.join("bench.png"))?;
        Ok(report)
    }
}

/// `YYYY-MM-DD HH:MM:SS` UTC now.
fn utc_now() -> String {
    dynreg_bb::Utc::now().readable()
}
