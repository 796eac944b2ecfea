//! The modes served for one vehicle from the model, built by the same call in hatnd and in
//! `hatn eval --model` (whose `hatn` column scores mode 0 and `hatn_min3` the best of them).
//!
//! - Mode 0: the EDN toward the SGN's expected goal (node 0's mixture mean) along the scene's
//!   path (the most probable inferred route when serving).
//! - Then one mode per other route candidate of route inference (the same mean goal, EDN input on
//!   that path), with the candidate's probability.
//! - Slots still free: the goal mixture's other components on the scene's path, most probable
//!   first (weight at least [`MIN_COMPONENT_WEIGHT`], mean at least [`MIN_COMPONENT_SPREAD_M`]
//!   from the mixture's), each with the route's probability times its weight, taken from mode 0.
//!
//! Probabilities sum to one. Mode 0 stays first even when a later mode is more probable: it is
//! the expected trajectory of the most probable route, what a planner without mode logic wants.

use std::time::Instant;

use glam::DVec2;
use hatn_types::{MAX_MODES, T_F, T_H};

use super::adapt::VehicleAdaptation;
use super::features::{EDN_IN, EdnInput, SgnInput, decode, edn_input_into, model_inputs_into};
use super::model::LearnedModel;
use super::net::{DecodeRow, Increments, Scratch, SgnOutput, ns_since};
use crate::Trajectory;
use crate::data::TrackPoint;
use crate::frenet::Frenet;
use crate::kinematics::path_follow::{plan, plan_ranked};
use crate::map::{Map, PathId};
use crate::scene::motion::velocity;
use crate::scene::routes::{
    ROUTE_HISTORY, RouteCandidate, RouteInference, RouteObs, observations_into, project_track_into,
};
use crate::scene::{EgoScene, Routing, SemanticGraph};

pub const MIN_COMPONENT_WEIGHT: f32 = 0.05;
pub const MIN_COMPONENT_SPREAD_M: f32 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnedMode {
    pub path: PathId,
    pub probability: f32,
    /// 3 s travelled distance this mode was decoded toward (m).
    pub goal_m: f32,
    pub trajectory: Trajectory,
}

impl Default for LearnedMode {
    fn default() -> Self {
        Self {
            path: 0,
            probability: 0.0,
            goal_m: 0.0,
            trajectory: [DVec2::ZERO; T_F],
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ModeSet {
    pub n: usize,
    pub modes: [LearnedMode; MAX_MODES],
    pub intention: SgnOutput,
    /// Mode 0 as the EDN alone and as the linear fallback alone would serve it, when the
    /// scratch asked for them (`FallbackServing::keep_unblended`) and the model has a fallback.
    pub unblended: Option<[Trajectory; 2]>,
}

impl ModeSet {
    pub fn modes(&self) -> &[LearnedMode] {
        &self.modes[..self.n]
    }
}

/// The ego's situation as the model sees it.
pub struct ModeInputs<'a> {
    pub map: &'a Map,
    /// The scene's path, the current Frenet position on it, and the EDN input on it.
    pub path: PathId,
    pub now: Frenet,
    pub edn: &'a [f32],
    /// The last T_H observations (oldest first), for the EDN input on other paths.
    pub past: &'a [TrackPoint],
    /// Route inference's merged candidates, most probable first (may be empty).
    pub routes: &'a [RouteCandidate],
}

/// One vehicle's online adaptation while its modes are built: every mode is decoded with its
/// adapted output layer, and mode 0 is remembered (with the Jacobian of its first τ steps) for
/// the correction τ frames later.
pub struct Adapting<'a> {
    pub state: &'a mut VehicleAdaptation,
    /// This prediction's perception step (10 Hz frames).
    pub frame: i64,
}

/// Writes the modes of one vehicle (see the module docs) after running the SGN on `sgn_in`.
/// Every mode's EDN input is encoded in one pass and every mode decoded in one pass (rows
/// share each weight load), which gives, bit for bit, what decoding them one by one gives.
pub fn learned_modes(
    model: &LearnedModel,
    sgn_in: &super::features::SgnInput,
    x: &ModeInputs<'_>,
    mut adapt: Option<Adapting<'_>>,
    s: &mut Scratch,
    out: &mut ModeSet,
) {
    let t_sgn = Instant::now();
    model.sgn.forward(sgn_in, s, &mut out.intention);
    let t_edn = Instant::now();
    s.work.sgn_ns += (t_edn - t_sgn).as_nanos() as u64;
    let intention = out.intention;
    let mean = intention.goal_mean_m();
    let p_primary = x
        .routes
        .iter()
        .find(|r| r.path == x.path)
        .map_or(1.0, |r| r.probability as f32);

    // The modes' starts: where each begins (path, position) and which EDN input it decodes
    // from (0: the scene's path; then one per other route candidate).
    const ROW: usize = T_H * EDN_IN;
    let mut histories = [0.0f32; MAX_MODES * ROW];
    histories[..ROW].copy_from_slice(&x.edn[..ROW]);
    let mut encoded = 1;
    let mut starts = [(x.path, x.now, 0usize); MAX_MODES];
    let mut goals = [mean; MAX_MODES];
    out.modes[0].probability = p_primary;
    out.n = 1;
    if p_primary < 1.0 && x.past.len() == T_H {
        for r in x.routes.iter().filter(|r| r.path != x.path) {
            if out.n == MAX_MODES {
                break;
            }
            let line = &x.map.path(r.path).line;
            let mut frenet = [Frenet::default(); T_H];
            project_track_into(line, x.past, &mut frenet);
            let mut edn: EdnInput = [0.0; T_H * EDN_IN];
            if !edn_input_into(line, x.past, &frenet, &mut edn) {
                continue;
            }
            histories[encoded * ROW..(encoded + 1) * ROW].copy_from_slice(&edn[..ROW]);
            starts[out.n] = (r.path, frenet[T_H - 1], encoded);
            out.modes[out.n].probability = r.probability as f32;
            encoded += 1;
            out.n += 1;
        }
    }
    if out.n < MAX_MODES {
        let mut order = [0usize; super::net::MAX_COMPONENTS];
        let k = intention.components;
        for (i, o) in order.iter_mut().enumerate().take(k) {
            *o = i;
        }
        order[..k].sort_by(|&a, &b| intention.pi[b].total_cmp(&intention.pi[a]));
        for &c in &order[..k] {
            if out.n == MAX_MODES {
                break;
            }
            let (pi, mu) = (intention.pi[c], intention.mu_m[c]);
            if pi < MIN_COMPONENT_WEIGHT || (mu - mean).abs() < MIN_COMPONENT_SPREAD_M {
                continue;
            }
            let p = p_primary * pi;
            out.modes[0].probability -= p;
            starts[out.n] = (x.path, x.now, 0);
            goals[out.n] = mu;
            out.modes[out.n].probability = p;
            out.n += 1;
        }
    }
    let n = out.n;

    model
        .edn
        .encode_rows(&histories[..encoded * ROW], encoded, s);
    let mut from = [0usize; MAX_MODES];
    for (f, start) in from.iter_mut().zip(&starts[..n]) {
        *f = start.2;
    }
    s.select_contexts(&from[..n]);
    // Online adaptation: every mode with the vehicle's adapted layer; mode 0's first τ steps
    // differentiated when the corrections do not re-predict them.
    let (theta, adapted_steps, tau) = match adapt.as_ref() {
        Some(a) => (
            Some(a.state.theta()),
            a.state.horizon(),
            if a.state.relinearizes() {
                0
            } else {
                a.state.tau()
            },
        ),
        None => (None, 0, 0),
    };
    let mut rows = [DecodeRow {
        prev: [0.0; 2],
        goal_m: 0.0,
        output: theta,
    }; MAX_MODES];
    for (m, row) in rows[..n].iter_mut().enumerate() {
        let h = starts[m].2 * ROW;
        *row = DecodeRow::of(&histories[h..h + ROW], goals[m], theta);
    }
    let mut inc: [Increments; MAX_MODES] = [[0.0; 2 * T_F]; MAX_MODES];
    model
        .edn
        .decode_rows(&rows[..n], adapted_steps, tau, T_F, s, &mut inc[..n]);
    let prev = rows[0].prev;
    if let Some(a) = adapt.as_mut() {
        let jac = (tau > 0).then_some(&s.jacobian[..]);
        a.state.record(
            a.frame,
            x.path,
            x.now,
            &inc[0],
            jac,
            s.context(),
            prev,
            mean,
        );
    }
    for m in 0..n {
        let (path, now, _) = starts[m];
        let mode = &mut out.modes[m];
        mode.path = path;
        mode.goal_m = goals[m];
        mode.trajectory = decode(&x.map.path(path).line, now, &inc[m]);
    }
    out.unblended = (s.fallback.keep_unblended && model.edn.has_fallback()).then(|| {
        let line = &x.map.path(starts[0].0).line;
        let now = starts[0].1;
        s.unblended.0.map(|inc| decode(line, now, &inc))
    });
    let sum: f32 = out.modes().iter().map(|m| m.probability).sum();
    if sum > 0.0 {
        out.modes[..out.n]
            .iter_mut()
            .for_each(|m| m.probability /= sum);
    }
    s.work.edn_ns += ns_since(t_edn);
}

/// The buffers of [`scene_modes`], kept from one call to the next (hatnd keeps one per track
/// slot): route inference's scratch and the SGN input.
#[derive(Debug, Clone, Default)]
pub struct ModeBuffers {
    pub routes: RouteInference,
    pub sgn: SgnInput,
}

/// The modes of one ego scene and its graph, from its inputs ([`super::features::model_inputs`])
/// and the route candidates inferred from its past: the one call of `hatn eval --model` and of
/// hatnd, with or without online adaptation. `false` when the model cannot take the scene
/// (fewer than T_H observations). Allocates nothing once `buf` and `s` are sized.
#[allow(clippy::too_many_arguments)]
pub fn scene_modes(
    model: &LearnedModel,
    routing: &Routing,
    scene: &EgoScene,
    graph: &SemanticGraph,
    buf: &mut ModeBuffers,
    adapt: Option<Adapting<'_>>,
    s: &mut Scratch,
    out: &mut ModeSet,
) -> bool {
    let t_inputs = Instant::now();
    let (sgn, routes) = (&mut buf.sgn, &mut buf.routes);
    let mut edn: EdnInput = [0.0; T_H * EDN_IN];
    if !model_inputs_into(routing, scene, graph, sgn, &mut edn) {
        return false;
    }
    let track = &routing.rec.tracks[scene.window.track];
    let now = scene.window.current;
    let speed = velocity(track, now).length();
    // hatnd ranked every track's routes this tick already; offline, they are ranked here.
    let plan = match routing.seeded_ranking(scene.window.track, scene.frame) {
        Some(ranked) => plan_ranked(routing.map, ranked, speed),
        None => {
            let mut obs = [RouteObs::default(); ROUTE_HISTORY];
            plan(
                routing.map,
                observations_into(track, now, &mut obs),
                &routing.trail(scene.window.track, scene.frame),
                speed,
                routes,
            )
        }
    };
    let inputs = ModeInputs {
        map: routing.map,
        path: scene.route.path,
        now: scene.route.frenet[now],
        edn: &edn,
        past: &track.points[now + 1 - T_H..=now],
        routes: plan.modes(),
    };
    s.work.inputs_ns += ns_since(t_inputs);
    s.work.vehicles += 1;
    learned_modes(model, sgn, &inputs, adapt, s, out);
    true
}
