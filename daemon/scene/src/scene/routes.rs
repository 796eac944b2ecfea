//! Which reference path each vehicle follows, and where it is along it.
//!
//! - [`RouteMode::Oracle`]: the offline assignment of the whole track (`data::assign`), as the
//!   paper did: every vehicle gets its true path.
//! - [`RouteMode::Inferred`]: only what an online system has seen. At frame t a vehicle's
//!   candidates are the paths through a lanelet containing its current position (lanelet
//!   containment), falling back to paths whose centreline passes within 2.5 m when no lanelet
//!   contains it. A candidate is dropped when the heading differs from the path's by more than
//!   60°. The rest are scored on the last [`ROUTE_HISTORY`] observations: mean squared lateral
//!   offset of the past points projected behind the current one (reachability: a past point must
//!   lie on the path, not after the current one, else it costs a penalty), the heading error now,
//!   and the lateral offset of a 1.5 s constant-speed, constant-yaw-rate look-ahead, which is
//!   what separates paths that share the lanes so far (left / straight / right from one entry).
//!   The lowest score wins; equal scores (identical geometry so far) go to the lowest path id.
//!   A candidate must also contain where the car has been: its [`RouteTrail`] (positions every
//!   [`TRAIL_SPACING_M`] over the last [`TRAIL_CAP`] of them, far longer than the scored
//!   history) is walked back along the path, and only the candidates that hold the most of it
//!   stay. On a roundabout that leaves the exits reachable from the car's own entry and lane:
//!   a path from another entry shares the circle, not the road the car came in on.
//!
//! [`RouteInference::infer`] is that scoring, shared by `hatn eval` and the daemon: it takes
//! the past as [`RouteObs`] (newest last), allocates nothing, and returns every candidate
//! ranked, with softmax probabilities (`exp(-score / ROUTE_TEMPERATURE)`, normalised).
//! [`route_modes`] merges candidates that run through the same lanelets over the coming
//! horizon (they would give the same trajectory) and keeps the most probable `MAX_MODES`.
//!
//! Positions along a path come from the assignment (oracle) or from projecting the track onto
//! the path point by point, each projection searched near the previous one so a path that comes
//! close to itself cannot capture it.

use std::sync::Arc;

use glam::DVec2;

use crate::data::{Track, TrackPoint};
use crate::frenet::{Frenet, Polyline, wrap_angle};
use crate::map::{Map, PathId};

/// Observations (including the current one) that route inference looks at: T_H, what the
/// daemon keeps per vehicle.
pub const ROUTE_HISTORY: usize = hatn_types::T_H;

const FALLBACK_CORRIDOR_M: f64 = 2.5;
const MAX_HEADING_ERR_RAD: f64 = std::f64::consts::FRAC_PI_3;
const OFF_PATH_M: f64 = 2.5;
const LOOKAHEAD_S: f64 = 1.5;

mod routing;
mod trail;
pub use routing::Routing;
pub use trail::{RouteTrail, TRAIL_CAP, TRAIL_SPACING_M};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum RouteMode {
    /// Each vehicle's true path (offline assignment of its whole track).
    Oracle,
    /// Inferred from the past only (what the daemon faces).
    Inferred,
}

/// A track on one reference path: `frenet[i]` is `track.points[i]` in that path's frame.
///
/// The coordinates are shared (scenes hold their vehicles' routes) and growable, so a holder of
/// the only reference refills them in place ([`Arc::get_mut`]): the daemon reuses each tick's
/// projections the next tick rather than allocating them again.
#[derive(Debug, Clone)]
pub struct TrackPath {
    pub path: PathId,
    pub frenet: Arc<Vec<Frenet>>,
}

/// The index of `frame` in `track` (`None` outside it).
fn index_at(track: &Track, frame: i64) -> Option<usize> {
    let idx = usize::try_from(frame - track.first_frame()).ok()?;
    (idx < track.points.len()).then_some(idx)
}

/// The inferred path of `track` at `frame` (`None` outside the track): what
/// [`Routing::route`] infers on a cache miss.
pub fn infer_path_at(map: &Map, track: &Track, frame: i64) -> Option<PathId> {
    infer_path(map, track, index_at(track, frame)?)
}

/// [`infer_path_at`] with the track's trail given (the daemon keeps each track's).
pub fn infer_path_at_with(
    map: &Map,
    track: &Track,
    frame: i64,
    trail: &RouteTrail,
) -> Option<PathId> {
    infer_at_into(map, track, frame, trail, &mut RouteInference::default())
}

/// [`infer_path_at_with`], keeping the whole ranking in `out` (emptied first).
pub fn infer_at_into(
    map: &Map,
    track: &Track,
    frame: i64,
    trail: &RouteTrail,
    out: &mut RouteInference,
) -> Option<PathId> {
    out.ranked_len = 0;
    infer_into(map, track, index_at(track, frame)?, trail, out)
}

/// Points of a track that an inferred route's projection starts from: what the daemon keeps
/// of each track (its history ring), so offline evaluation projects what hatnd projects.
pub const PROJECTION_HISTORY: usize = 32;

/// `points` projected onto `path` into `out` (cleared; its capacity reused), as of
/// `current`: the last [`PROJECTION_HISTORY`] points up to `current` are projected from the
/// first of them on (each near the previous), and the points before and after continue that
/// projection backward and forward. A track that is its own last `PROJECTION_HISTORY` points
/// (the daemon's) is projected exactly as [`project_onto`] does.
pub fn project_window_onto(
    map: &Map,
    path: PathId,
    points: &[TrackPoint],
    current: usize,
    out: &mut Vec<Frenet>,
) {
    out.clear();
    out.resize(points.len(), Frenet::default());
    let start = (current + 1)
        .saturating_sub(PROJECTION_HISTORY)
        .min(points.len());
    let line = &map.path(path).line;
    project_track_into(line, &points[start..], &mut out[start..]);
    for i in (0..start).rev() {
        let next = out[i + 1];
        let step = (points[i].pos - points[i + 1].pos).length();
        out[i] = line.project_near(points[i].pos, next.s - step - 2.0, next.s + step + 2.0);
    }
}

/// `points` projected onto `path` into `out` (cleared; its capacity reused), each near the
/// previous projection.
pub fn project_onto(map: &Map, path: PathId, points: &[TrackPoint], out: &mut Vec<Frenet>) {
    out.clear();
    out.resize(points.len(), Frenet::default());
    project_track_into(&map.path(path).line, points, out);
}

/// Projects each point, searching near the previous projection (continuity).
pub fn project_track(line: &Polyline, points: &[TrackPoint]) -> Vec<Frenet> {
    let mut out = vec![Frenet::default(); points.len()];
    project_track_into(line, points, &mut out);
    out
}

/// [`project_track`] into `out`: `out[i]` is `points[i]` projected (as many as both hold), so a
/// fixed window needs no allocation.
pub fn project_track_into(line: &Polyline, points: &[TrackPoint], out: &mut [Frenet]) {
    for i in 0..points.len().min(out.len()) {
        let p = points[i].pos;
        out[i] = match i.checked_sub(1) {
            None => line.project(p),
            Some(j) => {
                let prev = out[j];
                let step = (p - points[j].pos).length();
                line.project_near(p, prev.s - step - 2.0, prev.s + step + 2.0)
            }
        };
    }
}

/// One past observation as route inference sees it (offline from a recording, online from
/// the daemon's history ring).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RouteObs {
    /// Time relative to the newest observation, seconds (0 for the newest, negative before).
    pub t_s: f64,
    pub pos: DVec2,
    /// Heading, radians.
    pub yaw: f64,
}

/// The last [`ROUTE_HISTORY`] observations of `track` up to `current`, newest last.
pub fn observations(track: &Track, current: usize) -> Vec<RouteObs> {
    let mut buf = [RouteObs::default(); ROUTE_HISTORY];
    observations_into(track, current, &mut buf).to_vec()
}

/// [`observations`] written into `out`; returns the part written (allocates nothing).
pub fn observations_into<'o>(
    track: &Track,
    current: usize,
    out: &'o mut [RouteObs; ROUTE_HISTORY],
) -> &'o [RouteObs] {
    let first = (current + 1).saturating_sub(ROUTE_HISTORY);
    let (Some(cur), Some(past)) = (track.points.get(current), track.points.get(first..=current))
    else {
        return &[];
    };
    let dt = hatn_types::DT_S_F64;
    for (o, p) in out.iter_mut().zip(past) {
        *o = RouteObs {
            // Whole frames times the period: exactly what the frame arithmetic gave before.
            t_s: (p.frame - cur.frame) as f64 * dt,
            pos: p.pos,
            yaw: p.yaw,
        };
    }
    &out[..past.len()]
}

/// One scored candidate path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RouteCandidate {
    pub path: PathId,
    /// Lower is better (see the module docs).
    pub score: f64,
    /// The current position in the path's frame.
    pub at: Frenet,
    /// Softmax of `-score / ROUTE_TEMPERATURE` over the candidates (after [`route_modes`]: the
    /// summed, renormalised probability of the merged mode).
    pub probability: f64,
}

impl Default for RouteCandidate {
    fn default() -> Self {
        Self {
            path: 0,
            score: f64::INFINITY,
            at: Frenet::default(),
            probability: 0.0,
        }
    }
}

/// Most candidate paths considered for one vehicle (later ones are dropped; the largest count
/// on the INTERACTION and simulated maps is far below this).
pub const MAX_CANDIDATES: usize = 128;

/// Temperature of the softmax that turns scores into probabilities. The score is a sum of
/// squared, roughly standardised errors (lateral offset in metres, heading error in units of
/// 0.35 rad, look-ahead offset in units of 1.5 m), i.e. a chi-square-like negative
/// log-likelihood up to a factor 2: a Gaussian reading gives `exp(-score / 2)`. Not yet
/// calibrated on data (the terms are correlated, so this may be overconfident); it only
/// orders and weights the modes, the best path does not depend on it.
pub const ROUTE_TEMPERATURE: f64 = 2.0;

/// Reusable, allocation-free scratch and result of [`RouteInference::infer`].
#[derive(Debug, Clone)]
pub struct RouteInference {
    /// (path, s interval to search the current position in).
    raw: [(PathId, f64, f64); MAX_CANDIDATES],
    raw_len: usize,
    ranked: [RouteCandidate; MAX_CANDIDATES],
    ranked_len: usize,
}

impl Default for RouteInference {
    fn default() -> Self {
        Self {
            raw: [(0, 0.0, 0.0); MAX_CANDIDATES],
            raw_len: 0,
            ranked: [RouteCandidate::default(); MAX_CANDIDATES],
            ranked_len: 0,
        }
    }
}

impl RouteInference {
    /// Keeps the first interval seen for a path (lanelet order), as a stable sort + dedup did.
    fn push_raw(&mut self, c: (PathId, f64, f64)) {
        if self.raw[..self.raw_len].iter().any(|r| r.0 == c.0) || self.raw_len == MAX_CANDIDATES {
            return;
        }
        self.raw[self.raw_len] = c;
        self.raw_len += 1;
    }

    /// Candidate paths of the vehicle whose past is `hist` (newest last, at most
    /// [`ROUTE_HISTORY`] used) and whose trail is `trail`, ranked best first (lowest score;
    /// equal scores by path id), with softmax probabilities; only the candidates that contain
    /// the most of the trail are kept (an empty trail keeps all). Empty when no path fits (off
    /// the map, wrong way). Allocates nothing.
    pub fn infer(&mut self, map: &Map, hist: &[RouteObs], trail: &RouteTrail) -> &[RouteCandidate] {
        self.raw_len = 0;
        self.ranked_len = 0;
        let hist = &hist[hist.len().saturating_sub(ROUTE_HISTORY)..];
        let Some(cur) = hist.last() else {
            return &[];
        };
        for l in map.lanelets_at(cur.pos) {
            for &pid in map.paths_by_lanelet.get(l).into_iter().flatten() {
                let path = map.path(pid);
                if let Some(pos) = path.lanelet_position(l)
                    && let Some(&(a, b)) = path.lanelet_s.get(pos)
                {
                    self.push_raw((pid, a - 1.0, b + 1.0));
                }
            }
        }
        if self.raw_len == 0 {
            for path in &map.reference_paths {
                let f = path.line.project(cur.pos);
                if f.d.abs() < FALLBACK_CORRIDOR_M && f.s > -2.0 && f.s < path.length() + 2.0 {
                    self.push_raw((path.id, f64::NEG_INFINITY, f64::INFINITY));
                }
            }
        }
        let look = lookahead(hist);
        let mut most_held = 0;
        for i in 0..self.raw_len {
            let (pid, a, b) = self.raw[i];
            let line = &map.path(pid).line;
            if let Some((score, at)) = path_score(line, hist, a, b, look) {
                let held = trail.support(line, cur.pos, at.s);
                most_held = most_held.max(held);
                // The trail held is kept in `probability` until the softmax below.
                self.ranked[self.ranked_len] = RouteCandidate {
                    path: pid,
                    score,
                    at,
                    probability: held as f64,
                };
                self.ranked_len += 1;
            }
        }
        let mut kept = 0;
        for i in 0..self.ranked_len {
            if self.ranked[i].probability >= most_held as f64 {
                self.ranked[kept] = self.ranked[i];
                kept += 1;
            }
        }
        self.ranked_len = kept;
        let ranked = &mut self.ranked[..self.ranked_len];
        ranked.sort_unstable_by(|x, y| x.score.total_cmp(&y.score).then(x.path.cmp(&y.path)));
        if let Some(best) = ranked.first().map(|c| c.score) {
            let mut sum = 0.0;
            for c in ranked.iter_mut() {
                c.probability = (-(c.score - best) / ROUTE_TEMPERATURE).exp();
                sum += c.probability;
            }
            for c in ranked.iter_mut() {
                c.probability /= sum;
            }
        }
        &self.ranked[..self.ranked_len]
    }

    /// The result of the last [`RouteInference::infer`].
    pub fn ranked(&self) -> &[RouteCandidate] {
        &self.ranked[..self.ranked_len]
    }
}

/// Merges `ranked` (best first, as [`RouteInference::infer`] returns them) into at most
/// `out.len()` modes: candidates whose next `horizon_m` metres run through the same lanelets
/// are one route (the same trajectory, or lanes of one two-lane path), so the better one is
/// kept with the summed probability. Modes are sorted most probable first and renormalised
/// to sum to 1. Returns how many were written.
pub fn route_modes(
    map: &Map,
    ranked: &[RouteCandidate],
    horizon_m: f64,
    out: &mut [RouteCandidate],
) -> usize {
    let mut n = 0;
    for c in ranked {
        if let Some(m) = out[..n]
            .iter_mut()
            .find(|m| same_future(map, m, c, horizon_m))
        {
            m.probability += c.probability;
        } else if n < out.len() {
            out[n] = *c;
            n += 1;
        }
    }
    let modes = &mut out[..n];
    // Insertion sort, stable: equal probabilities keep the better score first.
    for i in 1..modes.len() {
        let mut j = i;
        while j > 0 && modes[j].probability > modes[j - 1].probability {
            modes.swap(j, j - 1);
            j -= 1;
        }
    }
    let sum: f64 = modes.iter().map(|m| m.probability).sum();
    if sum > 0.0 {
        for m in modes.iter_mut() {
            m.probability /= sum;
        }
    }
    n
}

/// Whether `other` runs through the lanelets `driven` does over the `ahead_m` metres of
/// `driven` from arc length `from_s` (from the lanelet the car is in to the one it reaches):
/// then both are one route for a prediction of those metres, whatever they do after, and two
/// lane paths of one two-lane lanelet are one route (route inference merges them into one
/// mode).
pub fn same_route_ahead(
    map: &Map,
    driven: PathId,
    from_s: f64,
    other: PathId,
    ahead_m: f64,
) -> bool {
    if driven == other {
        return true;
    }
    let (a, b) = (map.path(driven), map.path(other));
    let first = a.lanelet_index_at(from_s);
    let Some(start) = a.lanelets.get(first).and_then(|&l| b.lanelet_position(l)) else {
        return false;
    };
    let end_s = from_s + ahead_m.max(0.0);
    for (k, (lanelet, &(start_s, _))) in a.lanelets[first..]
        .iter()
        .zip(&a.lanelet_s[first..])
        .enumerate()
    {
        if k > 0 && start_s >= end_s {
            break;
        }
        if b.lanelets.get(start + k) != Some(lanelet) {
            return false;
        }
    }
    true
}

/// Whether `a` and `b` run through the same lanelets from where the vehicle is now for the
/// next `horizon_m` metres (then they are one route: the same centreline, hence trajectory, or
/// two lanes of one two-lane path, of which the better-fitting one is kept).
fn same_future(map: &Map, a: &RouteCandidate, b: &RouteCandidate, horizon_m: f64) -> bool {
    if a.path == b.path {
        return true;
    }
    let (pa, pb) = (map.path(a.path), map.path(b.path));
    let (mut ia, mut ib) = (pa.lanelet_index_at(a.at.s), pb.lanelet_index_at(b.at.s));
    let end_s = a.at.s + horizon_m;
    loop {
        match (pa.lanelets.get(ia), pb.lanelets.get(ib)) {
            (Some(x), Some(y)) if x == y => {}
            (None, None) => return true,
            _ => return false,
        }
        if pa.lanelet_s[ia].1 >= end_s {
            return true;
        }
        ia += 1;
        ib += 1;
    }
}

/// The most likely path of `track` at observation `current`, from its last [`ROUTE_HISTORY`]
/// observations and its trail up to then (see the module docs).
pub fn infer_path(map: &Map, track: &Track, current: usize) -> Option<PathId> {
    infer_path_with(map, track, current, &RouteTrail::of_track(track, current))
}

/// [`infer_path`] with the trail given (the daemon keeps each track's).
pub fn infer_path_with(
    map: &Map,
    track: &Track,
    current: usize,
    trail: &RouteTrail,
) -> Option<PathId> {
    infer_into(map, track, current, trail, &mut RouteInference::default())
}

/// [`infer_path_with`], keeping the whole ranking in `out` (the daemon infers every track's
/// once per tick and builds each vehicle's modes from that ranking).
pub fn infer_into(
    map: &Map,
    track: &Track,
    current: usize,
    trail: &RouteTrail,
    out: &mut RouteInference,
) -> Option<PathId> {
    let mut buf = [RouteObs::default(); ROUTE_HISTORY];
    let hist = observations_into(track, current, &mut buf);
    out.infer(map, hist, trail).first().map(|c| c.path)
}

/// Every track's ranked route candidates at one frame (as [`RouteInference::infer`] ranks
/// them), kept flat so that a tick's rankings cost one buffer, reused from tick to tick.
#[derive(Debug, Clone, Default)]
pub struct RankedRoutes {
    flat: Vec<RouteCandidate>,
    /// Per track: the range of its candidates in `flat`, `None` where none were inferred.
    spans: Vec<Option<(usize, usize)>>,
}

impl RankedRoutes {
    pub fn with_capacity(tracks: usize, candidates: usize) -> Self {
        Self {
            flat: Vec::with_capacity(candidates),
            spans: Vec::with_capacity(tracks),
        }
    }

    /// Forgets every ranking and makes room for `tracks` tracks.
    pub fn reset(&mut self, tracks: usize) {
        self.flat.clear();
        self.spans.clear();
        self.spans.resize(tracks, None);
    }

    /// Sets `track`'s ranking (ignored for a track beyond the last [`RankedRoutes::reset`]).
    pub fn put(&mut self, track: usize, ranked: &[RouteCandidate]) {
        if let Some(span) = self.spans.get_mut(track) {
            *span = Some((self.flat.len(), ranked.len()));
            self.flat.extend_from_slice(ranked);
        }
    }

    pub fn get(&self, track: usize) -> Option<&[RouteCandidate]> {
        let (start, len) = (*self.spans.get(track)?)?;
        self.flat.get(start..start + len)
    }

    pub fn tracks(&self) -> usize {
        self.spans.len()
    }
}

/// Where a constant speed and yaw rate (from the history) put the vehicle in [`LOOKAHEAD_S`].
fn lookahead(hist: &[RouteObs]) -> Option<DVec2> {
    let cur = hist.last()?;
    if hist.len() < 2 {
        return None;
    }
    let prev = hist[hist.len() - 2];
    let step = cur.t_s - prev.t_s;
    if step <= 0.0 {
        return None;
    }
    let speed = ((cur.pos - prev.pos) / step).length();
    if speed < 1.0 {
        return None;
    }
    let old = hist[0];
    let dt = cur.t_s - old.t_s;
    let yaw_rate = if dt > 0.0 {
        wrap_angle(cur.yaw - old.yaw) / dt
    } else {
        0.0
    };
    // Integrate the arc in small steps; exact enough and obviously right.
    let (mut p, mut yaw) = (cur.pos, cur.yaw);
    let n = 15;
    let h = LOOKAHEAD_S / n as f64;
    for _ in 0..n {
        yaw += yaw_rate * h;
        p += DVec2::new(yaw.cos(), yaw.sin()) * speed * h;
    }
    Some(p)
}

/// The score of one path and the current position on it; `None` when the heading gate drops it.
fn path_score(
    line: &Polyline,
    hist: &[RouteObs],
    s_min: f64,
    s_max: f64,
    look: Option<DVec2>,
) -> Option<(f64, Frenet)> {
    let cur = hist.last()?;
    let f = if s_min.is_finite() {
        line.project_near(cur.pos, s_min, s_max)
    } else {
        line.project(cur.pos)
    };
    let heading_err = wrap_angle(cur.yaw - line.heading_at(f.s));
    if heading_err.abs() > MAX_HEADING_ERR_RAD {
        return None;
    }
    let mut sq = f.d * f.d;
    let mut penalty = 0.0;
    for p in &hist[..hist.len() - 1] {
        let back = (cur.pos - p.pos).length();
        let g = line.project_near(p.pos, f.s - back - 3.0, f.s + 0.5);
        if g.d.abs() > OFF_PATH_M || g.s > f.s + 0.5 {
            penalty += 4.0;
        }
        sq += g.d * g.d;
    }
    let mut score = sq / hist.len() as f64 + (heading_err / 0.35).powi(2) + penalty;
    if let Some(q) = look {
        let ahead = (q - cur.pos).length();
        let g = line.project_near(q, f.s, f.s + ahead + 5.0);
        score += (g.d / 1.5).powi(2);
    }
    Some((score, f))
}

#[cfg(test)]
mod tests;
