//! The client against the server core (and against raw sockets for the cases a well-behaved
//! server never produces): TCP and UDP calls, retries, serials, keep-alives, timeouts,
//! E_TOO_MUCH_DATA, E_INVALIDPACKET.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use dynreg_bcap::server::{self, Handler, Reply};
use dynreg_bcap::{
    BcapError, Client, ClientOptions, Frame, FunctionId, Hresult, Transport, Variant, encode_packet,
};

const ECHO: FunctionId = FunctionId(900);

/// Counts calls; `ECHO` returns its arguments as a VARIANT array.
#[derive(Default)]
struct Counting {
    calls: Mutex<HashMap<i32, usize>>,
    invalid: Mutex<usize>,
}

impl Counting {
    fn count(&self, f: FunctionId) -> usize {
        self.calls.lock().unwrap().get(&f.0).copied().unwrap_or(0)
    }
}

impl Handler for Counting {
    type Session = ();
    fn open_session(&self, _: SocketAddr, _: Transport) {}
    fn call(&self, _: &mut (), f: FunctionId, args: &[Variant]) -> Reply {
        *self.calls.lock().unwrap().entry(f.0).or_default() += 1;
        match f {
            FunctionId::SERVICE_START | FunctionId::SERVICE_STOP => Reply::done(),
            ECHO => Reply::value(Variant::VariantArray(args.to_vec())),
            _ => Reply::error(Hresult::E_NOTIMPL),
        }
    }
    fn invalid_packet(&self, _: SocketAddr, _: &dynreg_bcap::FrameError) {
        *self.invalid.lock().unwrap() += 1;
    }
}

fn local() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn opts(transport: Transport, timeout_ms: u64) -> ClientOptions {
    ClientOptions {
        transport,
        timeout: Duration::from_millis(timeout_ms),
        ..ClientOptions::default()
    }
}

fn echo_args() -> Vec<Variant> {
    vec![
        Variant::I4(-5),
        Variant::Bstr("slvMove".into()),
        Variant::R8Array(vec![1.5, -2.0, 300.0]),
    ]
}

#[test]
fn tcp_calls_round_trip() {
    let h = Arc::new(Counting::default());
    let srv = server::serve_tcp(h.clone(), local()).unwrap();
    let mut c = Client::connect(srv.local_addr(), opts(Transport::Tcp, 1000)).unwrap();
    c.service_start("").unwrap();
    assert_eq!(c.last_serial(), 1);
    let ret = c.call(ECHO, &echo_args()).unwrap();
    assert_eq!(ret, Some(Variant::VariantArray(echo_args())));
    assert_eq!(c.last_timing().tries, 1);
    assert!(c.last_timing().t_reply_ns >= c.last_timing().t_sent_ns);
    let err = c.call(FunctionId(12345), &[]).unwrap_err();
    assert!(
        matches!(err, BcapError::Controller { function: FunctionId(12345), hresult } if hresult == Hresult::E_NOTIMPL),
        "{err}"
    );
    assert!(!err.is_link_lost());
    assert_eq!(h.count(ECHO), 1);
}

#[test]
fn udp_calls_round_trip() {
    let h = Arc::new(Counting::default());
    let srv = server::serve_udp(h.clone(), local()).unwrap();
    let mut c = Client::connect(srv.local_addr(), opts(Transport::Udp, 500)).unwrap();
    c.service_start("").unwrap();
    assert_eq!(
        c.call(ECHO, &echo_args()).unwrap(),
        Some(Variant::VariantArray(echo_args()))
    );
    assert_eq!(c.last_timing().tries, 1);
    assert_eq!(h.count(ECHO), 1);
}

#[test]
fn serials_wrap_from_65535_to_1() {
    let h = Arc::new(Counting::default());
    let srv = server::serve_tcp(h, local()).unwrap();
    let mut c = Client::connect(srv.local_addr(), opts(Transport::Tcp, 1000)).unwrap();
    c.set_last_serial(65534);
    c.service_start("").unwrap();
    assert_eq!(c.last_serial(), 65535);
    c.service_start("").unwrap();
    assert_eq!(c.last_serial(), 1, "0 is skipped");
}

/// A UDP relay between a client and a server that drops the first `drop_replies` replies and
/// records every request it forwards.
struct DroppingProxy {
    addr: SocketAddr,
    requests: Arc<Mutex<Vec<Frame>>>,
}

fn dropping_proxy(upstream: SocketAddr, drop_replies: usize) -> DroppingProxy {
    let front = UdpSocket::bind(local()).unwrap();
    let back = UdpSocket::bind(local()).unwrap();
    back.connect(upstream).unwrap();
    front
        .set_read_timeout(Some(Duration::from_millis(2)))
        .unwrap();
    back.set_read_timeout(Some(Duration::from_millis(2)))
        .unwrap();
    let addr = front.local_addr().unwrap();
    let requests = Arc::new(Mutex::new(Vec::new()));
    let log = requests.clone();
    std::thread::spawn(move || {
        let mut client: Option<SocketAddr> = None;
        let mut dropped = 0;
        let mut buf = [0u8; 2048];
        let mut idle = 0;
        // Ends on its own once the test is long gone (no traffic for ~2 s).
        while idle < 1000 {
            idle += 1;
            if let Ok((n, from)) = front.recv_from(&mut buf) {
                idle = 0;
                client = Some(from);
                if let Ok(f) = Frame::decode(&buf[..n]) {
                    log.lock().unwrap().push(f);
                }
                let _ = back.send(&buf[..n]);
            }
            if let Ok(n) = back.recv(&mut buf) {
                idle = 0;
                if dropped < drop_replies {
                    dropped += 1;
                } else if let Some(c) = client {
                    let _ = front.send_to(&buf[..n], c);
                }
            }
        }
    });
    DroppingProxy { addr, requests }
}

#[test]
fn udp_dropped_reply_is_retried_and_the_server_runs_the_call_once() {
    let h = Arc::new(Counting::default());
    let srv = server::serve_udp(h.clone(), local()).unwrap();
    let proxy = dropping_proxy(srv.local_addr(), 1);
    let mut c = Client::connect(proxy.addr, opts(Transport::Udp, 60)).unwrap();
    c.set_last_serial(41);
    let ret = c.call(ECHO, &echo_args()).unwrap();
    assert_eq!(ret, Some(Variant::VariantArray(echo_args())));
    assert_eq!(c.last_timing().tries, 2);
    assert_eq!(h.count(ECHO), 1, "the retry was answered from the cache");
    let reqs = proxy.requests.lock().unwrap().clone();
    assert_eq!(reqs.len(), 2);
    assert_eq!((reqs[0].serial, reqs[0].retry), (42, 0));
    assert_eq!(
        (reqs[1].serial, reqs[1].retry),
        (43, 42),
        "new serial, retry names the first"
    );
    assert_eq!(c.last_serial(), 43);
    // A fresh call afterwards runs again.
    c.call(ECHO, &[]).unwrap();
    assert_eq!(h.count(ECHO), 2);
}

#[test]
fn udp_oversized_request_is_refused_locally() {
    let h = Arc::new(Counting::default());
    let srv = server::serve_udp(h.clone(), local()).unwrap();
    let proxy = dropping_proxy(srv.local_addr(), 0);
    let mut c = Client::connect(proxy.addr, opts(Transport::Udp, 200)).unwrap();
    let big = Variant::Bstr("x".repeat(300)); // 600 bytes of UTF-16
    let err = c.call(ECHO, std::slice::from_ref(&big)).unwrap_err();
    assert!(
        matches!(err, BcapError::TooMuchData { limit: 503, .. }),
        "{err}"
    );
    assert_eq!(err.hresult(), Some(Hresult::E_TOO_MUCH_DATA));
    // A small request after it, answered, went through the same proxy: had the big one been
    // sent, the proxy would have logged it first.
    assert!(c.call(ECHO, &["y".into()]).is_ok());
    assert_eq!(
        proxy.requests.lock().unwrap().len(),
        1,
        "the oversized request was sent"
    );
    assert_eq!(h.count(ECHO), 1);
    // The same request fits TCP.
    let tsrv = server::serve_tcp(h.clone(), local()).unwrap();
    let mut t = Client::connect(tsrv.local_addr(), opts(Transport::Tcp, 1000)).unwrap();
    assert!(t.call(ECHO, &[big]).is_ok());
}

#[test]
fn udp_no_reply_times_out_after_every_try_with_fresh_serials() {
    let silent = UdpSocket::bind(local()).unwrap();
    silent
        .set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let mut o = opts(Transport::Udp, 20);
    o.udp_tries = 3;
    let mut c = Client::connect(silent.local_addr().unwrap(), o).unwrap();
    let err = c.call(FunctionId::SERVICE_START, &["".into()]).unwrap_err();
    assert!(matches!(err, BcapError::Timeout { tries: 3, .. }), "{err}");
    assert!(err.is_link_lost());
    let mut seen = Vec::new();
    let mut buf = [0u8; 600];
    while let Ok((n, _)) = silent.recv_from(&mut buf) {
        let f = Frame::decode(&buf[..n]).unwrap();
        seen.push((f.serial, f.retry));
        if seen.len() == 3 {
            break;
        }
    }
    assert_eq!(seen, vec![(1, 0), (2, 1), (3, 1)]);
}

#[test]
fn tries_are_clamped_to_seven() {
    let silent = UdpSocket::bind(local()).unwrap();
    let mut o = opts(Transport::Udp, 1);
    o.udp_tries = 50;
    let c = Client::connect(silent.local_addr().unwrap(), o).unwrap();
    assert_eq!(c.options().udp_tries, 7);
}

/// A raw TCP "controller" that answers the first request with the given packets.
fn raw_tcp_server(replies: impl FnOnce(u16) -> Vec<Vec<u8>> + Send + 'static) -> SocketAddr {
    let l = TcpListener::bind(local()).unwrap();
    let addr = l.local_addr().unwrap();
    std::thread::spawn(move || {
        let (mut s, _) = l.accept().unwrap();
        let mut buf = [0u8; 256];
        let n = s.read(&mut buf).unwrap();
        let req = Frame::decode(&buf[..n]).unwrap();
        // Each packet in its own segment: the client must reassemble nothing across them.
        for r in replies(req.serial) {
            s.write_all(&r).unwrap();
            std::thread::sleep(Duration::from_millis(5));
        }
        // Open until the client hangs up (or sends again): a close now would race its reads.
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let _ = s.read(&mut buf);
    });
    addr
}

#[test]
fn keepalives_and_stale_serials_are_skipped() {
    let addr = raw_tcp_server(|serial| {
        let mut out = Vec::new();
        // Keep-alives for the running call, a late reply to an older call, then the answer,
        // the last split across two writes.
        out.push(encode_packet(serial, 0, Hresult::S_EXECUTING.0, &[]).unwrap());
        out.push(encode_packet(serial.wrapping_sub(1), 0, 0, &[Variant::I4(666)]).unwrap());
        out.push(encode_packet(serial, 0, Hresult::S_EXECUTING.0, &[]).unwrap());
        let answer = encode_packet(serial, 0, 0, &[Variant::I4(7)]).unwrap();
        out.push(answer[..9].to_vec());
        out.push(answer[9..].to_vec());
        out
    });
    let mut c = Client::connect(addr, opts(Transport::Tcp, 200)).unwrap();
    let v = c.call(FunctionId::ROBOT_EXECUTE, &[]).unwrap();
    assert_eq!(v, Some(Variant::I4(7)));
}

#[test]
fn tcp_timeout_is_typed_and_a_garbled_reply_breaks_the_stream() {
    let addr = raw_tcp_server(|_| vec![]);
    let mut c = Client::connect(addr, opts(Transport::Tcp, 30)).unwrap();
    let err = c.call(FunctionId::SERVICE_START, &["".into()]).unwrap_err();
    assert!(matches!(err, BcapError::Timeout { tries: 1, .. }), "{err}");
    assert_eq!(err.hresult(), Some(Hresult::E_TIMEOUT));

    let addr = raw_tcp_server(|_| vec![vec![0x55; 20]]);
    let mut c = Client::connect(addr, opts(Transport::Tcp, 200)).unwrap();
    let err = c.call(FunctionId::SERVICE_START, &["".into()]).unwrap_err();
    assert!(matches!(err, BcapError::BadReply { .. }), "{err}");
    assert!(c.is_broken());
    let err = c.call(FunctionId::SERVICE_START, &["".into()]).unwrap_err();
    assert!(matches!(err, BcapError::Broken { .. }), "{err}");
}

fn read_reply(s: &mut std::net::TcpStream) -> Option<Frame> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 256];
    loop {
        if let Ok(Some(len)) = dynreg_bcap::packet_length(&buf, 1 << 20)
            && buf.len() >= len
        {
            return Frame::decode(&buf[..len]).ok();
        }
        match s.read(&mut chunk) {
            Ok(0) | Err(_) => return None,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
        }
    }
}

#[test]
fn garbage_gets_invalidpacket_and_the_server_keeps_serving() {
    let h = Arc::new(Counting::default());
    let srv = server::serve_tcp(h.clone(), local()).unwrap();
    let mut good = Client::connect(srv.local_addr(), opts(Transport::Tcp, 1000)).unwrap();
    good.service_start("").unwrap();

    // Intact framing, malformed content (a VARIANT with an unknown type): answered, and the
    // same connection goes on.
    let mut raw = std::net::TcpStream::connect(srv.local_addr()).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut bad = encode_packet(77, 0, ECHO.0, &[Variant::I4(1)]).unwrap();
    bad[19] = 0x63; // vt → 0x63
    raw.write_all(&bad).unwrap();
    let r = read_reply(&mut raw).unwrap();
    assert_eq!((r.serial, r.hresult()), (77, Hresult::E_INVALIDPACKET));
    assert!(r.args.is_empty());
    raw.write_all(&encode_packet(78, 0, ECHO.0, &[]).unwrap())
        .unwrap();
    let r = read_reply(&mut raw).unwrap();
    assert_eq!((r.serial, r.hresult()), (78, Hresult::S_OK));

    // Lost framing: answered once, then that connection (only) is closed.
    raw.write_all(b"GET / HTTP/1.0\r\n\r\n").unwrap();
    let r = read_reply(&mut raw).unwrap();
    assert_eq!(r.hresult(), Hresult::E_INVALIDPACKET);
    assert!(
        read_reply(&mut raw).is_none(),
        "closed after losing the framing"
    );
    assert_eq!(*h.invalid.lock().unwrap(), 2);

    // The other client never noticed.
    assert_eq!(
        good.call(ECHO, &echo_args()).unwrap(),
        Some(Variant::VariantArray(echo_args()))
    );

    // UDP: a garbage datagram gets E_INVALIDPACKET; the server goes on.
    let usrv = server::serve_udp(h.clone(), local()).unwrap();
    let sock = UdpSocket::bind(local()).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    sock.send_to(
        &[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17],
        usrv.local_addr(),
    )
    .unwrap();
    let mut buf = [0u8; 600];
    let n = sock.recv(&mut buf).unwrap();
    assert_eq!(
        Frame::decode(&buf[..n]).unwrap().hresult(),
        Hresult::E_INVALIDPACKET
    );
    let mut u = Client::connect(usrv.local_addr(), opts(Transport::Udp, 500)).unwrap();
    u.service_start("").unwrap();
}

#[test]
fn a_stopped_server_is_a_lost_link() {
    let h = Arc::new(Counting::default());
    let srv = server::serve_tcp(h, local()).unwrap();
    let mut c = Client::connect(srv.local_addr(), opts(Transport::Tcp, 300)).unwrap();
    c.service_start("").unwrap();
    srv.stop();
    let err = c.service_start("").unwrap_err();
    assert!(err.is_link_lost(), "{err}");
}
