use super::*;
use crate::data::test_map::{crossing, v};

#[test]
fn a_trail_keeps_one_position_per_spacing_and_the_newest_cap() {
    let mut trail = RouteTrail::default();
    assert!(trail.is_empty() && trail.newest().is_none());
    // Every 0.5 m for 200 m: one kept per TRAIL_SPACING_M, the last TRAIL_CAP of them.
    for i in 0..=400 {
        trail.push(v(0.5 * i as f64, 0.0));
    }
    trail.push(DVec2::new(f64::NAN, 0.0));
    assert_eq!(trail.len(), TRAIL_CAP);
    assert_eq!(trail.newest(), Some(v(200.0, 0.0)));
    let xs: Vec<f64> = trail.iter_back().map(|p| p.x).collect();
    assert!(
        xs.windows(2)
            .all(|w| (w[0] - w[1] - TRAIL_SPACING_M).abs() < 1e-9)
    );
    trail.clear();
    assert!(trail.is_empty());
}

#[test]
fn a_trail_that_one_path_holds_rules_out_the_other() {
    let map = crossing();
    // Heading north-east at the crossing: both roads score alike on the history alone.
    let hist: Vec<RouteObs> = (0..ROUTE_HISTORY)
        .map(|i| RouteObs {
            t_s: 0.1 * (i as f64 - (ROUTE_HISTORY - 1) as f64),
            pos: v(999.0 + 0.1 * i as f64, 999.0 + 0.1 * i as f64),
            yaw: std::f64::consts::FRAC_PI_4,
        })
        .collect();
    let mut inference = RouteInference::default();
    let both = inference.infer(&map, &hist, &RouteTrail::default()).len();
    assert!(both >= 2, "{both} candidates");
    // A trail up the south-north road keeps that road only.
    let mut trail = RouteTrail::default();
    for y in [970.0, 975.0, 980.0, 985.0, 990.0, 995.0] {
        trail.push(v(1000.0, y));
    }
    let kept = inference.infer(&map, &hist, &trail);
    assert!(!kept.is_empty());
    for c in kept {
        let heading = map.path(c.path).line.heading_at(c.at.s);
        assert!(
            (heading - std::f64::consts::FRAC_PI_2).abs() < 0.2,
            "path {} heads {heading}",
            c.path
        );
    }
}

#[test]
fn the_same_route_ahead_is_the_same_lanelets() {
    let map = crossing();
    let ids: Vec<PathId> = map.reference_paths.iter().map(|p| p.id).collect();
    for &a in &ids {
        assert!(same_route_ahead(&map, a, 0.0, a, 30.0));
        for &b in ids.iter().filter(|&&b| b != a) {
            assert!(!same_route_ahead(&map, a, 0.0, b, 30.0));
        }
    }
}
