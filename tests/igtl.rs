//! dynreg-igtl against an OpenIGTLink client that is not dynreg's own code: Python's pyigtl
//! (0.3.4, installed by scripts/test.sh into target/pydeps). It receives the transforms with
//! valid CRC-64s and values that agree with the recording; its plan transform is refused
//! with `[igtl] accept_plans` off (the default), the sender's TCP peer in registration's
//! log. With it on, a 31 mm move is refused as too large, and a small one is a proposal that
//! changes nothing until an operator accepts it with `dynreg plan accept` (refused while
//! tracking), after which the gate holds on the new id. And a client that never reads stalls
//! nothing: the pipeline keeps its rate and the reading client keeps receiving.
//!
//! `DYNREG_PYTHON` and `DYNREG_PYDEPS` override the interpreter and the folder. Without
//! pyigtl the test fails and says what is missing: it never skips.

use std::net::TcpStream;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use dynreg_messages::service::ControlService;
use dynreg_messages::{ControlOp, GateState, ProcessKind, ReplyCode};
use dynreg_recording::read::Recording;
use dynreg_system_tests::{Set, free_port, repo, wait_for_tcp};

const HOW: &str =
    "python3 -m pip install --target target/pydeps pyigtl==0.3.4 (scripts/test.sh does it)";

fn python(args: &[&str]) -> Vec<serde_json::Value> {
    python_script("igtl_client.py", args)
}

/// Runs `tests/python/<script>` with `args`; its JSON lines.
fn python_script(script: &str, args: &[&str]) -> Vec<serde_json::Value> {
    let exe = std::env::var("DYNREG_PYTHON").unwrap_or_else(|_| "python3".into());
    let pydeps = std::env::var("DYNREG_PYDEPS")
        .map(PathBuf::from)
        .unwrap_or_else(|_| repo().join("target/pydeps"));
    let out = Command::new(exe)
        .env("PYTHONPATH", pydeps)
        .arg(repo().join("tests/python").join(script))
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); {HOW}"));
    assert!(
        out.status.success(),
        "{script} {args:?} failed ({HOW}): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

/// A simulated set (null output) with dynreg-igtl on a free port (`accept_plans` as
/// given); registered and armed.
fn start(tag: &str, accept_plans: bool) -> (Set, u16) {
    let port = free_port();
    let mut set = Set::new(tag, |t| {
        t.replace(
            "[igtl]\nenabled = true\n",
            &format!("[igtl]\nenabled = true\nport = {port}\naccept_plans = {accept_plans}\n"),
        )
    });
    let recording = set.path("recording.mcap").display().to_string();
    let store = set.path("registration.json").display().to_string();
    set.start_kind(ProcessKind::Recorder, &["--out", &recording]);
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "slow-drift"],
    );
    set.start_kind(ProcessKind::Igtl, &[]);
    assert!(
        wait_for_tcp(&format!("127.0.0.1:{port}"), Duration::from_secs(20)),
        "dynreg-igtl does not listen on {port}:\n{}",
        set.log("igtl")
    );
    set.register();
    set.arm();
    (set, port)
}

fn close(a: f64, b: f64) -> bool {
    // float32 on the wire: 1e-7 relative, about 1e-4 mm at 1 m.
    (a - b).abs() <= 1e-4 * (1.0 + b.abs())
}

/// The 4x4 a JSON record carries, as dynreg's row-major 3x4.
fn rows_of(record: &serde_json::Value) -> [f64; 12] {
    let m = record["matrix"].as_array().expect("matrix");
    let mut rows = [0.0; 12];
    for r in 0..3 {
        for c in 0..4 {
            rows[4 * r + c] = m[r][c].as_f64().unwrap();
        }
    }
    rows
}

#[test]
fn pyigtl_receives_the_cell_with_valid_crcs_and_its_plan_is_vetted() {
    let (mut set, port) = start("igtl", false);
    let port_s = port.to_string();
    let records = python(&[&port_s, "receive", "3"]);
    let summary = records.last().expect("a summary line");
    let checked = summary["crc_checked"].as_u64().unwrap();
    assert!(checked > 100, "{summary}");
    assert_eq!(
        summary["crc_bad"].as_u64(),
        Some(0),
        "every CRC-64 valid: {summary}"
    );
    // The messages of version 2 (those with the message id the recording is matched by).
    let of = |device: &str| -> Vec<&serde_json::Value> {
        records
            .iter()
            .filter(|r| r["device"] == device && r["header_version"] == 2)
            .collect()
    };
    let targets = of("ImplantTarget");
    let commanded = of("DrillCommanded");
    let actual = of("DrillActual");
    let status = of("GateStatus");
    assert!(
        targets.len() > 20 && commanded.len() > 20 && actual.len() > 20,
        "{summary}"
    );
    assert!(
        status
            .iter()
            .any(|s| s["error_name"] == "tracking" && s["code"] == 1),
        "{status:?}"
    );
    // pyigtl said it speaks header version 2 (a GET_STATUS): what came before the server read
    // that is version 1, everything after it version 2.
    let messages = &records[..records.len() - 1];
    let first_v2 = messages
        .iter()
        .position(|r| r["header_version"] == 2)
        .expect("version 2 after the client's GET_STATUS");
    assert!(
        messages[..first_v2]
            .iter()
            .all(|r| r["header_version"] == 1)
            && messages[first_v2..]
                .iter()
                .all(|r| r["header_version"] == 2),
        "versions: {:?}",
        messages
            .iter()
            .map(|r| &r["header_version"])
            .collect::<Vec<_>>()
    );

    // A client of the OpenIGTLink library before version 3 (header version 1 only, never
    // sends): written from the specification, it gets every device in version 1, CRCs valid.
    let v1 = python_script("igtl_v1_client.py", &[&port.to_string(), "2"]);
    let summary = v1.last().expect("a summary line");
    assert_eq!(summary["other_version"].as_u64(), Some(0), "{summary}");
    assert_eq!(summary["crc_bad"].as_u64(), Some(0), "{summary}");
    for device in ["ImplantTarget", "DrillCommanded", "DrillActual"] {
        let n = v1
            .iter()
            .filter(|r| r["device"] == device && r["type"] == "TRANSFORM" && r["body_size"] == 48)
            .count();
        assert!(n > 20, "{device}: {n} TRANSFORMs of 48 bytes; {summary}");
    }
    assert!(
        v1.iter()
            .any(|r| r["device"] == "GateStatus" && r["error_name"] == "tracking"),
        "{summary}"
    );

    // The plan: refused with accept_plans off (the default), whatever the gate does; the
    // sender's TCP peer is named in registration's log; nothing changes.
    let armed = set.registration_in_use();
    let refused = &python(&[&port_s, "plan", "1", "2", "3"])[0];
    assert_eq!(refused["type"], "STATUS");
    assert_eq!(
        refused["error_name"],
        ReplyCode::PlansNotAccepted.name(),
        "{refused}"
    );
    assert_eq!(
        refused["subcode"].as_u64(),
        Some(u64::from(ReplyCode::PlansNotAccepted.code()))
    );
    assert!(
        refused["status_message"]
            .as_str()
            .unwrap_or("")
            .contains("127.0.0.1:"),
        "the sender is named: {refused}"
    );
    assert_eq!(
        set.registration_in_use(),
        armed,
        "a refused plan changes nothing"
    );
    let log = set.log("registration");
    assert!(
        log.lines().any(|l| l.contains("plans-not-accepted")
            && l.contains("peer")
            && l.contains("127.0.0.1:")),
        "registration logs the refusal with the peer:\n{log}"
    );
    set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |s| {
        s.state == GateState::Tracking.code() && s.registration_id == armed
    });

    // Values that agree with the recording: each message's id is the payload's seq.
    set.stop_all();
    let rec = Recording::read(&set.path("recording.mcap")).expect("recording");
    let check = |received: &[&serde_json::Value], recorded: &dyn Fn(u64) -> Vec<[f64; 12]>| {
        let mut matched = 0;
        for r in received {
            let seq = r["message_id"].as_u64().unwrap();
            let got = rows_of(r);
            let candidates = recorded(seq);
            assert!(!candidates.is_empty(), "seq {seq} is not in the recording");
            if candidates
                .iter()
                .any(|c| c.iter().zip(got.iter()).all(|(a, b)| close(*b, *a)))
            {
                matched += 1;
            }
        }
        matched
    };
    let tool = dynreg_config::CellConfig::load(&set.config)
        .unwrap()
        .T_D6_tool();
    let drill = |rows: &[f64; 12]| {
        let flange = dynreg_kinematics::pose::from_rows(rows).unwrap();
        dynreg_kinematics::pose::to_rows(&(flange * tool))
    };
    let n = check(&targets, &|seq| {
        rec.targets
            .iter()
            .filter(|t| t.payload.header.seq as u32 as u64 == seq)
            .map(|t| t.payload.T_D0_implant)
            .collect()
    });
    assert_eq!(n, targets.len(), "every target as recorded");
    let n = check(&commanded, &|seq| {
        rec.commands
            .iter()
            .filter(|c| c.payload.header.seq as u32 as u64 == seq && c.payload.motion_allowed != 0)
            .map(|c| drill(&c.payload.T_D0_D6))
            .collect()
    });
    assert_eq!(n, commanded.len(), "every commanded drill tip as recorded");
    let n = check(&actual, &|seq| {
        rec.feedback
            .iter()
            .filter(|f| f.payload.header.seq as u32 as u64 == seq && f.payload.pose_valid != 0)
            .map(|f| drill(&f.payload.T_D0_D6_actual))
            .collect()
    });
    assert_eq!(n, actual.len(), "every actual drill tip as recorded");
}

#[test]
fn a_client_that_never_reads_stalls_nothing() {
    let (set, port) = start("igtlslow", false);
    // Connects and never reads a byte.
    let silent = TcpStream::connect(("127.0.0.1", port)).unwrap();
    let from = set.wait_for_heartbeat(ProcessKind::Igtl, Duration::from_secs(5), |_| true);
    // The pipeline goes on (3 s of samples through to the output) while the server keeps
    // queueing for a client that takes nothing. (Its dropping once the socket buffers and
    // the queue are full is services/igtl/tests/clients.rs, on a mock clock.)
    set.wait_for_samples(ProcessKind::Output, 1500, Duration::from_secs(30));
    let records = python(&[&port.to_string(), "receive", "2"]);
    let targets = records
        .iter()
        .filter(|r| r["device"] == "ImplantTarget")
        .count();
    assert!(targets > 20, "the reading client still receives: {targets}");
    let now = set.wait_for_heartbeat(ProcessKind::Igtl, Duration::from_secs(5), |s| {
        s.beat > from.beat + 5
    });
    assert!(now.samples > from.samples, "the server kept producing");
    drop(silent);
}

/// `dynreg plan ARGS` against the set; (exit status, stdout).
fn dynreg_plan(set: &Set, args: &[&str]) -> (bool, String) {
    let out = Command::new(dynreg_system_tests::bin("dynreg"))
        .arg("plan")
        .args(args)
        .args(["--instance", &set.instance])
        .output()
        .expect("dynreg");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

#[test]
fn with_accept_plans_a_network_plan_is_a_bounded_proposal_until_accepted() {
    let (set, port) = start("igtlprop", true);
    let port_s = port.to_string();
    let armed = set.registration_in_use();
    // The attack of issue 18: a 31 mm move of the implant from the network. Refused.
    let far = &python(&[&port_s, "plan", "1", "2", "3"])[0];
    assert_eq!(
        far["error_name"],
        ReplyCode::PlanChangeTooLarge.name(),
        "{far}"
    );
    assert_eq!(set.registration_in_use(), armed);
    // 2 mm: kept as a proposal, used by nothing: the gate tracks the armed id on.
    let near = &python(&[&port_s, "plan", "2", "30", "-10"])[0];
    assert_eq!(near["error_name"], ReplyCode::PlanProposed.name(), "{near}");
    let message = near["status_message"].as_str().unwrap().to_owned();
    let id: u32 = message
        .split_whitespace()
        .nth(1)
        .and_then(|w| w.parse().ok())
        .unwrap_or_else(|| panic!("no proposal id in {message:?}"));
    assert_eq!(set.registration_in_use(), armed, "a proposal is not used");
    let from = set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |_| true);
    let later = set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |s| {
        s.beat > from.beat + 2
    });
    assert_eq!(
        (later.state, later.registration_id),
        (GateState::Tracking.code(), armed),
        "the gate tracks the armed registration on"
    );
    // The operator reads it: sender and change.
    let (ok, shown) = dynreg_plan(&set, &["show"]);
    assert!(ok, "{shown}");
    assert!(
        shown.contains(&format!("proposal {id} from 127.0.0.1:"))
            && shown.contains("moves 2.00 mm"),
        "{shown}"
    );
    assert!(
        shown.contains("before: implant (0.00, 30.00, -10.00) mm")
            && shown.contains("after:  implant (2.00, 30.00, -10.00) mm"),
        "{shown}"
    );
    // Accepting while the gate tracks is refused.
    let (ok, text) = dynreg_plan(&set, &["accept", &id.to_string()]);
    assert!(!ok, "{text}");
    assert!(
        text.contains(ReplyCode::AcceptWhileTracking.name()),
        "{text}"
    );
    assert_eq!(set.registration_in_use(), armed);
    // Held: accepted, under a new id the gate holds on until it is armed.
    set.require(
        ControlService::Gate,
        ControlOp::Hold,
        Duration::from_secs(5),
        &["safety"],
    );
    set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |s| {
        s.state == GateState::Holding.code()
    });
    std::thread::sleep(Duration::from_millis(50));
    let (ok, text) = dynreg_plan(&set, &["accept", &id.to_string()]);
    assert!(ok, "{text}");
    assert!(
        text.contains("arm it with: dynreg arm --registration"),
        "{text}"
    );
    let after = set.registration_in_use();
    assert!(after != 0 && after != armed, "{armed:016x} -> {after:016x}");
    set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |s| {
        dynreg_messages::Reasons(s.reasons).contains(dynreg_messages::Reasons::NOT_REGISTERED)
    });
    // (A busy machine may answer no-fresh-target for a moment: asked again.)
    let mut rearm = set.arm_naming(armed);
    for _ in 0..50 {
        if rearm.code != ReplyCode::NoFreshTarget.code() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
        rearm = set.arm_naming(armed);
    }
    assert_eq!(
        rearm.code,
        ReplyCode::RegistrationMismatch.code(),
        "{}",
        rearm.message
    );
    // It is gone: nothing pending.
    let (ok, shown) = dynreg_plan(&set, &["show"]);
    assert!(ok && shown.contains("no plan proposal pending"), "{shown}");
}
