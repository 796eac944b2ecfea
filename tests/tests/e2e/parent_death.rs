//! A `hatn demo` killed with SIGKILL, which runs no destructor, takes its hatnd child with it:
//! nothing is left serving its prefix.

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hatn_e2e::*;

/// The children of every thread of `pid` (Linux `/proc`).
fn children(pid: u32) -> Vec<u32> {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
        .flat_map(|s| {
            s.split_whitespace()
                .filter_map(|p| p.parse().ok())
                .collect::<Vec<u32>>()
        })
        .collect()
}

/// Whether `pid` still runs (gone or a zombie waiting for a reaper: not).
fn running(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        // The state follows the parenthesised command name.
        stat.rsplit_once(") ")
            .is_some_and(|(_, rest)| !rest.starts_with('Z') && !rest.starts_with('X'))
    })
}

#[test]
#[cfg(target_os = "linux")]
fn a_killed_demo_leaves_no_hatnd_behind() {
    let dir = std::env::temp_dir().join(unique_prefix("parent-death"));
    // Real time, so the demo is still replaying when it is killed.
    let mut demo = Command::new(hatn_path())
        .args([
            "demo",
            "--model",
            "none",
            "--rate",
            "10",
            "--duration-s",
            "120",
        ])
        .arg("--out")
        .arg(&dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let daemon = loop {
        if let Some(&child) = children(demo.id()).first() {
            break child;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "hatn demo started no hatnd"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    // Let it come up and serve a while.
    std::thread::sleep(Duration::from_secs(2));
    assert!(running(daemon), "hatnd {daemon} exited while the demo ran");
    demo.kill().unwrap();
    demo.wait().unwrap();
    let killed = Instant::now();
    while running(daemon) && killed.elapsed() < Duration::from_secs(15) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let left = running(daemon);
    if left {
        // Do not leave it to the next test.
        let _ = Command::new("kill")
            .args(["-9", &daemon.to_string()])
            .status();
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        !left,
        "hatnd {daemon} still runs 15 s after its demo was killed"
    );
}
