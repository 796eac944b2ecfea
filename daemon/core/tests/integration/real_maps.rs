//! Checks on the real INTERACTION maps, when the development data is present beside the
//! project (`../shared/data/interaction`); each map absent prints a SKIP line, so a bare clone
//! still passes and says so.

use crate::common;

use hatn_core::frenet::Frenet;
use hatn_core::map::Map;

fn real_map(name: &str) -> Option<Map> {
    let path = common::interaction("real_maps", &format!("maps/{name}"))?;
    Some(Map::load(&path).expect("the real map loads"))
}

/// Frenet round trip over every reference path, within a lane width of the centreline.
fn max_round_trip_error(map: &Map) -> f64 {
    let mut worst: f64 = 0.0;
    for p in &map.reference_paths {
        let mut s = 0.0;
        while s < p.length() {
            for d in [-1.75, -0.8, 0.0, 0.8, 1.75] {
                let xy = p.line.to_cartesian(Frenet { s, d });
                let f = p.line.project_near(xy, s - 5.0, s + 5.0);
                worst = worst.max(p.line.to_cartesian(f).distance(xy));
                worst = worst.max((f.s - s).abs()).max((f.d - d).abs());
            }
            s += 0.37;
        }
    }
    worst
}

#[test]
fn real_maps_load_with_paths_conflicts_and_stop_lines() {
    for (name, min_paths) in [
        ("DR_USA_Intersection_MA.osm", 15),
        ("DR_USA_Roundabout_SR.osm", 12),
    ] {
        let Some(map) = real_map(name) else { continue };
        assert!(map.reference_paths.len() >= min_paths, "{name}");
        assert!(!map.conflict_points.is_empty(), "{name}");
        assert!(
            map.reference_paths
                .iter()
                .any(|p| !p.stop_line_s.is_empty()),
            "{name}"
        );
        let err = max_round_trip_error(&map);
        assert!(err < 0.01, "{name}: Frenet round trip off by {err} m");
    }
}
