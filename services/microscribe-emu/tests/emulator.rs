//! The emulator's state machine without a pty: baud detection, every command of the
//! reference table, Respond-to-Motion thresholds, Home, stalls, garbage and drops.

use std::time::Duration;

use dynreg_hci::protocol::{MAX_FIELD_VALUES_LEN, PHYSICAL_PARAMETERS_LEN, cmd};
use dynreg_hci::{DataRequest, MaxFieldValues, PacketDecoder, PhysicalParameters, RespondToMotion};
use dynreg_microscribe_emu::{ArmSpec, Emulator, Faults, Mode, N_ANGLES, StillPose};

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

fn open(
    spec: ArmSpec,
    motion: Box<dyn dynreg_microscribe_emu::JointMotion>,
    faults: Faults,
) -> Emulator {
    let mut e = Emulator::new(spec, motion, faults);
    let mut out = Vec::new();
    e.receive(b"\xC5noise at another rate IMMC", ms(0), &mut out);
    assert_eq!(out, b"IMMC");
    out.clear();
    e.receive(b"IMMCBEGIN", ms(1), &mut out);
    assert_eq!(
        out, b"IMMCMSCR\0",
        "a second IMMC is echoed again, BEGIN answered"
    );
    assert_eq!(e.mode(), Mode::Session);
    e
}

fn still() -> Box<StillPose> {
    Box::new(StillPose([0.3, -0.2, 0.1, 1.0, -1.0, 0.0, 0.0]))
}

/// Polls every millisecond from `from` to `to`, as the pty loop does.
fn run(e: &mut Emulator, from: u64, to: u64, out: &mut Vec<u8>) {
    for t in from..=to {
        e.poll(ms(t), out);
    }
}

fn ask(e: &mut Emulator, bytes: &[u8], at: Duration) -> Vec<u8> {
    let mut out = Vec::new();
    e.receive(bytes, at, &mut out);
    out
}

#[test]
fn baud_detection_ignores_everything_but_immc() {
    let mut e = Emulator::new(ArmSpec::microscribe_3dx(), still(), Faults::default());
    assert!(ask(&mut e, b"BEGIN\xC0\xC8IMM", ms(0)).is_empty());
    assert_eq!(e.mode(), Mode::BaudDetect);
    assert_eq!(ask(&mut e, b"C", ms(1)), b"IMMC");
    assert_eq!(e.mode(), Mode::AwaitBegin);
}

#[test]
fn every_configuration_command_answers_as_the_reference_says() {
    let spec = ArmSpec::microscribe_3dx();
    let mut e = open(spec.clone(), still(), Faults::default());
    let c0 = ask(&mut e, &[0xC0], ms(2));
    assert_eq!(c0[0], 0xC0);
    assert_eq!(usize::from(c0[1]), PHYSICAL_PARAMETERS_LEN);
    let mut arr = [0u8; PHYSICAL_PARAMETERS_LEN];
    arr.copy_from_slice(&c0[2..]);
    assert_eq!(PhysicalParameters::from_bytes(&arr), spec.physical);
    // bit 7 is ignored on input: 0x40 is 0xC0
    assert_eq!(ask(&mut e, &[0x40], ms(2)), c0);
    let d3 = ask(&mut e, &[0xD3], ms(3));
    assert_eq!(d3[..2], [0xD3, 2]);
    assert_eq!(i16::from_be_bytes([d3[2], d3[3]]), spec.beta_raw);
    let c6 = ask(&mut e, &[0xC6], ms(3));
    assert_eq!(c6.len(), 1 + MAX_FIELD_VALUES_LEN);
    let mut arr = [0u8; MAX_FIELD_VALUES_LEN];
    arr.copy_from_slice(&c6[1..]);
    assert_eq!(
        MaxFieldValues::from_bytes(&arr).counts_per_rev(),
        spec.counts_per_rev
    );
    for (c, s) in [
        (cmd::GET_PRODUCT_NAME, "MicroScribe3D"),
        (cmd::GET_PRODUCT_ID, "MSCR"),
        (cmd::GET_MODEL_NAME, "DX"),
        (cmd::GET_SERIAL_NUMBER, "40937"),
        (cmd::GET_COMMENT, "Standard+Beta"),
        (cmd::GET_PARAMETER_FORMAT, "Format DH0.5"),
    ] {
        let mut want = vec![c];
        want.extend_from_slice(s.as_bytes());
        want.push(0);
        assert_eq!(ask(&mut e, &[c], ms(4)), want);
    }
    assert_eq!(ask(&mut e, &[0xCE], ms(4))[0], 0xCE);
    assert_eq!(ask(&mut e, &[0xC1], ms(4)), [0xC1, 0]);
    assert_eq!(ask(&mut e, &[0xC4, 0x07], ms(4)), [0xC4]);
    assert_eq!(ask(&mut e, &[0xD2, 0x42], ms(4)), [0xD2, 0x42]);
    assert!(
        ask(&mut e, &[0xC3], ms(4)).is_empty(),
        "not in the table: no answer"
    );
    assert_eq!(ask(&mut e, &[0xC2], ms(4)), [0xC2]);
    assert_eq!(
        ask(&mut e, b"END", ms(5)),
        [0xC5],
        "E ends; N and D fall into baud detection"
    );
    assert_eq!(e.mode(), Mode::BaudDetect);
}

#[test]
fn extended_parameters_time_out_on_a_standard_arm() {
    let mut spec = ArmSpec::microscribe_3dx();
    spec.comment = "Standard".into();
    let mut e = open(spec, still(), Faults::default());
    assert!(ask(&mut e, &[0xD3], ms(2)).is_empty());
}

#[test]
fn a_data_request_answers_one_packet_with_the_pose() {
    let mut e = open(ArmSpec::microscribe_3dx(), still(), Faults::default());
    let out = ask(&mut e, &[0x23], ms(50));
    let mut d = PacketDecoder::expecting(DataRequest::TIMESTAMPED_SIX);
    let mut got = Vec::new();
    d.feed(&out, |p| got.push(p));
    assert_eq!(got.len(), 1);
    let (ts, _) = Emulator::latch(ms(50));
    assert_eq!(got[0].timestamp, Some(ts));
    let expected = e.counts_at(ms(50)).map(|c| c.rem_euclid(16384) as u16);
    assert_eq!(got[0].angles(), &expected[..6]);
    assert_eq!(got[0].angles[5], 0, "no sixth encoder");
}

#[test]
fn respond_to_motion_streams_at_the_delay_until_the_next_command() {
    let mut e = open(ArmSpec::microscribe_3dx(), still(), Faults::default());
    let r = RespondToMotion::fixed_rate(DataRequest::TIMESTAMPED_SIX, 9); // 10 ms
    assert_eq!(ask(&mut e, &r.to_command(), ms(0)), [0xCF]);
    let mut out = Vec::new();
    run(&mut e, 0, 101, &mut out);
    assert_eq!(out.len(), 10 * 16, "ten packets in 101 ms at 9 ticks");
    assert_eq!(ask(&mut e, &[0xD2, 1], ms(102)), [0xD2, 1]);
    out.clear();
    run(&mut e, 102, 300, &mut out);
    assert!(out.is_empty(), "any command ends streaming");
}

#[test]
fn respond_to_motion_with_thresholds_answers_motion_only() {
    // joint 0 still for 100 ms, then moving at 1 rad/s
    let motion = |t: f64| {
        let mut q = [0.0; N_ANGLES];
        q[0] = if t < 0.1 { 0.0 } else { t - 0.1 };
        q
    };
    let mut e = open(
        ArmSpec::microscribe_3dx(),
        Box::new(motion),
        Faults::default(),
    );
    let mut r = RespondToMotion::fixed_rate(DataRequest::TIMESTAMPED_SIX, 1);
    r.encoder_thresholds[0] = 26; // 26 counts = 10 ms at 1 rad/s on 16384 counts
    ask(&mut e, &r.to_command(), ms(0));
    let mut out = Vec::new();
    run(&mut e, 0, 99, &mut out);
    assert_eq!(out.len(), 16, "the first packet only, while still");
    out.clear();
    run(&mut e, 100, 199, &mut out);
    let n = out.len() / 16;
    assert!(
        (8..=11).contains(&n),
        "about one packet per 26 counts of motion, got {n}"
    );
}

#[test]
fn home_makes_the_registers_read_their_power_up_values() {
    let motion = |t: f64| {
        let mut q = [0.0; N_ANGLES];
        q[1] = 0.5 * t;
        q
    };
    let mut e = open(
        ArmSpec::microscribe_3dx(),
        Box::new(motion),
        Faults::default(),
    );
    let before = e.counts_at(ms(1000))[1];
    assert!(before > 600);
    ask(&mut e, &[0xC2], ms(1000));
    let (_, latched) = Emulator::latch(ms(1000));
    assert_eq!(e.counts_at(latched)[1], 0);
}

#[test]
fn a_stall_answers_nothing_then_resumes() {
    let mut e = open(
        ArmSpec::microscribe_3dx(),
        still(),
        Faults {
            stall: Some((ms(100), ms(50))),
            ..Faults::default()
        },
    );
    ask(
        &mut e,
        &RespondToMotion::fixed_rate(DataRequest::TIMESTAMPED_SIX, 2).to_command(),
        ms(90),
    );
    assert!(
        ask(&mut e, &[0xC9], ms(120)).is_empty(),
        "input ignored while stalled"
    );
    let mut out = Vec::new();
    run(&mut e, 90, 99, &mut out);
    let before = out.len();
    run(&mut e, 100, 149, &mut out);
    assert_eq!(out.len(), before, "nothing streamed while stalled");
    run(&mut e, 150, 160, &mut out);
    assert!(out.len() > before, "streaming resumes");
}

#[test]
fn garbage_and_drops_are_counted() {
    let mut e = open(
        ArmSpec::microscribe_3dx(),
        still(),
        Faults {
            garbage_every: Some(4),
            drop_every: Some(50),
            ..Faults::default()
        },
    );
    ask(
        &mut e,
        &RespondToMotion::fixed_rate(DataRequest::TIMESTAMPED_SIX, 1).to_command(),
        ms(0),
    );
    let mut out = Vec::new();
    run(&mut e, 0, 1000, &mut out);
    let st = e.stats();
    assert!(st.packets >= 800);
    assert!(st.garbage_bytes >= st.packets / 4);
    assert_eq!(st.dropped_bytes, st.packets * 16 / 50);
    assert_eq!(
        out.len() as u64,
        st.packets * 16 + st.garbage_bytes - st.dropped_bytes
    );
}

#[test]
fn a_garbage_burst_goes_out_once_before_the_next_packet() {
    let mut e = open(ArmSpec::microscribe_3dx(), still(), Faults::default());
    ask(
        &mut e,
        &RespondToMotion::fixed_rate(DataRequest::TIMESTAMPED_SIX, 1).to_command(),
        ms(0),
    );
    let mut out = Vec::new();
    run(&mut e, 0, 10, &mut out);
    let clean = e.stats();
    assert_eq!(clean.garbage_bytes, 0);
    assert_eq!(out.len() as u64, clean.packets * 16);
    e.garbage_burst(40);
    out.clear();
    run(&mut e, 11, 30, &mut out);
    let st = e.stats();
    let packets = st.packets - clean.packets;
    assert!(packets > 2, "{packets} packets");
    assert_eq!(st.garbage_bytes, 40, "the burst once, nothing more");
    assert_eq!(out.len() as u64, packets * 16 + 40);
}

#[test]
fn tables_that_do_not_fit_the_wire_are_refused() {
    let rows = [(0.0, 0.0, 900.0); 6];
    assert!(ArmSpec::from_table(&rows, None, [16384; 6]).is_err());
    let rows = [(0.0, 0.0, 100.0); 6];
    assert!(ArmSpec::from_table(&rows, None, [1, 0, 0, 0, 0, 0]).is_err());
    assert!(ArmSpec::from_table(&rows, Some(7.0), [16384; 6]).is_err());
}
