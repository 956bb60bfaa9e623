//! The TCP side with real loopback sockets and a mock clock: a client that never reads
//! loses frames, then its connection, while another keeps receiving every frame; a client
//! that sends garbage is dropped with the reason; the client limit holds. Nothing here may
//! block: a write that waited for a reader would hang the test.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};

use dynreg_igtl::clients::{Clients, DropReason, Limits, Polled};
use dynreg_igtl::frame::Frame;
use dynreg_igtl::wire::{Content, DecodeError, DeviceName, Message, Name, decode, encode};

const MS: u64 = 1_000_000;

fn limits() -> Limits {
    Limits {
        max_clients: 2,
        queue_bytes: 16 * 1024,
        stall_timeout_ns: 2000 * MS,
        max_body: 1 << 16,
    }
}

fn server() -> (Clients, SocketAddr) {
    let clients = Clients::bind("127.0.0.1:0".parse().unwrap(), limits()).unwrap();
    let address = clients.local_addr().unwrap();
    (clients, address)
}

/// Polls until `n` clients are connected (the kernel completes connects asynchronously).
fn accept(clients: &mut Clients, n: usize, now: u64) -> Polled {
    let mut all = Polled::default();
    for _ in 0..10_000 {
        let mut polled = Polled::default();
        clients.poll(now, &mut polled);
        all.accepted.extend(polled.accepted);
        all.dropped.extend(polled.dropped);
        if clients.len() >= n {
            break;
        }
        std::thread::yield_now();
    }
    all
}

fn frame(i: u32) -> Frame {
    // 4 KiB frames fill socket buffers quickly.
    Frame::encode(&Message {
        version: 2,
        device: DeviceName::new("Bulk").unwrap(),
        timestamp: 0,
        message_id: i,
        content: Content::Other {
            type_name: Name::new("BULK").unwrap(),
            content: vec![7u8; 4096],
        },
    })
    .unwrap()
}

/// A message of header version 2 from the client's side (a `GET_STATUS`, no content).
fn version_2_hello() -> Vec<u8> {
    encode(&Message {
        version: 2,
        device: DeviceName::new("Client").unwrap(),
        timestamp: 0,
        message_id: 1,
        content: Content::Other {
            type_name: Name::new("GET_STATUS").unwrap(),
            content: Vec::new(),
        },
    })
    .unwrap()
}

/// `stream` says it speaks version 2; polls until the server has read it.
fn speak_version_2(clients: &mut Clients, stream: &mut TcpStream, accepted: &Polled) {
    let me = stream.local_addr().unwrap();
    let id = accepted
        .accepted
        .iter()
        .find(|(_, peer)| *peer == me)
        .expect("accepted")
        .0;
    stream.write_all(&version_2_hello()).unwrap();
    for _ in 0..100_000 {
        clients.poll(0, &mut Polled::default());
        if clients.version_of(id) == Some(2) {
            return;
        }
        std::thread::yield_now();
    }
    panic!("the server never read the client's version 2 message");
}

/// Reads what `stream` has until `n` whole messages came.
fn read_messages(clients: &mut Clients, stream: &mut TcpStream, n: usize) -> Vec<Message> {
    let mut inbox = Vec::new();
    let mut got = Vec::new();
    for _ in 0..100_000 {
        clients.flush(0, &mut Vec::new());
        let mut buf = [0u8; 65536];
        while let Ok(k) = stream.read(&mut buf) {
            if k == 0 {
                break;
            }
            inbox.extend_from_slice(&buf[..k]);
        }
        while let Ok((m, used)) = decode(&inbox, 1 << 16) {
            got.push(m);
            inbox.drain(..used);
        }
        if got.len() >= n {
            return got;
        }
        std::thread::yield_now();
    }
    panic!("{} of {n} messages arrived", got.len());
}

#[test]
fn a_client_gets_header_version_1_until_it_sends_version_2() {
    let (mut clients, address) = server();
    let mut old = TcpStream::connect(address).unwrap();
    let mut new = TcpStream::connect(address).unwrap();
    old.set_nonblocking(true).unwrap();
    new.set_nonblocking(true).unwrap();
    let accepted = accept(&mut clients, 2, 0);
    let id_of = |s: &TcpStream| {
        let me = s.local_addr().unwrap();
        accepted.accepted.iter().find(|(_, p)| *p == me).unwrap().0
    };
    assert_eq!(clients.version_of(id_of(&old)), Some(1));
    assert_eq!(clients.version_of(id_of(&new)), Some(1));

    // Both start on version 1: no extended header, no message id.
    clients.broadcast(&frame(7));
    for stream in [&mut old, &mut new] {
        let got = read_messages(&mut clients, stream, 1);
        assert_eq!((got[0].version, got[0].message_id), (1, 0));
    }

    // One says version 2: it gets version 2 with the ids; the other stays on version 1.
    speak_version_2(&mut clients, &mut new, &accepted);
    assert_eq!(clients.version_of(id_of(&old)), Some(1));
    clients.broadcast(&frame(8));
    clients.send_to(id_of(&new), &frame(9));
    let got = read_messages(&mut clients, &mut new, 2);
    assert_eq!(
        got.iter()
            .map(|m| (m.version, m.message_id))
            .collect::<Vec<_>>(),
        [(2, 8), (2, 9)]
    );
    let got = read_messages(&mut clients, &mut old, 1);
    assert_eq!((got[0].version, got[0].message_id), (1, 0));
    // The content is the same either way.
    assert_eq!(got[0].content, frame_content());
}

fn frame_content() -> Content {
    Content::Other {
        type_name: Name::new("BULK").unwrap(),
        content: vec![7u8; 4096],
    }
}

#[test]
fn a_client_that_never_reads_loses_frames_then_its_connection_and_stalls_nobody() {
    let (mut clients, address) = server();
    let _silent = TcpStream::connect(address).unwrap();
    let mut reader = TcpStream::connect(address).unwrap();
    reader.set_nonblocking(true).unwrap();
    let accepted = accept(&mut clients, 2, 0);
    // The reader speaks header version 2, so it gets the message ids it checks below.
    speak_version_2(&mut clients, &mut reader, &accepted);
    let mut inbox = Vec::new();
    let mut got = Vec::new();
    let mut dropped = Vec::new();
    let mut now = 0;
    // Far more than the silent client's socket buffers and queue hold.
    for i in 0..8000u32 {
        now = u64::from(i) * MS;
        clients.broadcast(&frame(i));
        clients.flush(now, &mut dropped);
        let mut buf = [0u8; 65536];
        while let Ok(n) = reader.read(&mut buf) {
            if n == 0 {
                break;
            }
            inbox.extend_from_slice(&buf[..n]);
        }
        while let Ok((m, used)) = decode(&inbox, 1 << 16) {
            got.push(m.message_id);
            inbox.drain(..used);
        }
    }
    assert!(
        clients.counters().dropped_frames > 0,
        "the silent client's queue overflowed"
    );
    assert_eq!(dropped.len(), 1, "{dropped:?}");
    assert!(
        matches!(dropped[0].2, DropReason::Stalled { .. }),
        "{:?}",
        dropped[0]
    );
    assert_eq!(clients.len(), 1);
    // The reading client lost nothing: every frame, in order, CRCs valid (decode checks).
    for _ in 0..1000 {
        clients.flush(now, &mut dropped);
        let mut buf = [0u8; 65536];
        while let Ok(n) = reader.read(&mut buf) {
            inbox.extend_from_slice(&buf[..n]);
            if n == 0 {
                break;
            }
        }
        while let Ok((m, used)) = decode(&inbox, 1 << 16) {
            got.push(m.message_id);
            inbox.drain(..used);
        }
        if got.len() == 8000 {
            break;
        }
        std::thread::yield_now();
    }
    assert_eq!(got, (0..8000).collect::<Vec<u32>>());
}

#[test]
fn garbage_drops_that_client_with_the_reason_and_the_limit_holds() {
    let (mut clients, address) = server();
    let mut a = TcpStream::connect(address).unwrap();
    let _b = TcpStream::connect(address).unwrap();
    accept(&mut clients, 2, 0);
    let _c = TcpStream::connect(address).unwrap();
    let mut too_many = None;
    for _ in 0..10_000 {
        let mut polled = Polled::default();
        clients.poll(0, &mut polled);
        if let Some(d) = polled.dropped.into_iter().next() {
            too_many = Some(d.2);
            break;
        }
        std::thread::yield_now();
    }
    assert_eq!(too_many, Some(DropReason::TooMany));
    let mut bytes = frame(1).for_version(2).to_vec();
    bytes[100] ^= 0xff;
    a.write_all(&bytes).unwrap();
    let mut reason = None;
    for _ in 0..10_000 {
        let mut polled = Polled::default();
        clients.poll(0, &mut polled);
        if let Some(d) = polled.dropped.into_iter().next() {
            reason = Some(d.2);
            break;
        }
        std::thread::yield_now();
    }
    let Some(DropReason::Garbage(DecodeError::Crc { .. })) = reason else {
        panic!("{reason:?}")
    };
    assert_eq!(clients.len(), 1);
}

#[test]
fn a_whole_message_it_cannot_read_is_skipped_and_the_client_stays() {
    let (mut clients, address) = server();
    let mut a = TcpStream::connect(address).unwrap();
    accept(&mut clients, 1, 0);
    // A STATUS whose message lacks its NUL, with a valid CRC; then a good message.
    let mut bad = encode(&Message {
        version: 1,
        device: DeviceName::new("Slicer").unwrap(),
        timestamp: 0,
        message_id: 0,
        content: Content::Other {
            type_name: Name::new("STATUS").unwrap(),
            content: vec![
                0, 1, 0, 0, 0, 0, 0, 0, 0, 0, b'x', 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                0, 0, 0, b'n', b'o',
            ],
        },
    })
    .unwrap();
    bad.extend_from_slice(frame(9).for_version(2));
    a.write_all(&bad).unwrap();
    let mut polled = Polled::default();
    for _ in 0..10_000 {
        clients.poll(0, &mut polled);
        if !polled.received.is_empty() {
            break;
        }
        std::thread::yield_now();
    }
    assert_eq!(polled.skipped.len(), 1, "{:?}", polled.skipped);
    assert_eq!(polled.skipped[0].1, DecodeError::StatusUnterminated);
    assert_eq!(polled.received.len(), 1);
    assert_eq!(polled.received[0].1.message_id, 9);
    assert!(polled.dropped.is_empty());
    assert_eq!(clients.len(), 1);
}
