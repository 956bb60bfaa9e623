//! docs/hazards.md names, for every hazard, the tests that inject it. This test holds the
//! table to the tree: every named test exists in the file it names, every file a mitigation
//! names exists, every row names at least one test, and the ids are unique.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_path_buf()
}

/// The backticked spans of one table cell.
fn spans(cell: &str) -> Vec<&str> {
    cell.split('`').skip(1).step_by(2).collect()
}

/// A row of the table: id, mitigation cell, test cell.
struct Row<'a> {
    line: usize,
    id: &'a str,
    mitigation: &'a str,
    tests: &'a str,
}

fn rows(text: &str) -> Vec<Row<'_>> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.starts_with("| H-"))
        .map(|(i, l)| {
            let cells: Vec<&str> = l
                .trim()
                .trim_matches('|')
                .split(" | ")
                .map(str::trim)
                .collect();
            assert_eq!(
                cells.len(),
                5,
                "docs/hazards.md line {}: expected 5 cells, found {}",
                i + 1,
                cells.len()
            );
            Row {
                line: i + 1,
                id: cells[0],
                mitigation: cells[3],
                tests: cells[4],
            }
        })
        .collect()
}

/// True for a span that names a file of the tree (a topic such as `<i>/requests` is not one).
fn is_path(span: &str) -> bool {
    [
        "services/",
        "tests/",
        "messages/",
        "scripts/",
        "config/",
        "docs/",
        "examples/",
    ]
    .iter()
    .any(|top| span.starts_with(top))
}

/// True when `file` defines a function `name` (a test, or a proptest case).
fn defines(file: &Path, name: &str) -> bool {
    let text = std::fs::read_to_string(file).unwrap_or_default();
    text.match_indices(&format!("fn {name}")).any(|(at, m)| {
        let next = text[at + m.len()..].chars().next();
        matches!(next, Some('(') | Some('<'))
    })
}

#[test]
fn every_hazard_names_tests_that_exist_and_files_that_exist() {
    let root = root();
    let text = std::fs::read_to_string(root.join("docs/hazards.md")).expect("docs/hazards.md");
    let rows = rows(&text);
    assert!(
        rows.len() >= 20,
        "docs/hazards.md lists only {} hazards",
        rows.len()
    );
    let mut ids = HashSet::new();
    let mut problems = Vec::new();
    for row in &rows {
        if !ids.insert(row.id) {
            problems.push(format!("line {}: id {} is used twice", row.line, row.id));
        }
        let tests = spans(row.tests);
        if tests.is_empty() {
            problems.push(format!("line {}: {} names no test", row.line, row.id));
        }
        for t in tests {
            let Some((path, name)) = t.rsplit_once("::") else {
                problems.push(format!(
                    "line {}: {} test `{t}` is not path::function",
                    row.line, row.id
                ));
                continue;
            };
            let file = root.join(path);
            if !file.is_file() {
                problems.push(format!(
                    "line {}: {} names {path}, which does not exist",
                    row.line, row.id
                ));
            } else if !defines(&file, name) {
                problems.push(format!(
                    "line {}: {} names {name}, which {path} does not define",
                    row.line, row.id
                ));
            }
        }
        for m in spans(row.mitigation).into_iter().filter(|m| is_path(m)) {
            if !root.join(m).exists() {
                problems.push(format!(
                    "line {}: {} mitigation names {m}, which does not exist",
                    row.line, row.id
                ));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "docs/hazards.md is out of step with the tree:\n{}",
        problems.join("\n")
    );
}

#[test]
fn the_checker_catches_a_missing_test() {
    let root = root();
    let file = root.join("tests/hazards.rs");
    assert!(defines(&file, "the_checker_catches_a_missing_test"));
    assert!(!defines(&file, "the_checker_catches_a_missing"));
    assert!(!defines(&file, "no_such_test_anywhere"));
    let row = "| H-99 | a | b | `services/nope.rs` rule | `tests/hazards.rs::x` |";
    let parsed = rows(row);
    assert_eq!(spans(parsed[0].tests), vec!["tests/hazards.rs::x"]);
    assert_eq!(spans(parsed[0].mitigation), vec!["services/nope.rs"]);
    assert!(is_path("services/nope.rs") && !is_path("<i>/requests"));
}
