//! The served model as the `hatn` column of `hatn eval --model`: each sample's inputs come from
//! [`super::features::model_inputs`], its prediction from [`LearnedModel::predict`], the same
//! calls hatnd makes.

use crate::eval::{LearnedOutput, LearnedPredictor};
use crate::scene::{EgoScene, Routing, SemanticGraph};

use super::features::model_inputs;
use super::model::LearnedModel;
use super::modes::{ModeInputs, ModeSet, learned_modes};
use super::net::Scratch;
use crate::engine::path_follow::plan;
use crate::scene::motion::velocity;
use crate::scene::routes::{RouteInference, observations};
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
        let Some((sgn, edn)) = model_inputs(routing, scene, graph) else {
            return false;
        };
        let track = &routing.rec.tracks[scene.window.track];
        let now = scene.window.current;
        // The route candidates hatnd would see: inferred from this window's past.
        let speed = velocity(track, now).length();
        let routes = plan(
            routing.map,
            &observations(track, now),
            speed,
            &mut self.routes,
        );
        let inputs = ModeInputs {
            map: routing.map,
            path: scene.route.path,
            now: scene.route.frenet[now],
            edn: &edn,
            past: &track.points[now + 1 - T_H..=now],
            routes: routes.modes(),
        };
        learned_modes(
            self.model,
            &sgn,
            &inputs,
            &mut self.scratch,
            &mut self.modes,
        );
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
