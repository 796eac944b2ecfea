//! Train/serve parity: the engine, fed a recording frame by frame through its history rings,
//! serves the learned model's prediction for every scored window exactly as `hatn eval --model
//! --route inferred` computes it from the recording file.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use hatn::sim::{SceneKind, SimConfig, simulate};
use hatn_core::Trajectory;
use hatn_core::data::windows;
use hatn_core::engine::{Engine, EngineConfig, HatnPredictor, PathCv};
use hatn_core::eval::LearnedPredictor as _;
use hatn_core::learned::LearnedModel;
use hatn_core::learned::eval::ModelColumn;
use hatn_core::map::Map;
use hatn_core::scene::{Routing, SceneConfig, SemanticGraph, build_scene};
use hatn_types::{AgentState, LAYOUT_VERSION, MAX_AGENTS, PerceptionSnapshot, PredictionFrame};
use hatn_types::{T_F, status};

fn builtin_model() -> LearnedModel {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models/sim-intersection");
    LearnedModel::load(&dir).expect("the built-in model loads")
}

#[test]
fn the_engine_serves_what_offline_evaluation_predicts() {
    let sim = simulate(&SimConfig {
        scene: SceneKind::Intersection,
        seed: 21,
        duration_s: 30.0,
        ..SimConfig::default()
    })
    .expect("simulating");
    let map = Arc::new(Map::from_osm_str(&sim.scene_name, &sim.osm).expect("the map loads"));
    // The wire carries f32: round the recording the same way, so both sides see equal inputs.
    let mut rec = sim.recording.clone();
    for p in rec.tracks.iter_mut().flat_map(|t| t.points.iter_mut()) {
        p.pos = p.pos.as_vec2().as_dvec2();
        p.vel = p.vel.as_vec2().as_dvec2();
        p.yaw = f64::from(p.yaw as f32);
    }
    let rec = &rec;
    let model = Arc::new(builtin_model());

    // Offline, from the recording file: what `hatn eval --model --route inferred` scores.
    let mut offline: HashMap<(u32, i64), Trajectory> = HashMap::new();
    let mut routing = Routing::inferred(&map, rec);
    let mut column = ModelColumn::new(&model);
    let mut keys = Vec::new();
    for w in windows(rec, 5) {
        let Some(scene) = build_scene(&mut routing, w, &SceneConfig::default()) else {
            continue;
        };
        let graph = SemanticGraph::from_scene(&scene, &routing);
        if column.push(&routing, &scene, &graph) {
            keys.push((rec.tracks[w.track].id, w.frame(rec)));
        }
    }
    for (k, o) in keys.into_iter().zip(column.flush().expect("predicting")) {
        offline.insert(k, o.trajectory);
    }
    assert!(offline.len() > 20, "only {} offline samples", offline.len());

    // Online: every frame through the engine, its vehicles split over two threads as hatnd
    // runs the model.
    let config = EngineConfig {
        threads: 2,
        parallel_min_agents: 2,
        ..EngineConfig::default()
    };
    let predictor = HatnPredictor::new(model.clone(), PathCv::default());
    let mut engine = Engine::new(config, predictor, Some(map.clone())).expect("engine");
    // SAFETY: all-zero bytes are a valid PredictionFrame (integers and floats only).
    let mut frame: Box<PredictionFrame> = unsafe { Box::new_zeroed().assume_init() };
    let mut snap = Box::new(PerceptionSnapshot {
        layout_version: LAYOUT_VERSION,
        len: 0,
        seq: 0,
        stamp_ns: 0,
        agents: [AgentState::default(); MAX_AGENTS],
    });
    let (mut compared, mut worst) = (0usize, 0.0f64);
    for f in rec.first_frame()..=rec.last_frame() {
        snap.len = 0;
        snap.seq = (f - rec.first_frame() + 1) as u64;
        snap.stamp_ns = snap.seq * 100_000_000;
        for (ti, p) in rec.at_frame(f) {
            assert!(snap.push(rec.tracks[ti].agent_state(p)));
        }
        engine.tick(&snap, &mut frame).expect("a valid snapshot");
        for a in frame.agents() {
            let Some(truth) = offline.get(&(a.track_id, f)) else {
                continue;
            };
            assert!(
                a.status & status::MODEL != 0,
                "track {} frame {f}: not served by the model (status {:#x})",
                a.track_id,
                a.status
            );
            let served = &a.modes()[0].points;
            for k in 0..T_F {
                let d = ((f64::from(served[k][0]) - truth[k].x).powi(2)
                    + (f64::from(served[k][1]) - truth[k].y).powi(2))
                .sqrt();
                worst = worst.max(d);
            }
            compared += 1;
        }
    }
    assert_eq!(
        compared,
        offline.len(),
        "every offline sample served online"
    );
    // Served positions are f32 map coordinates: tens of micrometres of rounding at most.
    assert!(
        worst < 5e-4,
        "served and offline trajectories differ by {worst} m"
    );
    eprintln!("{compared} windows compared, worst difference {worst:.2e} m");
}
