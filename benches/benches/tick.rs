//! One engine tick (validate, histories, prediction into the frame) for 8, 32, 64 and 128
//! vehicles, on one and on two threads: constant velocity on parallel lanes, and the
//! route-aware path_cv on a simulated intersection (vehicles replaying its tracks).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hatn_benches::{TICK_NS, engine, fill_from_tracks, frame, parallel_lanes, simulated_vehicles};
use hatn_core::engine::{Engine, EngineConfig, PathCv};

fn tick(c: &mut Criterion) {
    let mut g = c.benchmark_group("engine_tick");
    for threads in [1, 2] {
        for n in [8usize, 32, 64, 128] {
            let mut s = parallel_lanes(1, n);
            let mut e = engine(threads);
            let mut out = frame();
            let mut k = 1u64;
            g.bench_with_input(BenchmarkId::new(format!("{threads}thr"), n), &n, |b, _| {
                b.iter(|| {
                    // Time must move on, or the snapshot is rejected as going backwards.
                    k += 1;
                    s.seq = k;
                    s.stamp_ns = k * TICK_NS;
                    e.tick(&s, &mut out).ok()
                })
            });
        }
    }
    g.finish();
}

fn tick_path_cv(c: &mut Criterion) {
    let (map, tracks) = simulated_vehicles();
    let mut g = c.benchmark_group("engine_tick_path_cv");
    for threads in [1, 2] {
        for n in [8usize, 32, 64, 128] {
            let cfg = EngineConfig {
                threads,
                ..EngineConfig::default()
            };
            let mut e = match Engine::new(cfg, PathCv::default(), Some(map.clone())) {
                Ok(e) => e,
                Err(e) => panic!("starting the engine: {e}"),
            };
            let mut s = parallel_lanes(1, 0);
            let mut out = frame();
            let mut k = 1u64;
            g.bench_with_input(BenchmarkId::new(format!("{threads}thr"), n), &n, |b, _| {
                b.iter(|| {
                    k += 1;
                    fill_from_tracks(&mut s, k, n, &tracks);
                    e.tick(&s, &mut out).ok()
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, tick, tick_path_cv);
criterion_main!(benches);
