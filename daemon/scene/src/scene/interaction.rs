//! An ego's situation at time t: its path, its leader, and the active conflicts with the
//! vehicles approaching each of them (see the module docs of [`crate::scene`]).

use glam::DVec2;
use hatn_types::T_H;

use super::SceneConfig;
use super::motion::velocity;
use super::routes::{Routing, TrackPath};
use crate::data::{Track, Window};
use crate::frenet::{Frenet, wrap_angle};
use crate::map::{Map, PathId};

/// Heading difference within which two conflicting paths count as one lane at a conflict.
const SAME_LANE_HEADING_RAD: f64 = 0.35;

/// The nearest vehicle ahead physically on the ego's path at time t.
#[derive(Debug, Clone)]
pub struct Leader {
    pub track: usize,
    pub length: f64,
    /// Its centre's arc length on the ego's path over the history (oldest first); `None` where
    /// it was not observed or not on the ego's path.
    pub s_hist: [Option<f64>; T_H],
    /// Its speed along the ego's path over the history.
    pub speed_hist: [f64; T_H],
    /// Its heading relative to the ego's path over the history.
    pub heading_hist: [f64; T_H],
}

impl Leader {
    pub fn s_now(&self) -> f64 {
        self.s_hist[T_H - 1].unwrap_or(f64::NAN)
    }

    pub fn speed_now(&self) -> f64 {
        self.speed_hist[T_H - 1]
    }
}

/// A vehicle approaching (or just past) an active conflict on its own path.
#[derive(Debug, Clone)]
pub struct ConflictVehicle {
    pub track: usize,
    pub route: TrackPath,
    /// The conflict's arc length on this vehicle's path.
    pub sigma: f64,
    pub length: f64,
    /// Distance of its centre to the conflict point at time t (positive before it).
    pub dist_now: f64,
    /// Its speed along its path at time t.
    pub speed_now: f64,
}

/// A conflict of the ego's path with one lane of other traffic.
#[derive(Debug, Clone)]
pub struct ActiveConflict {
    /// Arc length of the conflict on the ego's path.
    pub s_ego: f64,
    pub position: DVec2,
    /// The other paths through this conflict (one lane), each with its conflict arc length.
    pub paths: Vec<(PathId, f64)>,
    /// Vehicles on those paths near the conflict, nearest to it (smallest distance) first.
    pub vehicles: Vec<ConflictVehicle>,
}

impl ActiveConflict {
    /// The path used for the static boundaries (the first one) and its conflict arc length.
    pub fn representative(&self) -> (PathId, f64) {
        self.paths[0]
    }
}

/// Everything about one ego at one time that the graph and the map-based baselines need.
#[derive(Debug, Clone)]
pub struct EgoScene {
    pub window: Window,
    pub frame: i64,
    pub route: TrackPath,
    pub length: f64,
    pub leader: Option<Leader>,
    /// Sorted by `s_ego`.
    pub conflicts: Vec<ActiveConflict>,
}

impl EgoScene {
    pub fn s_now(&self) -> f64 {
        self.route.frenet[self.window.current].s
    }

    /// The conflict that decides the insertion label: the first one the ego has not reached
    /// yet, else the last one it just passed.
    pub fn decisive(&self) -> Option<usize> {
        let s = self.s_now();
        self.conflicts
            .iter()
            .position(|c| c.s_ego > s)
            .or_else(|| self.conflicts.len().checked_sub(1))
    }
}

/// Speed along the path and heading relative to it of one observation at Frenet `f`.
///
/// The heading is taken modulo pi, in (-pi/2, pi/2]: vehicles follow their path forwards, and
/// some INTERACTION tracks carry `psi_rad` flipped by pi throughout (MA 012 track 86 drives
/// south with psi 1.5), which would otherwise read as a car turned round on its path.
pub fn along_path(map: &Map, path: PathId, f: Frenet, vel: DVec2, yaw: f64) -> (f64, f64) {
    let (t, heading) = map.path(path).line.tangent_and_heading_at(f.s);
    (vel.dot(t), heading_on_path(yaw - heading))
}

/// An angle relative to the path, folded into (-pi/2, pi/2] (see [`along_path`]).
pub fn heading_on_path(relative: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    let a = wrap_angle(relative);
    if a > FRAC_PI_2 {
        a - PI
    } else if a <= -FRAC_PI_2 {
        a + PI
    } else {
        a
    }
}

/// Builds the ego's scene at its window's current time; `None` when the ego has no route.
pub fn build_scene(routing: &mut Routing, window: Window, cfg: &SceneConfig) -> Option<EgoScene> {
    build_scene_with(routing, window, cfg, &mut SceneBuffers::default())
}

/// The buffers of [`build_scene_with`], kept between scenes so that building one allocates
/// nothing once they have grown to the largest scene seen.
#[derive(Debug, Default)]
pub struct SceneBuffers {
    others: Vec<usize>,
    raw: Vec<(f64, PathId, f64, DVec2)>,
    /// The conflicts vector of the next scene (empty)...
    conflicts: Vec<ActiveConflict>,
    /// ...and conflicts of earlier scenes, emptied, whose vectors the next ones reuse...
    spare: Vec<ActiveConflict>,
    /// ...each with room for the most paths and vehicles one conflict has had (rounded up to a
    /// power of two): spares are drawn in no particular order, so each grown only when it
    /// overflowed would go on growing long after warm-up.
    room: (usize, usize),
}

impl SceneBuffers {
    /// Buffers for any scene of `agents` agents on `map`: a scene's conflicts are some of its
    /// path's, so there is a spare for each conflict of the path with the most.
    pub fn for_map(map: &Map, agents: usize) -> Self {
        // Paths and vehicles at one conflict: a few (the room grows to what scenes need).
        const ROOM: usize = 8;
        let conflicts = map
            .conflicts_by_path
            .iter()
            .map(Vec::len)
            .max()
            .unwrap_or(0);
        let mut spare = Vec::with_capacity(conflicts);
        spare.extend((0..conflicts).map(|_| ActiveConflict {
            s_ego: 0.0,
            position: DVec2::ZERO,
            paths: Vec::with_capacity(ROOM),
            vehicles: Vec::with_capacity(ROOM),
        }));
        Self {
            others: Vec::with_capacity(agents),
            raw: Vec::with_capacity(conflicts),
            conflicts: Vec::with_capacity(conflicts),
            spare,
            room: (ROOM, ROOM),
        }
    }

    /// Takes back a scene's vectors (and drops its share of the routes) for the next scene.
    pub fn recycle(&mut self, scene: EgoScene) {
        let mut conflicts = scene.conflicts;
        for c in conflicts.drain(..) {
            self.put_spare(c);
        }
        if conflicts.capacity() > self.conflicts.capacity() {
            self.conflicts = conflicts;
        }
    }

    /// Empties `c` into the spares, with [`SceneBuffers::room`].
    fn put_spare(&mut self, mut c: ActiveConflict) {
        c.paths.clear();
        c.vehicles.clear();
        c.paths.reserve(self.room.0);
        c.vehicles.reserve(self.room.1);
        self.spare.push(c);
    }

    /// A conflict with empty vectors: a spare one where there is one.
    fn conflict(&mut self, s_ego: f64, position: DVec2) -> ActiveConflict {
        let mut c = self.spare.pop().unwrap_or_else(|| ActiveConflict {
            s_ego,
            position,
            paths: Vec::with_capacity(self.room.0),
            vehicles: Vec::with_capacity(self.room.1),
        });
        c.s_ego = s_ego;
        c.position = position;
        c
    }

    /// Raises the room to fit every conflict of `groups`, and every spare to the room.
    fn fit(&mut self, groups: &[ActiveConflict]) {
        let most = |f: fn(&ActiveConflict) -> usize| {
            groups.iter().map(f).max().unwrap_or(0).next_power_of_two()
        };
        let room = (
            self.room.0.max(most(|c| c.paths.len())),
            self.room.1.max(most(|c| c.vehicles.len())),
        );
        if room != self.room {
            self.room = room;
            for c in &mut self.spare {
                c.paths.reserve(room.0);
                c.vehicles.reserve(room.1);
            }
        }
    }
}

/// [`build_scene`] with reusable buffers: the one implementation, offline and in the daemon
/// (which gives the scene back with [`SceneBuffers::recycle`]).
pub fn build_scene_with(
    routing: &mut Routing,
    window: Window,
    cfg: &SceneConfig,
    buf: &mut SceneBuffers,
) -> Option<EgoScene> {
    let map = routing.map;
    let rec = routing.rec;
    let ego = rec.tracks.get(window.track)?;
    let now = ego.points.get(window.current)?;
    let frame = now.frame;
    let route = routing.route(window.track, frame)?;
    let ego_f = *route.frenet.get(window.current)?;
    let (ego_speed, _) = along_path(
        map,
        route.path,
        ego_f,
        velocity(ego, window.current),
        now.yaw,
    );
    let ego_line = &map.path(route.path).line;

    let others = &mut buf.others;
    others.clear();
    others.extend(
        rec.at_frame(frame)
            .map(|(i, _)| i)
            .filter(|&i| i != window.track),
    );

    // Leader: nearest vehicle ahead whose position lies in the ego's lane.
    let mut leader: Option<(f64, usize)> = None;
    for &i in others.iter() {
        let Some(p) = rec.tracks[i].at_frame(frame) else {
            continue;
        };
        // Only a vehicle within the lane can lead: the projection skips the rest of the path.
        let lane = cfg.lane_half_width_m;
        let Some(f) = ego_line.project_near_within(p.pos, ego_f.s, ego_f.s + 150.0, lane) else {
            continue;
        };
        let heading = wrap_angle(p.yaw - ego_line.heading_at(f.s));
        if f.s > ego_f.s
            && f.d.abs() < cfg.lane_half_width_m
            && heading.abs() < cfg.lane_heading_rad
            && leader.is_none_or(|(s, _)| f.s < s)
        {
            leader = Some((f.s, i));
        }
    }
    let leader =
        leader.map(|(s_now, i)| leader_history(map, route.path, &rec.tracks[i], i, frame, s_now));

    // Conflicts ahead (or just passed), near enough to the ego, grouped by lane.
    let ego_reach = cfg.near_m.max(cfg.near_s * ego_speed.max(0.0));
    let raw = &mut buf.raw;
    raw.clear();
    raw.extend(
        map.conflicts_on(route.path)
            .filter(|c| {
                let ahead = c.s_self - ego_f.s;
                ahead > -cfg.ego_passed_m && ahead <= ego_reach
            })
            .map(|c| (c.s_self, c.other, c.s_other, c.point.position)),
    );
    raw.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Empty: `recycle` empties the vector it keeps.
    let mut groups = std::mem::take(&mut buf.conflicts);
    for i in 0..buf.raw.len() {
        let (s_self, other, s_other, position) = buf.raw[i];
        let heading = map.path(other).line.heading_at(s_other);
        let joined = groups.iter_mut().find(|g| {
            let (rp, rs) = g.representative();
            (g.s_ego - s_self).abs() < cfg.merge_conflicts_m
                && wrap_angle(map.path(rp).line.heading_at(rs) - heading).abs()
                    < SAME_LANE_HEADING_RAD
        });
        match joined {
            Some(g) => {
                if !g.paths.iter().any(|&(p, _)| p == other) {
                    g.paths.push((other, s_other));
                }
            }
            None => {
                let mut g = buf.conflict(s_self, position);
                g.paths.push((other, s_other));
                groups.push(g);
            }
        }
    }

    if !groups.is_empty() {
        for &i in buf.others.iter() {
            let Some(r) = routing.route(i, frame) else {
                continue;
            };
            let t = &rec.tracks[i];
            let idx = (frame - t.first_frame()) as usize;
            let f = r.frenet[idx];
            let p = &t.points[idx];
            let (speed, _) = along_path(map, r.path, f, velocity(t, idx), p.yaw);
            for g in groups.iter_mut() {
                let Some(&(_, sigma)) = g.paths.iter().find(|(pid, _)| *pid == r.path) else {
                    continue;
                };
                let dist = sigma - f.s;
                let near = dist <= cfg.near_m || (dist > 0.0 && dist <= cfg.near_s * speed);
                if dist >= -cfg.other_passed_m && near {
                    g.vehicles.push(ConflictVehicle {
                        track: i,
                        route: r.clone(),
                        sigma,
                        length: t.length,
                        dist_now: dist,
                        speed_now: speed,
                    });
                }
            }
        }
    }
    buf.fit(&groups);
    // Conflicts without vehicles are dropped (in order, as `retain` would), their vectors kept.
    let mut i = 0;
    while i < groups.len() {
        if groups[i].vehicles.is_empty() {
            buf.put_spare(groups.remove(i));
        } else {
            i += 1;
        }
    }
    for g in &mut groups {
        g.vehicles.sort_by(|a, b| {
            a.dist_now
                .total_cmp(&b.dist_now)
                .then(a.track.cmp(&b.track))
        });
    }

    Some(EgoScene {
        window,
        frame,
        route,
        length: ego.length,
        leader,
        conflicts: groups,
    })
}

fn leader_history(
    map: &Map,
    ego_path: PathId,
    track: &Track,
    index: usize,
    frame: i64,
    s_now: f64,
) -> Leader {
    let line = &map.path(ego_path).line;
    let mut s_hist = [None; T_H];
    let mut speed_hist = [0.0; T_H];
    let mut heading_hist = [0.0; T_H];
    // Walk backwards from now, each projection searched near the later one.
    let mut s_next = s_now;
    for k in (0..T_H).rev() {
        let f_frame = frame - (T_H - 1 - k) as i64;
        let Some(p) = track.at_frame(f_frame) else {
            break;
        };
        let f = if k == T_H - 1 {
            line.project_near(p.pos, s_now - 0.5, s_now + 0.5)
        } else {
            line.project_near(p.pos, s_next - 5.0, s_next + 1.0)
        };
        s_next = f.s;
        s_hist[k] = Some(f.s);
        let idx = (f_frame - track.first_frame()) as usize;
        speed_hist[k] = velocity(track, idx).dot(line.tangent_at(f.s));
        heading_hist[k] = wrap_angle(p.yaw - line.heading_at(f.s));
    }
    Leader {
        track: index,
        length: track.length,
        s_hist,
        speed_hist,
        heading_hist,
    }
}
