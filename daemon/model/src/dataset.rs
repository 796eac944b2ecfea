//! Offline samples for training and evaluation: every window of the recordings (oracle routes,
//! as the paper), its SGN and EDN inputs from [`crate::features`] and its labels from the
//! future, stored as flat row-major arrays so batches are slices.

use hatn_types::{T_F, T_H};

use hatn_core::data::{Recording, windows};
use hatn_core::eval::assign_recording;
use hatn_core::map::Map;
use hatn_core::scene::{EgoScene, MAX_NODES, Routing, SceneConfig, SemanticGraph, build_scene};

use hatn_core::learned::features::{EDN_IN, SGN_IN, SgnInput, edn_targets, model_inputs};

/// One sample's inputs (past only) and labels (future).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub sgn: SgnInput,
    /// `[T_H, EDN_IN]`
    pub edn: Vec<f32>,
    /// Insertion label (node), `None` when unknown.
    pub label: Option<usize>,
    /// `[MAX_NODES]` per-node goal (3 s travelled distance, m) and whether it is known.
    pub goal: Vec<f32>,
    pub goal_mask: Vec<f32>,
    /// `[T_F, 2]` future increments of s and d (m); empty when the future is unknown.
    pub target: Vec<f32>,
}

impl Sample {
    /// The inputs of one ego scene and its graph. Labels are read from the graph (future) and
    /// from `scene.route` (the oracle route when the routing is oracle).
    pub fn of(routing: &Routing, scene: &EgoScene, graph: &SemanticGraph) -> Option<Self> {
        let now = scene.window.current;
        let (sgn, edn) = model_inputs(routing, scene, graph)?;
        let mut goal = vec![0.0; MAX_NODES];
        let mut goal_mask = vec![0.0; MAX_NODES];
        for (n, g) in graph.goal.iter().enumerate().take(MAX_NODES) {
            if let Some(g) = g {
                goal[n] = *g as f32;
                goal_mask[n] = 1.0;
            }
        }
        // A label on a node that can never be a candidate would mean the graph's labelling rule
        // changed under us: drop it rather than train an impossible class.
        let label = graph
            .label
            .map(|l| l.node)
            .filter(|&n| sgn.candidate.get(n).is_some_and(|&c| c > 0.0));
        let target = scene
            .route
            .frenet
            .get(now..=now + T_F)
            .and_then(edn_targets)
            .unwrap_or_default();
        Some(Self {
            sgn,
            edn,
            label,
            goal,
            goal_mask,
            target,
        })
    }

    /// The ego's own true goal (node 0: its 3 s travelled distance).
    pub fn ego_goal(&self) -> Option<f32> {
        (self.goal_mask[0] > 0.0).then_some(self.goal[0])
    }
}

/// Samples as flat arrays (`n` rows).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Dataset {
    pub n: usize,
    pub abs: Vec<f32>,
    pub rel: Vec<f32>,
    pub node: Vec<f32>,
    pub candidate: Vec<f32>,
    /// -1 where unknown.
    pub label: Vec<i64>,
    pub goal: Vec<f32>,
    pub goal_mask: Vec<f32>,
    pub edn: Vec<f32>,
    pub target: Vec<f32>,
    /// The ego's true goal (m), NaN where unknown.
    pub ego_goal: Vec<f32>,
}

/// What was skipped while building a dataset.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BuildStats {
    pub windows: usize,
    pub unassigned: usize,
    pub no_future: usize,
    pub labels_dropped: usize,
}

impl Dataset {
    pub const NODE_ROW: usize = MAX_NODES * T_H * SGN_IN;
    pub const EDN_ROW: usize = T_H * EDN_IN;
    pub const TARGET_ROW: usize = T_F * 2;

    /// Adds a sample with a full future; others are refused (`false`).
    pub fn push(&mut self, s: &Sample) -> bool {
        let Some(ego_goal) = s.ego_goal() else {
            return false;
        };
        if s.target.len() != Self::TARGET_ROW {
            return false;
        }
        self.push_row(s, ego_goal);
        true
    }

    /// Adds a sample for prediction only: unknown labels are stored as zeros / NaN.
    pub fn push_inputs(&mut self, s: &Sample) {
        let goal = s.ego_goal().unwrap_or(f32::NAN);
        if s.target.len() == Self::TARGET_ROW {
            self.push_row(s, goal);
        } else {
            let mut padded = s.clone();
            padded.target = vec![0.0; Self::TARGET_ROW];
            self.push_row(&padded, goal);
        }
    }

    pub fn clear(&mut self) {
        *self = Self::default();
    }

    fn push_row(&mut self, s: &Sample, ego_goal: f32) {
        self.n += 1;
        self.abs.extend_from_slice(&s.sgn.abs);
        self.rel.extend_from_slice(&s.sgn.rel);
        self.node.extend_from_slice(&s.sgn.node);
        self.candidate.extend_from_slice(&s.sgn.candidate);
        self.label.push(s.label.map_or(-1, |l| l as i64));
        self.goal.extend_from_slice(&s.goal);
        self.goal_mask.extend_from_slice(&s.goal_mask);
        self.edn.extend_from_slice(&s.edn);
        self.target.extend_from_slice(&s.target);
        self.ego_goal.push(ego_goal);
    }

    /// Every window (stride `stride`) of the recordings with an assigned path and a full
    /// future, on oracle routes.
    pub fn build(
        map: &Map,
        recordings: &[Recording],
        stride: usize,
        scene_cfg: &SceneConfig,
        mut progress: impl FnMut(usize),
    ) -> (Self, BuildStats) {
        let mut out = Self::default();
        let mut stats = BuildStats::default();
        for rec in recordings {
            let assigned = assign_recording(map, rec);
            let mut routing = Routing::oracle(map, rec, assigned.clone());
            let ws = windows(rec, stride);
            for w in &ws {
                stats.windows += 1;
                if assigned.get(w.track).is_none_or(|a| a.is_none()) {
                    stats.unassigned += 1;
                    continue;
                }
                let Some(scene) = build_scene(&mut routing, *w, scene_cfg) else {
                    stats.unassigned += 1;
                    continue;
                };
                let graph = SemanticGraph::from_scene(&scene, &routing);
                let Some(sample) = Sample::of(&routing, &scene, &graph) else {
                    stats.no_future += 1;
                    continue;
                };
                if graph.label.is_some() && sample.label.is_none() {
                    stats.labels_dropped += 1;
                }
                if !out.push(&sample) {
                    stats.no_future += 1;
                }
            }
            progress(ws.len());
        }
        (out, stats)
    }
}
