//! Cartesian <-> Frenet (s, d) along a reference path.
//!
//! A plain "closest point on a polyline" projection is discontinuous at every vertex: points in
//! the wedge outside a bend all project onto the vertex, so (s, d) -> (x, y) cannot round-trip.
//! Instead each vertex carries a normal (the bisector of its two segments) and the normal is
//! interpolated linearly along each segment. A point p lies on the "normal line" through
//! `P(t) + d N(t)` for exactly one t per segment near the path, found by solving a quadratic,
//! so both directions are continuous across lanelet joins and invert each other exactly.
//! `d` is positive to the left of the direction of travel.
//!
//! On the inside of a bend the normals of neighbouring vertices meet at the centre of
//! curvature: there the frame folds (one point, two (s, d)). A segment's solution is accepted
//! only where the frame is still one-to-one (the Jacobian of (s, d) -> (x, y) keeps its sign),
//! and Frenet -> Cartesian bounds d on the inside of a bend to [`FOLD_FRACTION`] of the distance
//! to that fold, so no (s, d) lands on the far side of the centre of curvature.
//!
//! A polyline may start at a negative arc length: reference paths are extended before their
//! first lanelet, and s = 0 stays where the map's path begins.

use glam::DVec2;

/// A point in Frenet coordinates along one [`Polyline`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Frenet {
    /// Arc length along the path, metres (negative before its start, beyond `length` after its end).
    pub s: f64,
    /// Signed lateral offset, metres, positive to the left.
    pub d: f64,
}

/// A reference path's centreline with arc length and interpolated vertex normals.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    points: Vec<DVec2>,
    s: Vec<f64>,
    normals: Vec<DVec2>,
    /// Each segment's unit direction and its heading (radians): read per node and step of
    /// every scene, so kept rather than recomputed (a square root and an atan2 each time).
    tangents: Vec<DVec2>,
    headings: Vec<f64>,
    /// A circle holding each run of [`CHUNK`] segments (centre, radius): a projection skips
    /// the runs that cannot hold a nearer foot point than the best one found.
    chunks: Vec<(DVec2, f64)>,
}

/// Segments per bounding circle of [`Polyline::chunks`].
const CHUNK: usize = 16;

/// The bounding circles of `points`' segments, [`CHUNK`] at a time.
fn chunk_bounds(points: &[DVec2]) -> Vec<(DVec2, f64)> {
    let segments = points.len().saturating_sub(1);
    (0..segments.div_ceil(CHUNK))
        .map(|c| {
            let run = &points[c * CHUNK..=((c + 1) * CHUNK).min(segments)];
            let (lo, hi) = run
                .iter()
                .fold((run[0], run[0]), |(lo, hi), &p| (lo.min(p), hi.max(p)));
            let centre = (lo + hi) * 0.5;
            let radius = run.iter().map(|p| p.distance(centre)).fold(0.0, f64::max);
            (centre, radius)
        })
        .collect()
}

/// Points closer than this are merged; zero-length segments have no direction.
const MIN_SEGMENT_M: f64 = 1e-3;

/// Share of the distance to the fold of the frame (about the local radius of curvature) that
/// Frenet -> Cartesian lets |d| reach on the inside of a bend.
pub const FOLD_FRACTION: f64 = 0.9;

impl Polyline {
    /// Builds a path from at least two distinct points; consecutive duplicates are removed.
    pub fn new(raw: &[DVec2]) -> Option<Self> {
        Self::starting_at(raw, 0.0)
    }

    /// As [`Self::new`], the first point at arc length `s0` instead of 0.
    pub fn starting_at(raw: &[DVec2], s0: f64) -> Option<Self> {
        if !s0.is_finite() {
            return None;
        }
        let mut points: Vec<DVec2> = Vec::with_capacity(raw.len());
        for &p in raw {
            if !p.is_finite() {
                return None;
            }
            if points
                .last()
                .is_none_or(|q: &DVec2| q.distance(p) > MIN_SEGMENT_M)
            {
                points.push(p);
            }
        }
        if points.len() < 2 {
            return None;
        }
        let mut s = Vec::with_capacity(points.len());
        s.push(s0);
        for w in points.windows(2) {
            let last = s.last().copied().unwrap_or(s0);
            s.push(last + w[0].distance(w[1]));
        }
        let tangents: Vec<DVec2> = points
            .windows(2)
            .map(|w| (w[1] - w[0]).normalize())
            .collect();
        let seg_normal = |i: usize| tangents[i].perp();
        let n = points.len();
        let mut normals = Vec::with_capacity(n);
        normals.push(seg_normal(0));
        for i in 1..n - 1 {
            let b = (seg_normal(i - 1) + seg_normal(i)).normalize_or_zero();
            // A hairpin (180° turn) has no bisector; fall back to the incoming segment's normal.
            normals.push(if b == DVec2::ZERO {
                seg_normal(i - 1)
            } else {
                b
            });
        }
        normals.push(seg_normal(n - 2));
        let chunks = chunk_bounds(&points);
        let headings = tangents.iter().map(|t| t.y.atan2(t.x)).collect();
        Some(Self {
            points,
            s,
            normals,
            tangents,
            headings,
            chunks,
        })
    }

    /// Resamples a raw polyline at (at most) `step` metres, keeping the original vertices'
    /// shape; short, evenly spaced segments keep the interpolated normals close to true normals.
    pub fn resampled(raw: &[DVec2], step: f64) -> Option<Self> {
        let base = Self::new(raw)?;
        let mut out = Vec::with_capacity((base.length() / step) as usize + 2);
        for (i, w) in base.points.windows(2).enumerate() {
            let len = base.s[i + 1] - base.s[i];
            let k = (len / step).ceil().max(1.0) as usize;
            for j in 0..k {
                out.push(w[0].lerp(w[1], j as f64 / k as f64));
            }
        }
        out.extend(base.points.last().copied());
        Self::new(&out)
    }

    /// Points at exactly `step` metres of arc length along `raw` (the last one at its end, so
    /// the last spacing may be shorter): even spacing keeps the discrete curvature honest.
    pub fn even_points(raw: &[DVec2], step: f64) -> Option<Vec<DVec2>> {
        let base = Self::new(raw)?;
        if step.is_nan() || step <= 0.0 {
            return None;
        }
        let len = base.length();
        let n = (len / step).floor() as usize;
        let mut out = Vec::with_capacity(n + 2);
        let mut i = 0;
        for k in 0..=n {
            let s = k as f64 * step;
            while i + 2 < base.points.len() && base.s[i + 1] <= s {
                i += 1;
            }
            let t = ((s - base.s[i]) / (base.s[i + 1] - base.s[i])).clamp(0.0, 1.0);
            out.push(base.points[i].lerp(base.points[i + 1], t));
        }
        if len - n as f64 * step > 0.25 * step {
            out.extend(base.points.last().copied());
        }
        Some(out)
    }

    pub fn points(&self) -> &[DVec2] {
        &self.points
    }

    /// Arc length of the first point (negative for a path extended before its start).
    pub fn start(&self) -> f64 {
        self.s[0]
    }

    /// Cumulative arc length at each vertex.
    pub fn arc_lengths(&self) -> &[f64] {
        &self.s
    }

    /// Arc length of the last point (the whole line's length when it starts at 0).
    pub fn length(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    /// Segment index containing arc length `s` (clamped to the first/last segment).
    fn segment_at(&self, s: f64) -> usize {
        let i = self.s.partition_point(|&v| v <= s);
        i.saturating_sub(1).min(self.points.len() - 2)
    }

    /// Position on the centreline at arc length `s`, extrapolated linearly beyond the ends.
    pub fn point_at(&self, s: f64) -> DVec2 {
        self.to_cartesian(Frenet { s, d: 0.0 })
    }

    /// Unit tangent (direction of travel) at arc length `s`.
    pub fn tangent_at(&self, s: f64) -> DVec2 {
        self.tangents[self.segment_at(s)]
    }

    /// Metres travelled per metre of arc length at `f`: about `1 - curvature * d`, exactly
    /// the length of d(x, y)/ds of this frame. Arc length runs faster than the distance driven
    /// on the inside of a bend and slower on the outside; 1 beyond the ends (straight).
    pub fn scale_at(&self, f: Frenet) -> f64 {
        if f.s < self.s[0] || f.s > self.length() {
            return 1.0;
        }
        let i = self.segment_at(f.s);
        let len = self.s[i + 1] - self.s[i];
        let u = self.points[i + 1] - self.points[i];
        let dn = self.normals[i + 1] - self.normals[i];
        let d = self.bounded_d(i, ((f.s - self.s[i]) / len).clamp(0.0, 1.0), f.d);
        ((u + dn * d).length() / len).max(1.0 - FOLD_FRACTION)
    }

    /// Heading (radians, atan2 convention) of the path at arc length `s`.
    pub fn heading_at(&self, s: f64) -> f64 {
        self.headings[self.segment_at(s)]
    }

    /// [`Polyline::tangent_at`] and [`Polyline::heading_at`] from one search for the segment.
    pub fn tangent_and_heading_at(&self, s: f64) -> (DVec2, f64) {
        let i = self.segment_at(s);
        (self.tangents[i], self.headings[i])
    }

    /// Frenet -> Cartesian.
    pub fn to_cartesian(&self, f: Frenet) -> DVec2 {
        let last = self.points.len() - 1;
        if f.s < self.s[0] {
            let t = self.tangents[0];
            return self.points[0] + t * (f.s - self.s[0]) + t.perp() * f.d;
        }
        if f.s > self.s[last] {
            let t = self.tangents[last - 1];
            return self.points[last] + t * (f.s - self.s[last]) + t.perp() * f.d;
        }
        let i = self.segment_at(f.s);
        let len = self.s[i + 1] - self.s[i];
        let t = ((f.s - self.s[i]) / len).clamp(0.0, 1.0);
        let base = self.points[i].lerp(self.points[i + 1], t);
        let normal = self.normals[i].lerp(self.normals[i + 1], t);
        base + normal * self.bounded_d(i, t, f.d)
    }

    /// `d` limited on the inside of a bend to [`FOLD_FRACTION`] of the distance at which the
    /// frame folds at parameter `t` of segment `i` (see the module docs).
    fn bounded_d(&self, i: usize, t: f64, d: f64) -> f64 {
        match self.fold_distance(i, t) {
            Some(fold) if d * fold > 0.0 && d.abs() > FOLD_FRACTION * fold.abs() => {
                FOLD_FRACTION * fold
            }
            _ => d,
        }
    }

    /// Signed lateral offset at which the frame's Jacobian vanishes at parameter `t` of
    /// segment `i` (the normals there meet); `None` where they do not (a straight stretch).
    fn fold_distance(&self, i: usize, t: f64) -> Option<f64> {
        let u = self.points[i + 1] - self.points[i];
        let n = self.normals[i].lerp(self.normals[i + 1], t);
        let dn = self.normals[i + 1] - self.normals[i];
        // det(t, d) = cross(u + d dn, n) = cross(u, n) + d cross(dn, n).
        let c0 = u.perp_dot(n);
        let c1 = dn.perp_dot(n);
        (c1.abs() > 1e-12).then(|| -c0 / c1)
    }

    /// Cartesian -> Frenet: the (s, d) with the smallest |d| over all segments.
    pub fn project(&self, p: DVec2) -> Frenet {
        let last = self.points.len() - 1;
        self.project_in(p, 0, last, f64::INFINITY)
            .unwrap_or_else(|| self.nearest_vertex(p, 0, last))
    }

    /// Cartesian -> Frenet, searching only segments that overlap `[s_min, s_max]`; keeps a
    /// projection on the right branch where a path passes near itself.
    pub fn project_near(&self, p: DVec2, s_min: f64, s_max: f64) -> Frenet {
        let first = self.segment_at(s_min);
        let last = self.segment_at(s_max) + 1;
        self.project_in(p, first, last, f64::INFINITY)
            .unwrap_or_else(|| self.nearest_vertex(p, first, last))
    }

    /// [`Self::project_near`] when its `|d|` is below `max_abs_d` and `p` is that near the
    /// stretch; `None` (without searching the parts farther than that) when it is not: the
    /// cheap question "is `p` on this lane?". (A point with no foot point, far along a
    /// tangent, has a small nearest-vertex `|d|` in [`Self::project_near`] but is not near.)
    pub fn project_near_within(
        &self,
        p: DVec2,
        s_min: f64,
        s_max: f64,
        max_abs_d: f64,
    ) -> Option<Frenet> {
        let first = self.segment_at(s_min);
        let last = self.segment_at(s_max) + 1;
        self.project_in(p, first, last, max_abs_d)
            .filter(|f| f.d.abs() < max_abs_d)
    }

    /// The smallest-|d| projection onto the segments from `first_vertex` to `last_vertex`
    /// (and the straight extensions beyond the path's ends); segments that can only give
    /// `|d| > bound` are skipped. `None` when every segment was farther than `bound`, or
    /// (with an infinite bound) when no foot point exists, where [`Self::nearest_vertex`] is
    /// the answer.
    fn project_in(
        &self,
        p: DVec2,
        first_vertex: usize,
        last_vertex: usize,
        bound: f64,
    ) -> Option<Frenet> {
        let mut best: Option<Frenet> = None;
        let consider = |best: &mut Option<Frenet>, f: Frenet| {
            if best.is_none_or(|b| f.d.abs() < b.d.abs()) {
                *best = Some(f);
            }
        };
        // Every foot point of segment i is at least |p - P(t)| from p, and |d| is at least
        // that (the interpolated normals are no longer than 1): a run whose bounding circle
        // is farther than the best |d| so far holds no better solution. Start from the run
        // nearest p, so the bound bites at once; then the others in order.
        let end = last_vertex.min(self.points.len() - 1);
        let runs = first_vertex / CHUNK..end.div_ceil(CHUNK);
        let lower_bound = |c: usize| {
            let (centre, radius) = self.chunks[c];
            p.distance(centre) - radius
        };
        let segments_of = |c: usize| (c * CHUNK).max(first_vertex)..((c + 1) * CHUNK).min(end);
        let nearest = runs
            .clone()
            .min_by(|&a, &b| lower_bound(a).total_cmp(&lower_bound(b)));
        let mut searched = false;
        if let Some(c) = nearest.filter(|&c| lower_bound(c) <= bound) {
            searched = true;
            for i in segments_of(c) {
                if let Some(f) = self.project_on_segment(p, i) {
                    consider(&mut best, f);
                }
            }
        }
        for c in runs.filter(|&c| Some(c) != nearest) {
            let beaten = best.map_or(bound, |b| b.d.abs().min(bound));
            if lower_bound(c) > beaten {
                continue;
            }
            searched = true;
            for i in segments_of(c) {
                if let Some(f) = self.project_on_segment(p, i) {
                    consider(&mut best, f);
                }
            }
        }
        // Beyond either end, the straight extension of the end segment.
        let last = self.points.len() - 1;
        let t0 = self.tangents[0];
        let a = (p - self.points[0]).dot(t0);
        if a < 0.0 && first_vertex == 0 {
            consider(
                &mut best,
                Frenet {
                    s: self.s[0] + a,
                    d: (p - self.points[0]).dot(t0.perp()),
                },
            );
        }
        let t1 = self.tangents[last - 1];
        let b = (p - self.points[last]).dot(t1);
        if b > 0.0 && last_vertex >= last {
            consider(
                &mut best,
                Frenet {
                    s: self.s[last] + b,
                    d: (p - self.points[last]).dot(t1.perp()),
                },
            );
        }
        // Near the path but at no foot point (the inside of a bend): the nearest vertex, as
        // when nothing is skipped.
        if best.is_none() && searched && bound.is_finite() {
            best = Some(self.nearest_vertex(p, first_vertex, last_vertex));
        }
        best
    }

    /// The two end-extension cases of [`Self::project_in`] cover every point that no segment
    /// claims, except points far off the path on the inside of a bend; the nearest vertex is
    /// the honest answer there.
    fn nearest_vertex(&self, p: DVec2, first_vertex: usize, last_vertex: usize) -> Frenet {
        let last = self.points.len() - 1;
        let (i, q) = self.points[first_vertex..=last_vertex.min(last)]
            .iter()
            .enumerate()
            .min_by(|x, y| x.1.distance_squared(p).total_cmp(&y.1.distance_squared(p)))
            .map(|(i, q)| (i + first_vertex, *q))
            .unwrap_or((0, self.points[0]));
        let seg = i.min(last - 1);
        let t = if seg == i { 0.0 } else { 1.0 };
        Frenet {
            s: self.s[i],
            d: self.bounded_d(seg, t, (p - q).dot(self.normals[i])),
        }
    }

    /// Solves cross(p - P(t), N(t)) = 0 for t in [0, 1] on segment i.
    fn project_on_segment(&self, p: DVec2, i: usize) -> Option<Frenet> {
        let a = self.points[i];
        let u = self.points[i + 1] - a;
        let na = self.normals[i];
        let dn = self.normals[i + 1] - na;
        let q = p - a;
        // c0 + c1 t + c2 t^2 = 0
        let c0 = q.perp_dot(na);
        let c1 = q.perp_dot(dn) - u.perp_dot(na);
        let c2 = -u.perp_dot(dn);
        const EPS: f64 = 1e-9;
        let mut roots = [f64::NAN; 2];
        if c2.abs() < 1e-12 {
            if c1.abs() > 1e-15 {
                roots[0] = -c0 / c1;
            }
        } else {
            let disc = c1 * c1 - 4.0 * c2 * c0;
            if disc >= 0.0 {
                let sq = disc.sqrt();
                // Numerically stable pair of roots.
                let k = -0.5 * (c1 + c1.signum() * sq);
                if k.abs() > 1e-15 {
                    roots[0] = k / c2;
                    roots[1] = c0 / k;
                } else {
                    roots[0] = -c1 / (2.0 * c2);
                }
            }
        }
        let len = self.s[i + 1] - self.s[i];
        roots
            .into_iter()
            .filter(|t| t.is_finite() && *t >= -EPS && *t <= 1.0 + EPS)
            .filter_map(|t| {
                let t = t.clamp(0.0, 1.0);
                let n = na + dn * t;
                let off = q - u * t;
                let d = off.dot(n) / n.length_squared();
                // Near and beyond the fold the frame runs backwards: that solution is the
                // mirror image of another segment's, not this point's coordinates. The same
                // bound as Frenet -> Cartesian, so whatever is accepted round-trips.
                // (A point that Frenet -> Cartesian put exactly on the bound may come back a
                // rounding error beyond it.)
                ((self.bounded_d(i, t, d) - d).abs() <= 1e-9 * (1.0 + d.abs())).then_some(Frenet {
                    s: self.s[i] + t * len,
                    d,
                })
            })
            .min_by(|x, y| x.d.abs().total_cmp(&y.d.abs()))
    }

    /// Signed curvature (1/m) at arc length `s`, from the turn of the vertex normals.
    pub fn curvature_at(&self, s: f64) -> f64 {
        let i = self.segment_at(s);
        let len = self.s[i + 1] - self.s[i];
        let ta = self.normals[i].perp();
        let tb = self.normals[i + 1].perp();
        ta.perp_dot(tb).clamp(-1.0, 1.0).asin() / len.max(MIN_SEGMENT_M)
    }
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    // Within one turn the remainder is `a` itself: skip the (library-call) remainder then.
    let mut x = if a.abs() < std::f64::consts::TAU {
        a
    } else {
        a % std::f64::consts::TAU
    };
    if x > std::f64::consts::PI {
        x -= std::f64::consts::TAU;
    } else if x <= -std::f64::consts::PI {
        x += std::f64::consts::TAU;
    }
    x
}

#[cfg(test)]
mod tests;
