//! Fuzz seed corpora read by regular tests (b-CAP, HCI, recording): every committed seed is
//! decoded in CI, and proptests mutate them as the fuzzer would, on a budget.

use std::path::Path;

/// Every file of the corpus folder `dir` as (file name, bytes), sorted by name. Panics naming
/// the path when the folder or a file cannot be read: a test without its seeds must fail.
pub fn read(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|entry| {
            let path = entry
                .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
                .path();
            let name = path
                .file_name()
                .expect("a directory entry has a name")
                .to_string_lossy()
                .into_owned();
            let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            (name, bytes)
        })
        .collect();
    out.sort();
    out
}

/// `bytes` with each `(index, byte)` of `flips` written at `index` modulo the length, then
/// cut to `cut` modulo (length + 1): what a fuzzer's simplest mutations do.
pub fn mutate(mut bytes: Vec<u8>, flips: &[(usize, u8)], cut: usize) -> Vec<u8> {
    for &(i, b) in flips {
        let n = bytes.len();
        if n > 0 {
            bytes[i % n] = b;
        }
    }
    let keep = cut % (bytes.len() + 1);
    bytes.truncate(keep);
    bytes
}
