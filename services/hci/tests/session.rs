//! The session driver over an in-memory link to the emulator: connect, parameters, streaming,
//! polling, markers, Home, and the failures a connect can meet.

use std::time::Duration;

use dynreg_hci::protocol::STANDARD_BAUDS;
use dynreg_hci::{DataRequest, HciError, Microscribe, Timeouts, Transport};
use dynreg_microscribe_emu::{ArmSpec, Emulator, Faults, MemoryTransport, StillPose};

fn pose() -> [f64; 7] {
    [0.5, -1.0, 2.0, -0.25, 0.125, 0.0, 0.0]
}

fn link(spec: ArmSpec) -> MemoryTransport {
    MemoryTransport::new(Emulator::new(
        spec,
        Box::new(StillPose(pose())),
        Faults::default(),
    ))
}

fn fast() -> Timeouts {
    Timeouts {
        echo: Duration::from_millis(10),
        tries_per_baud: 2,
        reply: Duration::from_millis(100),
        settle: Duration::from_millis(1),
    }
}

#[test]
fn a_standard_arm_has_no_beta() {
    let spec = ArmSpec::from_table(
        &[
            (0.0, 0.0, 200.0),
            (1.5, 25.0, -20.0),
            (0.0, 260.0, 0.0),
            (1.5, 13.0, 230.0),
            (-1.5, -10.0, 8.0),
            (-1.5, 10.0, -130.0),
        ],
        None,
        [16384, 16384, 8192, 4096, 4096, 4096],
    )
    .expect("spec");
    let arm = Microscribe::connect_with(link(spec), &STANDARD_BAUDS, &fast()).expect("connect");
    assert_eq!(arm.info().comment, "Standard");
    assert!(!arm.info().has_beta());
    assert!(arm.info().dh_rows().iter().all(|r| r.beta_rad.is_none()));
    assert_eq!(arm.info().n_encoders(), 6);
}

#[test]
fn polled_and_streamed_samples_carry_the_pose() {
    let spec = ArmSpec::microscribe_3dx();
    let cpr = [16384.0, 16384.0, 8192.0, 4096.0, 4096.0];
    let mut arm = Microscribe::connect_with(link(spec), &STANDARD_BAUDS, &fast()).expect("connect");
    let s = arm
        .request_sample(DataRequest::TIMESTAMPED_SIX, Duration::from_millis(100))
        .expect("polled");
    assert_eq!(s.n_angles, 6);
    for (i, &cpr_i) in cpr.iter().enumerate() {
        let expected = (pose()[i] * cpr_i / std::f64::consts::TAU).round();
        let raw = (expected as i64).rem_euclid(16384);
        assert_eq!(i64::from(s.raw_counts[i]), raw, "joint {i}");
        // one count of the angle, modulo the register's winding
        let turn = 16384.0 * std::f64::consts::TAU / cpr_i;
        let d = (s.angles_rad[i] - pose()[i]).rem_euclid(turn);
        assert!(
            d.min(turn - d) <= std::f64::consts::TAU / cpr_i,
            "joint {i}: {d}"
        );
    }
    assert_eq!(s.angles_rad[5], 0.0, "no sixth encoder");
    let period = arm
        .start_streaming(Duration::from_millis(2))
        .expect("stream");
    assert_eq!(period, Duration::from_nanos(2 * 1_111_111));
    let mut last = None;
    for _ in 0..20 {
        let s = arm.next_sample(Duration::from_millis(100)).expect("sample");
        assert!(!s.resynced);
        assert_eq!(s.max_step_counts, 0, "a still arm");
        let t = s.device_time_ns.expect("time-stamped");
        if let Some(prev) = last {
            assert_eq!(t - prev, 2 * 1_111_111, "one packet per two ticks");
        }
        last = Some(t);
    }
    arm.stop_streaming().expect("stop");
    assert!(!arm.is_streaming());
    assert!(matches!(
        arm.next_sample(Duration::from_millis(10)),
        Err(HciError::NotStreaming)
    ));
    arm.insert_marker(0x11).expect("marker");
    arm.home().expect("home");
}

#[test]
fn an_arm_left_streaming_by_a_crashed_driver_reconnects() {
    let mut arm =
        Microscribe::connect_with(link(ArmSpec::microscribe_3dx()), &STANDARD_BAUDS, &fast())
            .expect("connect");
    arm.start_streaming(Duration::from_millis(2))
        .expect("stream");
    arm.next_sample(Duration::from_millis(100)).expect("sample");
    let transport = arm.into_transport(); // no END: the arm keeps streaming
    let mut again =
        Microscribe::connect_with(transport, &STANDARD_BAUDS, &fast()).expect("reconnect");
    assert_eq!(again.info().serial_number, "40937");
    again
        .start_streaming(Duration::from_millis(2))
        .expect("stream");
    again
        .next_sample(Duration::from_millis(100))
        .expect("sample");
    let t = again.end().expect("end");
    assert_eq!(t.emulator().stats().sessions, 2);
}

#[test]
fn a_device_that_is_not_a_microscribe_is_named() {
    let mut spec = ArmSpec::microscribe_3dx();
    spec.product_id = "XYZW".into();
    match Microscribe::connect_with(link(spec), &STANDARD_BAUDS, &fast()) {
        Err(HciError::NotMicroscribe { got }) => assert_eq!(&got[..4], b"XYZW"),
        other => panic!("expected NotMicroscribe, got {other:?}"),
    }
}

/// A line with nothing on it.
struct Silent;
impl Transport for Silent {
    fn set_baud(&mut self, _: u32) -> Result<(), HciError> {
        Ok(())
    }
    fn write_all(&mut self, _: &[u8]) -> Result<(), HciError> {
        Ok(())
    }
    fn read_some(&mut self, _: &mut [u8], timeout: Duration) -> Result<usize, HciError> {
        std::thread::sleep(timeout);
        Ok(0)
    }
    fn clear_input(&mut self) -> Result<(), HciError> {
        Ok(())
    }
}

#[test]
fn no_arm_is_no_echo_at_every_rate() {
    match Microscribe::connect_with(Silent, &[9600, 115200], &fast()) {
        Err(HciError::NoEcho { bauds }) => assert_eq!(bauds, vec![9600, 115200]),
        other => panic!("expected NoEcho, got {other:?}"),
    }
    assert!(matches!(
        Microscribe::connect_with(Silent, &[], &fast()),
        Err(HciError::InvalidArgument { .. })
    ));
}

#[test]
fn a_pulled_link_is_disconnected_not_a_timeout() {
    let mut arm =
        Microscribe::connect_with(link(ArmSpec::microscribe_3dx()), &STANDARD_BAUDS, &fast())
            .expect("connect");
    arm.start_streaming(Duration::from_millis(2))
        .expect("stream");
    arm.transport_mut().unplugged = true;
    assert!(matches!(
        arm.next_sample(Duration::from_millis(50)),
        Err(HciError::Disconnected { .. })
    ));
}
