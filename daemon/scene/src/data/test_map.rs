//! Small hand-made maps for tests.

// Test data built here, never input from outside: a failure is a bug in the test map.
#![allow(clippy::unwrap_used)]

use glam::DVec2;

use crate::map::Map;
use crate::map::projection::Projector;

/// OSM text of roads given as centreline polylines, one 3.5 m wide lanelet per segment,
/// consecutive lanelets sharing their end nodes.
pub fn osm(roads: &[Vec<DVec2>]) -> String {
    let wide: Vec<(Vec<DVec2>, f64)> = roads.iter().map(|r| (r.clone(), 3.5)).collect();
    osm_with_widths(&wide)
}

/// [`osm`] with each road's lanelet width given.
pub fn osm_with_widths(roads: &[(Vec<DVec2>, f64)]) -> String {
    let proj = Projector::default();
    let (mut nodes, mut ways, mut rels) = (String::new(), String::new(), String::new());
    let mut next_id = 1i64;
    let mut id = || {
        next_id += 1;
        next_id
    };
    for (road, width) in roads {
        let mut ends = Vec::new();
        for (i, &p) in road.iter().enumerate() {
            let dir_in = (i > 0).then(|| (p - road[i - 1]).normalize());
            let dir_out = road.get(i + 1).map(|&q| (q - p).normalize());
            let dir = (dir_in.unwrap_or(DVec2::ZERO) + dir_out.unwrap_or(DVec2::ZERO)).normalize();
            let n = dir.perp() * (0.5 * width);
            let mut node = |q: DVec2| {
                let k = id();
                let (lat, lon) = proj.inverse(q);
                nodes += &format!("<node id=\"{k}\" lat=\"{lat:.11}\" lon=\"{lon:.11}\"/>\n");
                k
            };
            ends.push((node(p + n), node(p - n)));
        }
        for w in ends.windows(2) {
            let (left, right, rel) = (id(), id(), id());
            ways += &format!(
                "<way id=\"{left}\"><nd ref=\"{}\"/><nd ref=\"{}\"/></way>\n",
                w[0].0, w[1].0
            );
            ways += &format!(
                "<way id=\"{right}\"><nd ref=\"{}\"/><nd ref=\"{}\"/></way>\n",
                w[0].1, w[1].1
            );
            rels += &format!(
                "<relation id=\"{rel}\"><member type=\"way\" ref=\"{left}\" role=\"left\"/>\
                 <member type=\"way\" ref=\"{right}\" role=\"right\"/>\
                 <tag k=\"type\" v=\"lanelet\"/><tag k=\"subtype\" v=\"road\"/></relation>\n"
            );
        }
    }
    format!("<?xml version=\"1.0\"?>\n<osm version=\"0.6\">\n{nodes}{ways}{rels}</osm>\n")
}

pub fn v(x: f64, y: f64) -> DVec2 {
    DVec2::new(x, y)
}

/// A west-east road and a south-north road crossing at (1000, 1000).
pub fn crossing() -> Map {
    let text = osm(&[
        vec![v(960.0, 1000.0), v(1000.0, 1000.0), v(1040.0, 1000.0)],
        vec![v(1000.0, 960.0), v(1000.0, 995.0), v(1000.0, 1040.0)],
    ]);
    Map::from_osm_str("crossing", &text).unwrap()
}
