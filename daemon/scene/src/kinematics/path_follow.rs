//! Path-following constant speed ("path_cv"): the map-based kinematic predictor the daemon
//! serves with a map, and the `path_cv` column of `hatn eval`, through the same functions.
//!
//! Routes are inferred from the past only ([`crate::scene::routes::RouteInference`]); each
//! merged candidate becomes one mode: the vehicle keeps its current speed (the backward
//! difference of its last two positions, as CV) along that path's centreline from its
//! current Frenet (s, d), with the lateral offset handled by [`Lateral`].

use glam::DVec2;
use hatn_types::{DT_S_F64, MAX_MODES, T_F};

use crate::Trajectory;
use crate::frenet::{Frenet, Polyline};
use crate::map::Map;
use crate::scene::routes::{RouteCandidate, RouteInference, RouteObs, RouteTrail, route_modes};

/// What happens to the lateral offset from the centreline over the horizon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lateral {
    /// Kept as it is now.
    Hold,
    /// Decays exponentially towards the centreline with this time constant, seconds.
    Decay { tau_s: f64 },
}

/// Holding the offset beats decaying it on real traffic (docs/results.md).
pub const DEFAULT_LATERAL: Lateral = Lateral::Hold;

impl Lateral {
    fn offset(self, d0: f64, t: f64) -> f64 {
        match self {
            Lateral::Hold => d0,
            Lateral::Decay { tau_s } if tau_s > 0.0 => d0 * (-t / tau_s).exp(),
            Lateral::Decay { .. } => 0.0,
        }
    }
}

/// Distance the vehicle covers over the horizon at `speed`, metres: how far ahead two paths
/// must agree to give the same trajectory.
pub fn horizon_m(speed: f64) -> f64 {
    speed * T_F as f64 * DT_S_F64
}

/// The route modes of one vehicle: at most [`MAX_MODES`], most probable first, probabilities
/// summing to 1. `n == 0`: no path fits (the caller falls back to CV).
#[derive(Debug, Clone, Copy)]
pub struct PathPlan {
    pub modes: [RouteCandidate; MAX_MODES],
    pub n: usize,
}

impl Default for PathPlan {
    fn default() -> Self {
        Self {
            modes: [RouteCandidate::default(); MAX_MODES],
            n: 0,
        }
    }
}

impl PathPlan {
    pub fn modes(&self) -> &[RouteCandidate] {
        &self.modes[..self.n]
    }

    /// The primary (most probable) mode's trajectory from `now`, or `None` without a mode.
    pub fn primary_trajectory(
        &self,
        map: &Map,
        now: Motion,
        lateral: Lateral,
    ) -> Option<Trajectory> {
        let m = self.modes().first()?;
        let mut out = [DVec2::ZERO; T_F];
        follow_path(&map.path(m.path).line, m.at, now, lateral, &mut out);
        Some(out)
    }
}

/// Infers the routes of a vehicle from `hist` (newest last) and its `trail`, moving at `speed`,
/// and merges them into modes. Allocates nothing (`scratch` is reused).
pub fn plan(
    map: &Map,
    hist: &[RouteObs],
    trail: &RouteTrail,
    speed: f64,
    scratch: &mut RouteInference,
) -> PathPlan {
    let ranked = scratch.infer(map, hist, trail);
    plan_ranked(map, ranked, speed)
}

/// [`plan`] from candidates already ranked (by [`RouteInference::infer`]).
pub fn plan_ranked(map: &Map, ranked: &[RouteCandidate], speed: f64) -> PathPlan {
    let mut out = PathPlan::default();
    out.n = route_modes(map, ranked, horizon_m(speed), &mut out.modes);
    out
}

/// Time constant (seconds) of the hand-over from the vehicle's own motion to the path.
/// A car's heading differs from its path's by a few degrees, so following the path from the
/// first step doubles the 0.3 s error on real traffic; blending constant velocity into the path
/// keeps CV's short-term accuracy and the path's long-term shape. Chosen on the MA training
/// recordings (CHANGELOG.md has the sweep).
pub const CV_BLEND_TAU_S: f64 = 2.0;

/// Where the vehicle is and how it moves now, for the hand-over from CV to the path.
#[derive(Debug, Clone, Copy)]
pub struct Motion {
    pub pos: DVec2,
    pub vel: DVec2,
}

/// Writes the T_F positions of constant `speed` along `line` from `start` into `out`, blended
/// from constant velocity (`now`) into the path with time constant [`CV_BLEND_TAU_S`].
pub fn follow_path(
    line: &Polyline,
    start: Frenet,
    now: Motion,
    lateral: Lateral,
    out: &mut Trajectory,
) {
    let dt = DT_S_F64;
    let speed = now.vel.length();
    let mut f = start;
    for (k, o) in out.iter_mut().enumerate() {
        let t = (k + 1) as f64 * dt;
        // The vehicle covers `speed * dt` at its own offset, which is more or less arc length
        // than on the centreline in a bend (midpoint rule, as ridge_path measures it).
        let d = lateral.offset(start.d, t);
        let half = Frenet {
            s: f.s + 0.5 * speed * dt / line.scale_at(f),
            d: 0.5 * (f.d + d),
        };
        f = Frenet {
            s: f.s + speed * dt / line.scale_at(half),
            d,
        };
        let on_path = line.to_cartesian(f);
        let w = (-t / CV_BLEND_TAU_S).exp();
        *o = (now.pos + now.vel * t) * w + on_path * (1.0 - w);
    }
}

/// The primary (most probable) mode's trajectory, or `None` when no path fits.
pub fn primary_trajectory(
    map: &Map,
    hist: &[RouteObs],
    trail: &RouteTrail,
    now: Motion,
    lateral: Lateral,
    scratch: &mut RouteInference,
) -> Option<Trajectory> {
    plan(map, hist, trail, now.vel.length(), scratch).primary_trajectory(map, now, lateral)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_a_straight_path_at_constant_speed_with_offset_held_or_decayed() {
        let line = Polyline::new(&[DVec2::new(0.0, 0.0), DVec2::new(100.0, 0.0)]).unwrap();
        let start = Frenet { s: 10.0, d: 1.0 };
        let mut out = [DVec2::ZERO; T_F];
        // Moving along the path: the blend with CV changes nothing.
        let now = Motion {
            pos: DVec2::new(10.0, 1.0),
            vel: DVec2::new(5.0, 0.0),
        };
        follow_path(&line, start, now, Lateral::Hold, &mut out);
        assert!((out[T_F - 1] - DVec2::new(25.0, 1.0)).length() < 1e-9);
        follow_path(&line, start, now, Lateral::Decay { tau_s: 1.0 }, &mut out);
        let w = (-3.0 / CV_BLEND_TAU_S).exp();
        let expect = w * 1.0 + (1.0 - w) * (-3.0f64).exp();
        assert!((out[T_F - 1].y - expect).abs() < 1e-9);
    }

    #[test]
    fn starts_like_constant_velocity_and_ends_on_the_path() {
        let line = Polyline::new(&[DVec2::new(0.0, 0.0), DVec2::new(100.0, 0.0)]).unwrap();
        // Heading 0.2 rad off the path.
        let now = Motion {
            pos: DVec2::new(10.0, 0.0),
            vel: DVec2::new(5.0 * 0.2f64.cos(), 5.0 * 0.2f64.sin()),
        };
        let mut out = [DVec2::ZERO; T_F];
        follow_path(
            &line,
            Frenet { s: 10.0, d: 0.0 },
            now,
            Lateral::Hold,
            &mut out,
        );
        let cv_first = now.pos + now.vel * 0.1;
        assert!(out[0].distance(cv_first) < 0.01);
        // After 3 s only exp(-3 / tau) of CV's sideways drift is left; the path has none.
        let cv_drift = 3.0 * now.vel.y;
        let w = (-3.0 / CV_BLEND_TAU_S).exp();
        assert!((out[T_F - 1].y - w * cv_drift).abs() < 1e-9);
        assert!(out[T_F - 1].y < 0.5 * cv_drift);
    }
}
