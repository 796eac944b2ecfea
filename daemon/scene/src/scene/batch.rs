//! Semantic graphs batched into fixed-size padded tensors, what the models eat.
//!
//! Plain row-major `Vec`s with their shapes, so any framework can wrap them without copying
//! semantics: features `[batch, MAX_NODES, T_H, NODE_FEATURES]`, node mask `[batch, MAX_NODES]`,
//! step mask `[batch, MAX_NODES, T_H]`, labels `[batch]` (-1: unknown), goals and goal mask
//! `[batch, MAX_NODES]`. Masks are 1.0 for real entries and 0.0 for padding.

use hatn_types::T_H;

use super::graph::SemanticGraph;
use super::{MAX_NODES, NODE_FEATURES};

#[derive(Debug, Clone, PartialEq, Default)]
pub struct GraphBatch {
    pub batch: usize,
    pub abs: Vec<f32>,
    pub rel: Vec<f32>,
    pub node_mask: Vec<f32>,
    pub step_mask: Vec<f32>,
    pub label: Vec<i64>,
    pub goal: Vec<f32>,
    pub goal_mask: Vec<f32>,
}

impl GraphBatch {
    /// Shape of [`Self::abs`] and [`Self::rel`].
    pub fn feature_shape(&self) -> [usize; 4] {
        [self.batch, MAX_NODES, T_H, NODE_FEATURES]
    }

    pub fn from_graphs(graphs: &[SemanticGraph]) -> Self {
        let b = graphs.len();
        let per_graph = MAX_NODES * T_H * NODE_FEATURES;
        let mut out = Self {
            batch: b,
            abs: vec![0.0; b * per_graph],
            rel: vec![0.0; b * per_graph],
            node_mask: vec![0.0; b * MAX_NODES],
            step_mask: vec![0.0; b * MAX_NODES * T_H],
            label: vec![-1; b],
            goal: vec![0.0; b * MAX_NODES],
            goal_mask: vec![0.0; b * MAX_NODES],
        };
        for (gi, g) in graphs.iter().enumerate() {
            out.label[gi] = g.label.map_or(-1, |l| l.node as i64);
            for n in 0..g.nodes.len().min(MAX_NODES) {
                let node = gi * MAX_NODES + n;
                out.node_mask[node] = 1.0;
                if let Some(goal) = g.goal[n] {
                    out.goal[node] = goal as f32;
                    out.goal_mask[node] = 1.0;
                }
                for k in 0..T_H {
                    if !g.step_mask[n][k] {
                        continue;
                    }
                    out.step_mask[node * T_H + k] = 1.0;
                    let at = (node * T_H + k) * NODE_FEATURES;
                    out.abs[at..at + NODE_FEATURES].copy_from_slice(&g.abs[n][k]);
                    out.rel[at..at + NODE_FEATURES].copy_from_slice(&g.rel[n][k]);
                }
            }
        }
        out
    }
}
