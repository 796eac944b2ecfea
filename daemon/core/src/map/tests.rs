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
