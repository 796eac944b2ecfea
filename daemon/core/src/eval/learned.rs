//! The served model as the `hatn` column of `hatn eval --model`: each sample's modes come from
//! [`scene_modes`], the call hatnd makes; and `hatn eval --adapt`'s replay with online
//! adaptation.

use super::{ErrorAccumulator, LearnedOutput, LearnedPredictor, future};
use crate::data::Window;
use crate::frenet::Frenet;
use crate::map::PathId;
use crate::scene::{EgoScene, Routing, SceneConfig, SemanticGraph, build_scene};

use glam::DVec2;

use std::collections::VecDeque;

use crate::Trajectory;
use crate::learned::adapt::{MekfConfig, Replay, Update, VehicleAdaptation};
use crate::learned::fallback::{
    Evidence, OnlineWeight, OnlineWeightConfig, is_evidence_frame, served_weight,
};
use crate::learned::features::decode;
use crate::learned::modes::Adapting;
use hatn_types::T_F;

use crate::learned::model::LearnedModel;
use crate::learned::modes::{ModeBuffers, ModeSet, scene_modes};
use crate::learned::net::{FallbackServing, Scratch};
use hatn_types::T_H;

pub struct ModelColumn<'a> {
    model: &'a LearnedModel,
    scratch: Scratch,
    routes: ModeBuffers,
    modes: ModeSet,
    /// The fallback's weight learned online (`edn.linear_online`), carried from one recording
    /// to the next as one hatnd carries it through a replay of them.
    online: Option<OnlineWeight>,
    frame: i64,
    /// Evidence of the predictions kept at evidence frames, by the frame that completes them.
    owed: VecDeque<(i64, Evidence)>,
}

impl<'a> ModelColumn<'a> {
    pub fn new(model: &'a LearnedModel) -> Self {
        Self {
            model,
            scratch: Scratch::default(),
            routes: ModeBuffers::default(),
            modes: ModeSet::default(),
            online: OnlineWeightConfig::of(&model.config.edn).map(OnlineWeight::new),
            frame: i64::MIN,
            owed: VecDeque::new(),
        }
    }

    /// The linear fallback's weight it serves now (`None`: the model has no fallback).
    pub fn fallback_weight(&self) -> Option<f32> {
        served_weight(self.model, self.online.as_ref())
    }

    /// Folds the evidence completed before `frame` (hatnd folds a prediction's evidence after
    /// the tick that observes its last step).
    fn settle(&mut self, before: Option<i64>) {
        let Some(online) = self.online.as_mut() else {
            return;
        };
        while let Some((done, _)) = self.owed.front()
            && before.is_none_or(|f| *done < f)
        {
            if let Some((_, e)) = self.owed.pop_front() {
                online.fold(&e);
            }
        }
    }
}

impl LearnedPredictor for ModelColumn<'_> {
    fn begin_frame(&mut self, frame: i64) {
        self.frame = frame;
        self.settle(Some(frame));
        self.scratch.fallback = FallbackServing {
            weight: self.online.as_ref().map(OnlineWeight::weight),
            keep_unblended: self.online.is_some() && is_evidence_frame(frame),
        };
    }

    fn predict(
        &mut self,
        routing: &Routing,
        scene: &EgoScene,
        graph: &SemanticGraph,
        future: &Trajectory,
    ) -> Option<LearnedOutput> {
        let (model, routes, scratch) = (self.model, &mut self.routes, &mut self.scratch);
        if !scene_modes(
            model,
            routing,
            scene,
            graph,
            routes,
            None,
            scratch,
            &mut self.modes,
        ) {
            return None;
        }
        if let Some([learned, linear]) = &self.modes.unblended {
            let weight = self.scratch.fallback.weight.unwrap_or(0.0);
            let done = self.frame + T_F as i64;
            if self.owed.back().is_none_or(|(d, _)| *d != done) {
                self.owed.push_back((done, Evidence::default()));
            }
            if let Some((_, e)) = self.owed.back_mut() {
                e.add(learned, linear, weight, future);
            }
        }
        let modes = self.modes.modes();
        // The weight does not change within a frame (`begin_frame` sets it).
        let fallback_weight = self.fallback_weight();
        Some(LearnedOutput {
            trajectory: modes[0].trajectory,
            insertion: self.modes.intention.insertion_argmax(),
            goal_m: f64::from(self.modes.intention.goal_mean_m()),
            alternatives: modes[1..].iter().map(|m| m.trajectory).collect(),
            routes: modes
                .iter()
                .map(|m| (m.path, f64::from(m.probability)))
                .collect(),
            fallback_weight,
        })
    }

    fn end_recording(&mut self) {
        self.settle(None);
    }
}

/// Mean displacement (m) over some predictions' steps.
#[derive(Debug, Clone, Copy, Default)]
pub struct MeanError {
    sum: f64,
    n: u64,
}

impl MeanError {
    fn add(&mut self, predicted: &[DVec2], truth: &[DVec2]) {
        for (p, t) in predicted.iter().zip(truth) {
            self.sum += p.distance(*t);
            self.n += 1;
        }
    }

    pub fn mean(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum / self.n as f64
        }
    }
}

/// The paper's adaptation metrics (its Figure 7), each for the trained and the adapted output
/// layer (`[trained, adapted]`), at every scored frame t with a correction:
/// - ADE 1: the prediction made at t − τ, re-decoded, over its first τ steps (what the filter
///   was corrected on);
/// - ADE 2: the prediction made at t over its first τ steps (short term, after the lag);
/// - ADE 3: the prediction made at t − τ over the whole horizon;
/// - ADE 4: the prediction made at t over the whole horizon.
#[derive(Debug, Clone, Copy, Default)]
pub struct AdaptationAde {
    pub ade: [[MeanError; 2]; 4],
}

/// Errors of the model with and without online adaptation on the same samples.
#[derive(Debug, Clone, Default)]
pub struct AdaptationScores {
    pub base: ErrorAccumulator,
    pub adapted: ErrorAccumulator,
    pub paper: AdaptationAde,
    pub updates: u64,
    pub resets: u64,
    /// When set, every scored window's adapted trajectory is kept in `trajectories` as
    /// `(track id, frame, trajectory)` (for parity checks against hatnd).
    pub keep_trajectories: bool,
    pub trajectories: Vec<(u32, i64, Trajectory)>,
    /// Per scored window, the displacement (m) per step of the trained and adapted mode 0
    /// (what `--calibrate` fits and coverage is measured on).
    pub base_errors: Vec<[f32; T_F]>,
    pub adapted_errors: Vec<[f32; T_F]>,
    /// Per scored window, the vehicle's filter spread the adapted prediction was served with
    /// ([`VehicleAdaptation::spread_m`]).
    pub adapted_spreads: Vec<Option<f32>>,
}

fn displacements(predicted: &Trajectory, truth: &Trajectory) -> [f32; T_F] {
    std::array::from_fn(|k| predicted[k].distance(truth[k]) as f32)
}

/// Cartesian positions of a remembered prediction re-decoded with `theta` (`None`: trained).
fn redecode(
    model: &LearnedModel,
    map: &crate::map::Map,
    (path, then, replay): (PathId, Frenet, &Replay),
    theta: Option<(&[f32], usize)>,
    s: &mut Scratch,
) -> Trajectory {
    let mut inc = [0.0; 2 * T_F];
    s.set_context(&replay.context);
    let (theta, steps) = theta.map_or((None, 0), |(t, n)| (Some(t), n));
    model
        .edn
        .decode_from_context(replay.prev, replay.goal_m, theta, steps, s, &mut inc);
    decode(&map.path(path).line, then, &inc)
}

/// The true positions of `track` after point `from`, as many as it has up to `T_F`.
fn truth_after(track: &crate::data::Track, from: usize) -> Vec<DVec2> {
    let end = (from + 1 + T_F).min(track.points.len());
    let frame = track.points[from].frame;
    track.points[from + 1..end]
        .iter()
        .enumerate()
        .take_while(|(k, p)| p.frame == frame + *k as i64 + 1)
        .map(|(_, p)| p.pos)
        .collect()
}

/// `hatn eval --adapt`: every vehicle of `rec` predicted at every frame in time order with its
/// own [`VehicleAdaptation`] (so adaptation only sees its past) through [`scene_modes`], the
/// call hatnd makes; the protocol's windows (`stride`, an assigned path, a full future) are
/// scored with the adapted and the trained output layer alike, and the paper's ADE 1–4 at the
/// same windows. Vehicles are independent, so running them one after the other is the same as
/// running all of them frame by frame.
#[allow(clippy::too_many_arguments)]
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
    let tau = mekf.tau.clamp(1, crate::learned::adapt::MAX_TAU);
    let mut s = Scratch::default();
    let mut routes = ModeBuffers::default();
    let mut modes = ModeSet::default();
    let mut state = VehicleAdaptation::new(&base_layer, mekf);
    for (ti, track) in rec.tracks.iter().enumerate() {
        let n = track.points.len();
        if n < T_H {
            continue;
        }
        state.reset();
        state.filter.resets = 0;
        state.filter.corrections = 0;
        for current in T_H - 1..n {
            let point = &track.points[current];
            let corrected = state
                .observe(map, &model.edn, &mut s, point.frame, point.pos)
                .filter(|c| c.update == Update::Adapted);
            let w = Window { track: ti, current };
            let Some(scene) = build_scene(routing, w, scene_cfg) else {
                continue;
            };
            let graph = SemanticGraph::from_scene(&scene, routing);
            let adapting = Adapting {
                state: &mut state,
                frame: point.frame,
            };
            let routing = &*routing;
            if !scene_modes(
                model,
                routing,
                &scene,
                &graph,
                &mut routes,
                Some(adapting),
                &mut s,
                &mut modes,
            ) {
                continue;
            }
            let scored = point.frame.rem_euclid(stride) == 0
                && assigned.get(ti).is_some_and(|a| a.is_some());
            let Some(truth) = scored.then(|| future(track, w)).flatten() else {
                continue;
            };
            let Some(now) = state.replay_of(point.frame) else {
                continue;
            };
            let base = redecode(model, map, now, None, &mut s);
            let adapted = modes.modes()[0].trajectory;
            out.adapted.add(&adapted, &truth);
            out.base.add(&base, &truth);
            out.base_errors.push(displacements(&base, &truth));
            out.adapted_errors.push(displacements(&adapted, &truth));
            out.adapted_spreads.push(state.spread_m());
            if out.keep_trajectories {
                out.trajectories.push((track.id, point.frame, adapted));
            }
            let paper = &mut out.paper.ade;
            paper[1][0].add(&base[..tau], &truth[..tau]);
            paper[1][1].add(&adapted[..tau], &truth[..tau]);
            paper[3][0].add(&base, &truth);
            paper[3][1].add(&adapted, &truth);
            let theta = state.theta();
            if let Some(old) = corrected.and_then(|c| state.replay_of(c.frame)) {
                let from = current - tau;
                let past = truth_after(track, from);
                let old_base = redecode(model, map, old, None, &mut s);
                let old_adapted = redecode(model, map, old, Some((theta, mekf.horizon)), &mut s);
                let k = tau.min(past.len());
                paper[0][0].add(&old_base[..k], &past[..k]);
                paper[0][1].add(&old_adapted[..k], &past[..k]);
                paper[2][0].add(&old_base, &past);
                paper[2][1].add(&old_adapted, &past);
            }
        }
        out.updates += state.filter.corrections;
        out.resets += state.filter.resets;
    }
}
