//! The learned predictor served with `hatnd --model`: SGN and EDN for every vehicle with a full
//! history, [`PathCv`] (and its constant-velocity fallback) for the others.
//!
//! Each tick, [`Predictor::prepare`] turns the history rings of this snapshot's agents into a
//! recording that ends now (one contiguous track per agent, frames counted back from the
//! snapshot's stamp). Then [`Predictor::predict`], on both of the tick's threads, builds each
//! vehicle's scene and semantic graph from it with the code `hatn eval --route inferred` runs on
//! a recording file, and its modes with [`scene_modes`], the call `hatn eval --model` makes
//! (model inputs, route candidates from the same route inference, SGN, EDN). So a replayed
//! recording is served what offline evaluation scores. Before that, every vehicle's route is
//! inferred once ([`Predictor::prepare_part`], split over the tick's threads); each call starts
//! its routing from those, and its modes' route candidates from the same ranking; the forward passes use the slot's own scratch, which also sums the
//! time and work of each stage ([`Work`], what `hatn bench` reports).
//!
//! Statuses: a vehicle served by the model gets `MODEL | ROUTE_INFERRED` (it had T_H contiguous
//! steps, so never `SHORT_HISTORY`). Every other agent is [`PathCv`]'s, with its bits and
//! without `MODEL`: a vehicle seen fewer than T_H contiguous steps, off the map, or with no
//! scene; pedestrians and cyclists.
//!
//! With online adaptation ([`HatnPredictor::with_adaptation`]), each vehicle's slot keeps a
//! [`VehicleAdaptation`]: created the first time the model serves the slot, put back to the
//! trained layer (buffers kept) when a new vehicle takes the slot or its track restarts. Each
//! tick its newest position corrects the filter with the prediction made τ ticks before
//! (frames counted on the perception clock, so a pause or a repeated stamp skips corrections
//! rather than mixing steps), then every mode is decoded with the adapted layer, and the
//! status gains `ADAPTED` once a correction has been applied.
//!
//! After warm-up a tick allocates nothing: the recording's tracks, the route projections (each
//! part of route inference takes back its own the next tick), and each slot's scene, graph,
//! model inputs, forward passes and filter all reuse their buffers, through the same functions
//! offline evaluation calls (`build_scene_with`, `SemanticGraph::fill_from_scene`,
//! `model_inputs_into`, whose allocating forms wrap them).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use hatn_types::{
    AgentKind, AgentPrediction, DT_S, MAX_AGENTS, MAX_DIA, MAX_MODES, T_F, T_H, status,
};

use super::path_cv::PathCv;
use super::predictor::{Predictor, TickView};
use super::tracks::{HISTORY_CAP, TrackedAgent};
use crate::data::{Recording, Track, TrackPoint, Window};
use crate::frenet::Frenet;
use crate::learned::LearnedModel;
use crate::learned::adapt::{MekfConfig, VehicleAdaptation};
use crate::learned::fallback::{
    Evidence, OnlineWeight, OnlineWeightConfig, is_evidence_tick, served_weight,
};
use crate::learned::features::{EDN_IN, sgn_input_into};
use crate::learned::modes::{Adapting, ModeBuffers, ModeSet, scene_modes};
use crate::learned::net::{DecodeRow, FallbackServing, Scratch, SgnOutput, Work, ns_since};
use crate::map::Map;
use crate::scene::routes::{
    RankedRoutes, RouteInference, RouteTrail, TrackPath, infer_at_into, project_onto,
};
use crate::scene::{Routing, SceneBuffers, SceneConfig, SemanticGraph, build_scene_with};

/// Nanoseconds per frame of the online recording (the 10 Hz perception cycle).
const FRAME_NS: f64 = 1e8;
/// Frame number of "now" in the online recording (any base works; positive keeps it readable).
const NOW_FRAME: i64 = 1 << 20;

pub struct HatnPredictor {
    model: Arc<LearnedModel>,
    scene: SceneConfig,
    fallback: PathCv,
    /// This tick's agents as a recording that ends now, sorted by track id...
    rec: Recording,
    /// ...the track of each agent (index into `TickView::agents`)...
    track_of: Vec<usize>,
    /// ...every track's inferred route now, which each vehicle's scene starts from...
    routes: Vec<Option<TrackPath>>,
    /// ...its ranked route candidates, which each vehicle's modes are built from...
    rankings: RankedRoutes,
    /// ...and where each track has driven (its history's trail).
    trails: Vec<RouteTrail>,
    /// Tracks of agents gone since, kept for their points' buffers.
    spare_tracks: Vec<Track>,
    /// This tick's agents in track id order.
    order: Vec<usize>,
    /// Online adaptation of each vehicle's output layer, when on.
    adapt: Option<MekfConfig>,
    /// The trained output layer (each filter's start).
    base_layer: Vec<f32>,
    /// The routes each part of the tick inferred, shared with `routes`.
    route_parts: [Mutex<RoutePart>; 2],
    /// Ticks prepared and the time spent building their online recordings, summed...
    prepare_work: PrepareWork,
    /// ...and inferring routes (on both threads), ns.
    routes_ns: AtomicU64,
    /// The linear fallback's weight learned online (`edn.linear_online`), this tick's serving
    /// of it, and the last tick's stamp (which ticks keep predictions for evidence).
    online: Option<OnlineWeight>,
    serving: FallbackServing,
    last_stamp_ns: Option<u64>,
}

/// Room for this many ranked route candidates per track before a tick's rankings grow their
/// buffer (a busy junction ranks a handful).
const RANKED_PER_TRACK: usize = 16;

/// One track's route as one part of the tick inferred it: (track index, route).
type InferredRoute = (usize, Option<TrackPath>);

/// One part of the tick's route inference.
#[derive(Default)]
struct RoutePart {
    /// The routes it inferred, kept after `finish_prepare` shares them into `routes`, so the
    /// part's next run takes back their projections...
    routes: Vec<InferredRoute>,
    /// ...into these (each held only here), which it refills rather than allocating...
    spare: Vec<Arc<Vec<Frenet>>>,
    /// ...and the candidates it ranked (its tracks' only), through its own scratch.
    rankings: RankedRoutes,
    inference: Box<RouteInference>,
    /// Whether `routes` are this tick's (a tick run on one thread runs part 0 only).
    fresh: bool,
}

/// What [`Predictor::prepare`] of [`HatnPredictor`] did, summed over ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PrepareWork {
    pub ticks: u64,
    /// The agents' histories as one recording that ends now.
    pub recording_ns: u64,
    /// Route inference of every vehicle.
    pub routes_ns: u64,
}

/// Per track slot: the buffers of its scene, graph, model inputs, forward passes and route
/// inference, and its vehicle's adaptation state.
#[derive(Default)]
pub struct SlotScratch {
    net: Scratch,
    modes: ModeBuffers,
    scene: SceneBuffers,
    graph: SemanticGraph,
    adaptation: Option<VehicleAdaptation>,
    /// Whether the buffers were sized for a large scene (the first time the model served the
    /// slot; slots the model never serves stay small).
    sized: bool,
    /// Predictions kept for the online fallback weight until their 3 s are observed, and the
    /// evidence of those completed this tick (gathered by `finish_tick`).
    owed: [Option<Kept>; KEPT_PREDICTIONS],
    settled: Evidence,
}

/// Predictions kept per vehicle: one a second, each for 3 s.
const KEPT_PREDICTIONS: usize = 4;

/// Mode 0 of one prediction as the EDN alone and the fallback alone would serve it.
#[derive(Debug, Clone, Copy)]
struct Kept {
    stamp_ns: u64,
    learned: crate::Trajectory,
    linear: crate::Trajectory,
    /// The weight it was served with.
    weight: f32,
}

impl SlotScratch {
    /// Moves the evidence of every kept prediction whose 3 s `agent` has now been seen into
    /// `settled`; drops those that can no longer complete (a step was not observed).
    fn settle(&mut self, agent: &TrackedAgent, now_ns: u64) {
        for slot in &mut self.owed {
            let Some(kept) = slot else { continue };
            let horizon_ns = kept.stamp_ns + (T_F as f64 * FRAME_NS) as u64;
            if now_ns + ((FRAME_NS / 2.0) as u64) < horizon_ns {
                continue;
            }
            let mut observed = [glam::DVec2::ZERO; T_F];
            let mut seen = [false; T_F];
            for h in agent.history.iter_back() {
                if h.stamp_ns <= kept.stamp_ns {
                    break;
                }
                let k = ((h.stamp_ns - kept.stamp_ns) as f64 / FRAME_NS).round() as usize;
                if (1..=T_F).contains(&k) {
                    observed[k - 1] = h.pos;
                    seen[k - 1] = true;
                }
            }
            if seen.iter().all(|s| *s) {
                self.settled
                    .add(&kept.learned, &kept.linear, kept.weight, &observed);
            }
            *slot = None;
        }
    }

    /// Keeps a prediction made at `stamp_ns` (in place of the oldest when all are taken).
    fn keep(&mut self, stamp_ns: u64, [learned, linear]: [crate::Trajectory; 2], weight: f32) {
        let at = self
            .owed
            .iter()
            .position(Option::is_none)
            .unwrap_or_else(|| {
                (0..KEPT_PREDICTIONS)
                    .min_by_key(|&i| self.owed[i].map_or(0, |k| k.stamp_ns))
                    .unwrap_or(0)
            });
        self.owed[at] = Some(Kept {
            stamp_ns,
            learned,
            linear,
            weight,
        });
    }
}

impl SlotScratch {
    /// Sizes the buffers for a large scene, so a vehicle taking the slot later with a larger
    /// scene than any before it does not grow them while serving.
    fn size_for(&mut self, model: &LearnedModel, map: &Map) {
        self.sized = true;
        self.scene = SceneBuffers::for_map(map, MAX_AGENTS);
        self.graph = SemanticGraph::with_capacity();
        // The SGN's buffers follow the graph's node count: one pass over a full graph (zeros)
        // sizes them for any. Not counted as work.
        let sgn = &mut self.modes.sgn;
        sgn_input_into(&self.graph, sgn);
        sgn.node.fill(1.0);
        let work = self.net.work;
        model
            .sgn
            .forward(sgn, &mut self.net, &mut SgnOutput::default());
        // The EDN's follow how many modes are decoded at once: one pass of MAX_MODES rows
        // sizes them for any vehicle.
        const ROW: usize = T_H * EDN_IN;
        model
            .edn
            .encode_rows(&[0.0; MAX_MODES * ROW], MAX_MODES, &mut self.net);
        self.net.select_contexts(&[0; MAX_MODES]);
        let rows = [DecodeRow::of(&[0.0; ROW], 0.0, None); MAX_MODES];
        let mut increments = [[0.0; 2 * T_F]; MAX_MODES];
        model
            .edn
            .decode_rows(&rows, 0, 0, T_F, &mut self.net, &mut increments);
        self.net.work = work;
    }
}

impl HatnPredictor {
    pub fn new(model: Arc<LearnedModel>, fallback: PathCv) -> Self {
        Self {
            scene: SceneConfig::default(),
            fallback,
            rec: Recording {
                name: String::from("online"),
                path: std::path::PathBuf::new(),
                tracks: Vec::with_capacity(MAX_AGENTS),
            },
            spare_tracks: Vec::with_capacity(MAX_AGENTS),
            order: Vec::with_capacity(MAX_AGENTS),
            track_of: vec![0; MAX_AGENTS],
            routes: Vec::with_capacity(MAX_AGENTS),
            rankings: RankedRoutes::with_capacity(MAX_AGENTS, RANKED_PER_TRACK * MAX_AGENTS),
            trails: Vec::with_capacity(MAX_AGENTS),
            base_layer: model.edn.output_parameters(),
            adapt: None,
            route_parts: std::array::from_fn(|_| {
                Mutex::new(RoutePart {
                    routes: Vec::with_capacity(MAX_AGENTS),
                    spare: Vec::with_capacity(MAX_AGENTS),
                    rankings: RankedRoutes::with_capacity(
                        MAX_AGENTS,
                        RANKED_PER_TRACK * MAX_AGENTS,
                    ),
                    inference: Box::default(),
                    fresh: false,
                })
            }),
            prepare_work: PrepareWork::default(),
            routes_ns: AtomicU64::new(0),
            online: OnlineWeightConfig::of(&model.config.edn).map(OnlineWeight::new),
            serving: FallbackServing::default(),
            last_stamp_ns: None,
            model,
        }
    }

    /// Adapts every vehicle's output layer online with `mekf` (see the module docs).
    pub fn with_adaptation(mut self, mekf: MekfConfig) -> Self {
        self.adapt = Some(mekf);
        self
    }

    pub fn adaptation(&self) -> Option<&MekfConfig> {
        self.adapt.as_ref()
    }

    pub fn model(&self) -> &LearnedModel {
        &self.model
    }

    /// The linear fallback's weight served now (`None`: the model has no fallback).
    pub fn fallback_weight(&self) -> Option<f32> {
        served_weight(&self.model, self.online.as_ref())
    }

    /// What `prepare` did since the predictor was made.
    pub fn prepare_work(&self) -> PrepareWork {
        PrepareWork {
            routes_ns: self.routes_ns.load(Ordering::Relaxed),
            ..self.prepare_work
        }
    }

    /// The model's work summed over every slot (`Engine::track_states`), since they were made.
    pub fn work(states: &[SlotScratch]) -> Work {
        let mut total = Work::default();
        for s in states {
            total.add(&s.net.work);
        }
        total
    }
}

/// The perception step of a stamp (10 Hz frames since the clock's zero).
fn frame_of(stamp_ns: u64) -> i64 {
    (stamp_ns as f64 / FRAME_NS).round() as i64
}

/// The contiguous 10 Hz tail of `agent`'s history as a track whose last point is at
/// [`NOW_FRAME`]: points are kept while each is one frame (±half a frame) before the next.
/// Written into `out`, whose points' buffer (room for the whole ring) is reused.
fn fill_online_track(agent: &TrackedAgent, now_ns: u64, out: &mut Track) {
    let points = &mut out.points;
    points.clear();
    let mut expected = NOW_FRAME;
    for h in agent.history.iter_back() {
        let back = (now_ns.saturating_sub(h.stamp_ns) as f64 / FRAME_NS).round() as i64;
        let frame = NOW_FRAME - back;
        if frame != expected {
            break;
        }
        points.push(TrackPoint {
            frame,
            timestamp_ms: (h.stamp_ns / 1_000_000) as i64,
            pos: h.pos,
            vel: h.vel,
            yaw: h.yaw,
        });
        expected -= 1;
    }
    points.reverse();
    out.id = agent.id;
    out.kind = agent.agent_kind();
    out.length = agent.length;
    out.width = agent.width;
}

/// A track with room for a whole history ring.
fn empty_track() -> Track {
    Track {
        id: 0,
        kind: AgentKind::Unknown,
        length: 0.0,
        width: 0.0,
        points: Vec::with_capacity(HISTORY_CAP),
    }
}

impl HatnPredictor {
    /// The model's modes for agent `agent`, or `None` where it does not serve (see the module
    /// docs).
    fn serve(
        &self,
        map: &Map,
        agent: usize,
        stamp_ns: u64,
        scratch: &mut SlotScratch,
    ) -> Option<ModeSet> {
        let ti = *self.track_of.get(agent)?;
        let track = self.rec.tracks.get(ti)?;
        let n = track.points.len();
        if !track.kind.is_vehicle() || n < T_H || track.points[n - 1].frame != NOW_FRAME {
            return None;
        }
        let frame = frame_of(stamp_ns);
        // This tick's fallback weight for the filter's re-predictions too, as offline
        // evaluation serves them (`score_adaptation`).
        scratch.net.fallback = self.serving;
        if let Some(cfg) = self.adapt {
            let state = scratch
                .adaptation
                .get_or_insert_with(|| VehicleAdaptation::new(&self.base_layer, cfg));
            let (edn, net) = (&self.model.edn, &mut scratch.net);
            let t_mekf = Instant::now();
            state.observe(map, edn, net, frame, track.points[n - 1].pos);
            net.work.mekf_ns += ns_since(t_mekf);
        }
        if !scratch.sized {
            scratch.size_for(&self.model, map);
        }
        let t_scene = Instant::now();
        let mut routing =
            Routing::inferred_seeded(map, &self.rec, NOW_FRAME, &self.routes, &self.trails)
                .with_seeded_rankings(&self.rankings);
        let w = Window {
            track: ti,
            current: n - 1,
        };
        let scene = build_scene_with(&mut routing, w, &self.scene, &mut scratch.scene)?;
        scratch.graph.fill_from_scene(&scene, &routing);
        scratch.net.work.scene_ns += ns_since(t_scene);
        let mut modes = ModeSet::default();
        let (buf, net, graph) = (&mut scratch.modes, &mut scratch.net, &scratch.graph);
        // A slot has adaptation state only when adaptation is on.
        let adapting = scratch
            .adaptation
            .as_mut()
            .map(|state| Adapting { state, frame });
        let served = scene_modes(
            &self.model,
            &routing,
            &scene,
            graph,
            buf,
            adapting,
            net,
            &mut modes,
        );
        // Also lets go of the scene's routes, so the next tick refills their projections.
        scratch.scene.recycle(scene);
        if served && let Some(unblended) = modes.unblended {
            let weight = self.serving.weight.unwrap_or(0.0);
            scratch.keep(stamp_ns, unblended, weight);
        }
        served.then_some(modes)
    }
}

impl Predictor for HatnPredictor {
    type TrackState = SlotScratch;

    fn name(&self) -> &'static str {
        "hatn"
    }

    /// A vehicle costs hundreds of microseconds: two are worth a thread wake-up.
    fn parallel_min_agents(&self) -> usize {
        2
    }

    /// Keeps the slot's buffers (the filter's covariance is the largest) for the next vehicle.
    fn reset_state(&self, state: &mut SlotScratch) {
        if let Some(a) = state.adaptation.as_mut() {
            a.reset();
        }
        state.owed = [None; KEPT_PREDICTIONS];
    }

    fn prepare(&mut self, view: &TickView<'_>) {
        let t0 = Instant::now();
        // The last tick's routes, shared with the parts that inferred them: dropped here, so
        // each part holds its projections alone when it runs again.
        self.routes.clear();
        let order = &mut self.order;
        order.clear();
        order.extend(0..view.agents.len());
        // Track ids are unique in a tick (the engine rejects duplicates): no stable sort needed.
        order.sort_unstable_by_key(|&a| view.track(a).id);
        let tracks = &mut self.rec.tracks;
        while tracks.len() > order.len()
            && let Some(t) = tracks.pop()
        {
            self.spare_tracks.push(t);
        }
        while tracks.len() < order.len() {
            tracks.push(self.spare_tracks.pop().unwrap_or_else(empty_track));
        }
        self.track_of
            .resize(view.agents.len().max(self.track_of.len()), 0);
        self.trails.clear();
        for (ti, &a) in order.iter().enumerate() {
            fill_online_track(view.track(a), view.stamp_ns, &mut tracks[ti]);
            self.trails.push(*view.track(a).history.trail());
            self.track_of[a] = ti;
        }
        let evidence = is_evidence_tick(self.last_stamp_ns, view.stamp_ns);
        self.last_stamp_ns = Some(view.stamp_ns);
        self.serving = FallbackServing {
            weight: self.online.as_ref().map(OnlineWeight::weight),
            keep_unblended: evidence && self.online.is_some(),
        };
        let w = &mut self.prepare_work;
        w.ticks += 1;
        w.recording_ns += ns_since(t0);
    }

    /// Route inference of every vehicle once, before any scene (each needs its neighbours'),
    /// shared over the tick's threads: a track's route depends on its own past only.
    /// Each route is what `Routing::route` gives at [`NOW_FRAME`] (the same inference and
    /// projection), its projection written into a buffer this part used before.
    fn prepare_part(&self, view: &TickView<'_>, part: usize, parts: usize) {
        let t0 = Instant::now();
        let mut guard = self.route_parts[part.min(1)]
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        let RoutePart {
            routes: out,
            spare,
            rankings,
            inference,
            fresh,
        } = &mut *guard;
        rankings.reset(self.rec.tracks.len());
        for (_, route) in out.drain(..) {
            // Still shared only where something kept a scene from the last tick.
            if let Some(mut r) = route
                && Arc::get_mut(&mut r.frenet).is_some()
            {
                spare.push(r.frenet);
            }
        }
        if let Some(map) = view.map {
            let tracks = &self.rec.tracks;
            for t in (part..tracks.len()).step_by(parts.max(1)) {
                let track = &tracks[t];
                let trail = self.trails.get(t).copied().unwrap_or_default();
                let inferred = infer_at_into(map, track, NOW_FRAME, &trail, inference);
                rankings.put(t, inference.ranked());
                let route = inferred.map(|path| {
                    let mut frenet = spare
                        .pop()
                        .unwrap_or_else(|| Arc::new(Vec::with_capacity(HISTORY_CAP)));
                    // Unshared (see above), so this writes in place.
                    project_onto(map, path, &track.points, Arc::make_mut(&mut frenet));
                    TrackPath { path, frenet }
                });
                out.push((t, route));
            }
        }
        *fresh = true;
        self.routes_ns.fetch_add(ns_since(t0), Ordering::Relaxed);
    }

    fn finish_prepare(&mut self, view: &TickView<'_>) {
        self.routes.clear();
        let tracks = self.rec.tracks.len();
        if view.map.is_some() {
            self.routes.resize(tracks, None);
        }
        self.rankings
            .reset(if view.map.is_some() { tracks } else { 0 });
        for part in &mut self.route_parts {
            let part = part.get_mut().unwrap_or_else(PoisonError::into_inner);
            if !std::mem::take(&mut part.fresh) {
                continue;
            }
            for (t, route) in &part.routes {
                if let Some(r) = self.routes.get_mut(*t) {
                    r.clone_from(route);
                }
                if let Some(ranked) = part.rankings.get(*t) {
                    self.rankings.put(*t, ranked);
                }
            }
        }
    }

    fn finish_tick(&mut self, states: &mut [SlotScratch]) {
        let Some(online) = self.online.as_mut() else {
            return;
        };
        let mut settled = Evidence::default();
        for s in states {
            settled.merge(&std::mem::take(&mut s.settled));
        }
        online.fold(&settled);
    }

    fn predict(
        &self,
        view: &TickView<'_>,
        agent: usize,
        scratch: &mut SlotScratch,
        out: &mut AgentPrediction,
    ) {
        if self.online.is_some() {
            scratch.settle(view.track(agent), view.stamp_ns);
        }
        let served = view
            .map
            .and_then(|map| self.serve(map, agent, view.stamp_ns, scratch));
        let Some(set) = served else {
            self.fallback.predict(view, agent, &mut (), out);
            return;
        };
        let cv = &self.fallback.cv;
        // The model's calibrated radius (scaled by the vehicle's filter spread once it is
        // adapted); without a calibration, the CV band.
        let mut sigma = [0.0f32; T_F];
        match &self.model.calibration {
            Some(c) => {
                let spread = scratch.adaptation.as_ref().and_then(|a| a.spread_m());
                c.sigma_into(spread, &mut sigma);
            }
            None => {
                for (k, s) in sigma.iter_mut().enumerate() {
                    *s = cv.sigma0_m + cv.sigma_per_s * (k + 1) as f32 * DT_S;
                }
            }
        }
        for (mode, m) in out.modes.iter_mut().zip(set.modes()) {
            mode.probability = m.probability;
            mode.route_id = m.path;
            for (k, p) in m.trajectory.iter().enumerate() {
                mode.points[k] = [p.x as f32, p.y as f32];
            }
            mode.sigma = sigma;
        }
        out.num_modes = set.n as u32;
        let intention = &set.intention;
        let n = intention.nodes.min(MAX_DIA);
        out.insertion[..n].copy_from_slice(&intention.insertion[..n]);
        out.num_insertion = n as u32;
        out.goal_distance_m = intention.goal_mean_m();
        out.status |= status::MODEL | status::ROUTE_INFERRED;
        if scratch.adaptation.as_ref().is_some_and(|a| a.adapted()) {
            out.status |= status::ADAPTED;
        }
    }
}
