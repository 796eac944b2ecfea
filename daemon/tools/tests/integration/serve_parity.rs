//! Train/serve parity: the engine, fed a recording frame by frame through its history rings,
//! serves the learned model's prediction for every scored window exactly as `hatn eval --model
//! --route inferred` computes it from the recording file.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use hatn::cli::replay::{offline_adaptation, recording_offset_ns};
use hatn::sim::{SceneKind, SimConfig, simulate};
use hatn_core::Trajectory;
use hatn_core::data::{Recording, windows};
use hatn_core::engine::{Engine, EngineConfig, HatnPredictor, PathCv, Predictor};
use hatn_core::eval::learned::{AdaptationScores, ModelColumn};
use hatn_core::eval::{LearnedOutput, LearnedPredictor as _, future};
use hatn_core::learned::LearnedModel;
use hatn_core::learned::adapt::MekfConfig;
use hatn_core::learned::calibration::Calibration;
use hatn_core::map::Map;
use hatn_core::scene::{Routing, SceneConfig, SemanticGraph, build_scene};
use hatn_types::{AgentPrediction, T_F, status};
use hatn_types::{AgentState, LAYOUT_VERSION, MAX_AGENTS, PerceptionSnapshot, PredictionFrame};

fn builtin_model() -> LearnedModel {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/sim-intersection");
    LearnedModel::load(&dir).expect("the built-in model loads")
}

/// A simulated intersection recording, rounded to f32 as the wire carries it (so the engine and
/// the offline side see equal inputs), and its map.
fn simulated_recording(seed: u64) -> (Arc<Map>, Recording) {
    let sim = simulate(&SimConfig {
        scene: SceneKind::Intersection,
        seed,
        duration_s: 30.0,
        ..SimConfig::default()
    })
    .expect("simulating");
    let map = Arc::new(Map::from_osm_str(&sim.scene_name, &sim.osm).expect("the map loads"));
    let mut rec = sim.recording.clone();
    for p in rec.tracks.iter_mut().flat_map(|t| t.points.iter_mut()) {
        p.pos = p.pos.as_vec2().as_dvec2();
        p.vel = p.vel.as_vec2().as_dvec2();
        p.yaw = f64::from(p.yaw as f32);
    }
    (map, rec)
}

/// Feeds `rec` frame by frame through `engine`, stamped as `hatn replay` stamps it (frame `f`
/// at `f` × 0.1 s plus whole seconds), and calls `check` with each frame number and the
/// predictions served for it.
fn serve_frames<P: Predictor>(
    engine: &mut Engine<P>,
    rec: &Recording,
    mut check: impl FnMut(i64, &PredictionFrame),
) {
    // SAFETY: all-zero bytes are a valid PredictionFrame (integers and floats only).
    let mut frame: Box<PredictionFrame> = unsafe { Box::new_zeroed().assume_init() };
    let mut snap = Box::new(PerceptionSnapshot {
        layout_version: LAYOUT_VERSION,
        len: 0,
        seq: 0,
        stamp_ns: 0,
        agents: [AgentState::default(); MAX_AGENTS],
    });
    let offset_ns = recording_offset_ns(rec.first_frame(), 100_000_000);
    for f in rec.first_frame()..=rec.last_frame() {
        snap.len = 0;
        snap.seq = (f - rec.first_frame() + 1) as u64;
        snap.stamp_ns = (offset_ns + f * 100_000_000) as u64;
        for (ti, p) in rec.at_frame(f) {
            assert!(snap.push(rec.tracks[ti].agent_state(p)));
        }
        engine.tick(&snap, &mut frame).expect("a valid snapshot");
        check(f, &frame);
    }
}

/// What `hatn eval --model --route inferred --stride STRIDE` predicts for every window of `rec`
/// the model takes, in the order it scores them (frame by frame), keyed by (track id, frame).
fn offline_predictions(
    rec: &Recording,
    routing: &mut Routing,
    column: &mut ModelColumn,
    stride: usize,
) -> Vec<((u32, i64), LearnedOutput)> {
    let mut by_time = windows(rec, stride);
    by_time.sort_by_key(|w| (w.frame(rec), w.track));
    let mut out = Vec::new();
    let mut frame = None;
    for w in by_time {
        if frame != Some(w.frame(rec)) {
            frame = Some(w.frame(rec));
            column.begin_frame(w.frame(rec));
        }
        let Some(truth) = future(&rec.tracks[w.track], w) else {
            continue;
        };
        let Some(scene) = build_scene(routing, w, &SceneConfig::default()) else {
            continue;
        };
        let graph = SemanticGraph::from_scene(&scene, routing);
        if let Some(o) = column.predict(routing, &scene, &graph, &truth) {
            out.push(((rec.tracks[w.track].id, w.frame(rec)), o));
        }
    }
    column.end_recording();
    out
}

/// The engine serving `model` on `map`, its vehicles split over two threads as hatnd runs the
/// model.
fn two_thread_engine(model: &Arc<LearnedModel>, map: &Arc<Map>) -> Engine<HatnPredictor> {
    engine_of(HatnPredictor::new(model.clone(), PathCv::default()), map)
}

/// [`two_thread_engine`] adapting every vehicle with `mekf`.
fn two_thread_engine_adapting(
    model: &Arc<LearnedModel>,
    map: &Arc<Map>,
    mekf: MekfConfig,
) -> Engine<HatnPredictor> {
    engine_of(
        HatnPredictor::new(model.clone(), PathCv::default()).with_adaptation(mekf),
        map,
    )
}

fn engine_of(predictor: HatnPredictor, map: &Arc<Map>) -> Engine<HatnPredictor> {
    let config = EngineConfig {
        threads: 2,
        parallel_min_agents: 2,
        ..EngineConfig::default()
    };
    Engine::new(config, predictor, Some(map.clone())).expect("engine")
}

/// `hatn eval --adapt --route inferred` of `rec` (every window `stride` frames apart), its
/// adapted trajectories kept.
fn adapted_offline(
    map: &Map,
    rec: &Recording,
    model: &LearnedModel,
    mekf: MekfConfig,
    stride: usize,
) -> AdaptationScores {
    offline_adaptation(map, std::slice::from_ref(rec), model, mekf, stride, true)
}

fn distance(served: &[[f32; 2]; T_F], truth: &Trajectory) -> f64 {
    (0..T_F)
        .map(|k| {
            ((f64::from(served[k][0]) - truth[k].x).powi(2)
                + (f64::from(served[k][1]) - truth[k].y).powi(2))
            .sqrt()
        })
        .fold(0.0, f64::max)
}

/// Serves `rec` through `engine` and compares mode 0 of every agent that has an offline
/// trajectory (it must be served by the model) with it; `each` sees every served agent first,
/// told whether it has one. Every offline sample must be served. Returns the largest
/// difference (m).
fn worst_difference<P: Predictor>(
    engine: &mut Engine<P>,
    rec: &Recording,
    offline: &HashMap<(u32, i64), Trajectory>,
    mut each: impl FnMut(i64, &AgentPrediction, bool),
) -> f64 {
    let (mut compared, mut worst) = (0usize, 0.0f64);
    serve_frames(engine, rec, |f, frame| {
        for a in frame.agents() {
            let truth = offline.get(&(a.track_id, f));
            each(f, a, truth.is_some());
            let Some(truth) = truth else {
                continue;
            };
            assert!(
                a.status & status::MODEL != 0,
                "track {} frame {f}: not served by the model (status {:#x})",
                a.track_id,
                a.status
            );
            worst = worst.max(distance(&a.modes()[0].points, truth));
            compared += 1;
        }
    });
    assert_eq!(
        compared,
        offline.len(),
        "every offline sample served online"
    );
    worst
}

/// With online adaptation, the engine serves each vehicle what `hatn eval --adapt --route
/// inferred` predicts for it (each vehicle's filter fed the same observations in the same
/// order), flags it ADAPTED, and the adapted trajectories differ from the trained ones; with a
/// calibration fitted to adaptation, each adapted vehicle's `sigma` is the radius offline
/// evaluation scores it with, scaled by its own filter's spread.
#[test]
fn the_engine_adapts_as_offline_evaluation_does() {
    let (map, rec) = simulated_recording(22);
    let mut model = builtin_model();
    let mekf = MekfConfig {
        tau: 2,
        sigma_r: 1e-4,
        ..MekfConfig::default()
    };
    let scores = adapted_offline(&map, &rec, &model, mekf, 5);
    assert!(scores.updates > 100, "{} corrections", scores.updates);
    let offline: HashMap<(u32, i64), Trajectory> = scores
        .trajectories
        .iter()
        .map(|&(id, f, t)| ((id, f), t))
        .collect();
    assert!(offline.len() > 20, "only {} offline samples", offline.len());
    let base = scores.base.summary();
    let adapted = scores.adapted.summary();
    assert_ne!(base.ade_3s, adapted.ade_3s, "adaptation changed nothing");
    let mut calibration = Calibration::from_errors(&scores.base_errors).expect("samples");
    assert!(calibration.fit_adapted(&scores.adapted_errors, &scores.adapted_spreads));
    // Served as the spread itself, so the check below sees each vehicle's filter.
    let adapted = calibration.adapted.as_mut().expect("fitted");
    adapted.sigma_per_spread.fill(1.0);
    adapted.spread_offset_m2.fill(0.0);
    let spreads: HashMap<(u32, i64), Option<f32>> = scores
        .trajectories
        .iter()
        .zip(&scores.adapted_spreads)
        .map(|(&(id, f, _), &u)| ((id, f), u))
        .collect();
    model.calibration = Some(calibration.clone());
    let model = Arc::new(model);

    let mut engine = two_thread_engine_adapting(&model, &map, mekf);
    let mut flagged = 0usize;
    let mut served_spreads = Vec::new();
    let mut expected = [0.0f32; T_F];
    let worst = worst_difference(&mut engine, &rec, &offline, |f, a, scored| {
        assert!(
            a.modes()
                .iter()
                .all(|m| m.points.iter().flatten().all(|v| v.is_finite())),
            "a non-finite served position"
        );
        flagged += usize::from(scored && a.status & status::ADAPTED != 0);
        let Some(&spread) = spreads.get(&(a.track_id, f)) else {
            return;
        };
        calibration.sigma_into(spread, &mut expected);
        let served = a.modes()[0].sigma;
        for (s, e) in served.iter().zip(&expected) {
            assert!(
                (s - e).abs() <= 1e-2 * e,
                "track {} frame {f}: sigma {s} served, {e} offline",
                a.track_id
            );
        }
        if spread.is_some() {
            served_spreads.push(served[T_F - 1]);
        }
    });
    served_spreads.sort_by(f32::total_cmp);
    assert!(
        served_spreads.len() > 20
            && served_spreads[served_spreads.len() - 1] > 1.2 * served_spreads[0],
        "adapted vehicles' radii do not follow their filters: {served_spreads:?}"
    );
    let compared = offline.len();
    assert!(
        flagged * 10 >= compared * 9,
        "{flagged} of {compared} flagged ADAPTED"
    );
    assert!(
        worst < 5e-4,
        "served and offline adapted trajectories differ by {worst} m"
    );
    eprintln!("{compared} adapted windows compared, worst difference {worst:.2e} m");
}

#[test]
fn the_engine_serves_what_offline_evaluation_predicts() {
    let (map, rec) = simulated_recording(21);
    let rec = &rec;
    let model = Arc::new(builtin_model());

    // Offline, from the recording file: what `hatn eval --model --route inferred` scores.
    let mut offline: HashMap<(u32, i64), Trajectory> = HashMap::new();
    let mut routing = Routing::inferred(&map, rec);
    let mut column = ModelColumn::new(&model);
    for (key, o) in offline_predictions(rec, &mut routing, &mut column, 5) {
        offline.insert(key, o.trajectory);
    }
    assert!(offline.len() > 20, "only {} offline samples", offline.len());

    // Online: every frame through the engine, its vehicles split over two threads as hatnd
    // runs the model.
    let mut engine = two_thread_engine(&model, &map);
    let worst = worst_difference(&mut engine, rec, &offline, |_, a, _| {
        assert!(
            a.status & status::ADAPTED == 0,
            "adapted without adaptation"
        );
    });
    let compared = offline.len();
    // Served positions are f32 map coordinates: tens of micrometres of rounding at most.
    assert!(
        worst < 5e-4,
        "served and offline trajectories differ by {worst} m"
    );
    eprintln!("{compared} windows compared, worst difference {worst:.2e} m");
}

/// The built-in model with a linear fallback fitted on `rec` and its weight learned online,
/// from a prior weak enough to move within one short recording.
fn builtin_with_online_fallback(map: &Map, rec: &Recording) -> LearnedModel {
    use hatn_core::learned::HatnConfig;
    use hatn_core::learned::model::CONFIG_FILE;
    use hatn_core::learned::weights::WeightFile;
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/sim-intersection");
    let mut config = HatnConfig::load(&dir.join(CONFIG_FILE)).expect("the built-in config");
    config.edn.linear = true;
    config.edn.linear_blend = 0.375;
    config.edn.linear_online = true;
    config.edn.linear_prior_m = 2.0;
    let (mut weights, _) = WeightFile::load_dir(&dir).expect("the built-in weights");
    let rows = hatn_model::Dataset::build(
        map,
        std::slice::from_ref(rec),
        5,
        &SceneConfig::default(),
        |_| {},
    )
    .0;
    let (weight, bias) = hatn_model::train::fit_linear(&rows).expect("fitting the fallback");
    hatn_model::model::insert_linear(&mut weights, weight, bias);
    LearnedModel::from_weights(config, weights).expect("the model with its fallback")
}

/// With the linear fallback's weight learned online (`learned::fallback`), the engine keeps
/// the same predictions for evidence as offline evaluation, folds them at the same instants,
/// and so serves every window what `hatn eval --route inferred` predicts, with a weight that
/// has moved off its prior; both end on the same weight.
#[test]
fn the_engine_learns_the_fallback_weight_as_offline_evaluation_does() {
    let (map, rec) = simulated_recording(23);
    let model = Arc::new(builtin_with_online_fallback(&map, &rec));
    let prior = model.config.edn.linear_blend as f32;

    let mut routing = Routing::inferred(&map, &rec);
    let mut column = ModelColumn::new(&model);
    let predictions = offline_predictions(&rec, &mut routing, &mut column, 10);
    let moved = predictions
        .iter()
        .filter_map(|(_, o)| o.fallback_weight)
        .filter(|w| (w - prior).abs() > 0.01)
        .count();
    assert!(
        moved > 20,
        "the weight moved off its prior for {moved} samples only"
    );
    let offline: HashMap<(u32, i64), Trajectory> = predictions
        .into_iter()
        .map(|(k, o)| (k, o.trajectory))
        .collect();

    let mut engine = two_thread_engine(&model, &map);
    let worst = worst_difference(&mut engine, &rec, &offline, |_, _, _| {});
    assert!(
        worst < 5e-4,
        "served and offline trajectories differ by {worst} m"
    );
    let (online, offline) = (
        engine.predictor().fallback_weight().expect("a fallback"),
        column.fallback_weight().expect("a fallback"),
    );
    assert!(
        (online - offline).abs() < 1e-4,
        "hatnd ends on weight {online}, offline evaluation on {offline}"
    );
}

/// With online adaptation and the fallback's weight learned online, the engine serves what
/// `hatn eval --adapt --route inferred` predicts: both learn the weight from the adapted
/// predictions, tick by tick, and end on the same weight.
#[test]
fn the_engine_adapts_and_learns_the_fallback_weight_as_offline_evaluation_does() {
    let (map, rec) = simulated_recording(23);
    let model = Arc::new(builtin_with_online_fallback(&map, &rec));
    let mekf = MekfConfig::default();
    let scores = adapted_offline(&map, &rec, &model, mekf, 10);
    let offline_weight = scores
        .online
        .as_ref()
        .map(|w| w.weight())
        .expect("the model learns its fallback's weight online");
    let prior = model.config.edn.linear_blend as f32;
    assert!(
        (offline_weight - prior).abs() > 0.01,
        "the weight stayed at its prior {prior}"
    );
    let offline: HashMap<(u32, i64), Trajectory> = scores
        .trajectories
        .iter()
        .map(|&(id, f, t)| ((id, f), t))
        .collect();
    assert!(offline.len() > 20, "only {} offline samples", offline.len());

    let mut engine = two_thread_engine_adapting(&model, &map, mekf);
    let worst = worst_difference(&mut engine, &rec, &offline, |_, _, _| {});
    assert!(
        worst < 5e-4,
        "served and offline adapted trajectories differ by {worst} m"
    );
    let online = engine.predictor().fallback_weight().expect("a fallback");
    assert!(
        (online - offline_weight).abs() < 1e-4,
        "hatnd ends on weight {online}, offline evaluation on {offline_weight}"
    );
}
