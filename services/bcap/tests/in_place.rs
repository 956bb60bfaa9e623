//! The in-place encoding and the borrowed reply: the same bytes as before for the same call,
//! and a client's per-command calls allocate nothing once warm (TCP and UDP, against the
//! server core; the counting allocator counts the calling thread only, not the server's).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use dynreg_bcap::server::{self, Handler, Reply};
use dynreg_bcap::{
    Arg, Client, ClientOptions, FunctionId, Handle, Hresult, Transport, Variant, VariantView,
    encode_packet, encode_packet_into,
};
use dynreg_testkit::alloc::{Counting, allocations};
use proptest::prelude::*;

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The packet encoder as it was at 443263d (a `Vec` of lengths, a new `Vec` per packet):
/// the reference the in-place encoder must match byte for byte.
fn encode_packet_before(serial: u16, retry: u16, code: i32, args: &[Variant]) -> Vec<u8> {
    let mut total: u64 = 16;
    let mut lens = Vec::with_capacity(args.len());
    for a in args {
        let l = a.encoded_len().unwrap();
        lens.push(l);
        total += 4 + l as u64;
    }
    let mut out = Vec::with_capacity(total as usize);
    out.push(0x01);
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&serial.to_le_bytes());
    out.extend_from_slice(&retry.to_le_bytes());
    out.extend_from_slice(&code.to_le_bytes());
    out.extend_from_slice(&(args.len() as u16).to_le_bytes());
    for (a, l) in args.iter().zip(lens) {
        out.extend_from_slice(&(l as u32).to_le_bytes());
        a.encode_into(&mut out).unwrap();
    }
    out.push(0x04);
    out
}

proptest! {
    /// The output's two per-command calls, borrowed, against the owned ones as before.
    #[test]
    fn borrowed_pose_calls_encode_the_bytes_they_did(
        serial in 1u16..,
        retry in any::<u16>(),
        handle in any::<u32>(),
        pose in proptest::collection::vec(any::<f64>(), 0..10),
        command in "[a-zA-Z@_ ]{0,12}",
    ) {
        let mut buf = Vec::new();
        // Variable_PutValue(h, VT_ARRAY|VT_R8).
        let code = FunctionId::VARIABLE_PUT_VALUE.0;
        let before = encode_packet_before(
            serial, retry, code, &[Variant::I4(handle as i32), Variant::R8Array(pose.clone())]);
        encode_packet_into(&mut buf, serial, retry, code, &[Arg::I4(handle as i32), Arg::R8Array(&pose)]).unwrap();
        prop_assert_eq!(&buf, &before);
        prop_assert_eq!(&encode_packet(serial, retry, code, &[Variant::I4(handle as i32), Variant::R8Array(pose.clone())]).unwrap(), &before);
        // Robot_Execute(h, command, VT_ARRAY|VT_R8) with a UI4 handle.
        let code = FunctionId::ROBOT_EXECUTE.0;
        let before = encode_packet_before(serial, retry, code, &[
            Variant::Ui4(handle), Variant::Bstr(command.clone()), Variant::R8Array(pose.clone())]);
        encode_packet_into(&mut buf, serial, retry, code, &[
            Arg::Ui4(handle), Arg::Bstr(&command), Arg::R8Array(&pose)]).unwrap();
        prop_assert_eq!(&buf, &before);
    }
}

#[test]
fn any_owned_call_encodes_the_bytes_it_did() {
    let calls: Vec<(i32, Vec<Variant>)> = vec![
        (1, vec![]),
        (
            3,
            vec![
                "".into(),
                "CaoProv.DENSO.VRC".into(),
                "localhost".into(),
                "".into(),
            ],
        ),
        (
            64,
            vec![
                Variant::I4(2),
                "slvMove".into(),
                Variant::VariantArray(vec![
                    Variant::R8Array(vec![1.0; 7]),
                    Variant::BoolArray(vec![true]),
                ]),
            ],
        ),
        (
            -1,
            vec![
                Variant::BstrArray(vec!["a".into(), "ü".into()]),
                Variant::Ui1Array(vec![9]),
            ],
        ),
    ];
    let mut buf = vec![0xAA; 3]; // cleared by the in-place encoder
    for (code, args) in &calls {
        let before = encode_packet_before(5, 2, *code, args);
        assert_eq!(encode_packet(5, 2, *code, args).unwrap(), before);
        encode_packet_into(&mut buf, 5, 2, *code, args).unwrap();
        assert_eq!(buf, before);
    }
}

/// Answers like a controller: S_OK to a put, an R8 pose to a get, `[P, J]` to slvMove.
struct Rc8Like;

impl Handler for Rc8Like {
    type Session = ();
    fn open_session(&self, _: SocketAddr, _: Transport) {}
    fn call(&self, _: &mut (), f: FunctionId, args: &[Variant]) -> Reply {
        match f {
            FunctionId::VARIABLE_PUT_VALUE => Reply::done(),
            FunctionId::VARIABLE_GET_VALUE => Reply::value(Variant::R8Array(vec![
                700.0, 0.0, 500.0, 180.0, 0.0, 0.0, 5.0,
            ])),
            FunctionId::ROBOT_EXECUTE => match args.get(2) {
                Some(Variant::R8Array(p)) => Reply::value(Variant::VariantArray(vec![
                    Variant::R8Array(p.clone()),
                    Variant::R8Array(vec![0.0; 8]),
                ])),
                _ => Reply::error(Hresult::E_INVALIDARG),
            },
            _ => Reply::error(Hresult::E_NOTIMPL),
        }
    }
}

fn client(transport: Transport) -> (server::ServerHandle, Client) {
    let local: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let srv = match transport {
        Transport::Tcp => server::serve_tcp(Arc::new(Rc8Like), local),
        Transport::Udp => server::serve_udp(Arc::new(Rc8Like), local),
    }
    .unwrap();
    let opts = ClientOptions {
        transport,
        timeout: Duration::from_millis(2000),
        ..ClientOptions::default()
    };
    let c = Client::connect(srv.local_addr(), opts).unwrap();
    (srv, c)
}

/// One command's calls as the output makes them; returns what it read back.
fn command(c: &mut Client, k: usize, pose: &mut [f64; 7]) -> (f64, usize) {
    pose[0] = 700.0 + k as f64 * 1e-3;
    c.variable_put_r8_array(Handle(1), pose).unwrap();
    let (got, n) = c
        .variable_get_value_view(Handle(2))
        .unwrap()
        .f64_prefix::<8>()
        .unwrap();
    assert_eq!((got[0], n), (700.0, 7));
    let reply = c
        .robot_execute_view(Handle(3), "slvMove", Arg::R8Array(pose))
        .unwrap();
    let mut parts = reply.elements();
    let (p, np) = parts.next().unwrap().f64_prefix::<8>().unwrap();
    let (_, nj) = parts.next().unwrap().f64_prefix::<8>().unwrap();
    assert!(matches!(reply, VariantView::VariantArray { count: 2, .. }));
    (p[0], np + nj)
}

#[test]
fn the_per_command_calls_allocate_nothing_once_warm() {
    for transport in [Transport::Tcp, Transport::Udp] {
        let (srv, mut c) = client(transport);
        let mut pose = [700.0, 0.0, 500.0, 180.0, 0.0, 0.0, 5.0];
        for k in 0..50 {
            command(&mut c, k, &mut pose);
        }
        let before = allocations();
        let mut sum = 0.0;
        for k in 50..550 {
            let (x, n) = command(&mut c, k, &mut pose);
            assert_eq!(n, 15);
            sum += x - 700.0;
        }
        let allocated = allocations() - before;
        assert!(sum > 0.0, "the slvMove replies echo the poses sent");
        assert_eq!(
            allocated, 0,
            "{transport:?}: 500 commands allocated {allocated} times"
        );
        // The owned calls still work on the same client, and read the same values.
        let v = c.variable_get_value(Handle(2)).unwrap();
        assert_eq!(v.as_f64_vec().unwrap()[6], 5.0);
        srv.stop();
    }
}
