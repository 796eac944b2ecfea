//! Kinematic and linear baselines, and the evaluation harness, on synthetic tracks whose
//! future is known exactly.
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;

use glam::DVec2;
use hatn_core::baselines::{RidgePath, RidgePlain, constant_velocity_observed};
use hatn_core::data::{Recording, Track, TrackPoint, windows};
use hatn_core::eval::{EvalAccumulator, EvalConfig, Method, evaluate_recording, future};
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
                max_offset_from_centreline_m: 0.0,
            })
            .collect(),
        conflict_points: Vec::new(),
        paths_by_lanelet: Vec::new(),
        conflicts_by_path: vec![Vec::new(); n],
        lanelet_by_osm_id: HashMap::new(),
        min: DVec2::splat(-200.0),
        max: DVec2::splat(200.0),
        origin: (0.0, 0.0),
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
    let pred = RidgePath::predict(&fit.model, &map, &t, &route, 10).unwrap();
    for (k, q) in pred.iter().enumerate() {
        let d = q.distance(t.points[11 + k].pos);
        assert!(d < 2e-2, "step {k}: off by {d}");
    }
}
