//! What one output command costs in b-CAP: encoding the pose request and reading a pose
//! reply, owned (a `Variant` built, the reply decoded into `Variant`s and read by
//! `as_f64_vec`: what the links did) against borrowed (`Arg`, `encode_packet_into`,
//! `FrameView` and `f64_prefix`: what they do now), and the whole put + get call over
//! loopback TCP against the server core. `*_cpu` groups count this thread's CPU time only
//! (not the server's, not waits for a core).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use criterion::measurement::Measurement;
use criterion::{BenchmarkGroup, Criterion, criterion_group, criterion_main};
use dynreg_bcap::server::{self, Handler, Reply};
use dynreg_bcap::{
    Arg, Client, ClientOptions, Frame, FrameView, FunctionId, Handle, Hresult, Transport, Variant,
    encode_packet, encode_packet_into,
};
use dynreg_testkit::cpu::ThreadCpuTime;
use std::hint::black_box;

const POSE: [f64; 7] = [700.0, 1.5, 500.0, 180.0, -0.5, 12.0, 5.0];

struct Rc8Like;

impl Handler for Rc8Like {
    type Session = ();
    fn open_session(&self, _: SocketAddr, _: Transport) {}
    fn call(&self, _: &mut (), f: FunctionId, _: &[Variant]) -> Reply {
        match f {
            FunctionId::VARIABLE_PUT_VALUE => Reply::done(),
            FunctionId::VARIABLE_GET_VALUE => Reply::value(Variant::R8Array(POSE.to_vec())),
            _ => Reply::error(Hresult::E_NOTIMPL),
        }
    }
}

fn codec<M: Measurement>(g: &mut BenchmarkGroup<'_, M>) {
    let reply = encode_packet(9, 0, 0, &[Variant::R8Array(POSE.to_vec())]).unwrap();
    g.bench_function("encode_owned", |b| {
        b.iter(|| {
            let args = [Variant::I4(3), Variant::R8Array(black_box(&POSE).to_vec())];
            encode_packet(9, 0, FunctionId::VARIABLE_PUT_VALUE.0, &args).unwrap()
        })
    });
    let mut buf = Vec::new();
    g.bench_function("encode_borrowed", |b| {
        b.iter(|| {
            let args = [Arg::I4(3), Arg::R8Array(black_box(&POSE))];
            encode_packet_into(&mut buf, 9, 0, FunctionId::VARIABLE_PUT_VALUE.0, &args).unwrap();
            buf.len()
        })
    });
    g.bench_function("decode_owned", |b| {
        b.iter(|| {
            let f = Frame::decode(black_box(&reply)).unwrap();
            f.args[0].as_f64_vec().unwrap()[6]
        })
    });
    g.bench_function("decode_borrowed", |b| {
        b.iter(|| {
            let f = FrameView::decode(black_box(&reply)).unwrap();
            f.first.unwrap().f64_prefix::<8>().unwrap().0[6]
        })
    });
}

fn calls<M: Measurement>(g: &mut BenchmarkGroup<'_, M>, c: &mut Client) {
    g.bench_function("put_get_tcp_owned", |b| {
        b.iter(|| {
            c.variable_put_value(Handle(1), Variant::R8Array(POSE.to_vec()))
                .unwrap();
            c.variable_get_value(Handle(2))
                .unwrap()
                .as_f64_vec()
                .unwrap()[6]
        })
    });
    g.bench_function("put_get_tcp_borrowed", |b| {
        b.iter(|| {
            c.variable_put_r8_array(Handle(1), &POSE).unwrap();
            c.variable_get_value_view(Handle(2))
                .unwrap()
                .f64_prefix::<8>()
                .unwrap()
                .0[6]
        })
    });
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("per_command");
    codec(&mut g);
    g.finish();
    let mut cpu = Criterion::default()
        .with_measurement(ThreadCpuTime)
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    let mut g = cpu.benchmark_group("per_command_cpu");
    codec(&mut g);
    let srv = server::serve_tcp(Arc::new(Rc8Like), "127.0.0.1:0".parse().unwrap()).unwrap();
    let opts = ClientOptions {
        timeout: Duration::from_secs(2),
        ..ClientOptions::default()
    };
    let mut client = Client::connect(srv.local_addr(), opts).unwrap();
    calls(&mut g, &mut client);
    g.finish();
    srv.stop();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(500));
    targets = bench
}
criterion_main!(benches);
