//! The session driver: baud detection, the arm's parameters, streaming, samples.

use std::collections::VecDeque;
use std::f64::consts::TAU;
use std::time::{Duration, Instant};

use crate::HciError;
use crate::decoder::PacketDecoder;
use crate::protocol::{
    self, ANGLE_UNIT_RAD, BEGIN, COMMENT_WITH_BETA, DataPacket, DataRequest, IMMC,
    MAX_FIELD_VALUES_LEN, MaxFieldValues, PHYSICAL_PARAMETERS_LEN, PRODUCT_ID, PhysicalParameters,
    RespondToMotion, cmd,
};
use crate::transport::{SerialTransport, Transport};
use crate::unwrap::{EncoderUnwrap, TimestampUnwrap};
use dynreg_bb::clock::now_ns;

/// Index of the DH row that carries BETA on `Standard+Beta` arms (the elbow).
pub const BETA_ROW: usize = 2;
/// Most angles a data packet can carry.
pub const MAX_ANGLES: usize = 7;
/// Longest string reply accepted (the arm's are a few bytes).
const MAX_STRING_LEN: usize = 64;

/// How long the driver waits for each step of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Timeouts {
    /// Wait for the `IMMC` echo after each try.
    pub echo: Duration,
    /// `IMMC` tries at each rate before moving to the next.
    pub tries_per_baud: u32,
    /// Wait for each configuration reply (and the answer to `BEGIN`).
    pub reply: Duration,
    /// Quiet time after `END` and after the echo, before the input is flushed.
    pub settle: Duration,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            echo: Duration::from_millis(60),
            tries_per_baud: 3,
            reply: Duration::from_millis(500),
            settle: Duration::from_millis(20),
        }
    }
}

/// One row of the arm's own modified-DH table, in mm and radians: the transform of row `i` is
/// `RotX(alpha)·TransX(a)·[RotY(beta)]·RotZ(θ_i)·TransZ(d)` (Craig; `alpha`, `a` are
/// α_{i−1}, a_{i−1}).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmDhRow {
    /// α_{i−1}, radians.
    pub alpha_rad: f64,
    /// a_{i−1}, mm.
    pub a_mm: f64,
    /// d_i, mm.
    pub d_mm: f64,
    /// The elbow's BETA (row [`BETA_ROW`] of a `Standard+Beta` arm), radians.
    pub beta_rad: Option<f64>,
}

/// Everything the arm says about itself at connect time.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmInfo {
    /// 0xC8, e.g. `MicroScribe3D`.
    pub product_name: String,
    /// 0xC9, `MSCR`.
    pub product_id: String,
    /// 0xCA, e.g. `DX`.
    pub model_name: String,
    /// 0xCB.
    pub serial_number: String,
    /// 0xCC: `Standard` or `Standard+Beta`.
    pub comment: String,
    /// 0xCD, e.g. `Format DH0.5`.
    pub parameter_format: String,
    /// 0xCE.
    pub firmware_version: String,
    /// 0xC0, in the wire's units.
    pub physical: PhysicalParameters,
    /// 0xD3 BETA in the wire's units (only on `Standard+Beta` arms).
    pub beta_raw: Option<i16>,
    /// 0xC6.
    pub max_fields: MaxFieldValues,
    /// The baud rate the arm answered at.
    pub baud: u32,
}

impl ArmInfo {
    /// The arm's DH table in mm and radians (BETA on row [`BETA_ROW`] when present).
    pub fn dh_rows(&self) -> [ArmDhRow; 6] {
        std::array::from_fn(|i| ArmDhRow {
            alpha_rad: self.physical.alpha_rad(i),
            a_mm: self.physical.a_mm(i),
            d_mm: self.physical.d_mm(i),
            beta_rad: (i == BETA_ROW)
                .then_some(self.beta_raw)
                .flatten()
                .map(|b| f64::from(b) * ANGLE_UNIT_RAD),
        })
    }

    /// Counts per revolution of angles 0..5 (0 = encoder not fitted).
    pub fn counts_per_rev(&self) -> [u32; 6] {
        self.max_fields.counts_per_rev()
    }

    /// How many encoders are fitted.
    pub fn n_encoders(&self) -> usize {
        self.counts_per_rev().iter().filter(|&&c| c != 0).count()
    }

    /// True when the arm reported BETA.
    pub fn has_beta(&self) -> bool {
        self.beta_raw.is_some()
    }
}

/// One reading of the arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmSample {
    /// How many angles are valid.
    pub n_angles: usize,
    /// The 14-bit counts as received.
    pub raw_counts: [u16; MAX_ANGLES],
    /// Unwrapped counts (continuous across the register's wrap).
    pub counts: [i64; MAX_ANGLES],
    /// `counts · 2π / counts_per_rev`; 0 for an encoder that is not fitted (and for angle 6,
    /// whose resolution the arm does not report).
    pub angles_rad: [f64; MAX_ANGLES],
    /// Button bits (bit 0 = right foot pedal, bit 1 = left pedal).
    pub buttons: u8,
    /// The device's timestamp, unwrapped, in ns (None when not requested).
    pub device_time_ns: Option<u64>,
    /// `CLOCK_MONOTONIC` ns when the read that completed the packet returned.
    pub t_complete_ns: u64,
    /// Bytes were discarded before this packet (garbage, drops): re-synchronised.
    pub resynced: bool,
    /// How many.
    pub discarded_bytes: usize,
    /// The largest |count step| of any joint since the previous sample (0 for the first).
    pub max_step_counts: i64,
}

impl ArmSample {
    /// The valid angles.
    pub fn angles(&self) -> &[f64] {
        &self.angles_rad[..self.n_angles]
    }

    /// The valid unwrapped counts.
    pub fn counts(&self) -> &[i64] {
        &self.counts[..self.n_angles]
    }
}

#[derive(Debug, Clone)]
struct Streaming {
    motion: RespondToMotion,
}

/// The most bytes one streaming read takes (a packet is at least one byte, so at most this
/// many packets come of one read).
const READ_CHUNK: usize = 256;

/// A MicroScribe in session.
pub struct Microscribe<T: Transport = SerialTransport> {
    link: T,
    info: ArmInfo,
    timeouts: Timeouts,
    rx: VecDeque<u8>,
    decoder: PacketDecoder,
    /// Packets decoded and not yet returned; room for every packet one read can hold
    /// ([`READ_CHUNK`] bytes), so a burst after a stall never grows it mid-stream.
    ready: VecDeque<(DataPacket, u64)>,
    encoders: [EncoderUnwrap; MAX_ANGLES],
    clock: TimestampUnwrap,
    streaming: Option<Streaming>,
}

impl<T: Transport> std::fmt::Debug for Microscribe<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Microscribe")
            .field("info", &self.info)
            .field("streaming", &self.streaming)
            .finish()
    }
}

impl Microscribe<SerialTransport> {
    /// Opens the serial port `port`, finds the arm's rate among `bauds` (tried in order), opens
    /// a session and reads the arm's strings, DH table (with BETA) and resolutions.
    pub fn connect(port: &str, bauds: &[u32], timeouts: &Timeouts) -> Result<Self, HciError> {
        let first = *bauds.first().ok_or(HciError::InvalidArgument {
            what: "bauds",
            detail: "no baud rate to try".into(),
        })?;
        let link = SerialTransport::open(port, first)?;
        Self::connect_with(link, bauds, timeouts)
    }
}

impl<T: Transport> Microscribe<T> {
    /// As [`Microscribe::connect`], over any transport.
    pub fn connect_with(mut link: T, bauds: &[u32], timeouts: &Timeouts) -> Result<Self, HciError> {
        if bauds.is_empty() {
            return Err(HciError::InvalidArgument {
                what: "bauds",
                detail: "no baud rate to try".into(),
            });
        }
        let mut found = None;
        for &baud in bauds {
            link.set_baud(baud)?;
            // An arm left in a session (a crashed driver, a cable pulled while streaming) would
            // take IMMC for commands: END puts it back into baud detection first.
            link.write_all(&[cmd::END_SESSION])?;
            std::thread::sleep(timeouts.settle);
            link.clear_input()?;
            if Self::immc_echoed(&mut link, timeouts)? {
                found = Some(baud);
                break;
            }
        }
        let baud = found.ok_or_else(|| HciError::NoEcho {
            bauds: bauds.to_vec(),
        })?;
        std::thread::sleep(timeouts.settle);
        link.clear_input()?;
        link.write_all(BEGIN)?;
        let mut reply = Vec::new();
        let deadline = Instant::now() + timeouts.reply;
        let mut want = PRODUCT_ID.to_vec();
        want.push(0);
        while !reply.windows(want.len()).any(|w| w == want.as_slice()) {
            let now = Instant::now();
            if now >= deadline {
                return Err(if reply.is_empty() {
                    HciError::Timeout {
                        waiting_for: "the answer to BEGIN",
                        after: timeouts.reply,
                    }
                } else {
                    reply.truncate(32);
                    HciError::NotMicroscribe { got: reply }
                });
            }
            let mut buf = [0u8; 64];
            let n = link.read_some(&mut buf, deadline - now)?;
            reply.extend_from_slice(&buf[..n]);
            if reply.len() > 256 {
                reply.truncate(32);
                return Err(HciError::NotMicroscribe { got: reply });
            }
        }
        let mut arm = Microscribe {
            link,
            info: ArmInfo {
                product_name: String::new(),
                product_id: String::new(),
                model_name: String::new(),
                serial_number: String::new(),
                comment: String::new(),
                parameter_format: String::new(),
                firmware_version: String::new(),
                physical: PhysicalParameters::default(),
                beta_raw: None,
                max_fields: MaxFieldValues::default(),
                baud,
            },
            timeouts: *timeouts,
            rx: VecDeque::new(),
            decoder: PacketDecoder::new(),
            ready: VecDeque::with_capacity(READ_CHUNK),
            encoders: [EncoderUnwrap::default(); MAX_ANGLES],
            clock: TimestampUnwrap::default(),
            streaming: None,
        };
        arm.read_info()?;
        Ok(arm)
    }

    fn immc_echoed(link: &mut T, timeouts: &Timeouts) -> Result<bool, HciError> {
        for _ in 0..timeouts.tries_per_baud.max(1) {
            link.write_all(IMMC)?;
            let deadline = Instant::now() + timeouts.echo;
            let mut seen = Vec::new();
            loop {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                let mut buf = [0u8; 64];
                let n = link.read_some(&mut buf, deadline - now)?;
                seen.extend_from_slice(&buf[..n]);
                if seen.windows(IMMC.len()).any(|w| w == IMMC) {
                    return Ok(true);
                }
                if seen.len() > 1024 {
                    seen.drain(..seen.len() - 8);
                }
            }
        }
        Ok(false)
    }

    fn read_info(&mut self) -> Result<(), HciError> {
        let mut strings: Vec<String> = Vec::with_capacity(cmd::STRINGS.len());
        for c in cmd::STRINGS {
            strings.push(self.read_string(c)?);
        }
        let mut it = strings.into_iter();
        let mut next = || it.next().unwrap_or_default();
        self.info.product_name = next();
        self.info.product_id = next();
        self.info.model_name = next();
        self.info.serial_number = next();
        self.info.comment = next();
        self.info.parameter_format = next();
        self.info.firmware_version = next();

        self.command(&[cmd::GET_PHYSICAL_PARAMETERS])?;
        let count = self.read_exact::<1>(cmd::GET_PHYSICAL_PARAMETERS)?[0];
        if usize::from(count) != PHYSICAL_PARAMETERS_LEN {
            return Err(HciError::BadReply {
                command: cmd::GET_PHYSICAL_PARAMETERS,
                detail: format!("count {count}, expected {PHYSICAL_PARAMETERS_LEN}"),
            });
        }
        let bytes = self.read_exact::<PHYSICAL_PARAMETERS_LEN>(cmd::GET_PHYSICAL_PARAMETERS)?;
        self.info.physical = PhysicalParameters::from_bytes(&bytes);

        if self.info.comment.trim() == COMMENT_WITH_BETA {
            let c = cmd::GET_EXTENDED_PHYSICAL_PARAMETERS;
            self.command(&[c])?;
            let count = self.read_exact::<1>(c)?[0];
            if count != 2 {
                return Err(HciError::BadReply {
                    command: c,
                    detail: format!("count {count}, expected 2"),
                });
            }
            let b = self.read_exact::<2>(c)?;
            self.info.beta_raw = Some(i16::from_be_bytes(b));
        }

        self.command(&[cmd::GET_MAX_FIELD_VALUES])?;
        let bytes = self.read_exact::<MAX_FIELD_VALUES_LEN>(cmd::GET_MAX_FIELD_VALUES)?;
        self.info.max_fields = MaxFieldValues::from_bytes(&bytes);
        Ok(())
    }

    /// What the arm said about itself at connect time.
    pub fn info(&self) -> &ArmInfo {
        &self.info
    }

    /// The transport (for a test that wants to inspect or fault it).
    pub fn transport_mut(&mut self) -> &mut T {
        &mut self.link
    }

    /// True while Respond-to-Motion streaming is on.
    pub fn is_streaming(&self) -> bool {
        self.streaming.is_some()
    }

    /// The Respond-to-Motion arguments in force while streaming.
    pub fn streaming(&self) -> Option<&RespondToMotion> {
        self.streaming.as_ref().map(|s| &s.motion)
    }

    /// Starts fixed-rate streaming of time-stamped angles 0..5 at the Respond-to-Motion delay
    /// nearest to `period`; returns the period the arm was asked for (a whole number of
    /// ~1.111 ms ticks).
    pub fn start_streaming(&mut self, period: Duration) -> Result<Duration, HciError> {
        let ticks = protocol::delay_ticks_for(period)?;
        let motion = RespondToMotion::fixed_rate(DataRequest::TIMESTAMPED_SIX, ticks);
        self.respond_to_motion(&motion)?;
        Ok(motion.min_delay())
    }

    /// Sends Respond to Motion with any arguments (thresholds included).
    pub fn respond_to_motion(&mut self, motion: &RespondToMotion) -> Result<(), HciError> {
        if self.streaming.is_some() {
            self.stop_streaming()?;
        }
        self.command(&motion.to_command())?;
        self.decoder = PacketDecoder::expecting(motion.request);
        self.ready.clear();
        // bytes that arrived with the echo are the first packets
        let pending: Vec<u8> = self.rx.drain(..).collect();
        let t = now_ns();
        let ready = &mut self.ready;
        self.decoder.feed(&pending, |p| ready.push_back((p, t)));
        self.streaming = Some(Streaming { motion: *motion });
        Ok(())
    }

    /// The next streamed sample, waiting at most `timeout`: [`HciError::Timeout`] if none came
    /// (the arm is silent), [`HciError::Disconnected`] if the link is gone.
    pub fn next_sample(&mut self, timeout: Duration) -> Result<ArmSample, HciError> {
        if self.streaming.is_none() {
            return Err(HciError::NotStreaming);
        }
        let deadline = Instant::now() + timeout;
        loop {
            if let Some((packet, t)) = self.ready.pop_front() {
                return Ok(self.sample_from(&packet, t));
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(HciError::Timeout {
                    waiting_for: "a streamed data packet",
                    after: timeout,
                });
            }
            let mut buf = [0u8; READ_CHUNK];
            let n = self.link.read_some(&mut buf, deadline - now)?;
            if n > 0 {
                let t = now_ns();
                let ready = &mut self.ready;
                self.decoder.feed(&buf[..n], |p| ready.push_back((p, t)));
            }
        }
    }

    /// One polled sample (not streaming): sends `request`, waits for its packet.
    pub fn request_sample(
        &mut self,
        request: DataRequest,
        timeout: Duration,
    ) -> Result<ArmSample, HciError> {
        if self.streaming.is_some() {
            self.stop_streaming()?;
        }
        self.link.write_all(&[request.byte()])?;
        let mut decoder = PacketDecoder::expecting(request);
        let deadline = Instant::now() + timeout;
        let mut found = None;
        let pending: Vec<u8> = self.rx.drain(..).collect();
        let t0 = now_ns();
        decoder.feed(&pending, |p| found = found.or(Some((p, t0))));
        while found.is_none() {
            let now = Instant::now();
            if now >= deadline {
                return Err(HciError::Timeout {
                    waiting_for: "a data packet",
                    after: timeout,
                });
            }
            let mut buf = [0u8; 64];
            let n = self.link.read_some(&mut buf, deadline - now)?;
            let t = now_ns();
            decoder.feed(&buf[..n], |p| found = found.or(Some((p, t))));
        }
        let (packet, t) = found.ok_or(HciError::NotStreaming)?;
        Ok(self.sample_from(&packet, t))
    }

    /// Stops streaming: Insert Marker, then everything up to the marker's echo is discarded.
    pub fn stop_streaming(&mut self) -> Result<(), HciError> {
        self.insert_marker(0x5A)?;
        self.streaming = None;
        self.ready.clear();
        self.decoder = PacketDecoder::new();
        Ok(())
    }

    /// Insert Marker: the arm answers with the marker after its echo (and stops streaming).
    pub fn insert_marker(&mut self, marker: u8) -> Result<(), HciError> {
        self.command(&[cmd::INSERT_MARKER, marker])?;
        let got = self.read_exact::<1>(cmd::INSERT_MARKER)?[0];
        if got != marker {
            return Err(HciError::BadReply {
                command: cmd::INSERT_MARKER,
                detail: format!("marker 0x{got:02X}, expected 0x{marker:02X}"),
            });
        }
        self.streaming = None;
        Ok(())
    }

    /// Home: the arm's angle registers take their power-up (stylus on its peg) values; the
    /// winding is forgotten with them.
    pub fn home(&mut self) -> Result<(), HciError> {
        if self.streaming.is_some() {
            self.stop_streaming()?;
        }
        self.command(&[cmd::HOME])?;
        for e in &mut self.encoders {
            e.reset();
        }
        Ok(())
    }

    /// Hands back the transport without ending the session (the arm keeps streaming, as after
    /// a crashed driver).
    pub fn into_transport(self) -> T {
        self.link
    }

    /// Ends the session (the arm goes back to baud detection) and hands back the transport.
    pub fn end(mut self) -> Result<T, HciError> {
        self.link.write_all(&[cmd::END_SESSION])?;
        Ok(self.link)
    }

    fn sample_from(&mut self, packet: &DataPacket, t_complete_ns: u64) -> ArmSample {
        let cpr = self.info.counts_per_rev();
        let n = packet.request.angles.count();
        let mut sample = ArmSample {
            n_angles: n,
            raw_counts: [0; MAX_ANGLES],
            counts: [0; MAX_ANGLES],
            angles_rad: [0.0; MAX_ANGLES],
            buttons: packet.buttons,
            device_time_ns: packet
                .timestamp
                .map(|ts| self.clock.update(ts, t_complete_ns)),
            t_complete_ns,
            resynced: packet.discarded_before > 0,
            discarded_bytes: packet.discarded_before,
            max_step_counts: 0,
        };
        for i in 0..n {
            let raw = packet.angles[i];
            let (count, step) = self.encoders[i].update(raw);
            sample.raw_counts[i] = raw;
            sample.counts[i] = count;
            sample.max_step_counts = sample.max_step_counts.max(step.abs());
            let c = cpr.get(i).copied().unwrap_or(0);
            if c != 0 {
                sample.angles_rad[i] = count as f64 * TAU / f64::from(c);
            }
        }
        sample
    }

    /// Sends a configuration command and waits for its echo (bytes before it are discarded:
    /// the tail of a stream, stray echoes).
    fn command(&mut self, bytes: &[u8]) -> Result<(), HciError> {
        let c = bytes.first().copied().ok_or(HciError::InvalidArgument {
            what: "command",
            detail: "empty".into(),
        })?;
        self.link.write_all(bytes)?;
        let deadline = Instant::now() + self.timeouts.reply;
        loop {
            while let Some(b) = self.rx.pop_front() {
                if b == c {
                    return Ok(());
                }
            }
            self.fill(deadline, "the echo of a command")?;
        }
    }

    fn fill(&mut self, deadline: Instant, what: &'static str) -> Result<(), HciError> {
        let now = Instant::now();
        if now >= deadline {
            return Err(HciError::Timeout {
                waiting_for: what,
                after: self.timeouts.reply,
            });
        }
        let mut buf = [0u8; 256];
        let n = self.link.read_some(&mut buf, deadline - now)?;
        self.rx.extend(&buf[..n]);
        Ok(())
    }

    fn read_exact<const N: usize>(&mut self, command: u8) -> Result<[u8; N], HciError> {
        let deadline = Instant::now() + self.timeouts.reply;
        while self.rx.len() < N {
            self.fill(deadline, "the reply to a command")
                .map_err(|e| match e {
                    HciError::Timeout { after, .. } => HciError::BadReply {
                        command,
                        detail: format!("{} of {N} bytes arrived within {after:?}", self.rx.len()),
                    },
                    other => other,
                })?;
        }
        let mut out = [0u8; N];
        for b in &mut out {
            *b = self.rx.pop_front().unwrap_or(0);
        }
        Ok(out)
    }

    fn read_string(&mut self, command: u8) -> Result<String, HciError> {
        self.command(&[command])?;
        let deadline = Instant::now() + self.timeouts.reply;
        let mut bytes = Vec::new();
        loop {
            while let Some(b) = self.rx.pop_front() {
                if b == 0 {
                    return Ok(String::from_utf8_lossy(&bytes).into_owned());
                }
                bytes.push(b);
                if bytes.len() > MAX_STRING_LEN {
                    return Err(HciError::BadReply {
                        command,
                        detail: format!("string longer than {MAX_STRING_LEN} bytes"),
                    });
                }
            }
            self.fill(deadline, "a null-terminated string")?;
        }
    }
}
