//! `dynreg arm`, `register` and `status` against stand-in stages of this test process (real
//! iceoryx2 services in an instance of their own).

use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use dynreg_messages::service::{ControlService, Instance, Topic};
use dynreg_messages::{ControlOp, ControlReply, ControlRequest, ReplyCode, Target, Text};
use dynreg_runtime::{ControlServer, Ports};

fn instance(tag: &str) -> Instance {
    Instance::new(&format!("cli{}{}", std::process::id(), tag)).unwrap()
}

fn dynreg(instance: &Instance, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args(args)
        .arg("--instance")
        .arg(instance.as_str())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("dynreg runs")
}

/// Runs `dynreg` while `server` answers with `answer`; returns its output and the requests.
fn with_server(
    instance: &Instance,
    args: &[&str],
    server: &ControlServer,
    mut answer: impl FnMut(&ControlRequest) -> ControlReply,
) -> (Output, Vec<ControlRequest>) {
    let mut child = dynreg(instance, args);
    let mut requests = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while child.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "dynreg {args:?} did not finish");
        server
            .serve(|r| {
                requests.push(*r);
                answer(r)
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    (child.wait_with_output().unwrap(), requests)
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn arm_names_the_registration_and_the_request_says_who_asked() {
    let inst = instance("arm");
    let ports = Ports::new(inst.clone(), "safety").unwrap();
    let gate = ports.control_server(ControlService::Gate).unwrap();
    let id = 0x0123_4567_89ab_cdefu64;
    let (out, requests) = with_server(
        &inst,
        &["arm", "--registration", "0123456789abcdef"],
        &gate,
        |r| ControlReply {
            accepted: 1,
            code: ReplyCode::Armed.code(),
            registration_id: r.registration_id,
            message: Text::new("armed"),
            ..ControlReply::default()
        },
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = requests.last().expect("a request reached the gate");
    assert_eq!(ControlOp::from_code(r.op), Some(ControlOp::Arm));
    assert_eq!(r.registration_id, id);
    assert_eq!(r.uid, unsafe { libc::getuid() });
    assert_ne!(r.pid, 0);
    assert_ne!(r.pid, std::process::id(), "the CLI's own pid");
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("arm: ok (armed)") && stdout.contains("registration 0123456789abcdef"),
        "{stdout}"
    );
}

#[test]
fn a_refused_arm_exits_1_with_the_gates_reason() {
    let inst = instance("mis");
    let ports = Ports::new(inst.clone(), "safety").unwrap();
    let gate = ports.control_server(ControlService::Gate).unwrap();
    let (out, _) = with_server(&inst, &["arm", "--registration", "42"], &gate, |_| {
        ControlReply {
            accepted: 0,
            code: ReplyCode::RegistrationMismatch.code(),
            registration_id: 0x77,
            message: Text::new("the newest target carries registration 0000000000000077"),
            ..ControlReply::default()
        }
    });
    assert_eq!(out.status.code(), Some(1));
    let stdout = text(&out.stdout);
    assert!(
        stdout.contains("arm: refused (registration-mismatch)"),
        "{stdout}"
    );
}

#[test]
fn a_gate_that_arms_another_registration_is_told_to_hold() {
    let inst = instance("oth");
    let ports = Ports::new(inst.clone(), "safety").unwrap();
    let gate = ports.control_server(ControlService::Gate).unwrap();
    let (out, requests) = with_server(&inst, &["arm", "--registration", "42"], &gate, |r| {
        ControlReply {
            accepted: 1,
            code: if r.op == ControlOp::Hold.code() {
                ReplyCode::Held.code()
            } else {
                ReplyCode::Armed.code()
            },
            registration_id: 0x77,
            ..ControlReply::default()
        }
    });
    assert!(!out.status.success());
    let ops: Vec<_> = requests
        .iter()
        .filter_map(|r| ControlOp::from_code(r.op))
        .collect();
    assert_eq!(ops.last(), Some(&ControlOp::Hold), "{ops:?}");
    assert!(
        text(&out.stderr).contains("it was told to hold"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn plain_arm_arms_nothing_and_names_the_registration_in_use() {
    let inst = instance("pln");
    let ports = Ports::new(inst.clone(), "registration").unwrap();
    let registration = ports.control_server(ControlService::Registration).unwrap();
    let (out, requests) = with_server(&inst, &["arm"], &registration, |_| ControlReply {
        accepted: 1,
        code: ReplyCode::Report.code(),
        registration_id: 0xfeed,
        message: Text::new("registration 000000000000feed, plan step 0"),
        ..ControlReply::default()
    });
    assert_eq!(out.status.code(), Some(2));
    assert!(
        requests.iter().all(|r| r.op == ControlOp::Query.code()),
        "only a query was sent"
    );
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("dynreg arm --registration 000000000000feed"),
        "{stderr}"
    );
}

#[test]
fn plain_arm_without_a_set_says_so_and_a_bad_id_is_refused() {
    let inst = instance("none");
    let out = dynreg(&inst, &["arm"]).wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("registration does not answer"),
        "{}",
        text(&out.stderr)
    );
    let out = dynreg(&inst, &["arm", "--registration", "xyz"])
        .wait_with_output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("is not a registration id"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn register_prints_how_to_arm_it_and_a_refusal_exits_1() {
    let inst = instance("reg");
    let ports = Ports::new(inst.clone(), "registration").unwrap();
    let registration = ports.control_server(ControlService::Registration).unwrap();
    let (out, _) = with_server(&inst, &["register"], &registration, |_| ControlReply {
        accepted: 1,
        code: ReplyCode::Registered.code(),
        registration_id: 0xabc,
        message: Text::new("captured registration 0000000000000abc"),
        ..ControlReply::default()
    });
    assert!(out.status.success());
    assert!(
        text(&out.stdout).contains("arm it with: dynreg arm --registration 0000000000000abc"),
        "{}",
        text(&out.stdout)
    );
    let (out, _) = with_server(&inst, &["register"], &registration, |_| ControlReply {
        accepted: 0,
        code: ReplyCode::Tracking.code(),
        message: Text::new("the gate is tracking"),
        ..ControlReply::default()
    });
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out.stdout).contains("register: refused (tracking)"),
        "{}",
        text(&out.stdout)
    );
}

#[test]
fn status_shows_who_holds_each_single_writer() {
    let inst = instance("sta");
    let registration = Ports::new(inst.clone(), "registration").unwrap();
    let rogue = Ports::new(inst.clone(), "rogue").unwrap();
    let _targets = registration.publisher::<Target>(Topic::Target).unwrap();
    // Somebody else took the command topic's one publisher.
    let _commands = rogue
        .publisher::<dynreg_messages::Command>(Topic::Command)
        .unwrap();
    let out = dynreg(&inst, &["status", "--json"])
        .wait_with_output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let writer = |service: &str| {
        report["writers"]
            .as_array()
            .unwrap()
            .iter()
            .find(|w| w["service"] == service)
            .unwrap_or_else(|| panic!("no {service} in {report}"))
            .clone()
    };
    let pid = std::process::id();
    let target = writer("target");
    assert_eq!(
        target["holders"][0],
        format!("dynreg.{}.registration (pid {pid})", inst.as_str())
    );
    assert_eq!(target["ok"], true);
    let command = writer("command");
    assert_eq!(
        command["holders"][0],
        format!("dynreg.{}.rogue (pid {pid})", inst.as_str())
    );
    assert_eq!(command["ok"], false);
    assert_eq!(writer("feedback")["holders"].as_array().unwrap().len(), 0);
    // The table says it in words.
    let out = dynreg(&inst, &["status"]).wait_with_output().unwrap();
    let table = text(&out.stdout);
    assert!(table.contains("<- NOT safety"), "{table}");
}

#[test]
fn step_sends_next_prev_and_numbers_to_registration_and_a_refusal_exits_1() {
    let inst = instance("stp");
    let ports = Ports::new(inst.clone(), "registration").unwrap();
    let reg = ports.control_server(ControlService::Registration).unwrap();
    for (word, arg) in [
        ("next", dynreg_messages::PLAN_STEP_NEXT),
        ("prev", dynreg_messages::PLAN_STEP_PREV),
        ("2", 2),
    ] {
        let (out, requests) = with_server(&inst, &["step", word], &reg, |_| ControlReply {
            accepted: 0,
            code: ReplyCode::StepWhileTracking.code(),
            message: Text::new("plan step refused: the gate is tracking"),
            ..ControlReply::default()
        });
        assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
        let r = requests.last().expect("a request reached registration");
        assert_eq!(
            (ControlOp::from_code(r.op), r.arg),
            (Some(ControlOp::PlanStep), arg)
        );
        assert!(
            text(&out.stdout).contains("plan-step: refused (step-while-tracking)"),
            "{}",
            text(&out.stdout)
        );
    }
    // Accepted: the new id to arm is printed.
    let (out, _) = with_server(&inst, &["step", "1"], &reg, |_| ControlReply {
        accepted: 1,
        code: ReplyCode::PlanStepSet.code(),
        registration_id: 0xabc,
        message: Text::new("registration 0000000000000abc: arm it to feed to step 1"),
        ..ControlReply::default()
    });
    assert!(out.status.success());
    assert!(
        text(&out.stdout).contains("arm it with: dynreg arm --registration 0000000000000abc"),
        "{}",
        text(&out.stdout)
    );
    let bad = Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args(["step", "forward"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2), "a usage error");
}

#[test]
fn up_dry_run_prints_the_stage_plan_and_its_heartbeats() {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/dynreg.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args([
            "up",
            "--dry-run",
            "--config",
            config,
            "--output",
            "null",
            "--heartbeats",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let names = text(&out.stdout);
    for stage in ["safety", "registration", "acquisition", "denso-output"] {
        assert!(names.trim().split(',').any(|n| n == stage), "{names}");
    }
    // --heartbeats means nothing without --dry-run: refused, nothing starts.
    let refused = Command::new(env!("CARGO_BIN_EXE_dynreg"))
        .args(["up", "--heartbeats", "--config", config])
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(2));
}
