//! The `hatnd` binary as built. This target also makes `cargo test --workspace` build that
//! binary (Cargo builds a package's binaries for its integration tests), which the end-to-end
//! tests in `tests/` start: without it they would need a build of their own.

use std::process::{Command, Output, Stdio};

fn hatnd(arg: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hatnd"))
        .arg(arg)
        .stdin(Stdio::null())
        .output()
        .expect("running hatnd")
}

#[test]
fn the_binary_names_its_version_and_documents_its_exit_statuses() {
    let version = hatnd("--version");
    assert!(version.status.success(), "{version:?}");
    assert_eq!(
        String::from_utf8_lossy(&version.stdout).trim(),
        format!("hatnd {}", env!("CARGO_PKG_VERSION"))
    );
    let help = hatnd("--help");
    assert!(help.status.success(), "{help:?}");
    let text = String::from_utf8_lossy(&help.stdout);
    for needle in ["--prefix", "--check", "--config", "Exit status"] {
        assert!(
            text.contains(needle),
            "`hatnd --help` lacks {needle}: {text}"
        );
    }
}
