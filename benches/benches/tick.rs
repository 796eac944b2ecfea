//! One engine tick (validate, histories, prediction into the frame) for 8, 32, 64 and 128
//! vehicles, on one and on two threads: constant velocity on parallel lanes, and the
//! route-aware path_cv on a simulated intersection (vehicles replaying its tracks).

use std::sync::Arc;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hatn::sim::{SimConfig, simulate};
use hatn_benches::{TICK_NS, engine, frame, scene};
use hatn_core::engine::{Engine, EngineConfig, PathCv};
use hatn_core::map::Map;
use hatn_types::{AgentState, MAX_AGENTS, PerceptionSnapshot};

fn tick(c: &mut Criterion) {
    let mut g = c.benchmark_group("engine_tick");
    for threads in [1, 2] {
        for n in [8usize, 32, 64, 128] {
            let mut s = scene(1, n);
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
            let mut s = scene(1, 0);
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

/// The simulated intersection's map and the states of its vehicles along their tracks.
fn simulated_vehicles() -> (Arc<Map>, Vec<Vec<AgentState>>) {
    let sim = match simulate(&SimConfig {
        duration_s: 60.0,
        ..SimConfig::default()
    }) {
        Ok(s) => s,
        Err(e) => panic!("simulating: {e}"),
    };
    let map = match Map::from_osm_str(&sim.scene_name, &sim.osm) {
        Ok(m) => Arc::new(m),
        Err(e) => panic!("loading the simulated map: {e}"),
    };
    let tracks = sim
        .recording
        .tracks
        .iter()
        .filter(|t| t.points.len() >= 60)
        .map(|t| t.points.iter().map(|p| t.agent_state(p)).collect())
        .collect();
    (map, tracks)
}

/// `n` vehicles at step `k`, vehicle `i` replaying track `i % tracks` shifted in time.
fn fill_from_tracks(s: &mut PerceptionSnapshot, k: u64, n: usize, tracks: &[Vec<AgentState>]) {
    s.seq = k;
    s.stamp_ns = k * TICK_NS;
    s.len = 0;
    for i in 0..n.min(MAX_AGENTS) {
        let t = &tracks[i % tracks.len()];
        let a = t[(k as usize + 13 * i) % t.len()];
        s.push(AgentState {
            track_id: 7000 + i as u32,
            ..a
        });
    }
}

criterion_group!(benches, tick, tick_path_cv);
criterion_main!(benches);
