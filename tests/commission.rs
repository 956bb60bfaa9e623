//! The first bench day's commissioning check (docs/commissioning.md), on the real processes:
//! `dynreg commission robot` against a real `dynreg-sim-rc8` over TCP (pass on the normal
//! controller; fail on a controller with a flipped joint sign or the other P angle
//! convention; only reads, as the controller's own call log shows), arming a configuration
//! that names a real controller refused until it passed, and `dynreg commission digitizer`
//! against `dynreg-microscribe-emu` on a pseudo-terminal (pass, and fail on a configured
//! table the arm does not have).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dynreg_config::CellConfig;
use dynreg_config::commissioning::{
    self, ArmPermit, Permit, Section, Verdict, digitizer_hash, hash_text, robot_hash,
};
use dynreg_messages::service::ControlService;
use dynreg_messages::{ControlOp, ProcessKind, ReplyCode};
use dynreg_sim_rc8::call_log;
use dynreg_system_tests::{Set, commission_robot, dynreg_cli, point_config_at, repo};

/// The shipped start pose has J1 = J4 = J6 = 0 and the drill straight down: a wrong sign of
/// those joints, or the other angle convention, would not show. The bench procedure jogs
/// the arm away from such a pose first; here the simulated arm starts at one (inside the
/// gate's workspace, so the closed loop can arm there).
const INFORMATIVE_HOME: &str = "home_deg = [10.0, 30.0, 120.0, 15.0, 30.0, 20.0]";
const SHIPPED_HOME: &str = "home_deg = [0.0, 30.0, 125.0, 0.0, 25.0, 0.0]";

fn informative(text: String) -> String {
    assert!(text.contains(SHIPPED_HOME), "the shipped robot home moved");
    text.replace(SHIPPED_HOME, INFORMATIVE_HOME)
}

fn real(text: String) -> String {
    assert!(text.contains("controller = \"simulated\""));
    text.replace("controller = \"simulated\"", "controller = \"real\"")
}

/// Points the set's configuration at `address` (the controller the test started).
fn section(config: &Path, robot: bool) -> Section {
    let cell = CellConfig::load(config).unwrap();
    let record = commissioning::load(&cell.commissioning_path())
        .unwrap()
        .expect("a record");
    if robot {
        record.robot
    } else {
        record.digitizer
    }
    .expect("the section")
}

fn failed(s: &Section) -> Vec<String> {
    s.failed_items().into_iter().map(str::to_owned).collect()
}

/// Starts the simulated controller with `extra` and its call log, points the configuration
/// at it; returns the call log's path.
fn controller(set: &mut Set, extra: &[&str]) -> (String, PathBuf) {
    let calls = set.path("calls.jsonl");
    let calls_s = calls.display().to_string();
    let mut args = vec!["--call-log", calls_s.as_str()];
    args.extend_from_slice(extra);
    let address = set.start_sim_rc8(&args);
    point_config_at(&set.config, &address);
    (address, calls)
}

/// Every call the controller served was a read, and there were reads.
fn assert_read_only(calls: &Path) {
    let calls = call_log::read(calls).unwrap();
    assert!(
        calls.iter().any(|c| c.function == VARIABLE_GET_VALUE),
        "{calls:?}"
    );
    let writes: Vec<_> = calls.iter().filter(|c| !c.is_read_only()).collect();
    assert!(
        writes.is_empty(),
        "the check wrote to the controller: {writes:?}"
    );
}

/// b-CAP's Variable_GetValue (docs/bcap.md).
const VARIABLE_GET_VALUE: i32 = 101;

#[test]
fn the_robot_check_passes_on_the_normal_controller_and_only_reads() {
    let mut set = Set::new("cmok", |t| real(informative(t)));
    let (address, calls) = controller(&mut set, &[]);
    let (code, out) = commission_robot(&set.config);
    assert_eq!(code, 0, "{out}\n{}", set.log("sim-rc8"));
    assert!(out.contains("robot: pass"), "{out}");
    for item in ["still", "joint-limits", "position", "orientation", "fig"] {
        assert!(out.contains(&format!("pass  {item}")), "{item}: {out}");
    }
    let s = section(&set.config, true);
    let cell = CellConfig::load(&set.config).unwrap();
    assert_eq!(s.verdict, Verdict::Pass);
    assert!(failed(&s).is_empty(), "{s:?}");
    assert_eq!(s.cell_hash, hash_text(robot_hash(&cell)));
    assert!(s.device.contains(&address), "{}", s.device);
    assert!(s.readings.iter().any(|r| r.name == "joints_deg"));
    assert!(matches!(
        ArmPermit::from_cell(&cell).evaluate(),
        Permit::Passed { .. }
    ));
    assert_read_only(&calls);
}

#[test]
fn the_robot_check_fails_on_a_controller_with_a_flipped_joint_sign() {
    let mut set = Set::new("cmflip", |t| real(informative(t)));
    let (_, calls) = controller(&mut set, &["--flip-joint", "5"]);
    let (code, out) = commission_robot(&set.config);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("robot: fail"), "{out}");
    assert!(out.contains("with J5 of the other sign"), "{out}");
    let s = section(&set.config, true);
    assert_eq!(s.verdict, Verdict::Fail);
    let f = failed(&s);
    assert!(f.contains(&"orientation".to_owned()), "{f:?}");
    assert!(f.contains(&"fig".to_owned()), "{f:?}");
    let cell = CellConfig::load(&set.config).unwrap();
    assert!(matches!(
        ArmPermit::from_cell(&cell).evaluate(),
        Permit::Refused(commissioning::NotCommissioned::Failed { .. })
    ));
    assert_read_only(&calls);
}

#[test]
fn the_robot_check_fails_on_a_controller_with_the_other_angle_convention() {
    let mut set = Set::new("cmangles", |t| real(informative(t)));
    let (_, calls) = controller(&mut set, &["--p-angles", "zyx-fixed"]);
    let (code, out) = commission_robot(&set.config);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("composes P's angles the other way"), "{out}");
    let s = section(&set.config, true);
    assert_eq!(failed(&s), vec!["orientation".to_owned()], "{out}");
    assert_read_only(&calls);
}

#[test]
fn the_robot_check_fails_at_a_pose_that_proves_nothing() {
    // The shipped home: J1 = J4 = J6 = 0, drill straight down.
    let mut set = Set::new("cmblind", real);
    controller(&mut set, &[]);
    let (code, out) = commission_robot(&set.config);
    assert_eq!(code, 1, "{out}");
    let f = failed(&section(&set.config, true));
    assert!(f.contains(&"informative-joints".to_owned()), "{f:?}");
}

/// Waits until `dynreg status` prints a `commissioned:` line containing `want`.
fn status_says(set: &Set, want: &str) -> String {
    let config = set.config.display().to_string();
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        let (_, out) = dynreg_cli(&["status", "--instance", &set.instance, "--config", &config]);
        let line = out
            .lines()
            .find(|l| l.starts_with("commissioned:"))
            .unwrap_or("")
            .to_owned();
        if line.contains(want) {
            return line;
        }
        assert!(Instant::now() < until, "status never said {want:?}:\n{out}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn a_real_controller_is_armed_only_after_the_check_passed() {
    // A real controller and a live source (the emulated MicroScribe): the cell needs both
    // checks, and a synthetic source would be refused by the gate whatever the record says.
    let mut set = Set::new("cmarm", |t| {
        real(informative(t)).replace("source = \"sim\"", "source = \"microscribe\"")
    });
    let (address, _) = controller(&mut set, &[]);
    let port = arm(&mut set);
    let config = set.config.display().to_string();
    // The digitizer check first: it needs the serial line the acquisition will hold.
    let (code, out) = commission_digitizer(&config, &port);
    assert_eq!(code, 0, "{out}\n{}", set.log("microscribe-emu"));
    set.start_kind(
        ProcessKind::Output,
        &["--mode", "variable", "--address", &address],
    );
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &[]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "microscribe", "--port", &port],
    );
    set.wait_until_up(
        &[
            ProcessKind::Output,
            ProcessKind::Safety,
            ProcessKind::Registration,
            ProcessKind::Acquisition,
        ],
        Duration::from_secs(30),
    );
    let id = set.register().registration_id;

    // The robot not checked: refused by the gate itself, typed.
    let reply = set.arm_naming(id);
    assert_eq!(reply.accepted, 0, "{}", reply.message);
    assert_eq!(
        reply.code,
        ReplyCode::NotCommissioned.code(),
        "{}",
        reply.message
    );
    status_says(&set, "not commissioned");

    // The check, while the set runs (read-only: the output's own connection goes on).
    let (code, out) = commission_robot(&set.config);
    assert_eq!(code, 0, "{out}");
    let line = status_says(&set, "passed");
    assert!(
        line.contains(&section(&set.config, true).checked_utc),
        "{line}"
    );

    // Now the gate arms.
    let reply = set.control_naming(
        ControlService::Gate,
        ControlOp::Arm,
        0,
        id,
        Duration::from_secs(10),
    );
    assert_eq!(reply.code, ReplyCode::Armed.code(), "{}", reply.message);
    set.stop_all();
}

#[test]
fn the_shipped_configuration_names_the_simulated_controller() {
    let set = Set::new("cmsim", |t| t);
    let cell = CellConfig::load(&set.config).unwrap();
    assert_eq!(ArmPermit::from_cell(&cell).evaluate(), Permit::Simulated);
    status_says(&set, "simulated controller");
}

/// Starts the emulated MicroScribe answering from the shipped configuration; its pty link.
/// `dynreg commission digitizer --config CONFIG --port PORT`: its exit code and output.
fn commission_digitizer(config: &str, port: &str) -> (i32, String) {
    dynreg_cli(&[
        "commission",
        "digitizer",
        "--config",
        config,
        "--port",
        port,
    ])
}

fn arm(set: &mut Set) -> String {
    let shipped = repo().join("config/dynreg.toml").display().to_string();
    set.start_microscribe_emu(&["--config", &shipped])
        .display()
        .to_string()
}

const NOMINAL_ELBOW: &str = "alpha_deg = -0.04\na_mm = 260.50";

#[test]
fn the_digitizer_check_passes_on_the_arms_own_table_and_fails_on_another() {
    let mut set = Set::new("cmdig", |t| {
        real(t).replace("source = \"sim\"", "source = \"microscribe\"")
    });
    let port = arm(&mut set);
    let config = set.config.display().to_string();
    let (code, out) = commission_digitizer(&config, &port);
    assert_eq!(code, 0, "{out}\n{}", set.log("microscribe-emu"));
    assert!(out.contains("digitizer: pass"), "{out}");
    let s = section(&set.config, false);
    let cell = CellConfig::load(&set.config).unwrap();
    assert_eq!(s.verdict, Verdict::Pass);
    assert_eq!(s.cell_hash, hash_text(digitizer_hash(&cell)));
    assert!(s.device.contains("EMU-0001"), "{}", s.device);
    // A microscribe cell needs the robot too: the digitizer alone does not arm.
    assert!(matches!(
        ArmPermit::from_cell(&cell).evaluate(),
        Permit::Refused(commissioning::NotCommissioned::Missing { .. })
    ));

    // A configured table 1 mm off on the elbow: fail, the arm's own table printed.
    let text = std::fs::read_to_string(&set.config).unwrap();
    assert!(text.contains(NOMINAL_ELBOW), "the shipped elbow row moved");
    let other = set.config.with_file_name("other.toml");
    std::fs::write(
        &other,
        text.replace(NOMINAL_ELBOW, "alpha_deg = -0.04\na_mm = 261.50"),
    )
    .unwrap();
    let other_s = other.display().to_string();
    let (code, out) = commission_digitizer(&other_s, &port);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("fail  dh[2]"), "{out}");
    assert!(out.contains("[[digitizer.dh]]"), "{out}");
    let s = section(&other, false);
    assert_eq!(failed(&s), vec!["dh[2]".to_owned()]);
    // The first configuration's record is its own, untouched.
    assert_eq!(section(&set.config, false).verdict, Verdict::Pass);
}
