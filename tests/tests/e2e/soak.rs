//! A soak of the real hatnd, bounded in time: 10 Hz perception of 128 agents with random
//! faults injected (bad values, duplicate ids, repeated, wild and backward stamps, teleports,
//! reused ids, lying lengths, wrong layouts, writers that never notify, perception pauses),
//! reader processes killed and restarted, the writer reconnecting, and the daemon killed and
//! restarted. It checks: no crash, no frame reported fresh that answers input older than the
//! client's age limit or comes from a killed daemon, heartbeat gaps within twice the period
//! outside restarts, and flat resident memory. `HATN_SOAK_S` sets the length (default 120 s).

#![allow(clippy::unwrap_used)]

use std::collections::HashMap;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hatn_e2e::*;
use hatn_types::{AgentState, Heartbeat, LAYOUT_VERSION, MAX_AGENTS, ServiceNames, service};
use iceoryx2::prelude::*;

const AGENTS: u32 = 128;
const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);

/// Not a test on its own: a planner process that reads frames until killed.
#[test]
fn soak_child_reader() {
    let Ok(prefix) = std::env::var("HATN_SOAK_CHILD") else {
        return;
    };
    let mut c = connect(&prefix);
    loop {
        if let Ok(Some(f)) = c.wait_next(Duration::from_millis(100)) {
            let _held = f.len;
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn spawn_reader(prefix: &str) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["--exact", &test_name(module_path!(), "soak_child_reader")])
        .args(["--test-threads", "1"])
        .env("HATN_SOAK_CHILD", prefix)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// A small deterministic generator, so a failing run can be repeated.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn chance(&mut self, p: f64) -> bool {
        (self.next() % 1_000_000) as f64 / 1e6 < p
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
}

/// Agent `i` at perception step `k`: cars on parallel lanes at 8–15 m/s.
fn agent(i: u32, k: u64) -> AgentState {
    let v = 8.0 + (i % 8) as f32;
    AgentState {
        y: 4.0 * i as f32,
        ..car(i, -300.0 + v * 0.1 * (k % 6000) as f32, v)
    }
}

#[derive(Default)]
struct Shared {
    /// When each snapshot seq was published.
    published: HashMap<u64, Instant>,
    /// Daemon instances killed, and when.
    killed: HashMap<u32, Instant>,
    /// Windows around restarts in which heartbeat gaps are not judged.
    restarts: Vec<(Instant, Instant)>,
}

#[derive(Default, Debug)]
struct Judged {
    fresh_frames: u64,
    stale_reported_fresh: u64,
    worst_gap: Duration,
    beats: u64,
}

#[test]
fn soak_faults_restarts_and_memory() {
    if std::env::var("HATN_SOAK_CHILD").is_ok() {
        return;
    }
    // Its heartbeat gaps are judged, under a load of its own.
    let _timed = timed();
    let secs: u64 = std::env::var("HATN_SOAK_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(120);
    let span = Duration::from_secs(secs);
    let prefix = unique_prefix("soak");
    let mut daemon = Daemon::start(&prefix);
    let shared = Arc::new(Mutex::new(Shared::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let max_age = client_config(&prefix).max_frame_age;
    // A client cannot know a daemon died before its heartbeats have been missing this long;
    // until then a frame of it is as good as its age.
    let silence_limit = client_config(&prefix).heartbeat_timeout;

    // The judge: a planner whose every "fresh" is checked against what the test knows.
    let judge = {
        let (prefix, shared, stop) = (prefix.clone(), shared.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut c = connect(&prefix);
            let node = NodeBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .unwrap();
            let hb_name = ServiceNames::new(&prefix).full(service::HEARTBEAT);
            let beats = node
                .service_builder(&ServiceName::new(&hb_name).unwrap())
                .publish_subscribe::<Heartbeat>()
                .open()
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap();
            let mut judged = Judged::default();
            let mut last_beat: Option<Heartbeat> = None;
            let mut instances: HashMap<u64, u32> = HashMap::new();
            while !stop.load(Ordering::Relaxed) {
                while let Ok(Some(b)) = beats.receive() {
                    let b = *b.payload();
                    judged.beats += 1;
                    instances.insert(b.instance, b.pid);
                    if let Some(prev) = last_beat
                        && prev.instance == b.instance
                        && b.seq == prev.seq + 1
                    {
                        let gap = Duration::from_nanos(b.stamp_ns.saturating_sub(prev.stamp_ns));
                        let sent = Instant::now();
                        let s = shared.lock().unwrap();
                        let in_restart = s.restarts.iter().any(|(a, z)| sent >= *a && sent <= *z);
                        if !in_restart {
                            judged.worst_gap = judged.worst_gap.max(gap);
                        }
                    }
                    last_beat = Some(b);
                }
                if let Ok(Some(f)) = c.latest()
                    && f.is_fresh()
                {
                    judged.fresh_frames += 1;
                    let now = Instant::now();
                    let s = shared.lock().unwrap();
                    let input_age = s.published.get(&f.source_seq).map(|t| now - *t);
                    let from_killed = instances
                        .get(&f.instance)
                        .and_then(|pid| s.killed.get(pid))
                        .is_some_and(|t| now > *t + silence_limit);
                    // Slack for this thread being scheduled between reading and judging.
                    let too_old =
                        input_age.is_some_and(|a| a > max_age + Duration::from_millis(50));
                    if too_old || from_killed {
                        judged.stale_reported_fresh += 1;
                        eprintln!(
                            "stale reported fresh: source_seq {} input age {input_age:?} from killed {from_killed}",
                            f.source_seq
                        );
                    }
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            judged
        })
    };

    let mut readers: Vec<Child> = (0..2).map(|_| spawn_reader(&prefix)).collect();
    let mut writer = connect(&prefix);
    let mut silent = SilentWriter::open(&prefix);
    let mut rng = Rng(0x005E_ED0F_50AC);
    let start = Instant::now();
    let mut next_daemon_kill = start + Duration::from_secs(40);
    let mut next_reader_kill = start + Duration::from_secs(15);
    let mut rss: Vec<(u64, u64)> = Vec::new();
    let mut rss_start = None;
    let mut daemon_started = start;
    let (mut restarts, mut crashes, mut faults, mut ticks) = (0u64, 0u64, 0u64, 0u64);
    let mut seq = 0u64;
    let mut step = 0u64;
    let mut snap = snapshot(0, &[]);
    while start.elapsed() < span {
        let tick_start = Instant::now();
        if !daemon.alive() {
            crashes += 1;
            eprintln!("hatnd exited by itself");
            daemon = Daemon::start(&prefix);
            daemon_started = Instant::now();
            rss_start = None;
        }
        if rss_start.is_none() && daemon_started.elapsed() > Duration::from_secs(5) {
            rss_start = rss_kib(daemon.pid());
        }
        if Instant::now() >= next_daemon_kill {
            if let (Some(a), Some(b)) = (rss_start, rss_kib(daemon.pid())) {
                rss.push((a, b));
            }
            let killed_at = Instant::now();
            {
                let mut s = shared.lock().unwrap();
                s.killed.insert(daemon.pid(), killed_at);
                s.restarts.push((
                    killed_at - HEARTBEAT_PERIOD,
                    killed_at + Duration::from_secs(5),
                ));
            }
            daemon.kill9();
            daemon = Daemon::start(&prefix);
            daemon_started = Instant::now();
            rss_start = None;
            restarts += 1;
            next_daemon_kill = Instant::now() + Duration::from_secs(40);
        }
        if Instant::now() >= next_reader_kill {
            let r = rng.below(readers.len() as u64) as usize;
            let _ = readers[r].kill();
            let _ = readers[r].wait();
            readers[r] = spawn_reader(&prefix);
            // The writer reconnects now and then too.
            writer = connect(&prefix);
            silent = SilentWriter::open(&prefix);
            next_reader_kill = Instant::now() + Duration::from_secs(15);
        }

        // One perception step, perhaps with faults.
        step += 1;
        seq += 1;
        snap.clear(seq, step * TICK_NS);
        snap.layout_version = LAYOUT_VERSION;
        for i in 0..AGENTS {
            snap.push(agent(i, step));
        }
        let mut repeats = 0;
        let mut via_silent = false;
        if rng.chance(0.15) {
            faults += 1;
            let i = rng.below(AGENTS as u64) as usize;
            match rng.below(10) {
                0 => snap.agents[i].x = f32::NAN,
                1 => {
                    // A corrupt copy of an id before the good one.
                    snap.agents[MAX_AGENTS - 1] = AgentState {
                        vx: f32::INFINITY,
                        ..snap.agents[i]
                    };
                    snap.agents.swap(i, MAX_AGENTS - 1);
                }
                2 => repeats = 1 + rng.below(15),
                3 => snap.stamp_ns = u64::MAX / 3,
                4 => snap.stamp_ns = TICK_NS,
                5 => snap.agents[i].x += 60.0,
                6 => snap.agents[i].kind = 3,
                7 => snap.len = 10_000,
                8 => via_silent = true,
                _ => {
                    // Perception pauses.
                    std::thread::sleep(Duration::from_millis(500 + rng.below(1500)));
                }
            }
        }
        if rng.chance(0.005) {
            faults += 1;
            snap.layout_version = 999;
        }
        for r in 0..=repeats {
            if r > 0 {
                seq += 1;
                snap.seq = seq;
            }
            shared.lock().unwrap().published.insert(seq, Instant::now());
            if via_silent {
                silent.publish(&snap);
            } else {
                let _ = writer.publish(&snap);
            }
            if r > 0 {
                std::thread::sleep(Duration::from_millis(100));
            }
        }
        ticks += 1;
        let spent = tick_start.elapsed();
        if spent < Duration::from_millis(100) {
            std::thread::sleep(Duration::from_millis(100) - spent);
        }
    }
    if let (Some(a), Some(b)) = (rss_start, rss_kib(daemon.pid())) {
        rss.push((a, b));
    }
    assert!(daemon.alive(), "hatnd died at the end of the soak");
    stop.store(true, Ordering::Relaxed);
    let judged = judge.join().unwrap();
    for r in &mut readers {
        let _ = r.kill();
        let _ = r.wait();
    }
    eprintln!(
        "soak {secs} s: {ticks} perception steps of {AGENTS} agents, {faults} faults, {restarts} daemon restarts, {crashes} crashes; {} heartbeats, worst gap {:?} outside restarts; {} fresh frames checked, {} stale reported fresh; RSS KiB (start, end) per daemon lifetime: {rss:?}",
        judged.beats, judged.worst_gap, judged.fresh_frames, judged.stale_reported_fresh
    );
    assert_eq!(crashes, 0);
    assert_eq!(judged.stale_reported_fresh, 0);
    assert!(judged.fresh_frames > 0);
    assert!(
        judged.worst_gap <= 2 * HEARTBEAT_PERIOD,
        "heartbeat gap {:?}",
        judged.worst_gap
    );
    for (a, b) in &rss {
        assert!(
            *b <= a + a / 10 + 4096,
            "resident memory grew from {a} KiB to {b} KiB"
        );
    }
}
