//! Watching hatnd from outside: `hatn record` writes what the real hatnd saw and said into an
//! MCAP file that a reader other than hatn's (Python's `mcap`) reads back exactly as
//! `hatn-client` received it; `hatn view` serves it live to a Foxglove WebSocket client; a
//! recording replayed into a fresh hatnd of the same build and model is served identically.
//!
//! The Python readers need `python3` with `mcap` and `websockets`
//! (`tests/python/requirements.txt`, installed by `.ci/run`); without them those tests print
//! one SKIP line and pass.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, ChildStderr, ChildStdout, Command, Stdio};
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use hatn_e2e::*;
use hatn_types::{AgentState, PredictionFrame};
use serde_json::Value;

/// `python3` when it can import `modules`; otherwise says why the test is skipped.
fn python_with(test: &str, modules: &str) -> Option<&'static str> {
    python3_importing(
        test,
        modules,
        modules,
        "pip install -r tests/python/requirements.txt",
    )
}

/// A child process killed and reaped on drop.
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Lines of a child's stream, read on a thread so the test never blocks on them.
fn lines_of<R: std::io::Read + Send + 'static>(r: R) -> Receiver<String> {
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(r).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// The first line containing `needle` within `timeout`.
fn wait_line(rx: &Receiver<String>, needle: &str, timeout: Duration) -> String {
    let deadline = Instant::now() + timeout;
    let mut seen = Vec::new();
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match rx.recv_timeout(left) {
            Ok(l) if l.contains(needle) => return l,
            Ok(l) => seen.push(l),
            Err(_) => break,
        }
    }
    panic!("no line with '{needle}' within {timeout:?}; saw: {seen:?}");
}

/// A simulated scene: its directory, map, and perception by frame (agents as sent).
struct Scene {
    dir: PathBuf,
    map: String,
    frames: Vec<Vec<AgentState>>,
}

impl Drop for Scene {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `hatn simulate` of the intersection, read back from its INTERACTION CSV.
fn simulated(test: &str, seconds: u32) -> Scene {
    let dir = std::env::temp_dir().join(unique_prefix(test));
    let dirs = dir.display().to_string();
    let secs = seconds.to_string();
    run(
        Command::new(hatn_path()).args([
            "simulate",
            "--scene",
            "intersection",
            "--seed",
            "3",
            "--duration-s",
            &secs,
            "--out",
            &dirs,
            "--quiet",
        ]),
        "hatn simulate",
    );
    let csv = dir.join("recorded_trackfiles/SIM_Intersection/vehicle_tracks_000.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (id, frame, x, y, vx, vy, yaw, len, wid) = (
        col("track_id"),
        col("frame_id"),
        col("x"),
        col("y"),
        col("vx"),
        col("vy"),
        col("psi_rad"),
        col("length"),
        col("width"),
    );
    let mut by_frame: BTreeMap<i64, Vec<AgentState>> = BTreeMap::new();
    for l in lines {
        let v: Vec<&str> = l.split(',').collect();
        let f = |i: usize| v[i].parse::<f32>().unwrap();
        by_frame
            .entry(v[frame].parse().unwrap())
            .or_default()
            .push(AgentState {
                track_id: v[id].parse().unwrap(),
                kind: 1,
                x: f(x),
                y: f(y),
                vx: f(vx),
                vy: f(vy),
                yaw: f(yaw),
                length: f(len),
                width: f(wid),
                ..Default::default()
            });
    }
    let map = dir.join("maps/SIM_Intersection.osm").display().to_string();
    Scene {
        dir,
        map,
        frames: by_frame.into_values().collect(),
    }
}

fn model_dir() -> String {
    repo_root()
        .join("daemon/tools/models/sim-intersection")
        .display()
        .to_string()
}

fn sigterm(child: &Child) {
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
}

/// A float of the Python dump (a number, or a string for NaN and infinities) is `x`, bit for
/// bit. The number is the f32 widened, exactly; read back, it narrows to the same f32 (serde's
/// default float parser may be off by an ulp of the f64, far under half an ulp of the f32).
fn same_f32(v: &Value, x: f32) -> bool {
    match v {
        Value::String(s) => match s.as_str() {
            "nan" => x.is_nan(),
            "inf" => x == f32::INFINITY,
            "-inf" => x == f32::NEG_INFINITY,
            _ => false,
        },
        v => v
            .as_f64()
            .is_some_and(|d| (d as f32).to_bits() == x.to_bits()),
    }
}

/// Asserts that the Python decoding of a frame equals `f`, field by field.
fn assert_same_frame(py: &Value, f: &PredictionFrame) {
    let u = |k: &str| {
        py[k]
            .as_u64()
            .unwrap_or_else(|| panic!("{k} missing in {py}"))
    };
    assert_eq!(u("layout_version"), f.layout_version as u64);
    assert_eq!(u("len"), f.len as u64);
    assert_eq!(u("seq"), f.seq);
    assert_eq!(u("source_seq"), f.source_seq);
    assert_eq!(u("stamp_ns"), f.stamp_ns);
    assert_eq!(u("compute_ns"), f.compute_ns);
    assert_eq!(u("flags"), f.flags as u64);
    assert_eq!(u("rejected_agents"), f.rejected_agents as u64);
    assert_eq!(u("instance"), f.instance);
    assert_eq!(u("published_ns"), f.published_ns);
    assert_eq!(u("input_wait_ns"), f.input_wait_ns);
    let agents = py["agents"].as_array().unwrap();
    assert_eq!(agents.len(), f.agents().len());
    for (pa, a) in agents.iter().zip(f.agents()) {
        let au = |k: &str| pa[k].as_u64().unwrap();
        assert_eq!(au("track_id"), a.track_id as u64);
        assert_eq!(au("status"), a.status as u64);
        assert_eq!(au("num_modes"), a.num_modes as u64);
        assert_eq!(au("num_insertion"), a.num_insertion as u64);
        assert_eq!(au("source_stamp_ns"), a.source_stamp_ns);
        assert!(
            same_f32(&pa["goal_distance_m"], a.goal_distance_m),
            "track {}",
            a.track_id
        );
        for (v, x) in pa["insertion"].as_array().unwrap().iter().zip(&a.insertion) {
            assert!(same_f32(v, *x), "track {} insertion", a.track_id);
        }
        let modes = pa["modes"].as_array().unwrap();
        assert_eq!(modes.len(), a.modes.len());
        for (pm, m) in modes.iter().zip(&a.modes) {
            assert!(same_f32(&pm["probability"], m.probability));
            assert_eq!(pm["route_id"].as_u64().unwrap(), m.route_id as u64);
            let pts = pm["points"].as_array().unwrap();
            for (pp, p) in pts.iter().zip(&m.points) {
                assert!(
                    same_f32(&pp[0], p[0]) && same_f32(&pp[1], p[1]),
                    "track {}",
                    a.track_id
                );
            }
            for (ps, s) in pm["sigma"].as_array().unwrap().iter().zip(&m.sigma) {
                assert!(same_f32(ps, *s));
            }
        }
    }
}

/// Publishes every frame of `scene` and waits for each answer, at most one per `period`;
/// calls `each` with every answer. Returns how many frames the client received.
fn publish_scene(
    client: &mut hatn_client::Client,
    scene: &Scene,
    period: Duration,
    mut each: impl FnMut(&PredictionFrame),
    mut go_on: impl FnMut() -> bool,
) -> u64 {
    let mut next = Instant::now();
    for (i, agents) in scene.frames.iter().enumerate() {
        if !go_on() {
            break;
        }
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        next = Instant::now() + period;
        let seq = i as u64 + 1;
        let agents = &agents[..agents.len().min(hatn_types::MAX_AGENTS)];
        client.publish(&snapshot(seq, agents)).expect("publishing");
        let (f, _) = answer_to(client, seq, Duration::from_secs(10)).expect("an answer");
        each(&f);
    }
    client.stats().frames_received
}

#[test]
fn a_recording_read_by_python_holds_what_the_client_received() {
    let Some(py) = python_with(
        "a_recording_read_by_python_holds_what_the_client_received",
        "mcap",
    ) else {
        return;
    };
    let _heavy = heavy();
    let scene = simulated("record", 15);
    let prefix = unique_prefix("record");
    let _d = Daemon::start_with(&prefix, &["--map", &scene.map, "--model", &model_dir()]);
    let file = scene.dir.join("run.mcap");
    let files = file.display().to_string();
    let mut rec = Reaped(
        Command::new(hatn_path())
            .args([
                "record", "--prefix", &prefix, "--out", &files, "--map", &scene.map,
            ])
            .arg("--json")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let stderr: ChildStderr = rec.0.stderr.take().unwrap();
    let err = lines_of(stderr);
    wait_line(&err, "recording hatnd on prefix", Duration::from_secs(60));

    let mut client = connect(&prefix);
    // The busiest frame with insertion probabilities: the most fields to compare.
    let mut kept: Option<Box<PredictionFrame>> = None;
    let received = publish_scene(
        &mut client,
        &scene,
        Duration::from_millis(20),
        |f| {
            let score = |f: &PredictionFrame| {
                f.agents().iter().filter(|a| a.num_insertion > 0).count() * 1000 + f.agents().len()
            };
            if kept.as_ref().is_none_or(|k| score(f) > score(k)) {
                kept = Some(frame_copy(f));
            }
        },
        || true,
    );
    let kept = kept.unwrap();
    assert!(
        kept.agents().iter().any(|a| a.num_insertion > 0),
        "no frame with insertion probabilities"
    );
    // Let the recorder take the last frames, then stop it as a user would.
    std::thread::sleep(Duration::from_millis(500));
    sigterm(&rec.0);
    let mut stdout: ChildStdout = rec.0.stdout.take().unwrap();
    let mut out = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut out).unwrap();
    let status = rec.0.wait().unwrap();
    assert!(status.success(), "hatn record: {status}, {out}");
    let summary: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(num(&summary, &["frames_missed"]), 0.0, "{summary}");
    assert_eq!(num(&summary, &["dropped"]), 0.0, "{summary}");

    let py_out = run(
        Command::new(py)
            .arg(repo_root().join("tests/python/mcap_frames.py"))
            .arg(&file)
            .arg(kept.seq.to_string()),
        "tests/python/mcap_frames.py",
    );
    let v = json(&py_out, "mcap_frames.py");
    let counts = &v["counts"];
    eprintln!("recording: {counts}, client received {received} frames");
    assert_eq!(counts["hatn.PredictionFrame.v4"].as_u64(), Some(received));
    assert_eq!(counts["/hatn/scene"].as_u64(), Some(received));
    assert_eq!(counts["/hatn/map"].as_u64(), Some(1));
    assert!(counts["hatn.PerceptionSnapshot.v4"].as_u64().unwrap() >= scene.frames.len() as u64);
    assert!(counts["hatn.Heartbeat.v4"].as_u64().unwrap() > 0);
    assert_eq!(counts["/hatn/heartbeat"], counts["hatn.Heartbeat.v4"]);
    assert_eq!(
        v["channels"]["/hatn/scene"]["schema"],
        "foxglove.SceneUpdate"
    );
    assert_eq!(
        v["channels"]["hatn.PredictionFrame.v4"]["schema_encoding"],
        "c-header"
    );
    assert_eq!(v["chunk_compression"], serde_json::json!(["zstd"]));
    assert!(v["chunk_indexes"].as_u64().unwrap() > 0);
    let total: u64 = counts
        .as_object()
        .unwrap()
        .values()
        .map(|c| c.as_u64().unwrap())
        .sum();
    assert_eq!(v["statistics"]["message_count"].as_u64(), Some(total));
    assert!(
        !v["frame"].is_null(),
        "frame {} not in the recording",
        kept.seq
    );
    assert_same_frame(&v["frame"], &kept);
}

#[test]
fn a_foxglove_client_sees_the_map_and_frames_of_hatn_view() {
    let Some(py) = python_with(
        "a_foxglove_client_sees_the_map_and_frames_of_hatn_view",
        "websockets",
    ) else {
        return;
    };
    let scene = simulated("view", 20);
    let prefix = unique_prefix("view");
    // Started before hatnd: it says it waits, and waits.
    let mut view = Reaped(
        Command::new(hatn_path())
            .args([
                "view", "--prefix", &prefix, "--map", &scene.map, "--port", "0",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let out = lines_of(view.0.stdout.take().unwrap());
    let err = lines_of(view.0.stderr.take().unwrap());
    let line = wait_line(&out, "ws://", Duration::from_secs(60));
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .unwrap()
        .to_owned();
    wait_line(&err, "no hatnd on prefix", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        matches!(view.0.try_wait(), Ok(None)),
        "hatn view gave up without hatnd"
    );

    let _d = Daemon::start_with(&prefix, &["--map", &scene.map]);
    let mut client = connect(&prefix);
    wait_line(&err, "answered", Duration::from_secs(30));
    let mut ws = Reaped(
        Command::new(py)
            .arg(repo_root().join("tests/python/foxglove_ws.py"))
            .args([&url, "1", "10", "60"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    // Real time, until the client has what it waits for.
    publish_scene(
        &mut client,
        &scene,
        Duration::from_millis(100),
        |_| {},
        || matches!(ws.0.try_wait(), Ok(None)),
    );
    let mut s = String::new();
    std::io::Read::read_to_string(ws.0.stdout.as_mut().unwrap(), &mut s).unwrap();
    let status = ws.0.wait().unwrap();
    assert!(status.success(), "foxglove_ws.py: {status}");
    let v: Value = serde_json::from_str(&s).unwrap();
    eprintln!("foxglove client: {v}");
    assert_eq!(v["subprotocol"], "foxglove.sdk.v1");
    assert_eq!(
        v["channels"]["/hatn/scene"]["schemaName"],
        "foxglove.SceneUpdate"
    );
    assert_eq!(v["channels"]["/hatn/scene"]["encoding"], "protobuf");
    assert_eq!(v["channels"]["/hatn/heartbeat"]["encoding"], "json");
    assert!(v["map"].as_u64().unwrap() >= 1, "{v}");
    assert!(v["scene_with_agents"].as_u64().unwrap() >= 10, "{v}");
}

#[test]
fn a_demo_recording_replays_with_no_difference() {
    let _heavy = heavy();
    let dir = std::env::temp_dir().join(unique_prefix("replay-mcap"));
    let dirs = dir.display().to_string();
    let file = dir.join("demo.mcap");
    let files = file.display().to_string();
    // 50 Hz, so a loaded test machine never delays the recorder by two frames (it would count
    // them missed, and a replay without them starts other histories).
    let demo = hatn_json(&[
        "demo",
        "--json",
        "--duration-s",
        "20",
        "--rate",
        "50",
        "--out",
        &dirs,
        "--record",
        &files,
    ]);
    let answered = num(&demo, &["replay", "answered"]);
    assert!(answered > 0.0);
    assert_eq!(
        num(&demo, &["recording", "frames"]),
        answered,
        "{}",
        demo["recording"]
    );
    assert_eq!(num(&demo, &["recording", "frames_missed"]), 0.0);

    let map = dir.join("maps/SIM_Intersection.osm").display().to_string();
    let model = dir.join("model").display().to_string();
    let prefix = unique_prefix("replay-mcap");
    let _d = Daemon::start_with(&prefix, &["--map", &map, "--model", &model]);
    let r = hatn_json(&[
        "replay",
        "--mcap",
        &files,
        "--prefix",
        &prefix,
        "--rate",
        "max",
        "--json",
        "--connect-timeout-s",
        "20",
    ]);
    eprintln!("replay --mcap: {r}");
    assert_eq!(num(&r, &["unanswered"]), 0.0);
    assert_eq!(num(&r, &["compared_frames"]), answered);
    assert_eq!(num(&r, &["identical_frames"]), answered);
    assert!(num(&r, &["agents_compared"]) > 0.0);
    for k in [
        "max_displacement_m",
        "mean_displacement_m",
        "agents_only_recorded",
        "agents_only_replayed",
        "status_changed",
        "mode_count_changed",
        "max_probability_change",
        "max_sigma_change_m",
        "max_insertion_change",
    ] {
        assert_eq!(num(&r, &[k]), 0.0, "{k}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
