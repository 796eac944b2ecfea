//! What the traffic model needs to know about a scene's routes: each route's centreline,
//! where routes run on the same lanelets (so vehicles on them follow one another), and
//! where they conflict (crossing or merging), with the stretch of each route that a vehicle
//! must keep clear while another passes (its conflict zone).
//!
//! Zones come from the geometry, not from the lanelet graph: a zone on route `r` against
//! route `q` is a run of `r`'s centreline closer than [`CLEARANCE`] to `q`'s centreline
//! (outside the lanelets the two share). Two vehicles whose bodies both lie outside their
//! zones are at least `CLEARANCE - (w_a + w_b) / 2` apart, so keeping zones exclusive keeps
//! vehicles on different routes apart.

use glam::DVec2;

use super::layout::{HoldKind, Layout};
use hatn_core::frenet::{Polyline, wrap_angle};

/// Centrelines closer than this are in conflict: more than the widest two cars side by side
/// (2 x 2.05 / 2), plus room for lateral noise and the overhang of a car body in a bend.
pub const CLEARANCE: f64 = 3.0;
/// Sampling step of the conflict search.
const DS: f64 = 0.25;
/// Step of the per-route speed-profile grid.
pub const GRID: f64 = 0.5;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConflictKind {
    Crossing,
    Merging,
}

/// A conflict seen from one of its routes.
#[derive(Debug, Clone, Copy)]
pub struct ConflictRef {
    /// Index into [`Network::conflicts`].
    pub conflict: usize,
    pub kind: ConflictKind,
    /// Zone on this route: `[lo, hi]` arc length. For a merge, `hi` is the merge point.
    pub lo: f64,
    pub hi: f64,
    /// The crossing (or merge) point's arc length on this route.
    pub s: f64,
    pub other_route: usize,
    pub other_lo: f64,
    pub other_hi: f64,
    pub other_s: f64,
}

#[derive(Debug, Clone)]
pub struct Conflict {
    pub kind: ConflictKind,
    pub routes: [usize; 2],
    pub zones: [(f64, f64); 2],
    pub s: [f64; 2],
    pub position: DVec2,
}

/// On `[lo, hi]` of one route, a point at `s` is the same place as `s + offset` on the other:
/// the two share lanelets there (or have only just diverged).
#[derive(Debug, Clone, Copy)]
pub struct Coupling {
    pub lo: f64,
    pub hi: f64,
    pub offset: f64,
}

#[derive(Debug, Clone)]
pub struct Route {
    pub label: String,
    pub entry: usize,
    pub exit: usize,
    pub weight: f64,
    pub lanelets: Vec<usize>,
    /// `[start, end)` arc length of each lanelet of `lanelets`.
    pub lanelet_s: Vec<(f64, f64)>,
    pub line: Polyline,
    pub length: f64,
    /// Where a held vehicle's front stops (the stop or yield line).
    pub hold_s: f64,
    pub hold: HoldKind,
    /// |curvature| (1/m) every [`GRID`] metres.
    pub curvature: Vec<f64>,
    /// Sorted by `lo`.
    pub conflicts: Vec<ConflictRef>,
}

impl Route {
    /// Heading (radians) at `s`, from a 2 m chord so it turns smoothly through vertices.
    pub fn heading(&self, s: f64) -> f64 {
        let d = self.line.point_at(s + 1.0) - self.line.point_at(s - 1.0);
        d.y.atan2(d.x)
    }

    /// |curvature| at `s`.
    pub fn curvature_at(&self, s: f64) -> f64 {
        let i = ((s / GRID).round().max(0.0) as usize).min(self.curvature.len().saturating_sub(1));
        self.curvature.get(i).copied().unwrap_or(0.0)
    }
}

#[derive(Debug, Clone)]
pub struct Network {
    pub name: String,
    pub routes: Vec<Route>,
    pub conflicts: Vec<Conflict>,
    /// `couplings[r][q]`: where route `q`'s vehicles are on `r`'s lane.
    pub couplings: Vec<Vec<Vec<Coupling>>>,
    /// `conflicting[r][q]`: the routes conflict somewhere.
    pub conflicting: Vec<Vec<bool>>,
    /// Route indices per entry.
    pub routes_by_entry: Vec<Vec<usize>>,
    pub entry_names: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    #[error("route {0}: its lanelets do not form a centreline")]
    BadRoute(String),
    #[error(
        "route {route}: conflict zone at s = {lo:.1} m starts before the hold line at {hold:.1} m"
    )]
    ZoneBeforeHold { route: String, lo: f64, hold: f64 },
}

impl Network {
    pub fn build(layout: &Layout) -> Result<Self, NetworkError> {
        let routes = layout
            .routes
            .iter()
            .map(|def| {
                let mut pts: Vec<DVec2> = Vec::new();
                let mut lanelet_s = Vec::with_capacity(def.lanelets.len());
                let mut s = 0.0;
                for &l in &def.lanelets {
                    let c = &layout.lanelets[l].centerline;
                    let len: f64 = c.windows(2).map(|w| w[0].distance(w[1])).sum();
                    lanelet_s.push((s, s + len));
                    s += len;
                    let skip = usize::from(
                        pts.last()
                            .is_some_and(|p| c.first().is_some_and(|q| p.distance(*q) < 1e-6)),
                    );
                    pts.extend_from_slice(&c[skip..]);
                }
                let line =
                    Polyline::new(&pts).ok_or_else(|| NetworkError::BadRoute(def.label.clone()))?;
                let entry = &layout.entries[def.entry];
                let hold_s = lanelet_s[0].1 - entry.hold_before_end;
                let length = line.length();
                let n = (length / GRID).ceil() as usize + 1;
                let curvature = (0..n)
                    .map(|k| {
                        let s = k as f64 * GRID;
                        let h0 = line.heading_at(s - 1.0);
                        let h1 = line.heading_at(s + 1.0);
                        (wrap_angle(h1 - h0) / 2.0).abs()
                    })
                    .collect();
                Ok(Route {
                    label: def.label.clone(),
                    entry: def.entry,
                    exit: def.exit,
                    weight: def.weight,
                    lanelets: def.lanelets.clone(),
                    lanelet_s,
                    line,
                    length,
                    hold_s,
                    hold: entry.hold,
                    curvature,
                    conflicts: Vec::new(),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;

        let nr = routes.len();
        let geo: Vec<RouteGeometry> = routes.iter().map(RouteGeometry::new).collect();
        let mut stretches = vec![vec![Vec::new(); nr]; nr];
        let mut couplings = vec![vec![Vec::new(); nr]; nr];
        for r in 0..nr {
            for q in 0..nr {
                if r == q {
                    couplings[r][q].push(Coupling {
                        lo: 0.0,
                        hi: routes[r].length,
                        offset: 0.0,
                    });
                    continue;
                }
                stretches[r][q] = shared_stretches(&routes[r], &routes[q]);
                for st in &stretches[r][q] {
                    let mut hi = st.hi;
                    let diverges = st.hi < routes[r].length - 1e-6
                        && st.hi + st.offset < routes[q].length - 1e-6;
                    if diverges {
                        while hi < routes[r].length
                            && geo[q].distance(routes[r].line.point_at(hi + DS)) < CLEARANCE
                        {
                            hi += DS;
                        }
                        hi += DS;
                    }
                    couplings[r][q].push(Coupling {
                        lo: st.lo,
                        hi,
                        offset: st.offset,
                    });
                }
            }
        }

        // Close runs of r against q, outside their couplings.
        let mut runs = vec![vec![Vec::new(); nr]; nr];
        for r in 0..nr {
            for q in 0..nr {
                if r != q {
                    runs[r][q] = close_runs(&routes[r], &geo[q], &couplings[r][q]);
                }
            }
        }

        let mut conflicts = Vec::new();
        for r in 0..nr {
            for q in r + 1..nr {
                let mut used_r = vec![false; runs[r][q].len()];
                let mut used_q = vec![false; runs[q][r].len()];
                for st in &stretches[r][q] {
                    let (lo_r, lo_q) = (st.lo, st.lo + st.offset);
                    if lo_r < 1e-6 || lo_q < 1e-6 {
                        continue;
                    }
                    let zr = merge_zone(&runs[r][q], &mut used_r, lo_r);
                    let zq = merge_zone(&runs[q][r], &mut used_q, lo_q);
                    conflicts.push(Conflict {
                        kind: ConflictKind::Merging,
                        routes: [r, q],
                        zones: [zr, zq],
                        s: [lo_r, lo_q],
                        position: routes[r].line.point_at(lo_r),
                    });
                }
                for (i, run) in runs[r][q].iter().enumerate() {
                    if used_r[i] {
                        continue;
                    }
                    // Closest approach within the run, and the matching run on q.
                    let (mut best_s, mut best_d) = (run.0, f64::INFINITY);
                    let mut s = run.0;
                    while s <= run.1 {
                        let d = geo[q].distance(routes[r].line.point_at(s));
                        if d < best_d {
                            best_d = d;
                            best_s = s;
                        }
                        s += DS;
                    }
                    let p = routes[r].line.point_at(best_s);
                    let sq = routes[q].line.project(p).s;
                    let Some(j) = runs[q][r]
                        .iter()
                        .position(|z| sq >= z.0 - 2.0 * DS && sq <= z.1 + 2.0 * DS)
                    else {
                        continue;
                    };
                    used_r[i] = true;
                    used_q[j] = true;
                    conflicts.push(Conflict {
                        kind: ConflictKind::Crossing,
                        routes: [r, q],
                        zones: [*run, runs[q][r][j]],
                        s: [best_s, sq.clamp(runs[q][r][j].0, runs[q][r][j].1)],
                        position: p,
                    });
                }
            }
        }

        let mut routes = routes;
        let mut conflicting = vec![vec![false; nr]; nr];
        for (ci, c) in conflicts.iter().enumerate() {
            for side in 0..2 {
                let (me, other) = (c.routes[side], c.routes[1 - side]);
                conflicting[me][other] = true;
                routes[me].conflicts.push(ConflictRef {
                    conflict: ci,
                    kind: c.kind,
                    lo: c.zones[side].0,
                    hi: c.zones[side].1,
                    s: c.s[side],
                    other_route: other,
                    other_lo: c.zones[1 - side].0,
                    other_hi: c.zones[1 - side].1,
                    other_s: c.s[1 - side],
                });
            }
        }
        for r in &mut routes {
            r.conflicts
                .sort_by(|a, b| a.lo.total_cmp(&b.lo).then(a.conflict.cmp(&b.conflict)));
            if let Some(c) = r.conflicts.first()
                && c.lo < r.hold_s + 0.5
            {
                return Err(NetworkError::ZoneBeforeHold {
                    route: r.label.clone(),
                    lo: c.lo,
                    hold: r.hold_s,
                });
            }
        }
        let mut routes_by_entry = vec![Vec::new(); layout.entries.len()];
        for (i, r) in routes.iter().enumerate() {
            routes_by_entry[r.entry].push(i);
        }
        Ok(Self {
            name: layout.name.clone(),
            routes,
            conflicts,
            couplings,
            conflicting,
            routes_by_entry,
            entry_names: layout.entries.iter().map(|e| e.name.clone()).collect(),
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Stretch {
    lo: f64,
    hi: f64,
    offset: f64,
}

/// Maximal runs of lanelets that `r` and `q` both drive, in `r`'s arc length.
fn shared_stretches(r: &Route, q: &Route) -> Vec<Stretch> {
    let mut out: Vec<Stretch> = Vec::new();
    for (i, l) in r.lanelets.iter().enumerate() {
        let Some(j) = q.lanelets.iter().position(|x| x == l) else {
            continue;
        };
        let (lo, hi) = r.lanelet_s[i];
        let offset = q.lanelet_s[j].0 - lo;
        match out.last_mut() {
            Some(last) if (last.hi - lo).abs() < 1e-6 && (last.offset - offset).abs() < 1e-6 => {
                last.hi = hi;
            }
            _ => out.push(Stretch { lo, hi, offset }),
        }
    }
    out
}

/// The zone before merge point `at`: the close run ending there, or a short stretch if the
/// approach is not close (a right-angle merge).
fn merge_zone(runs: &[(f64, f64)], used: &mut [bool], at: f64) -> (f64, f64) {
    for (i, z) in runs.iter().enumerate() {
        if z.1 >= at - 2.0 * DS && z.0 <= at {
            used[i] = true;
            return (z.0, at);
        }
    }
    ((at - 2.0).max(0.0), at)
}

fn close_runs(r: &Route, q: &RouteGeometry, couplings: &[Coupling]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start: Option<f64> = None;
    let n = (r.length / DS).floor() as usize;
    let mut last_close = 0.0;
    for k in 0..=n {
        let s = k as f64 * DS;
        let coupled = couplings.iter().any(|c| s >= c.lo && s <= c.hi);
        let close = !coupled && q.distance(r.line.point_at(s)) < CLEARANCE;
        if close {
            start.get_or_insert(s);
            last_close = s;
        } else if let Some(s0) = start.take() {
            out.push(((s0 - DS).max(0.0), (last_close + DS).min(r.length)));
        }
    }
    if let Some(s0) = start {
        out.push(((s0 - DS).max(0.0), r.length));
    }
    out
}

/// A route's centreline as segments grouped in chunks with bounding boxes, for fast
/// point-to-polyline distances.
struct RouteGeometry {
    points: Vec<DVec2>,
    chunks: Vec<(DVec2, DVec2, usize, usize)>,
}

impl RouteGeometry {
    fn new(r: &Route) -> Self {
        let points = r.line.points().to_vec();
        let mut chunks = Vec::new();
        let nseg = points.len().saturating_sub(1);
        let mut i = 0;
        while i < nseg {
            let j = (i + 16).min(nseg);
            let mut lo = points[i];
            let mut hi = points[i];
            for p in &points[i..=j] {
                lo = lo.min(*p);
                hi = hi.max(*p);
            }
            chunks.push((lo, hi, i, j));
            i = j;
        }
        Self { points, chunks }
    }

    /// Distance from `p` to the centreline, or `f64::INFINITY` if farther than the clearance.
    fn distance(&self, p: DVec2) -> f64 {
        let mut best = f64::INFINITY;
        for &(lo, hi, i, j) in &self.chunks {
            if p.x < lo.x - CLEARANCE
                || p.y < lo.y - CLEARANCE
                || p.x > hi.x + CLEARANCE
                || p.y > hi.y + CLEARANCE
            {
                continue;
            }
            for k in i..j {
                best = best.min(segment_distance(p, self.points[k], self.points[k + 1]));
            }
        }
        best
    }
}

fn segment_distance(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared().max(1e-12)).clamp(0.0, 1.0);
    p.distance(a + ab * t)
}
