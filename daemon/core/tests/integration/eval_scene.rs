//! Semantic graphs and map-based baselines on hand-built scenes whose answer is known by
//! construction: two straight paths crossing at the origin, vehicles at constant speeds.
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;

use glam::DVec2;
use hatn_core::baselines::{FsmRule, IdmParams, fsm, idm};
use hatn_core::data::{Recording, Track, TrackPoint, Window};
use hatn_core::frenet::Polyline;
use hatn_core::map::{ConflictKind, ConflictPoint, Map, PathId, ReferencePath};
use hatn_core::scene::routes::{infer_path, project_track};
use hatn_core::scene::{
    Boundary, GraphBatch, MAX_NODES, NODE_FEATURES, Routing, SceneConfig, SemanticGraph,
    StaticKind, build_scene,
};
use hatn_types::T_H;

const LEN: f64 = 4.5;
/// Frame of time t in every scene here.
const NOW: i64 = 20;

fn path(id: PathId, pts: &[DVec2], stop_line_s: Vec<f64>) -> ReferencePath {
    ReferencePath {
        id,
        lanelets: Vec::new(),
        line: Polyline::resampled(pts, 1.0).unwrap(),
        lanelet_s: Vec::new(),
        full_stop_s: stop_line_s.clone(),
        stop_line_s,
        max_offset_from_centreline_m: 0.0,
        lane_offset_m: 0.0,
    }
}

/// Path 0 runs west to east along y = 0, path 1 south to north along x = 0; both 200 m long,
/// crossing at s = 100 on each. Path 0 optionally has a stop line.
fn crossing(stop_line_on_0: Option<f64>) -> Map {
    let p0 = path(
        0,
        &[DVec2::new(-100.0, 0.0), DVec2::new(100.0, 0.0)],
        stop_line_on_0.into_iter().collect(),
    );
    let p1 = path(
        1,
        &[DVec2::new(0.0, -100.0), DVec2::new(0.0, 100.0)],
        Vec::new(),
    );
    hand_map(
        vec![p0, p1],
        vec![ConflictPoint {
            kind: ConflictKind::Crossing,
            path_a: 0,
            path_b: 1,
            s_a: 100.0,
            s_b: 100.0,
            position: DVec2::ZERO,
        }],
    )
}

fn hand_map(reference_paths: Vec<ReferencePath>, conflict_points: Vec<ConflictPoint>) -> Map {
    let mut conflicts_by_path = vec![Vec::new(); reference_paths.len()];
    for (i, c) in conflict_points.iter().enumerate() {
        conflicts_by_path[c.path_a as usize].push(i);
        conflicts_by_path[c.path_b as usize].push(i);
    }
    Map {
        name: "hand".into(),
        lanelets: Vec::new(),
        regulatory_elements: Vec::new(),
        line_strings: Vec::new(),
        reference_paths,
        conflict_points,
        paths_by_lanelet: Vec::new(),
        conflicts_by_path,
        lanelet_by_osm_id: HashMap::new(),
        min: DVec2::splat(-100.0),
        max: DVec2::splat(100.0),
        origin: (0.0, 0.0),
        projection: hatn_core::map::Projection::Utm { origin: (0.0, 0.0) },
        id: 0,
    }
}

/// A constant-velocity track observed over `frames`, at `at_now` at frame [`NOW`].
fn track(
    id: u32,
    at_now: DVec2,
    vel: DVec2,
    yaw: f64,
    frames: std::ops::RangeInclusive<i64>,
) -> Track {
    Track {
        id,
        kind: hatn_types::AgentKind::Car,
        length: LEN,
        width: 1.8,
        points: frames
            .map(|f| TrackPoint {
                frame: f,
                timestamp_ms: f * 100,
                pos: at_now + vel * ((f - NOW) as f64 * 0.1),
                vel,
                yaw,
            })
            .collect(),
    }
}

/// Eastbound on path 0 at `x` (frame NOW) with `speed`.
fn east(id: u32, x: f64, speed: f64, frames: std::ops::RangeInclusive<i64>) -> Track {
    track(id, DVec2::new(x, 0.0), DVec2::new(speed, 0.0), 0.0, frames)
}

/// Northbound on path 1 at `y` (frame NOW) with `speed`.
fn north(id: u32, y: f64, speed: f64, frames: std::ops::RangeInclusive<i64>) -> Track {
    track(
        id,
        DVec2::new(0.0, y),
        DVec2::new(0.0, speed),
        std::f64::consts::FRAC_PI_2,
        frames,
    )
}

fn recording(tracks: Vec<Track>) -> Recording {
    Recording {
        name: "hand".into(),
        path: "hand.csv".into(),
        tracks,
    }
}

/// Oracle assignment: eastbound tracks on path 0, northbound on path 1.
fn oracle<'a>(map: &'a Map, rec: &'a Recording) -> Routing<'a> {
    let assigned = rec
        .tracks
        .iter()
        .map(|t| {
            let pid: PathId = if t.points[0].yaw.abs() < 0.1 { 0 } else { 1 };
            Some((pid, project_track(&map.path(pid).line, &t.points)))
        })
        .collect();
    Routing::oracle(map, rec, assigned)
}

/// The window of track 0 (the ego) at frame NOW.
fn ego_window(rec: &Recording) -> Window {
    Window {
        track: 0,
        current: (NOW - rec.tracks[0].first_frame()) as usize,
    }
}

fn graph_of(map: &Map, rec: &Recording) -> SemanticGraph {
    let mut routing = oracle(map, rec);
    let scene = build_scene(&mut routing, ego_window(rec), &SceneConfig::default()).unwrap();
    SemanticGraph::from_scene(&scene, &routing)
}

/// Ego 40 m before the crossing; A 20 m before it on the crossing path (arrives at 2 s), B 55 m
/// before it (5.5 s). The ego arrives at `40 / ego_speed` s.
fn two_car_scene(ego_speed: f64, frames: std::ops::RangeInclusive<i64>) -> Recording {
    recording(vec![
        east(1, -40.0, ego_speed, frames.clone()),
        north(2, -20.0, 10.0, frames.clone()),
        north(3, -55.0, 10.0, frames),
    ])
}

#[test]
fn ego_between_two_crossing_cars_inserts_into_their_gap() {
    let map = crossing(None);
    let rec = two_car_scene(10.0, 0..=120);
    let g = graph_of(&map, &rec);
    // Node 0: ego's front DIA; 1: ahead of A; 2: between A and B; 3: behind B.
    assert_eq!(g.nodes.len(), 4);
    assert_eq!(g.nodes[0].rear, Boundary::Ego);
    assert_eq!(
        g.nodes[0].front,
        Boundary::Static(StaticKind::PathEnd, 200.0)
    );
    assert_eq!(
        g.nodes[1].front,
        Boundary::Static(StaticKind::PathEnd, 200.0)
    );
    assert_eq!(g.nodes[2].front, Boundary::Vehicle(0));
    assert_eq!(g.nodes[2].rear, Boundary::Vehicle(1));
    assert_eq!(
        g.nodes[3].rear,
        Boundary::Static(StaticKind::PathStart, 0.0)
    );
    let label = g.label.unwrap();
    assert_eq!(label.node, 2);
    assert!(!label.extrapolated);
    assert!(g.has_interaction());

    // Features at time t (last step): A's rear bumper 22.25 m before the conflict, B's front
    // bumper 52.75 m; the ego's front bumper 37.75 m.
    let f = g.abs[2][T_H - 1];
    let close = |a: f32, b: f64| (f64::from(a) - b).abs() < 1e-3;
    assert!(
        close(f[0], 22.25) && close(f[1], 52.75) && close(f[2], 30.5),
        "{f:?}"
    );
    assert!(close(f[3], 10.0) && close(f[4], 10.0) && close(f[7], 0.0) && close(f[8], 0.0));
    let r = g.rel[2][T_H - 1];
    assert!(close(r[1], 52.75 - 37.75), "{r:?}");
    // One second earlier everything was 10 m farther away.
    assert!(close(g.abs[2][0][0], 22.25 + 9.0));
    // The reference DIA is measured to the same conflict; its relative features are zero.
    assert!(close(g.abs[0][T_H - 1][1], 37.75));
    assert!(g.rel[0].iter().all(|s| s[..7].iter().all(|&x| x == 0.0)));
    // Goals: the 3 s travelled distance of each rear-boundary vehicle.
    assert!((g.goal[0].unwrap() - 30.0).abs() < 1e-6);
    assert!((g.goal[2].unwrap() - 30.0).abs() < 1e-6);
    assert_eq!(g.goal[3], None);
}

#[test]
fn fast_ego_inserts_ahead_of_the_first_car() {
    let map = crossing(None);
    let rec = two_car_scene(25.0, 0..=120); // arrives at 1.6 s, before A's 2 s
    assert_eq!(graph_of(&map, &rec).label.unwrap().node, 1);
}

#[test]
fn slow_ego_yields_to_all_and_keeps_its_own_dia() {
    let map = crossing(None);
    let rec = two_car_scene(3.0, 0..=200); // arrives at 13.3 s, after both
    let g = graph_of(&map, &rec);
    assert_eq!(g.label.unwrap().node, 0);
    assert!(!g.label.unwrap().extrapolated);
}

#[test]
fn arrival_after_the_recording_is_extrapolated() {
    let map = crossing(None);
    // Tracks end at frame 55 (3.5 s after t): B (5.5 s) and the ego (4 s) never reach the point.
    let rec = two_car_scene(10.0, 0..=55);
    let g = graph_of(&map, &rec);
    let label = g.label.unwrap();
    assert_eq!(label.node, 2);
    assert!(label.extrapolated);
}

#[test]
fn far_and_passed_vehicles_are_not_interacting() {
    let map = crossing(None);
    let rec = recording(vec![
        east(1, -40.0, 10.0, 0..=120),
        north(2, -90.0, 5.0, 0..=120), // 90 m and 18 s away
        north(3, 30.0, 10.0, 0..=120), // 30 m past the conflict
    ]);
    let g = graph_of(&map, &rec);
    assert_eq!(g.nodes.len(), 1);
    assert!(!g.has_interaction());
    assert_eq!(g.label.unwrap().node, 0);
}

#[test]
fn leader_and_stop_line_bound_the_reference_dia() {
    let map = crossing(Some(95.0));
    // Ego at x = -40 (s = 60), leader at x = -20 (s = 80); stop line at s = 95.
    let rec = recording(vec![
        east(1, -40.0, 5.0, 0..=120),
        east(2, -20.0, 5.0, 0..=120),
    ]);
    let g = graph_of(&map, &rec);
    assert_eq!(g.nodes[0].front, Boundary::Leader);
    // Reference measured to the path end (no conflict): leader rear at s = 77.75.
    let f = g.abs[0][T_H - 1];
    assert!((f64::from(f[0]) - (200.0 - 77.75)).abs() < 1e-3, "{f:?}");
    // Without the leader the stop line is the front boundary.
    let rec = recording(vec![east(1, -40.0, 5.0, 0..=120)]);
    let g = graph_of(&map, &rec);
    assert_eq!(
        g.nodes[0].front,
        Boundary::Static(StaticKind::StopLine, 95.0)
    );
    // A yield line (a roundabout's entry) is no boundary: the path's end is.
    let mut map = map;
    for p in &mut map.reference_paths {
        p.full_stop_s.clear();
    }
    let g = graph_of(&map, &rec);
    assert!(
        matches!(g.nodes[0].front, Boundary::Static(StaticKind::PathEnd, _)),
        "{:?}",
        g.nodes[0].front
    );
}

#[test]
fn batch_pads_and_masks() {
    let map = crossing(None);
    let g1 = graph_of(&map, &two_car_scene(10.0, 0..=120));
    // B enters the scene late: observed only from frame 15, so its first steps are masked.
    let rec = recording(vec![
        east(1, -40.0, 10.0, 0..=120),
        north(2, -20.0, 10.0, 0..=120),
        north(3, -55.0, 10.0, 15..=120),
    ]);
    let g2 = graph_of(&map, &rec);
    let b = GraphBatch::from_graphs(&[g1, g2]);
    assert_eq!(b.feature_shape(), [2, MAX_NODES, T_H, NODE_FEATURES]);
    assert_eq!(b.abs.len(), 2 * MAX_NODES * T_H * NODE_FEATURES);
    assert_eq!(&b.node_mask[..5], &[1.0, 1.0, 1.0, 1.0, 0.0]);
    assert_eq!(b.label, vec![2, 2]);
    // Graph 2, node 2 (between A and B): steps before frame 15 are padding.
    let mask = &b.step_mask[(MAX_NODES + 2) * T_H..(MAX_NODES + 3) * T_H];
    let first_seen = (15 - (NOW - T_H as i64 + 1)) as usize;
    assert!(mask[..first_seen].iter().all(|&m| m == 0.0));
    assert!(mask[first_seen..].iter().all(|&m| m == 1.0));
    assert_eq!(b.goal_mask[MAX_NODES + 3], 0.0); // static rear boundary
}

#[test]
fn idm_stops_behind_a_stopped_leader() {
    let map = crossing(None);
    let p = IdmParams::default();
    let leader_rear = -40.0 - LEN / 2.0;
    let run = |x: f64, v: f64| {
        let rec = recording(vec![east(1, x, v, 0..=120), east(2, -40.0, 0.0, 0..=120)]);
        let mut routing = oracle(&map, &rec);
        let scene = build_scene(&mut routing, ego_window(&rec), &SceneConfig::default()).unwrap();
        assert!(scene.leader.is_some());
        idm(&map, &rec, &scene, &p)
    };
    // Approaching at 3 m/s from 7 m (bumper to bumper): brakes all along and never reaches
    // the leader; IDM closes in on the jam distance s0 asymptotically.
    let traj = run(-51.5, 3.0);
    let steps: Vec<f64> = traj.windows(2).map(|w| w[1].distance(w[0])).collect();
    assert!(
        steps.windows(2).all(|w| w[1] <= w[0] + 1e-9),
        "not braking: {steps:?}"
    );
    assert!(
        steps[28] < 0.3 * 3.0 * 0.1,
        "still at {} m per step",
        steps[28]
    );
    let gap = leader_rear - (traj[29].x + LEN / 2.0);
    assert!(gap > p.jam_m && gap < p.jam_m + 1.5, "{gap} m behind");
    // Standing at the jam distance behind it is an equilibrium: it stays put.
    let x = leader_rear - p.jam_m - LEN / 2.0;
    let traj = run(x, 0.0);
    assert!(traj.iter().all(|q| (q.x - x).abs() < 1e-9));
}

#[test]
fn fsm_d_follows_a_crossing_car_nearer_to_the_conflict() {
    let map = crossing(None);
    // The crossing car is 10 m from the conflict, the ego 30 m: FSM-D brakes for it, IDM (free
    // road) does not. FSM-T: the car arrives at 1.25 s, the ego at 3.75 s: it follows it too.
    let rec = recording(vec![
        east(1, -30.0, 8.0, 0..=120),
        north(2, -10.0, 8.0, 0..=120),
    ]);
    let mut routing = oracle(&map, &rec);
    let scene = build_scene(&mut routing, ego_window(&rec), &SceneConfig::default()).unwrap();
    let p = IdmParams::default();
    let free = idm(&map, &rec, &scene, &p);
    let d = fsm(&map, &rec, &scene, &p, FsmRule::Distance);
    let t = fsm(&map, &rec, &scene, &p, FsmRule::Time);
    assert!(
        d[29].x < free[29].x - 1.0,
        "fsm-d {} vs idm {}",
        d[29].x,
        free[29].x
    );
    assert!(t[29].x < free[29].x - 1.0);
    // Once the crossing car has cleared, nothing on the ego's path remains: it never stops.
    assert!(d[29].x > d[0].x);
}

#[test]
fn fsm_stops_at_a_stop_line_and_idm_does_not() {
    let map = crossing(Some(80.0));
    let rec = recording(vec![east(1, -40.0, 6.0, 0..=120)]);
    let mut routing = oracle(&map, &rec);
    let scene = build_scene(&mut routing, ego_window(&rec), &SceneConfig::default()).unwrap();
    let p = IdmParams::default();
    let plain = idm(&map, &rec, &scene, &p);
    let d = fsm(&map, &rec, &scene, &p, FsmRule::Distance);
    let stop_x = 80.0 - 100.0;
    assert!(plain[29].x + LEN / 2.0 > stop_x);
    assert!(
        d.iter().all(|q| q.x + LEN / 2.0 <= stop_x + 0.1),
        "crossed the stop line"
    );
}

#[test]
fn inferred_route_follows_the_turn_the_past_shows() {
    // Path 0 straight east; path 1 shares it up to x = 0, then turns left (north) on an arc.
    let straight = path(
        0,
        &[DVec2::new(-100.0, 0.0), DVec2::new(100.0, 0.0)],
        Vec::new(),
    );
    let mut turn_pts = vec![DVec2::new(-100.0, 0.0), DVec2::new(0.0, 0.0)];
    for i in 1..=18 {
        let a = std::f64::consts::FRAC_PI_2 * i as f64 / 18.0;
        turn_pts.push(DVec2::new(15.0 * a.sin(), 15.0 - 15.0 * a.cos()));
    }
    turn_pts.push(DVec2::new(15.0, 100.0));
    let turn = path(1, &turn_pts, Vec::new());
    let map = hand_map(vec![straight, turn], Vec::new());

    // A car entering the arc: on it, yawing left at the arc's rate.
    let speed = 6.0;
    let rate = speed / 15.0;
    let pts: Vec<TrackPoint> = (0..10)
        .map(|i| {
            let a = (rate * i as f64 * 0.1).min(1.0);
            TrackPoint {
                frame: i,
                timestamp_ms: i * 100,
                pos: DVec2::new(15.0 * a.sin(), 15.0 - 15.0 * a.cos()),
                vel: DVec2::new(a.cos(), a.sin()) * speed,
                yaw: a,
            }
        })
        .collect();
    let turning = Track {
        id: 1,
        kind: hatn_types::AgentKind::Car,
        length: LEN,
        width: 1.8,
        points: pts,
    };
    assert_eq!(infer_path(&map, &turning, 9), Some(1));
    // Straight on at constant heading just after the fork: the straight path.
    let straight_car = east(2, 3.0, 6.0, 10..=19);
    assert_eq!(infer_path(&map, &straight_car, 9), Some(0));
}
