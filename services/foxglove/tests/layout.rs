//! docs/foxglove/dynreg-layout.json names what dynreg writes: the 3D panel follows the
//! root of the frames' tree, every plotted frame is one the recording and the live view
//! send, and the lag script reads the feedback channel both carry (default instance).

use dynreg_recording::frames::{FRAMES_SUFFIX, frame};

fn layout() -> serde_json::Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/foxglove/dynreg-layout.json"
    );
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[test]
fn the_layout_names_dynreg_s_frames_and_channels() {
    let l = layout();
    let panels = l["configById"].as_object().expect("configById");
    let three_d = &panels["3D!dynreg"];
    assert_eq!(three_d["followTf"], frame::ROBOT_BASE);
    let tf = format!("dynreg/{FRAMES_SUFFIX}");
    assert_eq!(three_d["topics"][&tf]["visible"], true);
    for child in frame::CHILDREN {
        assert_eq!(
            three_d["transforms"][format!("frame:{child}")]["visible"],
            true,
            "{child}"
        );
    }
    // Every plotted frame exists; every panel of the layout tree is configured.
    let mut plotted = 0;
    for (id, panel) in panels {
        for p in panel["paths"].as_array().into_iter().flatten() {
            let value = p["value"].as_str().unwrap();
            if let Some(rest) = value.strip_prefix(&format!("{tf}{{child_frame_id==\"")) {
                let child = rest.split('"').next().unwrap();
                assert!(frame::CHILDREN.contains(&child), "{id}: {value}");
                plotted += 1;
            }
        }
    }
    assert!(plotted >= 12, "{plotted} frame paths plotted");
    let text = l["layout"].to_string();
    for id in panels.keys() {
        assert!(text.contains(id.as_str()), "{id} is not in the layout tree");
    }
    let script = l["userNodes"]["dynreg-lag"]["sourceCode"].as_str().unwrap();
    assert!(script.contains("[\"dynreg/feedback\"]"), "{script}");
    for slot in ["t_sample_ns", "t_out_sent_ns"] {
        assert!(script.contains(slot), "{slot}");
    }
}
