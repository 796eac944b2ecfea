//! The map as one scene update: lanelet bounds, reference paths, stop lines, conflict points.

use foxglove::messages::{CylinderPrimitive, SceneEntity, SceneUpdate, Vector3, line_primitive};
use glam::DVec2;
use hatn_core::map::{ConflictKind, Map};
use plotters::prelude::RGBColor;

use super::{FRAME_ID, kv, line_at, pose, rgba, timestamp};
use crate::render::style;

/// Lanes a little below the predictions, so lines drawn at z = 0 stay on top.
const MAP_Z: f64 = -0.05;

fn entity(id: &str, stamp_ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: FRAME_ID.to_owned(),
        id: id.to_owned(),
        // No lifetime: the map stays until replaced.
        lifetime: None,
        frame_locked: true,
        ..Default::default()
    }
}

/// The map's scene, stamped `stamp_ns` (Unix nanoseconds). Entities: `map/lanelets` (every
/// lanelet's left and right bound), `map/path/<id>` (each reference path's centreline),
/// `map/stop_lines`, `map/conflicts` (crossings red, merges orange).
pub fn map_update(map: &Map, stamp_ns: u64) -> SceneUpdate {
    let mut entities = Vec::new();

    let mut lanes = entity("map/lanelets", stamp_ns);
    lanes.metadata = vec![kv("map", &map.name), kv("lanelets", map.lanelets.len())];
    for l in &map.lanelets {
        let c = if l.subtype == "crosswalk" {
            style::CROSSWALK
        } else {
            RGBColor(120, 120, 120)
        };
        lanes.lines.push(line_at(
            MAP_Z,
            line_primitive::Type::LineStrip,
            &l.left,
            0.12,
            c,
            0.9,
        ));
        lanes.lines.push(line_at(
            MAP_Z,
            line_primitive::Type::LineStrip,
            &l.right,
            0.12,
            c,
            0.9,
        ));
    }
    entities.push(lanes);

    for p in &map.reference_paths {
        // The mapped part only: the line's straight extensions run off the map.
        let len = p.length();
        let pts: Vec<DVec2> = p
            .line
            .points()
            .iter()
            .zip(p.line.arc_lengths())
            .filter(|&(_, &s)| (0.0..=len).contains(&s))
            .map(|(q, _)| *q)
            .collect();
        let mut e = entity(&format!("map/path/{}", p.id), stamp_ns);
        e.metadata = vec![
            kv("path_id", p.id),
            kv("length_m", format!("{len:.1}")),
            kv("lanelets", p.lanelets.len()),
        ];
        e.lines.push(line_at(
            MAP_Z,
            line_primitive::Type::LineStrip,
            &pts,
            0.08,
            RGBColor(90, 120, 200),
            0.5,
        ));
        entities.push(e);
    }

    let mut stops = entity("map/stop_lines", stamp_ns);
    let stop_points: Vec<DVec2> = map
        .lanelets
        .iter()
        .filter_map(|l| l.stop_line)
        .flatten()
        .collect();
    if !stop_points.is_empty() {
        stops.lines.push(line_at(
            MAP_Z,
            line_primitive::Type::LineList,
            &stop_points,
            0.3,
            RGBColor(200, 0, 0),
            0.9,
        ));
    }
    entities.push(stops);

    let mut conflicts = entity("map/conflicts", stamp_ns);
    conflicts.metadata = vec![kv("conflict_points", map.conflict_points.len())];
    for c in &map.conflict_points {
        let color = match c.kind {
            ConflictKind::Crossing => style::CROSSING_MARK,
            ConflictKind::Merging => style::MERGING_MARK,
        };
        conflicts.cylinders.push(CylinderPrimitive {
            pose: Some(pose(c.position.x, c.position.y, MAP_Z, 0.0)),
            size: Some(Vector3 {
                x: 1.0,
                y: 1.0,
                z: 0.05,
            }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: Some(rgba(color, 0.85)),
        });
    }
    entities.push(conflicts);

    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}
