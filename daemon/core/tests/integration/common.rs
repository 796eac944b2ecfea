//! Where the real INTERACTION data lives for the tests that use it, and how they say they
//! skipped.

use std::path::PathBuf;

/// `../shared/data/interaction` beside the workspace, or `HATN_INTERACTION_DIR`; with `sub`
/// joined. `None`, after a SKIP line, when it is absent.
pub fn interaction(test: &str, sub: &str) -> Option<PathBuf> {
    let root = std::env::var_os("HATN_INTERACTION_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/interaction")
        });
    let path = root.join(sub);
    if path.exists() {
        return Some(path);
    }
    skip(&format!(
        "SKIP {test}: {} not present (set HATN_INTERACTION_DIR)",
        path.display()
    ));
    None
}

/// A line on the real stderr: libtest captures `eprintln!` of passing tests, and a skip must
/// be seen.
pub fn skip(line: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "{line}");
}
