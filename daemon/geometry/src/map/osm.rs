//! Raw OSM XML -> nodes, ways, relations (no Lanelet2 semantics yet).

use std::collections::HashMap;

use glam::DVec2;

use super::projection::{Projection, ProjectionSetting, Projector, parse_proj_tmerc};

/// Why a map could not be loaded; every variant names the element at fault.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("cannot read map {path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("map is not valid XML: {0}")]
    Xml(String),
    #[error("{element}: {problem}")]
    Element { element: String, problem: String },
    #[error("map has no usable lanelets")]
    NoLanelets,
    #[error("map {path}: {inner}")]
    InFile { path: String, inner: Box<MapError> },
    #[error("projection: {0}")]
    Projection(String),
    #[error("projector info {path}: {problem}")]
    ProjectorInfo { path: String, problem: String },
}

impl MapError {
    pub(crate) fn element(element: impl Into<String>, problem: impl Into<String>) -> Self {
        Self::Element {
            element: element.into(),
            problem: problem.into(),
        }
    }

    pub(crate) fn in_file(self, path: &std::path::Path) -> Self {
        match self {
            e @ (Self::Io { .. } | Self::InFile { .. }) => e,
            e => Self::InFile {
                path: path.display().to_string(),
                inner: Box::new(e),
            },
        }
    }
}

#[derive(Debug, Clone)]
pub struct Way {
    pub nodes: Vec<i64>,
    pub tags: HashMap<String, String>,
}

#[derive(Debug, Clone)]
pub struct Member {
    pub kind: String,
    pub reference: i64,
    pub role: String,
}

#[derive(Debug, Clone)]
pub struct Relation {
    pub members: Vec<Member>,
    pub tags: HashMap<String, String>,
}

/// Nodes already projected to the local frame.
#[derive(Debug, Clone, Default)]
pub struct OsmDoc {
    pub nodes: HashMap<i64, DVec2>,
    /// Lat/lon degrees of the local frame's (0, 0) where the projection has one (NaN for
    /// [`Projection::Local`]).
    pub origin: (f64, f64),
    /// The projection the nodes were placed with.
    pub projection: Option<Projection>,
    pub ways: HashMap<i64, Way>,
    pub relations: HashMap<i64, Relation>,
    /// Ids in file order, so results do not depend on hash order.
    pub way_order: Vec<i64>,
    pub relation_order: Vec<i64>,
}

/// Nodes within this many degrees of lat/lon (0, 0) mark the INTERACTION convention: the maps
/// are drawn in metres around (0, 0) and their recordings are in that frame (no real road lies
/// within 100 km of (0, 0), in the Gulf of Guinea).
const NULL_ISLAND_DEG: f64 = 1.0;

/// The origin for [`Origin::Auto`]: the map's own, if it names one (a `<geoReference>` element
/// with `+lat_0=... +lon_0=...`, or `origin_lat` / `origin_lon` attributes or tags on the root);
/// else lat/lon (0, 0) when every node lies near it (INTERACTION, and the maps this project
/// simulates, whose tracks are in that frame); else the centre of the nodes' bounding box, so
/// a city's map lands near (0, 0) metres and wire coordinates stay small.
pub fn resolve_origin(root: &roxmltree::Node, latlon: &[(f64, f64)]) -> (f64, f64) {
    if let Some(o) = declared_origin(root) {
        return o;
    }
    let far = latlon
        .iter()
        .any(|&(la, lo)| la.abs() > NULL_ISLAND_DEG || lo.abs() > NULL_ISLAND_DEG);
    if !far {
        return (0.0, 0.0);
    }
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    for &(la, ln) in latlon {
        lo = (lo.0.min(la), lo.1.min(ln));
        hi = (hi.0.max(la), hi.1.max(ln));
    }
    (0.5 * (lo.0 + hi.0), 0.5 * (lo.1 + hi.1))
}

fn declared_origin(root: &roxmltree::Node) -> Option<(f64, f64)> {
    let num = |v: Option<&str>| {
        v.and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|v| v.is_finite())
    };
    if let (Some(la), Some(lo)) = (
        num(root.attribute("origin_lat")),
        num(root.attribute("origin_lon")),
    ) {
        return Some((la, lo));
    }
    for el in root.children().filter(|n| n.is_element()) {
        if el.has_tag_name("geoReference") {
            let text: String = el
                .attribute("v")
                .map(str::to_owned)
                .or_else(|| el.text().map(str::to_owned))
                .unwrap_or_default();
            let param = |key: &str| {
                text.split_whitespace()
                    .find_map(|t| t.strip_prefix(key))
                    .and_then(|v| v.parse::<f64>().ok())
                    .filter(|v| v.is_finite())
            };
            if let (Some(la), Some(lo)) = (param("+lat_0="), param("+lon_0=")) {
                return Some((la, lo));
            }
        }
    }
    let tags = tags_of(root);
    match (
        num(tags.get("origin_lat").map(String::as_str)),
        num(tags.get("origin_lon").map(String::as_str)),
    ) {
        (Some(la), Some(lo)) => Some((la, lo)),
        _ => None,
    }
}

/// The `+proj=...` text of the map's `<geoReference>`, if it has one.
fn geo_reference(root: &roxmltree::Node) -> Option<String> {
    root.children()
        .filter(|n| n.is_element() && n.has_tag_name("geoReference"))
        .find_map(|el| {
            el.attribute("v")
                .map(str::to_owned)
                .or_else(|| el.text().map(str::to_owned))
        })
}

/// One node as read: lat/lon, and its `local_x`/`local_y` tags when it has both.
struct RawNode {
    id: i64,
    lat: f64,
    lon: f64,
    local: Option<DVec2>,
}

/// The projection `setting` gives for this map: `info` is the `map_projector_info.yaml`
/// beside the file, read by the caller (Autoware's convention), which [`ProjectionSetting::
/// Auto`] follows first.
fn resolve_projection(
    setting: &ProjectionSetting,
    info: Option<&ProjectionSetting>,
    root: &roxmltree::Node,
    nodes: &[RawNode],
) -> Result<Projection, MapError> {
    let with_local = nodes.iter().filter(|n| n.local.is_some()).count();
    let utm_origin = || {
        let ll: Vec<(f64, f64)> = nodes.iter().map(|n| (n.lat, n.lon)).collect();
        Projection::Utm {
            origin: resolve_origin(root, &ll),
        }
    };
    let fixed = |s: &ProjectionSetting| -> Result<Option<Projection>, MapError> {
        Ok(Some(match s {
            ProjectionSetting::Local => {
                if with_local < nodes.len() || nodes.is_empty() {
                    return Err(MapError::Projection(format!(
                        "local needs local_x and local_y on every node; {} of {} nodes have them",
                        with_local,
                        nodes.len()
                    )));
                }
                Projection::Local
            }
            other => return Ok(other.fixed_projection()),
        }))
    };
    match setting {
        ProjectionSetting::Auto => {
            if let Some(info) = info
                && let Some(p) = fixed(info)?
            {
                return Ok(p);
            }
            if !nodes.is_empty() && with_local == nodes.len() {
                return Ok(Projection::Local);
            }
            if let Some(text) = geo_reference(root)
                && text.contains("+proj=tmerc")
            {
                let s = parse_proj_tmerc(&text)
                    .map_err(|e| MapError::Projection(format!("the map's geoReference: {e}")))?;
                if let Some(p) = fixed(&s)? {
                    return Ok(p);
                }
            }
            Ok(utm_origin())
        }
        ProjectionSetting::Utm(None) => Ok(utm_origin()),
        other => Ok(fixed(other)?.unwrap_or_else(utm_origin)),
    }
}

/// Parses OSM XML and projects every node to the local frame `setting` resolves to (`info`:
/// the projector info beside the map file, if any).
pub fn parse_with(
    text: &str,
    setting: &ProjectionSetting,
    info: Option<&ProjectionSetting>,
) -> Result<OsmDoc, MapError> {
    let xml = roxmltree::Document::parse(text).map_err(|e| MapError::Xml(e.to_string()))?;
    let root = xml.root_element();
    if root.tag_name().name() != "osm" {
        return Err(MapError::Xml(format!(
            "root element is <{}>, expected <osm>",
            root.tag_name().name()
        )));
    }
    let mut raw_nodes: Vec<RawNode> = Vec::new();
    for el in root.children().filter(|n| n.has_tag_name("node")) {
        let id = id_of(&el, "node")?;
        let lat = float_attr(&el, "lat", "node", id)?;
        let lon = float_attr(&el, "lon", "node", id)?;
        if lat.abs() > 90.0 || lon.abs() > 180.0 {
            return Err(MapError::element(
                format!("node {id}"),
                format!("lat/lon ({lat}, {lon}) is not on the earth"),
            ));
        }
        let local = local_xy(&el, id)?;
        raw_nodes.push(RawNode {
            id,
            lat,
            lon,
            local,
        });
    }
    let projection = resolve_projection(setting, info, &root, &raw_nodes)?;
    let projector = Projector::new(&projection);
    let origin = match &projection {
        Projection::Utm { origin } => *origin,
        Projection::Tmerc { lat0, lon0, .. } => (*lat0, *lon0),
        Projection::Mgrs { .. } => projector.inverse(DVec2::ZERO),
        Projection::Local => (f64::NAN, f64::NAN),
    };
    let mut doc = OsmDoc {
        origin,
        ..OsmDoc::default()
    };
    for n in &raw_nodes {
        let p = match (&projection, n.local) {
            (Projection::Local, Some(p)) => p,
            _ => projector.forward(n.lat, n.lon),
        };
        doc.nodes.insert(n.id, p);
    }
    doc.projection = Some(projection);
    for el in root.children().filter(|n| n.is_element()) {
        match el.tag_name().name() {
            "node" => {}
            "way" => {
                let id = id_of(&el, "way")?;
                let mut nodes = Vec::new();
                for nd in el.children().filter(|n| n.has_tag_name("nd")) {
                    let r = nd.attribute("ref").ok_or_else(|| {
                        MapError::element(format!("way {id}"), "<nd> without ref")
                    })?;
                    let r: i64 = r.parse().map_err(|_| {
                        MapError::element(format!("way {id}"), format!("bad node ref {r:?}"))
                    })?;
                    nodes.push(r);
                }
                doc.way_order.push(id);
                doc.ways.insert(
                    id,
                    Way {
                        nodes,
                        tags: tags_of(&el),
                    },
                );
            }
            "relation" => {
                let id = id_of(&el, "relation")?;
                let mut members = Vec::new();
                for m in el.children().filter(|n| n.has_tag_name("member")) {
                    let r = m
                        .attribute("ref")
                        .and_then(|r| r.parse().ok())
                        .ok_or_else(|| {
                            MapError::element(
                                format!("relation {id}"),
                                "member without a numeric ref",
                            )
                        })?;
                    members.push(Member {
                        kind: m.attribute("type").unwrap_or_default().to_owned(),
                        reference: r,
                        role: m.attribute("role").unwrap_or_default().to_owned(),
                    });
                }
                doc.relation_order.push(id);
                doc.relations.insert(
                    id,
                    Relation {
                        members,
                        tags: tags_of(&el),
                    },
                );
            }
            _ => {}
        }
    }
    Ok(doc)
}

impl OsmDoc {
    /// The projected points of a way, in file order; names the way and node if one is missing.
    pub fn way_points(&self, way_id: i64) -> Result<Vec<DVec2>, MapError> {
        let way = self.ways.get(&way_id).ok_or_else(|| {
            MapError::element(format!("way {way_id}"), "is referenced but missing")
        })?;
        way.nodes
            .iter()
            .map(|n| {
                self.nodes.get(n).copied().ok_or_else(|| {
                    MapError::element(
                        format!("way {way_id}"),
                        format!("refers to missing node {n}"),
                    )
                })
            })
            .collect()
    }
}

fn id_of(el: &roxmltree::Node, what: &str) -> Result<i64, MapError> {
    let raw = el.attribute("id").ok_or_else(|| {
        MapError::element(
            format!("<{what}> at byte {}", el.range().start),
            "has no id",
        )
    })?;
    raw.parse()
        .map_err(|_| MapError::element(format!("<{what}> id {raw:?}"), "id is not an integer"))
}

fn float_attr(el: &roxmltree::Node, name: &str, what: &str, id: i64) -> Result<f64, MapError> {
    let raw = el
        .attribute(name)
        .ok_or_else(|| MapError::element(format!("{what} {id}"), format!("has no {name}")))?;
    let v: f64 = raw.parse().map_err(|_| {
        MapError::element(
            format!("{what} {id}"),
            format!("{name} {raw:?} is not a number"),
        )
    })?;
    if !v.is_finite() {
        return Err(MapError::element(
            format!("{what} {id}"),
            format!("{name} is not finite"),
        ));
    }
    Ok(v)
}

/// A node's `local_x`/`local_y` (Autoware's), when it has both; one without the other, or a
/// value that is not a finite number, is an error.
fn local_xy(el: &roxmltree::Node, id: i64) -> Result<Option<DVec2>, MapError> {
    let (mut x, mut y) = (None, None);
    for t in el.children().filter(|n| n.has_tag_name("tag")) {
        let slot = match t.attribute("k") {
            Some("local_x") => &mut x,
            Some("local_y") => &mut y,
            _ => continue,
        };
        let raw = t.attribute("v").unwrap_or_default();
        let v: f64 = raw.trim().parse().map_err(|_| {
            MapError::element(format!("node {id}"), format!("tag {raw:?} is not a number"))
        })?;
        if !v.is_finite() {
            return Err(MapError::element(
                format!("node {id}"),
                "local_x/local_y is not finite",
            ));
        }
        *slot = Some(v);
    }
    match (x, y) {
        (Some(x), Some(y)) => Ok(Some(DVec2::new(x, y))),
        (None, None) => Ok(None),
        _ => Err(MapError::element(
            format!("node {id}"),
            "has one of local_x and local_y without the other",
        )),
    }
}

fn tags_of(el: &roxmltree::Node) -> HashMap<String, String> {
    el.children()
        .filter(|n| n.has_tag_name("tag"))
        .filter_map(|t| Some((t.attribute("k")?.to_owned(), t.attribute("v")?.to_owned())))
        .collect()
}
