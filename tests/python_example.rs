//! examples/python/follow.py, with the `iceoryx2` Python package (0.10), follows a running
//! set: what it printed for `<instance>/joints` and `<instance>/command` is exactly what the
//! recording holds for the same samples, and its ctypes mirrors have the Rust types'
//! layout (docs/payloads.md). The recorder of the same set wrote the cell's frames, which
//! Python's `mcap` package reads back in agreement with the recorded targets.
//!
//! Needs `python3` with `iceoryx2==0.10.0` in `target/pydeps` (scripts/test.sh installs it).

use std::collections::HashMap;
use std::io::Read;
use std::mem::{offset_of, size_of};
use std::process::Stdio;
use std::time::{Duration, Instant};

use dynreg_messages::{Command, GateState, JointSample, ProcessKind};
use dynreg_recording::read::Recording;
use dynreg_system_tests::{Set, python, repo};

const HOW: &str = "python3 -m pip install --target target/pydeps iceoryx2==0.10.0 \
                   (scripts/test.sh does it)";

fn follow() -> std::process::Command {
    let mut c = python();
    c.arg(repo().join("examples/python/follow.py"));
    c
}

/// The Rust layout of the fields the Python mirrors declare: path → (offset, size).
macro_rules! fields {
    ($t:ty { $($($p:ident).+ : $f:ty),+ $(,)? }) => {
        HashMap::from([$((
            stringify!($($p).+).replace(' ', ""),
            (offset_of!($t, $($p).+), size_of::<$f>()),
        )),+])
    };
}

/// Field path → (offset, size).
type Fields = HashMap<String, (usize, usize)>;

/// Payload → (size, fields).
fn rust_layouts() -> HashMap<&'static str, (usize, Fields)> {
    use dynreg_messages::{Header, PoseRows, Timeline};
    macro_rules! header {
        ($t:ty) => {
            fields!($t {
                header: Header, header.seq: u64, header.session: u64, header.source: u32,
                header.flags: u32, header.timeline: Timeline,
                header.timeline.t_sample_ns: u64, header.timeline.t_acq_send_ns: u64,
                header.timeline.t_reg_recv_ns: u64, header.timeline.t_reg_send_ns: u64,
                header.timeline.t_gate_recv_ns: u64, header.timeline.t_gate_send_ns: u64,
                header.timeline.t_out_recv_ns: u64, header.timeline.t_out_sent_ns: u64,
                header.timeline.t_out_ack_ns: u64,
            })
        };
    }
    let mut joints = header!(JointSample);
    joints.extend(fields!(JointSample {
        n_joints: u32,
        buttons: u32,
        quality: u32,
        reserved: u32,
        q_rad: [f64; 8],
        counts: [i64; 8],
        device_time_ns: u64,
    }));
    let mut command = header!(Command);
    command.extend(fields!(Command {
        state: u32,
        mode: u32,
        reasons: u32,
        motion_allowed: u32,
        T_D0_D6: PoseRows,
        p_denso: [f64; 6],
        fig: i32,
        reserved: u32,
        q_robot_rad: [f64; 6],
        command_count: u64,
        registration_id: u64,
    }));
    HashMap::from([
        ("JointSample", (size_of::<JointSample>(), joints)),
        ("Command", (size_of::<Command>(), command)),
    ])
}

#[test]
fn the_python_mirrors_have_the_rust_layout() {
    let out = follow()
        .arg("--layout")
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); {HOW}"));
    assert!(
        out.status.success(),
        "follow.py --layout failed ({HOW}): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let python: serde_json::Value = serde_json::from_slice(&out.stdout).expect("layout JSON");
    for (name, (size, rust)) in rust_layouts() {
        let py = &python[name];
        assert_eq!(py["size"].as_u64(), Some(size as u64), "{name}: size");
        assert_eq!(py["align"].as_u64(), Some(8), "{name}: alignment");
        let py_fields = py["fields"].as_object().expect("fields");
        let mut names: Vec<&String> = py_fields.keys().collect();
        names.sort();
        let mut expected: Vec<&String> = rust.keys().collect();
        expected.sort();
        assert_eq!(names, expected, "{name}: the fields Python declares");
        for (field, (offset, size)) in &rust {
            let got = &py_fields[field.as_str()];
            assert_eq!(
                (got[0].as_u64(), got[1].as_u64()),
                (Some(*offset as u64), Some(*size as u64)),
                "{name}.{field}: (offset, size) in Python"
            );
        }
    }
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

#[test]
fn follow_py_prints_what_the_set_recorded() {
    let mut set = Set::new("py", |t| t);
    let recording = set.path("recording.mcap");
    let store = set.path("registration.json").display().to_string();
    set.start_kind(
        ProcessKind::Recorder,
        &["--out", &recording.display().to_string()],
    );
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "slow-drift"],
    );
    set.wait_until_up(
        &[
            ProcessKind::Recorder,
            ProcessKind::Output,
            ProcessKind::Safety,
            ProcessKind::Registration,
        ],
        Duration::from_secs(20),
    );
    set.register();
    set.arm();

    // 1000 joint samples: 2 s at 500 Hz.
    let mut child = follow()
        .args([
            "--instance",
            &set.instance,
            "--count",
            "1000",
            "--wait",
            "20",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); {HOW}"));
    // Read its output as it comes (a full pipe would stop it).
    let mut out_pipe = child.stdout.take().unwrap();
    let mut err_pipe = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        out_pipe.read_to_string(&mut text).map(|_| text)
    });
    let errors = std::thread::spawn(move || {
        let mut text = String::new();
        err_pipe.read_to_string(&mut text).map(|_| text)
    });
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("follow.py did not print 1000 joint samples within 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = reader.join().unwrap().unwrap();
    let stderr = errors.join().unwrap().unwrap();
    assert!(status.success(), "follow.py failed ({HOW}):\n{stderr}");
    set.stop_all();

    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{l:?}: {e}")))
        .collect();
    assert_eq!(
        lines.first().map(|l| l["topic"].clone()),
        Some("ready".into())
    );
    let printed_joints: Vec<&serde_json::Value> =
        lines.iter().filter(|l| l["topic"] == "joints").collect();
    let printed_commands: Vec<&serde_json::Value> =
        lines.iter().filter(|l| l["topic"] == "command").collect();
    assert!(
        printed_joints.len() >= 1000,
        "{} joint samples printed",
        printed_joints.len()
    );
    assert!(
        printed_commands.len() >= 500,
        "only {} commands printed for {} joint samples",
        printed_commands.len(),
        printed_joints.len()
    );

    let r = Recording::read(&recording).expect("the recording");
    let joints: HashMap<(u64, u64), &JointSample> = r
        .joints
        .iter()
        .map(|s| ((s.payload.header.session, s.payload.header.seq), &s.payload))
        .collect();
    let commands: HashMap<u64, &Command> = r
        .commands
        .iter()
        .map(|c| (c.payload.command_count, &c.payload))
        .collect();

    let mut last_seq = 0;
    for line in &printed_joints {
        let key = (
            line["session"].as_u64().unwrap(),
            line["seq"].as_u64().unwrap(),
        );
        let recorded = joints
            .get(&key)
            .unwrap_or_else(|| panic!("printed {line} is not in the recording"));
        assert!(key.1 > last_seq, "seq went backwards at {line}");
        last_seq = key.1;
        assert_eq!(
            line["t_sample_ns"].as_u64(),
            Some(recorded.header.timeline.t_sample_ns)
        );
        let n = recorded.n_joints as usize;
        assert_eq!(
            floats(&line["q_rad"]),
            recorded.q_rad[..n].to_vec(),
            "q_rad of {line}"
        );
    }
    let mut tracking = 0;
    for line in &printed_commands {
        let count = line["command_count"].as_u64().unwrap();
        let recorded = commands
            .get(&count)
            .unwrap_or_else(|| panic!("printed {line} is not in the recording"));
        assert_eq!(line["seq"].as_u64(), Some(recorded.header.seq), "{line}");
        assert_eq!(
            line["session"].as_u64(),
            Some(recorded.header.session),
            "{line}"
        );
        let state = GateState::from_code(recorded.state).expect("a state");
        assert_eq!(line["state"].as_str(), Some(state.name()), "{line}");
        assert_eq!(
            line["motion_allowed"].as_u64(),
            Some(recorded.motion_allowed.into())
        );
        assert_eq!(
            floats(&line["T_D0_D6"]),
            recorded.T_D0_D6.to_vec(),
            "pose of {line}"
        );
        tracking += usize::from(state == GateState::Tracking);
    }
    // Armed before the script started: what it follows is a set that tracks.
    assert!(
        tracking > 0,
        "no printed command was Tracking:\n{}",
        set.log("safety")
    );

    // The recorder wrote the cell's frames: Python's standard mcap reader reads them, and
    // the implant site agrees with the recorded targets.
    let out = python()
        .arg(repo().join("services/recording/tests/python/frames.py"))
        .arg(&recording)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "frames.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let frames: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let targets_at: HashMap<u64, &dynreg_messages::Target> = r
        .targets
        .iter()
        .map(|t| (t.payload.header.timeline.t_sample_ns, &t.payload))
        .collect();
    let mut per_child: HashMap<String, usize> = HashMap::new();
    for f in &frames {
        assert_eq!(f["topic"], format!("{}/tf", set.instance));
        let data = &f["data"];
        let child = data["child_frame_id"].as_str().unwrap().to_owned();
        *per_child.entry(child.clone()).or_default() += 1;
        if child == "implant" {
            let t_ns = data["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000
                + data["timestamp"]["nsec"].as_u64().unwrap();
            let target = targets_at
                .get(&t_ns)
                .expect("an implant frame of a recorded target");
            let p = &target.T_D0_implant;
            for (axis, i) in [("x", 3), ("y", 7), ("z", 11)] {
                assert_eq!(
                    data["translation"][axis].as_f64(),
                    Some(p[i] / 1000.0),
                    "{f}"
                );
            }
        }
    }
    for child in dynreg_recording::frames::frame::CHILDREN {
        assert!(
            per_child.get(child).copied().unwrap_or(0) > 0,
            "no {child} frame: {per_child:?}"
        );
    }
    // At most 50 a second of each moving frame.
    let first = r
        .targets
        .first()
        .unwrap()
        .payload
        .header
        .timeline
        .t_sample_ns;
    let last = r
        .targets
        .last()
        .unwrap()
        .payload
        .header
        .timeline
        .t_sample_ns;
    let span_s = (last - first) as f64 / 1e9;
    assert!(
        per_child["implant"] as f64 <= span_s * 50.0 + 2.0,
        "{per_child:?} in {span_s} s"
    );
}
