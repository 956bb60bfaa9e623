//! dynreg-foxglove against a running set: a WebSocket client (tungstenite, not the
//! Foxglove SDK) connects to the process, subscribes to `<instance>/tf` and receives the
//! cell's frames; the implant site it receives is one the recorder recorded. A view stopped
//! with SIGSTOP delays nothing, and serves again when continued.

use std::net::TcpStream;
use std::time::{Duration, Instant};

use dynreg_messages::ProcessKind;
use dynreg_recording::read::Recording;
use dynreg_system_tests::{Set, free_port, wait_for_tcp};
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

type Client = WebSocket<MaybeTlsStream<TcpStream>>;

fn read(client: &mut Client) -> Option<Message> {
    match client.read() {
        Ok(m) => Some(m),
        Err(tungstenite::Error::Io(e))
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) =>
        {
            None
        }
        Err(e) => panic!("reading from dynreg-foxglove: {e}"),
    }
}

#[test]
fn a_websocket_client_receives_the_cell_s_frames_from_a_running_set() {
    let mut set = Set::new("fox", |t| t);
    let recording = set.path("recording.mcap");
    set.start_kind(
        ProcessKind::Recorder,
        &["--out", &recording.display().to_string()],
    );
    set.start_kind(ProcessKind::Output, &["--mode", "null"]);
    set.start_kind(ProcessKind::Safety, &[]);
    let store = set.path("registration.json").display().to_string();
    set.start_kind(ProcessKind::Registration, &["--store", &store]);
    let port = free_port().to_string();
    set.start_kind(
        ProcessKind::Foxglove,
        &["--bind", "127.0.0.1", "--port", &port],
    );
    set.start_kind(
        ProcessKind::Acquisition,
        &["--source", "sim", "--profile", "slow-drift"],
    );
    set.wait_until_up(
        &[ProcessKind::Recorder, ProcessKind::Foxglove],
        Duration::from_secs(20),
    );
    let address = format!("127.0.0.1:{port}");
    assert!(
        wait_for_tcp(&address, Duration::from_secs(10)),
        "dynreg-foxglove does not listen on {address}:\n{}",
        set.log("foxglove")
    );

    let mut request = format!("ws://{address}").into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut client, _) = tungstenite::connect(request).expect("dynreg-foxglove accepts");
    if let MaybeTlsStream::Plain(s) = client.get_ref() {
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    }
    let tf_topic = format!("{}/tf", set.instance);
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut frames: Vec<serde_json::Value> = Vec::new();
    let mut subscribed = false;
    while frames.len() < 10 {
        assert!(
            Instant::now() < deadline,
            "{} frames within 20 s (subscribed: {subscribed}):\n{}",
            frames.len(),
            set.log("foxglove")
        );
        match read(&mut client) {
            Some(Message::Text(text)) => {
                let v: serde_json::Value = serde_json::from_str(&text).unwrap();
                if v["op"] != "advertise" {
                    continue;
                }
                for c in v["channels"].as_array().unwrap() {
                    if c["topic"] == tf_topic {
                        assert_eq!(c["schemaName"], "foxglove.FrameTransform");
                        assert_eq!(c["encoding"], "json");
                        let subscribe = serde_json::json!({
                            "op": "subscribe",
                            "subscriptions": [{ "id": 3, "channelId": c["id"] }],
                        });
                        client.send(Message::text(subscribe.to_string())).unwrap();
                        subscribed = true;
                    }
                }
            }
            Some(Message::Binary(b)) => {
                assert_eq!(
                    (b[0], u32::from_le_bytes(b[1..5].try_into().unwrap())),
                    (1, 3)
                );
                frames.push(serde_json::from_slice(&b[13..]).unwrap());
            }
            _ => {}
        }
    }
    // A stalled view (stopped, with a client connected) slows nothing: the output goes on
    // handling every sample while the view's subscribers overflow.
    let pid = set.pid("foxglove").expect("dynreg-foxglove runs") as i32;
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    let before = set.wait_for_heartbeat(ProcessKind::Output, Duration::from_secs(10), |_| true);
    let after = set.wait_for_samples(ProcessKind::Output, 1000, Duration::from_secs(20));
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    assert!(after.samples >= before.samples + 1000);
    // And it resumes serving.
    let resumed = set.wait_for_heartbeat(ProcessKind::Foxglove, Duration::from_secs(10), |_| true);
    assert_eq!(resumed.pid, pid as u32);
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut more = 0;
    while more < 5 {
        assert!(Instant::now() < deadline, "no frames after SIGCONT");
        if let Some(Message::Binary(_)) = read(&mut client) {
            more += 1;
        }
    }
    drop(client);
    assert!(set.running("foxglove"), "{}", set.log("foxglove"));
    set.stop_all();

    // Live frames are stamped in wall time; the values are the recording's. Every implant
    // site received is one of a recorded target's (no registration needed for it).
    let r = Recording::read(&recording).expect("the recording");
    let recorded: Vec<[f64; 3]> = r
        .targets
        .iter()
        .map(|t| {
            let p = &t.payload.T_D0_implant;
            [p[3] / 1000.0, p[7] / 1000.0, p[11] / 1000.0]
        })
        .collect();
    let implants: Vec<&serde_json::Value> = frames
        .iter()
        .filter(|f| f["child_frame_id"] == "implant")
        .collect();
    assert!(!implants.is_empty(), "no implant frame among {frames:?}");
    for f in implants {
        assert_eq!(f["parent_frame_id"], "robot_base");
        let t = &f["translation"];
        let xyz = [
            t["x"].as_f64().unwrap(),
            t["y"].as_f64().unwrap(),
            t["z"].as_f64().unwrap(),
        ];
        assert!(recorded.contains(&xyz), "{f} is no recorded implant site");
        // Wall time: after 2020.
        assert!(
            f["timestamp"]["sec"].as_u64().unwrap() > 1_577_836_800,
            "{f}"
        );
    }
}
