//! The semantic graph of one ego at time t: its DIAs over the last T_H steps, their absolute and
//! relative features, and the insertion and goal labels.
//!
//! Nodes: node 0 is the reference DIA, the ego's front DIA (front boundary: the leader's rear
//! bumper, else the next stop line ahead, else the end of the ego's path; rear boundary: the
//! ego's front bumper). Then, for each active conflict (the decisive one first, see
//! [`EgoScene::decisive`], the others in order along the ego's path), the DIAs of that lane as
//! the next nodes, in order: from the other path's end to the first vehicle's front bumper,
//! from each vehicle's rear bumper to the next one's front bumper, and from the last vehicle's
//! rear bumper to the other path's start. A DIA is named by its node index everywhere (labels,
//! tensors, pictures): `A0` is the reference DIA, `An` node n. The boundary identities are
//! fixed at time t; their past states give the T_H steps (a step is masked where a boundary
//! vehicle was not observed).
//!
//! Features per node and step (Frenet, metres, m/s, radians): `d_f, d_r` the distances of the
//! front and rear boundary to the node's conflict point along their path (positive before it),
//! `l = d_r - d_f`, the boundary speeds along their path, their headings relative to the path,
//! and two flags for static boundaries. Node 0 is measured to the decisive conflict (the ego
//! path's end when there is none). Relative features: a node's continuous features minus those
//! of the reference DIA measured to the same conflict point; the flags are copied.
//!
//! Insertion label (future): the order of arrival of centres at the decisive conflict point,
//! from the rest of the recording (tracks usually continue past T_F); where a track ends first,
//! its arrival is extrapolated at its mean speed along its path over its last second (at least
//! 0.5 m/s) and the label is flagged as extrapolated. With m vehicles of that lane arriving
//! before the ego, the label is the lane's gap behind the m-th of them (for m = 0 its first
//! node, ahead of every vehicle); arriving after all of them means the ego keeps its own slot
//! and yields, which is the reference DIA `A0`, as in the paper's case study. So the lane's
//! last gap, behind its last vehicle, is never a label.
//! Goal label of a node: the 3 s travelled distance along its path of its rear-boundary vehicle
//! (for node 0 the ego's own); none for static rear boundaries or tracks ending sooner.

use hatn_types::T_H;

use super::interaction::{ActiveConflict, EgoScene, along_path};
use super::motion::velocity;
use super::routes::Routing;
use super::{CONTINUOUS_FEATURES, GOAL_STEPS, MAX_NODES, NODE_FEATURES};
use crate::data::Track;
use crate::frenet::Frenet;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StaticKind {
    StopLine,
    PathStart,
    PathEnd,
}

/// One boundary of a DIA.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Boundary {
    /// The ego (rear boundary of node 0).
    Ego,
    /// The ego's leader (front boundary of node 0).
    Leader,
    /// Vehicle `i` of the node's conflict ([`ActiveConflict::vehicles`]).
    Vehicle(usize),
    /// A fixed place at arc length `s` of the node's path.
    Static(StaticKind, f64),
}

/// One Dynamic Insertion Area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiaNode {
    /// Index into [`EgoScene::conflicts`]; `None` for the reference DIA.
    pub conflict: Option<usize>,
    pub front: Boundary,
    pub rear: Boundary,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InsertionLabel {
    /// The node the ego inserts into.
    pub node: usize,
    /// Whether an arrival had to be extrapolated past the end of a track.
    pub extrapolated: bool,
}

pub type StepFeatures = [[f32; NODE_FEATURES]; T_H];

/// An ego's semantic graph with features and labels (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct SemanticGraph {
    pub nodes: Vec<DiaNode>,
    /// Per node, per step (oldest first).
    pub abs: Vec<StepFeatures>,
    pub rel: Vec<StepFeatures>,
    pub step_mask: Vec<[bool; T_H]>,
    /// Per node: the 3 s travelled distance of its rear-boundary vehicle, when known.
    pub goal: Vec<Option<f64>>,
    /// `None` when the label node was cut by [`MAX_NODES`].
    pub label: Option<InsertionLabel>,
    /// Nodes dropped to fit [`MAX_NODES`].
    pub dropped_nodes: usize,
}

/// State of one boundary at one step, measured to a conflict point.
#[derive(Debug, Clone, Copy)]
struct BoundaryState {
    dist: f64,
    speed: f64,
    heading: f64,
    is_static: bool,
}

impl SemanticGraph {
    /// Builds the graph of `scene` (labels from the rest of the recording).
    pub fn from_scene(scene: &EgoScene, routing: &Routing) -> Self {
        let mut g = Self::default();
        g.fill_from_scene(scene, routing);
        g
    }

    /// Empty vectors with room for a full graph, so [`SemanticGraph::fill_from_scene`] never
    /// grows them for typical scenes.
    pub fn with_capacity() -> Self {
        // Nodes beyond MAX_NODES are listed before the cut: room for twice as many.
        Self {
            nodes: Vec::with_capacity(2 * MAX_NODES),
            abs: Vec::with_capacity(MAX_NODES),
            rel: Vec::with_capacity(MAX_NODES),
            step_mask: Vec::with_capacity(MAX_NODES),
            goal: Vec::with_capacity(MAX_NODES),
            label: None,
            dropped_nodes: 0,
        }
    }

    /// [`SemanticGraph::from_scene`] into `self`, its vectors reused (the one implementation;
    /// the daemon keeps one graph per track slot).
    pub fn fill_from_scene(&mut self, scene: &EgoScene, routing: &Routing) {
        let ego_path = routing.map.path(scene.route.path);
        let s_now = scene.s_now();
        let decisive = scene.decisive();

        // Reference DIA's front boundary: the nearest of leader, full stop, path end. A yield
        // line is no boundary: whether the ego halts there is what the conflicts' DIAs say.
        let ego_front = s_now + scene.length / 2.0;
        let mut front = Boundary::Static(StaticKind::PathEnd, ego_path.length());
        let mut front_s = ego_path.length();
        if let Some(stop) = ego_path.next_full_stop(ego_front - 1.0)
            && stop < front_s
        {
            front = Boundary::Static(StaticKind::StopLine, stop);
            front_s = stop;
        }
        if let Some(l) = &scene.leader
            && l.s_now() - l.length / 2.0 < front_s
        {
            front = Boundary::Leader;
        }
        let nodes = &mut self.nodes;
        nodes.clear();
        nodes.push(DiaNode {
            conflict: None,
            front,
            rear: Boundary::Ego,
        });

        // The decisive conflict first, then the others in order along the ego's path.
        let order = decisive
            .into_iter()
            .chain((0..scene.conflicts.len()).filter(|&c| Some(c) != decisive));
        for c in order {
            let conflict = &scene.conflicts[c];
            let (rep, _) = conflict.representative();
            let rep_len = routing.map.path(rep).length();
            let k = conflict.vehicles.len();
            for i in 0..=k {
                let front = if i == 0 {
                    Boundary::Static(StaticKind::PathEnd, rep_len)
                } else {
                    Boundary::Vehicle(i - 1)
                };
                let rear = if i == k {
                    Boundary::Static(StaticKind::PathStart, 0.0)
                } else {
                    Boundary::Vehicle(i)
                };
                nodes.push(DiaNode {
                    conflict: Some(c),
                    front,
                    rear,
                });
            }
        }

        let label = decisive.map(|dc| {
            let conflict = &scene.conflicts[dc];
            let ego_track = &routing.rec.tracks[scene.window.track];
            let (ego_arrival, mut extrapolated) =
                arrival(ego_track, &scene.route.frenet, conflict.s_ego);
            let mut before = 0;
            for v in &conflict.vehicles {
                let (a, e) = arrival(&routing.rec.tracks[v.track], &v.route.frenet, v.sigma);
                extrapolated |= e;
                if a < ego_arrival {
                    before += 1;
                }
            }
            let node = if before == conflict.vehicles.len() {
                0
            } else {
                1 + before
            };
            InsertionLabel { node, extrapolated }
        });
        let label = label.or(Some(InsertionLabel {
            node: 0,
            extrapolated: false,
        }));

        self.dropped_nodes = nodes.len().saturating_sub(MAX_NODES);
        nodes.truncate(MAX_NODES);
        self.label = label.filter(|l| l.node < nodes.len());

        self.abs.clear();
        self.rel.clear();
        self.step_mask.clear();
        self.goal.clear();
        let ctx = Ctx { scene, routing };
        let reference_s = decisive.map_or(ego_path.length(), |c| scene.conflicts[c].s_ego);
        for n in 0..self.nodes.len() {
            let node = self.nodes[n];
            let mut abs = [[0f32; NODE_FEATURES]; T_H];
            let mut rel = [[0f32; NODE_FEATURES]; T_H];
            let mut mask = [false; T_H];
            for k in 0..T_H {
                let (own, reference) = match node.conflict {
                    None => {
                        let f = ctx.reference_features(node, reference_s, k);
                        (f, f)
                    }
                    Some(c) => (
                        ctx.conflict_features(node, &scene.conflicts[c], k),
                        ctx.reference_features(self.nodes[0], scene.conflicts[c].s_ego, k),
                    ),
                };
                if let (Some(own), Some(reference)) = (own, reference) {
                    mask[k] = true;
                    abs[k] = own;
                    for j in 0..NODE_FEATURES {
                        rel[k][j] = if j < CONTINUOUS_FEATURES {
                            own[j] - reference[j]
                        } else {
                            own[j]
                        };
                    }
                }
            }
            self.abs.push(abs);
            self.rel.push(rel);
            self.step_mask.push(mask);
            self.goal.push(ctx.goal(node));
        }
    }

    /// Whether the graph has a DIA beyond the ego's own.
    pub fn has_interaction(&self) -> bool {
        self.nodes.len() > 1
    }

    /// One-hot weights of the label (for drawing without a model).
    pub fn label_weights(&self) -> Vec<f64> {
        (0..self.nodes.len())
            .map(|n| f64::from(u8::from(self.label.is_some_and(|l| l.node == n))))
            .collect()
    }
}

struct Ctx<'s, 'r, 'a> {
    scene: &'s EgoScene,
    routing: &'r Routing<'a>,
}

impl Ctx<'_, '_, '_> {
    fn frame_at(&self, k: usize) -> i64 {
        self.scene.frame - (T_H - 1 - k) as i64
    }

    /// Features of a node on the ego's path (the reference DIA) measured to `s_conflict`.
    fn reference_features(&self, node: DiaNode, s_conflict: f64, k: usize) -> Option<[f32; 9]> {
        let front = self.ego_path_boundary(node.front, s_conflict, k, true)?;
        let rear = self.ego_path_boundary(node.rear, s_conflict, k, false)?;
        Some(pack(front, rear))
    }

    fn ego_path_boundary(
        &self,
        b: Boundary,
        s_conflict: f64,
        k: usize,
        is_front: bool,
    ) -> Option<BoundaryState> {
        let scene = self.scene;
        match b {
            Boundary::Ego => {
                let track = &self.routing.rec.tracks[scene.window.track];
                let idx = (scene.window.current + k + 1).checked_sub(T_H)?;
                let p = track.points.get(idx)?;
                let f = scene.route.frenet[idx];
                let (speed, heading) = along_path(
                    self.routing.map,
                    scene.route.path,
                    f,
                    velocity(track, idx),
                    p.yaw,
                );
                let bumper = if is_front { -1.0 } else { 1.0 } * scene.length / 2.0;
                Some(BoundaryState {
                    dist: s_conflict - (f.s + bumper),
                    speed,
                    heading,
                    is_static: false,
                })
            }
            Boundary::Leader => {
                let l = scene.leader.as_ref()?;
                let s = l.s_hist[k]?;
                let bumper = if is_front { -1.0 } else { 1.0 } * l.length / 2.0;
                Some(BoundaryState {
                    dist: s_conflict - (s + bumper),
                    speed: l.speed_hist[k],
                    heading: l.heading_hist[k],
                    is_static: false,
                })
            }
            Boundary::Static(_, s) => Some(static_state(s_conflict - s)),
            Boundary::Vehicle(_) => None,
        }
    }

    fn conflict_features(&self, node: DiaNode, c: &ActiveConflict, k: usize) -> Option<[f32; 9]> {
        let front = self.conflict_boundary(node.front, c, k, true)?;
        let rear = self.conflict_boundary(node.rear, c, k, false)?;
        Some(pack(front, rear))
    }

    fn conflict_boundary(
        &self,
        b: Boundary,
        c: &ActiveConflict,
        k: usize,
        is_front: bool,
    ) -> Option<BoundaryState> {
        match b {
            Boundary::Vehicle(i) => {
                let v = c.vehicles.get(i)?;
                let track = &self.routing.rec.tracks[v.track];
                let idx = usize::try_from(self.frame_at(k) - track.first_frame()).ok()?;
                let p = track.points.get(idx)?;
                let f = v.route.frenet[idx];
                let (speed, heading) = along_path(
                    self.routing.map,
                    v.route.path,
                    f,
                    velocity(track, idx),
                    p.yaw,
                );
                // The front boundary of a DIA is the rear bumper of its vehicle.
                let bumper = if is_front { -1.0 } else { 1.0 } * v.length / 2.0;
                Some(BoundaryState {
                    dist: v.sigma - (f.s + bumper),
                    speed,
                    heading,
                    is_static: false,
                })
            }
            Boundary::Static(_, s) => Some(static_state(c.representative().1 - s)),
            Boundary::Ego | Boundary::Leader => None,
        }
    }

    fn goal(&self, node: DiaNode) -> Option<f64> {
        let scene = self.scene;
        match (node.conflict, node.rear) {
            (None, Boundary::Ego) => {
                let f = &scene.route.frenet;
                let now = scene.window.current;
                Some(f.get(now + GOAL_STEPS)?.s - f[now].s)
            }
            (Some(c), Boundary::Vehicle(i)) => {
                let v = &scene.conflicts[c].vehicles[i];
                let track = &self.routing.rec.tracks[v.track];
                let now = usize::try_from(scene.frame - track.first_frame()).ok()?;
                Some(v.route.frenet.get(now + GOAL_STEPS)?.s - v.route.frenet[now].s)
            }
            _ => None,
        }
    }
}

fn static_state(dist: f64) -> BoundaryState {
    BoundaryState {
        dist,
        speed: 0.0,
        heading: 0.0,
        is_static: true,
    }
}

fn pack(front: BoundaryState, rear: BoundaryState) -> [f32; NODE_FEATURES] {
    [
        front.dist as f32,
        rear.dist as f32,
        (rear.dist - front.dist) as f32,
        front.speed as f32,
        rear.speed as f32,
        front.heading as f32,
        rear.heading as f32,
        f32::from(u8::from(front.is_static)),
        f32::from(u8::from(rear.is_static)),
    ]
}

/// When (fractional frame) a track's centre first reaches arc length `target` on its path, and
/// whether that had to be extrapolated past the track's end.
pub fn arrival(track: &Track, frenet: &[Frenet], target: f64) -> (f64, bool) {
    let first = track.first_frame() as f64;
    if frenet.first().is_none_or(|f| f.s >= target) {
        return (first - 1.0, false);
    }
    for i in 1..frenet.len() {
        let (a, b) = (frenet[i - 1].s, frenet[i].s);
        if b >= target {
            let frac = if b > a { (target - a) / (b - a) } else { 1.0 };
            return (first + (i - 1) as f64 + frac, false);
        }
    }
    let last = frenet.len() - 1;
    let back = last.saturating_sub(T_H);
    let dt = ((last - back) as f64 * hatn_types::DT_S_F64).max(hatn_types::DT_S_F64);
    let rate = ((frenet[last].s - frenet[back].s) / dt).max(0.5);
    let frames = (target - frenet[last].s) / rate / hatn_types::DT_S_F64;
    (first + last as f64 + frames, true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::REAR_SPEED;

    #[test]
    fn the_rear_speed_index_points_at_the_rear_boundarys_speed() {
        let state = |speed| BoundaryState {
            dist: 10.0,
            speed,
            heading: 0.0,
            is_static: false,
        };
        assert_eq!(pack(state(3.0), state(7.0))[REAR_SPEED], 7.0);
    }
}
