//! IPC round trip through shared memory: the client publishes a snapshot, hatnd's service loop
//! (in-process, on its own thread, a unique prefix) ticks and publishes the frame, the client
//! wakes with the frame borrowed in place. 8 and 128 vehicles; engine on one and two threads.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hatn_benches::{TICK_NS, parallel_lanes};
use hatn_client::{Client, ClientConfig};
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

criterion_group!(benches, round_trip);
criterion_main!(benches);
