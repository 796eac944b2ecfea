//! Offline assignment of a whole track to the reference path it follows.
//!
//! Candidates are the paths through a lanelet holding the track's first on-map point or its
//! last on-map point (tracks start and end near the map's edge, sometimes just outside it, or
//! already inside the junction, and some change lanes on the approach), plus every path
//! passing within a few metres of both ends. Each candidate is scored by projecting the track
//! point by point, each projection searched only in a window around the previous arc length,
//! so a path that passes near itself (a roundabout) cannot alias. The score is the mean |d|,
//! plus a penalty on the heading error and on the share of points outside the path's
//! lanelets. A path is accepted only if the arc length advances with the distance driven and
//! the track stays within the path's extent.
//!
//! Several lanelets of the real maps are 7-9 m wide (two lanes, or a lane with a shoulder,
//! drawn as one lanelet), and cars there drive 1.5-2.5 m off the centreline. So a fit is
//! accepted either when its mean |d| is small, or when the track stays inside the path's
//! lanelets with a mean |d| a lane width allows.
//!
//! Where the route itself is certain, because exactly one path runs through both the first and
//! the last on-map lanelet of the track, a looser fit is accepted still: the real maps lack a
//! few slip lanes that cars take (the roundabout's right-turn bypass), and such a car still
//! drives that path's route.
//!
//! Headings are taken from the velocity where the car moves (a few recorded tracks have
//! `psi_rad` flipped by pi throughout) and carried over its stops; from `psi_rad` only for a
//! car that never moves.
//!
//! A vehicle that never moves is assigned to a path through the lanelet it stands in whose
//! direction agrees with its heading.

use glam::DVec2;

use super::Track;
use crate::frenet::{Frenet, wrap_angle};
use crate::map::{LaneletIdx, Map, PathId, ReferencePath, point_in_polygon};

/// The reference path a track follows and the track in that path's Frenet frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    pub path: PathId,
    /// Mean |d| over the track's points, metres.
    pub mean_abs_d: f64,
    /// Mean |heading - path heading| over the track's points, radians.
    pub mean_heading_err: f64,
    /// Share of the track's points (among those projecting within the path's extent) that lie
    /// outside the path's lanelets.
    pub outside_fraction: f64,
    /// One per track point.
    pub frenet: Vec<Frenet>,
}

/// Thresholds of the assignment.
#[derive(Debug, Clone, Copy)]
pub struct AssignOptions {
    /// A fit with this mean |d| or less is accepted wherever the track runs.
    pub max_mean_abs_d: f64,
    /// A fit that stays inside the path's lanelets is accepted up to this mean |d|.
    pub max_mean_abs_d_inside: f64,
    /// "Stays inside": at most this share of points outside the path's lanelets.
    pub max_outside_fraction: f64,
    /// A fit of the only path through both end lanelets is accepted up to this mean |d|.
    pub max_mean_abs_d_route: f64,
    /// A path whose mean heading error exceeds this (radians) does not fit.
    pub max_mean_heading_err: f64,
    /// Metres of score per radian of mean heading error, when ranking candidates.
    pub heading_weight: f64,
    /// Metres of score for a track entirely outside the path's lanelets, when ranking.
    pub outside_weight: f64,
    /// Below this total displacement (metres) a track counts as parked.
    pub parked_displacement_m: f64,
    /// How far (metres) beyond either end of a path a point may project and still count as
    /// covered; tracks often start a little before the first lanelet.
    pub end_margin_m: f64,
    /// Fraction of a track's points that must be covered by the path.
    pub min_covered: f64,
    /// Also candidates: paths passing within this distance (metres) of both ends.
    pub nearby_m: f64,
}

impl Default for AssignOptions {
    fn default() -> Self {
        Self {
            max_mean_abs_d: 2.0,
            max_mean_abs_d_inside: 3.0,
            max_outside_fraction: 0.1,
            max_mean_abs_d_route: 3.5,
            max_mean_heading_err: 0.5,
            heading_weight: 2.0,
            outside_weight: 2.0,
            parked_displacement_m: 1.0,
            end_margin_m: 10.0,
            min_covered: 0.9,
            nearby_m: 6.0,
        }
    }
}

/// Assigns tracks of one map; keeps the lanelet polygons so containment tests are cheap.
#[derive(Debug, Clone)]
pub struct Assigner<'m> {
    map: &'m Map,
    opts: AssignOptions,
    polygons: Vec<Vec<DVec2>>,
}

/// The path `track` follows on `map`, or `None` where no path fits (see the module docs).
/// For many tracks, build one [`Assigner`] instead.
pub fn assign(map: &Map, track: &Track, opts: &AssignOptions) -> Option<Assignment> {
    Assigner::new(map, *opts).assign(track)
}

impl<'m> Assigner<'m> {
    pub fn new(map: &'m Map, opts: AssignOptions) -> Self {
        Self {
            map,
            opts,
            polygons: map.lanelets.iter().map(|l| l.polygon()).collect(),
        }
    }

    pub fn options(&self) -> &AssignOptions {
        &self.opts
    }

    fn in_lanelet(&self, l: LaneletIdx, p: DVec2) -> bool {
        let ll = &self.map.lanelets[l];
        p.x >= ll.min.x
            && p.y >= ll.min.y
            && p.x <= ll.max.x
            && p.y <= ll.max.y
            && point_in_polygon(p, &self.polygons[l])
    }

    fn lanelets_at(&self, p: DVec2) -> impl Iterator<Item = LaneletIdx> + '_ {
        (0..self.map.lanelets.len()).filter(move |&l| self.in_lanelet(l, p))
    }

    fn paths_at(&self, p: DVec2) -> Vec<PathId> {
        let mut v: Vec<PathId> = self
            .lanelets_at(p)
            .flat_map(|l| self.map.paths_by_lanelet[l].iter().copied())
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    /// The path `track` follows, or `None` where no path fits.
    pub fn assign(&self, track: &Track) -> Option<Assignment> {
        let pts = &track.points;
        let (first, last) = (pts.first()?, pts.last()?);
        let opts = &self.opts;
        if first.pos.distance(last.pos) < opts.parked_displacement_m
            && path_length(track) < 2.0 * opts.parked_displacement_m
        {
            return self.assign_parked(track);
        }
        let score = |a: &Assignment| {
            a.mean_abs_d
                + opts.heading_weight * a.mean_heading_err
                + opts.outside_weight * a.outside_fraction
        };
        let headings = motion_headings(track);
        let (candidates, certain) = self.candidates(track);
        let on_certain_route = |path: &ReferencePath| {
            certain.is_some_and(|c| self.map.path(c).lanelets == path.lanelets)
        };
        candidates
            .into_iter()
            .filter_map(|id| {
                let path = self.map.path(id);
                let start = self.start_range(path, first.pos);
                self.fit(path, track, &headings, start, on_certain_route(path))
            })
            .min_by(|a, b| score(a).total_cmp(&score(b)))
    }

    /// Paths through a lanelet at the first or the last on-map point, and paths near both
    /// ends; and the route, if exactly one path runs through both end lanelets.
    fn candidates(&self, track: &Track) -> (Vec<PathId>, Option<PathId>) {
        let pts = &track.points;
        // The first (last) point that lies on some path's lanelet, scanning inward from the end.
        let start = pts
            .iter()
            .map(|p| self.paths_at(p.pos))
            .find(|v| !v.is_empty());
        let end = pts
            .iter()
            .rev()
            .map(|p| self.paths_at(p.pos))
            .find(|v| !v.is_empty());
        // The lanes of a two-lane path are one route: they share its lanelets.
        let certain = match (&start, &end) {
            (Some(a), Some(b)) => {
                let mut both = a.iter().filter(|p| b.binary_search(p).is_ok());
                let first = both.next().copied();
                let lanelets = |id: PathId| &self.map.path(id).lanelets;
                match first {
                    Some(only) if both.all(|&p| lanelets(p) == lanelets(only)) => Some(only),
                    _ => None,
                }
            }
            _ => None,
        };
        let mut ids: Vec<PathId> = start.into_iter().chain(end).flatten().collect();
        let (a, b) = (pts[0].pos, pts[pts.len() - 1].pos);
        let near = |p: &ReferencePath, q: DVec2| p.line.project(q).d.abs() < self.opts.nearby_m;
        ids.extend(
            self.map
                .reference_paths
                .iter()
                .filter(|p| near(p, a) && near(p, b))
                .map(|p| p.id),
        );
        ids.sort_unstable();
        ids.dedup();
        (ids, certain)
    }

    /// Arc-length interval of `path` where `p` can lie: around the path's lanelets holding
    /// `p`, if any (a point on the map is then never projected onto a far part of the path).
    fn start_range(&self, path: &ReferencePath, p: DVec2) -> Option<(f64, f64)> {
        const MARGIN_M: f64 = 5.0;
        path.lanelets
            .iter()
            .enumerate()
            .filter(|&(_, &l)| self.in_lanelet(l, p))
            .map(|(i, _)| path.lanelet_s[i])
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
            .map(|(lo, hi)| (lo - MARGIN_M, hi + MARGIN_M))
    }

    /// Whether `p`, at arc length `s` of `path`, lies in the path's lanelet there or in one
    /// of its neighbours along the path.
    fn inside_path(&self, path: &ReferencePath, s: f64, p: DVec2) -> bool {
        let i = path.lanelet_index_at(s);
        let lo = i.saturating_sub(1);
        let hi = (i + 1).min(path.lanelets.len() - 1);
        path.lanelets[lo..=hi]
            .iter()
            .any(|&l| self.in_lanelet(l, p))
    }

    /// Projects `track` sequentially onto `path`, the first point within `start` (arc
    /// lengths) if given; `None` if it does not fit (without the route-certain allowance).
    pub fn score_path(
        &self,
        path: &ReferencePath,
        track: &Track,
        start: Option<(f64, f64)>,
    ) -> Option<Assignment> {
        self.fit(path, track, &motion_headings(track), start, false)
    }

    fn fit(
        &self,
        path: &ReferencePath,
        track: &Track,
        headings: &[f64],
        start: Option<(f64, f64)>,
        route_certain: bool,
    ) -> Option<Assignment> {
        let opts = &self.opts;
        let line = &path.line;
        // The mapped part: the line runs on beyond the lanelets, which is not the path's extent.
        let len = path.length();
        let pts = &track.points;
        let first = pts.first()?;
        let mut frenet = Vec::with_capacity(pts.len());
        let mut f = match start {
            Some((lo, hi)) => line.project_near(first.pos, lo, hi),
            None => line.project(first.pos),
        };
        frenet.push(f);
        for w in pts.windows(2) {
            let step = w[0].pos.distance(w[1].pos);
            // Arc length may run faster than distance on the inside of a bend; allow twice as
            // much forward, a little backward for noise.
            f = line.project_near(w[1].pos, f.s - step - 0.5, f.s + 2.0 * step + 0.5);
            frenet.push(f);
        }
        let n = pts.len() as f64;
        let mean_abs_d = frenet.iter().map(|f| f.d.abs()).sum::<f64>() / n;
        let mean_heading_err = headings
            .iter()
            .zip(&frenet)
            .map(|(h, f)| wrap_angle(h - line.heading_at(f.s)).abs())
            .sum::<f64>()
            / n;
        let loosest = if route_certain {
            opts.max_mean_abs_d_route
        } else {
            opts.max_mean_abs_d_inside
        };
        if mean_abs_d > loosest.max(opts.max_mean_abs_d)
            || mean_heading_err > opts.max_mean_heading_err
        {
            return None;
        }
        let covered = frenet
            .iter()
            .filter(|f| f.s >= -opts.end_margin_m && f.s <= len + opts.end_margin_m)
            .count() as f64;
        if covered < opts.min_covered * n {
            return None;
        }
        // The arc length must advance with the distance driven (a path crossing the track's
        // course, or run against, does not).
        let advanced = frenet[frenet.len() - 1].s - frenet[0].s;
        let moved = path_length(track) >= 2.0 * opts.parked_displacement_m;
        if moved && advanced < 0.5 * first.pos.distance(pts[pts.len() - 1].pos) {
            return None;
        }
        // Points beyond the path's ends (before the first lanelet) are neither in nor out.
        let (mut within, mut outside) = (0usize, 0usize);
        for (p, f) in pts.iter().zip(&frenet) {
            if f.s >= 0.0 && f.s <= len {
                within += 1;
                outside += usize::from(!self.inside_path(path, f.s, p.pos));
            }
        }
        let outside_fraction = if within == 0 {
            1.0
        } else {
            outside as f64 / within as f64
        };
        let fits = mean_abs_d <= opts.max_mean_abs_d
            || (mean_abs_d <= opts.max_mean_abs_d_inside
                && outside_fraction <= opts.max_outside_fraction)
            || (route_certain && mean_abs_d <= opts.max_mean_abs_d_route);
        fits.then_some(Assignment {
            path: path.id,
            mean_abs_d,
            mean_heading_err,
            outside_fraction,
            frenet,
        })
    }

    /// A vehicle that never moves: the best-fitting path through a lanelet it stands in whose
    /// direction there agrees with its heading.
    fn assign_parked(&self, track: &Track) -> Option<Assignment> {
        let opts = &self.opts;
        let n = track.points.len() as f64;
        let centre = track.points.iter().map(|p| p.pos).sum::<DVec2>() / n;
        self.paths_at(centre)
            .into_iter()
            .filter_map(|id| {
                let path = self.map.path(id);
                let line = &path.line;
                let frenet: Vec<Frenet> = match self.start_range(path, centre) {
                    Some((lo, hi)) => track
                        .points
                        .iter()
                        .map(|p| line.project_near(p.pos, lo, hi))
                        .collect(),
                    None => track.points.iter().map(|p| line.project(p.pos)).collect(),
                };
                let mean_abs_d = frenet.iter().map(|f| f.d.abs()).sum::<f64>() / n;
                let mean_heading_err = track
                    .points
                    .iter()
                    .zip(&frenet)
                    .map(|(p, f)| wrap_angle(p.yaw - line.heading_at(f.s)).abs())
                    .sum::<f64>()
                    / n;
                let fits = mean_abs_d <= opts.max_mean_abs_d_inside
                    && mean_heading_err <= opts.max_mean_heading_err;
                fits.then_some(Assignment {
                    path: id,
                    mean_abs_d,
                    mean_heading_err,
                    outside_fraction: 0.0,
                    frenet,
                })
            })
            .min_by(|a, b| a.mean_abs_d.total_cmp(&b.mean_abs_d))
    }
}

/// Below this speed (m/s) the velocity's direction is noise.
const HEADING_MIN_SPEED_MPS: f64 = 1.0;

/// Direction of travel at each point: the velocity's direction where the car moves, carried
/// over its stops from the nearest moving point; `psi_rad` for a car that never moves.
pub fn motion_headings(track: &Track) -> Vec<f64> {
    let pts = &track.points;
    let moving = |i: usize| pts[i].vel.length() >= HEADING_MIN_SPEED_MPS;
    let Some(first_moving) = (0..pts.len()).find(|&i| moving(i)) else {
        return pts.iter().map(|p| p.yaw).collect();
    };
    let mut out = Vec::with_capacity(pts.len());
    let mut last = pts[first_moving].vel.y.atan2(pts[first_moving].vel.x);
    for (i, p) in pts.iter().enumerate() {
        if moving(i) {
            last = p.vel.y.atan2(p.vel.x);
        }
        out.push(last);
    }
    out
}

fn path_length(track: &Track) -> f64 {
    track
        .points
        .windows(2)
        .map(|w| w[0].pos.distance(w[1].pos))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::TrackPoint;
    use crate::data::test_map::{crossing, osm, osm_with_widths, v};
    use hatn_types::AgentKind;

    /// A track through `pts`, one point per frame, heading along its motion.
    fn track(pts: &[DVec2]) -> Track {
        let points = pts
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                let next = pts.get(i + 1).copied().unwrap_or(p);
                let prev = if i > 0 { pts[i - 1] } else { p };
                let vel = (next - prev) / if i > 0 && i + 1 < pts.len() { 0.2 } else { 0.1 };
                TrackPoint {
                    frame: i as i64,
                    timestamp_ms: i as i64 * 100,
                    pos: p,
                    vel,
                    yaw: vel.y.atan2(vel.x),
                }
            })
            .collect();
        Track {
            id: 1,
            kind: AgentKind::Car,
            length: 4.5,
            width: 1.8,
            points,
        }
    }

    fn line(from: DVec2, to: DVec2, n: usize) -> Vec<DVec2> {
        (0..n)
            .map(|i| from.lerp(to, i as f64 / (n - 1) as f64))
            .collect()
    }

    fn first_lanelet_start(map: &Map, a: &Assignment) -> DVec2 {
        map.lanelets[map.path(a.path).lanelets[0]].centerline[0]
    }

    #[test]
    fn tracks_get_the_road_they_drive() {
        let map = crossing();
        assert_eq!(map.reference_paths.len(), 2);
        let opts = AssignOptions::default();
        // Eastbound, 0.3 m left of the centreline, starting 8 m before the map's edge.
        let east = track(&line(v(952.0, 1000.3), v(1035.0, 1000.3), 80));
        let a = assign(&map, &east, &opts).unwrap();
        assert!(first_lanelet_start(&map, &a).distance(v(960.0, 1000.0)) < 0.1);
        assert!((a.mean_abs_d - 0.3).abs() < 0.05, "{}", a.mean_abs_d);
        assert_eq!(a.frenet.len(), east.points.len());
        assert!(a.frenet.windows(2).all(|w| w[1].s > w[0].s));
        assert!(a.frenet[0].s < 0.0, "starts before the path");

        let north = track(&line(v(999.0, 965.0), v(999.0, 1030.0), 60));
        let a = assign(&map, &north, &opts).unwrap();
        assert!(first_lanelet_start(&map, &a).distance(v(1000.0, 960.0)) < 0.1);
        assert!((a.mean_abs_d - 1.0).abs() < 0.05);
    }

    #[test]
    fn each_lane_of_a_two_lane_road_is_a_path_of_its_own() {
        // A 7 m wide west-east road (two lanes the map does not draw) crossed by a 3.5 m one.
        let text = osm_with_widths(&[
            (
                vec![v(960.0, 1000.0), v(1000.0, 1000.0), v(1040.0, 1000.0)],
                7.0,
            ),
            (
                vec![v(1000.0, 960.0), v(1000.0, 995.0), v(1000.0, 1040.0)],
                3.5,
            ),
        ]);
        let map = Map::from_osm_str("wide", &text).unwrap();
        let east: Vec<&ReferencePath> = map
            .reference_paths
            .iter()
            .filter(|p| p.line.tangent_at(1.0).x > 0.9)
            .collect();
        assert_eq!(map.reference_paths.len(), 4);
        let mut offsets: Vec<f64> = east.iter().map(|p| p.lane_offset_m).collect();
        offsets.sort_by(f64::total_cmp);
        for (got, want) in offsets.iter().zip([-1.75, 0.0, 1.75]) {
            assert!((got - want).abs() < 1e-6, "{offsets:?}");
        }
        for lane in &east {
            // Parallel to the centreline, over the same lanelets, and crossing the other road.
            assert_eq!(lane.lanelets, east[0].lanelets);
            let p = lane.line.point_at(20.0);
            assert!((p.y - (1000.0 + lane.lane_offset_m)).abs() < 1e-6, "{p}");
            assert!((lane.lanelet_s[1].0 - 40.0).abs() < 0.01);
            assert_eq!(map.conflicts_on(lane.id).count(), 1);
        }
        // A car keeping to the right-hand lane gets that lane, one on the centreline the path.
        let opts = AssignOptions::default();
        for (y, offset) in [(998.3, -1.75), (1000.1, 0.0)] {
            let car = track(&line(v(961.0, y), v(1035.0, y), 80));
            let a = assign(&map, &car, &opts).unwrap();
            let got = map.path(a.path).lane_offset_m;
            assert!((got - offset).abs() < 1e-6, "at y {y}: {got}");
            assert!(a.mean_abs_d < 0.1, "{}", a.mean_abs_d);
        }
    }

    #[test]
    fn no_path_for_wrong_way_or_off_map_tracks() {
        let map = crossing();
        let opts = AssignOptions::default();
        let west = track(&line(v(1035.0, 1000.0), v(965.0, 1000.0), 60));
        assert_eq!(assign(&map, &west, &opts), None);
        let far = track(&line(v(960.0, 1100.0), v(1040.0, 1100.0), 60));
        assert_eq!(assign(&map, &far, &opts), None);
        // Parallel to the road but 5 m beside it, in nobody's lane.
        let beside = track(&line(v(960.0, 1005.0), v(990.0, 1005.0), 60));
        assert_eq!(assign(&map, &beside, &opts), None);
    }

    #[test]
    fn parked_cars_need_a_lane_and_its_heading() {
        let map = crossing();
        let opts = AssignOptions::default();
        let parked = |p: DVec2, yaw: f64| Track {
            points: (0..50)
                .map(|i| TrackPoint {
                    frame: i,
                    timestamp_ms: i * 100,
                    pos: p,
                    vel: DVec2::ZERO,
                    yaw,
                })
                .collect(),
            ..track(&[p])
        };
        let a = assign(&map, &parked(v(980.0, 1000.5), 0.05), &opts).unwrap();
        assert!(first_lanelet_start(&map, &a).distance(v(960.0, 1000.0)) < 0.1);
        assert!((a.mean_abs_d - 0.5).abs() < 1e-6);
        assert_eq!(assign(&map, &parked(v(980.0, 1000.5), 3.1), &opts), None);
        assert_eq!(assign(&map, &parked(v(980.0, 1020.0), 0.0), &opts), None);
    }

    #[test]
    fn a_u_turn_keeps_arc_length_monotone() {
        // East 40 m, a half circle of radius 4 m, west 40 m: the two legs are 8 m apart.
        let mut road = line(v(960.0, 1000.0), v(1000.0, 1000.0), 5);
        for k in 1..=8 {
            let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / 8.0;
            road.push(v(1000.0, 1004.0) + DVec2::from_angle(a) * 4.0);
        }
        road.extend(line(v(990.0, 1008.0), v(960.0, 1008.0), 4));
        let map = Map::from_osm_str("u", &osm(&[road.clone()])).unwrap();
        assert_eq!(map.reference_paths.len(), 1);
        let path = map.path(0);
        let mut pts = Vec::new();
        let mut s = 1.0;
        while s < path.length() - 1.0 {
            // 1.2 m left of the centreline, towards the other leg.
            pts.push(path.line.to_cartesian(Frenet { s, d: 1.2 }));
            s += 1.0;
        }
        let a = assign(&map, &track(&pts), &AssignOptions::default()).unwrap();
        assert!((a.mean_abs_d - 1.2).abs() < 0.05, "{}", a.mean_abs_d);
        for (w, p) in a.frenet.windows(2).zip(&pts) {
            assert!(w[1].s > w[0].s, "s went back near {p:?}");
        }
    }
}
