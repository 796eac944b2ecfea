//! Conflict points: where two reference paths cross or merge.
//!
//! Paths that start on the same lanelet only diverge: their vehicles are leader and follower,
//! not conflicting traffic. Paths from different lanelets that continue on a shared lanelet
//! merge at the start of the first shared one. Centrelines that cross where the paths are on
//! different lanelets cross there.

use glam::DVec2;

use super::{Map, PathId, ReferencePath};

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum ConflictKind {
    /// The centrelines cross inside the junction.
    Crossing,
    /// The paths come from different lanelets and continue on a shared one.
    Merging,
}

/// Where two reference paths conflict; `path_a < path_b`.
#[derive(Debug, Clone, Copy)]
pub struct ConflictPoint {
    pub kind: ConflictKind,
    pub path_a: PathId,
    pub path_b: PathId,
    /// Arc length of the point along `path_a` and `path_b`.
    pub s_a: f64,
    pub s_b: f64,
    pub position: DVec2,
}

/// Segments are tested chunk by chunk with bounding boxes first; paths have hundreds of points.
const CHUNK: usize = 16;
/// Crossings this close to a merge or a shared lanelet are the merge itself, not a crossing.
const NEAR_SHARED_M: f64 = 2.0;
/// Two crossings of the same pair closer than this are one.
const DEDUP_M: f64 = 1.0;

pub fn build(map: &Map) -> Vec<ConflictPoint> {
    let paths = &map.reference_paths;
    let boxes: Vec<Vec<(DVec2, DVec2, usize)>> = paths.iter().map(chunk_boxes).collect();
    let mut out = Vec::new();
    for a in 0..paths.len() {
        for b in a + 1..paths.len() {
            conflicts_between(&paths[a], &paths[b], &boxes[a], &boxes[b], &mut out);
        }
    }
    out
}

fn conflicts_between(
    pa: &ReferencePath,
    pb: &ReferencePath,
    boxes_a: &[(DVec2, DVec2, usize)],
    boxes_b: &[(DVec2, DVec2, usize)],
    out: &mut Vec<ConflictPoint>,
) {
    if pa.lanelets[0] == pb.lanelets[0] {
        return;
    }
    // Shared stretches: s-intervals on each path covered by lanelets the other also uses.
    let mut shared_a = Vec::new();
    let mut shared_b = Vec::new();
    let mut merge: Option<(f64, f64)> = None;
    for (ia, &la) in pa.lanelets.iter().enumerate() {
        if let Some(ib) = pb.lanelet_position(la) {
            shared_a.push(pa.lanelet_s[ia]);
            shared_b.push(pb.lanelet_s[ib]);
            let prev_shared = ia > 0 && ib > 0 && pa.lanelets[ia - 1] == pb.lanelets[ib - 1];
            if !prev_shared && merge.is_none() {
                merge = Some((pa.lanelet_s[ia].0, pb.lanelet_s[ib].0));
            }
        }
    }
    if let Some((s_a, s_b)) = merge {
        out.push(ConflictPoint {
            kind: ConflictKind::Merging,
            path_a: pa.id,
            path_b: pb.id,
            s_a,
            s_b,
            position: pa.line.point_at(s_a),
        });
    }
    let near_shared = |s: f64, shared: &[(f64, f64)]| {
        shared
            .iter()
            .any(|&(lo, hi)| s > lo - NEAR_SHARED_M && s < hi + NEAR_SHARED_M)
    };
    let first_new = out.len();
    let (ptsa, sa) = (pa.line.points(), pa.line.arc_lengths());
    let (ptsb, sb) = (pb.line.points(), pb.line.arc_lengths());
    for &(lo_a, hi_a, ca) in boxes_a {
        for &(lo_b, hi_b, cb) in boxes_b {
            if lo_a.x > hi_b.x || lo_b.x > hi_a.x || lo_a.y > hi_b.y || lo_b.y > hi_a.y {
                continue;
            }
            for i in ca..(ca + CHUNK).min(ptsa.len() - 1) {
                for j in cb..(cb + CHUNK).min(ptsb.len() - 1) {
                    let Some((t, u)) =
                        segment_intersection(ptsa[i], ptsa[i + 1], ptsb[j], ptsb[j + 1])
                    else {
                        continue;
                    };
                    let s_a = sa[i] + t * (sa[i + 1] - sa[i]);
                    let s_b = sb[j] + u * (sb[j + 1] - sb[j]);
                    // Only where both paths are on the map: the straight extensions beyond
                    // the lanelets are for prediction, no traffic rule lives there.
                    let off_map = |s: f64, p: &ReferencePath| s < 0.0 || s > p.length();
                    if near_shared(s_a, &shared_a)
                        || near_shared(s_b, &shared_b)
                        || off_map(s_a, pa)
                        || off_map(s_b, pb)
                    {
                        continue;
                    }
                    let position = ptsa[i].lerp(ptsa[i + 1], t);
                    if out[first_new..]
                        .iter()
                        .any(|c| c.position.distance(position) < DEDUP_M)
                    {
                        continue;
                    }
                    out.push(ConflictPoint {
                        kind: ConflictKind::Crossing,
                        path_a: pa.id,
                        path_b: pb.id,
                        s_a,
                        s_b,
                        position,
                    });
                }
            }
        }
    }
}

fn chunk_boxes(p: &ReferencePath) -> Vec<(DVec2, DVec2, usize)> {
    let pts = p.line.points();
    (0..pts.len() - 1)
        .step_by(CHUNK)
        .map(|start| {
            let end = (start + CHUNK).min(pts.len() - 1);
            let (lo, hi) = pts[start..=end].iter().fold(
                (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
                |(lo, hi), q| (lo.min(*q), hi.max(*q)),
            );
            (lo, hi, start)
        })
        .collect()
}

/// Parameters (t on a0-a1, u on b0-b1) of a proper intersection, half-open so a crossing
/// exactly at a shared vertex is found once.
fn segment_intersection(a0: DVec2, a1: DVec2, b0: DVec2, b1: DVec2) -> Option<(f64, f64)> {
    let r = a1 - a0;
    let s = b1 - b0;
    let denom = r.perp_dot(s);
    if denom.abs() < 1e-12 {
        return None;
    }
    let q = b0 - a0;
    let t = q.perp_dot(s) / denom;
    let u = q.perp_dot(r) / denom;
    ((0.0..1.0).contains(&t) && (0.0..1.0).contains(&u)).then_some((t, u))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_segments_intersect_once() {
        let hit = segment_intersection(
            DVec2::new(0.0, 0.0),
            DVec2::new(2.0, 0.0),
            DVec2::new(1.0, -1.0),
            DVec2::new(1.0, 1.0),
        );
        assert_eq!(hit, Some((0.5, 0.5)));
        assert!(
            segment_intersection(
                DVec2::new(0.0, 0.0),
                DVec2::new(1.0, 0.0),
                DVec2::new(0.0, 1.0),
                DVec2::new(1.0, 1.0)
            )
            .is_none()
        );
    }
}
