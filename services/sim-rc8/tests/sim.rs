//! The simulated RC8 over real sockets: the functions a client uses, P0 and slave mode moving
//! the arm model, errors, UDP retries, concurrent clients.

use std::net::{SocketAddr, UdpSocket};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use dynreg_bcap::server::ServerHandle;
use dynreg_bcap::{
    BcapError, Client, ClientOptions, Frame, FunctionId, Handle, HandleType, Hresult, Transport,
    Variant,
};
use dynreg_config::CellConfig;
use dynreg_kinematics::denso::DensoP;
use dynreg_sim_rc8::{SimConfig, SimController};

fn cell() -> CellConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    CellConfig::load(&path).unwrap()
}

fn sim() -> SimController {
    SimController::new(SimConfig::from_cell(&cell())).unwrap()
}

fn local() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn client(srv: &ServerHandle, transport: Transport) -> Client {
    let opts = ClientOptions {
        transport,
        timeout: Duration::from_millis(1000),
        ..ClientOptions::default()
    };
    Client::connect(srv.local_addr(), opts).unwrap()
}

fn connect(c: &mut Client) -> Handle {
    c.service_start("").unwrap();
    c.controller_connect("", "CaoProv.DENSO.VRC", "localhost", "")
        .unwrap()
}

fn p_array(p: &DensoP) -> Vec<f64> {
    p.to_array().to_vec()
}

fn shifted(p: &DensoP, dx: f64, dy: f64, dz: f64) -> DensoP {
    DensoP {
        x_mm: p.x_mm + dx,
        y_mm: p.y_mm + dy,
        z_mm: p.z_mm + dz,
        ..*p
    }
}

fn dist_mm(a: &DensoP, b: &DensoP) -> f64 {
    ((a.x_mm - b.x_mm).powi(2) + (a.y_mm - b.y_mm).powi(2) + (a.z_mm - b.z_mm).powi(2)).sqrt()
}

fn p_of(v: &Variant) -> DensoP {
    let a = v.as_f64_vec().unwrap();
    DensoP {
        x_mm: a[0],
        y_mm: a[1],
        z_mm: a[2],
        rx_deg: a[3],
        ry_deg: a[4],
        rz_deg: a[5],
        fig: a[6] as i32,
    }
}

/// Polls `cond` every 10 ms for up to `limit`.
fn eventually(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    cond()
}

#[test]
fn p0_mode_moves_the_arm_toward_p0_and_current_position_follows() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hc = connect(&mut c);
    let hp0 = c.controller_get_variable(hc, "P0", "").unwrap();
    let hr = c.controller_get_robot(hc, "Arm", "").unwrap();
    let hcur = c.robot_get_variable(hr, "@CURRENT_POSITION", "").unwrap();

    let home = p_of(&c.variable_get_value(hcur).unwrap());
    assert!(matches!(c.variable_get_value(hcur).unwrap(), Variant::R8Array(ref v) if v.len() == 7));
    // P0 starts at the home pose (f32, as DENSO's P variables), so nothing moves.
    let p0 = c.variable_get_value(hp0).unwrap();
    assert!(matches!(p0, Variant::R4Array(ref v) if v.len() == 7));
    assert!(dist_mm(&p_of(&p0), &home) < 1e-3);

    let target = shifted(&home, 20.0, -10.0, 15.0);
    c.variable_put_value(hp0, Variant::R8Array(p_array(&target)))
        .unwrap();
    // Not there at once: servo delay and speed limits.
    let early = p_of(&c.variable_get_value(hcur).unwrap());
    assert!(dist_mm(&early, &target) > 5.0, "{early:?}");
    assert!(eventually(Duration::from_secs(3), || {
        dist_mm(&p_of(&c.variable_get_value(hcur).unwrap()), &target) < 0.01
    }));
    let reached = sim.current_p();
    assert!((reached.rx_deg - target.rx_deg).abs() < 1e-3);

    // A new P0 value (as an R4 array, with UI4 handles as DENSO's ROS driver sends them).
    let target2 = shifted(&home, -15.0, 5.0, 0.0);
    let r4: Vec<f32> = p_array(&target2).iter().map(|&x| x as f32).collect();
    c.call(
        FunctionId::VARIABLE_PUT_VALUE,
        &[Variant::Ui4(hp0.0), Variant::R4Array(r4)],
    )
    .unwrap();
    assert!(eventually(Duration::from_secs(3), || dist_mm(
        &sim.current_p(),
        &target2
    ) < 0.01));

    // And as a VARIANT array mixing floats and an integer FIG (DENSO's Python client).
    let target3 = shifted(&home, 0.0, 0.0, -10.0);
    let mut mixed: Vec<Variant> = p_array(&target3)[..6]
        .iter()
        .map(|&x| Variant::R8(x))
        .collect();
    mixed.push(Variant::I4(target3.fig));
    c.variable_put_value(hp0, Variant::VariantArray(mixed))
        .unwrap();
    assert!(eventually(Duration::from_secs(3), || dist_mm(
        &sim.current_p(),
        &target3
    ) < 0.01));
}

#[test]
fn an_unreachable_p0_is_refused_and_the_arm_stays() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hc = connect(&mut c);
    let hp0 = c.controller_get_variable(hc, "P0", "").unwrap();
    let before = c.variable_get_value(hp0).unwrap();
    let far = DensoP {
        x_mm: 5000.0,
        y_mm: 0.0,
        z_mm: 0.0,
        rx_deg: 180.0,
        ry_deg: 0.0,
        rz_deg: 0.0,
        fig: -1,
    };
    let err = c
        .variable_put_value(hp0, Variant::R8Array(p_array(&far)))
        .unwrap_err();
    assert!(
        matches!(err, BcapError::Controller { hresult, .. } if hresult == Hresult::E_INVALIDARG),
        "{err}"
    );
    assert_eq!(c.variable_get_value(hp0).unwrap(), before, "P0 unchanged");
    // Not a P value at all.
    assert!(
        c.variable_put_value(hp0, Variant::Bstr("x".into()))
            .is_err()
    );
    assert!(
        c.variable_put_value(hp0, Variant::R8Array(vec![f64::NAN; 7]))
            .is_err()
    );
    // Ten controller cycles later the arm has not moved (nor been told to).
    let (q0, goal0, cycles0) = (sim.joints(), sim.goal_joints(), sim.cycles());
    assert!(
        eventually(Duration::from_secs(5), || sim.cycles() >= cycles0 + 10),
        "the controller stopped cycling"
    );
    assert_eq!(sim.goal_joints(), goal0);
    assert_eq!(sim.joints(), q0);
}

fn slave_setup(c: &mut Client, mode: i32, recv_format: i32) -> Handle {
    let hc = connect(c);
    let hr = c.controller_get_robot(hc, "Arm", "").unwrap();
    c.robot_execute(hr, "Motor", Variant::I4Array(vec![1, 0]))
        .unwrap();
    c.robot_execute(hr, "slvSendFormat", Variant::I4(0))
        .unwrap();
    c.robot_execute(hr, "slvRecvFormat", Variant::I4(recv_format))
        .unwrap();
    c.robot_execute(hr, "TakeArm", Variant::I4Array(vec![0, 1]))
        .unwrap();
    c.robot_execute(hr, "slvChangeMode", Variant::I4(mode))
        .unwrap();
    assert_eq!(
        c.robot_execute(hr, "slvGetMode", Variant::Empty).unwrap(),
        Variant::I4(mode)
    );
    hr
}

#[test]
fn slave_mode_p_targets_every_8_ms_converge_and_replies_follow_recv_format() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hr = slave_setup(&mut c, 0x201, 0x14); // P values; reply P + J + timestamp
    let home = sim.current_p();
    let target = shifted(&home, 30.0, 0.0, -20.0);
    // Streamed every cycle (8 ms) until the reply reports the arm at the target.
    let reached = |reply: &Variant| match reply {
        Variant::VariantArray(parts) => matches!(
            parts.first(),
            Some(p @ Variant::R8Array(v)) if v.len() == 7 && dist_mm(&p_of(p), &target) < 0.01
        ),
        _ => false,
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut last;
    loop {
        last = c
            .robot_execute(hr, "slvMove", Variant::R8Array(p_array(&target)))
            .unwrap();
        if reached(&last) {
            break;
        }
        assert!(Instant::now() < deadline, "never at the target: {last:?}");
        std::thread::sleep(Duration::from_millis(8));
    }
    let Variant::VariantArray(parts) = &last else {
        panic!("expected a VARIANT array, found {last:?}")
    };
    assert_eq!(parts.len(), 3);
    assert!(matches!(&parts[0], Variant::R8Array(v) if v.len() == 7));
    assert!(matches!(&parts[1], Variant::R8Array(v) if v.len() == 8));
    assert!(matches!(&parts[2], Variant::I4(_)));
    let reported = p_of(&parts[0]);
    assert!(
        dist_mm(&reported, &target) < 0.01,
        "{reported:?} vs {target:?}"
    );
    // The controller's cycles moved it there.
    assert!(sim.cycles() > 0);
    // Leave slave mode, give the arm back.
    c.robot_execute(hr, "slvChangeMode", Variant::I4(0))
        .unwrap();
    c.robot_execute(hr, "GiveArm", Variant::Empty).unwrap();
    assert_eq!(sim.slave_mode(), 0);
    let err = c
        .robot_execute(hr, "slvMove", Variant::R8Array(p_array(&target)))
        .unwrap_err();
    assert_eq!(err.hresult(), Some(Hresult::E_ACCESSDENIED));
}

#[test]
fn slave_mode_j_targets_and_a_bare_r8_reply() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hr = slave_setup(&mut c, 0x102, 2); // async, J values; reply J only
    let mut j: Vec<f64> = sim.joints().iter().map(|q| q.to_degrees()).collect();
    j[0] += 3.0;
    j[5] -= 4.0;
    // Streamed every 4 ms until the reply reports the arm at the target.
    let reached = |reply: &Variant| match reply {
        Variant::R8Array(got) => got.len() >= 6 && (0..6).all(|i| (got[i] - j[i]).abs() < 1e-6),
        _ => false,
    };
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut reply;
    loop {
        reply = c
            .robot_execute(hr, "slvMove", Variant::R8Array(j.clone()))
            .unwrap(); // 6 values: zero-padded to 8
        if reached(&reply) {
            break;
        }
        assert!(Instant::now() < deadline, "never at the target: {reply:?}");
        std::thread::sleep(Duration::from_millis(4));
    }
    let Variant::R8Array(got) = reply else {
        panic!("{reply:?}")
    };
    assert_eq!(got.len(), 8);
    for i in 0..6 {
        assert!(
            (got[i] - j[i]).abs() < 1e-6,
            "J{}: {} vs {}",
            i + 1,
            got[i],
            j[i]
        );
    }
}

#[test]
fn synchronous_slave_mode_refuses_a_second_target_in_one_cycle() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hr = slave_setup(&mut c, 0x001, 1);
    let p = p_array(&sim.current_p());
    // Back to back: the second lands in the same cycle (well within 8 ms) at least once.
    let mut buf_full = 0;
    for _ in 0..20 {
        match c.robot_execute(hr, "slvMove", Variant::R8Array(p.clone())) {
            Ok(_) => {}
            Err(e) if e.hresult() == Some(Hresult::E_BUF_FULL) => buf_full += 1,
            Err(e) => panic!("{e}"),
        }
    }
    assert!(buf_full > 0);
    assert_ne!(sim.slave_mode(), 0, "E_BUF_FULL does not end slave mode");
}

#[test]
fn slave_mode_ends_on_a_refused_target_or_when_forced() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hr = slave_setup(&mut c, 0x202, 2);
    // J1 beyond its ±170° limit.
    let bad = vec![200.0, 30.0, 125.0, 0.0, 25.0, 0.0, 0.0, 0.0];
    let err = c
        .robot_execute(hr, "slvMove", Variant::R8Array(bad))
        .unwrap_err();
    assert_eq!(err.hresult(), Some(Hresult::E_INVALIDARG));
    assert_eq!(sim.slave_mode(), 0);
    assert_eq!(
        c.robot_execute(hr, "slvGetMode", Variant::Empty).unwrap(),
        Variant::I4(0)
    );
    // Re-entry works.
    c.robot_execute(hr, "slvChangeMode", Variant::I4(0x202))
        .unwrap();
    let j: Vec<f64> = sim.joints().iter().map(|q| q.to_degrees()).collect();
    c.robot_execute(hr, "slvMove", Variant::R8Array(j.clone()))
        .unwrap();
    sim.force_leave_slave_mode();
    assert!(c.robot_execute(hr, "slvMove", Variant::R8Array(j)).is_err());
    // Errors are visible through Controller_Execute.
    let hc2 = {
        let mut c2 = client(&srv, Transport::Tcp);
        let h = connect(&mut c2);
        let n = c2
            .controller_execute(h, "GetCurErrorCount", Variant::Empty)
            .unwrap();
        assert_eq!(n, Variant::I4(2));
        c2.controller_execute(h, "ClearError", Variant::Empty)
            .unwrap();
        c2.controller_execute(h, "GetCurErrorCount", Variant::Empty)
            .unwrap()
    };
    assert_eq!(hc2, Variant::I4(0));
}

#[test]
fn the_arm_is_exclusive_and_released_with_the_connection() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut a = client(&srv, Transport::Tcp);
    let hr = slave_setup(&mut a, 0x202, 1);
    let mut b = client(&srv, Transport::Tcp);
    let hcb = connect(&mut b);
    let hrb = b.controller_get_robot(hcb, "Arm", "").unwrap();
    let err = b.robot_execute(hrb, "TakeArm", Variant::Empty).unwrap_err();
    assert_eq!(err.hresult(), Some(Hresult::E_ACCESSDENIED));
    let _ = hr;
    drop(a); // connection closes: the controller leaves slave mode and frees the arm
    assert!(eventually(Duration::from_secs(2), || sim.slave_mode() == 0));
    assert!(eventually(Duration::from_secs(2), || b
        .robot_execute(hrb, "TakeArm", Variant::Empty)
        .is_ok()));
}

#[test]
fn robot_move_with_variables_text_and_arrays() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hc = connect(&mut c);
    let hr = c.controller_get_robot(hc, "Arm", "").unwrap();
    let home = sim.current_p();
    // Moving needs the arm and the motor.
    let err = c
        .robot_move(hr, 1, Variant::Bstr("@P P1".into()), "")
        .unwrap_err();
    assert_eq!(err.hresult(), Some(Hresult::E_ACCESSDENIED));
    c.robot_execute(hr, "TakeArm", Variant::Empty).unwrap();
    c.robot_execute(hr, "Motor", Variant::I4(1)).unwrap();
    assert!(sim.motor_on());

    let h1 = c.controller_get_variable(hc, "P1", "").unwrap();
    let t1 = shifted(&home, 10.0, 10.0, 0.0);
    c.variable_put_value(h1, Variant::R8Array(p_array(&t1)))
        .unwrap();
    c.robot_move(hr, 1, Variant::Bstr("@P P1".into()), "")
        .unwrap(); // blocks until there
    assert!(dist_mm(&sim.current_p(), &t1) < 0.01);

    // Linear, as text with literal values, not waiting.
    let t2 = shifted(&home, -10.0, 0.0, 10.0);
    let text = format!(
        "@E P({}, {}, {}, {}, {}, {}, {})",
        t2.x_mm, t2.y_mm, t2.z_mm, t2.rx_deg, t2.ry_deg, t2.rz_deg, t2.fig
    );
    c.robot_move(hr, 2, Variant::Bstr(text), "NEXT").unwrap();
    assert!(eventually(Duration::from_secs(5), || dist_mm(
        &sim.current_p(),
        &t2
    ) < 0.01));

    // [values, "J"] form.
    let mut j: Vec<f64> = sim.joints().iter().map(|q| q.to_degrees()).collect();
    j[3] += 5.0;
    c.robot_move(
        hr,
        1,
        Variant::VariantArray(vec![Variant::R8Array(j.clone()), Variant::Bstr("J".into())]),
        "",
    )
    .unwrap();
    assert!((sim.joints()[3].to_degrees() - j[3]).abs() < 1e-6);

    // Circular interpolation is not simulated; halt and speed work.
    let err = c
        .robot_move(hr, 3, Variant::Bstr("P1".into()), "")
        .unwrap_err();
    assert_eq!(err.hresult(), Some(Hresult::E_NOTIMPL));
    c.robot_speed(hr, -1, 50.0).unwrap();
    c.robot_halt(hr, "").unwrap();
    c.robot_execute(hr, "GiveArm", Variant::Empty).unwrap();
}

#[test]
fn names_handles_releases_and_not_implemented() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hc = connect(&mut c);
    assert_eq!(
        c.controller_get_robot_names(hc, "").unwrap(),
        vec!["Arm".to_string()]
    );
    let err = c
        .controller_connect("", "CaoProv.Nope", "", "")
        .unwrap_err();
    assert_eq!(err.hresult(), Some(Hresult::E_INVALIDARG));
    let hv = c.controller_get_variable(hc, "J3", "").unwrap();
    c.variable_put_value(hv, Variant::R8Array(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]))
        .unwrap();
    assert_eq!(
        c.variable_get_value(hv).unwrap(),
        Variant::R4Array(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.0, 0.0])
    );
    c.variable_release(hv).unwrap();
    let err = c.variable_get_value(hv).unwrap_err();
    assert_eq!(err.hresult(), Some(Hresult::E_HANDLE));
    assert!(c.controller_get_variable(hc, "Q7", "").is_err());
    let hr = c.controller_get_robot(hc, "Arm", "").unwrap();
    let servo = c.robot_get_variable(hr, "@SERVO_ON", "").unwrap();
    c.variable_put_value(servo, Variant::Bool(true)).unwrap();
    assert_eq!(c.variable_get_value(servo).unwrap(), Variant::Bool(true));
    let cur = c.robot_get_variable(hr, "@CURRENT_POSITION", "").unwrap();
    let err = c
        .variable_put_value(cur, Variant::R8Array(vec![0.0; 7]))
        .unwrap_err();
    assert_eq!(err.hresult(), Some(Hresult::E_ACCESSDENIED));
    c.robot_release(hr).unwrap();
    for f in [5, 6, 8, 20, 63, 71, 73, 100, 130] {
        let err = c.call(FunctionId(f), &[]).unwrap_err();
        assert_eq!(err.hresult(), Some(Hresult::E_NOTIMPL), "function {f}");
    }
    let err = c
        .robot_execute(Handle(hr.0), "Motor", Variant::I4(1))
        .unwrap_err();
    assert_eq!(
        err.hresult(),
        Some(Hresult::E_HANDLE),
        "released robot handle"
    );
    c.controller_disconnect(hc).unwrap();
    c.service_stop().unwrap();
}

#[test]
fn ui4_handles_over_udp() {
    let sim = sim();
    let srv = sim.serve_udp(local()).unwrap();
    let opts = ClientOptions {
        transport: Transport::Udp,
        handle_type: HandleType::Ui4,
        timeout: Duration::from_millis(500),
        ..ClientOptions::default()
    };
    let mut c = Client::connect(srv.local_addr(), opts).unwrap();
    let hc = connect(&mut c);
    let hr = c.controller_get_robot(hc, "Arm", "").unwrap();
    let cur = c.robot_get_variable(hr, "@CURRENT_POSITION", "").unwrap();
    let p = p_of(&c.variable_get_value(cur).unwrap());
    assert!(dist_mm(&p, &sim.current_p()) < 1e-9);
}

/// (serial, retry) of each request seen.
type Seen = Arc<Mutex<Vec<(u16, u16)>>>;

/// A UDP relay that drops the first reply to a request of `function`.
fn dropping_relay(upstream: SocketAddr, function: FunctionId) -> (SocketAddr, Seen) {
    let front = UdpSocket::bind(local()).unwrap();
    let back = UdpSocket::bind(local()).unwrap();
    back.connect(upstream).unwrap();
    front
        .set_read_timeout(Some(Duration::from_millis(2)))
        .unwrap();
    back.set_read_timeout(Some(Duration::from_millis(2)))
        .unwrap();
    let addr = front.local_addr().unwrap();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let log = seen.clone();
    std::thread::spawn(move || {
        let mut peer = None;
        let mut buf = [0u8; 2048];
        let mut drop_serial: Option<u16> = None;
        let mut dropped = false;
        let mut idle = 0;
        while idle < 1000 {
            idle += 1;
            if let Ok((n, from)) = front.recv_from(&mut buf) {
                idle = 0;
                peer = Some(from);
                if let Ok(f) = Frame::decode(&buf[..n])
                    && f.code == function.0
                {
                    log.lock().unwrap().push((f.serial, f.retry));
                    if !dropped && drop_serial.is_none() {
                        drop_serial = Some(f.serial);
                    }
                }
                let _ = back.send(&buf[..n]);
            }
            if let Ok(n) = back.recv(&mut buf) {
                idle = 0;
                let serial = dynreg_bcap::frame::peek_serial(&buf[..n]);
                if !dropped && Some(serial) == drop_serial {
                    dropped = true;
                    continue;
                }
                if let Some(p) = peer {
                    let _ = front.send_to(&buf[..n], p);
                }
            }
        }
    });
    (addr, seen)
}

#[test]
fn udp_lost_reply_to_put_value_is_retried_and_p0_is_written_once() {
    let sim = sim();
    let srv = sim.serve_udp(local()).unwrap();
    let (relay, seen) = dropping_relay(srv.local_addr(), FunctionId::VARIABLE_PUT_VALUE);
    let opts = ClientOptions {
        transport: Transport::Udp,
        timeout: Duration::from_millis(80),
        udp_tries: 3,
        ..ClientOptions::default()
    };
    let mut c = Client::connect(relay, opts).unwrap();
    let hc = connect(&mut c);
    let hp0 = c.controller_get_variable(hc, "P0", "").unwrap();
    let target = shifted(&sim.current_p(), 5.0, 0.0, 0.0);
    c.variable_put_value(hp0, Variant::R8Array(p_array(&target)))
        .unwrap();
    assert_eq!(c.last_timing().tries, 2);
    assert_eq!(sim.call_count(FunctionId::VARIABLE_PUT_VALUE), 1);
    let seen = seen.lock().unwrap().clone();
    assert_eq!(seen.len(), 2);
    assert_eq!(seen[1], (seen[0].0 + 1, seen[0].0));
    assert!(eventually(Duration::from_secs(2), || dist_mm(
        &sim.current_p(),
        &target
    ) < 0.01));
}

#[test]
fn garbage_is_invalidpacket_and_other_clients_keep_working() {
    use std::io::{Read, Write};
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut good = client(&srv, Transport::Tcp);
    let hc = connect(&mut good);
    let mut raw = std::net::TcpStream::connect(srv.local_addr()).unwrap();
    raw.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    // A well-framed packet whose argument length lies.
    let mut bad = dynreg_bcap::encode_packet(9, 0, 3, &[Variant::Bstr("x".into())]).unwrap();
    bad[15] = 0xff;
    raw.write_all(&bad).unwrap();
    let mut buf = [0u8; 64];
    let n = raw.read(&mut buf).unwrap();
    let f = Frame::decode(&buf[..n]).unwrap();
    assert_eq!((f.serial, f.hresult()), (9, Hresult::E_INVALIDPACKET));
    raw.write_all(&[0xAA; 40]).unwrap();
    let n = raw.read(&mut buf).unwrap();
    assert_eq!(
        Frame::decode(&buf[..n]).unwrap().hresult(),
        Hresult::E_INVALIDPACKET
    );
    assert_eq!(
        raw.read(&mut buf).unwrap_or(0),
        0,
        "that connection is closed"
    );
    assert_eq!(good.controller_get_robot_names(hc, "").unwrap().len(), 1);
    let mut fresh = client(&srv, Transport::Tcp);
    connect(&mut fresh);
}

#[test]
fn several_clients_at_once() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let addr = srv.local_addr();
    let threads: Vec<_> = (0..4)
        .map(|_| {
            std::thread::spawn(move || {
                let mut c = Client::connect(addr, ClientOptions::default()).unwrap();
                let hc = connect(&mut c);
                let hr = c.controller_get_robot(hc, "Arm", "").unwrap();
                let cur = c.robot_get_variable(hr, "@CURRENT_POSITION", "").unwrap();
                for _ in 0..50 {
                    c.variable_get_value(cur).unwrap();
                }
            })
        })
        .collect();
    for t in threads {
        t.join().unwrap();
    }
    assert_eq!(sim.call_count(FunctionId::VARIABLE_GET_VALUE), 200);
}

#[test]
fn the_motion_log_lists_every_accepted_target_and_no_refused_one() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("motion.jsonl");
    let mut config = SimConfig::from_cell(&cell());
    config.motion_log = Some(log.clone());
    let sim = SimController::new(config).unwrap();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    let hc = connect(&mut c);
    let hp0 = c.controller_get_variable(hc, "P0", "").unwrap();
    let home = p_of(&c.variable_get_value(hp0).unwrap());
    let near = shifted(&home, 2.0, -1.0, 0.5);
    c.variable_put_value(hp0, Variant::R8Array(p_array(&near)))
        .unwrap();
    let far = DensoP {
        x_mm: 5000.0,
        ..home
    };
    assert!(
        c.variable_put_value(hp0, Variant::R8Array(p_array(&far)))
            .is_err()
    );
    // Another variable is not a motion target.
    let hp1 = c.controller_get_variable(hc, "P1", "").unwrap();
    c.variable_put_value(hp1, Variant::R8Array(p_array(&far)))
        .unwrap();
    let before = dynreg_bb::clock::now_ns();
    c.variable_put_value(hp0, Variant::R8Array(p_array(&home)))
        .unwrap();

    let logged = dynreg_sim_rc8::motion_log::read(&log).unwrap();
    assert_eq!(logged.len(), 2, "{logged:?}");
    for (target, want) in logged.iter().zip([&near, &home]) {
        assert_eq!(
            target.kind,
            dynreg_sim_rc8::motion_log::MotionKind::ProgramVariable
        );
        // Stored as f32, as DENSO's P variables.
        assert!(
            dist_mm(&target.p, want) < 1e-3,
            "{:?} vs {want:?}",
            target.p
        );
    }
    assert!(
        logged[1].t_ns >= before,
        "the stamp is on the monotonic clock"
    );
    // A line cut off by a kill is dropped; a garbled whole line is an error naming it.
    let mut text = std::fs::read_to_string(&log).unwrap();
    text.push_str("{\"t_ns\":1,\"ki");
    std::fs::write(&log, &text).unwrap();
    assert_eq!(dynreg_sim_rc8::motion_log::read(&log).unwrap().len(), 2);
    text.push('\n');
    std::fs::write(&log, &text).unwrap();
    let err = dynreg_sim_rc8::motion_log::read(&log).unwrap_err();
    assert!(err.to_string().contains(":3:"), "{err}");
}

/// A simulated controller serving set `a` takes DENSO's own clients (no name) and set `a`'s
/// output (`dynreg:a`), and refuses set `b`'s: two sets on one host never share an arm, even
/// when one's controller could not listen and its output found the other's port.
#[test]
fn a_controller_refuses_another_sets_output() {
    let mut config = SimConfig::from_cell(&cell());
    config.instance = Some("a".into());
    let sim = SimController::new(config).unwrap();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut c = client(&srv, Transport::Tcp);
    c.service_start("").unwrap();
    for name in ["", "dynreg:a"] {
        c.controller_connect(name, "CaoProv.DENSO.VRC", "localhost", "")
            .unwrap_or_else(|e| panic!("{name:?} refused: {e}"));
    }
    let err = c
        .controller_connect("dynreg:b", "CaoProv.DENSO.VRC", "localhost", "")
        .unwrap_err();
    assert!(
        matches!(err, BcapError::Controller { hresult, .. } if hresult == Hresult::E_ACCESSDENIED),
        "{err:?}"
    );
}
