//! End-to-end tests against the real `hatnd` process. Each test uses its own service prefix
//! and stops what it started. Time-outs are generous; the only timing checked is the
//! restart-to-resume time, with slack, and it is printed.

#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hatn_client::{Client, ClientConfig, ClientError, Freshness, StaleReason};
use hatn_e2e::*;
use hatn_types::{
    AgentState, Heartbeat, MAX_AGENTS, PerceptionSnapshot, PredictionFrame, ServiceNames,
    frame_flags, service, status,
};
use iceoryx2::prelude::*;

#[test]
fn serves_round_trips_and_stops_cleanly_on_sigterm() {
    let (mut d, mut c) = serving("basic");
    for seq in 1..=5 {
        assert_eq!(
            round_trip(&mut c, &traffic(seq, 8)),
            Some(true),
            "seq {seq}"
        );
    }
    let f = c.latest().unwrap().unwrap();
    assert_eq!(f.len, 8);
    let a = f.get(3).unwrap();
    assert!(a.is_predicted());
    assert_ne!(a.status & status::KINEMATIC_FALLBACK, 0);
    // Constant velocity: 10 m/s along x for 3 s from x = 5 (step 5 of `traffic`).
    assert!((a.modes()[0].points[29][0] - 35.0).abs() < 1e-3);
    let one = c.get(3).unwrap().unwrap();
    assert!(one.is_fresh());
    assert_eq!(one.track_id, 3);
    assert_eq!(d.terminate(Duration::from_secs(10)), Some(0));
}

#[test]
fn a_writer_that_does_not_yield_after_publishing_is_answered_the_same() {
    let prefix = unique_prefix("no-yield");
    let mut d = Daemon::start(&prefix);
    quiet_iceoryx();
    let mut c = Client::connect(&ClientConfig {
        yield_after_publish: false,
        ..client_config(&prefix)
    })
    .unwrap();
    for seq in 1..=3 {
        assert_eq!(
            round_trip(&mut c, &traffic(seq, 8)),
            Some(true),
            "seq {seq}"
        );
    }
    drop(c);
    assert_eq!(d.terminate(Duration::from_secs(10)), Some(0));
}

/// Per round trip through a hatnd started with `extra`: how often each frame event id came.
fn frame_events_per_round(test: &str, extra: &[&str]) -> Vec<Vec<(usize, u64)>> {
    let prefix = unique_prefix(test);
    let mut d = Daemon::start_with(&prefix, extra);
    let mut c = connect(&prefix);
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name = ServiceNames::new(&prefix).full(service::PREDICTIONS);
    let events = node
        .service_builder(&ServiceName::new(&name).unwrap())
        .event()
        .open()
        .unwrap()
        .listener_builder()
        .create()
        .unwrap();
    let mut rounds = Vec::new();
    for seq in 1..=5 {
        assert_eq!(
            round_trip(&mut c, &traffic(seq, 40)),
            Some(true),
            "seq {seq}"
        );
        // The frame can be read before hatnd's notification after it is sent.
        let mut seen = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(5);
        while !seen
            .iter()
            .any(|&(id, _)| id == service::frame_event::PUBLISHED)
            && Instant::now() < deadline
        {
            events
                .timed_wait(
                    |a| seen.push((a.id.as_value(), a.count)),
                    Duration::from_millis(10),
                )
                .unwrap();
        }
        seen.sort();
        rounds.push(seen);
    }
    drop(c);
    assert_eq!(d.terminate(Duration::from_secs(10)), Some(0));
    rounds
}

#[test]
fn hatnd_announces_each_frame_before_it_unless_told_not_to() {
    let (soon, published) = (service::frame_event::SOON, service::frame_event::PUBLISHED);
    for round in frame_events_per_round("announce", &[]) {
        assert_eq!(round, [(published, 1), (soon, 1)]);
    }
    for round in frame_events_per_round("announce-off", &["--announce-frames", "false"]) {
        assert_eq!(round, [(published, 1)]);
    }
}

/// Each frame's `input_wait_ns` (ms) for snapshots published every `period` through a hatnd
/// started with `extra`, after the first `warm` (which teach hatnd the period).
fn input_waits_ms(test: &str, extra: &[&str], period: Duration, warm: u64) -> Vec<f64> {
    let prefix = unique_prefix(test);
    let mut d = Daemon::start_with(&prefix, extra);
    let mut c = connect(&prefix);
    let mut waits = Vec::new();
    let start = Instant::now();
    for seq in 1..=warm + 8 {
        let due = start + period * seq as u32;
        std::thread::sleep(due.saturating_duration_since(Instant::now()));
        let f = frame_for(&mut c, &traffic(seq, 4));
        if seq > warm {
            waits.push(f.input_wait_ns as f64 / 1e6);
        }
    }
    drop(c);
    assert_eq!(d.terminate(Duration::from_secs(10)), Some(0));
    waits
}

/// A snapshot due is taken by a hatnd that stayed runnable for it: the queue was found empty
/// just before (a short `input_wait_ns`), not when hatnd went to sleep a period earlier.
#[test]
fn hatnd_polls_for_a_snapshot_around_when_it_is_due_unless_told_not_to() {
    let _timed = timed();
    let period = Duration::from_millis(100);
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    // No looks at the input but those for a snapshot due (heartbeats and polls rarer).
    let rare = ["--heartbeat-ms", "1000", "--poll-ms", "1000"];
    let polled = input_waits_ms(
        "pacing",
        &[&rare[..], &["--spin-for-input-ms", "5"]].concat(),
        period,
        6,
    );
    let slept = input_waits_ms(
        "pacing-off",
        &[&rare[..], &["--spin-for-input-ms", "0"]].concat(),
        period,
        6,
    );
    // Polled from 5 ms before each is due; asleep since the last frame, about a period.
    assert!(median(polled.clone()) < 50.0, "polling: {polled:?}");
    assert!(median(slept.clone()) > 50.0, "sleeping: {slept:?}");
}

/// Stands in for hatnd's output side (heartbeat, frames, frame events) on its own thread:
/// for every `()` received, announces a frame, publishes it `gap` later and notifies. Stops
/// when the sender is dropped.
fn announcing_daemon(
    prefix: String,
    gap: Duration,
) -> (std::sync::mpsc::Sender<()>, std::thread::JoinHandle<()>) {
    let (go, rounds) = std::sync::mpsc::channel::<()>();
    let (ready, is_ready) = std::sync::mpsc::channel::<()>();
    let daemon = std::thread::spawn(move || {
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .unwrap();
        let names = ServiceNames::new(&prefix);
        let service = |leaf: &str| ServiceName::new(&names.full(leaf)).unwrap();
        let beats = node
            .service_builder(&service(service::HEARTBEAT))
            .publish_subscribe::<Heartbeat>()
            .history_size(1)
            .create()
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let frames = node
            .service_builder(&service(service::PREDICTIONS))
            .publish_subscribe::<PredictionFrame>()
            .history_size(1)
            .subscriber_max_buffer_size(2)
            .create()
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let events = node
            .service_builder(&service(service::PREDICTIONS))
            .event()
            .create()
            .unwrap()
            .notifier_builder()
            .create()
            .unwrap();
        let beat = |seq: u64| Heartbeat {
            layout_version: hatn_types::LAYOUT_VERSION,
            instance: 7,
            seq,
            stamp_ns: hatn_types::clock::monotonic_ns(),
            ticks: seq,
            last_source_seq: seq,
            ..Default::default()
        };
        beats.send_copy(beat(0)).unwrap();
        ready.send(()).unwrap();
        let mut seq = 0;
        loop {
            // Beats while idle, as hatnd does: a subscriber gets the history only when the
            // publisher next sends.
            match rounds.recv_timeout(Duration::from_millis(20)) {
                Ok(()) => {}
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                    beats.send_copy(beat(seq)).unwrap();
                    continue;
                }
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            }
            seq += 1;
            events
                .notify_with_custom_event_id(EventId::new(service::frame_event::SOON))
                .unwrap();
            std::thread::sleep(gap);
            let mut f = frames.loan_uninit().unwrap();
            // SAFETY: all-zero bytes are a valid PredictionFrame (integers and floats only).
            let mut f = unsafe {
                std::ptr::write_bytes(f.payload_mut().as_mut_ptr(), 0, 1);
                f.assume_init()
            };
            let p = f.payload_mut();
            p.layout_version = hatn_types::LAYOUT_VERSION;
            (p.instance, p.seq, p.source_seq) = (7, seq, seq);
            p.published_ns = hatn_types::clock::monotonic_ns();
            f.send().unwrap();
            events
                .notify_with_custom_event_id(EventId::new(service::frame_event::PUBLISHED))
                .unwrap();
            beats.send_copy(beat(seq)).unwrap();
        }
    });
    is_ready.recv().unwrap();
    (go, daemon)
}

/// Frames of [`announcing_daemon`] (announced `gap` before each) met awake by a client that
/// stays awake `spin` after an announcement; every frame must arrive either way.
fn met_awake(test: &str, gap: Duration, spin: Duration) -> u64 {
    let prefix = unique_prefix(test);
    let (go, daemon) = announcing_daemon(prefix.clone(), gap);
    quiet_iceoryx();
    let mut c = Client::connect(&ClientConfig {
        spin_for_frame: spin,
        ..client_config(&prefix)
    })
    .unwrap();
    for seq in 1..=3 {
        go.send(()).unwrap();
        let f = c.wait_next(Duration::from_secs(5)).unwrap().unwrap();
        assert_eq!(f.source_seq, seq);
    }
    let met = c.stats().frames_met_awake;
    drop((c, go));
    daemon.join().unwrap();
    met
}

#[test]
fn an_announced_frame_is_met_awake_within_the_clients_spin() {
    let _timed = timed();
    let gap = Duration::from_millis(5);
    assert_eq!(met_awake("met-awake", gap, Duration::from_millis(500)), 3);
    // A spin shorter than the gap ends, and the wait sleeps until the frame's notification.
    assert_eq!(
        met_awake("spin-too-short", gap, Duration::from_micros(500)),
        0
    );
    assert_eq!(met_awake("no-spin", gap, Duration::ZERO), 0);
}

#[test]
fn kill9_then_restart_resumes_and_never_reports_stale_as_fresh() {
    let _timed = timed();
    let prefix = unique_prefix("restart");
    let mut first = Daemon::start(&prefix);
    let mut c = connect(&prefix);
    let cfg = c.config().clone();
    let first_instance = c.last_heartbeat().unwrap().instance;
    let mut seq = 0u64;
    for _ in 0..5 {
        seq += 1;
        assert_eq!(round_trip(&mut c, &traffic(seq, 4)), Some(true));
    }

    first.kill9();
    let killed = Instant::now();
    // Perception keeps publishing into the void; the client must turn stale, not stay fresh.
    let settle = cfg.heartbeat_timeout.max(cfg.max_frame_age) + Duration::from_millis(200);
    let mut turned_stale = false;
    while killed.elapsed() < settle + Duration::from_secs(1) {
        seq += 1;
        c.publish(&traffic(seq, 4)).unwrap();
        let f = c.latest().unwrap().unwrap();
        if killed.elapsed() > settle {
            assert!(!f.is_fresh(), "a dead daemon's frame reported fresh: {f:?}");
        }
        turned_stale |= !f.is_fresh();
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(turned_stale);
    assert!(!c.daemon_alive());

    let restarted = Instant::now();
    let _second = Daemon::start(&prefix);
    let mut resumed = None;
    let mut first_beat = None;
    while restarted.elapsed() < Duration::from_secs(20) {
        seq += 1;
        c.publish(&traffic(seq, 4)).unwrap();
        if let Some(f) = c.wait_next(Duration::from_millis(100)).unwrap() {
            if f.is_fresh() {
                assert_ne!(
                    f.instance, first_instance,
                    "old instance's frame reported fresh"
                );
                resumed = Some(restarted.elapsed());
                break;
            }
            assert!(matches!(
                f.freshness(),
                Freshness::Stale(
                    StaleReason::OtherInstance { .. }
                        | StaleReason::DaemonSilent { .. }
                        | StaleReason::TooOld { .. }
                )
            ));
        }
        if first_beat.is_none()
            && c.last_heartbeat()
                .is_some_and(|h| h.instance != first_instance)
        {
            first_beat = Some(restarted.elapsed());
        }
    }
    let resumed = resumed.expect("client never resumed after the restart");
    let first_beat = first_beat.unwrap_or(resumed);
    eprintln!(
        "restart: first heartbeat of the new hatnd after {:?}, first fresh frame after {:?} (from spawn), {:?} after the daemon was up",
        first_beat,
        resumed,
        resumed.saturating_sub(first_beat)
    );
    // Requirement: resume within 1 s of the daemon being back. Slack for a loaded 2-core CI
    // machine, where even process start can take a while.
    assert!(
        resumed.saturating_sub(first_beat) < Duration::from_secs(3),
        "resumed {resumed:?} after restart"
    );
    assert_eq!(c.stats().daemon_restarts, 1);
    // And it keeps going.
    for _ in 0..3 {
        seq += 1;
        assert_eq!(round_trip(&mut c, &traffic(seq, 4)), Some(true));
    }
}

/// Not a test on its own: the body of a child process that reads frames until killed.
#[test]
fn child_reader_process() {
    let Ok(prefix) = std::env::var("HATN_E2E_CHILD_READER") else {
        return;
    };
    let mut c = connect(&prefix);
    let mut announced = false;
    loop {
        // Holds the borrowed frame while "working", as a real planner would.
        if let Some(f) = c.wait_next(Duration::from_millis(100)).unwrap() {
            let _held = f.len;
            if !announced {
                println!("READING");
                announced = true;
            }
            std::thread::sleep(Duration::from_millis(30));
        }
    }
}

#[test]
fn a_client_killed_while_reading_leaves_the_daemon_serving_others() {
    let prefix = unique_prefix("deadclient");
    let mut d = Daemon::start(&prefix);
    let mut c = connect(&prefix);
    let mut seq = 0u64;
    for round in 0..2 {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args([
                "--exact",
                &test_name(module_path!(), "child_reader_process"),
            ])
            .args(["--nocapture", "--test-threads", "1"])
            .env("HATN_E2E_CHILD_READER", &prefix)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if line.contains("READING") {
                    let _ = tx.send(());
                }
            }
        });
        let start = Instant::now();
        loop {
            seq += 1;
            assert_eq!(round_trip(&mut c, &traffic(seq, 16)), Some(true));
            if rx.try_recv().is_ok() {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "child never read (round {round})"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        for _ in 0..20 {
            seq += 1;
            assert_eq!(round_trip(&mut c, &traffic(seq, 16)), Some(true));
        }
    }
    assert!(d.alive());
}

/// Snapshots the daemon has handled so far (ticked or rejected), from its heartbeat.
fn handled(c: &mut hatn_client::Client) -> u64 {
    c.daemon_alive();
    c.last_heartbeat()
        .map_or(0, |h| h.ticks + h.rejected_snapshots)
}

/// Waits until the daemon has handled more than `before` snapshots.
fn wait_handled(c: &mut hatn_client::Client, before: u64) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        if handled(c) > before {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("daemon did not handle snapshot {}", before + 1);
}

/// Publishes `snap` and returns a copy of the frame answering it.
fn frame_for(c: &mut hatn_client::Client, snap: &PerceptionSnapshot) -> Box<PredictionFrame> {
    match exchange(c, snap) {
        Some((frame, _)) => frame,
        None => panic!("no frame for snapshot {}", snap.seq),
    }
}

fn fill_garbage(bytes: &mut [u8], seed: &mut u64) {
    for b in bytes {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        *b = *seed as u8;
    }
}

#[test]
fn bad_input_is_rejected_or_flagged_and_the_daemon_keeps_serving() {
    let (mut d, mut c) = serving("badinput");
    let mut seq = 1u64;
    assert_eq!(round_trip(&mut c, &traffic(seq, 4)), Some(true));

    // NaN, inf, duplicate ids: those agents flagged, the others predicted.
    seq += 1;
    let agents = [
        car(1, 0.0, 5.0),
        AgentState {
            x: f32::NAN,
            ..car(2, 0.0, 5.0)
        },
        AgentState {
            vx: f32::INFINITY,
            ..car(3, 0.0, 5.0)
        },
        AgentState {
            yaw: f32::NEG_INFINITY,
            ..car(4, 0.0, 5.0)
        },
        car(1, 9.0, 5.0),
        car(5, 0.0, 5.0),
    ];
    let f = frame_for(&mut c, &snapshot(seq, &agents));
    assert_eq!(f.len, 6);
    assert_eq!(f.rejected_agents, 4);
    let st: Vec<u32> = f.agents().iter().map(|a| a.status).collect();
    assert!(f.agents()[0].is_predicted() && f.agents()[5].is_predicted());
    for (i, a) in f.agents().iter().enumerate().take(4).skip(1) {
        assert_ne!(a.status & status::REJECTED_INVALID, 0, "agent {i}");
        assert_eq!(a.num_modes, 0);
    }
    assert_ne!(st[4] & status::REJECTED_DUPLICATE, 0);

    // 10,000 agents claimed: the 128 that fit are served, the frame says it was truncated.
    seq += 1;
    let mut s = traffic(seq, MAX_AGENTS as u32);
    s.len = 10_000;
    let f = frame_for(&mut c, &s);
    assert_eq!(f.len as usize, MAX_AGENTS);
    assert_ne!(f.flags & frame_flags::TRUNCATED, 0);
    assert_eq!(f.rejected_agents as usize, 10_000 - MAX_AGENTS);

    // Time going backwards: skipped and counted, no frame.
    let before = c.last_heartbeat().unwrap().rejected_snapshots;
    let mut s = traffic(seq + 1, 4);
    s.stamp_ns = TICK_NS; // far behind
    let n = handled(&mut c);
    c.publish(&s).unwrap();
    wait_handled(&mut c, n);
    assert_eq!(c.last_heartbeat().unwrap().rejected_snapshots, before + 1);

    // Garbage bytes: a wholly random snapshot (bad layout) and random agents under a good
    // header.
    let mut rng = 0x2545_F491_4F6C_DD1Du64;
    let mut rejected = before + 1;
    for k in 0..20u64 {
        seq += 1;
        // One at a time: a burst would overflow the daemon's input buffer, losing snapshots.
        let n = handled(&mut c);
        let mut loan = c.loan_snapshot(seq, seq * TICK_NS).unwrap();
        let p: *mut PerceptionSnapshot = &mut *loan;
        // SAFETY: any bit pattern is a valid PerceptionSnapshot (integers and floats only).
        let bytes = unsafe {
            std::slice::from_raw_parts_mut(p.cast::<u8>(), size_of::<PerceptionSnapshot>())
        };
        fill_garbage(bytes, &mut rng);
        if k % 2 == 0 {
            loan.layout_version = hatn_types::LAYOUT_VERSION;
            loan.seq = seq;
            loan.stamp_ns = seq * TICK_NS;
        } else if loan.layout_version != hatn_types::LAYOUT_VERSION {
            rejected += 1;
        }
        loan.send().unwrap();
        wait_handled(&mut c, n);
    }
    assert_eq!(c.last_heartbeat().unwrap().rejected_snapshots, rejected);

    // Still serving, fresh.
    for _ in 0..3 {
        seq += 1;
        assert_eq!(round_trip(&mut c, &traffic(seq, 4)), Some(true));
    }
    let hb = *c.last_heartbeat().unwrap();
    assert!(hb.rejected_agents >= 4 + (10_000 - MAX_AGENTS as u64));
    assert!(d.alive());
}

/// Same shape as the wire frame, another layout version in its type name: what a client built
/// against other hatn-types would open.
#[derive(Debug, ZeroCopySend)]
#[type_name("hatn.PredictionFrame.v999")]
#[repr(C)]
struct OtherLayoutFrame(PredictionFrame);

#[test]
fn a_client_of_another_layout_is_refused_with_one_clear_line() {
    let prefix = unique_prefix("layout");
    let _d = Daemon::start(&prefix);
    // The real client connects (so the daemon is up) ...
    let _c = connect(&prefix);
    // ... one of another layout does not.
    let err =
        hatn_client::probe_predictions_as::<OtherLayoutFrame>(&client_config(&prefix)).unwrap_err();
    assert!(
        matches!(err, ClientError::IncompatibleLayout { .. }),
        "{err:?}"
    );
    let line = err.to_string();
    assert!(line.contains("another wire layout"), "{line}");
    assert!(!line.contains('\n'));
    // The real type still opens.
    hatn_client::probe_predictions_as::<PredictionFrame>(&client_config(&prefix)).unwrap();
}

/// Runs hatnd expecting it to refuse with exit status `code` (sysexits: 78 a bad
/// configuration, 69 a service unavailable); returns its stderr.
fn refused(args: &[&str], code: i32) -> String {
    let out = Command::new(hatnd_path())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(code), "{args:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn refuses_to_start_with_one_clear_line() {
    let dir = std::env::temp_dir().join(unique_prefix("refuse"));
    std::fs::create_dir_all(&dir).unwrap();
    let bad_key = dir.join("bad-key.toml");
    std::fs::write(&bad_key, "prefix = \"x\"\nthread = 2\n").unwrap();
    let bad_value = dir.join("bad-value.toml");
    std::fs::write(&bad_value, "threads = \"two\"\n").unwrap();
    let bad_map = dir.join("map.osm");
    std::fs::write(&bad_map, "<osm><node id=\"1\" lat=\"x\"/></osm>").unwrap();
    let model_dir = dir.join("model");
    std::fs::create_dir_all(&model_dir).unwrap();
    let p = unique_prefix("refuse");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--config".into(), bad_key.display().to_string()],
            "thread",
        ),
        (
            vec!["--config".into(), bad_value.display().to_string()],
            "threads",
        ),
        (
            vec![
                "--config".into(),
                dir.join("missing.toml").display().to_string(),
            ],
            "missing.toml",
        ),
        (
            vec![
                "--map".into(),
                dir.join("missing.osm").display().to_string(),
            ],
            "missing.osm",
        ),
        (vec!["--map".into(), bad_map.display().to_string()], "map"),
        (
            vec!["--model".into(), dir.join("nope").display().to_string()],
            "model",
        ),
        (
            vec!["--model".into(), model_dir.display().to_string()],
            "model",
        ),
        (vec!["--threads".into(), "3".into()], "threads"),
        (vec!["--prefix".into(), "bad prefix".into()], "prefix"),
    ];
    for (mut args, needle) in cases {
        if !args.iter().any(|a| a == "--prefix") {
            args.extend(["--prefix".to_owned(), p.clone()]);
        }
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let err = refused(&argv, 78);
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{argv:?}: {err}");
        assert!(lines[0].starts_with("hatnd: error: "), "{argv:?}: {err}");
        assert!(lines[0].contains(needle), "{argv:?}: {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_second_daemon_on_the_same_prefix_is_refused() {
    let prefix = unique_prefix("twice");
    let mut first = Daemon::start(&prefix);
    let _c = connect(&prefix);
    let err = refused(&["--prefix", &prefix, "--log", "warn"], 69);
    assert!(err.contains("already serving"), "{err}");
    assert!(first.alive());
    // A client still gets fresh frames from the first.
    let mut c = connect(&prefix);
    assert_eq!(round_trip(&mut c, &traffic(1, 2)), Some(true));
}
