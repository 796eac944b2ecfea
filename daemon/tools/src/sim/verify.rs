//! Checks on a recording that the simulator promises: no two vehicle boxes overlap in any
//! frame, and accelerations (from the recorded velocities) stay within bounds.

use glam::DVec2;

use hatn_core::data::{Recording, TrackPoint};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    pub frame: i64,
    pub track_a: u32,
    pub track_b: u32,
}

/// Every frame and pair of tracks whose oriented boxes (length x width at x, y, psi) overlap.
pub fn collisions(rec: &Recording) -> Vec<Collision> {
    let (first, last) = (rec.first_frame(), rec.last_frame());
    let mut out = Vec::new();
    let mut boxes: Vec<(u32, [DVec2; 4], DVec2, f64)> = Vec::new();
    for frame in first..=last {
        boxes.clear();
        for t in &rec.tracks {
            if let Some(p) = t.at_frame(frame) {
                let corners = box_corners(p.pos, p.yaw, t.length, t.width);
                let radius = 0.5 * (t.length * t.length + t.width * t.width).sqrt();
                boxes.push((t.id, corners, p.pos, radius));
            }
        }
        for i in 0..boxes.len() {
            for j in i + 1..boxes.len() {
                let (a, b) = (&boxes[i], &boxes[j]);
                if a.2.distance(b.2) > a.3 + b.3 {
                    continue;
                }
                if boxes_overlap(&a.1, &b.1) {
                    out.push(Collision {
                        frame,
                        track_a: a.0,
                        track_b: b.0,
                    });
                }
            }
        }
    }
    out
}

/// Largest |dv/dt| over consecutive recorded frames of any track (m/s²).
pub fn max_acceleration(rec: &Recording) -> f64 {
    max_rate(rec, |a, b| (b.vel - a.vel).length())
}

/// Largest |a| along the heading (speed change per time) over consecutive frames (m/s²).
pub fn max_longitudinal_acceleration(rec: &Recording) -> f64 {
    max_rate(rec, |a, b| (b.vel.length() - a.vel.length()).abs())
}

/// Largest `change(a, b) / dt` over consecutive recorded frames `a`, `b` of any track.
fn max_rate(rec: &Recording, change: impl Fn(&TrackPoint, &TrackPoint) -> f64) -> f64 {
    let mut worst: f64 = 0.0;
    for t in &rec.tracks {
        for w in t.points.windows(2) {
            let dt = (w[1].timestamp_ms - w[0].timestamp_ms) as f64 / 1000.0;
            if dt > 0.0 {
                worst = worst.max(change(&w[0], &w[1]) / dt);
            }
        }
    }
    worst
}

pub fn box_corners(c: DVec2, yaw: f64, length: f64, width: f64) -> [DVec2; 4] {
    let f = DVec2::new(yaw.cos(), yaw.sin()) * (length / 2.0);
    let l = DVec2::new(-yaw.sin(), yaw.cos()) * (width / 2.0);
    [c + f + l, c + f - l, c - f - l, c - f + l]
}

/// Separating-axis test of two convex quadrilaterals.
pub fn boxes_overlap(a: &[DVec2; 4], b: &[DVec2; 4]) -> bool {
    for poly in [a, b] {
        for k in 0..4 {
            let edge = poly[(k + 1) % 4] - poly[k];
            let axis = edge.perp();
            let (amin, amax) = project(a, axis);
            let (bmin, bmax) = project(b, axis);
            if amax < bmin || bmax < amin {
                return false;
            }
        }
    }
    true
}

fn project(poly: &[DVec2; 4], axis: DVec2) -> (f64, f64) {
    poly.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let x = p.dot(axis);
            (lo.min(x), hi.max(x))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_overlap_only_when_they_touch() {
        let a = box_corners(DVec2::ZERO, 0.0, 4.0, 2.0);
        let touching = box_corners(DVec2::new(3.9, 0.0), 0.0, 4.0, 2.0);
        let apart = box_corners(DVec2::new(4.1, 0.0), 0.0, 4.0, 2.0);
        // A 2 m square turned 45° reaches 1.41 m from its centre along x.
        let rotated = box_corners(DVec2::new(3.5, 0.0), std::f64::consts::FRAC_PI_4, 2.0, 2.0);
        assert!(boxes_overlap(&a, &touching));
        assert!(!boxes_overlap(&a, &apart));
        assert!(!boxes_overlap(&a, &rotated));
        assert!(boxes_overlap(
            &a,
            &box_corners(DVec2::new(2.9, 0.0), 0.7, 2.0, 2.0)
        ));
    }
}
