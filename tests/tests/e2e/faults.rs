//! hatnd under the faults a vehicle produces, against the real process: perception that
//! pauses, repeats and jumps, writers that never notify, a daemon that stalls, two daemons
//! started at once. Each test uses its own prefix and stops what it started; the CPU-bound
//! ones run with two busy processes beside them, since the hangs they guard against show
//! under load. Bounds are generous liveness limits, not timings.

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hatn_client::{Freshness, StaleReason};
use hatn_e2e::*;
use hatn_types::status;

/// Heartbeat sequence numbers as the client sees them arrive, polled for `span`.
fn heartbeat_gaps(c: &mut hatn_client::Client, span: Duration) -> (u64, Duration) {
    let start = Instant::now();
    let mut last_seq = c.last_heartbeat().map_or(0, |h| h.seq);
    let mut last_at = Instant::now();
    let mut beats = 0;
    let mut worst = Duration::ZERO;
    while start.elapsed() < span {
        c.daemon_alive();
        let seq = c.last_heartbeat().map_or(0, |h| h.seq);
        if seq != last_seq {
            beats += seq.saturating_sub(last_seq);
            worst = worst.max(last_at.elapsed());
            last_seq = seq;
            last_at = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    worst = worst.max(last_at.elapsed());
    (beats, worst)
}

/// Waits (generously) for a heartbeat satisfying `ok`.
fn wait_heartbeat(
    c: &mut hatn_client::Client,
    ok: impl Fn(&hatn_types::Heartbeat) -> bool,
) -> hatn_types::Heartbeat {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        c.daemon_alive();
        if let Some(h) = c.last_heartbeat()
            && ok(h)
        {
            return *h;
        }
        assert!(Instant::now() < deadline, "no such heartbeat");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn heartbeats_keep_coming_while_no_perception_arrives_under_load() {
    let _timed = timed();
    let _busy = Busy::start(2);
    let (mut d, mut c) = serving("idle");
    let (beats, worst) = heartbeat_gaps(&mut c, Duration::from_secs(5));
    eprintln!("idle 5 s under load: {beats} heartbeats, worst gap {worst:?}");
    // 100 ms period: about 50. A hung loop sends none.
    assert!(beats >= 20, "only {beats} heartbeats in 5 s");
    assert!(
        worst < Duration::from_secs(2),
        "heartbeats stopped for {worst:?}"
    );
    assert!(d.alive());
    // And it still answers.
    assert_eq!(round_trip(&mut c, &traffic(1, 4)), Some(true));
}

#[test]
fn a_writer_that_never_notifies_gets_every_snapshot_answered_under_load() {
    let _timed = timed();
    let _busy = Busy::start(2);
    let prefix = unique_prefix("silent");
    let _d = Daemon::start(&prefix);
    let mut reader = connect(&prefix);
    let writer = SilentWriter::open(&prefix);
    for seq in 1..=30u64 {
        writer.publish(&traffic(seq, 8));
        let answer = answer_to(&mut reader, seq, Duration::from_secs(5));
        assert!(
            answer.is_some(),
            "snapshot {seq} of a silent writer unanswered"
        );
        // Pauses of perception in between: the loop must not fall asleep for good.
        if seq % 10 == 0 {
            std::thread::sleep(Duration::from_millis(1500));
        }
    }
}

#[test]
fn a_stalled_perception_repeating_its_stamp_wipes_no_track() {
    let (_d, mut c) = serving("repeat");
    warm_up(&mut c, 12, 6);
    // Perception stalls and republishes its last snapshot with the same stamp.
    let mut stalled = traffic(12, 6);
    for k in 0..20 {
        stalled.seq = 100 + k;
        c.publish(&stalled).unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    wait_heartbeat(&mut c, |h| h.duplicate_snapshots == 20);
    let mut s = traffic(13, 6);
    s.seq = 200;
    let (frame, fresh) = exchange(&mut c, &s).unwrap();
    assert!(fresh);
    let hb = wait_heartbeat(&mut c, |h| h.last_source_seq == 200);
    assert_eq!(hb.tracked_agents, 6);
    assert_eq!(hb.rejected_snapshots, 0);
    // The histories survived: 13 steps, no longer a short history.
    assert_full_histories(&frame);
}

#[test]
fn one_snapshot_stamped_far_ahead_costs_only_itself() {
    let (_d, mut c) = serving("future");
    warm_up(&mut c, 10, 4);
    let mut wild = traffic(11, 4);
    wild.stamp_ns = u64::MAX / 2;
    c.publish(&wild).unwrap();
    // The next second of real data is answered, on the same histories.
    for seq in 12..=21 {
        let mut s = traffic(seq - 1, 4);
        s.seq = seq;
        let (frame, fresh) = exchange(&mut c, &s)
            .unwrap_or_else(|| panic!("real snapshot {seq} rejected after a wild stamp"));
        assert!(fresh);
        assert_full_histories(&frame);
    }
    assert_eq!(c.last_heartbeat().unwrap().rejected_snapshots, 1);
}

#[test]
fn a_teleport_or_a_reused_id_restarts_the_track() {
    let (_d, mut c) = serving("teleport");
    warm_up(&mut c, 5, 3);
    let mut s = traffic(6, 3);
    s.agents[1].x += 50.0;
    let (frame, _) = exchange(&mut c, &s).unwrap();
    assert_ne!(frame.get(1).unwrap().status & status::TRACK_RESTARTED, 0);
    assert_eq!(frame.get(0).unwrap().status & status::TRACK_RESTARTED, 0);
    assert!(frame.get(1).unwrap().is_predicted());
}

#[test]
fn the_valid_copy_of_a_duplicated_id_is_kept() {
    let (_d, mut c) = serving("dupid");
    let mut bad = car(9, f32::NAN, 10.0);
    bad.y = 27.0;
    let good = car(9, 1.0, 10.0);
    let (frame, _) = exchange(&mut c, &snapshot(1, &[bad, good])).unwrap();
    assert_ne!(frame.agents[0].status & status::REJECTED_ANY, 0);
    assert!(frame.agents[1].is_predicted());
    assert!((frame.agents[1].modes[0].points[0][0] - 2.0).abs() < 1e-3);
}

#[test]
fn after_a_stall_only_the_newest_snapshot_is_answered_and_not_as_fresh() {
    let (d, mut c) = serving("stall");
    warm_up(&mut c, 5, 4);
    let ticks_before = wait_heartbeat(&mut c, |h| h.last_source_seq == 5).ticks;
    // The daemon stalls while perception goes on at 10 Hz.
    d.pause();
    for seq in 6..=10 {
        c.publish(&traffic(seq, 4)).unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(300));
    d.resume();
    let (frame, _) = answer_to(&mut c, 10, Duration::from_secs(5)).unwrap();
    assert!(
        frame.input_wait_ns >= 500_000_000,
        "input waited {} ns",
        frame.input_wait_ns
    );
    let hb = wait_heartbeat(&mut c, |h| h.ticks > ticks_before);
    assert_eq!(hb.skipped_snapshots, 4, "{hb:?}");
    assert_eq!(hb.ticks, ticks_before + 1, "{hb:?}");
    // Judged with the daemon beating again: too old, by the wait of its input.
    let f = c.latest().unwrap().unwrap();
    assert_eq!(f.source_seq, 10);
    assert!(
        matches!(f.freshness(), Freshness::Stale(StaleReason::TooOld { .. })),
        "{:?}",
        f.freshness()
    );
    // Perception goes on: fresh again at once, on histories that saw every step.
    let (frame, fresh) = exchange(&mut c, &traffic(11, 4)).unwrap();
    assert!(fresh);
    assert_full_histories(&frame);
}

#[test]
fn two_daemons_started_at_the_same_moment_one_serves() {
    let _timed = timed();
    let _busy = Busy::start(2);
    for round in 0..4 {
        let prefix = unique_prefix("race");
        let spawn = || {
            Command::new(hatnd_path())
                .args(["--prefix", &prefix, "--log", "warn"])
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        };
        let mut pair = [spawn(), spawn()];
        std::thread::sleep(Duration::from_secs(3));
        let exited: Vec<usize> = (0..2)
            .filter(|&i| matches!(pair[i].try_wait(), Ok(Some(_))))
            .collect();
        assert_eq!(exited.len(), 1, "round {round}: {exited:?} of 2 exited");
        let loser = &mut pair[exited[0]];
        let status = loser.wait().unwrap();
        let mut err = String::new();
        use std::io::Read;
        loser
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        // EX_UNAVAILABLE (sysexits): another hatnd serves the prefix.
        assert_eq!(status.code(), Some(69), "round {round}: {err}");
        assert_eq!(lines.len(), 1, "round {round}: {err}");
        assert!(lines[0].contains("already serving"), "round {round}: {err}");
        let mut c = connect(&prefix);
        assert_eq!(round_trip(&mut c, &traffic(1, 2)), Some(true));
        for p in &mut pair {
            let _ = p.kill();
            let _ = p.wait();
        }
    }
}

#[test]
fn a_frame_of_a_stopped_daemon_turns_stale_by_its_heartbeat() {
    let (mut d, mut c) = serving("silence");
    assert_eq!(round_trip(&mut c, &traffic(1, 2)), Some(true));
    d.pause();
    std::thread::sleep(c.config().heartbeat_timeout + Duration::from_millis(200));
    let f = c.latest().unwrap().unwrap();
    assert!(matches!(
        f.freshness(),
        Freshness::Stale(StaleReason::DaemonSilent { .. })
    ));
    d.resume();
    assert!(d.alive());
}

/// The static config file iceoryx2 keeps for `service` (under its default root).
fn service_file(service: &str) -> Option<std::path::PathBuf> {
    let needle = format!("service_name = \"{service}\"");
    std::fs::read_dir("/tmp/iceoryx2/services")
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| std::fs::read_to_string(p).is_ok_and(|t| t.contains(&needle)))
}

#[test]
fn a_corrupted_service_is_reported_as_that() {
    let prefix = unique_prefix("corrupt");
    let mut d = Daemon::start(&prefix);
    let _ = connect(&prefix);
    d.kill9();
    let Some(file) = service_file(&format!("{prefix}/heartbeat")) else {
        eprintln!("skipped: iceoryx2 keeps its services elsewhere than /tmp/iceoryx2");
        return;
    };
    // What a process dying half-way through creating the service leaves behind.
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();
    std::fs::write(&file, "garbage").unwrap();

    let cfg = hatn_client::ClientConfig {
        timeout: Duration::from_secs(3),
        ..client_config(&prefix)
    };
    let line = hatn_client::Client::connect(&cfg)
        .err()
        .unwrap()
        .to_string();
    assert!(
        line.contains("half-created") || line.contains("corrupted"),
        "{line}"
    );
    assert!(!line.contains("no hatnd answered"), "{line}");
    let out = Command::new(hatnd_path())
        .args(["--prefix", &prefix, "--log", "warn"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(69), "{err}");
    assert!(err.contains("half-created or corrupted"), "{err}");
    let _ = std::fs::remove_file(&file);
}
