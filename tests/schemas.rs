//! Every message of a recorded run validates against its own channel's schema, judged by a
//! standard JSON-schema validator that is not dynreg's (Python's `jsonschema`, installed by
//! scripts/test.sh into target/pydeps), and the cell's frames also against Foxglove's
//! published `foxglove.FrameTransform` schema (tests/data/foxglove). The run is the closed
//! loop against the simulated controller on the sinusoid, registered and armed, so every
//! channel carries messages: joints, targets, commands, feedback, heartbeats, requests, the
//! digitizer model, the frames and the simulation's truth; signed encoder counts go negative
//! and the output's HRESULTs are signed.

use std::time::Duration;

use dynreg_messages::ProcessKind;
use dynreg_system_tests::{Set, python, repo};

const HOW: &str = "python3 -m pip install --target target/pydeps jsonschema==4.26.0 mcap==1.6.0 \
                   (scripts/test.sh does it)";

#[test]
fn every_message_of_a_run_validates_against_its_channels_schema_and_foxgloves() {
    let mut set = Set::new("schemas", |t| t);
    let recording = set.start_closed_loop(&["--source", "sim", "--profile", "sinusoid"]);
    set.register();
    set.arm();
    // Two seconds of 500 Hz commands reached the output after arming.
    set.wait_for_samples(ProcessKind::Output, 1000, Duration::from_secs(30));
    set.stop_all();

    let out = python()
        .arg(repo().join("tests/python/validate_schemas.py"))
        .arg(&recording)
        .arg(repo().join("tests/data/foxglove/FrameTransform.json"))
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 ({e}); {HOW}"));
    assert!(
        out.status.success(),
        "validate_schemas.py failed ({HOW}): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let topics: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let topics = topics.as_object().expect("topics");
    let instance = set.instance();
    for suffix in [
        "joints",
        "target",
        "command",
        "feedback",
        "status",
        "requests",
        "digitizer",
        "tf",
        "truth",
    ] {
        let topic = format!("{}/{suffix}", instance.as_str());
        let entry = topics
            .get(&topic)
            .unwrap_or_else(|| panic!("no channel {topic} in the recording: {topics:?}"));
        assert!(entry["messages"].as_u64().unwrap() > 0, "{topic}: {entry}");
    }
    for (topic, entry) in topics {
        assert_eq!(entry["schema_encoding"], "jsonschema", "{topic}: {entry}");
        assert_eq!(
            entry["schema_valid"], true,
            "{topic}: the schema itself: {entry}"
        );
        assert_eq!(
            entry["invalid"].as_u64(),
            Some(0),
            "{topic}: messages that fail their own schema: {entry}"
        );
        if entry["schema"] == "foxglove.FrameTransform" {
            assert_eq!(
                entry["foxglove_invalid"].as_u64(),
                Some(0),
                "{topic}: frames that fail Foxglove's published schema: {entry}"
            );
        }
    }
    println!(
        "{}",
        topics
            .iter()
            .map(|(t, e)| format!("{t}: {} messages ({})", e["messages"], e["schema"]))
            .collect::<Vec<_>>()
            .join("\n")
    );
}
