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
    owed: OwedEvidence,
}

/// Evidence for the fallback's online weight from the predictions kept at evidence frames, by
/// the frame that completes them: folded after that frame, as hatnd folds it after the tick
/// that observes a prediction's last step.
#[derive(Debug, Default)]
struct OwedEvidence(VecDeque<(i64, Evidence)>);

impl OwedEvidence {
    /// Keeps `unblended` (mode 0 as the EDN alone and the fallback alone, predicted at `frame`
    /// with `weight`) against its recorded `future`.
    fn keep(
        &mut self,
        frame: i64,
        [learned, linear]: &[Trajectory; 2],
        weight: f32,
        future: &Trajectory,
    ) {
        let done = frame + T_F as i64;
        if self.0.back().is_none_or(|(d, _)| *d != done) {
            self.0.push_back((done, Evidence::default()));
        }
        if let Some((_, e)) = self.0.back_mut() {
            e.add(learned, linear, weight, future);
        }
    }

    /// Folds into `online` the evidence completed before `before` (all of it: `None`).
    fn settle(&mut self, before: Option<i64>, online: Option<&mut OnlineWeight>) {
        let Some(online) = online else {
            return;
        };
        while let Some((done, _)) = self.0.front()
            && before.is_none_or(|f| *done < f)
        {
            if let Some((_, e)) = self.0.pop_front() {
                online.fold(&e);
            }
        }
    }
}

/// How the fallback is served at `frame`: the weight learned so far, and whether this frame's
/// predictions are kept as evidence.
fn serving_at(online: Option<&OnlineWeight>, frame: i64) -> FallbackServing {
    FallbackServing {
        weight: online.map(OnlineWeight::weight),
        keep_unblended: online.is_some() && is_evidence_frame(frame),
    }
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
            owed: OwedEvidence::default(),
        }
    }

    /// The linear fallback's weight it serves now (`None`: the model has no fallback).
    pub fn fallback_weight(&self) -> Option<f32> {
        served_weight(self.model, self.online.as_ref())
    }
}

impl LearnedPredictor for ModelColumn<'_> {
    fn begin_frame(&mut self, frame: i64) {
        self.frame = frame;
        self.owed.settle(Some(frame), self.online.as_mut());
        self.scratch.fallback = serving_at(self.online.as_ref(), frame);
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
        if let Some(unblended) = &self.modes.unblended {
            let weight = self.scratch.fallback.weight.unwrap_or(0.0);
            self.owed.keep(self.frame, unblended, weight, future);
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
        self.owed.settle(None, self.online.as_mut());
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
    /// The fallback's weight learned online while adapting (`edn.linear_online`), carried from
    /// one recording to the next as hatnd carries it; started from the model's config by the
    /// first [`score_adaptation`] when `None`.
    pub online: Option<OnlineWeight>,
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

/// `hatn eval --adapt`: every vehicle of `rec` predicted at every frame in time order, frame by
/// frame as hatnd ticks, each with its own [`VehicleAdaptation`] (so adaptation only sees its
/// past), through [`scene_modes`], the call hatnd makes; the linear fallback's weight is learned
/// online from the adapted predictions as hatnd learns it (`out.online`, kept at frames that
/// are multiples of 10 and folded after the frame that completes them). The protocol's windows
/// (`stride`, an assigned path, a full future) are scored with the adapted and the trained
/// output layer alike, and the paper's ADE 1–4 at the same windows.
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
    let base_layer = model.edn.output_parameters();
    if out.online.is_none() {
        out.online = OnlineWeightConfig::of(&model.config.edn).map(OnlineWeight::new);
    }
    let mut run = AdaptationRun {
        model,
        scene_cfg,
        tau: mekf.tau.clamp(1, crate::learned::adapt::MAX_TAU),
        stride: stride.max(1) as i64,
        s: Scratch::default(),
        routes: ModeBuffers::default(),
        modes: ModeSet::default(),
        owed: OwedEvidence::default(),
    };
    // Every step of every vehicle with a full history, in time order.
    let mut steps: Vec<(i64, usize, usize)> = rec
        .tracks
        .iter()
        .enumerate()
        .flat_map(|(ti, t)| {
            (T_H.saturating_sub(1)..t.points.len()).map(move |c| (t.points[c].frame, ti, c))
        })
        .collect();
    steps.sort_unstable();
    let mut states: Vec<Option<VehicleAdaptation>> = (0..rec.tracks.len()).map(|_| None).collect();
    let mut frame = None;
    for (f, ti, current) in steps {
        if frame != Some(f) {
            frame = Some(f);
            run.begin_frame(f, out);
        }
        let state = states[ti].get_or_insert_with(|| VehicleAdaptation::new(&base_layer, mekf));
        run.step(routing, assigned, Window { track: ti, current }, state, out);
        if current + 1 == rec.tracks[ti].points.len() {
            out.updates += state.filter.corrections;
            out.resets += state.filter.resets;
            states[ti] = None;
        }
    }
    run.owed.settle(None, out.online.as_mut());
}

/// What [`score_adaptation`] keeps while it goes through one recording.
struct AdaptationRun<'a> {
    model: &'a LearnedModel,
    scene_cfg: &'a SceneConfig,
    tau: usize,
    stride: i64,
    s: Scratch,
    routes: ModeBuffers,
    modes: ModeSet,
    owed: OwedEvidence,
}

impl AdaptationRun<'_> {
    fn begin_frame(&mut self, frame: i64, out: &mut AdaptationScores) {
        self.owed.settle(Some(frame), out.online.as_mut());
        self.s.fallback = serving_at(out.online.as_ref(), frame);
    }

    /// One vehicle at one frame: its filter corrected with its newest position, its modes
    /// predicted with the adapted layer, evidence kept for the online weight, and the window
    /// scored when the protocol scores it.
    fn step(
        &mut self,
        routing: &mut Routing,
        assigned: &[Option<(PathId, Vec<Frenet>)>],
        w: Window,
        state: &mut VehicleAdaptation,
        out: &mut AdaptationScores,
    ) {
        let (model, map, tau) = (self.model, routing.map, self.tau);
        let track = &routing.rec.tracks[w.track];
        let point = &track.points[w.current];
        let s = &mut self.s;
        let corrected = state
            .observe(map, &model.edn, s, point.frame, point.pos)
            .filter(|c| c.update == Update::Adapted);
        let Some(scene) = build_scene(routing, w, self.scene_cfg) else {
            return;
        };
        let graph = SemanticGraph::from_scene(&scene, routing);
        let adapting = Adapting {
            state: &mut *state,
            frame: point.frame,
        };
        if !scene_modes(
            model,
            routing,
            &scene,
            &graph,
            &mut self.routes,
            Some(adapting),
            s,
            &mut self.modes,
        ) {
            return;
        }
        let truth = future(track, w);
        if let (Some(unblended), Some(truth)) = (&self.modes.unblended, &truth) {
            let weight = s.fallback.weight.unwrap_or(0.0);
            self.owed.keep(point.frame, unblended, weight, truth);
        }
        let scored = point.frame.rem_euclid(self.stride) == 0
            && assigned.get(w.track).is_some_and(|a| a.is_some());
        let Some(truth) = truth.filter(|_| scored) else {
            return;
        };
        let Some(now) = state.replay_of(point.frame) else {
            return;
        };
        let base = redecode(model, map, now, None, s);
        let adapted = self.modes.modes()[0].trajectory;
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
            let from = w.current - tau;
            let past = truth_after(track, from);
            let old_base = redecode(model, map, old, None, s);
            let old_adapted = redecode(model, map, old, Some((theta, state.horizon())), s);
            let k = tau.min(past.len());
            paper[0][0].add(&old_base[..k], &past[..k]);
            paper[0][1].add(&old_adapted[..k], &past[..k]);
            paper[2][0].add(&old_base, &past);
            paper[2][1].add(&old_adapted, &past);
        }
    }
}
