//! The `microscribe` source: a MicroScribe over serial HCI (or the emulator on a pty).
//!
//! A reader thread owns the port: it connects (baud detection, the arm's parameters),
//! streams at the configured period, and when the link dies (the port vanishes, a read fails,
//! or the arm falls silent for `reconnect_after`) it drops the port and reconnects with
//! exponential backoff, without the process restarting. [`MicroscribeSource::next_sample`]
//! never waits longer than `stale_after`:
//! - a fresh packet becomes a sample stamped at packet completion (`t_sample_ns`), flagged
//!   [`SampleQuality::RESYNCED`] when bytes were thrown away before it,
//!   [`SampleQuality::OUT_OF_RANGE`] when a joint stepped implausibly far since the previous
//!   packet (a corrupted packet the protocol cannot detect), and
//!   [`SampleQuality::RECONNECTED`] on the first sample after a reconnect;
//! - silence gives the last good sample again, unchanged (its `t_sample_ns` too, so its age
//!   shows) but flagged [`SampleQuality::DEVICE_STALE`].
//!
//! The arm's own parameters (strings, DH table with BETA, counts per revolution) are read at
//! each connect and exposed ([`MicroscribeSource::arm_info`], [`arm_dh_rows`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use dynreg_bb::Backoff;
use dynreg_hci::{ArmInfo, ArmSample, HciError, Microscribe, Timeouts, protocol};
use dynreg_kinematics::DhRow;
use dynreg_messages::model::model_from_chain;
use dynreg_messages::{
    DigitizerModel, JointSample, MAX_JOINTS, ModelOrigin, SampleQuality, Source,
};

use crate::{SampleSource, SourceError};

/// A step larger than this many counts between two packets (a quarter of the 14-bit
/// register: a quarter turn of a 16384-count joint within one period) cannot be the arm
/// moving; the sample is flagged [`SampleQuality::OUT_OF_RANGE`].
pub const IMPLAUSIBLE_STEP_COUNTS: i64 = 4096;

/// Samples the reader thread may hand on ahead of the process: about 2 s of the arm's
/// ~1.1 ms stream. A bounded channel keeps its slots from the start, where an unbounded one
/// allocates a block every 31 samples; a process behind by more than this holds the reader
/// (the arm's bytes then wait in the serial driver, and what overflows it is resynchronised
/// and flagged), long after the gate has held for stale input.
const EVENTS_BUFFERED: usize = 2048;

/// How the source finds and reads the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct MicroscribeOptions {
    /// The serial device (or the emulator's pty / `--link` path).
    pub port: String,
    /// Rates to try, in order (the arm detects whichever the host uses).
    pub bauds: Vec<u32>,
    /// Streaming period asked of the arm (rounded to whole ~1.111 ms ticks).
    pub period: Duration,
    /// Protocol timeouts.
    pub timeouts: Timeouts,
    /// With no fresh packet for this long, `next_sample` repeats the last one as stale.
    pub stale_after: Duration,
    /// With no packet for this long, the link is declared dead and reopened.
    pub reconnect_after: Duration,
    /// First wait before a reconnect attempt; doubled after each failure...
    pub backoff_initial: Duration,
    /// ... up to this.
    pub backoff_max: Duration,
    /// Joints reported per sample (the digitizer table's rows; at most 6 are read from the
    /// arm, the rest are `fixed_rad`).
    pub n_joints: usize,
    /// The value reported for a joint the arm has no encoder for (its fixed pose), radians.
    pub fixed_rad: [f64; MAX_JOINTS],
    /// `Some(configured table)`: samples are to be read with the arm's own table (α, a, d
    /// and BETA read at connect, with this table's signs, offsets and limits), published as
    /// the session's model ([`SampleSource::digitizer_model`]). `None`: the configured
    /// table is pinned and the source has no model of its own.
    pub dh_template: Option<Vec<DhRow>>,
}

impl MicroscribeOptions {
    /// Defaults for `port`: every standard rate (fastest first), 2 ms, stale after 10 ms,
    /// reconnect after 250 ms of silence, backoff 100 ms doubling to 2 s, six joints.
    pub fn new(port: impl Into<String>) -> Self {
        let mut bauds = protocol::STANDARD_BAUDS.to_vec();
        bauds.reverse();
        MicroscribeOptions {
            port: port.into(),
            bauds,
            period: Duration::from_millis(2),
            timeouts: Timeouts::default(),
            stale_after: Duration::from_millis(10),
            reconnect_after: Duration::from_millis(250),
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(2),
            n_joints: 6,
            fixed_rad: [0.0; MAX_JOINTS],
            dh_template: None,
        }
    }

    /// The rates with `preferred` first (the arm answers any of them).
    pub fn prefer_baud(&mut self, preferred: u32) {
        self.bauds.retain(|&b| b != preferred);
        self.bauds.insert(0, preferred);
    }
}

/// What the reader thread tells the source.
enum Event {
    Sample(ArmSample, bool),
    Connected(Box<ArmInfo>),
    LinkDown(String),
}

/// Link counters, for the heartbeat and the log.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Fresh samples delivered.
    pub samples: u64,
    /// Stale repeats delivered.
    pub stale: u64,
    /// Samples flagged resynced.
    pub resynced: u64,
    /// Samples flagged out of range.
    pub implausible: u64,
    /// Successful reconnects (not counting the first connect).
    pub reconnects: u64,
    /// Times the link was declared down.
    pub link_losses: u64,
}

/// The MicroScribe acquisition source.
pub struct MicroscribeSource {
    options: MicroscribeOptions,
    events: Receiver<Event>,
    stop: Arc<AtomicBool>,
    reader: Option<JoinHandle<()>>,
    info: ArmInfo,
    /// The session's model for the connected arm (`None`: the configured table is pinned).
    model: Option<DigitizerModel>,
    effective_period: Duration,
    first: Option<ArmSample>,
    last: Option<JointSample>,
    link_up: bool,
    last_error: Option<String>,
    stats: LinkStats,
}

impl std::fmt::Debug for MicroscribeSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MicroscribeSource")
            .field("port", &self.options.port)
            .field("link_up", &self.link_up)
            .field("stats", &self.stats)
            .finish()
    }
}

fn connect(options: &MicroscribeOptions) -> Result<(Microscribe, Duration), HciError> {
    let mut arm = Microscribe::connect(&options.port, &options.bauds, &options.timeouts)?;
    let period = arm.start_streaming(options.period)?;
    Ok((arm, period))
}

impl MicroscribeSource {
    /// Connects now (an error names the port and what failed), starts streaming, waits for
    /// the first packet, then hands the port to the reader thread.
    pub fn open(options: MicroscribeOptions) -> Result<Self, SourceError> {
        if options.n_joints == 0 || options.n_joints > MAX_JOINTS {
            return Err(SourceError::Setup(format!(
                "microscribe: {} joints requested, expected 1 to {MAX_JOINTS}",
                options.n_joints
            )));
        }
        let setup =
            |e: HciError| SourceError::Setup(format!("microscribe on {}: {e}", options.port));
        let (mut arm, effective_period) = connect(&options).map_err(setup)?;
        let first = arm.next_sample(options.timeouts.reply).map_err(setup)?;
        let info = arm.info().clone();
        let model = arm_model(&info, options.dh_template.as_deref()).map_err(|e| {
            SourceError::Setup(format!(
                "microscribe on {}: the arm's DH table is unusable: {e}",
                options.port
            ))
        })?;
        let (tx, events) = mpsc::sync_channel(EVENTS_BUFFERED);
        let stop = Arc::new(AtomicBool::new(false));
        let reader = {
            let options = options.clone();
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("microscribe-reader".into())
                .spawn(move || reader(arm, options, tx, stop))
                .map_err(|e| SourceError::Setup(format!("microscribe: no reader thread: {e}")))?
        };
        Ok(MicroscribeSource {
            options,
            events,
            stop,
            reader: Some(reader),
            info,
            model,
            effective_period,
            first: Some(first),
            last: None,
            link_up: true,
            last_error: None,
            stats: LinkStats::default(),
        })
    }

    /// What the arm said about itself at the latest connect.
    pub fn arm_info(&self) -> &ArmInfo {
        &self.info
    }

    /// The streaming period the arm was asked for (whole ~1.111 ms ticks).
    pub fn effective_period(&self) -> Duration {
        self.effective_period
    }

    /// True while the reader holds a working link.
    pub fn link_up(&self) -> bool {
        self.link_up
    }

    /// Why the link last went down (or a reconnect attempt failed).
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// Counters.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// The next sample: fresh, or after `stale_after` of silence the last one flagged
    /// [`SampleQuality::DEVICE_STALE`] (`None` only before any sample arrived).
    pub fn poll(&mut self) -> Result<Option<JointSample>, SourceError> {
        if let Some(first) = self.first.take() {
            let sample = self.joint_sample_from(&first, false);
            self.last = Some(sample);
            self.stats.samples += 1;
            return Ok(Some(sample));
        }
        let deadline = Instant::now() + self.options.stale_after;
        loop {
            let wait = deadline.saturating_duration_since(Instant::now());
            match self.events.recv_timeout(wait) {
                Ok(Event::Sample(s, reconnected)) => {
                    let sample = self.joint_sample_from(&s, reconnected);
                    self.last = Some(sample);
                    self.stats.samples += 1;
                    return Ok(Some(sample));
                }
                Ok(Event::Connected(info)) => {
                    match arm_model(&info, self.options.dh_template.as_deref()) {
                        Ok(model) => self.model = model,
                        Err(e) => {
                            // Another arm on the cable, with a table that makes no chain:
                            // nothing it reports can be trusted.
                            return Err(SourceError::Failed(format!(
                                "microscribe on {}: the reconnected arm's DH table is unusable: {e}",
                                self.options.port
                            )));
                        }
                    }
                    self.info = *info;
                    self.link_up = true;
                    self.stats.reconnects += 1;
                }
                Ok(Event::LinkDown(why)) => {
                    if self.link_up {
                        self.stats.link_losses += 1;
                    }
                    self.link_up = false;
                    self.last_error = Some(why);
                }
                Err(RecvTimeoutError::Timeout) => {
                    let Some(mut stale) = self.last else {
                        return Ok(None);
                    };
                    stale.quality |= SampleQuality::DEVICE_STALE.bits();
                    self.stats.stale += 1;
                    return Ok(Some(stale));
                }
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(SourceError::Failed(format!(
                        "microscribe on {}: the reader thread ended",
                        self.options.port
                    )));
                }
            }
        }
    }

    fn joint_sample_from(&mut self, s: &ArmSample, reconnected: bool) -> JointSample {
        let mut out = JointSample::default();
        let n = self.options.n_joints.min(MAX_JOINTS);
        out.n_joints = n as u32;
        out.buttons = u32::from(s.buttons);
        let cpr = self.info.counts_per_rev();
        for i in 0..n {
            let fitted = i < s.n_angles && cpr.get(i).is_some_and(|&c| c != 0);
            if fitted {
                out.q_rad[i] = s.angles_rad[i];
                out.counts[i] = s.counts[i];
            } else {
                out.q_rad[i] = self.options.fixed_rad[i];
                out.counts[i] = if i < s.n_angles { s.counts[i] } else { 0 };
            }
        }
        let mut quality = SampleQuality::empty();
        if s.resynced {
            quality.insert(SampleQuality::RESYNCED);
            self.stats.resynced += 1;
        }
        if s.max_step_counts > IMPLAUSIBLE_STEP_COUNTS {
            quality.insert(SampleQuality::OUT_OF_RANGE);
            self.stats.implausible += 1;
        }
        if reconnected {
            quality.insert(SampleQuality::RECONNECTED);
        }
        out.quality = quality.bits();
        out.device_time_ns = s.device_time_ns.unwrap_or(0);
        out.header.timeline.t_sample_ns = s.t_complete_ns;
        out
    }
}

impl SampleSource for MicroscribeSource {
    fn kind(&self) -> Source {
        Source::Microscribe
    }

    fn digitizer_model(&self) -> Option<&DigitizerModel> {
        self.model.as_ref()
    }

    fn period_ns(&self) -> Option<u64> {
        // The arm streams in whole ~1.111 ms ticks: the period it was asked for, rounded.
        Some(u64::try_from(self.effective_period().as_nanos()).unwrap_or(u64::MAX))
    }

    fn next_sample(&mut self) -> Result<Option<JointSample>, SourceError> {
        // `open` delivered a first sample, so there is always one to repeat: `poll` gives
        // `None` only before that, which cannot happen here.
        loop {
            if let Some(s) = self.poll()? {
                return Ok(Some(s));
            }
        }
    }
}

impl Drop for MicroscribeSource {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(r) = self.reader.take() {
            // A reader blocked on a full channel sees `stop` once a slot frees: empty it
            // until the thread ends.
            while !r.is_finished() {
                while self.events.try_recv().is_ok() {}
                std::thread::sleep(Duration::from_millis(1));
            }
            let _ = r.join();
        }
    }
}

/// The reader thread: stream, and on any link failure reconnect with backoff.
fn reader(
    arm: Microscribe,
    options: MicroscribeOptions,
    tx: SyncSender<Event>,
    stop: Arc<AtomicBool>,
) {
    let mut arm = Some(arm);
    let mut reconnected = false;
    let mut last_fresh = Instant::now();
    let mut backoff = Backoff::new(options.backoff_initial, options.backoff_max);
    let mut next_attempt = Instant::now();
    let mut bauds = options.bauds.clone();
    // never block longer than this, so `stop` is seen
    let slice = Duration::from_millis(50).min(options.reconnect_after);
    while !stop.load(Ordering::Relaxed) {
        match arm.as_mut() {
            Some(a) => match a.next_sample(slice) {
                Ok(s) => {
                    last_fresh = Instant::now();
                    if tx.send(Event::Sample(s, reconnected)).is_err() {
                        break;
                    }
                    reconnected = false;
                }
                Err(HciError::Timeout { .. }) if last_fresh.elapsed() < options.reconnect_after => {
                }
                Err(e) => {
                    let why = match e {
                        HciError::Timeout { .. } => {
                            format!("arm silent for {:?}", options.reconnect_after)
                        }
                        other => other.to_string(),
                    };
                    // the port is dropped without END: the link is not to be trusted
                    arm = None;
                    backoff.reset();
                    next_attempt = Instant::now() + backoff.current();
                    if tx.send(Event::LinkDown(why)).is_err() {
                        break;
                    }
                }
            },
            None => {
                let now = Instant::now();
                if now < next_attempt {
                    std::thread::sleep((next_attempt - now).min(Duration::from_millis(20)));
                    continue;
                }
                let attempt = MicroscribeOptions {
                    bauds: bauds.clone(),
                    ..options.clone()
                };
                match connect(&attempt) {
                    Ok((a, _)) => {
                        let info = a.info().clone();
                        // the rate that worked goes first next time
                        bauds.retain(|&b| b != info.baud);
                        bauds.insert(0, info.baud);
                        arm = Some(a);
                        reconnected = true;
                        last_fresh = Instant::now();
                        backoff.reset();
                        if tx.send(Event::Connected(Box::new(info))).is_err() {
                            break;
                        }
                    }
                    Err(e) => {
                        next_attempt = Instant::now() + backoff.next_delay();
                        if tx.send(Event::LinkDown(e.to_string())).is_err() {
                            break;
                        }
                    }
                }
            }
        }
    }
    if let Some(a) = arm {
        let _ = a.end();
    }
}

/// The session's model for an arm: its own table over `template` (see
/// [`MicroscribeOptions::dh_template`]), or `None` when the configured table is pinned.
pub fn arm_model(
    info: &ArmInfo,
    template: Option<&[DhRow]>,
) -> Result<Option<DigitizerModel>, dynreg_kinematics::ChainError> {
    let Some(template) = template else {
        return Ok(None);
    };
    let chain = dynreg_kinematics::Chain::new(arm_dh_rows(info, template))?;
    let device = format!(
        "{} {} {}",
        info.product_name.trim(),
        info.model_name.trim(),
        info.serial_number.trim()
    );
    Ok(Some(model_from_chain(
        &chain,
        &info.counts_per_rev(),
        ModelOrigin::Arm,
        device.trim(),
    )))
}

/// The arm's own DH table as kinematics rows: α, a, d and BETA from the arm (0xC0/0xD3),
/// sign, θ offset and limits from `template` (the configured digitizer table, row for row).
/// Rows beyond the arm's six are the template's. BETA comes only from the arm: a template
/// BETA on a row where the arm reports none is dropped (the arm is the calibration).
pub fn arm_dh_rows(info: &ArmInfo, template: &[DhRow]) -> Vec<DhRow> {
    let arm = info.dh_rows();
    template
        .iter()
        .enumerate()
        .map(|(i, t)| match arm.get(i) {
            Some(r) => DhRow {
                alpha_rad: r.alpha_rad,
                a_mm: r.a_mm,
                d_mm: r.d_mm,
                beta_rad: r.beta_rad,
                ..*t
            },
            None => *t,
        })
        .collect()
}

impl MicroscribeOptions {
    /// The options `[acquisition.microscribe]` and `[digitizer]` give: port, preferred rate,
    /// period (its own, else `acquisition.period_us`), stale and reconnect timing, one joint
    /// per digitizer row, and each joint without an encoder fixed at its `home_deg`.
    pub fn from_config(cell: &dynreg_config::CellConfig) -> MicroscribeOptions {
        let m = &cell.acquisition.microscribe;
        let ms = |v: u32| Duration::from_millis(u64::from(v));
        let mut o = MicroscribeOptions::new(m.port.to_string_lossy());
        o.prefer_baud(m.baud);
        o.period =
            Duration::from_micros(u64::from(m.period_us.unwrap_or(cell.acquisition.period_us)));
        o.stale_after = ms(m.stale_after_ms);
        o.reconnect_after = ms(m.reconnect_after_ms);
        o.backoff_initial = ms(m.reconnect_backoff_ms);
        o.backoff_max = ms(m.reconnect_backoff_max_ms);
        let cpr = cell.counts_per_rev();
        let home = cell.digitizer_home_rad();
        o.n_joints = cpr.len().clamp(1, MAX_JOINTS);
        o.dh_template = m
            .use_arm_parameters
            .then(|| cell.digitizer_chain().rows().to_vec());
        for (i, fixed) in o.fixed_rad.iter_mut().enumerate().take(o.n_joints) {
            if cpr.get(i) == Some(&0) {
                *fixed = home.get(i).copied().unwrap_or(0.0);
            }
        }
        o
    }
}
