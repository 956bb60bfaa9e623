//! The operator page in a real browser (Debian's headless chromium, driven by selenium from
//! tests/python/operator_page.py; scripts/test.sh installs both): a closed-loop set against
//! dynreg-sim-rc8 with dynreg-operator, registered and armed. The page shows what `dynreg
//! status` shows; HOLD and DISARM pressed in the browser hold and disarm the gate, recorded
//! in the audit trail with the browser's address; a POST another page could send is 403 and
//! changes nothing; a client that never reads stalls neither the heartbeat nor the page.
//!
//! The screenshot is saved as `<run folder>/operator.png` and, when
//! `DYNREG_OPERATOR_SCREENSHOT` names a file, copied there.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Child, ChildStdin, ChildStdout, Stdio};
use std::time::{Duration, Instant};

use dynreg_messages::service::Topic;
use dynreg_messages::{ControlOp, GateState, ProcessKind, Reasons, RequestRecord};
use dynreg_runtime::Ports;
use dynreg_system_tests::{Set, dynreg_cli, python, repo};
use serde_json::Value;

const HOW: &str = "scripts/test.sh installs chromium, chromium-driver (apt) and \
                   selenium==4.40.0 (pip --target target/pydeps)";

/// The browser, one JSON answer per command.
struct Browser {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Browser {
    fn open(url: &str, profile: &std::path::Path) -> Browser {
        for exe in ["/usr/bin/chromium", "/usr/bin/chromedriver"] {
            assert!(
                std::path::Path::new(exe).exists(),
                "{exe} is missing: {HOW}"
            );
        }
        let mut child = python()
            .arg(repo().join("tests/python/operator_page.py"))
            .arg(url)
            .arg(profile)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot run python3 ({e}); {HOW}"));
        let stdin = child.stdin.take().unwrap();
        let stdout = BufReader::new(child.stdout.take().unwrap());
        Browser {
            child,
            stdin,
            stdout,
        }
    }

    fn ask(&mut self, command: &str) -> Value {
        writeln!(self.stdin, "{command}").expect("the browser driver's stdin");
        let mut line = String::new();
        let n = self
            .stdout
            .read_line(&mut line)
            .expect("the browser driver");
        assert!(
            n > 0,
            "the browser driver ended on {command:?} (its error is above; {HOW})"
        );
        serde_json::from_str(&line).unwrap_or_else(|e| panic!("{e}: {line}"))
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
    }
}

/// `dynreg status --json` of the set.
fn status(set: &Set) -> Value {
    let run = set.path("");
    let (code, out) = dynreg_cli(&[
        "status",
        "--json",
        "--instance",
        &set.instance().to_string(),
        "--run",
        &run.display().to_string(),
        "--config",
        &set.config.display().to_string(),
    ]);
    assert_eq!(code, 0, "dynreg status: {out}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"))
}

/// What `dynreg status` and the page both say: (gate state, registration to arm, armed
/// with, each stage's (name, alive, health)).
type Facts = (String, String, String, Vec<(String, bool, String)>);

fn status_facts(s: &Value) -> Facts {
    let stages = s["stages"].as_array().unwrap();
    let gate = stages.iter().find(|v| v["stage"] == "safety").unwrap();
    let state = gate["state"].as_str().unwrap_or("");
    let first = state.split_whitespace().next().unwrap_or("unknown");
    (
        first.to_owned(),
        s["registration_to_arm"]
            .as_str()
            .unwrap_or("none")
            .to_owned(),
        s["gate_armed_with"]
            .as_str()
            .unwrap_or("nothing")
            .to_owned(),
        stages
            .iter()
            .map(|v| {
                (
                    v["stage"].as_str().unwrap().to_owned(),
                    v["alive"].as_bool().unwrap(),
                    v["health"].as_str().unwrap().to_owned(),
                )
            })
            .collect(),
    )
}

fn page_facts(p: &Value) -> Facts {
    (
        p["gate_state"].as_str().unwrap().to_owned(),
        p["registration"].as_str().unwrap().to_owned(),
        p["armed_with"].as_str().unwrap().to_owned(),
        p["stages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| {
                (
                    v["stage"].as_str().unwrap().to_owned(),
                    v["alive"] == "yes",
                    v["health"].as_str().unwrap().to_owned(),
                )
            })
            .collect(),
    )
}

/// Waits until the page and `dynreg status` say the same (each samples the heartbeats at
/// its own moment); returns both.
fn agree(set: &Set, browser: &mut Browser) -> (Value, Value) {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let page = browser.ask("state");
        let st = status(set);
        if page_facts(&page) == status_facts(&st) {
            return (page, st);
        }
        assert!(
            Instant::now() < deadline,
            "the page and dynreg status disagree:\npage:   {:?}\nstatus: {:?}",
            page_facts(&page),
            status_facts(&st)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// One HTTP/1.0 request on a connection of its own (1.0: the answer is the body as is, to
/// the connection's end, never chunked): (status code, body).
fn http(addr: &str, method: &str, path: &str, headers: &[&str], body: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).expect("connect to the page");
    s.set_read_timeout(Some(Duration::from_secs(15))).unwrap();
    let mut req = format!(
        "{method} {path} HTTP/1.0\r\nHost: {addr}\r\nContent-Length: {}\r\n",
        body.len()
    );
    for h in headers {
        req.push_str(h);
        req.push_str("\r\n");
    }
    req.push_str("\r\n");
    req.push_str(body);
    s.write_all(req.as_bytes()).unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).expect("the page's answer");
    let text = String::from_utf8_lossy(&out).into_owned();
    let code = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line: {text:?}"));
    let body = text
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_owned();
    (code, body)
}

fn gate_is(set: &Set, state: GateState) -> dynreg_messages::StageStatus {
    set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(10), |s| {
        s.state == state.code()
    })
}

#[test]
fn the_operator_page_shows_the_set_and_holds_and_disarms_it_from_a_browser() {
    let mut set = Set::new("op", |t| t);
    set.start_closed_loop(&["--source", "sim", "--profile", "slow-drift"]);
    set.start_kind(ProcessKind::Operator, &["--bind", "127.0.0.1:0"]);
    let beat = set.wait_for_heartbeat(ProcessKind::Operator, Duration::from_secs(20), |s| {
        s.detail.as_str().starts_with("http://")
    });
    let url = beat.detail.as_str().to_owned();
    let addr = url
        .trim_start_matches("http://")
        .trim_end_matches('/')
        .to_owned();
    println!("the page: {url}");
    set.register();
    set.arm();
    gate_is(&set, GateState::Tracking);
    // A few seconds of tracking for the plots.
    set.wait_for_samples(ProcessKind::Output, 2500, Duration::from_secs(30));

    let profile = tempfile::tempdir().unwrap();
    let mut browser = Browser::open(&url, profile.path());
    let (page, st) = agree(&set, &mut browser);
    println!("page:   {:?}", page_facts(&page));
    println!("status: {:?}", status_facts(&st));
    let (state, registration, armed, _) = page_facts(&page);
    assert_eq!(state, "tracking");
    assert_ne!(registration, "none");
    assert_eq!(armed, registration, "armed with the registration in use");
    // The plots have data: the state document the page draws from.
    let (code, doc) = http(&addr, "GET", "/api/state", &[], "");
    assert_eq!(code, 200);
    let doc: Value = serde_json::from_str(&doc).unwrap();
    for plot in ["tracking_error_mm", "e2e_lag_ms", "jaw_speed_mm_s"] {
        let n = doc["plots"][plot].as_array().map_or(0, |a| a.len());
        assert!(n > 50, "{plot}: {n} points");
    }
    let shot = set.path("operator.png");
    let saved = browser.ask(&format!("screenshot {}", shot.display()));
    assert_eq!(saved["saved"], true, "{saved}");
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000);
    if let Ok(copy) = std::env::var("DYNREG_OPERATOR_SCREENSHOT") {
        std::fs::copy(&shot, &copy).unwrap();
        println!("screenshot copied to {copy}");
    }

    // Another page's POST (a form: no header, a simple content type; or a fetch from
    // another origin) is refused and sends nothing: the audit trail's first record from
    // here on is the browser's HOLD below. There is no arm.
    let ports = Ports::new(set.instance(), "operatortestaudit").unwrap();
    let requests = ports
        .polled_subscriber::<RequestRecord>(Topic::Requests, 64)
        .unwrap();
    let form = ["Content-Type: application/x-www-form-urlencoded"];
    assert_eq!(http(&addr, "POST", "/api/hold", &form, "a=1").0, 403);
    assert_eq!(http(&addr, "POST", "/api/disarm", &form, "a=1").0, 403);
    let foreign = [
        "Content-Type: application/json",
        "X-Dynreg-Operator: 1",
        "Origin: http://elsewhere.example",
    ];
    assert_eq!(http(&addr, "POST", "/api/disarm", &foreign, "{}").0, 403);
    let guarded = ["Content-Type: application/json", "X-Dynreg-Operator: 1"];
    assert_eq!(http(&addr, "POST", "/api/arm", &guarded, "{}").0, 404);
    assert_eq!(http(&addr, "POST", "/api/reset", &guarded, "{}").0, 404);
    assert_eq!(http(&addr, "GET", "/api/hold", &[], "").0, 405);
    let after = set.wait_for_heartbeat(ProcessKind::Safety, Duration::from_secs(5), |_| true);
    assert_ne!(
        after.state,
        GateState::Disarmed.code(),
        "a refused POST disarmed"
    );
    assert!(
        !Reasons(after.reasons).contains(Reasons::OPERATOR_HOLD),
        "a refused POST held the gate"
    );

    // A client that sends requests and never reads the answers.
    let mut hog = TcpStream::connect(&addr).unwrap();
    hog.set_write_timeout(Some(Duration::from_secs(2))).unwrap();
    let one = format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\n\r\n");
    for _ in 0..3000 {
        if hog.write_all(one.as_bytes()).is_err() {
            break;
        }
    }
    let hogging = set
        .wait_for_heartbeat(ProcessKind::Operator, Duration::from_secs(5), |_| true)
        .beat;
    // Heartbeats go on (3 s of them) and another client and the browser are served.
    set.wait_for_heartbeat(ProcessKind::Operator, Duration::from_secs(15), |s| {
        s.beat >= hogging + 30
    });
    let (code, _) = http(&addr, "GET", "/api/state", &[], "");
    assert_eq!(code, 200, "another client while one never reads");
    let polls = browser.ask("polls")["polls"].as_u64().unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while browser.ask("polls")["polls"].as_u64().unwrap() < polls + 4 {
        assert!(Instant::now() < deadline, "the page stopped updating");
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(hog);

    // HOLD in the browser: the gate holds, the audit trail names the browser.
    let reply = browser.ask("press hold");
    assert_eq!(reply["accepted"], true, "{reply}");
    let held = gate_is(&set, GateState::Holding);
    assert!(Reasons(held.reasons).contains(Reasons::OPERATOR_HOLD));
    let shown = browser.ask("wait-state holding 10");
    assert_eq!(shown["gate_state"], "holding", "{shown}");
    assert!(
        shown["reasons"]
            .as_array()
            .unwrap()
            .iter()
            .any(|r| r == "operator-hold"),
        "{shown}"
    );
    let (page, st) = agree(&set, &mut browser);
    println!("after HOLD page:   {:?}", page_facts(&page));
    println!("after HOLD status: {:?}", status_facts(&st));
    let operator_pid = set.pid("operator").unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut records = Vec::new();
    let record = loop {
        requests.drain(|r| records.push(*r)).unwrap();
        if let Some(r) = records
            .iter()
            .find(|r| r.request.op == ControlOp::Hold.code())
        {
            break *r;
        }
        assert!(Instant::now() < deadline, "no hold in the audit trail");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(
        records.first().map(|r| r.request.op),
        Some(ControlOp::Hold.code()),
        "a refused POST reached the gate: {records:?}"
    );
    assert_eq!(record.request.pid, operator_pid, "{record:?}");
    let peer = record
        .request
        .peer
        .socket_addr()
        .expect("the browser's address");
    assert!(peer.ip().is_loopback(), "{peer}");
    println!("audit: hold from pid {} for {peer}", record.request.pid);

    // DISARM in the browser.
    let reply = browser.ask("press disarm");
    assert_eq!(reply["accepted"], true, "{reply}");
    gate_is(&set, GateState::Disarmed);
    let shown = browser.ask("wait-state disarmed 10");
    assert_eq!(shown["gate_state"], "disarmed", "{shown}");
    let (page, st) = agree(&set, &mut browser);
    println!("after DISARM page:   {:?}", page_facts(&page));
    println!("after DISARM status: {:?}", status_facts(&st));
    assert_eq!(page_facts(&page).2, "nothing");
    drop(browser);
    set.stop_all();
}
