//! Kinematic and linear baselines, and the evaluation harness, on synthetic tracks whose
//! future is known exactly.
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;

use glam::DVec2;
use hatn_core::baselines::{RidgePath, RidgePathModels, RidgePlain, constant_velocity_observed};
use hatn_core::data::{Recording, Track, TrackPoint, windows};
use hatn_core::eval::{
    EvalAccumulator, EvalConfig, Method, PathRow, evaluate_recording, fit_ridge_path, future,
};
use hatn_core::frenet::{Frenet, Polyline};
use hatn_core::map::{Map, PathId, ReferencePath};
use hatn_core::scene::routes::project_track;
use hatn_core::scene::{Routing, TrackPath};
use hatn_types::{T_F, T_H};

fn car(id: u32, points: Vec<TrackPoint>) -> Track {
    Track {
        id,
        kind: hatn_types::AgentKind::Car,
        length: 4.5,
        width: 1.8,
        points,
    }
}

/// Straight motion from `start` along `heading` with speed `v + a t` over `n` frames.
fn straight(id: u32, start: DVec2, heading: f64, v: f64, a: f64, n: i64) -> Track {
    let dir = DVec2::new(heading.cos(), heading.sin());
    car(
        id,
        (0..n)
            .map(|f| {
                let t = f as f64 * 0.1;
                TrackPoint {
                    frame: f,
                    timestamp_ms: f * 100,
                    pos: start + dir * (v * t + 0.5 * a * t * t),
                    vel: dir * (v + a * t),
                    yaw: heading,
                }
            })
            .collect(),
    )
}

/// A tiny deterministic generator (tests must not depend on a seed-less RNG).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

#[test]
fn cv_is_exact_on_a_straight_constant_speed_track() {
    let t = straight(1, DVec2::new(3.0, -2.0), 0.5, 7.0, 0.0, 60);
    let pred = constant_velocity_observed(&t, 20);
    for (k, p) in pred.iter().enumerate() {
        assert!(p.distance(t.points[21 + k].pos) < 1e-9);
    }
}

fn map_with(paths: Vec<Polyline>) -> Map {
    let n = paths.len();
    Map {
        name: "synthetic".into(),
        lanelets: Vec::new(),
        regulatory_elements: Vec::new(),
        line_strings: Vec::new(),
        reference_paths: paths
            .into_iter()
            .enumerate()
            .map(|(i, line)| ReferencePath {
                id: i as PathId,
                lanelets: Vec::new(),
                line,
                lanelet_s: Vec::new(),
                stop_line_s: Vec::new(),
                full_stop_s: Vec::new(),
                max_offset_from_centreline_m: 0.0,
                lane_offset_m: 0.0,
            })
            .collect(),
        conflict_points: Vec::new(),
        paths_by_lanelet: Vec::new(),
        conflicts_by_path: vec![Vec::new(); n],
        lanelet_by_osm_id: HashMap::new(),
        min: DVec2::splat(-200.0),
        max: DVec2::splat(200.0),
        origin: (0.0, 0.0),
        projection: hatn_core::map::Projection::Utm { origin: (0.0, 0.0) },
        id: 0,
    }
}

#[test]
fn harness_scores_every_window_and_cv_is_exact_on_constant_velocity() {
    let line = Polyline::new(&[DVec2::new(-100.0, 0.0), DVec2::new(300.0, 0.0)]).unwrap();
    let map = map_with(vec![line]);
    let rec = Recording {
        name: "r".into(),
        path: "r.csv".into(),
        tracks: vec![
            straight(1, DVec2::new(-90.0, 0.5), 0.0, 8.0, 0.0, 121),
            straight(2, DVec2::new(-60.0, -0.3), 0.0, 5.0, 0.0, 121),
            // Unassigned: skipped and counted, not scored.
            straight(3, DVec2::new(-60.0, 50.0), 1.0, 5.0, 0.0, 121),
        ],
    };
    let assigned: Vec<Option<(PathId, Vec<Frenet>)>> = rec
        .tracks
        .iter()
        .enumerate()
        .map(|(i, t)| (i < 2).then(|| (0, project_track(&map.path(0).line, &t.points))))
        .collect();
    let mut routing = Routing::oracle(&map, &rec, assigned.clone());
    let cfg = EvalConfig::default();
    let mut acc = EvalAccumulator::new(false);
    evaluate_recording(&mut routing, &assigned, None, &cfg, &mut acc);
    // 121 frames: current frames 10, 20, ..., 90 are aligned windows (T_H - 1 before, T_F after).
    assert_eq!(acc.samples, 2 * 9);
    assert_eq!(acc.skipped_unassigned, 9);
    let cv = acc.errors[0].as_ref().unwrap().summary();
    assert!(cv.ade_3s < 1e-9 && cv.fde_3s < 1e-9);
    // IDM accelerates towards 13.9 m/s, so it is not exact here; the ridge columns are off.
    let idm = acc.errors[1].as_ref().unwrap().summary();
    assert!(idm.fde_3s > 0.5);
    assert!(
        acc.errors[Method::ALL
            .iter()
            .position(|&m| m == Method::Ridge)
            .unwrap()]
        .is_none()
    );
    // Track 2 follows track 1 on the same path: every window of track 1... has no leader, and
    // every window has only its own DIA (no conflicts on this map).
    assert_eq!(acc.graphs.with_interaction, 0);
}

#[test]
fn ridge_recovers_constant_acceleration_motion() {
    // Future positions of constant-acceleration straight motion are linear in the past
    // velocities (in the vehicle's frame), so the map-free ridge must be (almost) exact.
    let mut rng = Lcg(7);
    let mut trainer = RidgePlain::trainer();
    for i in 0..60 {
        let t = straight(
            i,
            DVec2::new(rng.range(-50.0, 50.0), rng.range(-50.0, 50.0)),
            rng.range(-3.1, 3.1),
            rng.range(0.0, 15.0),
            rng.range(-1.5, 1.5),
            T_H as i64 + T_F as i64 + 20,
        );
        let rec = Recording {
            name: "r".into(),
            path: "r.csv".into(),
            tracks: vec![t],
        };
        for w in windows(&rec, 3) {
            let track = &rec.tracks[w.track];
            let x = RidgePlain::features(track, w.current).unwrap();
            let y = RidgePlain::targets(track, w.current).unwrap();
            trainer.add(&x, &y, i % 5 == 0);
        }
    }
    let fit = trainer.finish().unwrap();
    assert!(
        fit.validation_ade < 1e-2,
        "validation ADE {}",
        fit.validation_ade
    );
    let t = straight(99, DVec2::new(10.0, 20.0), 2.0, 9.0, -0.8, 50);
    let pred = RidgePlain::predict(&fit.model, &t, 12).unwrap();
    let truth = future(
        &t,
        hatn_core::data::Window {
            track: 0,
            current: 12,
        },
    )
    .unwrap();
    for k in 0..T_F {
        assert!(
            pred[k].distance(truth[k]) < 2e-2,
            "step {k}: {} vs {}",
            pred[k],
            truth[k]
        );
    }
}

#[test]
fn ridge_path_recovers_constant_speed_along_a_curve() {
    // Constant speed at a constant offset along a circular path: s increments are constant and
    // d is fixed, a linear function of the past increments.
    let r = 40.0;
    let arc: Vec<DVec2> = (0..=200)
        .map(|i| {
            let a = std::f64::consts::PI * i as f64 / 200.0;
            DVec2::new(r * a.sin(), r - r * a.cos())
        })
        .collect();
    let line = Polyline::resampled(&arc, 0.5).unwrap();
    let map = map_with(vec![line.clone()]);
    let mut rng = Lcg(11);
    let mut trainer = RidgePath::trainer();
    let on_arc = |s0: f64, v: f64, d: f64, n: i64| -> Track {
        car(
            0,
            (0..n)
                .map(|f| {
                    let s = s0 + v * f as f64 * 0.1;
                    let pos = line.to_cartesian(Frenet { s, d });
                    let yaw = line.heading_at(s);
                    TrackPoint {
                        frame: f,
                        timestamp_ms: f * 100,
                        pos,
                        vel: DVec2::new(yaw.cos(), yaw.sin()) * v,
                        yaw,
                    }
                })
                .collect(),
        )
    };
    for i in 0..40 {
        let t = on_arc(
            rng.range(0.0, 20.0),
            rng.range(1.0, 8.0),
            rng.range(-1.0, 1.0),
            45,
        );
        let route = TrackPath {
            path: 0,
            frenet: project_track(&map.path(0).line, &t.points).into(),
        };
        for current in (T_H - 1)..(t.points.len() - T_F) {
            let x = RidgePath::features(&map, &t, &route, current).unwrap();
            let y = RidgePath::targets(&map, &route, current).unwrap();
            trainer.add(&x, &y, i % 4 == 0);
        }
    }
    let fit = trainer.finish().unwrap();
    let t = on_arc(30.0, 5.5, 0.4, 45);
    let route = TrackPath {
        path: 0,
        frenet: project_track(&map.path(0).line, &t.points).into(),
    };
    let models = RidgePathModels {
        motion: &fit.model,
        stop: None,
    };
    let pred = RidgePath::predict(models, &map, &t, &route, 10).unwrap();
    for (k, q) in pred.iter().enumerate() {
        let d = q.distance(t.points[11 + k].pos);
        assert!(d < 2e-2, "step {k}: off by {d}");
    }
}

/// A car along the x axis at `v0` from `s0`, braking at `decel` just in time to halt at
/// x = `stop` and standing there: what drivers do at a full stop.
fn halting(id: u32, s0: f64, v0: f64, decel: f64, stop: f64, n: i64) -> Track {
    let (mut s, mut v) = (s0, v0);
    let mut points = Vec::new();
    for f in 0..n {
        points.push(TrackPoint {
            frame: f,
            timestamp_ms: f * 100,
            pos: DVec2::new(s, 0.0),
            vel: DVec2::new(v, 0.0),
            yaw: 0.0,
        });
        let brake = stop - s <= v * v / (2.0 * decel) + 1e-9;
        let a = if brake { -decel } else { 0.0 };
        let v_next = (v + a * 0.1).max(0.0);
        s += 0.5 * (v + v_next) * 0.1;
        v = v_next;
    }
    car(id, points)
}

#[test]
fn ridge_path_learns_where_traffic_halts_and_ignores_maps_without_full_stops() {
    let line = Polyline::new(&[DVec2::new(-100.0, 0.0), DVec2::new(300.0, 0.0)]).unwrap();
    let mut map = map_with(vec![line]);
    map.reference_paths[0].stop_line_s = vec![100.0];
    map.reference_paths[0].full_stop_s = vec![100.0];
    let mut rng = Lcg(11);
    let tracks: Vec<Track> = (0..40)
        .map(|i| {
            halting(
                i,
                rng.range(-60.0, 20.0),
                rng.range(6.0, 12.0),
                2.0,
                100.0,
                160,
            )
        })
        .collect();
    let routes: Vec<TrackPath> = tracks
        .iter()
        .map(|t| TrackPath {
            path: 0,
            frenet: project_track(&map.path(0).line, &t.points).into(),
        })
        .collect();
    let rows_of = |range: std::ops::Range<usize>| {
        range
            .flat_map(|i| {
                let (track, route) = (&tracks[i], &routes[i]);
                ((T_H - 1)..(track.points.len() - T_F))
                    .step_by(3)
                    .map(move |current| PathRow {
                        track,
                        route,
                        current,
                        validation: i % 4 == 0,
                    })
            })
            .collect::<Vec<_>>()
    };
    let (motion, stop) = fit_ridge_path(&map, &rows_of(0..30)).unwrap();
    let stop = stop.expect("rows on a path with a full stop");
    let with = RidgePathModels {
        motion: &motion.model,
        stop: Some(&stop.model),
    };
    let without = RidgePathModels {
        motion: &motion.model,
        stop: None,
    };
    let ade = |models: RidgePathModels<'_>, map: &Map| {
        let rows = rows_of(30..40);
        let mut sum = 0.0;
        for r in &rows {
            let pred = RidgePath::predict(models, map, r.track, r.route, r.current).unwrap();
            let truth = future(
                r.track,
                hatn_core::data::Window {
                    track: 0,
                    current: r.current,
                },
            )
            .unwrap();
            sum += pred
                .iter()
                .zip(&truth)
                .map(|(p, q)| p.distance(*q))
                .sum::<f64>()
                / T_F as f64;
        }
        sum / rows.len() as f64
    };
    // The history shows braking once it has begun; the line says when it will.
    let (ade_with, ade_without) = (ade(with, &map), ade(without, &map));
    assert!(
        ade_with < 0.95 * ade_without,
        "with the stop line {ade_with} m, without {ade_without} m"
    );
    // A map that draws no full stop (a roundabout's yield lines) gets the motion model alone.
    map.reference_paths[0].full_stop_s.clear();
    assert_eq!(ade(with, &map), ade_without);
}
