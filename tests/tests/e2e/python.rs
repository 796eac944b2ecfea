//! Python planners against the real hatnd: the binding `hatn_client` (the Rust `hatn-client`
//! compiled for Python from `client/python`) writes perception and reads predictions in place
//! over iceoryx2, and a replay with Python following it scores exactly what `hatn replay`
//! scores on the same recording.
//!
//! Needs `python3` with the binding installed (`pip install ./client/python`, which `.ci/run`
//! does on every run, so CI never tests a stale build) and numpy; without them each test
//! prints one SKIP line and passes.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hatn_e2e::*;

fn python_dir() -> PathBuf {
    repo_root().join("client/python")
}

/// `python3` when it can import the binding and numpy; otherwise prints why the test is
/// skipped.
fn python(test: &str) -> Option<&'static str> {
    python3_importing(
        test,
        "numpy, hatn_client._native",
        "the hatn_client binding",
        "pip install ./client/python",
    )
}

/// A child process killed and reaped on drop (a failing test never leaves one behind).
struct Reaped(Option<Child>);

impl Drop for Reaped {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn python_client_calls_against_hatnd() {
    let Some(py) = python("python_client_calls_against_hatnd") else {
        return;
    };
    let prefix = unique_prefix("py-calls");
    let _daemon = Daemon::start(&prefix);
    let script = python_dir().join("tests/against_hatnd.py");
    let out = run(
        Command::new(py).arg(&script).arg(&prefix),
        "client/python/tests/against_hatnd.py",
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("python client checks passed"));
}

#[test]
fn python_planner_prints_the_nearest_conflict() {
    let Some(py) = python("python_planner_prints_the_nearest_conflict") else {
        return;
    };
    let prefix = unique_prefix("py-planner");
    let _daemon = Daemon::start(&prefix);
    let mut client = connect(&prefix);
    let planner = Command::new(py)
        .arg(python_dir().join("examples/planner.py"))
        .args(["--prefix", &prefix, "--frames", "5"])
        .args(["--timeout-s", "20"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut planner = Reaped(Some(planner));

    // Two cars on crossing courses, one east along y = 0 and one north along x = 20, that meet
    // 2 s after they appear; every second a new pair (new track ids) starts over, so however
    // late the planner connects, the frames it reads hold a pair about to conflict.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut seq = 0u64;
    let running = |p: &mut Reaped| {
        p.0.as_mut()
            .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
    };
    while Instant::now() < deadline && running(&mut planner) {
        seq += 1;
        let pair = ((seq - 1) / 10) as u32;
        let t = ((seq - 1) % 10) as f32 * 0.1;
        let east = hatn_types::AgentState {
            y: 0.0,
            ..car(100 + 2 * pair, 10.0 * t, 10.0)
        };
        let north = hatn_types::AgentState {
            x: 20.0,
            y: -20.0 + 10.0 * t,
            vx: 0.0,
            vy: 10.0,
            yaw: std::f32::consts::FRAC_PI_2,
            ..car(101 + 2 * pair, 0.0, 0.0)
        };
        let _ = round_trip(&mut client, &snapshot(seq, &[east, north]));
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = planner.0.take().unwrap().wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "planner failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(": nearest conflict with track "),
        "planner saw no conflict: {stdout}"
    );
}

#[test]
fn python_replay_scores_equal_hatn_replay() {
    let Some(py) = python("python_replay_scores_equal_hatn_replay") else {
        return;
    };
    let _heavy = heavy();
    let dir = std::env::temp_dir().join(unique_prefix("py-replay"));
    let dirs = dir.display().to_string();
    let hatn = hatn_path().display().to_string();
    run(
        Command::new(&hatn).args([
            "simulate",
            "--scene",
            "intersection",
            "--seed",
            "14",
            "--duration-s",
            "40",
            "--out",
            &dirs,
        ]),
        "hatn simulate",
    );
    let map = dir.join("maps/SIM_Intersection.osm").display().to_string();
    let tracks = dir
        .join("recorded_trackfiles/SIM_Intersection/vehicle_tracks_000.csv")
        .display()
        .to_string();

    // The same recording through two fresh daemons: once by the Python example (`hatn replay`
    // publishing, the binding following every frame), once by `hatn replay` alone.
    let py_prefix = unique_prefix("py-replay");
    let py_report = {
        let _d = Daemon::start_with(&py_prefix, &["--map", &map]);
        let out = run(
            Command::new(py)
                .arg(python_dir().join("examples/replay_csv.py"))
                .args(["--prefix", &py_prefix, "--tracks", &tracks, "--map", &map])
                .args(["--hatn", &hatn, "--rate", "max", "--json"])
                .args(["--connect-timeout-s", "20"]),
            "client/python/examples/replay_csv.py",
        );
        json(&out, "python replay")
    };
    let rs_prefix = unique_prefix("py-replay");
    let rs_report = {
        let _d = Daemon::start_with(&rs_prefix, &["--map", &map]);
        let out = run(
            Command::new(&hatn).args([
                "replay",
                "--map",
                &map,
                "--tracks",
                &tracks,
                "--rate",
                "max",
                "--json",
                "--prefix",
                &rs_prefix,
                "--connect-timeout-s",
                "20",
            ]),
            "hatn replay",
        );
        json(&out, "hatn replay")
    };

    for key in ["frames", "answered", "samples", "route_predictions"] {
        assert_eq!(
            num(&py_report, &[key]),
            num(&rs_report, &[key]),
            "{key}: python {py_report} vs hatn replay {rs_report}"
        );
    }
    for r in [&py_report, &rs_report] {
        assert_eq!(num(r, &["unanswered"]), 0.0);
        assert_eq!(num(r, &["stale"]), 0.0);
        assert_eq!(num(r, &["missing_predictions"]), 0.0);
    }
    assert!(num(&py_report, &["samples"]) > 0.0);
    // The binding read the frames while the replay ran, and found predictions in them.
    assert!(num(&py_report, &["python", "fresh"]) > 0.0, "{py_report}");
    assert!(
        num(&py_report, &["python", "predicted_agents"]) > 0.0,
        "{py_report}"
    );
    for metric in ["ade_3s", "fde_3s", "ade_0_3s", "fde_0_3s"] {
        for summary in ["online", "online_best_of_modes"] {
            let p = num(&py_report, &[summary, metric]);
            let r = num(&rs_report, &[summary, metric]);
            eprintln!("{summary} {metric}: python {p:.6} m, hatn replay {r:.6} m");
            assert!(
                (p - r).abs() <= 1e-4,
                "{summary} {metric}: python {p} vs hatn replay {r}"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
