use super::*;
use proptest::prelude::*;

fn arc(radius: f64, n: usize) -> Vec<DVec2> {
    (0..=n)
        .map(|i| {
            let a = std::f64::consts::FRAC_PI_2 * i as f64 / n as f64;
            DVec2::new(radius * a.cos(), radius * a.sin())
        })
        .collect()
}

#[test]
fn straight_line_is_exact() {
    let p = Polyline::new(&[DVec2::new(0.0, 0.0), DVec2::new(10.0, 0.0)]).unwrap();
    let f = p.project(DVec2::new(3.0, 2.0));
    assert!((f.s - 3.0).abs() < 1e-12 && (f.d - 2.0).abs() < 1e-12);
    let f = p.project(DVec2::new(12.0, -1.0));
    assert!((f.s - 12.0).abs() < 1e-12 && (f.d + 1.0).abs() < 1e-12);
    let f = p.project(DVec2::new(-2.0, 1.0));
    assert!((f.s + 2.0).abs() < 1e-12 && (f.d - 1.0).abs() < 1e-12);
}

#[test]
fn left_is_positive() {
    let p = Polyline::new(&arc(20.0, 40)).unwrap();
    // The arc turns left (counter-clockwise), so the centre is on the left.
    let f = p.project(DVec2::new(5.0, 5.0));
    assert!(f.d > 0.0);
}

#[test]
fn continuous_across_a_sharp_corner() {
    let p = Polyline::new(&[
        DVec2::new(0.0, 0.0),
        DVec2::new(10.0, 0.0),
        DVec2::new(10.0, 10.0),
    ])
    .unwrap();
    // Walk around the outside of the corner: s must increase monotonically.
    let mut last = f64::NEG_INFINITY;
    for k in 0..=90 {
        let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / 180.0;
        let q = DVec2::new(10.0, 0.0) + DVec2::new(a.cos(), a.sin()) * 1.0;
        let f = p.project(q);
        assert!(f.s >= last - 1e-9, "s went back at k={k}");
        last = f.s;
        let back = p.to_cartesian(f);
        assert!(back.distance(q) < 1e-6);
    }
}

#[test]
fn a_track_near_a_tight_curve_projects_continuously() {
    // A 90 degree bend of radius 4 m between two straights, sampled at 0.5 m; a track
    // 3 m inside the bend (close to the centre of curvature) and one 3 m outside.
    let mut raw: Vec<DVec2> = (0..=20)
        .map(|i| DVec2::new(-10.0 + 0.5 * i as f64, 0.0))
        .collect();
    for k in 1..=12 {
        let a = std::f64::consts::FRAC_PI_2 * k as f64 / 12.0;
        raw.push(DVec2::new(4.0 * a.sin(), 4.0 - 4.0 * a.cos()));
    }
    raw.extend((1..=20).map(|i| DVec2::new(4.0, 4.0 + 0.5 * i as f64)));
    let p = Polyline::new(&raw).unwrap();
    for d in [3.0, -3.0] {
        let mut prev: Option<Frenet> = None;
        let mut s = 1.0;
        while s < p.length() - 1.0 {
            let q = p.to_cartesian(Frenet { s, d });
            let f = match prev {
                None => p.project(q),
                Some(g) => p.project_near(q, g.s - 2.0, g.s + 2.0),
            };
            if let Some(g) = prev {
                assert!(
                    f.s >= g.s - 1e-9 && f.s - g.s < 1.0,
                    "d {d}: s {} after {}",
                    f.s,
                    g.s
                );
                assert!((f.d - g.d).abs() < 0.3, "d {d}: jumped {} -> {}", g.d, f.d);
            }
            // Every point has one (s, d), and it maps back to the point.
            assert!(p.to_cartesian(f).distance(q) < 1e-6, "d {d} at s {s}");
            assert!(f.d.abs() <= d.abs() + 1e-9);
            prev = Some(f);
            s += 0.25;
        }
    }
}

#[test]
fn starting_at_a_negative_arc_length() {
    let p = Polyline::starting_at(&[DVec2::new(0.0, 0.0), DVec2::new(10.0, 0.0)], -4.0).unwrap();
    assert_eq!((p.start(), p.length()), (-4.0, 6.0));
    assert!(p.point_at(0.0).distance(DVec2::new(4.0, 0.0)) < 1e-12);
    let f = p.project(DVec2::new(-1.0, 1.0));
    assert!((f.s + 5.0).abs() < 1e-12 && (f.d - 1.0).abs() < 1e-12);
    assert!(p.to_cartesian(f).distance(DVec2::new(-1.0, 1.0)) < 1e-12);
}

#[test]
fn rejects_degenerate_input() {
    assert!(Polyline::new(&[DVec2::ZERO, DVec2::ZERO]).is_none());
    assert!(Polyline::new(&[DVec2::ZERO, DVec2::new(f64::NAN, 0.0)]).is_none());
}

proptest! {
    #[test]
    fn round_trip_on_curved_paths(
        radius in 8.0f64..80.0,
        n in 3usize..60,
        s_frac in 0.0f64..1.0,
        d in -3.0f64..3.0,
    ) {
        let raw = arc(radius, n);
        let p = Polyline::resampled(&raw, 0.5).unwrap();
        let f = Frenet { s: s_frac * p.length(), d };
        let xy = p.to_cartesian(f);
        let back = p.project(xy);
        prop_assert!(p.to_cartesian(back).distance(xy) < 1e-6);
        prop_assert!((back.s - f.s).abs() < 1e-6, "s {} vs {}", back.s, f.s);
        // Exact, except where d lies beyond the fold bound on the inside of a coarse
        // polyline's kink: there Frenet -> Cartesian bounded it towards the centreline.
        prop_assert!(
            (back.d - f.d).abs() < 1e-6
                || (back.d * f.d > 0.0 && back.d.abs() < f.d.abs() && f.d * radius > 0.0),
            "d {} vs {}", back.d, f.d
        );
    }

    #[test]
    fn round_trip_on_random_polylines(
        pts in proptest::collection::vec((-50.0f64..50.0, -50.0f64..50.0), 2..12),
        s_frac in 0.0f64..1.0,
        d in -0.5f64..0.5,
    ) {
        let raw: Vec<DVec2> = pts.iter().map(|&(x, y)| DVec2::new(x, y)).collect();
        let Some(p) = Polyline::new(&raw) else { return Ok(()) };
        let f = Frenet { s: s_frac * p.length(), d };
        let xy = p.to_cartesian(f);
        // On arbitrary zig-zags another branch may be nearer; the inverse must then still be
        // a valid preimage of the same point.
        let back = p.project(xy);
        prop_assert!(p.to_cartesian(back).distance(xy) < 1e-6);
        prop_assert!(back.d.abs() <= f.d.abs() + 1e-9);
    }

    /// Skipping the runs of segments that cannot hold a nearer foot point changes nothing:
    /// the same answer as trying every segment, on long winding paths (many runs).
    #[test]
    fn skipping_far_segments_is_exact(
        turns in proptest::collection::vec(-0.6f64..0.6, 3..40),
        x in -60.0f64..160.0,
        y in -80.0f64..80.0,
        window in proptest::option::of((0.0f64..1.0, 0.0f64..1.0)),
    ) {
        // A wiggly line of 5 m legs, resampled at 0.5 m: hundreds of segments.
        let mut raw = vec![DVec2::ZERO];
        let mut heading = 0.0f64;
        for t in &turns {
            heading += t;
            let last = raw[raw.len() - 1];
            raw.push(last + DVec2::new(heading.cos(), heading.sin()) * 5.0);
        }
        let Some(p) = Polyline::resampled(&raw, 0.5) else { return Ok(()) };
        let q = DVec2::new(x, y);
        let (first, last) = match window {
            Some((a, b)) => {
                let (lo, hi) = (a.min(b) * p.length(), a.max(b) * p.length());
                (p.segment_at(lo), p.segment_at(hi) + 1)
            }
            None => (0, p.points.len() - 1),
        };
        let pruned = p.project_in(q, first, last, f64::INFINITY)
            .unwrap_or_else(|| p.nearest_vertex(q, first, last));
        let every = brute_force(&p, q, first, last);
        prop_assert_eq!(pruned, every);
        for bound in [0.5, 1.8, 5.0] {
            let within = p.project_in(q, first, last, bound).filter(|f| f.d.abs() < bound);
            match within {
                Some(f) => prop_assert_eq!(f, every, "bound {}", bound),
                // Not within: either the projection is not, or the point is farther than
                // the bound from the whole stretch (where only the nearest-vertex answer
                // of a point with no foot point could have a small |d|).
                None => {
                    let away = p.points[first..=last.min(p.points.len() - 1)]
                        .iter()
                        .all(|v| v.distance(q) > bound);
                    prop_assert!(every.d.abs() >= bound || away, "bound {}: {:?}", bound, every);
                }
            }
        }
    }
}

/// The projection without skipping: every segment in order, then the ends, then the
/// nearest vertex.
fn brute_force(p: &Polyline, q: DVec2, first: usize, last_vertex: usize) -> Frenet {
    let mut best: Option<Frenet> = None;
    let mut consider = |f: Frenet| {
        if best.is_none_or(|b| f.d.abs() < b.d.abs()) {
            best = Some(f);
        }
    };
    for i in first..last_vertex.min(p.points.len() - 1) {
        if let Some(f) = p.project_on_segment(q, i) {
            consider(f);
        }
    }
    let last = p.points.len() - 1;
    let t0 = p.tangents[0];
    let a = (q - p.points[0]).dot(t0);
    if a < 0.0 && first == 0 {
        consider(Frenet {
            s: p.s[0] + a,
            d: (q - p.points[0]).dot(t0.perp()),
        });
    }
    let t1 = p.tangents[last - 1];
    let b = (q - p.points[last]).dot(t1);
    if b > 0.0 && last_vertex >= last {
        consider(Frenet {
            s: p.s[last] + b,
            d: (q - p.points[last]).dot(t1.perp()),
        });
    }
    best.unwrap_or_else(|| p.nearest_vertex(q, first, last_vertex))
}
