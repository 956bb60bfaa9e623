//! A b-CAP client over TCP or UDP.
//!
//! One call at a time (`&mut self`). Serials run 1..=65535 and wrap to 1. Only the reply whose
//! serial equals the serial sent last is accepted; S_EXECUTING keep-alives are skipped (each
//! restarts the timeout, since the controller says the call is still running). Over UDP each
//! try gets a new serial and carries the first try's serial in its retry field (the first try
//! carries 0), and a request over 503 bytes is refused locally with E_TOO_MUCH_DATA.

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::ops::Range;
use std::time::{Duration, Instant};

use crate::arg::{Arg, WireValue};
use crate::error::{BcapError, Transport};
use crate::frame::{self, FrameView, UDP_MAX_PACKET, encode_packet_into, packet_length};
use crate::variant::Variant;
use crate::view::VariantView;
use crate::{FunctionId, Hresult};

/// A CAO object handle (controller, robot, variable).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Handle(pub u32);

/// How handles are sent: VT_I4 (DENSO's Python and C clients) or VT_UI4 (its ROS driver).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandleType {
    /// VT_I4.
    I4,
    /// VT_UI4.
    Ui4,
}

/// The client timeout DENSO's driver uses in slave mode with the "wait" flag (0x200).
pub const SLAVE_TIMEOUT_WAIT: Duration = Duration::from_millis(16);
/// The client timeout DENSO's driver uses in the other slave modes.
pub const SLAVE_TIMEOUT: Duration = Duration::from_millis(8);

/// The client timeout for a slave-mode word: 16 ms when the 0x200 ("synchronous with
/// waiting") flag is set, 8 ms otherwise.
pub fn slave_timeout(mode_word: i32) -> Duration {
    if mode_word & 0x200 != 0 {
        SLAVE_TIMEOUT_WAIT
    } else {
        SLAVE_TIMEOUT
    }
}

/// Client settings.
#[derive(Debug, Clone)]
pub struct ClientOptions {
    /// TCP or UDP.
    pub transport: Transport,
    /// How long one try waits for its reply.
    pub timeout: Duration,
    /// How long a TCP connect may take.
    pub connect_timeout: Duration,
    /// UDP: tries per call, first included (clamped to 1..=7). Ignored over TCP (one try).
    pub udp_tries: u8,
    /// The largest reply accepted from a stream (a larger length field is a bad reply).
    pub max_packet: usize,
    /// How handles are sent.
    pub handle_type: HandleType,
    /// The clock used for [`CallTiming`].
    pub clock: fn() -> u64,
}

impl Default for ClientOptions {
    fn default() -> Self {
        Self {
            transport: Transport::Tcp,
            timeout: Duration::from_millis(500),
            connect_timeout: Duration::from_millis(1000),
            udp_tries: 3,
            max_packet: frame::DEFAULT_MAX_PACKET,
            handle_type: HandleType::I4,
            clock: dynreg_bb::clock::now_ns,
        }
    }
}

/// When the last call's accepted try was handed to the socket and when its reply arrived
/// (in [`ClientOptions::clock`] nanoseconds), and how many tries it took.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CallTiming {
    /// The last try handed to the socket.
    pub t_sent_ns: u64,
    /// The accepted reply decoded (0 when none).
    pub t_reply_ns: u64,
    /// Tries sent (1 over TCP).
    pub tries: u8,
}

enum Conn {
    Tcp(TcpStream),
    Udp(UdpSocket),
}

/// A connection to one controller.
pub struct Client {
    conn: Conn,
    peer: SocketAddr,
    opts: ClientOptions,
    /// The serial sent last (0 before the first call).
    serial: u16,
    /// The request being sent, encoded in place: its capacity is kept between calls.
    tx: Vec<u8>,
    /// TCP bytes received (a reply may arrive in pieces); the first `rx_used` are packets
    /// already read, dropped at the next call (the last reply is read from here).
    rx: Vec<u8>,
    rx_used: usize,
    /// UDP receive buffer.
    dgram: Vec<u8>,
    /// Why the TCP stream became unusable, if it did.
    broken: Option<String>,
    timing: CallTiming,
    /// The socket's read timeout as last set: a call sets it again only when the time
    /// left to its deadline, rounded down to the millisecond, differs ([`read_timeout`]).
    read_timeout: Option<Duration>,
}

/// The read timeout for `left` to the deadline: rounded down to the millisecond (at least
/// `left` itself below one), so consecutive calls with the same per-try timeout find it set
/// already and save one `setsockopt` per call. Never later than the deadline: a read that
/// returns up to a millisecond early finds time left and waits again for the rest.
fn read_timeout(left: Duration) -> Duration {
    let ms = Duration::from_millis(left.as_millis() as u64);
    if ms.is_zero() { left } else { ms }
}

/// The serial after `s`: 1..=65535, wrapping to 1 (0 is never used).
pub fn next_serial(s: u16) -> u16 {
    if s == u16::MAX { 1 } else { s + 1 }
}

impl Client {
    /// Opens a connection (TCP connect, or a connected UDP socket) to `addr`.
    pub fn connect(addr: SocketAddr, opts: ClientOptions) -> Result<Client, BcapError> {
        let conn_err = |source| BcapError::Connect {
            addr,
            transport: opts.transport,
            source,
        };
        let conn = match opts.transport {
            Transport::Tcp => {
                let s =
                    TcpStream::connect_timeout(&addr, opts.connect_timeout).map_err(conn_err)?;
                // Small request/reply packets: never wait for Nagle.
                s.set_nodelay(true).map_err(conn_err)?;
                Conn::Tcp(s)
            }
            Transport::Udp => {
                let local: SocketAddr = if addr.is_ipv4() {
                    SocketAddr::from(([0, 0, 0, 0], 0))
                } else {
                    SocketAddr::from(([0u16; 8], 0))
                };
                let s = UdpSocket::bind(local).map_err(conn_err)?;
                s.connect(addr).map_err(conn_err)?;
                Conn::Udp(s)
            }
        };
        let mut opts = opts;
        opts.udp_tries = opts.udp_tries.clamp(1, 7);
        Ok(Client {
            conn,
            peer: addr,
            opts,
            serial: 0,
            tx: Vec::with_capacity(frame::UDP_MAX_PACKET + 1),
            rx: Vec::with_capacity(4096),
            rx_used: 0,
            dgram: vec![0u8; 65536],
            broken: None,
            timing: CallTiming::default(),
            read_timeout: None,
        })
    }

    /// The controller's address.
    pub fn peer(&self) -> SocketAddr {
        self.peer
    }

    /// The settings in use.
    pub fn options(&self) -> &ClientOptions {
        &self.opts
    }

    /// Changes the per-try timeout (e.g. to the slave-mode 8 / 16 ms).
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.opts.timeout = timeout;
    }

    /// The serial sent last (0 before any call).
    pub fn last_serial(&self) -> u16 {
        self.serial
    }

    /// Sets the serial sent last, so the next call uses the one after it (tests of wrapping).
    pub fn set_last_serial(&mut self, serial: u16) {
        self.serial = serial;
    }

    /// Timing of the last call.
    pub fn last_timing(&self) -> CallTiming {
        self.timing
    }

    /// True when an earlier error made the TCP stream unusable.
    pub fn is_broken(&self) -> bool {
        self.broken.is_some()
    }

    /// Calls `function` with `args`; returns the reply's value, if any.
    pub fn call(
        &mut self,
        function: FunctionId,
        args: &[Variant],
    ) -> Result<Option<Variant>, BcapError> {
        let reply = self.exchange(function, args)?;
        Ok(finish(function, reply)?.map(|v| v.to_variant()))
    }

    /// [`Client::call`] with borrowed arguments, returning the reply's value borrowed from
    /// the client's receive buffer: once the buffers have grown to the traffic, a call
    /// allocates nothing (the request is encoded into a buffer the client keeps).
    pub fn call_view(
        &mut self,
        function: FunctionId,
        args: &[Arg<'_>],
    ) -> Result<Option<VariantView<'_>>, BcapError> {
        let reply = self.exchange(function, args)?;
        finish(function, reply)
    }

    /// Sends the request and returns the accepted reply, checked.
    fn exchange<A: WireValue>(
        &mut self,
        function: FunctionId,
        args: &[A],
    ) -> Result<FrameView<'_>, BcapError> {
        if let Some(reason) = &self.broken {
            return Err(BcapError::Broken {
                function,
                reason: reason.clone(),
            });
        }
        self.timing = CallTiming::default();
        let packet = match self.conn {
            Conn::Tcp(_) => {
                let at = self.call_tcp(function, args)?;
                &self.rx[at]
            }
            Conn::Udp(_) => {
                let at = self.call_udp(function, args)?;
                &self.dgram[at]
            }
        };
        // Checked once already when it was accepted; decoding the same bytes again succeeds.
        FrameView::decode(packet).map_err(|source| BcapError::BadReply { function, source })
    }

    /// One TCP call: where the accepted reply lies in `rx`.
    fn call_tcp<A: WireValue>(
        &mut self,
        function: FunctionId,
        args: &[A],
    ) -> Result<Range<usize>, BcapError> {
        let serial = next_serial(self.serial);
        self.serial = serial;
        // The previous reply has been read: drop it (a move within the buffer).
        self.rx.drain(..self.rx_used);
        self.rx_used = 0;
        encode_packet_into(&mut self.tx, serial, 0, function.0, args)
            .map_err(|source| BcapError::Encode { function, source })?;
        let Conn::Tcp(stream) = &mut self.conn else {
            return Err(transport_mismatch());
        };
        self.timing.t_sent_ns = (self.opts.clock)();
        self.timing.tries = 1;
        if let Err(source) = stream.write_all(&self.tx) {
            self.broken = Some(source.to_string());
            return Err(BcapError::Io { function, source });
        }
        let timeout = self.opts.timeout;
        let mut deadline = Instant::now() + timeout;
        let mut chunk = [0u8; 4096];
        loop {
            // Consume every complete packet already buffered.
            loop {
                let start = self.rx_used;
                let pending = &self.rx[start..];
                let len = match packet_length(pending, self.opts.max_packet) {
                    Ok(Some(len)) if pending.len() >= len => len,
                    Ok(_) => break,
                    Err(source) => {
                        self.broken = Some(source.to_string());
                        return Err(BcapError::BadReply { function, source });
                    }
                };
                let decoded = FrameView::decode(&pending[..len]).map(|f| (f.serial, f.hresult()));
                self.rx_used += len;
                let (got, hresult) = match decoded {
                    Ok(f) => f,
                    Err(source) => {
                        self.broken = Some(source.to_string());
                        return Err(BcapError::BadReply { function, source });
                    }
                };
                if got != serial {
                    continue; // a late reply to an earlier, timed-out call
                }
                if hresult == Hresult::S_EXECUTING {
                    deadline = Instant::now() + timeout;
                    continue;
                }
                self.timing.t_reply_ns = (self.opts.clock)();
                return Ok(start..start + len);
            }
            // Every whole packet is read: drop them before reading more.
            self.rx.drain(..self.rx_used);
            self.rx_used = 0;
            let now = Instant::now();
            if now >= deadline {
                return Err(BcapError::Timeout {
                    function,
                    timeout,
                    tries: 1,
                });
            }
            let Conn::Tcp(stream) = &mut self.conn else {
                return Err(transport_mismatch());
            };
            let wait = read_timeout(deadline - now);
            if self.read_timeout != Some(wait) {
                if let Err(source) = stream.set_read_timeout(Some(wait)) {
                    self.broken = Some(source.to_string());
                    return Err(BcapError::Io { function, source });
                }
                self.read_timeout = Some(wait);
            }
            match stream.read(&mut chunk) {
                Ok(0) => {
                    self.broken = Some("closed by the controller".into());
                    return Err(BcapError::Closed { function });
                }
                Ok(n) => self.rx.extend_from_slice(&chunk[..n]),
                Err(e) if is_timeout(&e) => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(source) => {
                    self.broken = Some(source.to_string());
                    return Err(BcapError::Io { function, source });
                }
            }
        }
    }

    /// One UDP call: where the accepted reply lies in `dgram`.
    fn call_udp<A: WireValue>(
        &mut self,
        function: FunctionId,
        args: &[A],
    ) -> Result<Range<usize>, BcapError> {
        let tries = self.opts.udp_tries;
        let timeout = self.opts.timeout;
        let mut first_serial = 0u16;
        for attempt in 0..tries {
            let serial = next_serial(self.serial);
            self.serial = serial;
            let retry_field = if attempt == 0 { 0 } else { first_serial };
            if attempt == 0 {
                first_serial = serial;
            }
            encode_packet_into(&mut self.tx, serial, retry_field, function.0, args)
                .map_err(|source| BcapError::Encode { function, source })?;
            if self.tx.len() > UDP_MAX_PACKET {
                return Err(BcapError::TooMuchData {
                    function,
                    len: self.tx.len(),
                    limit: UDP_MAX_PACKET,
                });
            }
            let Conn::Udp(sock) = &self.conn else {
                return Err(transport_mismatch());
            };
            self.timing.t_sent_ns = (self.opts.clock)();
            self.timing.tries = attempt + 1;
            if let Err(source) = sock.send(&self.tx) {
                return Err(BcapError::Io { function, source });
            }
            let mut deadline = Instant::now() + timeout;
            loop {
                let now = Instant::now();
                if now >= deadline {
                    break; // next try
                }
                let wait = read_timeout(deadline - now);
                if self.read_timeout != Some(wait) {
                    if let Err(source) = sock.set_read_timeout(Some(wait)) {
                        return Err(BcapError::Io { function, source });
                    }
                    self.read_timeout = Some(wait);
                }
                let n = match sock.recv(&mut self.dgram) {
                    Ok(n) => n,
                    Err(e) if is_timeout(&e) => break,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(source) => return Err(BcapError::Io { function, source }),
                };
                // A garbled datagram is dropped like a lost one: the retry covers it.
                let Ok((got, hresult)) =
                    FrameView::decode(&self.dgram[..n]).map(|f| (f.serial, f.hresult()))
                else {
                    continue;
                };
                if got != serial {
                    continue; // the reply to an earlier try arriving late
                }
                if hresult == Hresult::S_EXECUTING {
                    deadline = Instant::now() + timeout;
                    continue;
                }
                self.timing.t_reply_ns = (self.opts.clock)();
                return Ok(0..n);
            }
        }
        Err(BcapError::Timeout {
            function,
            timeout,
            tries,
        })
    }

    fn handle_arg(&self, h: Handle) -> Variant {
        match self.opts.handle_type {
            HandleType::I4 => Variant::I4(h.0 as i32),
            HandleType::Ui4 => Variant::Ui4(h.0),
        }
    }

    fn call_handle(&mut self, f: FunctionId, args: &[Variant]) -> Result<Handle, BcapError> {
        let ret = self.call(f, args)?;
        match ret.as_ref().and_then(Variant::as_handle) {
            Some(h) => Ok(Handle(h)),
            None => Err(BcapError::UnexpectedReturn {
                function: f,
                expected: "a handle (VT_I4 or VT_UI4)",
                found: describe(&ret),
            }),
        }
    }

    fn call_unit(&mut self, f: FunctionId, args: &[Variant]) -> Result<(), BcapError> {
        self.call(f, args).map(|_| ())
    }

    // ---- typed calls -------------------------------------------------------------------

    /// `Service_Start(option)`.
    pub fn service_start(&mut self, option: &str) -> Result<(), BcapError> {
        self.call_unit(FunctionId::SERVICE_START, &[option.into()])
    }

    /// `Service_Stop()`.
    pub fn service_stop(&mut self) -> Result<(), BcapError> {
        self.call_unit(FunctionId::SERVICE_STOP, &[])
    }

    /// `Controller_Connect(name, provider, machine, option)` → controller handle.
    pub fn controller_connect(
        &mut self,
        name: &str,
        provider: &str,
        machine: &str,
        option: &str,
    ) -> Result<Handle, BcapError> {
        self.call_handle(
            FunctionId::CONTROLLER_CONNECT,
            &[name.into(), provider.into(), machine.into(), option.into()],
        )
    }

    /// `Controller_Disconnect(h)`.
    pub fn controller_disconnect(&mut self, controller: Handle) -> Result<(), BcapError> {
        let h = self.handle_arg(controller);
        self.call_unit(FunctionId::CONTROLLER_DISCONNECT, &[h])
    }

    /// `Controller_GetRobot(h, name, option)` → robot handle.
    pub fn controller_get_robot(
        &mut self,
        controller: Handle,
        name: &str,
        option: &str,
    ) -> Result<Handle, BcapError> {
        let h = self.handle_arg(controller);
        self.call_handle(
            FunctionId::CONTROLLER_GET_ROBOT,
            &[h, name.into(), option.into()],
        )
    }

    /// `Controller_GetVariable(h, name, option)` → variable handle.
    pub fn controller_get_variable(
        &mut self,
        controller: Handle,
        name: &str,
        option: &str,
    ) -> Result<Handle, BcapError> {
        let h = self.handle_arg(controller);
        self.call_handle(
            FunctionId::CONTROLLER_GET_VARIABLE,
            &[h, name.into(), option.into()],
        )
    }

    /// `Controller_GetRobotNames(h, option)` → the robot names.
    pub fn controller_get_robot_names(
        &mut self,
        controller: Handle,
        option: &str,
    ) -> Result<Vec<String>, BcapError> {
        let f = FunctionId::CONTROLLER_GET_ROBOT_NAMES;
        let h = self.handle_arg(controller);
        match self.call(f, &[h, option.into()])? {
            Some(Variant::BstrArray(v)) => Ok(v),
            Some(Variant::Bstr(s)) => Ok(vec![s]),
            other => Err(BcapError::UnexpectedReturn {
                function: f,
                expected: "VT_ARRAY|VT_BSTR",
                found: describe(&other),
            }),
        }
    }

    /// `Controller_Execute(h, command, param)` → its value (VT_EMPTY when none).
    pub fn controller_execute(
        &mut self,
        controller: Handle,
        command: &str,
        param: Variant,
    ) -> Result<Variant, BcapError> {
        let h = self.handle_arg(controller);
        let ret = self.call(FunctionId::CONTROLLER_EXECUTE, &[h, command.into(), param])?;
        Ok(ret.unwrap_or(Variant::Empty))
    }

    /// `Robot_GetVariable(h, name, option)` → variable handle.
    pub fn robot_get_variable(
        &mut self,
        robot: Handle,
        name: &str,
        option: &str,
    ) -> Result<Handle, BcapError> {
        let h = self.handle_arg(robot);
        self.call_handle(
            FunctionId::ROBOT_GET_VARIABLE,
            &[h, name.into(), option.into()],
        )
    }

    /// `Robot_Execute(h, command, param)` → its value (VT_EMPTY when none).
    pub fn robot_execute(
        &mut self,
        robot: Handle,
        command: &str,
        param: Variant,
    ) -> Result<Variant, BcapError> {
        let h = self.handle_arg(robot);
        let ret = self.call(FunctionId::ROBOT_EXECUTE, &[h, command.into(), param])?;
        Ok(ret.unwrap_or(Variant::Empty))
    }

    /// `Robot_Move(h, comp, pose, option)`: comp 1 = P (PTP), 2 = L, 3 = C, 4 = S; pose an
    /// array or a BSTR such as `"@P P1"`.
    pub fn robot_move(
        &mut self,
        robot: Handle,
        comp: i32,
        pose: Variant,
        option: &str,
    ) -> Result<(), BcapError> {
        let h = self.handle_arg(robot);
        self.call_unit(
            FunctionId::ROBOT_MOVE,
            &[h, Variant::I4(comp), pose, option.into()],
        )
    }

    /// `Robot_Halt(h, option)`.
    pub fn robot_halt(&mut self, robot: Handle, option: &str) -> Result<(), BcapError> {
        let h = self.handle_arg(robot);
        self.call_unit(FunctionId::ROBOT_HALT, &[h, option.into()])
    }

    /// `Robot_Speed(h, axis, speed)` (axis -1 = all; speed in percent).
    pub fn robot_speed(&mut self, robot: Handle, axis: i32, speed: f32) -> Result<(), BcapError> {
        let h = self.handle_arg(robot);
        self.call_unit(
            FunctionId::ROBOT_SPEED,
            &[h, Variant::I4(axis), Variant::R4(speed)],
        )
    }

    /// `Robot_Release(h)`.
    pub fn robot_release(&mut self, robot: Handle) -> Result<(), BcapError> {
        let h = self.handle_arg(robot);
        self.call_unit(FunctionId::ROBOT_RELEASE, &[h])
    }

    /// `Variable_GetValue(h)` → the value.
    pub fn variable_get_value(&mut self, variable: Handle) -> Result<Variant, BcapError> {
        self.variable_get_value_view(variable)
            .map(|v| v.to_variant())
    }

    /// `Variable_PutValue(h, value)`.
    pub fn variable_put_value(
        &mut self,
        variable: Handle,
        value: Variant,
    ) -> Result<(), BcapError> {
        let h = self.handle_arg(variable);
        self.call_unit(FunctionId::VARIABLE_PUT_VALUE, &[h, value])
    }

    // ---- borrowed typed calls (nothing allocated per call once warm) --------------------

    /// A handle as an argument, in the configured type.
    pub fn handle(&self, h: Handle) -> Arg<'static> {
        match self.opts.handle_type {
            HandleType::I4 => Arg::I4(h.0 as i32),
            HandleType::Ui4 => Arg::Ui4(h.0),
        }
    }

    /// `Variable_PutValue(h, values)` with `values` as VT_ARRAY | VT_R8 (a pose), the same
    /// bytes as [`Client::variable_put_value`] with [`Variant::R8Array`].
    pub fn variable_put_r8_array(
        &mut self,
        variable: Handle,
        values: &[f64],
    ) -> Result<(), BcapError> {
        let h = self.handle(variable);
        self.call_view(FunctionId::VARIABLE_PUT_VALUE, &[h, Arg::R8Array(values)])
            .map(|_| ())
    }

    /// [`Client::variable_get_value`], the value borrowed.
    pub fn variable_get_value_view(
        &mut self,
        variable: Handle,
    ) -> Result<VariantView<'_>, BcapError> {
        let f = FunctionId::VARIABLE_GET_VALUE;
        let h = self.handle(variable);
        match self.call_view(f, &[h])? {
            Some(v) => Ok(v),
            None => Err(BcapError::UnexpectedReturn {
                function: f,
                expected: "a value",
                found: "nothing".into(),
            }),
        }
    }

    /// [`Client::robot_execute`] with borrowed arguments, the value borrowed (VT_EMPTY when
    /// none).
    pub fn robot_execute_view(
        &mut self,
        robot: Handle,
        command: &str,
        param: Arg<'_>,
    ) -> Result<VariantView<'_>, BcapError> {
        let h = self.handle(robot);
        let ret = self.call_view(FunctionId::ROBOT_EXECUTE, &[h, Arg::Bstr(command), param])?;
        Ok(ret.unwrap_or(VariantView::EMPTY))
    }

    /// `Variable_Release(h)`.
    pub fn variable_release(&mut self, variable: Handle) -> Result<(), BcapError> {
        let h = self.handle_arg(variable);
        self.call_unit(FunctionId::VARIABLE_RELEASE, &[h])
    }
}

fn finish(
    function: FunctionId,
    frame: FrameView<'_>,
) -> Result<Option<VariantView<'_>>, BcapError> {
    let hresult = frame.hresult();
    if hresult.is_error() {
        return Err(BcapError::Controller { function, hresult });
    }
    match frame.argc {
        0 => Ok(None),
        1 => Ok(frame.first),
        n => Err(BcapError::UnexpectedReturn {
            function,
            expected: "at most one return value",
            found: format!("{n} values"),
        }),
    }
}

fn describe(v: &Option<Variant>) -> String {
    match v {
        Some(v) => v.describe(),
        None => "nothing".into(),
    }
}

fn is_timeout(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
    )
}

/// The connection kind is fixed at construction; a mismatch is a bug, reported not panicked.
fn transport_mismatch() -> BcapError {
    BcapError::Broken {
        function: FunctionId(0),
        reason: "internal: transport mismatch".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::read_timeout;
    use std::time::Duration;

    #[test]
    fn the_read_timeout_is_never_past_the_deadline_and_repeats_within_a_millisecond() {
        let ms = Duration::from_millis;
        // The same per-try timeout, read a few microseconds apart: one value, set once.
        let a = read_timeout(ms(500) - Duration::from_micros(3));
        let b = read_timeout(ms(500) - Duration::from_micros(40));
        assert_eq!((a, b), (ms(499), ms(499)));
        // Below a millisecond: the time left itself (never zero, never rounded up).
        let left = Duration::from_micros(730);
        assert_eq!(read_timeout(left), left);
        for us in [1u64, 999, 1000, 1001, 8000, 16_500, 500_000] {
            let left = Duration::from_micros(us);
            let t = read_timeout(left);
            assert!(t <= left && !t.is_zero() && left - t < ms(1), "{us}");
        }
    }
}
