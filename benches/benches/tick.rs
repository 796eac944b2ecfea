//! One engine tick (validate, histories, prediction into the frame) for 8, 32, 64 and 128
//! vehicles, on one and on two threads: constant velocity on parallel lanes, the route-aware
//! path_cv on a simulated intersection (vehicles replaying its tracks), and the learned model
//! (the built-in one, as `hatnd --model` serves it) on the same intersection, without and with
//! online adaptation (the full pipeline). Then each stage of the full pipeline's 64-vehicle
//! tick on one thread, timed inside real ticks (`hatn bench` reports the same split).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hatn_benches::{TICK_NS, engine, fill_from_tracks, frame, parallel_lanes, simulated_vehicles};
use std::sync::Arc;

use hatn_core::engine::{Engine, EngineConfig, HatnPredictor, PathCv, Predictor};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::adapt::MekfConfig;
use hatn_core::learned::net::Work;
use std::time::Duration;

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

/// `predictor()` on the simulated intersection's replayed vehicles, 8 to 128, one and two
/// threads, splitting from `parallel_min_agents`.
fn replayed<P: Predictor>(
    c: &mut Criterion,
    group: &str,
    parallel_min_agents: usize,
    predictor: impl Fn() -> P,
) {
    let (map, tracks) = simulated_vehicles();
    let mut g = c.benchmark_group(group);
    for threads in [1, 2] {
        for n in [8usize, 32, 64, 128] {
            let cfg = EngineConfig {
                threads,
                parallel_min_agents,
                ..EngineConfig::default()
            };
            let mut e = match Engine::new(cfg, predictor(), Some(map.clone())) {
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

fn tick_path_cv(c: &mut Criterion) {
    replayed(
        c,
        "engine_tick_path_cv",
        EngineConfig::default().parallel_min_agents,
        PathCv::default,
    );
}

fn builtin_model() -> Arc<LearnedModel> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../daemon/tools/models/sim-intersection");
    match LearnedModel::load(&dir) {
        Ok(m) => Arc::new(m),
        Err(e) => panic!("loading the built-in model: {e:#}"),
    }
}

fn tick_hatn(c: &mut Criterion) {
    let model = builtin_model();
    // hatnd's split with a model (its `parallel_min_agents` default).
    replayed(c, "engine_tick_hatn", 2, || {
        HatnPredictor::new(model.clone(), PathCv::default())
    });
}

/// The full pipeline: the model with online adaptation, as `hatnd --model DIR --adapt`.
fn tick_hatn_adapted(c: &mut Criterion) {
    let model = builtin_model();
    replayed(c, "engine_tick_hatn_adapted", 2, || {
        HatnPredictor::new(model.clone(), PathCv::default()).with_adaptation(MekfConfig::default())
    });
}

/// One stage's share of real ticks: 64 vehicles, full pipeline, one thread.
fn stages(c: &mut Criterion) {
    type Stage = fn(&Work, &hatn_core::engine::PrepareWork) -> u64;
    let stages: [(&str, Stage); 7] = [
        ("online_recording", |_, p| p.recording_ns),
        ("route_inference", |_, p| p.routes_ns),
        ("scene_and_graph", |w, _| w.scene_ns),
        ("model_inputs", |w, _| w.inputs_ns),
        ("sgn", |w, _| w.sgn_ns),
        ("edn", |w, _| w.edn_ns),
        ("mekf", |w, _| w.mekf_ns),
    ];
    let (map, tracks) = simulated_vehicles();
    let model = builtin_model();
    let n = 64;
    let mut g = c.benchmark_group("engine_stages_64");
    for (name, stage) in stages {
        let cfg = EngineConfig {
            threads: 1,
            ..EngineConfig::default()
        };
        let predictor = HatnPredictor::new(model.clone(), PathCv::default())
            .with_adaptation(MekfConfig::default());
        let mut e = match Engine::new(cfg, predictor, Some(map.clone())) {
            Ok(e) => e,
            Err(e) => panic!("starting the engine: {e}"),
        };
        let mut s = parallel_lanes(1, 0);
        let mut out = frame();
        let mut k = 1u64;
        let probe = |e: &Engine<HatnPredictor>| {
            (
                HatnPredictor::work(e.track_states()),
                e.predictor().prepare_work(),
            )
        };
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut ns = 0;
                for _ in 0..iters {
                    k += 1;
                    fill_from_tracks(&mut s, k, n, &tracks);
                    let (w0, p0) = probe(&e);
                    let _ = e.tick(&s, &mut out);
                    let (w1, p1) = probe(&e);
                    ns += stage(&w1, &p1) - stage(&w0, &p0);
                }
                Duration::from_nanos(ns)
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    tick,
    tick_path_cv,
    tick_hatn,
    tick_hatn_adapted,
    stages
);
criterion_main!(benches);
