//! Lanelet2 semantics: lanelets with oriented bounds, the routing graph, regulatory elements.

use std::collections::HashMap;

use glam::DVec2;

use super::osm::{MapError, OsmDoc};
use super::{Lanelet, LineString, Map, RefLine, RegulatoryElement};

/// Centreline sample spacing, metres.
const CENTERLINE_STEP_M: f64 = 0.5;
/// When bounds share no nodes with any other lanelet, lanelets whose end and start centres are
/// this close (and headings agree) are still connected; some hand-edited maps leave tiny gaps.
const JOIN_TOLERANCE_M: f64 = 0.3;

struct Bound {
    points: Vec<DVec2>,
    first_node: i64,
    last_node: i64,
}

impl Bound {
    fn reverse(&mut self) {
        self.points.reverse();
        std::mem::swap(&mut self.first_node, &mut self.last_node);
    }
}

pub fn build(name: &str, doc: &OsmDoc) -> Result<Map, MapError> {
    let mut lanelets = Vec::new();
    let mut ends: Vec<(i64, i64, i64, i64)> = Vec::new(); // (left first, right first, left last, right last)
    let mut lanelet_by_osm_id = HashMap::new();
    let mut reg_refs: Vec<Vec<i64>> = Vec::new();

    for &rid in &doc.relation_order {
        let rel = &doc.relations[&rid];
        if rel.tags.get("type").map(String::as_str) != Some("lanelet") {
            continue;
        }
        let what = format!("lanelet {rid}");
        let bound = |role: &str| -> Result<Bound, MapError> {
            let mut it = rel
                .members
                .iter()
                .filter(|m| m.role == role && m.kind == "way");
            let m = it
                .next()
                .ok_or_else(|| MapError::element(&what, format!("has no {role} bound")))?;
            if it.next().is_some() {
                return Err(MapError::element(
                    &what,
                    format!("has more than one {role} bound"),
                ));
            }
            let points = doc
                .way_points(m.reference)
                .map_err(|e| MapError::element(&what, format!("{role} bound: {e}")))?;
            let nodes = &doc.ways[&m.reference].nodes;
            if points.len() < 2 {
                return Err(MapError::element(
                    &what,
                    format!("{role} bound way {} has fewer than 2 nodes", m.reference),
                ));
            }
            Ok(Bound {
                points,
                first_node: nodes[0],
                last_node: nodes[nodes.len() - 1],
            })
        };
        let mut left = bound("left")?;
        let mut right = bound("right")?;
        orient(&mut left, &mut right);

        let centerline = centerline(&left.points, &right.points);
        let (min, max) = bbox(left.points.iter().chain(&right.points));
        let subtype = rel.tags.get("subtype").cloned().unwrap_or_default();
        lanelet_by_osm_id.insert(rid, lanelets.len());
        reg_refs.push(
            rel.members
                .iter()
                .filter(|m| m.role == "regulatory_element")
                .map(|m| m.reference)
                .collect(),
        );
        ends.push((
            left.first_node,
            right.first_node,
            left.last_node,
            right.last_node,
        ));
        lanelets.push(Lanelet {
            osm_id: rid,
            left: left.points,
            right: right.points,
            centerline,
            successors: Vec::new(),
            predecessors: Vec::new(),
            subtype,
            speed_limit_mps: None,
            regulatory_elements: Vec::new(),
            stop_line: None,
            full_stop: false,
            min,
            max,
        });
    }
    if lanelets.is_empty() {
        return Err(MapError::NoLanelets);
    }

    connect(&mut lanelets, &ends);

    let regulatory_elements = regulatory(doc, &lanelet_by_osm_id)?;
    let reg_index: HashMap<i64, usize> = regulatory_elements
        .iter()
        .enumerate()
        .map(|(i, r)| (r.osm_id, i))
        .collect();
    for (li, refs) in reg_refs.iter().enumerate() {
        for r in refs {
            let Some(&ri) = reg_index.get(r) else {
                return Err(MapError::element(
                    format!("lanelet {}", lanelets[li].osm_id),
                    format!("refers to missing regulatory element {r}"),
                ));
            };
            lanelets[li].regulatory_elements.push(ri);
        }
    }
    let mut regulatory_elements = regulatory_elements;
    for (ri, r) in regulatory_elements.iter_mut().enumerate() {
        for (li, l) in lanelets.iter().enumerate() {
            if l.regulatory_elements.contains(&ri) {
                r.lanelets.push(li);
            }
        }
    }
    attach_rules(&mut lanelets, &regulatory_elements);

    let line_strings: Vec<LineString> = doc
        .way_order
        .iter()
        .filter_map(|&id| {
            let w = &doc.ways[&id];
            let points = doc.way_points(id).ok()?;
            Some(LineString {
                osm_id: id,
                kind: w.tags.get("type").cloned().unwrap_or_default(),
                subtype: w.tags.get("subtype").cloned().unwrap_or_default(),
                points,
            })
        })
        .collect();
    let (min, max) = bbox(lanelets.iter().flat_map(|l| l.left.iter().chain(&l.right)));

    Ok(Map {
        name: name.to_owned(),
        lanelets,
        regulatory_elements,
        line_strings,
        reference_paths: Vec::new(),
        conflict_points: Vec::new(),
        paths_by_lanelet: Vec::new(),
        conflicts_by_path: Vec::new(),
        lanelet_by_osm_id,
        min,
        max,
        origin: doc.origin,
        projection: doc
            .projection
            .clone()
            .unwrap_or(super::Projection::Utm { origin: doc.origin }),
        id: 0,
    })
}

/// Lanelet2 stores each bound way once, possibly against the direction of travel. Make both
/// bounds run the same way, then pick the direction in which `left` is on the left.
fn orient(left: &mut Bound, right: &mut Bound) {
    let (l0, l1) = (left.points[0], left.points[left.points.len() - 1]);
    let (r0, r1) = (right.points[0], right.points[right.points.len() - 1]);
    if l0.distance(r0) + l1.distance(r1) > l0.distance(r1) + l1.distance(r0) {
        right.reverse();
    }
    let mid = |p: &[DVec2]| p[p.len() / 2];
    let dir = (left.points[left.points.len() - 1] + right.points[right.points.len() - 1])
        - (left.points[0] + right.points[0]);
    let across = mid(&left.points) - mid(&right.points);
    if dir.perp_dot(across) < 0.0 {
        left.reverse();
        right.reverse();
    }
}

/// Midpoints of both bounds resampled to the same number of points by arc length.
fn centerline(left: &[DVec2], right: &[DVec2]) -> Vec<DVec2> {
    let len = |p: &[DVec2]| p.windows(2).map(|w| w[0].distance(w[1])).sum::<f64>();
    let n = ((len(left).max(len(right)) / CENTERLINE_STEP_M).ceil() as usize).max(1) + 1;
    let l = resample(left, n);
    let r = resample(right, n);
    l.iter().zip(&r).map(|(a, b)| (*a + *b) * 0.5).collect()
}

/// `n` points evenly spaced by arc length along `p` (including both ends).
pub(crate) fn resample(p: &[DVec2], n: usize) -> Vec<DVec2> {
    let mut cum = Vec::with_capacity(p.len());
    cum.push(0.0);
    for w in p.windows(2) {
        let last = cum.last().copied().unwrap_or(0.0);
        cum.push(last + w[0].distance(w[1]));
    }
    let total = cum.last().copied().unwrap_or(0.0);
    let mut out = Vec::with_capacity(n);
    let mut seg = 0;
    for k in 0..n {
        let target = total * k as f64 / (n - 1).max(1) as f64;
        while seg + 2 < p.len() && cum[seg + 1] < target {
            seg += 1;
        }
        let span = cum[seg + 1] - cum[seg];
        let t = if span > 0.0 {
            ((target - cum[seg]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(p[seg].lerp(p[seg + 1], t));
    }
    out
}

fn bbox<'a>(points: impl Iterator<Item = &'a DVec2>) -> (DVec2, DVec2) {
    points.fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

/// Lanelet2's rule: B follows A when A's bounds end at the nodes where B's bounds start.
fn connect(lanelets: &mut [Lanelet], ends: &[(i64, i64, i64, i64)]) {
    let mut by_start: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, e) in ends.iter().enumerate() {
        by_start.entry((e.0, e.1)).or_default().push(i);
    }
    let n = lanelets.len();
    let mut succ: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (i, e) in ends.iter().enumerate() {
        if let Some(v) = by_start.get(&(e.2, e.3)) {
            succ[i].extend(v.iter().copied().filter(|&j| j != i));
        }
    }
    // Geometric fallback for lanelets that end in no shared nodes at all.
    let has_pred: Vec<bool> = (0..n)
        .map(|j| succ.iter().any(|s| s.contains(&j)))
        .collect();
    for i in 0..n {
        if !succ[i].is_empty() {
            continue;
        }
        let a = &lanelets[i].centerline;
        let (a_end, a_dir) = (
            a[a.len() - 1],
            (a[a.len() - 1] - a[a.len() - 2]).normalize_or_zero(),
        );
        for j in 0..n {
            if j == i || has_pred[j] {
                continue;
            }
            let b = &lanelets[j].centerline;
            let b_dir = (b[1] - b[0]).normalize_or_zero();
            if a_end.distance(b[0]) < JOIN_TOLERANCE_M && a_dir.dot(b_dir) > 0.7 {
                succ[i].push(j);
            }
        }
    }
    for (i, s) in succ.into_iter().enumerate() {
        for &j in &s {
            lanelets[j].predecessors.push(i);
        }
        lanelets[i].successors = s;
    }
}

fn regulatory(
    doc: &OsmDoc,
    lanelet_by_osm_id: &HashMap<i64, usize>,
) -> Result<Vec<RegulatoryElement>, MapError> {
    let mut out = Vec::new();
    for &rid in &doc.relation_order {
        let rel = &doc.relations[&rid];
        if rel.tags.get("type").map(String::as_str) != Some("regulatory_element") {
            continue;
        }
        let what = format!("regulatory element {rid}");
        let mut r = RegulatoryElement {
            osm_id: rid,
            subtype: rel.tags.get("subtype").cloned().unwrap_or_default(),
            ref_lines: Vec::new(),
            yield_lanelets: Vec::new(),
            right_of_way_lanelets: Vec::new(),
            lanelets: Vec::new(),
            speed_limit_mps: rel.tags.get("sign_type").and_then(|s| parse_speed(s)),
        };
        let mut seen_lines = Vec::new();
        for m in &rel.members {
            match (m.role.as_str(), m.kind.as_str()) {
                ("ref_line", "way") => {
                    // MA lists the same stop line several times; keep each once.
                    if seen_lines.contains(&m.reference) {
                        continue;
                    }
                    seen_lines.push(m.reference);
                    let pts = doc
                        .way_points(m.reference)
                        .map_err(|e| MapError::element(&what, format!("ref_line: {e}")))?;
                    let painted = doc.ways.get(&m.reference).is_some_and(|w| {
                        w.tags.get("type").map(String::as_str) == Some("stop_line")
                    });
                    r.ref_lines.push(RefLine {
                        points: pts,
                        painted,
                    });
                }
                (role @ ("yield" | "right_of_way"), "relation") => {
                    let li = *lanelet_by_osm_id.get(&m.reference).ok_or_else(|| {
                        MapError::element(
                            &what,
                            format!("{role} member {} is not a lanelet of this map", m.reference),
                        )
                    })?;
                    if role == "yield" {
                        r.yield_lanelets.push(li);
                    } else {
                        r.right_of_way_lanelets.push(li);
                    }
                }
                _ => {}
            }
        }
        out.push(r);
    }
    Ok(out)
}

/// "40mph", "25 mph", "50kmh", "50" (km/h) -> m/s.
fn parse_speed(s: &str) -> Option<f64> {
    let t = s.trim().to_ascii_lowercase();
    let digits: String = t
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    let v: f64 = digits.parse().ok()?;
    let unit = t[digits.len()..].trim();
    Some(if unit.starts_with("mph") {
        v * 0.44704
    } else {
        v / 3.6
    })
}

/// Speed limits and stop lines onto the lanelets they govern.
fn attach_rules(lanelets: &mut [Lanelet], regs: &[RegulatoryElement]) {
    for l in lanelets.iter_mut() {
        if let Some(v) = l
            .regulatory_elements
            .iter()
            .filter_map(|&ri| regs[ri].speed_limit_mps)
            .next_back()
        {
            l.speed_limit_mps = Some(v);
        }
    }
    // A stop line belongs to a yielding lanelet when it lies across that lanelet's end.
    for r in regs {
        for &li in &r.yield_lanelets {
            let l = &lanelets[li];
            let end = l.centerline[l.centerline.len() - 1];
            let best = r
                .ref_lines
                .iter()
                .filter(|line| line.points.len() >= 2)
                .map(|line| (line, distance_to_polyline(end, &line.points)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((
                RefLine {
                    points: line,
                    painted,
                },
                dist,
            )) = best
                && dist < 5.0
            {
                let (a, b) = (line[0], line[line.len() - 1]);
                let dir = l.centerline[l.centerline.len() - 1] - l.centerline[0];
                // Order the ends left to right across the direction of travel.
                let ordered = if dir.perp_dot(b - a) < 0.0 {
                    [a, b]
                } else {
                    [b, a]
                };
                lanelets[li].stop_line = Some(ordered);
                lanelets[li].full_stop = *painted || r.subtype == "all_way_stop";
            }
        }
    }
}

pub(crate) fn distance_to_polyline(p: DVec2, line: &[DVec2]) -> f64 {
    line.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let ab = b - a;
            let t = ((p - a).dot(ab) / ab.length_squared().max(1e-12)).clamp(0.0, 1.0);
            p.distance(a + ab * t)
        })
        .fold(f64::INFINITY, f64::min)
}
