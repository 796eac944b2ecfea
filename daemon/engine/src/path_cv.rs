//! The route-aware kinematic predictor served with a map: one mode per inferred path.
//!
//! In [`Predictor::predict`] (on either of the tick's two threads) each vehicle's routes are
//! inferred from its history ring with the same code `hatn eval --route inferred` uses
//! ([`crate::scene::routes`]), merged into at most `MAX_MODES` modes, and each mode written with
//! [`crate::kinematics::path_follow::follow_path`], the function `hatn eval`'s `path_cv` column
//! scores. Statuses:
//! - a mode along a path: `ROUTE_INFERRED` (no `KINEMATIC_FALLBACK`: it uses the map; no
//!   `MODEL`: nothing is learned), plus `SHORT_HISTORY` under `T_H` points;
//! - a vehicle no path fits (off the lanelets and the fallback corridor, or facing the wrong
//!   way): CV with `OFF_MAP | KINEMATIC_FALLBACK`;
//! - not a vehicle: CV with `NOT_VEHICLE | KINEMATIC_FALLBACK`;
//! - a vehicle seen once: CV with `SHORT_HISTORY | KINEMATIC_FALLBACK`.

use glam::DVec2;
use hatn_types::{AgentPrediction, DT_S, T_F, T_H, status};

use super::predictor::{ConstantVelocity, Predictor, TickView};
use super::tracks::TrackedAgent;
use crate::kinematics::path_follow::{
    DEFAULT_LATERAL, Lateral, Motion, PathPlan, follow_path, plan,
};
use crate::map::Map;
use crate::scene::routes::{ROUTE_HISTORY, RouteInference, RouteObs};

/// Oldest history point route inference looks at: the `ROUTE_HISTORY` steps of a 10 Hz track
/// (with half a step of slack), so a track with gaps is judged on its recent past only.
const MAX_OBS_AGE_NS: u64 = ROUTE_HISTORY as u64 * 100_000_000 - 50_000_000;

/// What route inference decided for one vehicle this tick.
#[derive(Debug, Clone, Copy, Default)]
struct SlotPlan {
    speed: f64,
    /// Current position and velocity, where every mode starts (blended from CV into its path).
    now: Option<Motion>,
    /// `plan.n == 0`: constant velocity with these extra status bits.
    fallback_status: u32,
    plan: PathPlan,
}

/// Constant speed along each path inferred from the past (see the module docs).
#[derive(Debug, Clone)]
pub struct PathCv {
    /// Velocity source and uncertainty band (shared with the fallback).
    pub cv: ConstantVelocity,
    pub lateral: Lateral,
}

impl Default for PathCv {
    fn default() -> Self {
        Self::new(ConstantVelocity::default(), DEFAULT_LATERAL)
    }
}

impl PathCv {
    pub fn new(cv: ConstantVelocity, lateral: Lateral) -> Self {
        Self { cv, lateral }
    }

    /// Infers `track`'s routes from its history ring. The scratch is a few hundred bytes of
    /// fixed arrays on the stack, so this runs on whichever thread predicts the vehicle.
    fn plan(&self, map: &Map, track: &TrackedAgent) -> SlotPlan {
        let mut p = SlotPlan::default();
        // Non-vehicles and single points get plain CV, whose own bits say why.
        if !track.agent_kind().is_vehicle() || track.history.len() < 2 {
            return p;
        }
        let (Some((_, vel)), Some(now)) = (self.cv.motion(track), track.history.latest()) else {
            return p;
        };
        let mut obs = [RouteObs::default(); ROUTE_HISTORY];
        let n = track
            .history
            .iter_back()
            .take(ROUTE_HISTORY)
            .take_while(|h| now.stamp_ns.saturating_sub(h.stamp_ns) <= MAX_OBS_AGE_NS)
            .count();
        for (k, h) in track.history.iter_back().take(n).enumerate() {
            obs[n - 1 - k] = RouteObs {
                t_s: -((now.stamp_ns - h.stamp_ns) as f64 / 1e9),
                pos: h.pos,
                yaw: h.yaw,
            };
        }
        p.speed = vel.length();
        p.now = Some(Motion { pos: now.pos, vel });
        p.plan = plan(
            map,
            &obs[..n],
            track.history.trail(),
            p.speed,
            &mut RouteInference::default(),
        );
        if p.plan.n == 0 {
            p.fallback_status = status::OFF_MAP;
        }
        p
    }
}

impl Predictor for PathCv {
    type TrackState = ();

    fn name(&self) -> &'static str {
        "path-cv"
    }

    fn predict(&self, view: &TickView<'_>, agent: usize, _: &mut (), out: &mut AgentPrediction) {
        let track = view.track(agent);
        let sp = view.map.map(|map| self.plan(map, track));
        let (Some(map), Some(sp), Some(now)) = (
            view.map,
            sp.filter(|sp| sp.plan.n > 0),
            sp.and_then(|sp| sp.now),
        ) else {
            self.cv.predict_track(track, out);
            if let Some(sp) = sp {
                out.status |= sp.fallback_status;
            }
            return;
        };
        let mut traj = [DVec2::ZERO; T_F];
        for (mode, c) in out.modes.iter_mut().zip(sp.plan.modes()) {
            follow_path(&map.path(c.path).line, c.at, now, self.lateral, &mut traj);
            mode.probability = c.probability as f32;
            mode.route_id = c.path;
            for (k, p) in traj.iter().enumerate() {
                let t = (k + 1) as f32 * DT_S;
                mode.points[k] = [p.x as f32, p.y as f32];
                mode.sigma[k] = self.cv.sigma0_m + self.cv.sigma_per_s * t;
            }
        }
        out.num_modes = sp.plan.n as u32;
        out.num_insertion = 0;
        out.goal_distance_m = (sp.speed * T_F as f64 * f64::from(DT_S)) as f32;
        out.status |= status::ROUTE_INFERRED;
        if track.history.len() < T_H {
            out.status |= status::SHORT_HISTORY;
        }
    }
}
