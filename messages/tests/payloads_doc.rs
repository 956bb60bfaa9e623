//! docs/payloads.md is what a program outside dynreg (the Python example, a C reader) builds
//! its mirror of the wire from: every layout and code table in it must equal the Rust
//! types' own, so the document cannot drift from the code.

use std::collections::BTreeMap;
use std::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use dynreg_messages::{
    Command, Feedback, GateMode, GateState, Header, HeaderFlags, JointSample, OutputMode,
    OutputRefusal, OutputStatus, Reasons, SampleQuality, Source, Target, TargetFlags, Timeline,
};

/// One documented field: its offset, size and type as the document writes them.
#[derive(Debug, PartialEq)]
struct Field {
    name: String,
    offset: usize,
    size: usize,
    ty: String,
}

/// One documented payload: `### `dynreg.X`: N bytes, alignment A` and its table.
#[derive(Debug, PartialEq)]
struct Layout {
    /// The iceoryx2 type name (`#[type_name]`), which a foreign subscriber must give.
    type_name: String,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

fn size_of_field<T, F>(_: fn(&T) -> &F) -> usize {
    size_of::<F>()
}

macro_rules! layout {
    ($t:ty { $($f:ident : $ty:literal),+ $(,)? }) => {
        Layout {
            // SAFETY: type_name only returns the derive's constant string.
            type_name: unsafe { <$t as ZeroCopySend>::type_name() }.to_owned(),
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$(Field {
                name: stringify!($f).to_owned(),
                offset: offset_of!($t, $f),
                size: size_of_field(|v: &$t| &v.$f),
                ty: $ty.to_owned(),
            }),+],
        }
    };
}

/// Every payload a foreign program reads, with every field in declaration order.
#[allow(non_snake_case)]
fn rust_layouts() -> BTreeMap<&'static str, Layout> {
    BTreeMap::from([
        (
            "dynreg.Timeline",
            layout!(Timeline {
                t_sample_ns: "u64",
                t_acq_send_ns: "u64",
                t_reg_recv_ns: "u64",
                t_reg_send_ns: "u64",
                t_gate_recv_ns: "u64",
                t_gate_send_ns: "u64",
                t_out_recv_ns: "u64",
                t_out_sent_ns: "u64",
                t_out_ack_ns: "u64",
            }),
        ),
        (
            "dynreg.Header",
            layout!(Header {
                seq: "u64",
                session: "u64",
                source: "u32",
                flags: "u32",
                timeline: "Timeline",
            }),
        ),
        (
            "dynreg.JointSample",
            layout!(JointSample {
                header: "Header",
                n_joints: "u32",
                buttons: "u32",
                quality: "u32",
                reserved: "u32",
                q_rad: "f64[8]",
                counts: "i64[8]",
                device_time_ns: "u64",
            }),
        ),
        (
            "dynreg.Target",
            layout!(Target {
                header: "Header",
                T_D0_D6: "f64[12]",
                T_D0_implant: "f64[12]",
                q_digitizer_rad: "f64[8]",
                registration_id: "u64",
                flags: "u32",
                plan_step: "u32",
                quality: "u32",
                plan_remaining_um: "u32",
                T_D0_D6_measured: "f64[12]",
                compensation: "u32",
                horizon_us: "u32",
            }),
        ),
        (
            "dynreg.Command",
            layout!(Command {
                header: "Header",
                state: "u32",
                mode: "u32",
                reasons: "u32",
                motion_allowed: "u32",
                T_D0_D6: "f64[12]",
                p_denso: "f64[6]",
                fig: "i32",
                reserved: "u32",
                q_robot_rad: "f64[6]",
                command_count: "u64",
                registration_id: "u64",
            }),
        ),
        (
            "dynreg.Feedback",
            layout!(Feedback {
                header: "Header",
                output_mode: "u32",
                status: "u32",
                hresult: "i32",
                pose_valid: "u32",
                T_D0_D6_actual: "f64[12]",
                p_actual: "f64[6]",
                q_actual_rad: "f64[6]",
                t_feedback_ns: "u64",
                command_count: "u64",
                refusal: "u32",
                reference_valid: "u32",
                T_D0_D6_reference: "f64[12]",
                joints_valid: "u32",
                fig_actual: "i32",
                t_published_ns: "u64",
            }),
        ),
    ])
}

macro_rules! codes {
    ($e:ty) => {
        <$e>::ALL
            .iter()
            .map(|v| (v.code().to_string(), v.name().to_owned()))
            .collect::<Vec<_>>()
    };
}

macro_rules! bits {
    ($b:ty) => {
        <$b>::NAMED
            .iter()
            .map(|(b, n)| (format!("{:#x}", b.bits()), (*n).to_owned()))
            .collect::<Vec<_>>()
    };
}

/// Every code table: (heading name, [(code, name)]).
fn rust_codes() -> BTreeMap<&'static str, Vec<(String, String)>> {
    BTreeMap::from([
        ("Source", codes!(Source)),
        ("GateState", codes!(GateState)),
        ("GateMode", codes!(GateMode)),
        ("OutputMode", codes!(OutputMode)),
        ("OutputStatus", codes!(OutputStatus)),
        ("OutputRefusal", codes!(OutputRefusal)),
        ("HeaderFlags", bits!(HeaderFlags)),
        ("SampleQuality", bits!(SampleQuality)),
        ("TargetFlags", bits!(TargetFlags)),
        ("Reasons", bits!(Reasons)),
    ])
}

/// The document's sections: heading key (the first word of a `### ` heading, backticks
/// removed, up to a colon) → (the heading, the rows of its table, cells trimmed).
fn sections(text: &str) -> BTreeMap<String, (String, Vec<Vec<String>>)> {
    let mut out: BTreeMap<String, (String, Vec<Vec<String>>)> = BTreeMap::new();
    let mut current: Option<String> = None;
    for line in text.lines() {
        if let Some(heading) = line.strip_prefix("### ") {
            let key = heading
                .split([':', ' '])
                .next()
                .unwrap_or("")
                .trim_matches('`')
                .to_owned();
            assert!(
                !out.contains_key(&key),
                "docs/payloads.md: two sections named {key}"
            );
            out.insert(key.clone(), (heading.to_owned(), Vec::new()));
            current = Some(key);
        } else if line.starts_with("## ") {
            current = None;
        } else if let (Some(key), Some(row)) = (&current, line.strip_prefix('|')) {
            let cells: Vec<String> = row
                .trim_end_matches('|')
                .split('|')
                .map(|c| c.trim().trim_matches('`').to_owned())
                .collect();
            let is_rule = cells
                .iter()
                .all(|c| c.chars().all(|ch| ch == '-' || ch == ':'));
            let is_head = cells
                .first()
                .is_some_and(|c| c == "offset" || c == "code" || c == "bit");
            if !is_rule && !is_head {
                out.get_mut(key).unwrap().1.push(cells);
            }
        }
    }
    out
}

fn doc() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/payloads.md");
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The table a section should have, for the failure message (so fixing the document is a
/// copy).
fn expected_table(name: &str, l: &Layout) -> String {
    let mut s = format!(
        "### `{name}`: {} bytes, alignment {}\n| offset | size | field | type | meaning |\n|---|---|---|---|---|\n",
        l.size, l.align
    );
    for f in &l.fields {
        s.push_str(&format!(
            "| {} | {} | `{}` | {} | |\n",
            f.offset, f.size, f.name, f.ty
        ));
    }
    s
}

#[test]
fn every_payload_layout_in_the_document_is_the_rust_types() {
    let sections = sections(&doc());
    for (name, rust) in rust_layouts() {
        let Some((heading, rows)) = sections.get(name) else {
            panic!(
                "docs/payloads.md has no section for {name}:\n{}",
                expected_table(name, &rust)
            );
        };
        let documented = Layout {
            type_name: name.to_owned(),
            size: heading_number(heading, "bytes"),
            align: heading_number(heading, "alignment"),
            fields: rows
                .iter()
                .map(|r| {
                    assert!(r.len() >= 4, "{name}: short row {r:?}");
                    Field {
                        offset: r[0].parse().unwrap_or(usize::MAX),
                        size: r[1].parse().unwrap_or(usize::MAX),
                        name: r[2].clone(),
                        ty: r[3].clone(),
                    }
                })
                .collect(),
        };
        assert_eq!(
            documented,
            rust,
            "docs/payloads.md: {name} differs from the Rust type; it should read:\n{}",
            expected_table(name, &rust)
        );
    }
}

/// The fields named cover the whole payload, with no padding a mirror could get wrong
/// (every gap in a payload is an explicit `reserved` field).
#[test]
fn the_documented_fields_tile_each_payload_without_padding() {
    for (name, l) in rust_layouts() {
        let mut end = 0;
        for f in &l.fields {
            assert_eq!(f.offset, end, "{name}.{}: padding before it", f.name);
            end = f.offset + f.size;
        }
        assert_eq!(end, l.size, "{name}: padding at the end");
    }
}

#[test]
fn every_code_table_in_the_document_is_the_rust_one() {
    let sections = sections(&doc());
    for (name, rust) in rust_codes() {
        let expected: String = rust
            .iter()
            .map(|(c, n)| format!("| {c} | `{n}` |\n"))
            .collect();
        let Some((_, rows)) = sections.get(name) else {
            panic!("docs/payloads.md has no code table {name}:\n{expected}");
        };
        let documented: Vec<(String, String)> = rows
            .iter()
            .map(|r| (r[0].clone(), r.get(1).cloned().unwrap_or_default()))
            .collect();
        assert_eq!(
            documented, rust,
            "docs/payloads.md: {name} differs from messages/src/codes.rs; it should read:\n{expected}"
        );
    }
}

fn heading_number(heading: &str, unit: &str) -> usize {
    // `... 248 bytes, alignment 8`: the number before "bytes", after "alignment".
    let words: Vec<&str> = heading
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|w| !w.is_empty())
        .collect();
    let i = words.iter().position(|w| *w == unit);
    let n = match (unit, i) {
        ("bytes", Some(i)) if i > 0 => words[i - 1],
        ("alignment", Some(i)) if i + 1 < words.len() => words[i + 1],
        _ => "",
    };
    n.parse()
        .unwrap_or_else(|_| panic!("docs/payloads.md: heading {heading:?} lacks `{unit}`"))
}
