//! Helpers shared by the integration tests.

use std::fs;
use std::path::Path;

/// Every file below `dir` with its bytes, sorted by relative path, leaving
/// out files whose name ends with one of `skip`.
pub fn tree(dir: &Path, skip: &[&str]) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).expect("readable directory") {
            let p = e.expect("directory entry").path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let name = p
                .strip_prefix(dir)
                .expect("below dir")
                .display()
                .to_string();
            if !skip.iter().any(|s| name.ends_with(s)) {
                out.push((name, fs::read(&p).expect("readable file")));
            }
        }
    }
    out.sort();
    out
}
