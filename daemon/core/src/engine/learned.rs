//! The learned predictor served with `hatnd --model`: SGN and EDN for every vehicle with a full
//! history, [`PathCv`] (and its constant-velocity fallback) for the others.
//!
//! Each tick, [`Predictor::prepare`] turns the history rings of this snapshot's agents into a
//! recording that ends now (one contiguous track per agent, frames counted back from the
//! snapshot's stamp), and from it builds every vehicle's scene and semantic graph with the code
//! `hatn eval --route inferred` runs on a recording file, then the model's inputs with
//! [`features::model_inputs`] and its modes with [`learned_modes`] (route candidates from the
//! same route inference). So a replayed recording is served what offline evaluation scores.
//!
//! Statuses: a vehicle served by the model gets `MODEL | ROUTE_INFERRED` (it had T_H contiguous
//! steps, so never `SHORT_HISTORY`). Every other agent is [`PathCv`]'s, with its bits and
//! without `MODEL`: a vehicle seen fewer than T_H contiguous steps, off the map, or with no
//! scene; pedestrians and cyclists.
//!
//! The per-tick recording and scenes allocate; the per-vehicle forward passes reuse one scratch.

use std::sync::Arc;

use hatn_types::{AgentPrediction, DT_S, MAX_AGENTS, MAX_DIA, T_H, status};

use super::path_cv::PathCv;
use super::predictor::{Predictor, TickView};
use super::tracks::TrackedAgent;
use crate::data::{Recording, Track, TrackPoint, Window};
use crate::learned::LearnedModel;
use crate::learned::features::model_inputs;
use crate::learned::modes::{ModeInputs, ModeSet, learned_modes};
use crate::learned::net::Scratch;
use crate::map::Map;
use crate::scene::motion::velocity;
use crate::scene::routes::{RouteInference, observations};
use crate::scene::{Routing, SceneConfig, SemanticGraph, build_scene};

/// Nanoseconds per frame of the online recording (the 10 Hz perception cycle).
const FRAME_NS: f64 = 1e8;
/// Frame number of "now" in the online recording (any base works; positive keeps it readable).
const NOW_FRAME: i64 = 1 << 20;

pub struct HatnPredictor {
    model: Arc<LearnedModel>,
    scene: SceneConfig,
    fallback: PathCv,
    /// Per agent of this tick (index into `TickView::agents`): the model's modes, if it served.
    served: Vec<Option<ModeSet>>,
    scratch: Scratch,
    routes: RouteInference,
}

impl HatnPredictor {
    pub fn new(model: Arc<LearnedModel>, fallback: PathCv) -> Self {
        Self {
            model,
            scene: SceneConfig::default(),
            fallback,
            served: vec![None; MAX_AGENTS],
            scratch: Scratch::default(),
            routes: RouteInference::default(),
        }
    }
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
    fn serve_tick(&mut self, map: &Map, view: &TickView<'_>) {
        let mut rec = Recording {
            name: String::from("online"),
            path: std::path::PathBuf::new(),
            tracks: Vec::with_capacity(view.agents.len()),
        };
        // Recordings are sorted by track id; remember which agent each track is.
        let mut order: Vec<usize> = (0..view.agents.len()).collect();
        order.sort_by_key(|&a| view.track(a).id);
        for &a in &order {
            rec.tracks.push(online_track(view.track(a), view.stamp_ns));
        }
        let mut routing = Routing::inferred(map, &rec);
        for (ti, &agent) in order.iter().enumerate() {
            let track = &rec.tracks[ti];
            let n = track.points.len();
            if !track.kind.is_vehicle() || n < T_H || track.points[n - 1].frame != NOW_FRAME {
                continue;
            }
            let w = Window {
                track: ti,
                current: n - 1,
            };
            let Some(scene) = build_scene(&mut routing, w, &self.scene) else {
                continue;
            };
            let graph = SemanticGraph::from_scene(&scene, &routing);
            let Some((sgn, edn)) = model_inputs(&routing, &scene, &graph) else {
                continue;
            };
            let plan = super::path_follow::plan(
                map,
                &observations(track, w.current),
                velocity(track, w.current).length(),
                &mut self.routes,
            );
            let inputs = ModeInputs {
                map,
                path: scene.route.path,
                now: scene.route.frenet[w.current],
                edn: &edn,
                past: &track.points[n - T_H..],
                routes: plan.modes(),
            };
            let mut modes = ModeSet::default();
            learned_modes(&self.model, &sgn, &inputs, &mut self.scratch, &mut modes);
            self.served[agent] = Some(modes);
        }
    }
}

impl Predictor for HatnPredictor {
    type TrackState = ();

    fn name(&self) -> &'static str {
        "hatn"
    }

    /// The work is in `prepare`; `predict` only copies.
    fn parallel_min_agents(&self) -> usize {
        usize::MAX
    }

    fn prepare(&mut self, view: &TickView<'_>) {
        self.served.iter_mut().for_each(|s| *s = None);
        if self.served.len() < view.agents.len() {
            self.served.resize(view.agents.len(), None);
        }
        if let Some(map) = view.map {
            self.serve_tick(map, view);
        }
    }

    fn predict(
        &self,
        view: &TickView<'_>,
        agent: usize,
        state: &mut (),
        out: &mut AgentPrediction,
    ) {
        let Some(Some(set)) = self.served.get(agent) else {
            self.fallback.predict(view, agent, state, out);
            return;
        };
        let cv = &self.fallback.cv;
        for (mode, m) in out.modes.iter_mut().zip(set.modes()) {
            mode.probability = m.probability;
            mode.route_id = m.path;
            for (k, p) in m.trajectory.iter().enumerate() {
                let t = (k + 1) as f32 * DT_S;
                mode.points[k] = [p.x as f32, p.y as f32];
                // Uncalibrated until online adaptation supplies a filter covariance.
                mode.sigma[k] = cv.sigma0_m + cv.sigma_per_s * t;
            }
        }
        out.num_modes = set.n as u32;
        let intention = &set.intention;
        let n = intention.nodes.min(MAX_DIA);
        out.insertion[..n].copy_from_slice(&intention.insertion[..n]);
        out.num_insertion = n as u32;
        out.goal_distance_m = intention.goal_mean_m();
        out.status |= status::MODEL | status::ROUTE_INFERRED;
    }
}
