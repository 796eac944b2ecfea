//! Reference paths: chains of lanelets from scene entries to exits.
//!
//! An entry is a drivable lanelet nobody leads into, an exit one that leads nowhere; every
//! simple chain of successors from an entry to an exit is a path. Loops (roundabouts) are
//! cut by never revisiting a lanelet.

use glam::DVec2;

use super::osm::MapError;
use super::{LaneletIdx, Map, ReferencePath};
use crate::frenet::Polyline;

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
    Ok(out)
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
    let line = Polyline::new(&smooth(&points)).ok_or_else(degenerate)?;
    // Lanelet joints as arc lengths on the smoothed line, found near their raw position.
    let scale = line.length() / s.max(1e-9);
    let mut starts: Vec<f64> = Vec::with_capacity(chain.len());
    for (k, &li) in chain.iter().enumerate() {
        let guess = lanelet_s[k].0 * scale;
        let joint = map.lanelets[li].centerline[0];
        let f = line.project_near(joint, guess - 3.0, guess + 3.0);
        starts.push(if k == 0 {
            0.0
        } else {
            f.s.clamp(0.0, line.length())
        });
    }
    for k in 0..chain.len() {
        let end = starts.get(k + 1).copied().unwrap_or(line.length());
        lanelet_s[k] = (starts[k], end.max(starts[k]));
    }
    let mut stop_line_s = Vec::new();
    for (k, &li) in chain.iter().enumerate() {
        if let Some([a, b]) = map.lanelets[li].stop_line {
            let (lo, hi) = lanelet_s[k];
            let f = line.project_near((a + b) * 0.5, lo - 5.0, hi + 5.0);
            stop_line_s.push(f.s.clamp(0.0, line.length()));
        }
    }
    stop_line_s.sort_by(f64::total_cmp);
    stop_line_s.dedup_by(|x, y| (*x - *y).abs() < 0.5);
    Ok(ReferencePath {
        id,
        lanelets: chain,
        line,
        lanelet_s,
        stop_line_s,
    })
}

/// Centreline resampling step and smoothing half-window (in samples) for reference paths.
const SMOOTH_STEP_M: f64 = 0.5;
const SMOOTH_HALF_WINDOW: usize = 4;
const SMOOTH_PASSES: usize = 3;

/// Lanelet centrelines meet at kinks; a kink's radius is below a lane's half-width, which
/// folds the Frenet frame there (two (s, d) for one point). A short moving average (about
/// +-2 m, ends pinned) removes the kinks and moves the line by centimetres elsewhere.
fn smooth(raw: &[DVec2]) -> Vec<DVec2> {
    let Some(base) = Polyline::resampled(raw, SMOOTH_STEP_M) else {
        return raw.to_vec();
    };
    let mut pts = base.points().to_vec();
    let n = pts.len();
    for _ in 0..SMOOTH_PASSES {
        let prev = pts.clone();
        for (i, p) in pts.iter_mut().enumerate().take(n - 1).skip(1) {
            // Shrink the window near the ends so they stay where the map puts them.
            let h = SMOOTH_HALF_WINDOW.min(i).min(n - 1 - i);
            let sum: DVec2 = prev[i - h..=i + h].iter().copied().sum();
            *p = sum / (2 * h + 1) as f64;
        }
    }
    pts
}
