//! The evaluation protocol (as in the paper's Table 2): every vehicle window with T_H + T_F
//! frames, one every `stride` frames, scored by every method on the same samples; ADE and FDE
//! at 0.3 s and 3 s; error by step; semantic-graph statistics.
//!
//! Sample set: windows whose track has an offline path assignment (unassigned ones are skipped
//! and counted), in both route modes, so oracle and inferred numbers compare. With inferred
//! routes, a sample whose ego gets no route from its past is still scored: the map-based
//! methods fall back to constant velocity there (as the daemon would) and the fallbacks are
//! counted.

pub mod fit;
pub mod metrics;
pub mod report;

use glam::DVec2;
use hatn_types::T_F;

use crate::baselines::{
    FsmRule, IdmParams, RidgeModels, RidgePath, RidgePlain, Trajectory, constant_velocity_observed,
    fsm, idm,
};
use crate::data::{Window, windows};
use crate::frenet::Frenet;
use crate::kinematics::path_follow::{DEFAULT_LATERAL, Motion, plan};
use crate::map::{Map, PathId};
use crate::scene::motion::velocity;
use crate::scene::routes::{RouteInference, RouteTrail, observations, same_route_ahead};
use crate::scene::{EgoScene, RouteMode, Routing, SceneConfig, SemanticGraph, build_scene};

pub mod learned;

pub use fit::{PathRow, assign_recording, fit_ridge, fit_ridge_path};
pub use metrics::{ErrorAccumulator, ErrorSummary};
pub use report::EvalReport;

/// The methods of the table, in column order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Cv,
    Idm,
    FsmD,
    FsmT,
    Ridge,
    RidgePath,
    /// Constant speed along the most probable inferred path (what hatnd serves with a map).
    PathCv,
    Hatn,
    /// The best (lowest ADE at 3 s) of the learned model's served modes.
    HatnMin3,
}

impl Method {
    pub const ALL: [Method; 9] = [
        Method::Cv,
        Method::Idm,
        Method::FsmD,
        Method::FsmT,
        Method::Ridge,
        Method::RidgePath,
        Method::PathCv,
        Method::Hatn,
        Method::HatnMin3,
    ];

    /// Key in the JSON output.
    pub fn key(self) -> &'static str {
        match self {
            Method::Cv => "cv",
            Method::Idm => "idm",
            Method::FsmD => "fsm_d",
            Method::FsmT => "fsm_t",
            Method::Ridge => "ridge",
            Method::RidgePath => "ridge_path",
            Method::PathCv => "path_cv",
            Method::Hatn => "hatn",
            Method::HatnMin3 => "hatn_min3",
        }
    }

    /// Column title in the table.
    pub fn title(self) -> &'static str {
        match self {
            Method::Cv => "CV",
            Method::Idm => "IDM",
            Method::FsmD => "FSM-D",
            Method::FsmT => "FSM-T",
            Method::Ridge => "ridge",
            Method::RidgePath => "ridge_path",
            Method::PathCv => "path_cv",
            Method::Hatn => "HATN",
            Method::HatnMin3 => "HATN min3",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalConfig {
    pub stride: usize,
    pub route: RouteMode,
    pub scene: SceneConfig,
    pub idm: IdmParams,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            stride: 10,
            route: RouteMode::Oracle,
            scene: SceneConfig::default(),
            idm: IdmParams::default(),
        }
    }
}

/// Semantic-graph statistics over the scored samples.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GraphStats {
    /// Samples with at least one DIA beyond the ego's own.
    pub with_interaction: usize,
    /// Graphs by node count (index: nodes; the last bin also counts larger ones).
    pub node_histogram: Vec<usize>,
    /// Labels by node index (0: the ego's own front DIA, i.e. yield / no conflict).
    pub label_histogram: Vec<usize>,
    /// Labels whose arrival order needed extrapolation past a track's end.
    pub labels_extrapolated: usize,
    /// Graphs that lost nodes to `MAX_NODES`, and those that lost their label node with them.
    pub truncated: usize,
    pub labels_dropped: usize,
}

impl GraphStats {
    fn add(&mut self, g: &SemanticGraph) {
        if g.has_interaction() {
            self.with_interaction += 1;
        }
        bump(&mut self.node_histogram, g.nodes.len());
        if let Some(l) = g.label {
            bump(&mut self.label_histogram, l.node);
            if l.extrapolated {
                self.labels_extrapolated += 1;
            }
        } else {
            self.labels_dropped += 1;
        }
        if g.dropped_nodes > 0 {
            self.truncated += 1;
        }
    }
}

/// Mean displacement over the whole horizon.
fn ade(pred: &Trajectory, truth: &Trajectory) -> f64 {
    pred.iter()
        .zip(truth)
        .map(|(a, b)| (*a - *b).length())
        .sum::<f64>()
        / pred.len() as f64
}

fn bump(h: &mut Vec<usize>, i: usize) {
    if h.len() <= i {
        h.resize(i + 1, 0);
    }
    h[i] += 1;
}

/// A learned predictor scored as the `hatn` column, fed one recording's samples in time order
/// (frame by frame), as hatnd sees them.
pub trait LearnedPredictor {
    /// The next samples are of `frame` (called once per frame, frames increasing, before them).
    fn begin_frame(&mut self, frame: i64);
    /// Predicts one sample from its scene and graph, built on the routes the methods see;
    /// `None` when the model cannot take it (it is then scored as hatnd's fallback). `future`:
    /// the positions the vehicle then drove, for what the predictor learns online from the
    /// scene (`learned::fallback`), never for the prediction itself.
    fn predict(
        &mut self,
        routing: &Routing,
        scene: &EgoScene,
        graph: &SemanticGraph,
        future: &Trajectory,
    ) -> Option<LearnedOutput>;
    /// The recording is over: whatever it still owes what is learned online is settled.
    fn end_recording(&mut self);
}

/// What a learned predictor says about one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedOutput {
    pub trajectory: Trajectory,
    /// The most probable insertion node.
    pub insertion: usize,
    /// The ego's predicted 3 s travelled distance (m).
    pub goal_m: f64,
    /// The other served modes (scored with `trajectory` as `hatn_min3`).
    pub alternatives: Vec<Trajectory>,
    /// Every served mode's route and probability, mode 0 first.
    pub routes: Vec<(PathId, f64)>,
    /// The linear fallback's weight this sample was served with (`None`: no fallback).
    pub fallback_weight: Option<f32>,
}

/// Final error over which a prediction misses, metres (the usual 2 m of miss rates).
pub const MISS_M: f64 = 2.0;
/// Floor of the driven route's probability in its negative log-likelihood, so a route no mode
/// follows costs a finite `-ln(1e-3)` = 6.9.
pub const ROUTE_PROBABILITY_FLOOR: f64 = 1e-3;

/// Route inference against the driven route: over samples scored with a route from the past,
/// whether the path mode 0 follows, any of the first three inferred routes, or any served mode
/// runs where the car really drove over its next 3 s ([`same_route_ahead`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RouteStats {
    pub samples: usize,
    pub top1: usize,
    pub top3: usize,
    /// The learned model's served modes (route inference's when no model ran).
    pub in_served_modes: usize,
}

impl RouteStats {
    fn rate(&self, n: usize) -> Option<f64> {
        (self.samples > 0).then(|| n as f64 / self.samples as f64)
    }
    pub fn top1_accuracy(&self) -> Option<f64> {
        self.rate(self.top1)
    }
    pub fn top3_accuracy(&self) -> Option<f64> {
        self.rate(self.top3)
    }
    pub fn in_served_modes_rate(&self) -> Option<f64> {
        self.rate(self.in_served_modes)
    }
}

/// What a planner reads from the learned model's modes, over the samples it served: the best
/// mode's errors, how often mode 0 and the best mode end more than [`MISS_M`] off, and the
/// negative log-likelihood of the driven route under the modes' probabilities.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ModeStats {
    pub samples: usize,
    pub min_ade_sum: f64,
    pub min_fde_sum: f64,
    pub misses_mode0: usize,
    pub misses_best: usize,
    pub route_nll_sum: f64,
}

impl ModeStats {
    fn mean(&self, x: f64) -> Option<f64> {
        (self.samples > 0).then(|| x / self.samples as f64)
    }
    pub fn min_ade(&self) -> Option<f64> {
        self.mean(self.min_ade_sum)
    }
    pub fn min_fde(&self) -> Option<f64> {
        self.mean(self.min_fde_sum)
    }
    pub fn miss_rate_mode0(&self) -> Option<f64> {
        self.mean(self.misses_mode0 as f64)
    }
    pub fn miss_rate_best(&self) -> Option<f64> {
        self.mean(self.misses_best as f64)
    }
    pub fn route_nll(&self) -> Option<f64> {
        self.mean(self.route_nll_sum)
    }
}

/// Intention scores of the learned predictor: insertion accuracy over graphs with a label, also
/// over those with a choice (a candidate beyond node 0), and the ego goal's mean absolute error.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IntentionStats {
    pub labelled: usize,
    pub right: usize,
    pub labelled_with_choice: usize,
    pub right_with_choice: usize,
    pub goals: usize,
    pub goal_abs_err_sum: f64,
    /// Samples the model could not take (scored as path_cv, what hatnd serves then).
    pub fallbacks: usize,
    /// Over scored samples served with a linear fallback: how many, and their weights' sum.
    pub fallback_weighted: usize,
    pub fallback_weight_sum: f64,
}

impl IntentionStats {
    pub fn accuracy(&self) -> Option<f64> {
        (self.labelled > 0).then(|| self.right as f64 / self.labelled as f64)
    }

    pub fn accuracy_with_choice(&self) -> Option<f64> {
        (self.labelled_with_choice > 0)
            .then(|| self.right_with_choice as f64 / self.labelled_with_choice as f64)
    }

    /// The linear fallback's mean served weight.
    pub fn fallback_weight_mean(&self) -> Option<f64> {
        (self.fallback_weighted > 0)
            .then(|| self.fallback_weight_sum / self.fallback_weighted as f64)
    }

    pub fn goal_ade_m(&self) -> Option<f64> {
        (self.goals > 0).then(|| self.goal_abs_err_sum / self.goals as f64)
    }
}

/// Everything accumulated over the recordings of one evaluation.
#[derive(Debug, Clone)]
pub struct EvalAccumulator {
    pub samples: usize,
    pub skipped_unassigned: usize,
    /// Inferred routes only: samples whose ego got no route (map methods used CV) ...
    pub route_fallbacks: usize,
    /// ... and samples whose inferred path runs elsewhere than the assigned one over the next
    /// 3 s ([`same_route_ahead`]).
    pub route_mismatches: usize,
    pub routes: RouteStats,
    pub modes: ModeStats,
    /// Samples where `path_cv` found no path from the past (in either route mode) and used CV.
    pub path_cv_fallbacks: usize,
    pub graphs: GraphStats,
    /// One per method of [`Method::ALL`], `None` for methods not run.
    pub errors: Vec<Option<ErrorAccumulator>>,
    pub intention: IntentionStats,
}

impl EvalAccumulator {
    pub fn new(with_ridge: bool) -> Self {
        Self::with_methods(with_ridge, false)
    }

    /// With the `hatn` column when `with_model`.
    pub fn with_methods(with_ridge: bool, with_model: bool) -> Self {
        let errors = Method::ALL
            .iter()
            .map(|m| match m {
                Method::Ridge | Method::RidgePath if !with_ridge => None,
                Method::Hatn | Method::HatnMin3 if !with_model => None,
                _ => Some(ErrorAccumulator::default()),
            })
            .collect();
        Self {
            samples: 0,
            skipped_unassigned: 0,
            route_fallbacks: 0,
            route_mismatches: 0,
            routes: RouteStats::default(),
            modes: ModeStats::default(),
            path_cv_fallbacks: 0,
            graphs: GraphStats::default(),
            errors,
            intention: IntentionStats::default(),
        }
    }

    fn add(&mut self, m: Method, pred: &Trajectory, truth: &Trajectory) {
        if let Some(Some(acc)) = Method::ALL
            .iter()
            .position(|&x| x == m)
            .map(|i| self.errors[i].as_mut())
        {
            acc.add(pred, truth);
        }
    }
}

/// Scores every window of one recording. `assigned[i]` is track i's offline assignment (it
/// decides the sample set, and is the route in oracle mode); `routing` provides the routes the
/// methods see (built from `assigned` in oracle mode, inferred otherwise).
pub fn evaluate_recording(
    routing: &mut Routing,
    assigned: &[Option<(PathId, Vec<Frenet>)>],
    ridge: Option<&RidgeModels>,
    cfg: &EvalConfig,
    acc: &mut EvalAccumulator,
) {
    // Without a learned predictor nothing can fail.
    let _ = evaluate_recording_with(routing, assigned, ridge, None, cfg, acc);
}

/// The driven route of a sample: the assigned path, where the car is on it now, and how far it
/// drives along it over the next 3 s.
#[derive(Debug, Clone, Copy)]
struct Driven {
    path: PathId,
    s: f64,
    ahead_m: f64,
}

impl Driven {
    fn of(path: PathId, frenet: &[Frenet], w: Window) -> Option<Self> {
        let now = frenet.get(w.current)?;
        let end = frenet.get(w.current + T_F)?;
        Some(Self {
            path,
            s: now.s,
            ahead_m: (end.s - now.s).max(0.0),
        })
    }

    fn followed_by(&self, map: &Map, path: PathId) -> bool {
        same_route_ahead(map, self.path, self.s, path, self.ahead_m)
    }
}

/// What scoring a learned prediction needs of its sample.
struct Scored {
    driven: Option<Driven>,
    truth: Trajectory,
    label: Option<usize>,
    has_choice: bool,
    goal: Option<f64>,
}

/// [`evaluate_recording`] with a learned predictor as the `hatn` column (and its intention
/// scores): where it cannot predict (no route, or it refuses the sample) it is scored as
/// `path_cv`, hatnd's fallback. Samples go through in time order, frame by frame, as hatnd
/// serves them; with inferred routes the learned predictor also sees, unscored, the vehicles
/// the recording assigns no path (hatnd serves them too, and learns from them online).
pub fn evaluate_recording_with(
    routing: &mut Routing,
    assigned: &[Option<(PathId, Vec<Frenet>)>],
    ridge: Option<&RidgeModels>,
    mut learned: Option<&mut dyn LearnedPredictor>,
    cfg: &EvalConfig,
    acc: &mut EvalAccumulator,
) -> anyhow::Result<()> {
    let rec = routing.rec;
    let map = routing.map;
    let mut route_scratch = RouteInference::default();
    let ridge_path = ridge.map(RidgeModels::ridge_path);
    let mut by_time = windows(rec, cfg.stride);
    by_time.sort_by_key(|w| (w.frame(rec), w.track));
    let mut frame = None;
    for w in by_time {
        if let Some(model) = learned.as_deref_mut()
            && frame != Some(w.frame(rec))
        {
            frame = Some(w.frame(rec));
            model.begin_frame(w.frame(rec));
        }
        let track = &rec.tracks[w.track];
        let Some((oracle_path, oracle_frenet)) = assigned.get(w.track).and_then(|a| a.as_ref())
        else {
            acc.skipped_unassigned += 1;
            if let Some(model) = learned.as_deref_mut()
                && routing.mode() == RouteMode::Inferred
                && let Some(truth) = future(track, w)
                && let Some(scene) = build_scene(routing, w, &cfg.scene)
            {
                let graph = SemanticGraph::from_scene(&scene, routing);
                let _ = model.predict(routing, &scene, &graph, &truth);
            }
            continue;
        };
        let Some(truth) = future(track, w) else {
            continue;
        };
        acc.samples += 1;
        let driven = Driven::of(*oracle_path, oracle_frenet, w);
        let cv = constant_velocity_observed(track, w.current);
        acc.add(Method::Cv, &cv, &truth);
        // The daemon's map-based predictor: routes inferred from this window's past whatever
        // the route mode, primary mode scored, CV where no path fits (as hatnd serves it).
        let now = Motion {
            pos: track.points[w.current].pos,
            vel: velocity(track, w.current),
        };
        let plan = plan(
            map,
            &observations(track, w.current),
            &RouteTrail::of_track(track, w.current),
            now.vel.length(),
            &mut route_scratch,
        );
        let path_cv = plan.primary_trajectory(map, now, DEFAULT_LATERAL);
        if path_cv.is_none() {
            acc.path_cv_fallbacks += 1;
        }
        let served_fallback = path_cv.unwrap_or(cv);
        acc.add(Method::PathCv, &served_fallback, &truth);
        if let Some(r) = ridge
            && let Some(p) = RidgePlain::predict(&r.plain.model, track, w.current)
        {
            acc.add(Method::Ridge, &p, &truth);
        }

        let scene = build_scene(routing, w, &cfg.scene);
        let Some(scene) = scene else {
            // Inferred mode only (oracle samples always have a route): kinematic fallback.
            acc.route_fallbacks += 1;
            for m in [Method::Idm, Method::FsmD, Method::FsmT, Method::RidgePath] {
                acc.add(m, &cv, &truth);
            }
            if learned.is_some() {
                // What hatnd serves where the model does not: path_cv.
                acc.add(Method::Hatn, &served_fallback, &truth);
                acc.add(Method::HatnMin3, &served_fallback, &truth);
                acc.intention.fallbacks += 1;
            }
            continue;
        };
        if let Some(d) = driven {
            let followed = |p: PathId| d.followed_by(map, p);
            if !followed(scene.route.path) {
                acc.route_mismatches += 1;
            }
            // Route inference's own ranking, whatever route the scene was built on.
            let r = &mut acc.routes;
            r.samples += 1;
            r.top1 += usize::from(plan.modes().first().is_some_and(|m| followed(m.path)));
            let top3 = plan.modes().iter().take(3).any(|m| followed(m.path));
            r.top3 += usize::from(top3);
            if learned.is_none() {
                r.in_served_modes += usize::from(plan.modes().iter().any(|m| followed(m.path)));
            }
        }
        let graph = SemanticGraph::from_scene(&scene, routing);
        acc.graphs.add(&graph);
        acc.add(Method::Idm, &idm(map, rec, &scene, &cfg.idm), &truth);
        acc.add(
            Method::FsmD,
            &fsm(map, rec, &scene, &cfg.idm, FsmRule::Distance),
            &truth,
        );
        acc.add(
            Method::FsmT,
            &fsm(map, rec, &scene, &cfg.idm, FsmRule::Time),
            &truth,
        );
        if let Some(ridge_path) = ridge_path {
            let p =
                RidgePath::predict(ridge_path, map, track, &scene.route, w.current).unwrap_or(cv);
            acc.add(Method::RidgePath, &p, &truth);
        }
        if let Some(model) = learned.as_deref_mut() {
            match model.predict(routing, &scene, &graph, &truth) {
                Some(o) => {
                    let sample = Scored {
                        driven,
                        truth,
                        label: graph.label.map(|l| l.node),
                        has_choice: graph
                            .nodes
                            .iter()
                            .skip(1)
                            .any(|n| !matches!(n.rear, crate::scene::Boundary::Static(..))),
                        goal: graph.goal.first().copied().flatten(),
                    };
                    score_learned(acc, map, &sample, &o);
                }
                None => {
                    acc.add(Method::Hatn, &served_fallback, &truth);
                    acc.add(Method::HatnMin3, &served_fallback, &truth);
                    acc.intention.fallbacks += 1;
                    if let Some(d) = driven {
                        let served = plan.modes().iter().any(|m| d.followed_by(map, m.path));
                        acc.routes.in_served_modes += usize::from(served);
                    }
                }
            }
        }
    }
    if let Some(model) = learned {
        model.end_recording();
    }
    Ok(())
}

/// Scores one learned prediction: the `hatn` and `hatn_min3` columns, the modes' metrics, and
/// the intention's.
fn score_learned(acc: &mut EvalAccumulator, map: &Map, p: &Scored, o: &LearnedOutput) {
    acc.add(Method::Hatn, &o.trajectory, &p.truth);
    let best = std::iter::once(&o.trajectory)
        .chain(&o.alternatives)
        .min_by(|a, b| ade(a, &p.truth).total_cmp(&ade(b, &p.truth)))
        .unwrap_or(&o.trajectory);
    acc.add(Method::HatnMin3, best, &p.truth);
    let fde = |t: &Trajectory| (t[T_F - 1] - p.truth[T_F - 1]).length();
    let all = || std::iter::once(&o.trajectory).chain(&o.alternatives);
    let m = &mut acc.modes;
    m.samples += 1;
    m.min_ade_sum += all()
        .map(|t| ade(t, &p.truth))
        .fold(f64::INFINITY, f64::min);
    let min_fde = all().map(fde).fold(f64::INFINITY, f64::min);
    m.min_fde_sum += min_fde;
    m.misses_mode0 += usize::from(fde(&o.trajectory) > MISS_M);
    m.misses_best += usize::from(min_fde > MISS_M);
    if let Some(d) = p.driven {
        let on_driven: f64 = o
            .routes
            .iter()
            .filter(|(path, _)| d.followed_by(map, *path))
            .map(|(_, prob)| prob)
            .sum();
        m.route_nll_sum -= on_driven.max(ROUTE_PROBABILITY_FLOOR).ln();
        acc.routes.in_served_modes += usize::from(on_driven > 0.0);
    }
    let st = &mut acc.intention;
    if let Some(w) = o.fallback_weight {
        st.fallback_weighted += 1;
        st.fallback_weight_sum += f64::from(w);
    }
    if let Some(l) = p.label {
        st.labelled += 1;
        st.right += usize::from(o.insertion == l);
        if p.has_choice {
            st.labelled_with_choice += 1;
            st.right_with_choice += usize::from(o.insertion == l);
        }
    }
    if let Some(g) = p.goal {
        st.goals += 1;
        st.goal_abs_err_sum += (o.goal_m - g).abs();
    }
}

/// The T_F recorded future positions of a window.
pub fn future(track: &crate::data::Track, w: Window) -> Option<Trajectory> {
    let f = track.points.get(w.current + 1..=w.current + T_F)?;
    let mut out = [DVec2::ZERO; T_F];
    for (o, p) in out.iter_mut().zip(f) {
        *o = p.pos;
    }
    Some(out)
}

/// Which route mode a string names (for messages).
pub fn route_name(mode: RouteMode) -> &'static str {
    match mode {
        RouteMode::Oracle => "oracle",
        RouteMode::Inferred => "inferred",
    }
}
