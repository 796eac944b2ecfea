//! The trained model as the `hatn` column of `hatn eval` ([`LearnedPredictor`]): samples are
//! turned into inputs by the same [`Sample::of`] the training set uses, then predicted in
//! batches.

use hatn_core::eval::{LearnedOutput, LearnedPredictor};
use hatn_core::frenet::Frenet;
use hatn_core::map::{Map, PathId};
use hatn_core::scene::{EgoScene, Routing, SemanticGraph};

use crate::dataset::{Dataset, Sample};
use crate::features::decode;
use crate::model::Hatn;

pub struct EvalPredictor<'a> {
    model: &'a Hatn,
    map: &'a Map,
    queue: Dataset,
    at: Vec<(PathId, Frenet)>,
    batch: usize,
}

impl<'a> EvalPredictor<'a> {
    pub fn new(model: &'a Hatn, map: &'a Map) -> Self {
        Self {
            model,
            map,
            queue: Dataset::default(),
            at: Vec::new(),
            batch: 256,
        }
    }
}

impl LearnedPredictor for EvalPredictor<'_> {
    fn push(&mut self, routing: &Routing, scene: &EgoScene, graph: &SemanticGraph) -> bool {
        let Some(sample) = Sample::of(routing, scene, graph) else {
            return false;
        };
        self.queue.push_inputs(&sample);
        self.at
            .push((scene.route.path, scene.route.frenet[scene.window.current]));
        true
    }

    fn flush(&mut self) -> anyhow::Result<Vec<LearnedOutput>> {
        let idx: Vec<usize> = (0..self.queue.n).collect();
        let preds = self.model.predict(&self.queue, &idx, self.batch)?;
        let out = preds
            .iter()
            .zip(&self.at)
            .map(|(p, &(path, now))| LearnedOutput {
                trajectory: decode(&self.map.path(path).line, now, &p.increments),
                insertion: p.insertion_argmax(),
                goal_m: f64::from(p.goal_m),
            })
            .collect();
        self.queue.clear();
        self.at.clear();
        Ok(out)
    }
}
