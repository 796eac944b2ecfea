//! A synthetic scene's layout as the simulator authors it: the OSM primitives (nodes, ways,
//! lanelets, regulatory elements) that [`super::osm_writer`] writes, plus what traffic needs
//! (entries, routes, hold lines). Everything is in the local map frame (metres); ids are
//! indices. One submodule per scene builds its [`Layout`].

pub mod intersection;
pub mod roundabout;

use glam::DVec2;

/// Where the scenes are centred, like the INTERACTION maps (local UTM metres).
pub const CENTER: DVec2 = DVec2::new(1000.0, 1000.0);

/// Tags of a way that bounds a lanelet but marks nothing on the road.
pub const VIRTUAL: &[(&str, &str)] = &[("type", "virtual")];

/// How traffic entering the scene at an entry is controlled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoldKind {
    /// Stop at the stop line; first come, first served among stopped vehicles.
    AllWayStop,
    /// Give way to circulating traffic at the yield line, stopping only when needed.
    Yield,
}

/// An OSM way: node indices and tags.
#[derive(Debug, Clone)]
pub struct WayDef {
    pub nodes: Vec<usize>,
    pub tags: Vec<(&'static str, &'static str)>,
}

/// A Lanelet2 lanelet: its bound ways (as stored; the left one may run against traffic when
/// it is shared with the opposite lane) and the centreline the simulator drives on.
#[derive(Debug, Clone)]
pub struct LaneletDef {
    pub left: usize,
    pub right: usize,
    /// In the direction of travel, finely sampled.
    pub centerline: Vec<DVec2>,
    /// Indices into [`Layout::regulatory`].
    pub regulatory: Vec<usize>,
}

/// A member of a regulatory element.
#[derive(Debug, Clone, Copy)]
pub enum MemberRef {
    Way(usize),
    Lanelet(usize),
}

#[derive(Debug, Clone)]
pub struct RegElemDef {
    pub tags: Vec<(&'static str, &'static str)>,
    pub members: Vec<(MemberRef, &'static str)>,
}

/// Where traffic enters: the first lanelet of its routes and the line it is held at.
#[derive(Debug, Clone)]
pub struct EntryDef {
    pub name: String,
    pub lanelet: usize,
    pub hold: HoldKind,
    /// Distance of the hold line before the end of the entry lanelet.
    pub hold_before_end: f64,
}

/// A route: a chain of lanelets from an entry to an exit, with the share of that entry's
/// traffic taking it.
#[derive(Debug, Clone)]
pub struct RouteDef {
    pub entry: usize,
    pub exit: usize,
    pub lanelets: Vec<usize>,
    pub weight: f64,
    /// Human-readable movement, e.g. `S->W (left)`.
    pub label: String,
}

/// Everything [`super::osm_writer`] and [`super::Network`] need of one synthetic scene.
#[derive(Debug, Clone, Default)]
pub struct Layout {
    pub name: String,
    pub nodes: Vec<DVec2>,
    pub ways: Vec<WayDef>,
    pub lanelets: Vec<LaneletDef>,
    pub regulatory: Vec<RegElemDef>,
    pub entries: Vec<EntryDef>,
    pub routes: Vec<RouteDef>,
}

impl Layout {
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            ..Self::default()
        }
    }

    pub fn node(&mut self, p: DVec2) -> usize {
        self.nodes.push(p);
        self.nodes.len() - 1
    }

    /// A new node at each of `pts`, in order.
    pub fn nodes_at(&mut self, pts: &[DVec2]) -> Vec<usize> {
        pts.iter().map(|&p| self.node(p)).collect()
    }

    pub fn way(&mut self, nodes: Vec<usize>, tags: &[(&'static str, &'static str)]) -> usize {
        self.ways.push(WayDef {
            nodes,
            tags: tags.to_vec(),
        });
        self.ways.len() - 1
    }

    /// A way from node `first` through new nodes at `interior` to node `last`.
    pub fn way_through(
        &mut self,
        first: usize,
        interior: &[DVec2],
        last: usize,
        tags: &[(&'static str, &'static str)],
    ) -> usize {
        let mut nodes = Vec::with_capacity(interior.len() + 2);
        nodes.push(first);
        for &p in interior {
            nodes.push(self.node(p));
        }
        nodes.push(last);
        self.way(nodes, tags)
    }

    pub fn lanelet(
        &mut self,
        left: usize,
        right: usize,
        centerline: Vec<DVec2>,
        regulatory: Vec<usize>,
    ) -> usize {
        self.lanelets.push(LaneletDef {
            left,
            right,
            centerline,
            regulatory,
        });
        self.lanelets.len() - 1
    }

    pub fn regulatory_element(&mut self, r: RegElemDef) -> usize {
        self.regulatory.push(r);
        self.regulatory.len() - 1
    }

    /// A speed limit (`sign_type` as the INTERACTION maps spell it, e.g. `25mph`); lanelets
    /// refer to it, it has no members.
    pub fn speed_limit(&mut self, sign_type: &'static str) -> usize {
        self.regulatory_element(RegElemDef {
            tags: vec![
                ("sign_type", sign_type),
                ("subtype", "speed_limit"),
                ("type", "regulatory_element"),
            ],
            members: Vec::new(),
        })
    }
}

/// `n + 1` points from `a` to `b` with at most `step` metres between them.
pub fn line_points(a: DVec2, b: DVec2, step: f64) -> Vec<DVec2> {
    let n = ((a.distance(b) / step).ceil() as usize).max(1);
    (0..=n).map(|i| a.lerp(b, i as f64 / n as f64)).collect()
}

/// Points of a circular arc around `center`, radius `r`, from angle `a0` sweeping `sweep`
/// radians (positive counter-clockwise), at most `step` metres apart, both ends included.
pub fn arc_points(center: DVec2, r: f64, a0: f64, sweep: f64, step: f64) -> Vec<DVec2> {
    let n = (((r * sweep.abs()) / step).ceil() as usize).max(1);
    (0..=n)
        .map(|i| {
            let a = a0 + sweep * i as f64 / n as f64;
            center + DVec2::new(a.cos(), a.sin()) * r
        })
        .collect()
}

/// The interior points of `pts` (without the first and last).
pub fn interior(pts: &[DVec2]) -> &[DVec2] {
    if pts.len() <= 2 {
        &[]
    } else {
        &pts[1..pts.len() - 1]
    }
}

/// A cubic Hermite curve from `p0` (unit heading `t0`) to `p1` (unit heading `t1`), sampled
/// at `n + 1` parameter values; returns points and unit tangents. The tangent scale is the
/// chord length, which keeps these gentle connectors free of loops.
pub fn hermite(p0: DVec2, t0: DVec2, p1: DVec2, t1: DVec2, n: usize) -> Vec<(DVec2, DVec2)> {
    let k = p0.distance(p1) * 1.1;
    let (m0, m1) = (t0 * k, t1 * k);
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let (t2, t3) = (t * t, t * t * t);
            let p = p0 * (2.0 * t3 - 3.0 * t2 + 1.0)
                + m0 * (t3 - 2.0 * t2 + t)
                + p1 * (-2.0 * t3 + 3.0 * t2)
                + m1 * (t3 - t2);
            let d = p0 * (6.0 * t2 - 6.0 * t)
                + m0 * (3.0 * t2 - 4.0 * t + 1.0)
                + p1 * (-6.0 * t2 + 6.0 * t)
                + m1 * (3.0 * t2 - 2.0 * t);
            (p, d.normalize_or_zero())
        })
        .collect()
}

/// Unit vector at angle `a` (radians).
pub fn dir(a: f64) -> DVec2 {
    DVec2::new(a.cos(), a.sin())
}
