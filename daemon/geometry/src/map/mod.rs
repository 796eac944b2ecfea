//! Lanelet2 maps: lanelets, routing graph, reference paths, conflict points.
//!
//! Loading runs once at start-up (daemon) or per command (offline tools), so this module
//! favours clarity over speed; the per-tick queries (`lanelets_at`, path look-ups) are cheap.

mod conflicts;
mod lanelets;
mod osm;
pub mod paths;
pub mod projection;
mod smooth;

use std::collections::HashMap;
use std::path::Path;

use glam::DVec2;

use crate::frenet::Polyline;

pub use conflicts::{ConflictKind, ConflictPoint};
pub use osm::MapError;
pub use projection::{Origin, Projection, ProjectionSetting};

/// Index of a lanelet in [`Map::lanelets`].
pub type LaneletIdx = usize;
/// Id of a reference path: its index in [`Map::reference_paths`].
pub type PathId = u32;

/// One Lanelet2 lanelet, bounds oriented in the direction of travel, map frame (metres).
#[derive(Debug, Clone)]
pub struct Lanelet {
    /// The OSM relation id.
    pub osm_id: i64,
    pub left: Vec<DVec2>,
    pub right: Vec<DVec2>,
    /// Midpoints of the bounds, resampled; runs in the direction of travel.
    pub centerline: Vec<DVec2>,
    pub successors: Vec<LaneletIdx>,
    pub predecessors: Vec<LaneletIdx>,
    /// Lanelet2 `subtype` (road, crosswalk, ...).
    pub subtype: String,
    pub speed_limit_mps: Option<f64>,
    /// Indices into [`Map::regulatory_elements`].
    pub regulatory_elements: Vec<usize>,
    /// The stop line this lanelet's traffic must stop at, if a regulatory element names one
    /// (ordered left to right across the lane).
    pub stop_line: Option<[DVec2; 2]>,
    /// Whether that line is a full stop (drawn as a `stop_line`, or of an `all_way_stop`)
    /// rather than a yield line (a `virtual` line of a `right_of_way`, as at a roundabout's
    /// entries): drivers halt at the one and merge through the other.
    pub full_stop: bool,
    /// Bounding box, for quick containment rejection.
    pub min: DVec2,
    pub max: DVec2,
}

impl Lanelet {
    /// Distance between the bounds across the centreline at each of its vertices (m); empty
    /// where a bound is degenerate.
    pub fn widths(&self) -> Vec<f64> {
        let (Some(left), Some(right)) = (Polyline::new(&self.left), Polyline::new(&self.right))
        else {
            return Vec::new();
        };
        self.centerline
            .iter()
            .map(|&c| left.project(c).d.abs() + right.project(c).d.abs())
            .collect()
    }

    /// Whether `p` lies inside the polygon formed by the two bounds. Allocation-free: the
    /// daemon asks this for every vehicle on every tick.
    pub fn contains(&self, p: DVec2) -> bool {
        if p.x < self.min.x || p.y < self.min.y || p.x > self.max.x || p.y > self.max.y {
            return false;
        }
        let ring = self.left.iter().chain(self.right.iter().rev());
        let next = self
            .left
            .iter()
            .skip(1)
            .chain(self.right.iter().rev())
            .chain(self.left.first());
        let mut inside = false;
        for (a, b) in ring.zip(next) {
            if crosses_ray(p, *a, *b) {
                inside = !inside;
            }
        }
        inside
    }

    /// Left bound forward, then right bound backward: a closed ring.
    pub fn polygon(&self) -> Vec<DVec2> {
        self.left
            .iter()
            .copied()
            .chain(self.right.iter().rev().copied())
            .collect()
    }
}

/// Lanelet2 regulatory element (all-way stop, right of way, speed limit, ...).
#[derive(Debug, Clone)]
pub struct RegulatoryElement {
    pub osm_id: i64,
    pub subtype: String,
    /// Stop lines (`ref_line` members).
    pub ref_lines: Vec<RefLine>,
    /// Lanelets whose traffic must yield (`yield` members) under right of way.
    pub yield_lanelets: Vec<LaneletIdx>,
    /// Lanelets with priority (`right_of_way` members).
    pub right_of_way_lanelets: Vec<LaneletIdx>,
    /// Lanelets referring to this element.
    pub lanelets: Vec<LaneletIdx>,
    /// For `speed_limit` elements, the limit from `sign_type` ("40mph").
    pub speed_limit_mps: Option<f64>,
}

/// A stop line of a regulatory element.
#[derive(Debug, Clone)]
pub struct RefLine {
    /// Map frame.
    pub points: Vec<DVec2>,
    /// Drawn as a `stop_line` (a painted line where traffic halts) rather than, say,
    /// `virtual`.
    pub painted: bool,
}

/// A drawn line string of the map (lanelet bound, stop line, curb, ...), kept for rendering.
#[derive(Debug, Clone)]
pub struct LineString {
    pub osm_id: i64,
    /// Lanelet2 `type` tag (line_thin, curbstone, virtual, stop_line, ...).
    pub kind: String,
    pub subtype: String,
    pub points: Vec<DVec2>,
}

/// A chain of lanelets from an entry of the scene to an exit, with its centreline.
///
/// `line` is the smoothed centreline (see `map::paths`), s = 0 where the first lanelet starts;
/// it runs on straight beyond both ends of the mapped lanelets ([`paths::EXTEND_BEFORE_M`],
/// [`paths::EXTEND_AFTER_M`]), so s is negative before the map and above [`Self::length`] after.
#[derive(Debug, Clone)]
pub struct ReferencePath {
    pub id: PathId,
    pub lanelets: Vec<LaneletIdx>,
    pub line: Polyline,
    /// Arc-length interval `[start, end)` of each lanelet of `lanelets` along `line`.
    pub lanelet_s: Vec<(f64, f64)>,
    /// Arc lengths of stop lines on this path (where the centreline crosses them).
    pub stop_line_s: Vec<f64>,
    /// Those of `stop_line_s` that are full stops ([`Lanelet::full_stop`]).
    pub full_stop_s: Vec<f64>,
    /// Largest distance of the lanelets' raw centreline from `line`, metres: how much the
    /// smoothing moved it (most at lanelet joints with kinks).
    pub max_offset_from_centreline_m: f64,
    /// 0 for a path along its lanelets' centreline; for one lane of a two-lane path (see
    /// [`paths::TWO_LANE_MIN_WIDTH_M`]), its offset from that centreline (left positive).
    pub lane_offset_m: f64,
}

impl ReferencePath {
    /// Arc length where the last lanelet ends (the mapped part is `[0, length]`); the whole
    /// line for a path built by hand without lanelets.
    pub fn length(&self) -> f64 {
        self.lanelet_s.last().map_or(self.line.length(), |l| l.1)
    }

    /// Position of `lanelet` in this path, if the path runs through it.
    pub fn lanelet_position(&self, lanelet: LaneletIdx) -> Option<usize> {
        self.lanelets.iter().position(|&l| l == lanelet)
    }

    /// The lanelet under arc length `s`, clamped to the first/last lanelet.
    pub fn lanelet_at(&self, s: f64) -> LaneletIdx {
        self.lanelets[self.lanelet_index_at(s)]
    }

    /// Position in [`Self::lanelets`] of [`Self::lanelet_at`]`(s)`.
    pub fn lanelet_index_at(&self, s: f64) -> usize {
        self.lanelet_s
            .iter()
            .position(|&(_, end)| s < end)
            .unwrap_or(self.lanelets.len().saturating_sub(1))
    }

    /// First stop line at or after arc length `s`.
    pub fn next_stop_line(&self, s: f64) -> Option<f64> {
        self.stop_line_s.iter().copied().find(|&x| x >= s)
    }

    /// First full stop (not a yield line) at or after arc length `s`.
    pub fn next_full_stop(&self, s: f64) -> Option<f64> {
        self.full_stop_s.iter().copied().find(|&x| x >= s)
    }
}

/// A loaded, routed Lanelet2 map.
#[derive(Debug, Clone)]
pub struct Map {
    /// File stem, e.g. `DR_USA_Intersection_MA`.
    pub name: String,
    pub lanelets: Vec<Lanelet>,
    pub regulatory_elements: Vec<RegulatoryElement>,
    pub line_strings: Vec<LineString>,
    pub reference_paths: Vec<ReferencePath>,
    pub conflict_points: Vec<ConflictPoint>,
    /// Paths running through each lanelet (index: [`LaneletIdx`]).
    pub paths_by_lanelet: Vec<Vec<PathId>>,
    /// Indices into `conflict_points` per path (index: [`PathId`]).
    pub conflicts_by_path: Vec<Vec<usize>>,
    pub lanelet_by_osm_id: HashMap<i64, LaneletIdx>,
    /// Bounding box of everything drawn.
    pub min: DVec2,
    pub max: DVec2,
    /// Lat/lon (degrees) of the local frame's (0, 0), where the projection has one (NaN for
    /// [`Projection::Local`]).
    pub origin: (f64, f64),
    /// How the nodes' lat/lon became metres.
    pub projection: Projection,
    /// The map's identity ([`map_id`] of the file and the projection), which hatnd's heartbeat
    /// and frames carry.
    pub id: u64,
}

/// The identity of a map: the first 8 bytes (big-endian) of SHA-256 over the file's bytes, a
/// zero byte and the projection's [`Projection::canonical`] text; never 0, the id of "no map".
pub fn map_id(file: &[u8], projection: &Projection) -> u64 {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(file);
    h.update([0u8]);
    h.update(projection.canonical().as_bytes());
    let d = h.finalize();
    let mut first = [0u8; 8];
    first.copy_from_slice(&d[..8]);
    u64::from_be_bytes(first).max(1)
}

impl Map {
    /// Reads and routes a Lanelet2 OSM file in the projection it states ([`ProjectionSetting::
    /// Auto`]: UTM at lat/lon (0, 0) for INTERACTION maps, as their tools project them).
    pub fn load(path: &Path) -> Result<Self, MapError> {
        Self::load_with(path, ProjectionSetting::Auto)
    }

    /// [`Self::load`] with the projection (or only its origin, an [`Origin`]) given. With
    /// [`ProjectionSetting::Auto`] a `map_projector_info.yaml` beside the file (Autoware's
    /// convention) states the projection first.
    pub fn load_with(
        path: &Path,
        projection: impl Into<ProjectionSetting>,
    ) -> Result<Self, MapError> {
        let setting = projection.into();
        let text = std::fs::read_to_string(path).map_err(|e| MapError::Io {
            path: path.display().to_string(),
            source: e,
        })?;
        let name = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "map".to_owned());
        let info = match (&setting, path.parent()) {
            (ProjectionSetting::Auto, Some(dir)) => {
                let info_path = dir.join(projection::PROJECTOR_INFO_FILE);
                match std::fs::read_to_string(&info_path) {
                    Ok(t) => Some(projection::parse_projector_info(&t).map_err(|problem| {
                        MapError::ProjectorInfo {
                            path: info_path.display().to_string(),
                            problem,
                        }
                    })?),
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
                    Err(e) => {
                        return Err(MapError::Io {
                            path: info_path.display().to_string(),
                            source: e,
                        });
                    }
                }
            }
            _ => None,
        };
        Self::parse(&name, &text, &setting, info.as_ref()).map_err(|e| e.in_file(path))
    }

    /// Parses and routes a Lanelet2 OSM document.
    pub fn from_osm_str(name: &str, text: &str) -> Result<Self, MapError> {
        Self::from_osm_str_with(name, text, ProjectionSetting::Auto)
    }

    /// [`Self::from_osm_str`] with the projection (or its origin) given.
    pub fn from_osm_str_with(
        name: &str,
        text: &str,
        projection: impl Into<ProjectionSetting>,
    ) -> Result<Self, MapError> {
        Self::parse(name, text, &projection.into(), None)
    }

    fn parse(
        name: &str,
        text: &str,
        setting: &ProjectionSetting,
        info: Option<&ProjectionSetting>,
    ) -> Result<Self, MapError> {
        let doc = osm::parse_with(text, setting, info)?;
        let mut map = lanelets::build(name, &doc)?;
        map.origin = doc.origin;
        if let Some(p) = &doc.projection {
            map.id = map_id(text.as_bytes(), p);
            map.projection = p.clone();
        }
        map.reference_paths = paths::build(&map)?;
        map.paths_by_lanelet = vec![Vec::new(); map.lanelets.len()];
        for p in &map.reference_paths {
            for &l in &p.lanelets {
                map.paths_by_lanelet[l].push(p.id);
            }
        }
        map.conflict_points = conflicts::build(&map);
        map.conflicts_by_path = vec![Vec::new(); map.reference_paths.len()];
        for (i, c) in map.conflict_points.iter().enumerate() {
            map.conflicts_by_path[c.path_a as usize].push(i);
            map.conflicts_by_path[c.path_b as usize].push(i);
        }
        Ok(map)
    }

    pub fn path(&self, id: PathId) -> &ReferencePath {
        &self.reference_paths[id as usize]
    }

    /// Lanelets whose polygon contains `p`.
    pub fn lanelets_at(&self, p: DVec2) -> impl Iterator<Item = LaneletIdx> + '_ {
        self.lanelets
            .iter()
            .enumerate()
            .filter(move |(_, l)| l.contains(p))
            .map(|(i, _)| i)
    }

    /// Conflict points on path `id`, each with the arc length on `id` and the other path.
    pub fn conflicts_on(&self, id: PathId) -> impl Iterator<Item = ConflictOnPath<'_>> + '_ {
        self.conflicts_by_path[id as usize].iter().map(move |&i| {
            let c = &self.conflict_points[i];
            if c.path_a == id {
                ConflictOnPath {
                    point: c,
                    s_self: c.s_a,
                    other: c.path_b,
                    s_other: c.s_b,
                }
            } else {
                ConflictOnPath {
                    point: c,
                    s_self: c.s_b,
                    other: c.path_a,
                    s_other: c.s_a,
                }
            }
        })
    }
}

/// A conflict point seen from one of its two paths.
#[derive(Debug, Clone, Copy)]
pub struct ConflictOnPath<'a> {
    pub point: &'a ConflictPoint,
    pub s_self: f64,
    pub other: PathId,
    pub s_other: f64,
}

/// Even-odd rule.
pub fn point_in_polygon(p: DVec2, poly: &[DVec2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    if n < 3 {
        return false;
    }
    let mut j = n - 1;
    for i in 0..n {
        if crosses_ray(p, poly[i], poly[j]) {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Whether edge a-b crosses the ray from `p` towards +x (even-odd rule).
fn crosses_ray(p: DVec2, a: DVec2, b: DVec2) -> bool {
    (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x
}

#[cfg(test)]
mod tests;
