//! The live view's server, as the Foxglove app meets it: a WebSocket client (tungstenite,
//! not the SDK's own code) negotiates the SDK's subprotocol, finds the `<instance>/tf`
//! channel advertised with Foxglove's FrameTransform schema, subscribes and receives the
//! frames the view made from the pipeline's payloads; a client that never reads delays
//! nothing.

use std::net::TcpStream;
use std::time::{Duration, Instant};

use dynreg_foxglove::{Input, LiveServer, LiveView, Publication, ViewChannel};
use dynreg_kinematics::pose::{from_translation_xyz_fixed_deg, to_rows};
use dynreg_messages::service::Instance;
use dynreg_messages::{Target, TargetFlags};
use dynreg_recording::frames::{CellFrames, FrameTransform};
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

type Client = WebSocket<MaybeTlsStream<TcpStream>>;

fn connect(port: u16) -> Client {
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (socket, response) = tungstenite::connect(request).expect("the server accepts");
    assert_eq!(
        response.headers()["Sec-WebSocket-Protocol"],
        "foxglove.sdk.v1"
    );
    if let MaybeTlsStream::Plain(s) = socket.get_ref() {
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    }
    socket
}

/// The next message, or None after a read timeout.
fn next(client: &mut Client) -> Option<Message> {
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
        Err(e) => panic!("reading from the server: {e}"),
    }
}

/// Reads until the advertisement of `topic`; returns its channel (the JSON object).
fn advertised(client: &mut Client, topic: &str) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        if let Some(Message::Text(text)) = next(client) {
            let v: serde_json::Value = serde_json::from_str(&text).unwrap();
            if v["op"] == "advertise"
                && let Some(c) = v["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["topic"] == topic)
            {
                return c.clone();
            }
        }
    }
    panic!("{topic} was not advertised within 10 s");
}

fn subscribe(client: &mut Client, subscription: u32, channel: &serde_json::Value) {
    let request = serde_json::json!({
        "op": "subscribe",
        "subscriptions": [{ "id": subscription, "channelId": channel["id"] }],
    });
    client.send(Message::text(request.to_string())).unwrap();
}

fn targets(view: &mut LiveView, from: u64, n: u64) -> Vec<Publication> {
    let mut out = Vec::new();
    for i in from..from + n {
        let mut t = Target::default();
        t.header.seq = i + 1;
        t.header.timeline.t_sample_ns = 1_000_000_000 + i * 2_000_000;
        t.flags = TargetFlags::REGISTERED.bits();
        let a = i as f64 * 0.01;
        t.T_D0_implant = to_rows(&from_translation_xyz_fixed_deg(
            [600.0 + a, 0.0, 300.0],
            [a, 0.0, 0.0],
        ));
        t.T_D0_D6 = to_rows(&from_translation_xyz_fixed_deg(
            [600.0, 0.0, 500.0],
            [180.0, 0.0, a],
        ));
        view.process(Input::Target(&t), &mut out);
    }
    out
}

#[test]
fn a_websocket_client_receives_the_frame_transforms() {
    let instance = Instance::new("fxlive").unwrap();
    let server = LiveServer::start(&instance, [127, 0, 0, 1].into(), 0).expect("the server starts");
    let port = server.port();
    assert_ne!(port, 0);
    let mut view = LiveView::new(
        CellFrames::new(
            from_translation_xyz_fixed_deg([400.0, -200.0, 0.0], [0.0, 0.0, 90.0]),
            from_translation_xyz_fixed_deg([0.0, 0.0, 150.0], [0.0; 3]),
        ),
        0,
    );

    let mut client = connect(port);
    let tf = advertised(&mut client, "fxlive/tf");
    assert_eq!(tf["schemaName"], "foxglove.FrameTransform");
    assert_eq!(tf["encoding"], "json");
    assert_eq!(tf["schemaEncoding"], "jsonschema");
    let schema: serde_json::Value = serde_json::from_str(tf["schema"].as_str().unwrap()).unwrap();
    assert_eq!(schema["title"], "foxglove.FrameTransform");
    // The live frames are stamped in wall-clock time, and the schema says so.
    let stamp = schema["properties"]["timestamp"]["description"]
        .as_str()
        .unwrap();
    assert!(stamp.contains("CLOCK_REALTIME"), "{stamp}");
    subscribe(&mut client, 7, &tf);

    // The SDK's server speaks `foxglove.sdk.v1` only: a client offering only the older
    // `foxglove.websocket.v1` is refused at the handshake (docs/foxglove.md says so).
    let mut old = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    old.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.websocket.v1".parse().unwrap(),
    );
    match tungstenite::connect(old) {
        Err(tungstenite::Error::Http(response)) => {
            assert_eq!(response.status().as_u16(), 400, "{response:?}")
        }
        other => panic!("a foxglove.websocket.v1-only client: {other:?}"),
    }

    // A second client subscribes and never reads: it must delay neither publishing nor
    // the first client.
    let mut stalled = connect(port);
    let tf2 = advertised(&mut stalled, "fxlive/tf");
    subscribe(&mut stalled, 1, &tf2);

    // Publish until the subscription is in place and frames arrive (the server applies a
    // subscription asynchronously: earlier frames go to nobody).
    let mut from = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut received: Vec<(u64, FrameTransform)> = Vec::new();
    let mut sent: Vec<FrameTransform> = Vec::new();
    while received.len() < 20 {
        assert!(
            Instant::now() < deadline,
            "only {} frames within 20 s",
            received.len()
        );
        for p in targets(&mut view, from, 50) {
            assert_eq!(p.channel, ViewChannel::Frames);
            server.publish(&p);
            sent.push(serde_json::from_slice(&p.json).unwrap());
        }
        from += 50;
        while let Some(m) = next(&mut client) {
            if let Message::Binary(b) = m {
                // Opcode 1 (message data), subscription id, log time (LE), the JSON.
                assert_eq!(b[0], 1);
                assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
                let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
                received.push((log_time, serde_json::from_slice(&b[13..]).unwrap()));
            }
        }
    }
    // Exactly what the view made, in order, stamped with the frames' own times.
    let first = sent
        .iter()
        .position(|f| *f == received[0].1)
        .expect("a sent frame");
    for (i, (log_time, frame)) in received.iter().enumerate() {
        assert_eq!(frame, &sent[first + i]);
        assert_eq!(*log_time, frame.timestamp.to_ns());
    }
    let children: std::collections::BTreeSet<&str> =
        received.iter().map(|(_, f)| &*f.child_frame_id).collect();
    assert!(
        children.contains("implant") && children.contains("tool_target"),
        "{children:?}"
    );

    // 20 000 more frames with the stalled client connected: publishing returns (the
    // SDK's per-client backlog drops the oldest), and the first client still gets the
    // newest.
    for p in targets(&mut view, from, 100_000) {
        server.publish(&p);
    }
    let newest = targets(&mut view, from + 100_000, 10);
    let deadline = Instant::now() + Duration::from_secs(20);
    let want: FrameTransform = serde_json::from_slice(&newest.last().unwrap().json).unwrap();
    let mut got_newest = false;
    while !got_newest {
        assert!(
            Instant::now() < deadline,
            "the newest frame did not arrive within 20 s"
        );
        for p in &newest {
            server.publish(p);
        }
        while let Some(m) = next(&mut client) {
            if let Message::Binary(b) = m {
                let f: FrameTransform = serde_json::from_slice(&b[13..]).unwrap();
                got_newest |= f == want;
            }
        }
    }
    assert_eq!(server.clients(), 2);
    drop(stalled);
    server.stop();
}
