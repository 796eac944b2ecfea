//! Vehicle footprints (oriented rectangles) and the overlaps between them in a recording.

use glam::DVec2;

use super::{Recording, Track, TrackPoint};

/// A vehicle's footprint: a `length` x `width` rectangle centred on `center`, long side along `yaw`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    pub center: DVec2,
    pub yaw: f64,
    pub length: f64,
    pub width: f64,
}

impl Footprint {
    pub fn of(track: &Track, p: &TrackPoint) -> Self {
        Self {
            center: p.pos,
            yaw: p.yaw,
            length: track.length,
            width: track.width,
        }
    }

    /// Unit axes: along the length, then along the width.
    fn axes(&self) -> [DVec2; 2] {
        let a = DVec2::from_angle(self.yaw);
        [a, a.perp()]
    }

    /// Half the diagonal: no point of the rectangle is farther from the centre.
    pub fn radius(&self) -> f64 {
        0.5 * self.length.hypot(self.width)
    }

    /// Half extent of the rectangle's projection onto unit axis `n`.
    fn half_extent_on(&self, n: DVec2) -> f64 {
        let [u, v] = self.axes();
        0.5 * (self.length * u.dot(n).abs() + self.width * v.dot(n).abs())
    }

    /// Whether the two rectangles share interior area (touching edges do not count).
    /// Separating-axis test over the four edge normals, after a bounding-circle rejection.
    pub fn overlaps(&self, other: &Footprint) -> bool {
        let delta = other.center - self.center;
        let reach = self.radius() + other.radius();
        if delta.length_squared() >= reach * reach {
            return false;
        }
        self.axes()
            .into_iter()
            .chain(other.axes())
            .all(|n| delta.dot(n).abs() < self.half_extent_on(n) + other.half_extent_on(n))
    }
}

/// Two tracks whose footprints overlap in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Collision {
    pub frame: i64,
    /// Track ids, `a < b`.
    pub a: u32,
    pub b: u32,
}

/// Every overlapping pair of footprints, frame by frame (a pair that overlaps in k frames
/// counts k times), ordered by frame.
pub fn collisions(rec: &Recording) -> Vec<Collision> {
    let mut out = Vec::new();
    let mut present: Vec<(u32, Footprint)> = Vec::new();
    for frame in rec.first_frame()..=rec.last_frame() {
        present.clear();
        present.extend(
            rec.at_frame(frame)
                .map(|(i, p)| (rec.tracks[i].id, Footprint::of(&rec.tracks[i], p))),
        );
        // Sorting by x lets the sweep stop once centres are farther apart than any two radii.
        present.sort_by(|a, b| a.1.center.x.total_cmp(&b.1.center.x));
        let max_radius = present.iter().map(|f| f.1.radius()).fold(0.0, f64::max);
        for (i, (id_a, fa)) in present.iter().enumerate() {
            for (id_b, fb) in &present[i + 1..] {
                if fb.center.x - fa.center.x > 2.0 * max_radius {
                    break;
                }
                if fa.overlaps(fb) {
                    out.push(Collision {
                        frame,
                        a: (*id_a).min(*id_b),
                        b: (*id_a).max(*id_b),
                    });
                }
            }
        }
    }
    out.sort_by_key(|c| (c.frame, c.a, c.b));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn fp(x: f64, y: f64, yaw: f64) -> Footprint {
        Footprint {
            center: DVec2::new(x, y),
            yaw,
            length: 4.0,
            width: 2.0,
        }
    }

    #[test]
    fn axis_aligned_boxes() {
        let a = fp(0.0, 0.0, 0.0);
        assert!(a.overlaps(&fp(3.9, 0.0, 0.0)));
        assert!(!a.overlaps(&fp(4.1, 0.0, 0.0)));
        // Touching is not overlapping.
        assert!(!a.overlaps(&fp(4.0, 0.0, 0.0)));
        assert!(a.overlaps(&fp(0.0, 1.9, 0.0)));
        assert!(!a.overlaps(&fp(0.0, 2.1, 0.0)));
        // Same box.
        assert!(a.overlaps(&a));
    }

    #[test]
    fn rotated_boxes() {
        let a = fp(0.0, 0.0, 0.0);
        // A perpendicular box in front: its half width (1) plus a's half length (2).
        assert!(a.overlaps(&fp(2.9, 0.0, FRAC_PI_2)));
        assert!(!a.overlaps(&fp(3.1, 0.0, FRAC_PI_2)));
        // Two boxes at 45 degrees whose bounding circles intersect but which are separated
        // only along a diagonal axis: a corner-to-corner near miss.
        let b = fp(0.0, 0.0, std::f64::consts::FRAC_PI_4);
        let c = fp(2.2, -2.2, std::f64::consts::FRAC_PI_4);
        assert!(b.center.distance(c.center) < b.radius() + c.radius());
        assert!(!b.overlaps(&c));
        // Yaw by pi is the same rectangle.
        assert!(a.overlaps(&fp(3.9, 0.0, std::f64::consts::PI)));
    }

    #[test]
    fn counts_overlapping_pairs_per_frame() {
        use crate::data::{Track, TrackPoint};
        use hatn_types::AgentKind;
        let track = |id: u32, xs: &[f64]| Track {
            id,
            kind: AgentKind::Car,
            length: 4.0,
            width: 2.0,
            points: xs
                .iter()
                .enumerate()
                .map(|(i, &x)| TrackPoint {
                    frame: i as i64,
                    timestamp_ms: i as i64 * 100,
                    pos: DVec2::new(x, 0.0),
                    vel: DVec2::ZERO,
                    yaw: 0.0,
                })
                .collect(),
        };
        let rec = Recording {
            name: "r".into(),
            path: "r.csv".into(),
            tracks: vec![
                track(7, &[0.0, 0.0, 0.0]),
                track(3, &[10.0, 3.0, 2.0]),
                track(5, &[20.0, 20.0, -2.0]),
            ],
        };
        let c = collisions(&rec);
        assert_eq!(
            c,
            [
                Collision {
                    frame: 1,
                    a: 3,
                    b: 7
                },
                Collision {
                    frame: 2,
                    a: 3,
                    b: 7
                },
                Collision {
                    frame: 2,
                    a: 5,
                    b: 7
                },
            ]
        );
    }
}
