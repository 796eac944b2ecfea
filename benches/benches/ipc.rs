//! IPC round trip through shared memory: the client publishes a snapshot, hatnd's service loop
//! (in-process, on its own thread, a unique prefix) ticks and publishes the frame, the client
//! wakes with the frame borrowed in place. 8 and 128 vehicles; engine on one and two threads.
//!
//! Across processes, as deployed: `ipc_cross_process` publishes the simulated intersection's
//! vehicles to a real hatnd child (its map, no model) and times publish -> frame seen by a
//! second client; `ipc_raw_iceoryx2` times the floor under it, a raw iceoryx2 ping-pong with
//! the same payload types against an echo process (`hatn bench --serve-pong`). Both time the
//! whole round trip (the answering side's own work included), never the filling.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use criterion::BenchmarkGroup;
use criterion::measurement::WallTime;
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hatn::cli::bench::ipc::{HatnPair, Round};
use hatn::cli::bench::raw::RawPing;
use hatn::cli::bench::traffic::Traffic;
use hatn_benches::{TICK_NS, fill_from_tracks, parallel_lanes, simulated_vehicles};
use hatn_client::{Client, ClientConfig};
use hatn_types::PerceptionSnapshot;
use hatnd::{self as service, RunOptions, ServiceConfig, Settings};

/// A service loop on its own thread; stopped and joined on drop.
struct InProcessDaemon {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl InProcessDaemon {
    fn start(prefix: &str, threads: usize) -> Self {
        let settings = Settings {
            prefix: Some(prefix.to_owned()),
            threads: Some(threads),
            ..Settings::default()
        };
        let loaded = match ServiceConfig::resolve(settings).and_then(service::load) {
            Ok(l) => l,
            Err(e) => panic!("{e:#}"),
        };
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || {
            let opts = RunOptions {
                handle_signals: false,
                stop: Some(s),
            };
            if let Err(e) = service::run(loaded, opts) {
                panic!("{e:#}");
            }
        });
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for InProcessDaemon {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn round_trip(c: &mut Criterion) {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let mut g = c.benchmark_group("ipc_round_trip");
    for threads in [1, 2] {
        let prefix = format!("hatn-bench-{}-{threads}", std::process::id());
        let _daemon = InProcessDaemon::start(&prefix, threads);
        let mut client = match Client::connect(&ClientConfig {
            timeout: Duration::from_secs(20),
            ..ClientConfig::new(prefix)
        }) {
            Ok(c) => c,
            Err(e) => panic!("{e}"),
        };
        let mut k = 0u64;
        for n in [8usize, 128] {
            let mut s = parallel_lanes(1, n);
            g.bench_with_input(BenchmarkId::new(format!("{threads}thr"), n), &n, |b, _| {
                b.iter(|| {
                    k += 1;
                    s.seq = k;
                    s.stamp_ns = k * TICK_NS;
                    if client.publish(&s).is_err() {
                        panic!("publish failed");
                    }
                    loop {
                        match client.wait_next(Duration::from_secs(5)) {
                            Ok(Some(f)) if f.source_seq == k => break f.len,
                            Ok(Some(_)) => continue,
                            other => panic!("no answer: {other:?}"),
                        }
                    }
                })
            });
        }
    }
    g.finish();
}

/// The simulated intersection's map written to a file of its own, for a hatnd child.
/// One round trip of a measured pair: fills the snapshot (through the callback), publishes
/// it and returns what the answer took.
type RoundTrip<'a> =
    dyn FnMut(&mut dyn FnMut(u64, &mut PerceptionSnapshot)) -> anyhow::Result<Round> + 'a;

/// `round_trip` at `n` vehicles as criterion's `id/n`, timed by the round trips themselves
/// (publish -> answer seen), so filling the snapshot is not counted.
fn bench_round_trips(
    g: &mut BenchmarkGroup<'_, WallTime>,
    id: &str,
    n: usize,
    tracks: &[Vec<hatn_types::AgentState>],
    round_trip: &mut RoundTrip<'_>,
) {
    let mut fill = |k: u64, s: &mut PerceptionSnapshot| {
        fill_from_tracks(s, k, n, tracks);
    };
    g.bench_with_input(BenchmarkId::new(id, n), &n, |b, _| {
        b.iter_custom(|iters| {
            (0..iters)
                .map(|_| match round_trip(&mut fill) {
                    Ok(r) => r.latency,
                    Err(e) => panic!("{e:#}"),
                })
                .sum()
        })
    });
}

fn cross_process(c: &mut Criterion) {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let traffic = match Traffic::simulated() {
        Ok(t) => t,
        Err(e) => panic!("{e:#}"),
    };
    let dir = std::env::temp_dir().join(format!("hatn-bench-ipc-{}", std::process::id()));
    let map = match traffic.map_file(&dir) {
        Ok(m) => m,
        Err(e) => panic!("{e:#}"),
    };
    let prefix = format!("hatn-bench-xproc-{}", std::process::id());
    let map_arg = map.display().to_string();
    let mut daemon = hatn_e2e::Daemon::start_with(&prefix, &["--map", &map_arg]);
    let mut pair = match HatnPair::connect(&prefix, Duration::from_secs(20)) {
        Ok(p) => p,
        Err(e) => panic!("{e:#}"),
    };
    let mut g = c.benchmark_group("ipc_cross_process");
    for n in [8usize, 128] {
        bench_round_trips(&mut g, "hatnd", n, &traffic.tracks, &mut |fill| {
            pair.round_trip(fill, Duration::from_secs(5))
        });
    }
    g.finish();
    drop(pair);
    // SIGTERM, so hatnd removes its services (a kill -9 would leave them in shared memory).
    daemon.terminate(Duration::from_secs(5));
    let _ = std::fs::remove_dir_all(&dir);
}

fn raw_iceoryx2(c: &mut Criterion) {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let (_, tracks) = simulated_vehicles();
    let hatn = hatn_e2e::hatn_path();
    let mut g = c.benchmark_group("ipc_raw_iceoryx2");
    for n in [8usize, 128] {
        // One echo per size: it stops by itself after a few idle seconds, and criterion's
        // analysis between sizes may take that long.
        let prefix = format!("hatn-bench-raw-{}-{n}", std::process::id());
        let mut ping = match RawPing::start(&hatn, &prefix) {
            Ok(p) => p,
            Err(e) => panic!("{e:#}"),
        };
        bench_round_trips(&mut g, "echo", n, &tracks, &mut |fill| {
            ping.round_trip(fill, Duration::from_secs(5))
        });
        if let Err(e) = ping.finish() {
            panic!("{e:#}");
        }
    }
    g.finish();
}

criterion_group!(benches, round_trip, cross_process, raw_iceoryx2);
criterion_main!(benches);
