//! Loader tests on small hand-written maps.

use glam::DVec2;

use super::projection::Projector;
use super::{ConflictKind, Map, MapError};

/// Builds OSM text: nodes from local coordinates, ways of node ids, lanelets of (left, right) ways.
struct Osm {
    nodes: Vec<(i64, DVec2)>,
    ways: Vec<(i64, Vec<i64>)>,
    lanelets: Vec<(i64, i64, i64)>,
}

impl Osm {
    fn new() -> Self {
        Self {
            nodes: Vec::new(),
            ways: Vec::new(),
            lanelets: Vec::new(),
        }
    }

    fn node(&mut self, x: f64, y: f64) -> i64 {
        let id = 1000 + self.nodes.len() as i64;
        self.nodes.push((id, DVec2::new(x, y)));
        id
    }

    fn way(&mut self, nodes: &[i64]) -> i64 {
        let id = 5000 + self.ways.len() as i64;
        self.ways.push((id, nodes.to_vec()));
        id
    }

    /// A straight lanelet from `a` to `b`, 3.5 m wide, whose bounds start at the given nodes
    /// (or new ones); returns (lanelet id, left end node, right end node).
    fn lanelet(&mut self, a: DVec2, b: DVec2, start: Option<(i64, i64)>) -> (i64, i64, i64) {
        let n = (b - a).normalize().perp() * 1.75;
        let (l0, r0) = start.unwrap_or_else(|| {
            (
                self.node((a + n).x, (a + n).y),
                self.node((a - n).x, (a - n).y),
            )
        });
        let l1 = self.node((b + n).x, (b + n).y);
        let r1 = self.node((b - n).x, (b - n).y);
        let left = self.way(&[l0, l1]);
        // Right bound stored backwards, as Lanelet2 files often do.
        let right = self.way(&[r1, r0]);
        let id = 30000 + self.lanelets.len() as i64;
        self.lanelets.push((id, left, right));
        (id, l1, r1)
    }

    fn text(&self) -> String {
        let p = Projector::default();
        let mut s = String::from("<?xml version=\"1.0\"?>\n<osm version=\"0.6\">\n");
        for (id, xy) in &self.nodes {
            let (lat, lon) = p.inverse(*xy);
            s += &format!("<node id=\"{id}\" lat=\"{lat:.11}\" lon=\"{lon:.11}\"/>\n");
        }
        for (id, nodes) in &self.ways {
            s += &format!("<way id=\"{id}\">");
            for n in nodes {
                s += &format!("<nd ref=\"{n}\"/>");
            }
            s += "<tag k=\"type\" v=\"line_thin\"/></way>\n";
        }
        for (id, l, r) in &self.lanelets {
            s += &format!(
                "<relation id=\"{id}\"><member type=\"way\" ref=\"{l}\" role=\"left\"/><member type=\"way\" ref=\"{r}\" role=\"right\"/><tag k=\"type\" v=\"lanelet\"/><tag k=\"subtype\" v=\"road\"/></relation>\n"
            );
        }
        s + "</osm>\n"
    }
}

/// A west->east road and a south->north road crossing at (1000, 1000), two lanelets each.
fn crossing() -> Osm {
    let mut o = Osm::new();
    let c = DVec2::new(1000.0, 1000.0);
    let (_, l, r) = o.lanelet(c + DVec2::new(-40.0, 0.0), c, None);
    o.lanelet(c, c + DVec2::new(40.0, 0.0), Some((l, r)));
    let (_, l, r) = o.lanelet(c + DVec2::new(0.0, -40.0), c + DVec2::new(0.0, -5.0), None);
    o.lanelet(
        c + DVec2::new(0.0, -5.0),
        c + DVec2::new(0.0, 40.0),
        Some((l, r)),
    );
    o
}

#[test]
fn crossing_roads_give_two_paths_and_one_crossing() {
    let map = Map::from_osm_str("x", &crossing().text()).unwrap();
    assert_eq!(map.lanelets.len(), 4);
    assert_eq!(map.reference_paths.len(), 2);
    assert!(map.reference_paths.iter().all(|p| p.lanelets.len() == 2));
    assert_eq!(map.conflict_points.len(), 1);
    let c = map.conflict_points[0];
    assert_eq!(c.kind, ConflictKind::Crossing);
    assert!(c.position.distance(DVec2::new(1000.0, 1000.0)) < 0.01);
    assert!((c.s_a - 40.0).abs() < 0.01 && (c.s_b - 40.0).abs() < 0.01);
    // The reversed right bound was re-oriented: the path runs west to east.
    let east = map
        .reference_paths
        .iter()
        .find(|p| p.line.tangent_at(1.0).x > 0.9)
        .unwrap();
    assert!((east.line.point_at(0.0) - DVec2::new(960.0, 1000.0)).length() < 0.01);
    assert_eq!(map.conflicts_on(east.id).count(), 1);
}

#[test]
fn two_roads_joining_one_merge() {
    let mut o = Osm::new();
    let m = DVec2::new(1000.0, 1000.0);
    let (_, l, r) = o.lanelet(m + DVec2::new(-30.0, 0.0), m, None);
    let (_, l2, r2) = o.lanelet(m, m + DVec2::new(30.0, 0.0), Some((l, r)));
    let _ = (l2, r2);
    // A second lanelet arriving from the south-west ends on the same nodes.
    let a = m + DVec2::new(-25.0, -20.0);
    let n = (m - a).normalize().perp() * 1.75;
    let la = o.node((a + n).x, (a + n).y);
    let ra = o.node((a - n).x, (a - n).y);
    let left = o.way(&[la, l]);
    let right = o.way(&[ra, r]);
    o.lanelets.push((39999, left, right));
    let map = Map::from_osm_str("merge", &o.text()).unwrap();
    assert_eq!(map.reference_paths.len(), 2);
    let merges: Vec<_> = map
        .conflict_points
        .iter()
        .filter(|c| c.kind == ConflictKind::Merging)
        .collect();
    assert_eq!(merges.len(), 1);
    assert!(merges[0].position.distance(m) < 0.01);
    assert_eq!(
        map.conflict_points.len(),
        1,
        "a merge is not also a crossing"
    );
}

#[test]
fn stop_lines_are_told_from_yield_lines() {
    // One road of two lanelets; the first yields at a line across its end. Drawn as a
    // `stop_line`, traffic halts there; drawn `virtual` (a roundabout's entry), it merges.
    for (kind, full_stop) in [("stop_line", true), ("virtual", false)] {
        let mut o = Osm::new();
        let m = DVec2::new(1000.0, 1000.0);
        let (first, l, r) = o.lanelet(m + DVec2::new(-40.0, 0.0), m, None);
        o.lanelet(m, m + DVec2::new(40.0, 0.0), Some((l, r)));
        let line = o.way(&[l, r]);
        let text = o.text().replace(
            &format!("<way id=\"{line}\"><nd ref=\"{l}\"/><nd ref=\"{r}\"/><tag k=\"type\" v=\"line_thin\"/>"),
            &format!("<way id=\"{line}\"><nd ref=\"{l}\"/><nd ref=\"{r}\"/><tag k=\"type\" v=\"{kind}\"/>"),
        );
        let rule = format!(
            "<relation id=\"50000\"><member type=\"way\" ref=\"{line}\" role=\"ref_line\"/><member type=\"relation\" ref=\"{first}\" role=\"yield\"/><tag k=\"type\" v=\"regulatory_element\"/><tag k=\"subtype\" v=\"right_of_way\"/></relation>\n</osm>"
        );
        let text = text.replace("</osm>", &rule);
        let map = Map::from_osm_str("rule", &text).unwrap();
        let path = &map.reference_paths[0];
        assert_eq!(path.stop_line_s.len(), 1, "{kind}");
        assert!((path.stop_line_s[0] - 40.0).abs() < 0.01, "{kind}");
        let expect: &[f64] = if full_stop { &path.stop_line_s } else { &[] };
        assert_eq!(path.full_stop_s, expect, "{kind}");
    }
}

#[test]
fn bad_maps_name_the_element() {
    let err = Map::from_osm_str("x", "not xml").unwrap_err();
    assert!(matches!(err, MapError::Xml(_)));

    let text = crossing()
        .text()
        .replace("<nd ref=\"1000\"/>", "<nd ref=\"424242\"/>");
    let err = Map::from_osm_str("x", &text).unwrap_err().to_string();
    assert!(
        err.contains("lanelet 30000") && err.contains("424242"),
        "{err}"
    );

    let text = crossing().text().replace(
        "ref=\"5001\" role=\"right\"",
        "ref=\"5001\" role=\"nothing\"",
    );
    let err = Map::from_osm_str("x", &text).unwrap_err().to_string();
    assert!(
        err.contains("lanelet 30000") && err.contains("right"),
        "{err}"
    );

    let text = crossing().text().replace("lat=\"", "lat=\"x");
    let err = Map::from_osm_str("x", &text).unwrap_err().to_string();
    assert!(err.contains("node 1000"), "{err}");

    let err = Map::from_osm_str("x", "<osm></osm>").unwrap_err();
    assert!(matches!(err, MapError::NoLanelets));

    let err = Map::load(std::path::Path::new("/nonexistent/m.osm"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("/nonexistent/m.osm"), "{err}");
}

#[test]
fn containment_agrees_with_the_polygon() {
    let map = Map::from_osm_str("x", &crossing().text()).unwrap();
    for l in &map.lanelets {
        for k in 0..400 {
            let p = DVec2::new(955.0 + (k % 20) as f64 * 4.5, 955.0 + (k / 20) as f64 * 4.5);
            assert_eq!(l.contains(p), super::point_in_polygon(p, &l.polygon()));
        }
        assert!(l.contains(l.centerline[l.centerline.len() / 2]));
    }
}

/// One lanelet bending 90 degrees left on a radius of 25 m, bounds sampled unevenly (every
/// 0.7 to 4 m, left and right differently) and jittered by up to 8 cm, between 30 m straights.
fn jittered_bend() -> Osm {
    let mut o = Osm::new();
    let centre = |t: f64| -> (DVec2, DVec2) {
        // t in metres along the centreline: straight, arc, straight; returns (point, left normal).
        let r = 25.0;
        let arc = std::f64::consts::FRAC_PI_2 * r;
        if t < 30.0 {
            (DVec2::new(1000.0 + t, 1000.0), DVec2::Y)
        } else if t < 30.0 + arc {
            let a = (t - 30.0) / r;
            let c = DVec2::new(1030.0, 1000.0 + r);
            (
                c + DVec2::new(a.sin(), -a.cos()) * r,
                DVec2::new(-a.sin(), a.cos()),
            )
        } else {
            (
                DVec2::new(1030.0 + r, 1000.0 + r + (t - 30.0 - arc)),
                DVec2::NEG_X,
            )
        }
    };
    let total = 60.0 + std::f64::consts::FRAC_PI_2 * 25.0;
    let mut state = 7u64;
    let mut rand = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut bound = |side: f64, o: &mut Osm| {
        let mut ids = Vec::new();
        let mut t = 0.0;
        loop {
            let (p, n) = centre(t);
            let jitter = DVec2::new(rand() - 0.5, rand() - 0.5) * 0.16;
            let q = p + n * (1.75 * side) + jitter;
            ids.push(o.node(q.x, q.y));
            if t >= total {
                break;
            }
            t = (t + 0.7 + 3.3 * rand()).min(total);
        }
        o.way(&ids)
    };
    let left = bound(1.0, &mut o);
    let right = bound(-1.0, &mut o);
    o.lanelets.push((30000, left, right));
    o
}

#[test]
fn a_lanelet_with_jittered_bounds_gives_a_smooth_path() {
    let map = Map::from_osm_str("bend", &jittered_bend().text()).unwrap();
    assert_eq!(map.reference_paths.len(), 1);
    let p = map.path(0);
    // The raw centreline zig-zags by centimetres over metres (curvature of several 1/m at its
    // vertices); the path's curvature stays near the bend's 1/25 m and changes gradually.
    let line = &p.line;
    let mut prev: Option<f64> = None;
    let mut s = line.start();
    while s < line.length() {
        let k = line.curvature_at(s);
        assert!(k.abs() < 0.06, "curvature {k} at s = {s}");
        if let Some(q) = prev {
            assert!(
                (k - q).abs() < 0.01,
                "curvature jumps {q} -> {k} at s = {s}"
            );
        }
        prev = Some(k);
        s += 0.5;
    }
    // The 60 m smoothing rounds the straight-to-arc joints (a step in curvature) as a
    // transition curve would, by about 0.6 m; the jitter itself moves it by centimetres.
    assert!(
        p.max_offset_from_centreline_m < 1.0,
        "{}",
        p.max_offset_from_centreline_m
    );
    // Still the bend: heading turns from east to north, the path is the lane's length.
    assert!(line.tangent_at(1.0).x > 0.99 && line.tangent_at(p.length() - 1.0).y > 0.99);
    let expect = 60.0 + std::f64::consts::FRAC_PI_2 * 25.0;
    assert!(
        (p.length() - expect).abs() < 1.0,
        "{} vs {expect}",
        p.length()
    );
}

#[test]
fn travelling_past_the_last_lanelet_stays_on_the_extended_path() {
    let map = Map::from_osm_str("bend", &jittered_bend().text()).unwrap();
    let p = map.path(0);
    let line = &p.line;
    assert!(line.length() >= p.length() + super::paths::EXTEND_AFTER_M - 1.0);
    assert!(line.start() <= -super::paths::EXTEND_BEFORE_M + 1.0);
    // A car 0.5 m right of the centreline at 20 m/s from 10 m before the exit, straight on
    // north: 3 s later it is 50 m past the map's end, still beside the line (the extension's
    // heading is fitted to jittered bounds), every point with one (s, d) that maps back.
    let end = line.point_at(p.length());
    let mut prev = line.project_near(end + DVec2::new(0.5, -10.0), p.length() - 15.0, p.length());
    for k in 1..=30 {
        let q = end + DVec2::new(0.5, -10.0 + 2.0 * k as f64);
        let f = line.project_near(q, prev.s - 3.0, prev.s + 3.0);
        assert!((f.d + 0.5).abs() < 0.25, "step {k}: d = {}", f.d);
        assert!(
            f.s > prev.s && f.s <= line.length(),
            "step {k}: s = {}",
            f.s
        );
        assert!(line.to_cartesian(f).distance(q) < 1e-6);
        prev = f;
    }
    // Nothing but this path: no conflicts found on the extension.
    assert!(map.conflict_points.is_empty());
}

#[test]
fn the_origin_comes_from_the_map_or_the_caller() {
    use super::Origin;
    // INTERACTION-style: nodes near lat/lon (0, 0) keep the (0, 0) origin and their metres.
    let map = Map::from_osm_str("x", &crossing().text()).unwrap();
    assert_eq!(map.origin, (0.0, 0.0));
    assert!(
        (map.min - DVec2::new(960.0, 960.0)).length() < 0.01,
        "{}",
        map.min
    );
    // The same roads in Munich, projected with an origin there: the loader finds an origin
    // in the map's middle, so coordinates stay local (and f32 keeps centimetres).
    let munich = Projector::with_origin(48.137, 11.575);
    let text = crossing().text();
    let re_projected = reproject(&text, &Projector::default(), &munich);
    let far = Map::from_osm_str("m", &re_projected).unwrap();
    assert!((far.origin.0 - 48.137).abs() < 0.02 && (far.origin.1 - 11.575).abs() < 0.02);
    assert!(
        far.min.length() < 100.0 && far.max.length() < 100.0,
        "{} {}",
        far.min,
        far.max
    );
    assert_eq!(far.reference_paths.len(), 2);
    // The crossing is 40 m into both roads, wherever the frame's origin is.
    let c = far.conflict_points[0];
    assert!((c.s_a - 40.0).abs() < 0.05 && (c.s_b - 40.0).abs() < 0.05);
    // An explicit origin wins; one given in the map (a geoReference) too.
    let given = Map::from_osm_str_with("m", &re_projected, Origin::LatLon(48.137, 11.575)).unwrap();
    assert_eq!(given.origin, (48.137, 11.575));
    assert!((given.min - map.min).length() < 0.05, "{}", given.min);
    let tagged = re_projected.replace(
        "<osm version=\"0.6\">",
        "<osm version=\"0.6\"><geoReference v=\"+proj=tmerc +lat_0=48.137 +lon_0=11.575\"/>",
    );
    let declared = Map::from_osm_str("m", &tagged).unwrap();
    assert_eq!(declared.origin, (48.137, 11.575));
}

/// `text` with every node's lat/lon moved from projector `from`'s frame to `to`'s.
fn reproject(text: &str, from: &Projector, to: &Projector) -> String {
    text.lines()
        .map(|line| {
            let (Some(a), Some(b)) = (line.find("lat=\""), line.find("lon=\"")) else {
                return line.to_owned();
            };
            let num = |from_idx: usize| -> f64 {
                let rest = &line[from_idx + 5..];
                rest[..rest.find('"').unwrap()].parse().unwrap()
            };
            let xy = from.forward(num(a), num(b));
            let (lat, lon) = to.inverse(xy);
            let id_end = line.find(" lat=").unwrap();
            format!("{} lat=\"{lat:.11}\" lon=\"{lon:.11}\"/>", &line[..id_end])
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn local_x_and_local_y_are_taken_as_given() {
    use super::{Projection, ProjectionSetting};
    let text = crossing().text();
    // Tags 5 km from where the lat/lon would put each node: the tags win.
    let tagged = with_local_tags(&text, DVec2::new(5000.0, -5000.0));
    let map = Map::from_osm_str("m", &tagged).unwrap();
    assert_eq!(map.projection, Projection::Local);
    let plain = Map::from_osm_str("m", &text).unwrap();
    assert!((map.min - plain.min - DVec2::new(5000.0, -5000.0)).length() < 1e-6);
    // Asked for UTM, the tags are ignored.
    let utm = Map::from_osm_str_with("m", &tagged, ProjectionSetting::Utm(None)).unwrap();
    assert!((utm.min - plain.min).length() < 1e-9);
    // Some nodes tagged, others not: not a local map; asked for one, an error.
    let mut lines: Vec<&str> = tagged.lines().collect();
    let last = lines.iter().rposition(|l| l.contains("<node")).unwrap();
    lines[last] = text.lines().nth(last).unwrap();
    let partly = lines.join("\n");
    assert!(matches!(
        Map::from_osm_str("m", &partly).unwrap().projection,
        Projection::Utm { .. }
    ));
    let e = Map::from_osm_str_with("m", &partly, ProjectionSetting::Local).unwrap_err();
    assert!(e.to_string().contains("local_x"), "{e}");
    let half = text.replacen("/>", "><tag k=\"local_x\" v=\"1\"/></node>", 1);
    let e = Map::from_osm_str("m", &half).unwrap_err();
    assert!(e.to_string().contains("without the other"), "{e}");
}

/// `text` with `local_x`/`local_y` tags on every node: its position plus `shift`.
fn with_local_tags(text: &str, shift: DVec2) -> String {
    let p = Projector::default();
    text.lines()
        .map(|line| {
            let (Some(a), Some(b)) = (line.find("lat=\""), line.find("lon=\"")) else {
                return line.to_owned();
            };
            let num = |from_idx: usize| -> f64 {
                let rest = &line[from_idx + 5..];
                rest[..rest.find('"').unwrap()].parse().unwrap()
            };
            let xy = p.forward(num(a), num(b)) + shift;
            format!(
                "{}><tag k=\"local_x\" v=\"{}\"/><tag k=\"local_y\" v=\"{}\"/></node>",
                line.trim_end().trim_end_matches("/>"),
                xy.x,
                xy.y
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn autowares_projector_info_beside_the_file_states_the_projection() {
    use super::{Projection, ProjectionSetting};
    use crate::map::projection::MgrsGrid;
    // The crossing drawn in Tokyo's 54SUE square, with its lat/lon; the yaml says MGRS.
    let grid: MgrsGrid = "54SUE".parse().unwrap();
    let mgrs = Projector::new(&Projection::Mgrs { grid: grid.clone() });
    let text = reproject(&crossing().text(), &Projector::default(), &mgrs);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("lanelet2_map.osm");
    std::fs::write(&path, &text).unwrap();
    // Without the yaml: UTM about the middle of the nodes.
    let utm = Map::load(&path).unwrap();
    assert!(matches!(utm.projection, Projection::Utm { .. }));
    std::fs::write(
        dir.path().join("map_projector_info.yaml"),
        "projector_type: MGRS\nvertical_datum: WGS84\nmgrs_grid: 54SUE\n",
    )
    .unwrap();
    let map = Map::load(&path).unwrap();
    assert_eq!(map.projection, Projection::Mgrs { grid });
    let plain = Map::from_osm_str("m", &crossing().text()).unwrap();
    assert!((map.min - plain.min).length() < 0.01, "{}", map.min);
    assert_ne!(map.id, utm.id);
    // --projection wins over the yaml.
    let over = Map::load_with(&path, ProjectionSetting::Utm(None)).unwrap();
    assert_eq!(over.projection, utm.projection);
    assert_eq!(over.id, utm.id);
    // A yaml that says nothing usable is an error naming it.
    std::fs::write(
        dir.path().join("map_projector_info.yaml"),
        "projector_type: LocalCartesian\n",
    )
    .unwrap();
    let e = Map::load(&path).unwrap_err().to_string();
    assert!(
        e.contains("map_projector_info.yaml") && e.contains("LocalCartesian"),
        "{e}"
    );
}

#[test]
fn the_map_id_is_the_file_and_the_projection() {
    use super::ProjectionSetting;
    let text = crossing().text();
    let a = Map::from_osm_str("a", &text).unwrap();
    let b = Map::from_osm_str("b", &text).unwrap();
    assert_eq!(a.id, b.id);
    assert_ne!(a.id, 0);
    // The same projection stated another way is the same map.
    let utm = Map::from_osm_str_with("a", &text, ProjectionSetting::Utm(Some((0.0, 0.0)))).unwrap();
    assert_eq!(utm.id, a.id);
    let moved =
        Map::from_osm_str_with("a", &text, ProjectionSetting::Utm(Some((0.0, 0.001)))).unwrap();
    assert_ne!(moved.id, a.id);
    // Another file (the same roads, other bytes) is another map.
    let other = Map::from_osm_str("a", &text.replace('\n', "\n ")).unwrap();
    assert_ne!(other.id, a.id);
}
