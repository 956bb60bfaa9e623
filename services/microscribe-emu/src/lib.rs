//! A MicroScribe that speaks HCI: the [`Emulator`] state machine (bytes in, bytes out, with a
//! clock), and [`pty`], which puts it on a pseudo-terminal so the real driver can open it like
//! a serial port.
//!
//! The emulator answers every command of the HCI reference table from an [`ArmSpec`] (strings,
//! DH table in the wire's units, encoder resolutions) and a [`JointMotion`] (the joint angles at
//! any time), and can be told to misbehave ([`Faults`]): garbage between packets, dropped
//! bytes, stalls. Unplugging is the pty layer's job (a real cable pull is the device
//! vanishing).
#![deny(missing_docs)]

use std::f64::consts::TAU;
use std::time::Duration;

use dynreg_hci::protocol::{
    self, BEGIN, COMMENT_WITH_BETA, DataRequest, IMMC, MaxFieldValues, PRODUCT_ID,
    PhysicalParameters, REGISTER_MODULUS, RESPOND_TO_MOTION_ARGS_LEN, RespondToMotion,
    TIMESTAMP_TICK_NS, cmd,
};
use dynreg_hci::{DataPacket, HciError};

pub mod options;
pub mod process;
pub mod profile_motion;
pub mod pty;

/// Angles an arm can report (0..5 joints, 6 = rotary table).
pub const N_ANGLES: usize = 7;

/// What the emulated arm says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmSpec {
    /// 0xC8.
    pub product_name: String,
    /// 0xC9 (and the answer to BEGIN); a real arm says `MSCR`.
    pub product_id: String,
    /// 0xCA.
    pub model_name: String,
    /// 0xCB.
    pub serial_number: String,
    /// 0xCC: `Standard` or `Standard+Beta` (then 0xD3 answers with `beta_raw`).
    pub comment: String,
    /// 0xCD.
    pub parameter_format: String,
    /// 0xCE.
    pub firmware_version: String,
    /// 0xC0, wire units.
    pub physical: PhysicalParameters,
    /// 0xD3 BETA, wire units (used only when the comment is `Standard+Beta`).
    pub beta_raw: i16,
    /// Counts per revolution of angles 0..5 (0 = not fitted: the register reads 0).
    pub counts_per_rev: [u32; 6],
}

impl ArmSpec {
    /// An arm with the given DH table (`(alpha_rad, a_mm, d_mm)` per row), optional elbow BETA
    /// and resolutions, with MicroScribe-3DX strings; the table is rounded to the wire's
    /// resolution exactly as a real arm's EEPROM holds it.
    pub fn from_table(
        rows: &[(f64, f64, f64); 6],
        beta_rad: Option<f64>,
        counts_per_rev: [u32; 6],
    ) -> Result<Self, HciError> {
        MaxFieldValues::angle_max_for(&counts_per_rev)?;
        let physical = PhysicalParameters::from_si(rows)?;
        let beta_raw = match beta_rad {
            Some(b) => protocol::angle_to_raw("BETA", b)?,
            None => 0,
        };
        Ok(ArmSpec {
            product_name: "MicroScribe3D".into(),
            product_id: String::from_utf8_lossy(PRODUCT_ID).into_owned(),
            model_name: "DX".into(),
            serial_number: "EMU-0001".into(),
            comment: if beta_rad.is_some() {
                COMMENT_WITH_BETA.into()
            } else {
                "Standard".into()
            },
            parameter_format: "Format DH0.5".into(),
            firmware_version: "dynreg-emu 1".into(),
            physical,
            beta_raw,
            counts_per_rev,
        })
    }

    /// The decoded MicroScribe-3DX of the HCI reference (S/N 40937): a nominal arm.
    pub fn microscribe_3dx() -> Self {
        let deg = |d: f64| d.to_radians();
        let rows = [
            (deg(0.0), 0.0, 210.82),
            (deg(89.94), 24.38, -22.30),
            (deg(-0.04), 260.50, -0.08),
            (deg(89.85), 13.54, 234.80),
            (deg(-89.99), -10.19, 8.13),
            (deg(-89.93), 10.13, -133.96),
        ];
        let mut spec = Self::from_table(
            &rows,
            Some(deg(0.0165)),
            [16384, 16384, 8192, 4096, 4096, 0],
        )
        .unwrap_or_else(|_| unreachable_nominal());
        spec.serial_number = "40937".into();
        spec
    }

    fn max_fields(&self) -> MaxFieldValues {
        MaxFieldValues {
            buttons_mask: 0x03,
            timer_max: (REGISTER_MODULUS - 1) as u16,
            analog_full_scale: [0; 8],
            extra_ad_bits: 0,
            angle_max: MaxFieldValues::angle_max_for(&self.counts_per_rev).unwrap_or([0; 6]),
        }
    }

    fn has_beta(&self) -> bool {
        self.comment.trim() == COMMENT_WITH_BETA
    }
}

// The nominal table is a constant within every range; a failure here is a coding error caught
// by the crate's tests, and an empty spec is the least harmful thing to hand back.
fn unreachable_nominal() -> ArmSpec {
    ArmSpec {
        product_name: String::new(),
        product_id: String::new(),
        model_name: String::new(),
        serial_number: String::new(),
        comment: String::new(),
        parameter_format: String::new(),
        firmware_version: String::new(),
        physical: PhysicalParameters::default(),
        beta_raw: 0,
        counts_per_rev: [0; 6],
    }
}

/// Where the emulated joints are at a given time.
pub trait JointMotion: Send {
    /// The device joint angles (radians, the encoder's own zero and sense) of angles 0..6 at
    /// `t_s` seconds since the emulator started.
    fn joints_at(&mut self, t_s: f64) -> [f64; N_ANGLES];
    /// The button bits at `t_s` (bit 0 = right pedal, bit 1 = left pedal).
    fn buttons_at(&mut self, _t_s: f64) -> u8 {
        0
    }
}

/// An arm that does not move.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StillPose(pub [f64; N_ANGLES]);

impl JointMotion for StillPose {
    fn joints_at(&mut self, _t_s: f64) -> [f64; N_ANGLES] {
        self.0
    }
}

impl<F: FnMut(f64) -> [f64; N_ANGLES] + Send> JointMotion for F {
    fn joints_at(&mut self, t_s: f64) -> [f64; N_ANGLES] {
        self(t_s)
    }
}

/// Ways the emulated arm can misbehave; they apply to data packets only (configuration
/// replies stay clean, as they have no re-synchronisation either way).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Faults {
    /// Before every N-th data packet, insert 1..=3 random bytes.
    pub garbage_every: Option<u32>,
    /// Drop every N-th byte of data packets.
    pub drop_every: Option<u32>,
    /// From `.0` (since start), for `.1`: answer nothing and ignore all input.
    pub stall: Option<(Duration, Duration)>,
}

/// Where the link of the emulated arm is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Waiting for `IMMC` at any rate.
    BaudDetect,
    /// `IMMC` echoed, waiting for `BEGIN`.
    AwaitBegin,
    /// In session: answering commands.
    Session,
}

#[derive(Debug, Clone)]
struct Stream {
    motion: RespondToMotion,
    next_due: Duration,
    last_counts: Option<[i64; 6]>,
    last_buttons: u8,
}

/// What the emulator did, for tests and the binary's log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EmuStats {
    /// Data packets sent.
    pub packets: u64,
    /// Garbage bytes inserted.
    pub garbage_bytes: u64,
    /// Bytes dropped on purpose.
    pub dropped_bytes: u64,
    /// Sessions opened (BEGIN answered).
    pub sessions: u64,
    /// Configuration commands answered.
    pub commands: u64,
}

/// The emulated arm: feed it the host's bytes with the current time, collect its answers.
pub struct Emulator {
    spec: ArmSpec,
    motion: Box<dyn JointMotion>,
    faults: Faults,
    mode: Mode,
    window: Vec<u8>,
    pending: Vec<u8>,
    stream: Option<Stream>,
    home_offset: [i64; N_ANGLES],
    rng: u64,
    data_bytes: u64,
    /// Garbage bytes asked for by [`Emulator::garbage_burst`], sent before the next packet.
    burst: usize,
    stats: EmuStats,
}

impl std::fmt::Debug for Emulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Emulator")
            .field("mode", &self.mode)
            .field("streaming", &self.stream.is_some())
            .field("stats", &self.stats)
            .finish()
    }
}

impl Emulator {
    /// An arm described by `spec`, moved by `motion`, misbehaving as `faults` say.
    pub fn new(spec: ArmSpec, motion: Box<dyn JointMotion>, faults: Faults) -> Self {
        Emulator {
            spec,
            motion,
            faults,
            mode: Mode::BaudDetect,
            window: Vec::new(),
            pending: Vec::new(),
            stream: None,
            home_offset: [0; N_ANGLES],
            rng: 0x9E37_79B9_7F4A_7C15,
            data_bytes: 0,
            burst: 0,
            stats: EmuStats::default(),
        }
    }

    /// The arm's description.
    pub fn spec(&self) -> &ArmSpec {
        &self.spec
    }

    /// Where the link is.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// True while Respond-to-Motion streaming is on.
    pub fn is_streaming(&self) -> bool {
        self.stream.is_some()
    }

    /// Sends `bytes` random bytes before the next data packet (a burst of line noise at
    /// run time, on top of [`Faults::garbage_every`]); counted in `garbage_bytes`.
    pub fn garbage_burst(&mut self, bytes: usize) {
        self.burst += bytes;
    }

    /// What happened so far.
    pub fn stats(&self) -> EmuStats {
        self.stats
    }

    /// True inside the configured stall window.
    pub fn is_stalled(&self, now: Duration) -> bool {
        matches!(self.faults.stall, Some((from, len)) if now >= from && now < from + len)
    }

    /// When the next streamed packet is due (None when not streaming).
    pub fn next_due(&self) -> Option<Duration> {
        self.stream.as_ref().map(|s| s.next_due)
    }

    /// The arm's time base: the 14-bit timestamp register's value at `now`, and the instant it
    /// latched (encoders are latched with it).
    pub fn latch(now: Duration) -> (u16, Duration) {
        let ticks = now.as_nanos() as u64 / TIMESTAMP_TICK_NS;
        (
            (ticks % u64::from(REGISTER_MODULUS)) as u16,
            Duration::from_nanos(ticks * TIMESTAMP_TICK_NS),
        )
    }

    /// The encoder registers (not yet wrapped to 14 bits) at time `t`.
    pub fn counts_at(&mut self, t: Duration) -> [i64; N_ANGLES] {
        let q = self.motion.joints_at(t.as_secs_f64());
        let mut counts = [0i64; N_ANGLES];
        for i in 0..N_ANGLES {
            let cpr = self.spec.counts_per_rev.get(i).copied().unwrap_or(0);
            if cpr != 0 && q[i].is_finite() {
                counts[i] = (q[i] * f64::from(cpr) / TAU).round() as i64 + self.home_offset[i];
            }
        }
        counts
    }

    /// Takes the host's bytes received at `now`; appends the answers to `out`.
    pub fn receive(&mut self, bytes: &[u8], now: Duration, out: &mut Vec<u8>) {
        if self.is_stalled(now) {
            return;
        }
        for &b in bytes {
            self.receive_byte(b, now, out);
        }
    }

    /// Appends the streamed packets due by `now` to `out`.
    pub fn poll(&mut self, now: Duration, out: &mut Vec<u8>) {
        let stalled = self.is_stalled(now);
        let Some(mut stream) = self.stream.take() else {
            return;
        };
        let delay = stream
            .motion
            .min_delay()
            .max(Duration::from_nanos(TIMESTAMP_TICK_NS));
        // After a long absence of the caller (a suspended process), no burst of old packets:
        // a real arm does not queue them either.
        if now > stream.next_due + Duration::from_secs(1) {
            stream.next_due = now;
        }
        while stream.next_due <= now {
            let due = stream.next_due;
            stream.next_due += delay;
            if stalled {
                continue;
            }
            let (ts, latched) = Self::latch(due);
            let counts = self.counts_at(latched);
            let buttons = self.motion.buttons_at(latched.as_secs_f64()) & 0x7F;
            let m = &stream.motion;
            let moved = match stream.last_counts {
                None => true,
                Some(last) => {
                    m.is_fixed_rate()
                        || (0..6).any(|i| {
                            let t = i64::from(m.encoder_thresholds[i]);
                            t > 0 && (counts[i] - last[i]).abs() >= t
                        })
                        || (buttons ^ stream.last_buttons) & m.button_mask != 0
                }
            };
            if moved {
                let mut first6 = [0i64; 6];
                first6.copy_from_slice(&counts[..6]);
                stream.last_counts = Some(first6);
                stream.last_buttons = buttons;
                self.send_packet(m.request, ts, &counts, buttons, out);
            }
        }
        self.stream = Some(stream);
    }

    fn receive_byte(&mut self, b: u8, now: Duration, out: &mut Vec<u8>) {
        match self.mode {
            Mode::BaudDetect | Mode::AwaitBegin => {
                self.window.push(b);
                if self.window.len() > 8 {
                    self.window.remove(0);
                }
                if self.window.ends_with(IMMC) {
                    out.extend_from_slice(IMMC);
                    self.window.clear();
                    self.mode = Mode::AwaitBegin;
                } else if self.mode == Mode::AwaitBegin && self.window.ends_with(BEGIN) {
                    out.extend_from_slice(self.spec.product_id.as_bytes());
                    out.push(0);
                    self.window.clear();
                    self.pending.clear();
                    self.mode = Mode::Session;
                    self.stats.sessions += 1;
                }
            }
            Mode::Session => {
                self.pending.push(b);
                let first = self.pending[0] | 0x80;
                let needed = match first {
                    cmd::SET_BAUD_RATE | cmd::INSERT_MARKER => 2,
                    cmd::RESPOND_TO_MOTION => 1 + RESPOND_TO_MOTION_ARGS_LEN,
                    _ => 1,
                };
                if self.pending.len() >= needed {
                    let command = std::mem::take(&mut self.pending);
                    self.execute(&command, now, out);
                }
            }
        }
    }

    fn execute(&mut self, command: &[u8], now: Duration, out: &mut Vec<u8>) {
        let c = command[0] | 0x80;
        // Any command ends Respond-to-Motion streaming.
        self.stream = None;
        if let Some(request) = DataRequest::from_byte(c) {
            let (ts, latched) = Self::latch(now);
            let counts = self.counts_at(latched);
            let buttons = self.motion.buttons_at(latched.as_secs_f64()) & 0x7F;
            self.send_packet(request, ts, &counts, buttons, out);
            return;
        }
        let string = |s: &str, out: &mut Vec<u8>| {
            out.push(c);
            out.extend(s.bytes().filter(|&b| b != 0));
            out.push(0);
        };
        match c {
            cmd::GET_PHYSICAL_PARAMETERS => {
                out.push(c);
                out.extend_from_slice(&self.spec.physical.to_reply());
            }
            cmd::GET_HOME_REFERENCE_OFFSETS => {
                // unused on the MicroScribe-3D: an empty block
                out.extend_from_slice(&[c, 0]);
            }
            cmd::HOME => {
                out.push(c);
                let (_, latched) = Self::latch(now);
                let q = self.motion.joints_at(latched.as_secs_f64());
                for (i, &q_i) in q.iter().enumerate().take(N_ANGLES) {
                    let cpr = self.spec.counts_per_rev.get(i).copied().unwrap_or(0);
                    // the registers now read what they read at power-up (time 0)
                    if cpr != 0 {
                        let now_count = (q_i * f64::from(cpr) / TAU).round() as i64;
                        let q0 = self.motion.joints_at(0.0)[i];
                        let power_up = (q0 * f64::from(cpr) / TAU).round() as i64;
                        self.home_offset[i] = power_up - now_count;
                    }
                }
            }
            cmd::SET_BAUD_RATE => out.push(c), // the rate of a pty is nominal
            cmd::END_SESSION => {
                out.push(c);
                self.mode = Mode::BaudDetect;
                self.window.clear();
            }
            cmd::GET_MAX_FIELD_VALUES => {
                out.push(c);
                out.extend_from_slice(&self.spec.max_fields().to_reply());
            }
            cmd::GET_PRODUCT_NAME => string(&self.spec.product_name, out),
            cmd::GET_PRODUCT_ID => string(&self.spec.product_id, out),
            cmd::GET_MODEL_NAME => string(&self.spec.model_name, out),
            cmd::GET_SERIAL_NUMBER => string(&self.spec.serial_number, out),
            cmd::GET_COMMENT => string(&self.spec.comment, out),
            cmd::GET_PARAMETER_FORMAT => string(&self.spec.parameter_format, out),
            cmd::GET_FIRMWARE_VERSION => string(&self.spec.firmware_version, out),
            cmd::RESPOND_TO_MOTION => {
                let mut args = [0u8; RESPOND_TO_MOTION_ARGS_LEN];
                args.copy_from_slice(&command[1..=RESPOND_TO_MOTION_ARGS_LEN]);
                // an answer byte that is not a data request: the arm ignores the command
                if let Ok(motion) = RespondToMotion::from_args(&args) {
                    out.push(c);
                    let delay = motion
                        .min_delay()
                        .max(Duration::from_nanos(TIMESTAMP_TICK_NS));
                    self.stream = Some(Stream {
                        motion,
                        next_due: now + delay,
                        last_counts: None,
                        last_buttons: 0,
                    });
                }
            }
            cmd::INSERT_MARKER => out.extend_from_slice(&[c, command[1]]),
            cmd::GET_EXTENDED_PHYSICAL_PARAMETERS if self.spec.has_beta() => {
                out.extend_from_slice(&[c, 2]);
                out.extend_from_slice(&self.spec.beta_raw.to_be_bytes());
            }
            // 0xD3 on a Standard arm, and every command not in the table: no answer
            _ => return,
        }
        self.stats.commands += 1;
    }

    fn send_packet(
        &mut self,
        request: DataRequest,
        ts: u16,
        counts: &[i64; N_ANGLES],
        buttons: u8,
        out: &mut Vec<u8>,
    ) {
        let packet = DataPacket {
            request,
            buttons,
            timestamp: Some(ts),
            analog: [0; 8],
            angles: counts.map(|c| c.rem_euclid(i64::from(REGISTER_MODULUS)) as u16),
            discarded_before: 0,
        };
        let mut bytes = Vec::with_capacity(request.packet_len());
        packet.encode(&mut bytes);
        self.stats.packets += 1;
        for _ in 0..std::mem::take(&mut self.burst) {
            let g = self.random() as u8;
            out.push(g);
            self.stats.garbage_bytes += 1;
        }
        if let Some(n) = self.faults.garbage_every.filter(|&n| n > 0)
            && self.stats.packets.is_multiple_of(u64::from(n))
        {
            let k = 1 + (self.random() % 3) as usize;
            for _ in 0..k {
                let g = self.random() as u8;
                out.push(g);
            }
            self.stats.garbage_bytes += k as u64;
        }
        for b in bytes {
            self.data_bytes += 1;
            if let Some(n) = self.faults.drop_every.filter(|&n| n > 0)
                && self.data_bytes.is_multiple_of(u64::from(n))
            {
                self.stats.dropped_bytes += 1;
                continue;
            }
            out.push(b);
        }
    }

    // xorshift64*: the emulator needs reproducible noise, not good randomness.
    fn random(&mut self) -> u64 {
        let mut x = self.rng;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.rng = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
}

/// The emulator as an in-memory [`Transport`](dynreg_hci::Transport), on the real clock: no
/// pty, for unit tests of the driver (and of anything above it).
pub struct MemoryTransport {
    emulator: Emulator,
    start: std::time::Instant,
    inbox: std::collections::VecDeque<u8>,
    /// When set, every read and write fails as a pulled cable would.
    pub unplugged: bool,
}

impl MemoryTransport {
    /// Wraps `emulator`; its clock starts now.
    pub fn new(emulator: Emulator) -> Self {
        MemoryTransport {
            emulator,
            start: std::time::Instant::now(),
            inbox: std::collections::VecDeque::new(),
            unplugged: false,
        }
    }

    /// The emulator inside.
    pub fn emulator(&self) -> &Emulator {
        &self.emulator
    }

    /// Time since the emulator's clock started.
    pub fn elapsed(&self) -> Duration {
        self.start.elapsed()
    }

    fn check(&self, during: &'static str) -> Result<(), HciError> {
        if self.unplugged {
            return Err(HciError::Disconnected {
                during,
                message: "memory link unplugged".into(),
            });
        }
        Ok(())
    }
}

impl dynreg_hci::Transport for MemoryTransport {
    fn set_baud(&mut self, _baud: u32) -> Result<(), HciError> {
        self.check("setting the rate")
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), HciError> {
        self.check("writing")?;
        let mut out = Vec::new();
        self.emulator.receive(bytes, self.start.elapsed(), &mut out);
        self.inbox.extend(out);
        Ok(())
    }

    fn read_some(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, HciError> {
        self.check("reading")?;
        let deadline = self.start.elapsed() + timeout;
        loop {
            let now = self.start.elapsed();
            let mut out = Vec::new();
            self.emulator.poll(now, &mut out);
            self.inbox.extend(out);
            if !self.inbox.is_empty() {
                let n = buf.len().min(self.inbox.len());
                for (slot, b) in buf.iter_mut().zip(self.inbox.drain(..n)) {
                    *slot = b;
                }
                return Ok(n);
            }
            if now >= deadline {
                return Ok(0);
            }
            let wake = self.emulator.next_due().unwrap_or(deadline).min(deadline);
            std::thread::sleep(wake.saturating_sub(now).max(Duration::from_micros(100)));
        }
    }

    fn clear_input(&mut self) -> Result<(), HciError> {
        self.check("clearing the input")?;
        let mut out = Vec::new();
        self.emulator.poll(self.start.elapsed(), &mut out);
        self.inbox.clear();
        Ok(())
    }
}
