//! JSON schemas (schema encoding `jsonschema`) for the recorded payloads.
//!
//! A schema is generated from the shape of the payload's serialized default value, so it can
//! never list a field the encoding does not write or miss one it does; the descriptions come
//! from the table below (the wire's doc comments, shortened), and code fields list their codes
//! from the messages crate's own tables. Every `type` is a single JSON type name, the subset
//! Foxglove's schema parser understands.

use dynreg_messages::{
    ControlOp, GateMode, GateState, HeaderFlags, Health, ModelOrigin, OutputMode, OutputRefusal,
    OutputStatus, ProcessKind, Reasons, ReplyCode, SampleQuality, Scheduling, Source, TargetFlags,
};
use serde_json::{Map, Value, json};

use super::Recordable;

/// The schema encoding written to the MCAP schema record.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The message encoding written to every channel.
pub const MESSAGE_ENCODING: &str = "json";

/// The JSON schema of `T`, as bytes for the MCAP schema record.
pub fn schema_bytes<T: Recordable>() -> Vec<u8> {
    // A default value of a wire type always serializes (plain numbers, arrays and strings).
    let shape = serde_json::to_value(T::default()).unwrap_or(Value::Null);
    let mut root = schema_of(T::SCHEMA_NAME, "", &shape);
    if let Value::Object(m) = &mut root {
        m.insert(
            "$schema".into(),
            Value::from("https://json-schema.org/draft/2020-12/schema"),
        );
        m.insert("title".into(), Value::from(T::SCHEMA_NAME));
        m.insert("description".into(), Value::from(T::DESCRIPTION));
    }
    serde_json::to_vec_pretty(&root).unwrap_or_default()
}

fn schema_of(type_name: &str, path: &str, value: &Value) -> Value {
    let mut s = match value {
        Value::Object(fields) => {
            let mut props = Map::new();
            for (k, v) in fields {
                let child = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                props.insert(k.clone(), schema_of(type_name, &child, v));
            }
            let required: Vec<Value> = fields.keys().map(|k| Value::from(k.as_str())).collect();
            json!({ "type": "object", "properties": props, "required": required })
        }
        Value::Array(items) => {
            let item = items
                .first()
                .map(|v| schema_of(type_name, &format!("{path}[]"), v))
                .unwrap_or_else(|| json!({}));
            json!({ "type": "array", "items": item, "minItems": items.len(), "maxItems": items.len() })
        }
        // A non-finite float is recorded as null (`json::encode_into`).
        Value::Number(n) if n.is_f64() => json!({ "type": ["number", "null"] }),
        // The schema is derived from a default value, whose 0 says nothing of the field's
        // sign (encoder counts, FIG and HRESULTs go negative): no bound below.
        Value::Number(_) => json!({ "type": "integer" }),
        Value::String(_) => json!({ "type": "string" }),
        Value::Bool(_) => json!({ "type": "boolean" }),
        Value::Null => json!({}),
    };
    if let (Value::Object(m), Some(d)) = (&mut s, describe(type_name, path)) {
        m.insert("description".into(), Value::from(d));
    }
    s
}

fn codes(all: &[(u32, &'static str)]) -> String {
    all.iter()
        .map(|(c, n)| format!("{c} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

macro_rules! code_list {
    ($t:ty) => {
        codes(
            &<$t>::ALL
                .iter()
                .map(|v| (v.code(), v.name()))
                .collect::<Vec<_>>(),
        )
    };
}

macro_rules! bit_list {
    ($t:ty) => {
        codes(
            &<$t>::NAMED
                .iter()
                .map(|(b, n)| (b.bits(), *n))
                .collect::<Vec<_>>(),
        )
    };
}

/// The description of the field at `path` (dotted, `[]` for array items) of `type_name`.
fn describe(type_name: &str, path: &str) -> Option<String> {
    let float_note = " Non-finite values are recorded as null.";
    let common = match path {
        "header" => Some("The common header: seq, session, source, flags, timeline.".into()),
        "header.seq" => {
            Some("Sample number, set once by acquisition (starts at 1 per session).".into())
        }
        "header.session" => Some(
            "Random id of the acquisition process that produced the sample (u64; JavaScript \
             readers may round it)."
                .into(),
        ),
        "header.source" => Some(format!("Acquisition source code: {}.", code_list!(Source))),
        "header.flags" => Some(format!("HeaderFlags bits: {}.", bit_list!(HeaderFlags))),
        "header.timeline" => {
            Some("When each stage touched this sample, CLOCK_MONOTONIC ns, 0 = not reached.".into())
        }
        "header.timeline.t_sample_ns" => Some("Encoder read completed.".into()),
        "header.timeline.t_acq_send_ns" => Some("Acquisition published the sample.".into()),
        "header.timeline.t_reg_recv_ns" => Some("Registration received it.".into()),
        "header.timeline.t_reg_send_ns" => Some("Registration published the target.".into()),
        "header.timeline.t_gate_recv_ns" => Some("The gate received the target.".into()),
        "header.timeline.t_gate_send_ns" => Some("The gate published its command.".into()),
        "header.timeline.t_out_recv_ns" => Some("The output received the command.".into()),
        "header.timeline.t_out_sent_ns" => {
            Some("The output handed the command to the socket.".into())
        }
        "header.timeline.t_out_ack_ns" => {
            Some("The controller's reply arrived (0 when none).".into())
        }
        _ => None,
    };
    if common.is_some() {
        return common;
    }
    let pose = "Row-major top three rows of a homogeneous matrix \
                [r11 r12 r13 x r21 r22 r23 y r31 r32 r33 z], mm.";
    let s: String = match (type_name, path) {
        ("dynreg.JointSample", "n_joints") => {
            "How many entries of q_rad and counts are valid.".into()
        }
        ("dynreg.JointSample", "buttons") => {
            "Button and pedal bits as the device reports them.".into()
        }
        ("dynreg.JointSample", "quality") => {
            format!("SampleQuality bits: {}.", bit_list!(SampleQuality))
        }
        (_, "reserved") => "Reserved, zero.".into(),
        ("dynreg.JointSample", "q_rad") => format!(
            "Joint angles, rad, after counts-per-revolution scaling (no DH offset or sign).{float_note}"
        ),
        ("dynreg.JointSample", "counts") => "Raw unwrapped encoder counts.".into(),
        ("dynreg.JointSample", "device_time_ns") => {
            "The device's own timestamp, unwrapped, ns (0 = none).".into()
        }
        ("dynreg.Target", "T_D0_D6") => {
            format!("T_D0_D6*: the flange target in the robot base. {pose}{float_note}")
        }
        ("dynreg.Target", "T_D0_implant") => {
            format!("T_D0_implant: the implant site (jaw) in the robot base. {pose}{float_note}")
        }
        ("dynreg.Target", "q_digitizer_rad") => {
            format!("The digitizer joints the target was computed from, rad.{float_note}")
        }
        (_, "registration_id") => "Identity of the registration in use (0 = none).".into(),
        ("dynreg.Target", "flags") => format!("TargetFlags bits: {}.", bit_list!(TargetFlags)),
        ("dynreg.Target", "plan_step") => {
            "Treatment-plan step applied (0 = the captured relation).".into()
        }
        ("dynreg.Target", "T_D0_D6_measured") => format!(
            "T_D0_D6* from the measured jaw pose, before latency compensation. {pose}{float_note}"
        ),
        ("dynreg.Target", "compensation") => {
            "CompensationFlags bits: 1 on, 2 predicted, 4 horizon-clamped, 8 distance-clamped, \
             16 reset, 32 jump, 64 faded (docs/tracking.md)."
                .into()
        }
        ("dynreg.Target", "horizon_us") => {
            "How far ahead T_D0_D6 was predicted, us (0 = not predicted).".into()
        }
        ("dynreg.Truth", "kind") => "TruthKind code: 1 jaw, 2 robot.".into(),
        ("dynreg.Truth", "t_true_ns") => "When the pose is true, CLOCK_MONOTONIC ns.".into(),
        ("dynreg.Truth", "pose") => format!(
            "Jaw: T_D0_implant from exact encoder angles; robot: T_D0_D6 of the arm model. {pose}{float_note}"
        ),
        ("dynreg.Truth", "q_rad") => {
            format!("The exact joints the pose was computed from, rad.{float_note}")
        }
        ("dynreg.Target", "quality") => format!(
            "SampleQuality bits of the joint sample it came from: {}.",
            bit_list!(SampleQuality)
        ),
        ("dynreg.Command", "state") => format!("GateState code: {}.", code_list!(GateState)),
        ("dynreg.Command", "mode") => format!("GateMode code: {}.", code_list!(GateMode)),
        ("dynreg.Command", "reasons") => format!("Reasons bits: {}.", bit_list!(Reasons)),
        ("dynreg.Command", "motion_allowed") => {
            "Non-zero when the output may move the robot to T_D0_D6.".into()
        }
        ("dynreg.Command", "T_D0_D6") => {
            format!(
                "The flange pose to command (target, or last safe pose while holding). {pose}{float_note}"
            )
        }
        ("dynreg.Command", "p_denso") => {
            format!("The same pose as DENSO P: X, Y, Z (mm), RX, RY, RZ (deg).{float_note}")
        }
        ("dynreg.Target", "plan_remaining_um") => {
            "While a move along the plan is under way: the distance still to feed, um (0 = none).".into()
        }
        ("dynreg.Command", "fig") => "DENSO figure of the chosen IK branch.".into(),
        ("dynreg.Command", "q_robot_rad") => {
            format!("Robot joints of the IK solution, rad, controller convention.{float_note}")
        }
        (_, "command_count") => "Counts the gate's commands, synthetic ones included.".into(),
        ("dynreg.Feedback", "output_mode") => {
            format!("OutputMode code: {}.", code_list!(OutputMode))
        }
        ("dynreg.Feedback", "status") => {
            format!("OutputStatus code: {}.", code_list!(OutputStatus))
        }
        ("dynreg.Feedback", "hresult") => {
            "The controller's HRESULT for the last call (0 = S_OK).".into()
        }
        ("dynreg.Feedback", "pose_valid") => {
            "Non-zero when T_D0_D6_actual holds a pose read back from the robot.".into()
        }
        ("dynreg.Feedback", "T_D0_D6_actual") => {
            format!("The robot's actual flange pose. {pose}{float_note}")
        }
        ("dynreg.Feedback", "p_actual") => {
            format!("The actual pose as DENSO P: X, Y, Z (mm), RX, RY, RZ (deg).{float_note}")
        }
        ("dynreg.Feedback", "q_actual_rad") => {
            format!("The robot's actual joints, rad, when known.{float_note}")
        }
        ("dynreg.Feedback", "t_feedback_ns") => {
            "When the actual pose was read (monotonic ns).".into()
        }
        ("dynreg.Feedback", "refusal") => format!(
            "OutputRefusal code (0 = not refused; a refused command moved nothing): {}.",
            code_list!(OutputRefusal)
        ),
        ("dynreg.Feedback", "reference_valid") => {
            "Non-zero when T_D0_D6_reference is valid.".into()
        }
        ("dynreg.Feedback", "joints_valid") => {
            "Non-zero when q_actual_rad holds the joints read back (zero: unknown).".into()
        }
        ("dynreg.Feedback", "fig_actual") => {
            "The arm's DENSO FIG read back with the actual pose; -1 when unknown.".into()
        }
        ("dynreg.Feedback", "t_published_ns") => {
            "When the output published this feedback (monotonic ns; 0 = unknown).".into()
        }
        ("dynreg.Feedback", "T_D0_D6_reference") => format!(
            "The pose the output measures the next command's step from (last sent, or the actual pose after a reconnect). {pose}{float_note}"
        ),
        ("dynreg.StageStatus", "stage") => format!("ProcessKind code: {}.", code_list!(ProcessKind)),
        ("dynreg.StageStatus", "pid") => "The process id.".into(),
        ("dynreg.StageStatus", "t_ns") => "When this heartbeat was sent (monotonic ns).".into(),
        ("dynreg.StageStatus", "beat") => "Heartbeat counter of this process.".into(),
        ("dynreg.StageStatus", "session") => "The acquisition session the stage last saw.".into(),
        ("dynreg.StageStatus", "state") => {
            "GateState code (gate), OutputStatus code (output), 0 elsewhere.".into()
        }
        ("dynreg.StageStatus", "reasons") => {
            "Active Reasons bits (gate) or SampleQuality bits (acquisition).".into()
        }
        ("dynreg.StageStatus", "mode") => {
            "GateMode (gate), OutputMode (output) or Source (acquisition) code.".into()
        }
        ("dynreg.StageStatus", "health") => format!("Health code: {}.", code_list!(Health)),
        ("dynreg.StageStatus", "scheduling") => format!(
            "Scheduling code (0 = not recorded): {}.",
            code_list!(Scheduling)
        ),
        ("dynreg.StageStatus", "rt_priority") => {
            "The SCHED_FIFO priority when scheduling is fifo, else 0.".into()
        }
        ("dynreg.StageStatus", "samples") => "Samples handled since start.".into(),
        ("dynreg.StageStatus", "late_periods") => "Periods skipped as too late.".into(),
        ("dynreg.StageStatus", "errors") => "Errors since start.".into(),
        ("dynreg.StageStatus", "last_seq") => "The last seq handled.".into(),
        ("dynreg.StageStatus", "rate_hz") => "Sample rate over the last second, Hz.".into(),
        ("dynreg.StageStatus", "input_age_ns") => {
            "Age of the newest input, ns (u64::MAX when none yet).".into()
        }
        ("dynreg.StageStatus", "holds") => "Holds begun since start (the gate).".into(),
        ("dynreg.StageStatus", "cpu_ns") => {
            "CPU time the process has used since it started, ns (0: not reported).".into()
        }
        ("dynreg.StageStatus", "period_ns") => {
            "Nominal period of the samples the stage produces, ns (acquisition; 0 elsewhere or not reported).".into()
        }
        ("dynreg.StageStatus", "detail") => "A short human-readable note.".into(),
        ("dynreg.DigitizerModel", "model_id") => {
            "Identifies the DH table (a hash of the rows, never 0).".into()
        }
        ("dynreg.DigitizerModel", "origin") => {
            format!("ModelOrigin code: {}.", code_list!(ModelOrigin))
        }
        ("dynreg.DigitizerModel", "n_joints") => "Rows in use.".into(),
        ("dynreg.DigitizerModel", "rows") => {
            "Modified-DH rows, digitizer base to tip (rad, mm).".into()
        }
        ("dynreg.DigitizerModel", "rows[].alpha_rad") => "alpha_{i-1}, rad.".into(),
        ("dynreg.DigitizerModel", "rows[].a_mm") => "a_{i-1}, mm.".into(),
        ("dynreg.DigitizerModel", "rows[].d_mm") => "d_i, mm.".into(),
        ("dynreg.DigitizerModel", "rows[].theta_offset_rad") => {
            "Added to sign * q to give theta_i, rad.".into()
        }
        ("dynreg.DigitizerModel", "rows[].sign") => "+1 or -1.".into(),
        ("dynreg.DigitizerModel", "rows[].beta_rad") => {
            "BETA tilt, rad (when has_beta is non-zero).".into()
        }
        ("dynreg.DigitizerModel", "rows[].min_rad") => {
            "Lowest joint value, rad (when has_limits is non-zero).".into()
        }
        ("dynreg.DigitizerModel", "rows[].max_rad") => "Highest joint value, rad.".into(),
        ("dynreg.DigitizerModel", "rows[].has_beta") => "Non-zero when BETA is set.".into(),
        ("dynreg.DigitizerModel", "rows[].has_limits") => "Non-zero when limits are set.".into(),
        ("dynreg.DigitizerModel", "counts_per_rev") => {
            "Encoder counts per revolution per joint (0 = no encoder).".into()
        }
        ("dynreg.DigitizerModel", "device") => "Product, model and serial of the arm.".into(),
        ("dynreg.RequestRecord", "t_ns") => "When the reply was sent (monotonic ns).".into(),
        ("dynreg.RequestRecord", "seq") => {
            "Counts the requests this server process answered (1 = its first).".into()
        }
        ("dynreg.RequestRecord", "service") => {
            "The control service that answered: 1 gate, 2 registration.".into()
        }
        ("dynreg.RequestRecord", "server_pid") => "The pid of the server that answered.".into(),
        ("dynreg.RequestRecord", "request") => "The request as served.".into(),
        ("dynreg.RequestRecord", "request.op") => {
            format!("ControlOp code: {}.", code_list!(ControlOp))
        }
        ("dynreg.RequestRecord", "request.arg") => {
            "The op's argument (a GateMode code for set-mode, a plan step, ...).".into()
        }
        ("dynreg.RequestRecord", "request.token") => "The requester's token.".into(),
        ("dynreg.RequestRecord", "request.pid") => {
            "The requesting process (as iceoryx2 records the client's node).".into()
        }
        ("dynreg.RequestRecord", "request.uid") => {
            "The requesting process's uid, as it reports it.".into()
        }
        ("dynreg.RequestRecord", "request.pose") => {
            format!("A pose the request carries (when has_pose is non-zero). {pose}{float_note}")
        }
        ("dynreg.RequestRecord", "request.has_pose") => {
            "Non-zero when pose was set by the requester.".into()
        }
        ("dynreg.RequestRecord", "request.peer") => {
            "The network peer a relay (dynreg-igtl) received the request from.".into()
        }
        ("dynreg.RequestRecord", "request.peer.addr") => {
            "The address: IPv4 in the first 4 bytes, IPv6 in all 16.".into()
        }
        ("dynreg.RequestRecord", "request.peer.port") => "The peer's port.".into(),
        ("dynreg.RequestRecord", "request.peer.family") => {
            "0 = no peer (a local requester), 4 = IPv4, 6 = IPv6.".into()
        }
        ("dynreg.RequestRecord", "reply") => "The reply sent.".into(),
        ("dynreg.RequestRecord", "reply.accepted") => {
            "Non-zero when the request was carried out.".into()
        }
        ("dynreg.RequestRecord", "reply.code") => {
            format!("ReplyCode: {}.", code_list!(ReplyCode))
        }
        ("dynreg.RequestRecord", "reply.state") => {
            format!("GateState code after the request: {}.", code_list!(GateState))
        }
        ("dynreg.RequestRecord", "reply.reasons") => {
            format!("Reasons bits after the request: {}.", bit_list!(Reasons))
        }
        ("dynreg.RequestRecord", "reply.mode") => {
            format!("GateMode code after the request: {}.", code_list!(GateMode))
        }
        ("dynreg.RequestRecord", "reply.token") => "The echoed token.".into(),
        ("dynreg.RequestRecord", "reply.message") => {
            "What happened, or why it was refused, in words.".into()
        }
        _ => return None,
    };
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dynreg_messages::{
        Command, DigitizerModel, Feedback, JointSample, RequestRecord, StageStatus, Target, Truth,
    };

    /// Every field of the serialized value appears in the schema with a matching type, and
    /// every top-level field has a description.
    fn check<T: Recordable>() {
        let schema: Value = serde_json::from_slice(&schema_bytes::<T>()).unwrap();
        assert_eq!(schema["type"], "object");
        assert_eq!(schema["title"], T::SCHEMA_NAME);
        let value = serde_json::to_value(T::default()).unwrap();
        walk(&schema, &value, T::SCHEMA_NAME);
        for (k, _) in value.as_object().unwrap() {
            assert!(
                schema["properties"][k]["description"].is_string(),
                "{}: {k} has no description",
                T::SCHEMA_NAME
            );
        }
    }

    fn walk(schema: &Value, value: &Value, at: &str) {
        match value {
            Value::Object(m) => {
                assert_eq!(schema["type"], "object", "{at}");
                assert_eq!(
                    schema["properties"].as_object().unwrap().len(),
                    m.len(),
                    "{at}"
                );
                for (k, v) in m {
                    walk(&schema["properties"][k], v, &format!("{at}.{k}"));
                }
            }
            Value::Array(a) => {
                assert_eq!(schema["type"], "array", "{at}");
                assert_eq!(schema["maxItems"], a.len(), "{at}");
                walk(&schema["items"], &a[0], &format!("{at}[]"));
            }
            Value::Number(n) if n.is_f64() => {
                assert_eq!(schema["type"], json!(["number", "null"]), "{at}")
            }
            Value::Number(_) => assert_eq!(schema["type"], "integer", "{at}"),
            Value::String(_) => assert_eq!(schema["type"], "string", "{at}"),
            other => panic!("{at}: unexpected {other}"),
        }
    }

    /// A small validator for the keywords the builder emits (type, minimum, items, lengths,
    /// properties, required): what a standard validator would say of `value`.
    fn validates(schema: &Value, value: &Value) -> Result<(), String> {
        let types: Vec<&str> = match &schema["type"] {
            Value::String(t) => vec![t.as_str()],
            Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
            _ => vec![],
        };
        let kind = match value {
            Value::Null => "null",
            Value::Bool(_) => "boolean",
            Value::Number(n) if n.is_f64() => "number",
            Value::Number(_) => "integer",
            Value::String(_) => "string",
            Value::Array(_) => "array",
            Value::Object(_) => "object",
        };
        let ok = types.is_empty()
            || types.contains(&kind)
            || (kind == "integer" && types.contains(&"number"));
        if !ok {
            return Err(format!("{value} is not {types:?}"));
        }
        if let (Some(min), Some(v)) = (schema["minimum"].as_f64(), value.as_f64())
            && v < min
        {
            return Err(format!("{v} is below the minimum {min}"));
        }
        match value {
            Value::Array(items) => {
                for item in items {
                    validates(&schema["items"], item)?;
                }
                if schema["maxItems"]
                    .as_u64()
                    .is_some_and(|m| items.len() as u64 > m)
                {
                    return Err("too many items".into());
                }
            }
            Value::Object(fields) => {
                for (k, v) in fields {
                    validates(&schema["properties"][k], v).map_err(|e| format!("{k}: {e}"))?;
                }
            }
            _ => {}
        }
        Ok(())
    }

    #[test]
    fn negative_counts_and_non_finite_values_validate_against_their_schema() {
        let mut sample = JointSample {
            counts: [-1234; dynreg_messages::MAX_JOINTS],
            ..JointSample::default()
        };
        sample.q_rad[0] = f64::NAN;
        let mut bytes = Vec::new();
        super::super::json::encode_into(&sample, &mut bytes).unwrap();
        let value: Value = serde_json::from_slice(&bytes).unwrap();
        assert!(value["q_rad"][0].is_null(), "a NaN is recorded as null");
        let schema: Value = serde_json::from_slice(&schema_bytes::<JointSample>()).unwrap();
        validates(&schema, &value).unwrap();
        let feedback = Feedback {
            hresult: -2147467259,
            ..Feedback::default()
        };
        let mut bytes = Vec::new();
        super::super::json::encode_into(&feedback, &mut bytes).unwrap();
        let value: Value = serde_json::from_slice(&bytes).unwrap();
        let schema: Value = serde_json::from_slice(&schema_bytes::<Feedback>()).unwrap();
        validates(&schema, &value).unwrap();
        // The validator is not a yes-machine.
        assert!(validates(&json!({"type": "integer", "minimum": 0}), &json!(-1)).is_err());
        assert!(validates(&json!({"type": "number"}), &Value::Null).is_err());
    }

    #[test]
    fn every_schema_matches_its_encoding() {
        check::<JointSample>();
        check::<Target>();
        check::<Command>();
        check::<Feedback>();
        check::<StageStatus>();
        check::<DigitizerModel>();
        check::<Truth>();
        check::<RequestRecord>();
    }

    #[test]
    fn the_request_schema_names_every_op_and_reply_code() {
        let schema: Value = serde_json::from_slice(&schema_bytes::<RequestRecord>()).unwrap();
        let request = &schema["properties"]["request"]["properties"];
        let op = request["op"]["description"].as_str().unwrap();
        for o in ControlOp::ALL {
            assert!(op.contains(&format!("{} {}", o.code(), o.name())), "{op}");
        }
        let reply = &schema["properties"]["reply"]["properties"];
        let code = reply["code"]["description"].as_str().unwrap();
        for c in ReplyCode::ALL {
            assert!(
                code.contains(&format!("{} {}", c.code(), c.name())),
                "{code}"
            );
        }
        assert!(request["peer"]["properties"]["port"]["description"].is_string());
    }

    #[test]
    fn code_fields_list_their_codes() {
        let schema: Value = serde_json::from_slice(&schema_bytes::<Command>()).unwrap();
        let d = schema["properties"]["state"]["description"]
            .as_str()
            .unwrap();
        assert!(d.contains("2 tracking") && d.contains("4 faulted"), "{d}");
        let d = schema["properties"]["header"]["properties"]["flags"]["description"]
            .as_str()
            .unwrap();
        assert!(d.contains("1 synthetic"), "{d}");
    }
}
