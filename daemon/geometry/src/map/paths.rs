//! Reference paths: chains of lanelets from scene entries to exits.
//!
//! An entry is a drivable lanelet nobody leads into, an exit one that leads nowhere; every
//! simple chain of successors from an entry to an exit is a path. Loops (roundabouts) are
//! cut by never revisiting a lanelet.
//!
//! A chain whose lanelets are on average at least [`TWO_LANE_MIN_WIDTH_M`] wide holds two
//! lanes under one centreline (SR's roundabout): it gives three paths, the centreline and one
//! along the middle of each half (`lane_offset_m` = ±width/4), all over the same lanelets.
//! Cars keep to their lane there, so the lane's path is the one they follow (on a centreline
//! between two lanes, the path is worth little).

use glam::DVec2;

use super::osm::MapError;
use super::{LaneletIdx, Map, ReferencePath};
use crate::frenet::{Frenet, Polyline};

/// Far more paths than any real junction has; a map that exceeds it is almost surely broken.
const MAX_PATHS: usize = 20_000;

/// Lanelet2 subtypes that cars drive on.
pub(crate) fn is_drivable(subtype: &str) -> bool {
    matches!(
        subtype,
        "" | "road" | "highway" | "play_street" | "emergency_lane" | "bus_lane"
    )
}

pub fn build(map: &Map) -> Result<Vec<ReferencePath>, MapError> {
    let drivable: Vec<bool> = map
        .lanelets
        .iter()
        .map(|l| is_drivable(&l.subtype))
        .collect();
    let mut chains: Vec<Vec<LaneletIdx>> = Vec::new();
    for (entry, l) in map.lanelets.iter().enumerate() {
        if !drivable[entry] || l.predecessors.iter().any(|&p| drivable[p]) {
            continue;
        }
        let mut stack = vec![entry];
        walk(map, &drivable, &mut stack, &mut chains)?;
    }
    let mut out = Vec::with_capacity(chains.len());
    for chain in chains {
        let id = out.len() as u32;
        out.push(path_from_chain(map, id, chain)?);
    }
    let centred = out.len();
    for i in 0..centred {
        let width = mean_width(map, &out[i].lanelets);
        if width < TWO_LANE_MIN_WIDTH_M {
            continue;
        }
        for side in [1.0, -1.0] {
            let id = out.len() as u32;
            if let Some(lane) = lane_of(&out[i], id, side * width / 4.0) {
                out.push(lane);
            }
        }
    }
    Ok(out)
}

/// Lanelets at least this wide on average along a path hold two lanes that the map does not
/// draw: most of SR's are 6–8 m wide with cars side by side, most of MA's 3–5 m.
pub const TWO_LANE_MIN_WIDTH_M: f64 = 6.0;

/// Mean width of `lanelets` (their bounds' distance across the centreline, at each
/// centreline vertex).
fn mean_width(map: &Map, lanelets: &[LaneletIdx]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for &li in lanelets {
        for w in map.lanelets[li].widths() {
            sum += w;
            n += 1;
        }
    }
    if n == 0 { 0.0 } else { sum / n as f64 }
}

/// One lane of a two-lane path: its line runs parallel to the path's at `offset` metres (left
/// positive), the centre of that half of the lanelets; the rest is the path's, with arc
/// lengths carried over to the new line.
fn lane_of(path: &ReferencePath, id: u32, offset: f64) -> Option<ReferencePath> {
    let along = path.line.arc_lengths();
    let pts: Vec<DVec2> = along
        .iter()
        .map(|&s| path.line.to_cartesian(Frenet { s, d: offset }))
        .collect();
    let line = Polyline::starting_at(&pts, path.line.start())?;
    // Arc length s on the path is at the same vertex position as this on the lane's line.
    let lane_s = line.arc_lengths();
    let carry = |s: f64| {
        let i = along.partition_point(|&v| v <= s).clamp(1, along.len() - 1);
        let t = (s - along[i - 1]) / (along[i] - along[i - 1]).max(1e-12);
        lane_s[i - 1] + t * (lane_s[i] - lane_s[i - 1])
    };
    Some(ReferencePath {
        id,
        lanelets: path.lanelets.clone(),
        lanelet_s: path
            .lanelet_s
            .iter()
            .map(|&(a, b)| (carry(a), carry(b)))
            .collect(),
        stop_line_s: path.stop_line_s.iter().map(|&s| carry(s)).collect(),
        full_stop_s: path.full_stop_s.iter().map(|&s| carry(s)).collect(),
        max_offset_from_centreline_m: path.max_offset_from_centreline_m,
        lane_offset_m: offset,
        line,
    })
}

fn walk(
    map: &Map,
    drivable: &[bool],
    stack: &mut Vec<LaneletIdx>,
    out: &mut Vec<Vec<LaneletIdx>>,
) -> Result<(), MapError> {
    let Some(&here) = stack.last() else {
        return Ok(());
    };
    let next: Vec<LaneletIdx> = map.lanelets[here]
        .successors
        .iter()
        .copied()
        .filter(|&s| drivable[s] && !stack.contains(&s))
        .collect();
    let dead_end = map.lanelets[here].successors.iter().all(|&s| !drivable[s]);
    if dead_end {
        if out.len() >= MAX_PATHS {
            return Err(MapError::element(
                format!("lanelet {}", map.lanelets[stack[0]].osm_id),
                format!("more than {MAX_PATHS} reference paths: the routing graph looks broken"),
            ));
        }
        out.push(stack.clone());
        return Ok(());
    }
    for s in next {
        stack.push(s);
        walk(map, drivable, stack, out)?;
        stack.pop();
    }
    Ok(())
}

fn path_from_chain(map: &Map, id: u32, chain: Vec<LaneletIdx>) -> Result<ReferencePath, MapError> {
    let mut points: Vec<DVec2> = Vec::new();
    let mut lanelet_s = Vec::with_capacity(chain.len());
    let mut s = 0.0;
    for &li in &chain {
        let c = &map.lanelets[li].centerline;
        if let Some(&last) = points.last() {
            s += last.distance(c[0]);
        }
        let start = s;
        for w in c.windows(2) {
            s += w[0].distance(w[1]);
        }
        lanelet_s.push((start, s));
        points.extend_from_slice(c);
    }
    let degenerate = || {
        MapError::element(
            format!("lanelet {}", map.lanelets[chain[0]].osm_id),
            "reference path starting here has a degenerate centreline",
        )
    };
    let geometry = smooth_path(&points).ok_or_else(degenerate)?;
    let line = geometry.line;
    let end = geometry.mapped_end;
    // Lanelet joints as arc lengths on the smoothed line, found near their raw position.
    let scale = end / s.max(1e-9);
    let mut starts: Vec<f64> = Vec::with_capacity(chain.len());
    for (k, &li) in chain.iter().enumerate() {
        let guess = lanelet_s[k].0 * scale;
        let joint = map.lanelets[li].centerline[0];
        let f = line.project_near(joint, guess - 3.0, guess + 3.0);
        starts.push(if k == 0 { 0.0 } else { f.s.clamp(0.0, end) });
    }
    for k in 0..chain.len() {
        let next = starts.get(k + 1).copied().unwrap_or(end);
        lanelet_s[k] = (starts[k], next.max(starts[k]));
    }
    let mut stops = Vec::new();
    for (k, &li) in chain.iter().enumerate() {
        if let Some([a, b]) = map.lanelets[li].stop_line {
            let (lo, hi) = lanelet_s[k];
            let f = line.project_near((a + b) * 0.5, lo - 5.0, hi + 5.0);
            stops.push((f.s.clamp(0.0, end), map.lanelets[li].full_stop));
        }
    }
    stops.sort_by(|x, y| x.0.total_cmp(&y.0));
    stops.dedup_by(|x, y| (x.0 - y.0).abs() < 0.5);
    let stop_line_s = stops.iter().map(|s| s.0).collect();
    let full_stop_s = stops.iter().filter(|s| s.1).map(|s| s.0).collect();
    Ok(ReferencePath {
        id,
        lanelets: chain,
        line,
        lanelet_s,
        stop_line_s,
        full_stop_s,
        lane_offset_m: 0.0,
        max_offset_from_centreline_m: geometry.max_offset_m,
    })
}

/// Sample spacing of reference paths, metres.
pub const STEP_M: f64 = 0.5;
/// Straight extension before the first lanelet (tracks start up to tens of metres before the
/// map's edge) and after the last one: 3 s at 25 m/s (90 km/h) is 75 m, so a prediction from
/// anywhere on the map stays on the path.
pub const EXTEND_BEFORE_M: f64 = 40.0;
pub const EXTEND_AFTER_M: f64 = 80.0;
/// The heading of each end is fitted to its last metres (one segment's direction is as jittery
/// as the bound nodes it came from, and the extension carries a heading error far).
const END_HEADING_M: f64 = 10.0;
/// Wiggles of this wavelength (metres) keep half their amplitude, shorter ones less. Chosen
/// with ridge_path on MA training recordings (the sweep is in CHANGELOG.md): a short cutoff
/// leaves the wiggles of unevenly sampled bounds and folds the frame at kinks; a long one
/// follows how drivers steer (they round the map's straight-to-arc joints rather than turn at
/// them); much longer pulls a roundabout's ring off its lane (see the smoother's tests).
pub const SMOOTH_CUTOFF_M: f64 = 60.0;
/// How far the smoothing may move a path from its lanelets' centreline: unbounded, kinked
/// lanelet joints would be cut by a lane's width or more, into the next lane.
pub const MAX_SMOOTHING_OFFSET_M: f64 = 2.5;

/// The smoothed line of one path and what the smoothing did.
struct PathGeometry {
    /// s = 0 where the first lanelet's centreline starts.
    line: Polyline,
    /// Arc length where the last lanelet's centreline ends (the extension starts).
    mapped_end: f64,
    /// Largest distance from the raw centreline to the smoothed line, metres.
    max_offset_m: f64,
}

/// Lanelet centrelines meet at kinks and wiggle where the bounds are unevenly sampled; a kink's
/// radius is below a lane's half-width, which folds the Frenet frame there (two (s, d) for one
/// point). So the joined centreline is resampled at even arc length, extended straight along
/// its end headings, smoothed with curvature continuity within [`MAX_SMOOTHING_OFFSET_M`] of the
/// centreline ([`super::smooth::whittaker_within`]), and resampled evenly again.
fn smooth_path(raw: &[DVec2]) -> Option<PathGeometry> {
    let even = Polyline::even_points(raw, STEP_M)?;
    let raw_line = Polyline::new(&even)?;
    let len = raw_line.length();
    let span = END_HEADING_M.min(0.5 * len);
    let head = end_direction(&raw_line, 0.0, span);
    let tail = end_direction(&raw_line, len - span, len);
    if head == DVec2::ZERO || tail == DVec2::ZERO {
        return None;
    }
    let (first, last) = (even[0], even[even.len() - 1]);
    let n_before = (EXTEND_BEFORE_M / STEP_M).round() as usize;
    let n_after = (EXTEND_AFTER_M / STEP_M).round() as usize;
    let mut all = Vec::with_capacity(even.len() + n_before + n_after);
    all.extend(
        (1..=n_before)
            .rev()
            .map(|k| first - head * (k as f64 * STEP_M)),
    );
    all.extend_from_slice(&even);
    all.extend((1..=n_after).map(|k| last + tail * (k as f64 * STEP_M)));
    let smoothed = super::smooth::whittaker_within(
        &all,
        super::smooth::lambda_for_cutoff(SMOOTH_CUTOFF_M, STEP_M),
        MAX_SMOOTHING_OFFSET_M,
    );
    // The smoother keeps the even spacing to well below a millimetre on these curvatures, and
    // resampling a polyline again would cut its corners by varying amounts (curvature noise).
    let pts = smoothed;
    let unshifted = Polyline::new(&pts)?;
    // Put s = 0 where the map's path begins: the raw start, found near the extension's length.
    let s_first = unshifted
        .project_near(first, EXTEND_BEFORE_M - 10.0, EXTEND_BEFORE_M + 10.0)
        .s;
    let line = Polyline::starting_at(&pts, -s_first)?;
    let mut max_offset_m = 0.0f64;
    let mut f = line.project_near(first, -5.0, 5.0);
    let mut prev = first;
    for &p in &even {
        let step = p.distance(prev);
        f = line.project_near(p, f.s - step - 1.0, f.s + 2.0 * step + 1.0);
        max_offset_m = max_offset_m.max(line.to_cartesian(f).distance(p).max(f.d.abs()));
        prev = p;
    }
    let mapped_end = f.s;
    Some(PathGeometry {
        line,
        mapped_end,
        max_offset_m,
    })
}

/// Direction of travel over `[s0, s1]` of `line`: the principal axis of its points there (a
/// least-squares line, robust to jitter), oriented from `s0` to `s1`.
fn end_direction(line: &Polyline, s0: f64, s1: f64) -> DVec2 {
    let n = 20;
    let pts: Vec<DVec2> = (0..=n)
        .map(|k| line.point_at(s0 + (s1 - s0) * k as f64 / n as f64))
        .collect();
    let mean = pts.iter().copied().sum::<DVec2>() / pts.len() as f64;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &pts {
        let q = *p - mean;
        sxx += q.x * q.x;
        sxy += q.x * q.y;
        syy += q.y * q.y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let axis = DVec2::from_angle(angle);
    let chord = pts[n] - pts[0];
    if axis.dot(chord) < 0.0 { -axis } else { axis }
}
