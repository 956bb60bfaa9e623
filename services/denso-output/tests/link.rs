//! The output links against the in-process simulated RC8: closed-loop convergence in
//! variable and slave mode, rate adaptation, connection loss, reconnect, no stale resend.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use dynreg_bb::clock::now_ns;
use dynreg_bcap::{FunctionId, Hresult, Transport};
use dynreg_config::CellConfig;
use dynreg_denso_output::link::{
    ActualPose, BcapSettings, Hold, LinkCommand, LinkError, LinkState, NullLink, Outcome,
    PollEvent, RobotLink, Skip, SlaveLink, SlaveSettings, VariableLink, VariableSettings,
};
use dynreg_kinematics::denso::{DensoP, denso_p_to_pose};
use dynreg_messages::OutputStatus;
use dynreg_sim_rc8::{SimConfig, SimController};

fn sim() -> SimController {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/dynreg.toml");
    let cell = CellConfig::load(&path).unwrap();
    SimController::new(SimConfig::from_cell(&cell)).unwrap()
}

fn local() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

fn bcap(addr: SocketAddr, transport: Transport) -> BcapSettings {
    let mut b = BcapSettings::new(&addr.to_string());
    b.transport = transport;
    b.timeout = Duration::from_millis(300);
    b.reconnect_min = Duration::from_millis(20);
    b.reconnect_max = Duration::from_millis(80);
    b
}

fn variable_link(addr: SocketAddr, transport: Transport) -> VariableLink {
    VariableLink::new(VariableSettings {
        bcap: bcap(addr, transport),
        variable: "P0".into(),
        feedback_every: 4,
    })
}

fn slave_link(addr: SocketAddr, mode_word: i32) -> SlaveLink {
    SlaveLink::new(SlaveSettings {
        bcap: bcap(addr, Transport::Tcp),
        mode_word,
        cycle: Duration::from_millis(8),
        slave_timeout: Some(Duration::from_millis(100)),
    })
}

/// Polls until the link reports Connected (errors from failed attempts are collected).
fn wait_connected(link: &mut dyn RobotLink, limit: Duration) -> Vec<String> {
    let start = Instant::now();
    let mut errors = Vec::new();
    while start.elapsed() < limit {
        match link.poll(now_ns()) {
            Ok(PollEvent::Connected) => return errors,
            Ok(_) => {}
            Err(e) => errors.push(e.to_string()),
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!("not connected within {limit:?}: {errors:?}");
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

/// A command for P target `p`, with the joints of the sim's own IK (nearest to `near`).
fn command(sim: &SimController, p: &DensoP, near: &[f64; 6], count: u64) -> LinkCommand {
    let pose = denso_p_to_pose(p).unwrap();
    let sol = sim.ik().solve_nearest(&pose, near).unwrap();
    LinkCommand {
        p: DensoP { fig: sol.fig, ..*p },
        q_rad: sol.q,
        count,
        t_cmd_ns: now_ns(),
    }
}

/// Sends `cmd` (fresh stamps, rising counts) every 2 ms for `duration`, polling between;
/// returns (sent, deferred, skipped).
fn stream(
    link: &mut dyn RobotLink,
    cmd: &LinkCommand,
    first_count: u64,
    duration: Duration,
) -> (usize, usize, usize) {
    let (mut sent, mut deferred, mut skipped) = (0, 0, 0);
    let start = Instant::now();
    let mut count = first_count;
    while start.elapsed() < duration {
        let c = LinkCommand {
            count,
            t_cmd_ns: now_ns(),
            ..*cmd
        };
        count += 1;
        match link.send(&c, now_ns()).unwrap() {
            Outcome::Sent(r) => {
                assert_eq!(r.count, c.count);
                assert!(r.t_ack_ns >= r.t_sent_ns && r.t_sent_ns >= c.t_cmd_ns);
                sent += 1;
            }
            Outcome::Deferred => deferred += 1,
            Outcome::Skipped(_) => skipped += 1,
        }
        std::thread::sleep(Duration::from_millis(2));
        if let PollEvent::Sent(_) = link.poll(now_ns()).unwrap() {
            sent += 1;
        }
    }
    (sent, deferred, skipped)
}

#[test]
fn null_link_starts_at_home_and_mirrors_commands() {
    let home = ActualPose {
        p: DensoP {
            x_mm: 1.0,
            y_mm: 2.0,
            z_mm: 3.0,
            rx_deg: 180.0,
            ry_deg: 0.0,
            rz_deg: 90.0,
            fig: 5,
        },
        q_rad: Some([0.1; 6]),
        t_ns: 0,
    };
    let mut link = NullLink::with_clock(home, || 42);
    assert_eq!(link.actual(), Some(home));
    let cmd = LinkCommand {
        p: shifted(&home.p, 1.0, 0.0, 0.0),
        q_rad: [0.2; 6],
        count: 7,
        t_cmd_ns: 1,
    };
    assert_eq!(
        link.send(&cmd, 10).unwrap(),
        Outcome::Skipped(Skip::NotConnected)
    );
    link.connect(10).unwrap();
    assert_eq!(link.state().status(), OutputStatus::Ok);
    let Outcome::Sent(r) = link.send(&cmd, 10).unwrap() else {
        panic!()
    };
    assert_eq!((r.count, r.t_sent_ns, r.t_ack_ns), (7, 42, 0));
    let a = r.actual.unwrap();
    assert_eq!((a.p, a.q_rad), (cmd.p, Some(cmd.q_rad)));
    assert_eq!(link.actual(), Some(a));
}

#[test]
fn variable_link_drives_the_arm_to_the_target_closed_loop() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut link = variable_link(srv.local_addr(), Transport::Tcp);
    assert_eq!(link.state(), LinkState::Idle);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    let home = link.actual().expect("the pose read at connect");
    assert!(dist_mm(&home.p, &sim.current_p()) < 1e-6);
    let target = shifted(&home.p, 25.0, -15.0, 10.0);
    let cmd = command(&sim, &target, &sim.joints(), 1);
    let puts_before = sim.call_count(FunctionId::VARIABLE_PUT_VALUE);
    let gets_before = sim.call_count(FunctionId::VARIABLE_GET_VALUE);
    let (sent, deferred, skipped) = stream(&mut link, &cmd, 1, Duration::from_millis(600));
    assert_eq!((deferred, skipped), (0, 0));
    assert!(sent > 100, "{sent}");
    // Every command is written; the pose and the joints are read back every 4th.
    assert_eq!(
        sim.call_count(FunctionId::VARIABLE_PUT_VALUE) - puts_before,
        sent as u64
    );
    let gets = sim.call_count(FunctionId::VARIABLE_GET_VALUE) - gets_before;
    assert_eq!(gets, 2 * (sent as u64 / 4));
    let actual = link.actual().unwrap();
    // The joints read back are the arm's (the simulated controller's @CURRENT_ANGLE).
    let q = actual.q_rad.expect("the joints read with the pose");
    for (a, b) in q.iter().zip(sim.joints().iter()) {
        assert!((a - b).abs() < 1e-3, "{q:?} vs {:?}", sim.joints());
    }
    assert!(
        dist_mm(&actual.p, &target) < 0.05,
        "{:?} vs {target:?}",
        actual.p
    );
    assert!(dist_mm(&sim.current_p(), &target) < 0.05);
    link.shutdown();
    assert_eq!(link.state(), LinkState::Idle);
}

#[test]
fn variable_link_over_udp() {
    let sim = sim();
    let srv = sim.serve_udp(local()).unwrap();
    let mut link = variable_link(srv.local_addr(), Transport::Udp);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    let target = shifted(&sim.current_p(), -10.0, 0.0, 5.0);
    let cmd = command(&sim, &target, &sim.joints(), 1);
    stream(&mut link, &cmd, 1, Duration::from_millis(400));
    assert!(dist_mm(&sim.current_p(), &target) < 0.05);
}

#[test]
fn slave_link_sends_the_newest_command_once_per_cycle_and_converges() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut link = slave_link(srv.local_addr(), 0x202);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    assert_eq!(sim.slave_mode(), 0x202);
    assert!(sim.motor_on());
    let target = shifted(&sim.current_p(), 20.0, 20.0, -10.0);
    let cmd = command(&sim, &target, &sim.joints(), 1);
    let moves_before = sim.execute_count("slvMove");
    let (sent, deferred, skipped) = stream(&mut link, &cmd, 1, Duration::from_millis(800));
    assert_eq!(skipped, 0);
    // 2 ms commands, an 8 ms cycle: at most one send per cycle of the 800 ms stream, the rest
    // wait for the cycle. (On a loaded machine the stream makes fewer than 400 commands, so the
    // bound is on cycles, not on a share of the commands.)
    let total = sent + deferred;
    assert!(
        sent <= 800 / 8 + 2 && deferred > 0 && sent * 100 > total * 15,
        "sent {sent} of {total}"
    );
    assert_eq!(sim.execute_count("slvMove") - moves_before, sent as u64);
    let a = link.actual().unwrap();
    let q = a.q_rad.expect("P+J reply carries the joints");
    for (i, (got, want)) in q.iter().zip(&cmd.q_rad).enumerate() {
        assert!((got - want).abs() < 1e-6, "J{}", i + 1);
    }
    assert!(dist_mm(&a.p, &target) < 0.05);
    link.shutdown();
    assert_eq!(sim.slave_mode(), 0, "slvChangeMode(0) on shutdown");
    // GiveArm happened: another client can take the arm.
    let mut other = slave_link(srv.local_addr(), 0x201);
    other.connect(now_ns()).unwrap();
    wait_connected(&mut other, Duration::from_secs(3));
    assert_eq!(sim.slave_mode(), 0x201);
}

#[test]
fn slave_link_with_p_values() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut link = slave_link(srv.local_addr(), 0x101);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    let target = shifted(&sim.current_p(), 0.0, -20.0, 15.0);
    let cmd = command(&sim, &target, &sim.joints(), 1);
    stream(&mut link, &cmd, 1, Duration::from_millis(600));
    assert!(dist_mm(&link.actual().unwrap().p, &target) < 0.05);
}

#[test]
fn variable_link_survives_a_dropped_server_without_resending_a_stale_target() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let addr = srv.local_addr();
    let mut link = variable_link(addr, Transport::Tcp);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    let home = sim.current_p();
    let old = command(&sim, &shifted(&home, 10.0, 0.0, 0.0), &sim.joints(), 1);
    assert!(matches!(
        link.send(&old, now_ns()).unwrap(),
        Outcome::Sent(_)
    ));

    srv.stop(); // the controller goes away mid-run
    let stale = LinkCommand {
        count: 2,
        t_cmd_ns: now_ns(),
        ..old
    };
    let err = link.send(&stale, now_ns()).unwrap_err();
    assert_eq!(err.status(), OutputStatus::LinkLost, "{err}");
    assert!(matches!(
        err,
        LinkError::Call {
            step: "Variable_PutValue",
            ..
        }
    ));
    assert_eq!(link.state(), LinkState::Backoff);
    assert_eq!(link.state().status(), OutputStatus::Connecting);
    assert_eq!(
        link.send(&stale, now_ns()).unwrap(),
        Outcome::Skipped(Skip::NotConnected)
    );
    // Attempts fail while the controller is away (with backoff), then it comes back.
    let deadline = Instant::now() + Duration::from_secs(5);
    while link.poll(now_ns()).is_ok() {
        assert!(
            Instant::now() < deadline,
            "no reconnect attempt failed while the controller was away"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(link.next_wake_ns().is_some());
    let srv2 = sim.serve_tcp(addr).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    assert_eq!(link.failures(), 0);
    let puts = sim.call_count(FunctionId::VARIABLE_PUT_VALUE);
    // The command from before the reconnect is never sent...
    assert_eq!(
        link.send(&stale, now_ns()).unwrap(),
        Outcome::Skipped(Skip::Stale)
    );
    assert_eq!(sim.call_count(FunctionId::VARIABLE_PUT_VALUE), puts);
    // ... a newer one is.
    let fresh = command(&sim, &shifted(&home, -10.0, 0.0, 0.0), &sim.joints(), 3);
    assert!(matches!(
        link.send(&fresh, now_ns()).unwrap(),
        Outcome::Sent(_)
    ));
    assert_eq!(sim.call_count(FunctionId::VARIABLE_PUT_VALUE), puts + 1);
    drop(srv2);
}

#[test]
fn slave_link_reconnects_after_loss_and_reenters_slave_mode() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let addr = srv.local_addr();
    let mut link = slave_link(addr, 0x202);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    let home = sim.current_p();
    let cmd = command(&sim, &shifted(&home, 5.0, 0.0, 0.0), &sim.joints(), 1);
    stream(&mut link, &cmd, 1, Duration::from_millis(50));

    srv.stop();
    // The controller ends slave mode when the connection goes.
    let t = Instant::now();
    while sim.slave_mode() != 0 && t.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(sim.slave_mode(), 0);
    let mut err = None;
    for n in 100..200 {
        let c = LinkCommand {
            count: n,
            t_cmd_ns: now_ns(),
            ..cmd
        };
        match link.send(&c, now_ns()) {
            Err(e) => {
                err = Some(e);
                break;
            }
            Ok(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    let err = err.expect("a typed error once the controller is gone");
    assert_eq!(err.status(), OutputStatus::LinkLost, "{err}");
    let queued = LinkCommand {
        count: 500,
        t_cmd_ns: now_ns(),
        ..cmd
    };
    assert_eq!(
        link.send(&queued, now_ns()).unwrap(),
        Outcome::Skipped(Skip::NotConnected)
    );
    let _srv2 = sim.serve_tcp(addr).unwrap();
    let moves = sim.execute_count("slvMove");
    wait_connected(&mut link, Duration::from_secs(3));
    assert_eq!(sim.slave_mode(), 0x202, "re-entered");
    // The target queued during the outage is not sent by polling.
    for _ in 0..20 {
        assert_eq!(link.poll(now_ns()).unwrap(), PollEvent::Idle);
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(sim.execute_count("slvMove"), moves);
    let target = shifted(&home, -5.0, 5.0, 0.0);
    let fresh = command(&sim, &target, &sim.joints(), 600);
    stream(&mut link, &fresh, 600, Duration::from_millis(400));
    assert!(dist_mm(&sim.current_p(), &target) < 0.05);
}

#[test]
fn slave_mode_dropped_by_the_controller_is_reported_and_reentered() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut link = slave_link(srv.local_addr(), 0x202);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    let home = sim.current_p();
    let cmd = command(&sim, &home, &sim.joints(), 1);
    stream(&mut link, &cmd, 1, Duration::from_millis(40));
    sim.force_leave_slave_mode();
    let mut err = None;
    for n in 100..200u64 {
        let c = LinkCommand {
            count: n,
            t_cmd_ns: now_ns(),
            ..cmd
        };
        match link.send(&c, now_ns()) {
            Err(e) => {
                err = Some(e);
                break;
            }
            Ok(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    let err = err.expect("slvMove refused");
    assert!(
        matches!(err, LinkError::SlaveModeLost { mode: 0, .. }),
        "{err}"
    );
    assert_eq!(err.status(), OutputStatus::ControllerError);
    assert_eq!(err.hresult(), Some(Hresult::E_ACCESSDENIED));
    wait_connected(&mut link, Duration::from_secs(3));
    assert_eq!(sim.slave_mode(), 0x202);
    let target = shifted(&home, 0.0, 10.0, 0.0);
    let fresh = command(&sim, &target, &sim.joints(), 300);
    stream(&mut link, &fresh, 300, Duration::from_millis(400));
    assert!(dist_mm(&sim.current_p(), &target) < 0.05);
}

#[test]
fn a_refused_target_is_a_controller_error_and_the_link_recovers() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut link = variable_link(srv.local_addr(), Transport::Tcp);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    let home = sim.current_p();
    let far = LinkCommand {
        p: DensoP {
            x_mm: 4000.0,
            ..home
        },
        q_rad: sim.joints(),
        count: 1,
        t_cmd_ns: now_ns(),
    };
    let err = link.send(&far, now_ns()).unwrap_err();
    assert_eq!(err.status(), OutputStatus::ControllerError, "{err}");
    assert_eq!(err.hresult(), Some(Hresult::E_INVALIDARG));
    assert_eq!(err.function(), Some(FunctionId::VARIABLE_PUT_VALUE));
    wait_connected(&mut link, Duration::from_secs(3));
    let ok = command(&sim, &shifted(&home, 1.0, 0.0, 0.0), &sim.joints(), 2);
    assert!(matches!(
        link.send(&ok, now_ns()).unwrap(),
        Outcome::Sent(_)
    ));
}

#[test]
fn no_controller_means_backoff_not_blocking() {
    // A port nobody listens on.
    let addr = {
        let l = std::net::TcpListener::bind(local()).unwrap();
        l.local_addr().unwrap()
    };
    let mut link = variable_link(addr, Transport::Tcp);
    let t0 = Instant::now();
    link.connect(now_ns()).unwrap();
    assert!(
        t0.elapsed() < Duration::from_millis(20),
        "connect returns at once"
    );
    let mut errors = Vec::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(300) {
        let t = Instant::now();
        if let Err(e) = link.poll(now_ns()) {
            errors.push(e);
        }
        assert!(t.elapsed() < Duration::from_millis(20), "poll never blocks");
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(!errors.is_empty());
    assert!(
        matches!(
            errors[0],
            LinkError::Connect {
                step: "connect",
                ..
            }
        ),
        "{}",
        errors[0]
    );
    assert_eq!(errors[0].status(), OutputStatus::LinkLost);
    // 20, 40, 80, 80 ms backoff: a handful of attempts in 300 ms, not hundreds.
    assert!(errors.len() <= 8, "{}", errors.len());
    assert!(matches!(
        link.state(),
        LinkState::Backoff | LinkState::Connecting
    ));
    link.shutdown();
    assert_eq!(link.state(), LinkState::Idle);
}

#[test]
fn variable_link_reads_the_pose_back_and_holds_at_a_given_pose() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut link = variable_link(srv.local_addr(), Transport::Tcp);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    // A read moves nothing and gives the controller's pose, stamped now.
    let puts = sim.call_count(FunctionId::VARIABLE_PUT_VALUE);
    let before = now_ns();
    let a = link.read_actual(before).unwrap().expect("connected");
    assert!(a.t_ns >= before);
    assert!(dist_mm(&a.p, &sim.current_p()) < 1e-6);
    assert_eq!(link.actual(), Some(a));
    assert_eq!(sim.call_count(FunctionId::VARIABLE_PUT_VALUE), puts);

    // Moving toward a target 30 mm away, then the final hold at a pose 2 mm out: P0 is
    // written once more and the arm stops there.
    let home = sim.current_p();
    let target = shifted(&home, 30.0, 0.0, 0.0);
    let cmd = command(&sim, &target, &sim.joints(), 1);
    link.send(&cmd, now_ns()).unwrap();
    let hold_at = shifted(&home, 2.0, 0.0, 0.0);
    let hold_at = DensoP {
        fig: cmd.p.fig,
        ..hold_at
    };
    let puts = sim.call_count(FunctionId::VARIABLE_PUT_VALUE);
    match link.final_hold(Some(&hold_at), now_ns()).unwrap() {
        Hold::Written(r) => assert!(r.t_ack_ns >= r.t_sent_ns && r.t_sent_ns > 0),
        other => panic!("{other:?}"),
    }
    assert_eq!(sim.call_count(FunctionId::VARIABLE_PUT_VALUE), puts + 1);
    let deadline = Instant::now() + Duration::from_secs(3);
    while dist_mm(&sim.current_p(), &hold_at) > 0.05 {
        assert!(
            Instant::now() < deadline,
            "the arm did not stop at the hold"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    link.shutdown();
    assert_eq!(
        link.final_hold(Some(&hold_at), now_ns()).unwrap(),
        Hold::NotConnected
    );
}

#[test]
fn slave_link_reads_the_pose_back_in_slave_mode_and_holds_by_leaving_it() {
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let mut link = slave_link(srv.local_addr(), 0x202);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    assert_eq!(sim.slave_mode(), 0x202);
    let moves = sim.execute_count("slvMove");
    let a = link.read_actual(now_ns()).unwrap().expect("connected");
    assert!(dist_mm(&a.p, &sim.current_p()) < 1e-6);
    assert_eq!(sim.execute_count("slvMove"), moves, "a read is no slvMove");
    assert_eq!(sim.slave_mode(), 0x202, "still in slave mode");
    assert_eq!(
        link.final_hold(Some(&a.p), now_ns()).unwrap(),
        Hold::OnShutdown
    );
    link.shutdown();
    assert_eq!(sim.slave_mode(), 0);
}

#[test]
fn null_link_reads_back_what_it_mirrors_and_holds_there() {
    let home = ActualPose {
        p: DensoP {
            x_mm: 400.0,
            y_mm: 0.0,
            z_mm: 600.0,
            rx_deg: 180.0,
            ry_deg: 0.0,
            rz_deg: 0.0,
            fig: 5,
        },
        q_rad: None,
        t_ns: 1,
    };
    let mut link = NullLink::new(home);
    assert_eq!(link.read_actual(0).unwrap(), None, "not connected yet");
    link.connect(0).unwrap();
    let a = link.read_actual(0).unwrap().unwrap();
    assert_eq!(a.p, home.p);
    assert!(a.t_ns > 1, "stamped when read");
    let at = shifted(&home.p, 0.5, 0.0, 0.0);
    assert!(matches!(
        link.final_hold(Some(&at), 0).unwrap(),
        Hold::Written(_)
    ));
    assert_eq!(link.actual().unwrap().p, at);
}

#[test]
fn the_variable_link_holds_the_program_where_the_arm_stands_when_it_connects() {
    // The PAC program runs with a stale P0 (a previous session's, a pendant edit): the arm
    // is on its way there when the output connects.
    let sim = sim();
    let srv = sim.serve_tcp(local()).unwrap();
    let home = sim.current_p();
    let stale = shifted(&home, 0.0, 60.0, 0.0);
    let mut other = dynreg_bcap::Client::connect(
        srv.local_addr(),
        dynreg_bcap::ClientOptions {
            transport: Transport::Tcp,
            timeout: Duration::from_millis(1000),
            ..dynreg_bcap::ClientOptions::default()
        },
    )
    .unwrap();
    other.service_start("").unwrap();
    let hc = other
        .controller_connect("", "CaoProv.DENSO.VRC", "localhost", "")
        .unwrap();
    let hp0 = other.controller_get_variable(hc, "P0", "").unwrap();
    other
        .variable_put_value(
            hp0,
            dynreg_bcap::Variant::R8Array(stale.to_array().to_vec()),
        )
        .unwrap();
    let moving = Instant::now();
    while dist_mm(&sim.current_p(), &home) < 1.0 {
        assert!(
            moving.elapsed() < Duration::from_secs(2),
            "the program never moved"
        );
        std::thread::sleep(Duration::from_millis(1));
    }

    let mut link = variable_link(srv.local_addr(), Transport::Tcp);
    link.connect(now_ns()).unwrap();
    wait_connected(&mut link, Duration::from_secs(3));
    let at_connect = link.actual().expect("the pose read at connect").p;
    let p0 = other.variable_get_value(hp0).unwrap();
    let p0 = p0.as_f64_vec().unwrap();
    let written = DensoP {
        x_mm: p0[0],
        y_mm: p0[1],
        z_mm: p0[2],
        ..at_connect
    };
    assert!(
        dist_mm(&written, &at_connect) < 0.01,
        "P0 is {written:?}, the arm stood at {at_connect:?}"
    );
    // The arm settles near where it stood, far from the stale target.
    let settle = Instant::now();
    let mut last = sim.current_p();
    loop {
        std::thread::sleep(Duration::from_millis(20));
        let now = sim.current_p();
        if dist_mm(&now, &last) < 1e-3 {
            break;
        }
        assert!(
            settle.elapsed() < Duration::from_secs(3),
            "the arm never settled"
        );
        last = now;
    }
    assert!(
        dist_mm(&last, &stale) > 40.0,
        "the arm went on to the stale P0: {:.1} mm from it",
        dist_mm(&last, &stale)
    );
    link.shutdown();
}
