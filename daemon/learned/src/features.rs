//! The one feature function of training and serving: what the SGN and the EDN see, computed
//! from the past only (the T_H observations up to time t and the vehicle's reference path), and
//! the labels, computed from the future (offline only).
//!
//! The offline dataset builder (`hatn-model`'s dataset), `hatn eval --model` and hatnd's
//! learned predictor all call [`model_inputs`] (which calls [`sgn_input`] and [`edn_input`]);
//! nothing here reads an observation after t.
//!
//! SGN input per node and step: the semantic graph's 9 features (`scene::graph`), scaled to
//! order one ([`SGN_SCALE`], clamped to ±[`CLAMP`]), plus a 10th channel that is 1 where the step
//! was observed (the GRU must tell a missing step from a zero).
//!
//! Insertion candidates (the rule of issue 10): a node is a candidate when it exists and its
//! rear boundary is a vehicle (the ego for node 0). The DIA behind the last vehicle of a lane
//! (rear boundary: the path's start) is kept as context for the attention but masked out of the
//! insertion softmax: arriving after every vehicle of that lane is labelled node 0 (the ego
//! yields and keeps its own slot), so that DIA can never be the answer.
//!
//! EDN input per past step k (Frenet along the ego's path): increment of s and of d since the
//! step before (the first step repeats the second's), s and d aligned to the current position
//! (`s_k - s_t`, `d_k - d_t`), the current lateral offset `d_t`, the speed along the path and the
//! heading relative to it. Velocities come from positions (the recordings' vx, vy lean on the
//! next frame).
//! EDN targets: the T_F future increments of s and d (metres), on the oracle route.

use hatn_types::{T_F, T_H};

use crate::data::TrackPoint;
use crate::frenet::{Frenet, Polyline, wrap_angle};
use crate::scene::motion::velocity_in;
use crate::scene::{
    Boundary, EgoScene, MAX_NODES, NODE_FEATURES, REAR_SPEED, Routing, SemanticGraph,
};

/// Channels per node and step seen by the SGN.
pub const SGN_IN: usize = NODE_FEATURES + 1;
/// Divisors of the graph features: distances and length (m), speeds (m/s), headings (rad),
/// flags.
pub const SGN_SCALE: [f32; NODE_FEATURES] = [20.0, 20.0, 20.0, 10.0, 10.0, 1.0, 1.0, 1.0, 1.0];
/// Scaled features are clamped to this (a static boundary 150 m away says no more than 100 m).
pub const CLAMP: f32 = 5.0;
/// Channels per past step seen by the EDN.
pub const EDN_IN: usize = 7;
/// Divisor of the goal (3 s travelled distance, m) where the networks see it.
pub const GOAL_SCALE: f32 = 20.0;

/// One graph as the SGN sees it (row-major, `MAX_NODES` nodes, padded).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SgnInput {
    /// `[MAX_NODES, T_H, SGN_IN]`
    pub abs: Vec<f32>,
    pub rel: Vec<f32>,
    /// `[MAX_NODES]`: 1 for a real node.
    pub node: Vec<f32>,
    /// `[MAX_NODES]`: 1 for an insertion candidate (see the module docs).
    pub candidate: Vec<f32>,
}

/// Whether node `n` of `g` may be inserted into (see the module docs).
pub fn is_candidate(g: &SemanticGraph, n: usize) -> bool {
    g.nodes
        .get(n)
        .is_some_and(|node| !matches!(node.rear, Boundary::Static(..)))
}

/// The SGN input of one semantic graph (features of the past only).
pub fn sgn_input(g: &SemanticGraph) -> SgnInput {
    let mut out = SgnInput::default();
    sgn_input_into(g, &mut out);
    out
}

/// [`sgn_input`] into `out`, its vectors reused (allocates nothing once they are sized).
pub fn sgn_input_into(g: &SemanticGraph, out: &mut SgnInput) {
    let per_node = T_H * SGN_IN;
    for (v, len) in [
        (&mut out.abs, MAX_NODES * per_node),
        (&mut out.rel, MAX_NODES * per_node),
        (&mut out.node, MAX_NODES),
        (&mut out.candidate, MAX_NODES),
    ] {
        v.clear();
        v.resize(len, 0.0);
    }
    for n in 0..g.nodes.len().min(MAX_NODES) {
        out.node[n] = 1.0;
        out.candidate[n] = f32::from(u8::from(is_candidate(g, n)));
        for k in 0..T_H {
            if !g.step_mask[n][k] {
                continue;
            }
            let at = n * per_node + k * SGN_IN;
            for (j, scale) in SGN_SCALE.iter().enumerate() {
                out.abs[at + j] = (g.abs[n][k][j] / scale).clamp(-CLAMP, CLAMP);
                out.rel[at + j] = (g.rel[n][k][j] / scale).clamp(-CLAMP, CLAMP);
            }
            out.abs[at + NODE_FEATURES] = 1.0;
            out.rel[at + NODE_FEATURES] = 1.0;
        }
    }
}

impl SgnInput {
    /// Node `n`'s rear-boundary speed along its path now (m/s), as the SGN sees it (scaled and
    /// clamped, then scaled back); 0 where that step is unobserved or the node is padding.
    pub fn rear_speed_now(&self, n: usize) -> f32 {
        let at = (n * T_H + T_H - 1) * SGN_IN + REAR_SPEED;
        self.abs.get(at).copied().unwrap_or(0.0) * SGN_SCALE[REAR_SPEED]
    }
}

/// One EDN input, `[T_H, EDN_IN]` row-major.
pub type EdnInput = [f32; T_H * EDN_IN];

/// The EDN input `[T_H, EDN_IN]` from the last T_H observations (oldest first) and their
/// Frenet coordinates on the ego's path; `None` unless exactly T_H of each are given.
pub fn edn_input(line: &Polyline, past: &[TrackPoint], frenet: &[Frenet]) -> Option<Vec<f32>> {
    let mut out = [0.0; T_H * EDN_IN];
    edn_input_into(line, past, frenet, &mut out).then(|| out.to_vec())
}

/// [`edn_input`] into a fixed array (allocates nothing); `false` (and `out` untouched) unless
/// exactly T_H of each are given.
pub fn edn_input_into(
    line: &Polyline,
    past: &[TrackPoint],
    frenet: &[Frenet],
    out: &mut EdnInput,
) -> bool {
    if past.len() != T_H || frenet.len() != T_H {
        return false;
    }
    let now = frenet[T_H - 1];
    for k in 0..T_H {
        let f = frenet[k];
        // The first step has no predecessor in the window: repeat the next increment.
        let (a, b) = if k == 0 { (0, 1) } else { (k - 1, k) };
        let ds = frenet[b].s - frenet[a].s;
        let dd = frenet[b].d - frenet[a].d;
        let tangent = line.tangent_at(f.s);
        let speed = velocity_in(past, k).dot(tangent);
        let heading = wrap_angle(past[k].yaw - line.heading_at(f.s));
        out[k * EDN_IN..(k + 1) * EDN_IN].copy_from_slice(&[
            ds as f32,
            dd as f32,
            ((f.s - now.s) / 10.0) as f32,
            (f.d - now.d) as f32,
            now.d as f32,
            (speed / 10.0) as f32,
            heading as f32,
        ]);
    }
    true
}

/// Both networks' inputs for one ego scene and its graph, from the past only: the one call of
/// training, evaluation and serving. `None` without T_H observations up to t.
pub fn model_inputs(
    routing: &Routing,
    scene: &EgoScene,
    graph: &SemanticGraph,
) -> Option<(SgnInput, Vec<f32>)> {
    let mut sgn = SgnInput::default();
    let mut edn = [0.0; T_H * EDN_IN];
    model_inputs_into(routing, scene, graph, &mut sgn, &mut edn).then(|| (sgn, edn.to_vec()))
}

/// [`model_inputs`] into reused buffers (allocates nothing once `sgn` is sized); `false`
/// without T_H observations up to t.
pub fn model_inputs_into(
    routing: &Routing,
    scene: &EgoScene,
    graph: &SemanticGraph,
    sgn: &mut SgnInput,
    edn: &mut EdnInput,
) -> bool {
    let track = &routing.rec.tracks[scene.window.track];
    let now = scene.window.current;
    let Some(first) = (now + 1).checked_sub(T_H) else {
        return false;
    };
    let line = &routing.map.path(scene.route.path).line;
    let (Some(past), Some(frenet)) = (
        track.points.get(first..=now),
        scene.route.frenet.get(first..=now),
    ) else {
        return false;
    };
    if !edn_input_into(line, past, frenet, edn) {
        return false;
    }
    sgn_input_into(graph, sgn);
    true
}

/// The EDN targets `[T_F, 2]` (increments of s and d, m) from the Frenet coordinates of the
/// current and the T_F following observations on the oracle route.
pub fn edn_targets(frenet: &[Frenet]) -> Option<Vec<f32>> {
    if frenet.len() != T_F + 1 {
        return None;
    }
    Some(
        frenet
            .windows(2)
            .flat_map(|w| [(w[1].s - w[0].s) as f32, (w[1].d - w[0].d) as f32])
            .collect(),
    )
}

/// Positions (x, y) of predicted increments `[T_F, 2]` along `line` from the current Frenet
/// position.
pub fn decode(line: &Polyline, now: Frenet, increments: &[f32]) -> [glam::DVec2; T_F] {
    let mut f = now;
    std::array::from_fn(|k| {
        f.s += f64::from(increments.get(2 * k).copied().unwrap_or(0.0));
        f.d += f64::from(increments.get(2 * k + 1).copied().unwrap_or(0.0));
        line.to_cartesian(f)
    })
}
