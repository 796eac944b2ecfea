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
//! its routing from those; the forward passes use the slot's own scratch, which also sums the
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
//! The per-tick recording and scenes allocate; the forward passes and the filters reuse their
//! buffers.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use hatn_types::{AgentPrediction, DT_S, MAX_AGENTS, MAX_DIA, T_H, status};

use super::path_cv::PathCv;
use super::predictor::{Predictor, TickView};
use super::tracks::TrackedAgent;
use crate::data::{Recording, Track, TrackPoint, Window};
use crate::learned::LearnedModel;
use crate::learned::adapt::{MekfConfig, VehicleAdaptation};
use crate::learned::modes::{Adapting, ModeSet, scene_modes};
use crate::learned::net::{Scratch, Work, ns_since};
use crate::map::Map;
use crate::scene::routes::{RouteInference, TrackPath};
use crate::scene::{Routing, SceneConfig, SemanticGraph, build_scene};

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
    /// ...and every track's inferred route now, which each vehicle's scene starts from.
    routes: Vec<Option<TrackPath>>,
    /// Online adaptation of each vehicle's output layer, when on.
    adapt: Option<MekfConfig>,
    /// The trained output layer (each filter's start).
    base_layer: Vec<f32>,
    /// The routes each part of the tick inferred (track, route), gathered into `routes`.
    route_parts: [Mutex<Vec<InferredRoute>>; 2],
    /// Ticks prepared and the time spent building their online recordings, summed...
    prepare_work: PrepareWork,
    /// ...and inferring routes (on both threads), ns.
    routes_ns: AtomicU64,
}

/// One track's route as one part of the tick inferred it: (track index, route).
type InferredRoute = (usize, Option<TrackPath>);

/// What [`Predictor::prepare`] of [`HatnPredictor`] did, summed over ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PrepareWork {
    pub ticks: u64,
    /// The agents' histories as one recording that ends now.
    pub recording_ns: u64,
    /// Route inference of every vehicle.
    pub routes_ns: u64,
}

/// Per track slot: the buffers of its forward passes and route inference, and its vehicle's
/// adaptation state.
#[derive(Default)]
pub struct SlotScratch {
    net: Scratch,
    routes: RouteInference,
    adaptation: Option<VehicleAdaptation>,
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
            track_of: vec![0; MAX_AGENTS],
            routes: Vec::with_capacity(MAX_AGENTS),
            base_layer: model.edn.output_parameters(),
            adapt: None,
            route_parts: Default::default(),
            prepare_work: PrepareWork::default(),
            routes_ns: AtomicU64::new(0),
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
fn online_track(agent: &TrackedAgent, now_ns: u64) -> Track {
    let mut points: Vec<TrackPoint> = Vec::with_capacity(agent.history.len());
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
    Track {
        id: agent.id,
        kind: agent.agent_kind(),
        length: agent.length,
        width: agent.width,
        points,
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
        if let Some(cfg) = self.adapt {
            let state = scratch
                .adaptation
                .get_or_insert_with(|| VehicleAdaptation::new(&self.base_layer, cfg));
            let (edn, net) = (&self.model.edn, &mut scratch.net);
            let t_mekf = Instant::now();
            state.observe(map, edn, net, frame, track.points[n - 1].pos);
            net.work.mekf_ns += ns_since(t_mekf);
        }
        let t_scene = Instant::now();
        let mut routing = Routing::inferred_seeded(map, &self.rec, NOW_FRAME, &self.routes);
        let w = Window {
            track: ti,
            current: n - 1,
        };
        let scene = build_scene(&mut routing, w, &self.scene)?;
        let graph = SemanticGraph::from_scene(&scene, &routing);
        scratch.net.work.scene_ns += ns_since(t_scene);
        let mut modes = ModeSet::default();
        let (routes, net) = (&mut scratch.routes, &mut scratch.net);
        // A slot has adaptation state only when adaptation is on.
        let adapting = scratch
            .adaptation
            .as_mut()
            .map(|state| Adapting { state, frame });
        scene_modes(
            &self.model,
            &routing,
            &scene,
            &graph,
            routes,
            adapting,
            net,
            &mut modes,
        )
        .then_some(modes)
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
    }

    fn prepare(&mut self, view: &TickView<'_>) {
        let t0 = Instant::now();
        let mut order: Vec<usize> = (0..view.agents.len()).collect();
        order.sort_by_key(|&a| view.track(a).id);
        self.rec.tracks.clear();
        self.track_of
            .resize(view.agents.len().max(self.track_of.len()), 0);
        for (ti, &a) in order.iter().enumerate() {
            self.rec
                .tracks
                .push(online_track(view.track(a), view.stamp_ns));
            self.track_of[a] = ti;
        }
        let w = &mut self.prepare_work;
        w.ticks += 1;
        w.recording_ns += ns_since(t0);
    }

    /// Route inference of every vehicle once, before any scene (each needs its neighbours'),
    /// shared over the tick's threads: a track's route depends on its own past only.
    fn prepare_part(&self, view: &TickView<'_>, part: usize, parts: usize) {
        let t0 = Instant::now();
        let mut out = self.route_parts[part.min(1)]
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        out.clear();
        if let Some(map) = view.map {
            let mut routing = Routing::inferred(map, &self.rec);
            let tracks = self.rec.tracks.len();
            for t in (part..tracks).step_by(parts.max(1)) {
                out.push((t, routing.route(t, NOW_FRAME)));
            }
        }
        self.routes_ns.fetch_add(ns_since(t0), Ordering::Relaxed);
    }

    fn finish_prepare(&mut self, view: &TickView<'_>) {
        self.routes.clear();
        if view.map.is_some() {
            self.routes.resize(self.rec.tracks.len(), None);
        }
        for part in &mut self.route_parts {
            let part = part.get_mut().unwrap_or_else(PoisonError::into_inner);
            for (t, route) in part.drain(..) {
                if let Some(r) = self.routes.get_mut(t) {
                    *r = route;
                }
            }
        }
    }

    fn predict(
        &self,
        view: &TickView<'_>,
        agent: usize,
        scratch: &mut SlotScratch,
        out: &mut AgentPrediction,
    ) {
        let served = view
            .map
            .and_then(|map| self.serve(map, agent, view.stamp_ns, scratch));
        let Some(set) = served else {
            self.fallback.predict(view, agent, &mut (), out);
            return;
        };
        let cv = &self.fallback.cv;
        let calibrated = self.model.calibration.as_ref().map(|c| &c.sigma_m);
        for (mode, m) in out.modes.iter_mut().zip(set.modes()) {
            mode.probability = m.probability;
            mode.route_id = m.path;
            for (k, p) in m.trajectory.iter().enumerate() {
                let t = (k + 1) as f32 * DT_S;
                mode.points[k] = [p.x as f32, p.y as f32];
                // The model's calibrated radius; without a calibration, the CV band.
                mode.sigma[k] = calibrated.map_or(cv.sigma0_m + cv.sigma_per_s * t, |c| c[k]);
            }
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
