//! What the renderer needs to draw an ego's semantic graph: plain shapes, made from a
//! `scene` graph by [`GraphView::of`] (the renderer depends on the scene, never the reverse).

use glam::DVec2;

use hatn_core::frenet::{Frenet, Polyline};
use hatn_core::map::PathId;
use hatn_core::scene::graph::{Boundary, SemanticGraph};
use hatn_core::scene::interaction::EgoScene;
use hatn_core::scene::routes::Routing;

/// Half width of a drawn DIA band, metres (about a lane).
pub const DIA_HALF_WIDTH_M: f64 = 1.5;
/// Spacing of the band's outline samples along the path, metres.
const BAND_STEP_M: f64 = 0.5;

/// One Dynamic Insertion Area as drawn: the stretch of a reference path between its rear and
/// front boundary.
#[derive(Debug, Clone, PartialEq)]
pub struct DiaShape {
    pub path: PathId,
    /// Arc length of the front boundary (rear of the leading vehicle, or a static end).
    pub s_front: f64,
    /// Arc length of the rear boundary (front of the following vehicle, or a static end).
    pub s_rear: f64,
    /// 0..1: insertion probability from a model, or 1 for the labelled DIA and 0 otherwise.
    pub weight: f64,
    /// Text drawn at the band's middle, e.g. `A2 0.61`.
    pub label: String,
}

impl DiaShape {
    /// The band's outline (closed ring): left edge forward, right edge back. Empty when the
    /// boundaries coincide or are not finite.
    pub fn band(&self, line: &Polyline) -> Vec<DVec2> {
        let (a, b) = if self.s_rear <= self.s_front {
            (self.s_rear, self.s_front)
        } else {
            (self.s_front, self.s_rear)
        };
        if !(a.is_finite() && b.is_finite()) || b - a < 1e-3 {
            return Vec::new();
        }
        let n = ((b - a) / BAND_STEP_M).ceil().max(1.0) as usize;
        let s_at = |i: usize| a + (b - a) * i as f64 / n as f64;
        let side = |d: f64, i: usize| line.to_cartesian(Frenet { s: s_at(i), d });
        let mut ring: Vec<DVec2> = (0..=n).map(|i| side(DIA_HALF_WIDTH_M, i)).collect();
        ring.extend((0..=n).rev().map(|i| side(-DIA_HALF_WIDTH_M, i)));
        ring
    }
}

/// An ego's semantic graph as drawn: who is who, and its DIAs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GraphView {
    pub ego: u32,
    /// Track ids of the vehicles the DIAs are built from (drawn bright; others faded).
    pub interacting: Vec<u32>,
    pub dias: Vec<DiaShape>,
}

impl GraphView {
    /// The shapes to draw for `graph`; `weights[i]` shades node i (insertion probability or
    /// label), and track ids name the interacting vehicles. DIAs are labelled by node index,
    /// `A0` being the ego's own front DIA, as in `hatn_core::scene::graph`.
    pub fn of(
        graph: &SemanticGraph,
        scene: &EgoScene,
        routing: &Routing,
        weights: &[f64],
    ) -> GraphView {
        let rec = routing.rec;
        let track_id = |i: usize| rec.tracks[i].id;
        let ego_s = scene.s_now();
        let ego_half = scene.length / 2.0;
        let mut dias = Vec::with_capacity(graph.nodes.len());
        let mut interacting: Vec<u32> = Vec::new();
        for (n, node) in graph.nodes.iter().enumerate() {
            let weight = weights.get(n).copied().unwrap_or(0.0);
            match node.conflict {
                None => {
                    let s_front = match node.front {
                        Boundary::Leader => scene.leader.as_ref().map_or(f64::NAN, |l| {
                            interacting.push(track_id(l.track));
                            l.s_now() - l.length / 2.0
                        }),
                        Boundary::Static(_, s) => s,
                        _ => f64::NAN,
                    };
                    dias.push(DiaShape {
                        path: scene.route.path,
                        s_front,
                        s_rear: ego_s + ego_half,
                        weight,
                        label: format!("A{n} {weight:.2}"),
                    });
                }
                Some(c) => {
                    let conflict = &scene.conflicts[c];
                    let (rep, sigma) = conflict.representative();
                    let s_on_rep = |b: Boundary, front: bool| match b {
                        Boundary::Vehicle(i) => {
                            let v = &conflict.vehicles[i];
                            let half = if front {
                                -v.length / 2.0
                            } else {
                                v.length / 2.0
                            };
                            sigma - v.dist_now + half
                        }
                        Boundary::Static(_, s) => s,
                        _ => f64::NAN,
                    };
                    for b in [node.front, node.rear] {
                        if let Boundary::Vehicle(i) = b {
                            let id = track_id(conflict.vehicles[i].track);
                            if !interacting.contains(&id) {
                                interacting.push(id);
                            }
                        }
                    }
                    dias.push(DiaShape {
                        path: rep,
                        s_front: s_on_rep(node.front, true),
                        s_rear: s_on_rep(node.rear, false),
                        weight,
                        label: format!("A{n} {weight:.2}"),
                    });
                }
            }
        }
        GraphView {
            ego: track_id(scene.window.track),
            interacting,
            dias,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_spans_the_boundaries_at_lane_width() {
        let line = Polyline::new(&[DVec2::new(0.0, 0.0), DVec2::new(100.0, 0.0)])
            .unwrap_or_else(|| unreachable!("two distinct points always make a polyline"));
        let dia = DiaShape {
            path: 0,
            s_front: 30.0,
            s_rear: 10.0,
            weight: 0.5,
            label: "A1".into(),
        };
        let ring = dia.band(&line);
        let (min, max) = ring.iter().fold((DVec2::MAX, DVec2::MIN), |(lo, hi), &p| {
            (lo.min(p), hi.max(p))
        });
        assert!(min.distance(DVec2::new(10.0, -1.5)) < 1e-9);
        assert!(max.distance(DVec2::new(30.0, 1.5)) < 1e-9);
        let empty = DiaShape {
            s_front: 10.0,
            ..dia
        };
        assert!(empty.band(&line).is_empty());
    }
}
