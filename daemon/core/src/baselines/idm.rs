//! Intelligent Driver Model (Treiber, Hennecke and Helbing 2000) along the reference path, and
//! the FSM variants of the paper (after Zhang et al. 2017) that also follow vehicles on
//! conflicting paths.
//!
//! The ego moves along its reference path at its current lateral offset; its speed follows IDM.
//! Other vehicles move at constant speed along their own paths. Parameters: [`IdmParams`].
//!
//! - IDM: follows its leader on the same path (the nearest vehicle physically ahead in its lane).
//! - FSM-D / FSM-T: at every step, each vehicle on a conflicting path that has not cleared the
//!   conflict point is mapped onto the ego's path at its own distance to the conflict point
//!   (a virtual vehicle). FSM-D takes the virtual vehicle just ahead of the ego in distance to
//!   the conflict point, FSM-T the one just ahead in time to reach it at constant speed (the
//!   one the ego would follow in a queue merged at the conflict). The ego's acceleration is the
//!   smallest IDM acceleration over that vehicle, its same-path leader, and its next stop line
//!   (a standing obstacle until the ego has stopped at it: speed below 0.5 m/s within 5 m of it,
//!   in the history or during the rollout, as an all-way-stop FSM does).

use hatn_types::{DT_S_F64, T_H};

use super::Trajectory;
use crate::data::Recording;
use crate::frenet::Frenet;
use crate::map::Map;
use crate::scene::EgoScene;
use crate::scene::interaction::along_path;
use crate::scene::motion::velocity;

/// IDM parameters. Defaults: the urban values we were given for the paper's citation (Liebner
/// et al. 2012, whose table we could not read): desired time gap 1.5 s, jam distance 2 m,
/// acceleration 1.5 m/s², comfortable deceleration 2.0 m/s² (Treiber et al. 2000 use 1.67),
/// exponent 4; desired speed the lanelet's speed limit, else 13.9 m/s (50 km/h).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdmParams {
    pub default_v0: f64,
    pub time_gap_s: f64,
    pub jam_m: f64,
    pub accel: f64,
    pub decel: f64,
    pub delta: f64,
    /// Physical braking limit, m/s² (IDM itself is unbounded at tiny gaps).
    pub max_brake: f64,
}

impl Default for IdmParams {
    fn default() -> Self {
        Self {
            default_v0: 13.9,
            time_gap_s: 1.5,
            jam_m: 2.0,
            accel: 1.5,
            decel: 2.0,
            delta: 4.0,
            max_brake: 9.0,
        }
    }
}

impl IdmParams {
    /// IDM acceleration at speed `v` with desired speed `v0`, behind an obstacle `gap` metres
    /// ahead (bumper to bumper) moving at `v_lead`, or on a free road.
    pub fn accel(&self, v: f64, v0: f64, obstacle: Option<(f64, f64)>) -> f64 {
        let free = 1.0 - (v / v0.max(0.1)).powf(self.delta);
        let interaction = obstacle.map_or(0.0, |(gap, v_lead)| {
            let dv = v - v_lead;
            let s_star = self.jam_m
                + (v * self.time_gap_s + v * dv / (2.0 * (self.accel * self.decel).sqrt()))
                    .max(0.0);
            (s_star / gap.max(0.1)).powi(2)
        });
        (self.accel * (free - interaction)).max(-self.max_brake)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FsmRule {
    /// Closest front car by distance to the conflict point.
    Distance,
    /// Closest front car by time to the conflict point.
    Time,
}

/// IDM following the same-path leader only.
pub fn idm(map: &Map, rec: &Recording, scene: &EgoScene, p: &IdmParams) -> Trajectory {
    rollout(map, rec, scene, p, None)
}

/// FSM-D or FSM-T (see the module docs).
pub fn fsm(
    map: &Map,
    rec: &Recording,
    scene: &EgoScene,
    p: &IdmParams,
    rule: FsmRule,
) -> Trajectory {
    rollout(map, rec, scene, p, Some(rule))
}

fn rollout(
    map: &Map,
    rec: &Recording,
    scene: &EgoScene,
    p: &IdmParams,
    rule: Option<FsmRule>,
) -> Trajectory {
    let path = map.path(scene.route.path);
    let track = &rec.tracks[scene.window.track];
    let now = &track.points[scene.window.current];
    let f_now = scene.route.frenet[scene.window.current];
    let (speed, _) = along_path(
        map,
        scene.route.path,
        f_now,
        velocity(track, scene.window.current),
        now.yaw,
    );
    let half = scene.length / 2.0;
    let v0_at = |s: f64| {
        if path.lanelets.is_empty() {
            return p.default_v0;
        }
        map.lanelets
            .get(path.lanelet_at(s))
            .and_then(|l| l.speed_limit_mps)
            .unwrap_or(p.default_v0)
    };

    // Stop line (FSM only): cleared once the ego has stood near it.
    let mut stop_line = rule.and_then(|_| path.next_stop_line(f_now.s + half));
    if let Some(stop) = stop_line {
        let first = (scene.window.current + 1).saturating_sub(T_H);
        let stood = (first..=scene.window.current).any(|i| {
            let q = &track.points[i];
            let f = scene.route.frenet[i];
            let (v, _) = along_path(map, scene.route.path, f, velocity(track, i), q.yaw);
            stopped_at(v, stop - (f.s + half))
        });
        if stood {
            stop_line = None;
        }
    }

    let leader = scene
        .leader
        .as_ref()
        .map(|l| (l.s_now() - l.length / 2.0, l.speed_now().max(0.0)));
    let (mut s, mut v) = (f_now.s, speed.max(0.0));
    let mut out = [now.pos; hatn_types::T_F];
    for (k, slot) in out.iter_mut().enumerate() {
        let t = k as f64 * DT_S_F64;
        let mut acc = p.accel(
            v,
            v0_at(s),
            leader.map(|(rear, vl)| (rear + vl * t - (s + half), vl)),
        );
        if let Some(stop) = stop_line {
            let gap = stop - (s + half);
            if stopped_at(v, gap) {
                stop_line = None;
            } else if gap > 0.0 {
                acc = acc.min(p.accel(v, v0_at(s), Some((gap, 0.0))));
            }
        }
        if let Some(rule) = rule
            && let Some(obstacle) = virtual_leader(scene, s, v, t, rule)
        {
            acc = acc.min(p.accel(v, v0_at(s), Some(obstacle)));
        }
        let v_next = (v + acc * DT_S_F64).max(0.0);
        s += 0.5 * (v + v_next) * DT_S_F64;
        v = v_next;
        *slot = path.line.to_cartesian(Frenet { s, d: f_now.d });
    }
    out
}

fn stopped_at(speed: f64, gap: f64) -> bool {
    speed < 0.5 && (-1.0..=5.0).contains(&gap)
}

/// The conflicting vehicle the FSM follows at time `t` into the rollout, as (gap, speed) on
/// the ego's path.
fn virtual_leader(scene: &EgoScene, s: f64, v: f64, t: f64, rule: FsmRule) -> Option<(f64, f64)> {
    let half = scene.length / 2.0;
    let mut best: Option<(f64, f64, f64)> = None; // (key, gap, speed)
    for c in &scene.conflicts {
        let d_ego = c.s_ego - s;
        if d_ego <= 0.0 {
            continue;
        }
        let t_ego = d_ego / v.max(0.1);
        for o in &c.vehicles {
            let vo = o.speed_now.max(0.0);
            let dist = o.dist_now - vo * t;
            if dist + o.length / 2.0 < 0.0 {
                continue; // its rear has cleared the conflict point
            }
            let gap = d_ego - dist - half - o.length / 2.0;
            let key = match rule {
                FsmRule::Distance if dist < d_ego => d_ego - dist,
                FsmRule::Time => {
                    let t_o = dist.max(0.0) / vo.max(0.1);
                    if t_o >= t_ego {
                        continue;
                    }
                    t_ego - t_o
                }
                FsmRule::Distance => continue,
            };
            if best.is_none_or(|(k, _, _)| key < k) {
                best = Some((key, gap, vo));
            }
        }
    }
    best.map(|(_, gap, vo)| (gap, vo))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_road_accelerates_to_desired_speed() {
        let p = IdmParams::default();
        assert!((p.accel(0.0, 10.0, None) - p.accel).abs() < 1e-12);
        assert!(p.accel(10.0, 10.0, None).abs() < 1e-12);
        assert!(p.accel(12.0, 10.0, None) < 0.0);
    }

    #[test]
    fn standing_obstacle_at_jam_distance_is_equilibrium() {
        let p = IdmParams::default();
        assert!(p.accel(0.0, 10.0, Some((p.jam_m, 0.0))).abs() < 1e-12);
        assert!(p.accel(5.0, 10.0, Some((5.0, 0.0))) < -p.decel);
    }
}
