//! `hatn bench --ipc-only`: the IPC measurement through a real hatnd child and its raw
//! iceoryx2 floor (an echo child) gives a sane report, and leaves no child process and no
//! service of its prefix behind. Behaviour only, never timings.

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};

use hatn_e2e::*;
use iceoryx2::prelude::*;

/// Processes whose command line mentions `needle` (other than this one).
fn processes_mentioning(needle: &str) -> Vec<String> {
    let me = std::process::id().to_string();
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name == me || !name.bytes().all(|b| b.is_ascii_digit()) {
            continue;
        }
        // Processes may end while being read: skip those.
        let Ok(raw) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let line = String::from_utf8_lossy(&raw).replace('\0', " ");
        if line.contains(needle) {
            found.push(format!("{name}: {line}"));
        }
    }
    found
}

/// iceoryx2 services whose name starts with `prefix`.
fn services_under(prefix: &str) -> Vec<String> {
    let mut found = Vec::new();
    ipc::Service::list(iceoryx2::config::Config::global_config(), |s| {
        let name = s.static_details.name().as_str().to_owned();
        if name.starts_with(prefix) {
            found.push(name);
        }
        CallbackProgression::Continue
    })
    .unwrap();
    found
}

#[test]
fn bench_ipc_reports_sane_figures_and_leaves_nothing_behind() {
    let _heavy = heavy();
    quiet_iceoryx();
    let child = Command::new(hatn_path())
        .args([
            "bench",
            "--ipc-only",
            "--json",
            "--ipc-rounds",
            "20",
            "--vehicles",
            "8",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The bench names its services (and so its children's arguments) after its own pid.
    let prefix = format!("hatn-bench-{}-", child.id());
    let out = child.wait_with_output().unwrap();
    assert_succeeded(&out, "hatn bench --ipc-only --json");
    let v = json(&out, "hatn bench --ipc-only --json");
    assert_eq!(num(&v, &["ipc", "rounds"]), 20.0);
    assert!(
        v["ipc"]["daemon"]
            .as_str()
            .is_some_and(|d| d.contains("hatnd"))
    );
    for figure in ["latency", "compute", "overhead", "raw_iceoryx2"] {
        let p50 = num(&v, &["ipc", &format!("{figure}_p50_us")]);
        let p99 = num(&v, &["ipc", &format!("{figure}_p99_us")]);
        assert!(p50.is_finite() && p50 > 0.0, "{figure} p50 {p50}");
        assert!(
            p99.is_finite() && p99 >= p50,
            "{figure} p99 {p99} < p50 {p50}"
        );
    }
    for q in ["p50", "p99"] {
        let latency = num(&v, &["ipc", &format!("latency_{q}_us")]);
        let overhead = num(&v, &["ipc", &format!("overhead_{q}_us")]);
        assert!(
            overhead <= latency,
            "overhead {q} {overhead} > latency {latency}"
        );
    }

    // hatn reaped both children before exiting; nothing of them may remain.
    let left = processes_mentioning(&prefix);
    assert!(left.is_empty(), "processes left behind: {left:?}");
    let services = services_under(&prefix);
    assert!(services.is_empty(), "services left behind: {services:?}");
}
