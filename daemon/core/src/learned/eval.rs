//! The served model as the `hatn` column of `hatn eval --model`: each sample's modes come from
//! [`scene_modes`], the call hatnd makes; and `hatn eval --adapt`'s replay with online
//! adaptation.

use crate::data::Window;
use crate::eval::{ErrorAccumulator, LearnedOutput, LearnedPredictor, future};
use crate::frenet::Frenet;
use crate::map::PathId;
use crate::scene::{EgoScene, Routing, SceneConfig, SemanticGraph, build_scene};

use super::adapt::{Mekf, MekfConfig};
use super::features::decode;
use super::net::SgnOutput;
use hatn_types::T_F;

use super::features::model_inputs;
use super::model::LearnedModel;
use super::modes::{ModeSet, scene_modes};
use super::net::Scratch;
use crate::scene::routes::RouteInference;
use hatn_types::T_H;

pub struct ModelColumn<'a> {
    model: &'a LearnedModel,
    scratch: Scratch,
    routes: RouteInference,
    modes: ModeSet,
    out: Vec<LearnedOutput>,
}

impl<'a> ModelColumn<'a> {
    pub fn new(model: &'a LearnedModel) -> Self {
        Self {
            model,
            scratch: Scratch::default(),
            routes: RouteInference::default(),
            modes: ModeSet::default(),
            out: Vec::new(),
        }
    }
}

impl LearnedPredictor for ModelColumn<'_> {
    fn push(&mut self, routing: &Routing, scene: &EgoScene, graph: &SemanticGraph) -> bool {
        let (model, routes, scratch) = (self.model, &mut self.routes, &mut self.scratch);
        if !scene_modes(
            model,
            routing,
            scene,
            graph,
            routes,
            scratch,
            &mut self.modes,
        ) {
            return false;
        }
        let modes = self.modes.modes();
        self.out.push(LearnedOutput {
            trajectory: modes[0].trajectory,
            insertion: self.modes.intention.insertion_argmax(),
            goal_m: f64::from(self.modes.intention.goal_mean_m()),
            alternatives: modes[1..].iter().map(|m| m.trajectory).collect(),
        });
        true
    }

    fn flush(&mut self) -> anyhow::Result<Vec<LearnedOutput>> {
        Ok(std::mem::take(&mut self.out))
    }
}

/// Errors of the model with and without online adaptation on the same samples.
#[derive(Debug, Clone, Default)]
pub struct AdaptationScores {
    pub base: ErrorAccumulator,
    pub adapted: ErrorAccumulator,
    pub updates: u64,
    pub resets: u64,
}

/// `hatn eval --adapt`: every vehicle of `rec` predicted at every frame in time order (each
/// vehicle's filter sees only its own past), the first predicted step corrected by its MEKF
/// one step later; the protocol's windows (`stride`, an assigned path, a full future) are
/// scored with the adapted and the trained output layer alike. Vehicles are independent, so
/// running them one after the other is the same as running all of them frame by frame.
pub fn score_adaptation(
    routing: &mut Routing,
    assigned: &[Option<(PathId, Vec<Frenet>)>],
    model: &LearnedModel,
    scene_cfg: &SceneConfig,
    mekf: MekfConfig,
    stride: usize,
    out: &mut AdaptationScores,
) {
    let rec = routing.rec;
    let map = routing.map;
    let stride = stride.max(1) as i64;
    let base_layer = model.edn.output_parameters();
    let mut s = Scratch::default();
    let mut intention = SgnOutput::default();
    let (mut inc, mut inc_base) = ([0.0; 2 * T_F], [0.0; 2 * T_F]);
    for (ti, track) in rec.tracks.iter().enumerate() {
        let n = track.points.len();
        if n < T_H {
            continue;
        }
        let mut filter = Mekf::new(&base_layer, mekf);
        // (path, position then, predicted first step, the decoder's first-step features).
        let mut pending: Option<(PathId, Frenet, [f32; 2], Vec<f32>)> = None;
        for current in T_H - 1..n {
            if let Some((path, then, y1, a1)) = pending.take() {
                let line = &map.path(path).line;
                let f = line.project_near(track.points[current].pos, then.s - 2.0, then.s + 8.0);
                let e = [
                    (f.s - (then.s + f64::from(y1[0]))) as f32,
                    (f.d - (then.d + f64::from(y1[1]))) as f32,
                ];
                filter.update(&a1, e);
            }
            let w = Window { track: ti, current };
            let Some(scene) = build_scene(routing, w, scene_cfg) else {
                continue;
            };
            let graph = SemanticGraph::from_scene(&scene, routing);
            let Some((sgn, edn)) = model_inputs(routing, &scene, &graph) else {
                continue;
            };
            model.sgn.forward(&sgn, &mut s, &mut intention);
            let goal = intention.goal_mean_m();
            model.edn.encode(&edn, &mut s);
            model
                .edn
                .decode_adapted(&edn, goal, Some(&filter.theta), &mut s, &mut inc);
            let now = scene.route.frenet[current];
            pending = Some((
                scene.route.path,
                now,
                [inc[0], inc[1]],
                s.first_features.clone(),
            ));
            let frame = track.points[current].frame;
            let scored =
                frame.rem_euclid(stride) == 0 && assigned.get(ti).is_some_and(|a| a.is_some());
            if let (true, Some(truth)) = (scored, future(track, w)) {
                let line = &map.path(scene.route.path).line;
                model.edn.decode(&edn, goal, &mut s, &mut inc_base);
                out.adapted.add(&decode(line, now, &inc), &truth);
                out.base.add(&decode(line, now, &inc_base), &truth);
            }
        }
        out.updates += filter.updates;
        out.resets += filter.resets;
    }
}
