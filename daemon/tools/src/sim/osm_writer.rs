//! Writes a [`Layout`] as Lanelet2 OSM XML in the layout of the INTERACTION maps: lat/lon
//! nodes (the inverse of the UTM projector the loader uses), then ways, then relations
//! (lanelets, then regulatory elements), ids in the same ranges as the real files.

use std::fmt::Write as _;

use super::layout::{Layout, MemberRef};
use hatn_core::map::projection::Projector;

pub const NODE_ID0: i64 = 1000;
pub const WAY_ID0: i64 = 10000;
pub const LANELET_ID0: i64 = 30000;
pub const REGULATORY_ID0: i64 = 50000;

pub fn lanelet_osm_id(index: usize) -> i64 {
    LANELET_ID0 + index as i64
}

/// The whole document; deterministic (fixed order, exact float formatting).
pub fn write_osm(map: &Layout) -> String {
    let projector = Projector::default();
    let mut out = String::with_capacity(256 * (map.nodes.len() + map.ways.len()));
    out.push_str("<?xml version=\"1.0\"?>\n<osm version=\"0.6\" generator=\"hatn-sim\">\n");
    for (i, &p) in map.nodes.iter().enumerate() {
        let (lat, lon) = projector.inverse(p);
        let _ = writeln!(
            out,
            "  <node id=\"{}\" visible=\"true\" version=\"1\" lat=\"{lat:.11}\" lon=\"{lon:.11}\" />",
            NODE_ID0 + i as i64
        );
    }
    for (i, w) in map.ways.iter().enumerate() {
        let _ = writeln!(
            out,
            "  <way id=\"{}\" visible=\"true\" version=\"1\">",
            WAY_ID0 + i as i64
        );
        for &n in &w.nodes {
            let _ = writeln!(out, "    <nd ref=\"{}\" />", NODE_ID0 + n as i64);
        }
        write_tags(&mut out, &w.tags);
        out.push_str("  </way>\n");
    }
    for (i, l) in map.lanelets.iter().enumerate() {
        let _ = writeln!(
            out,
            "  <relation id=\"{}\" visible=\"true\" version=\"1\">",
            lanelet_osm_id(i)
        );
        let _ = writeln!(
            out,
            "    <member type=\"way\" ref=\"{}\" role=\"left\" />",
            WAY_ID0 + l.left as i64
        );
        let _ = writeln!(
            out,
            "    <member type=\"way\" ref=\"{}\" role=\"right\" />",
            WAY_ID0 + l.right as i64
        );
        for &r in &l.regulatory {
            let _ = writeln!(
                out,
                "    <member type=\"relation\" ref=\"{}\" role=\"regulatory_element\" />",
                REGULATORY_ID0 + r as i64
            );
        }
        write_tags(
            &mut out,
            &[
                ("location", "urban"),
                ("one_way", "yes"),
                ("region", "us-ca"),
                ("subtype", "road"),
                ("type", "lanelet"),
            ],
        );
        out.push_str("  </relation>\n");
    }
    for (i, r) in map.regulatory.iter().enumerate() {
        let _ = writeln!(
            out,
            "  <relation id=\"{}\" visible=\"true\" version=\"1\">",
            REGULATORY_ID0 + i as i64
        );
        for &(m, role) in &r.members {
            let (kind, id) = match m {
                MemberRef::Way(w) => ("way", WAY_ID0 + w as i64),
                MemberRef::Lanelet(l) => ("relation", lanelet_osm_id(l)),
            };
            let _ = writeln!(
                out,
                "    <member type=\"{kind}\" ref=\"{id}\" role=\"{role}\" />"
            );
        }
        write_tags(&mut out, &r.tags);
        out.push_str("  </relation>\n");
    }
    out.push_str("</osm>\n");
    out
}

fn write_tags(out: &mut String, tags: &[(&str, &str)]) {
    for (k, v) in tags {
        let _ = writeln!(out, "    <tag k=\"{k}\" v=\"{v}\" />");
    }
}
