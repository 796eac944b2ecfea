//! After warm-up, a tick allocates nothing, on one thread or two, with tracks coming and going.

#![allow(clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};

use hatn_benches::{TICK_NS, fill_from_tracks, frame, parallel_lanes, simulated_vehicles};
use hatn_core::engine::{ConstantVelocity, Engine, EngineConfig, PathCv, Predictor, TickView};
use hatn_types::{AgentPrediction, AgentState, MAX_AGENTS, PerceptionSnapshot, status};

/// Constant velocity that always splits over the two threads, so the worker path is covered.
struct SplitCv;

impl Predictor for SplitCv {
    type TrackState = u64;
    fn name(&self) -> &'static str {
        "split-cv"
    }
    fn parallel_min_agents(&self) -> usize {
        2
    }
    fn predict(&self, view: &TickView<'_>, i: usize, n: &mut u64, out: &mut AgentPrediction) {
        ConstantVelocity::default().predict(view, i, &mut (), out);
        *n += 1;
    }
}

struct Counting;

static ALLOCS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

thread_local! {
    /// This thread's allocations (const-initialised: reading it never allocates).
    static HERE: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

fn count_one() {
    ALLOCS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let _ = HERE.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// The counter is global: tests that count take turns.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Allocations on any thread (the engine's worker included) while `f` runs.
fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCS.load(std::sync::atomic::Ordering::SeqCst);
    f();
    let after = ALLOCS.load(std::sync::atomic::Ordering::SeqCst);
    after - before
}

#[test]
fn ticks_allocate_nothing_after_warm_up() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for threads in [1, 2] {
        let cfg = EngineConfig {
            threads,
            parallel_min_agents: 2,
            ..EngineConfig::default()
        };
        let mut e = Engine::new(cfg, SplitCv, None).unwrap();
        let mut out = frame();
        let mut s = parallel_lanes(1, 128);
        let mut step = |k: u64, e: &mut Engine<SplitCv>, s: &mut PerceptionSnapshot| {
            s.seq = k;
            s.stamp_ns = k * TICK_NS;
            // Churn: a quarter of the ids change every 40 steps, so tracks are created and
            // forgotten all the time.
            let epoch = (k / 40) as u32;
            for (i, a) in s.agents.iter_mut().enumerate().take(32) {
                *a = AgentState {
                    track_id: 50_000 + epoch * 100 + i as u32,
                    ..*a
                };
            }
            assert!(e.tick(s, &mut out).is_ok());
        };
        for k in 1..=200 {
            step(k, &mut e, &mut s);
        }
        let n = allocations_during(|| {
            for k in 201..=600 {
                step(k, &mut e, &mut s);
            }
        });
        assert_eq!(n, 0, "{threads} thread(s): {n} allocations in 400 ticks");
    }
}

/// 128 vehicles driving the tracks of a simulated intersection, on its map, for the route-aware
/// predictor (route inference in `prepare`, one mode per path in `predict`).
#[test]
fn path_cv_ticks_allocate_nothing_after_warm_up() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (map, tracks) = simulated_vehicles();
    for threads in [1, 2] {
        let cfg = EngineConfig {
            threads,
            parallel_min_agents: 2,
            ..EngineConfig::default()
        };
        let mut e = Engine::new(cfg, PathCv::default(), Some(map.clone())).unwrap();
        let mut out = frame();
        let mut s = parallel_lanes(1, 0);
        let mut routed = 0usize;
        let mut step = |k: u64, e: &mut Engine<PathCv>, s: &mut PerceptionSnapshot| {
            assert_eq!(fill_from_tracks(s, k, MAX_AGENTS, &tracks), MAX_AGENTS);
            assert!(e.tick(s, &mut out).is_ok());
            routed += out
                .agents()
                .iter()
                .filter(|a| a.status & status::ROUTE_INFERRED != 0)
                .count();
        };
        for k in 1..=100 {
            step(k, &mut e, &mut s);
        }
        let n = allocations_during(|| {
            for k in 101..=300 {
                step(k, &mut e, &mut s);
            }
        });
        assert_eq!(n, 0, "{threads} thread(s): {n} allocations in 200 ticks");
        assert!(
            routed > 100 * 128,
            "only {routed} route-inferred predictions"
        );
    }
}

/// The model's per-vehicle loop with online adaptation (SGN, EDN encode, decode with the
/// Jacobian of the first τ steps, the MEKF correction, the memory of the last τ predictions)
/// allocates nothing once its buffers are sized, over a whole simulated track.
#[test]
fn the_adapted_model_loop_allocates_nothing_after_warm_up() {
    use hatn::sim::{SceneKind, SimConfig, simulate};
    use hatn_core::learned::LearnedModel;
    use hatn_core::learned::adapt::{MekfConfig, VehicleAdaptation};
    use hatn_core::learned::features::model_inputs;
    use hatn_core::learned::net::{Increments, Scratch, SgnOutput};
    use hatn_core::map::Map;
    use hatn_core::scene::{Routing, SceneConfig, SemanticGraph, build_scene};
    use hatn_types::{T_F, T_H};

    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../daemon/tools/models/sim-intersection");
    let model = LearnedModel::load(&dir).unwrap();
    let sim = simulate(&SimConfig {
        scene: SceneKind::Intersection,
        seed: 23,
        duration_s: 20.0,
        ..SimConfig::default()
    })
    .unwrap();
    let map = Map::from_osm_str(&sim.scene_name, &sim.osm).unwrap();
    let rec = &sim.recording;
    let (ti, track) = rec
        .tracks
        .iter()
        .enumerate()
        .max_by_key(|(_, t)| t.points.len())
        .unwrap();
    assert!(track.points.len() > 60, "a long track");
    // Scenes and model inputs are built outside the counted loop: this test counts the model's
    // own loop (the learned engine test counts whole ticks, scenes and inputs included).
    let mut routing = Routing::inferred(&map, rec);
    let mut inputs = Vec::new();
    for current in T_H - 1..track.points.len() {
        let w = hatn_core::data::Window { track: ti, current };
        let Some(scene) = build_scene(&mut routing, w, &SceneConfig::default()) else {
            continue;
        };
        let graph = SemanticGraph::from_scene(&scene, &routing);
        if let Some((sgn, edn)) = model_inputs(&routing, &scene, &graph) {
            let p = &track.points[current];
            inputs.push((
                p.frame,
                p.pos,
                scene.route.path,
                scene.route.frenet[current],
                sgn,
                edn,
            ));
        }
    }
    assert!(inputs.len() > 40, "{} model inputs", inputs.len());
    // Both ways of linearising the corrections.
    for relinearize in [false, true] {
        let mekf = MekfConfig {
            tau: 3,
            sigma_r: 1e-3,
            relinearize,
            ..MekfConfig::default()
        };
        let mut state = VehicleAdaptation::new(&model.edn.output_parameters(), mekf);
        let mut s = Scratch::default();
        let mut intention = SgnOutput::default();
        let mut inc: Increments = [0.0; 2 * T_F];
        let mut step = |i: usize, state: &mut VehicleAdaptation| {
            let (frame, pos, path, now, sgn, edn) = &inputs[i];
            state.observe(&map, &model.edn, &mut s, *frame, *pos);
            model.sgn.forward(sgn, &mut s, &mut intention);
            let goal = intention.goal_mean_m();
            model.edn.encode(edn, &mut s);
            let theta = Some(state.theta());
            model
                .edn
                .decode_with_jacobian(edn, goal, theta, T_F, 3, &mut s, &mut inc);
            let last = (T_H - 1) * hatn_core::learned::features::EDN_IN;
            let prev = [edn[last], edn[last + 1]];
            state.record(
                *frame,
                *path,
                *now,
                &inc,
                Some(&s.jacobian),
                s.context(),
                prev,
                goal,
            );
        };
        // Warm-up: one pass sizes every buffer for the largest graph of the scene; then the same
        // vehicle again from a reset state (as a slot reused by a new vehicle).
        for i in 0..inputs.len() {
            step(i, &mut state);
        }
        state.reset();
        let n = allocations_during(|| {
            for i in 0..inputs.len() {
                step(i, &mut state);
            }
        });
        assert!(
            state.filter.updates > 20,
            "{} corrections",
            state.filter.updates
        );
        assert_eq!(
            n,
            0,
            "{n} allocations in {} steady-state steps",
            inputs.len()
        );
    }
}

/// The learned predictor with online adaptation (`hatnd --model` with the built-in model) on
/// the simulated intersection: the online recording, route inference, every vehicle's scene,
/// graph, model inputs, SGN, EDN and MEKF correction. Tracks come and go (a quarter of the ids
/// change every 40 steps, and the replayed tracks wrap round, restarting their vehicles), so
/// slots are reused by new vehicles.
#[test]
fn learned_ticks_allocate_nothing_after_warm_up() {
    use hatn_core::engine::HatnPredictor;
    use hatn_core::learned::LearnedModel;
    use hatn_core::learned::adapt::MekfConfig;
    use std::sync::Arc;

    /// Few enough for a debug build (a vehicle costs milliseconds there); still a few at
    /// each conflict.
    const VEHICLES: usize = 24;
    /// Long enough for the slots in use to have served scenes as large as later ones.
    const WARM_UP: u64 = 120;
    const COUNTED: u64 = 40;
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (map, tracks) = simulated_vehicles();
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../daemon/tools/models/sim-intersection");
    let model = Arc::new(LearnedModel::load(&dir).unwrap());
    for threads in [1, 2] {
        let cfg = EngineConfig {
            threads,
            parallel_min_agents: 2,
            ..EngineConfig::default()
        };
        let predictor = HatnPredictor::new(model.clone(), PathCv::default())
            .with_adaptation(MekfConfig::default());
        let mut e = Engine::new(cfg, predictor, Some(map.clone())).unwrap();
        let mut out = frame();
        let mut s = parallel_lanes(1, 0);
        // Returns how many agents the model served and how many of them adapted.
        let mut step = |k: u64, e: &mut Engine<HatnPredictor>, s: &mut PerceptionSnapshot| {
            assert_eq!(fill_from_tracks(s, k, VEHICLES, &tracks), VEHICLES);
            let epoch = (k / 40) as u32;
            for a in s.agents.iter_mut().take(VEHICLES / 4) {
                a.track_id += 100_000 * (epoch + 1);
            }
            assert!(e.tick(s, &mut out).is_ok());
            let flagged = |bit| out.agents().iter().filter(|a| a.status & bit != 0).count();
            (flagged(status::MODEL), flagged(status::ADAPTED))
        };
        for k in 1..=WARM_UP {
            step(k, &mut e, &mut s);
        }
        let (mut modelled, mut adapted) = (0usize, 0usize);
        let n = allocations_during(|| {
            for k in WARM_UP + 1..=WARM_UP + COUNTED {
                let (m, a) = step(k, &mut e, &mut s);
                modelled += m;
                adapted += a;
            }
        });
        assert_eq!(
            n, 0,
            "{threads} thread(s): {n} allocations in {COUNTED} ticks"
        );
        let all = VEHICLES * COUNTED as usize;
        assert!(
            modelled * 2 > all,
            "only {modelled} of {all} served by the model"
        );
        assert!(
            adapted * 4 > modelled,
            "only {adapted} of {modelled} adapted"
        );
    }
}

/// hatnd's whole service loop (receive, tick, publish the frame and the heartbeat, wait),
/// with a client publishing snapshots and waiting for every frame in the same process:
/// after warm-up, neither side allocates anything of its own. The simulated intersection,
/// two threads. iceoryx2 0.10 itself allocates one small shared state per loaned
/// sample (`Publisher::loan_uninit` -> `ChunkMutSharedState::new` -> `Rc::new`), so a round
/// trip costs exactly its three loans: the frame and the heartbeat in hatnd, the snapshot in
/// the client; anything more is hatn's.
#[test]
fn the_service_loop_and_the_client_allocate_nothing_after_warm_up() {
    service_loop_allocates_nothing_after_warm_up(None, 64, 100);
}

/// The same with the built-in model and online adaptation (`hatnd --model --adapt`), fewer
/// vehicles for a debug build and a warm-up as long as the engine's own learned test.
#[test]
fn the_service_loop_with_the_model_allocates_nothing_after_warm_up() {
    let model = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../daemon/tools/models/sim-intersection");
    service_loop_allocates_nothing_after_warm_up(Some(model), 24, 120);
}

/// `vehicles` vehicles per snapshot, `warm_up` round trips, then 200 counted.
fn service_loop_allocates_nothing_after_warm_up(
    model: Option<std::path::PathBuf>,
    vehicles: usize,
    warm_up: u64,
) {
    use hatn::cli::bench::traffic::Traffic;
    use hatn_client::{Client, ClientConfig};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Duration;

    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let traffic = Traffic::simulated().unwrap();
    let run = format!(
        "hatn-alloc-free-{}-{}",
        std::process::id(),
        if model.is_some() { "model" } else { "path-cv" }
    );
    let dir = std::env::temp_dir().join(&run);
    let map = traffic.map_file(&dir).unwrap();
    let prefix = run;
    let adapt = model.is_some().then_some(true);
    let settings = hatnd::Settings {
        prefix: Some(prefix.clone()),
        map: Some(map),
        threads: Some(2),
        // Dead-node cleanup is housekeeping every few seconds, not part of a tick.
        cleanup_every_s: Some(3600.0),
        // So is the idle heartbeat, which a round trip on a loaded machine can outlast at its
        // default 100 ms; at 1 s the client still connects quickly (it waits for a beat).
        heartbeat_ms: Some(1_000),
        model,
        adapt,
        ..hatnd::Settings::default()
    };
    let loaded = hatnd::load(hatnd::ServiceConfig::resolve(settings).unwrap()).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let daemon = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let opts = hatnd::RunOptions {
                handle_signals: false,
                stop: Some(stop),
            };
            hatnd::run(loaded, opts).unwrap();
        })
    };
    let mut client = Client::connect(&ClientConfig {
        timeout: Duration::from_secs(20),
        ..ClientConfig::new(prefix)
    })
    .unwrap();
    let mut s = parallel_lanes(1, 0);
    let round = |k: u64, client: &mut Client, s: &mut PerceptionSnapshot| {
        assert_eq!(fill_from_tracks(s, k, vehicles, &traffic.tracks), vehicles);
        client.publish(s).unwrap();
        loop {
            match client.wait_next(Duration::from_secs(10)).unwrap() {
                Some(f) if f.source_seq == k => {
                    assert_eq!(f.len as usize, vehicles);
                    break;
                }
                Some(_) => continue,
                None => panic!("no frame for snapshot {k}"),
            }
        }
    };
    // hatnd sends the heartbeat answering a snapshot just after its frame, so a client that
    // has its frame may not have that heartbeat yet: the count waits for it at both ends of
    // the window, and its sequence numbers say how many heartbeats fell inside (two loaded
    // runs in four counted 201 otherwise).
    let settle = |client: &mut Client, k: u64| -> u64 {
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        loop {
            client.daemon_alive();
            if let Some(h) = client.last_heartbeat().filter(|h| h.last_source_seq >= k) {
                return h.seq;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "no heartbeat after snapshot {k}"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    };
    for k in 1..=warm_up {
        round(k, &mut client, &mut s);
    }
    let first_beat = settle(&mut client, warm_up);
    let client_before = HERE.with(|c| c.get());
    let mut last_beat = first_beat;
    let n = allocations_during(|| {
        for k in warm_up + 1..=warm_up + 200 {
            round(k, &mut client, &mut s);
        }
        last_beat = settle(&mut client, warm_up + 200);
    });
    let beats = (last_beat - first_beat) as usize;
    let on_client = HERE.with(|c| c.get()) - client_before;
    // What was served: the model (adapted) for most vehicles when it is loaded.
    let k = warm_up + 201;
    assert_eq!(
        fill_from_tracks(&mut s, k, vehicles, &traffic.tracks),
        vehicles
    );
    client.publish(&s).unwrap();
    let (mut modelled, mut adapted) = (0, 0);
    while let Some(f) = client.wait_next(Duration::from_secs(10)).unwrap() {
        if f.source_seq == k {
            modelled = f
                .agents()
                .iter()
                .filter(|a| a.status & status::MODEL != 0)
                .count();
            adapted = f
                .agents()
                .iter()
                .filter(|a| a.status & status::ADAPTED != 0)
                .count();
            break;
        }
    }
    if adapt.is_some() {
        assert!(
            modelled * 2 > vehicles && adapted * 2 > modelled,
            "{modelled} of {vehicles} served by the model, {adapted} adapted"
        );
    }
    stop.store(true, Ordering::Relaxed);
    daemon.join().unwrap();
    drop(client);
    let _ = std::fs::remove_dir_all(&dir);
    // One loan per frame and per heartbeat in hatnd, one per snapshot in the client.
    assert!(beats >= 200, "{beats} heartbeats for 200 frames");
    assert!(
        n <= 200 + beats + 200 && on_client <= 200,
        "{n} allocations in 200 round trips through the service loop ({beats} heartbeats), \
         {on_client} on the client's thread: more than iceoryx2's one per loaned sample"
    );
}
