//! The synthetic scenes: their maps load through the project's own loader, runs are
//! deterministic, collision-free and within the acceleration bound, and drivers choose
//! gaps at conflict points by their accepted gap.

use hatn::sim::network::ConflictKind as SimConflictKind;
use hatn::sim::{
    self, DriverParams, Network, Phase, SceneKind, SimConfig, Simulation, TrafficParams,
    VehicleSpec, verify,
};
use hatn_core::map::{ConflictKind, Map};

fn config(scene: SceneKind, seed: u64, duration_s: f64) -> SimConfig {
    SimConfig {
        scene,
        seed,
        duration_s,
        ..SimConfig::default()
    }
}

#[test]
fn generated_maps_load_with_the_project_loader() {
    // (lanelets, reference paths, crossing conflicts, merging conflicts). The roundabout's
    // loader paths include the four U-turns (once round the ring), which traffic never takes.
    for (kind, expected) in [
        (SceneKind::Intersection, (20, 12, 16, 12)),
        (SceneKind::Roundabout, (24, 16, 0, 76)),
    ] {
        let cfg = config(kind, 1, 1.0);
        let layout = sim::build_layout(kind, cfg.arm_length());
        let osm = sim::osm_writer::write_osm(&layout);
        let map = Map::from_osm_str(kind.name(), &osm).expect("the generated map loads");
        let crossings = map
            .conflict_points
            .iter()
            .filter(|c| c.kind == ConflictKind::Crossing)
            .count();
        let merges = map.conflict_points.len() - crossings;
        assert_eq!(
            (
                map.lanelets.len(),
                map.reference_paths.len(),
                crossings,
                merges
            ),
            expected,
            "{kind:?}"
        );
        // Lands near (1000, 1000) like the real maps.
        let centre = (map.min + map.max) / 2.0;
        assert!(
            centre.distance(glam::DVec2::new(1000.0, 1000.0)) < 1.0,
            "{centre}"
        );

        // Every simulated route is one of the loader's paths, with the same stop line and
        // (within a few centimetres) the same centreline.
        let net = Network::build(&layout).expect("network");
        for route in &net.routes {
            let ids: Vec<i64> = route
                .lanelets
                .iter()
                .map(|&l| sim::osm_writer::lanelet_osm_id(l))
                .collect();
            let path = map
                .reference_paths
                .iter()
                .find(|p| {
                    p.lanelets
                        .iter()
                        .map(|&l| map.lanelets[l].osm_id)
                        .eq(ids.iter().copied())
                })
                .unwrap_or_else(|| panic!("{kind:?}: no loader path for {}", route.label));
            // Smoothing cuts corners (see below): moving a line inwards by up to `smoothing`
            // shortens it by at most that times the angle it turns through (a route round the
            // roundabout to its third exit turns by more than 2 pi in all).
            let smoothing = path.max_offset_from_centreline_m;
            let mut turned = 0.0;
            let mut s = 0.0;
            while s + 0.5 < route.length {
                let turn = route.line.heading_at(s + 0.5) - route.line.heading_at(s);
                turned += hatn_core::frenet::wrap_angle(turn).abs();
                s += 0.5;
            }
            assert!(
                (path.length() - route.length).abs() < 1.5 + turned * smoothing,
                "{}: {} vs {} (smoothed by up to {smoothing})",
                route.label,
                path.length(),
                route.length
            );
            assert_eq!(path.stop_line_s.len(), 1, "{}", route.label);
            assert!(
                (path.stop_line_s[0] - route.hold_s).abs() < 0.2,
                "{}: stop line at {} vs {}",
                route.label,
                path.stop_line_s[0],
                route.hold_s
            );
            // The loader smooths reference paths (issue 9: 60 m cutoff, within 2.5 m), which
            // cuts the simulated junction's tight turns by up to 2.5 m (the simulator's drivers follow
            // the unsmoothed lanes). It reports by how much; beyond that, the loader's path
            // must be the simulator's lane within the old 0.25 m.
            let mut s = 0.0;
            while s < route.length {
                let p = route.line.point_at(s);
                let f = path.line.project_near(p, s - 3.0, s + 3.0);
                assert!(
                    f.d.abs() < 0.25 + smoothing,
                    "{} at s = {s}: d = {} (smoothed by up to {smoothing})",
                    route.label,
                    f.d
                );
                s += 2.0;
            }
        }
        // The simulator's own conflict analysis finds the same merges.
        let sim_merges = net
            .conflicts
            .iter()
            .filter(|c| c.kind == SimConflictKind::Merging)
            .count();
        if kind == SceneKind::Intersection {
            assert_eq!(sim_merges, merges);
            assert_eq!(net.conflicts.len(), map.conflict_points.len());
        }
    }
}

#[test]
fn same_seed_gives_the_same_bytes() {
    for kind in [SceneKind::Intersection, SceneKind::Roundabout] {
        let a = sim::simulate(&config(kind, 11, 40.0)).expect("run a");
        let b = sim::simulate(&config(kind, 11, 40.0)).expect("run b");
        let c = sim::simulate(&config(kind, 12, 40.0)).expect("run c");
        assert_eq!(a.osm, b.osm);
        assert_eq!(a.tracks_csv(), b.tracks_csv());
        assert_eq!(a.drivers_json(), b.drivers_json());
        assert_ne!(a.tracks_csv(), c.tracks_csv());
        assert!(a.stats.tracks > 3, "{kind:?}: {:?}", a.stats);

        let dir = tempfile::tempdir().expect("tempdir");
        let files = a.write(dir.path()).expect("write");
        let csv = std::fs::read_to_string(&files.tracks).expect("csv");
        assert_eq!(csv, a.tracks_csv());
        let header = csv.lines().next().expect("header");
        assert_eq!(
            header,
            "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"
        );
        let first = csv.lines().nth(1).expect("a row");
        let cols: Vec<&str> = first.split(',').collect();
        assert_eq!(cols[3], "car");
        assert!(cols[4].split('.').nth(1).is_none_or(|d| d.len() <= 3));
        assert!(files.map.ends_with(format!("maps/{}.osm", kind.name())));
        let drivers: Vec<sim::DriverRecord> =
            serde_json::from_str(&std::fs::read_to_string(&files.drivers).expect("json"))
                .expect("drivers parse");
        assert_eq!(drivers.len(), a.recording.tracks.len());
    }
}

#[test]
fn busy_runs_are_collision_free_and_within_the_acceleration_bound() {
    for kind in [SceneKind::Intersection, SceneKind::Roundabout] {
        let cfg = SimConfig {
            arrival_rate: Some(0.15),
            ..config(kind, 5, 90.0)
        };
        let out = sim::simulate(&cfg).expect("run");
        assert!(out.stats.completed >= 10, "{kind:?}: {:?}", out.stats);
        let hits = verify::collisions(&out.recording);
        assert!(
            hits.is_empty(),
            "{kind:?}: {} overlaps, first {:?}",
            hits.len(),
            hits[0]
        );
        let a = verify::max_acceleration(&out.recording);
        assert!(a <= 4.0, "{kind:?}: |a| up to {a}");

        // Positions stay within centimetres of the route's centreline.
        let layout = sim::build_layout(kind, cfg.arm_length());
        let net = Network::build(&layout).expect("network");
        let mut worst: f64 = 0.0;
        for (track, driver) in out.recording.tracks.iter().zip(&out.drivers) {
            assert_eq!(track.id, driver.track_id);
            let line = &net.routes[driver.route_index].line;
            for p in &track.points {
                worst = worst.max(line.project(p.pos).d.abs());
            }
        }
        assert!(worst < 0.1, "{kind:?}: |d| up to {worst}");
        // Some drivers changed behaviour on the way, and the sidecar says when.
        assert!(out.drivers.iter().any(|d| d.change.is_some()));
    }
}

#[test]
fn dense_mode_fills_the_scene_up_to_the_cap() {
    let cfg = SimConfig {
        vehicles_max: Some(60),
        ..config(SceneKind::Roundabout, 2, 150.0)
    };
    let out = sim::simulate(&cfg).expect("run");
    assert_eq!(out.stats.max_simultaneous, 60, "{:?}", out.stats);
    assert!(verify::collisions(&out.recording).is_empty());
}

/// A careful, predictable driver for the gap test.
fn test_driver(accepted_gap: f64) -> DriverParams {
    DriverParams {
        desired_speed: 8.0,
        time_headway: 1.5,
        min_gap: 2.0,
        max_accel: 2.0,
        comfortable_decel: 2.0,
        lateral_accel: 2.5,
        accepted_gap,
        follow_gap: 0.5,
        stop_duration: 1.0,
        rolling_stop_probability: 0.0,
        rolling_speed: 2.0,
    }
}

/// Track ids in the order two vehicles' centres pass the point where their routes cross or
/// merge. Vehicle A (id 1, on route `a`) is already let go, at 8 m/s, `a_to_zone` metres
/// before the conflict zone; vehicle B (id 2, on route `b`) waits at its entry's line.
fn passing_order(
    scene: SceneKind,
    a: &str,
    b: &str,
    a_to_zone: f64,
    b_accepted_gap: f64,
) -> Vec<u32> {
    let net = Network::build(&sim::build_layout(scene, 60.0)).expect("network");
    let route = |label: &str| {
        net.routes
            .iter()
            .position(|r| r.label == label)
            .expect("route")
    };
    let (ra, rb) = (route(a), route(b));
    let conflict = *net.routes[rb]
        .conflicts
        .iter()
        .find(|c| c.other_route == ra)
        .expect("the routes conflict");
    let hold_b = net.routes[rb].hold_s;
    let mut sim = Simulation::new(
        net,
        TrafficParams {
            seed: 1,
            arrival_rate: 0.0,
            vehicles_max: 10,
            change_fraction: 0.0,
        },
    );
    let spec = |route, accepted_gap| VehicleSpec {
        route,
        length: 4.5,
        width: 1.8,
        driver: test_driver(accepted_gap),
        rolls_stop: false,
        change: None,
        noise: Default::default(),
    };
    let id_a = sim.spawn(
        spec(ra, 1.0),
        conflict.other_lo - a_to_zone - 2.25,
        8.0,
        Phase::Committed,
    );
    let id_b = sim.spawn(
        spec(rb, b_accepted_gap),
        hold_b - 0.3 - 2.25,
        0.0,
        Phase::AtLine {
            arrived: -10.0,
            eligible_at: -10.0,
        },
    );
    let passing_s = |id: u32| {
        if id == id_a {
            conflict.other_s
        } else {
            conflict.s
        }
    };
    let mut order = Vec::new();
    for _ in 0..1200 {
        sim.step();
        for id in [id_a, id_b] {
            if order.contains(&id) {
                continue;
            }
            match sim.vehicle(id) {
                Some(v) if v.s < passing_s(id) => {}
                _ => order.push(id),
            }
        }
        if order.len() == 2 {
            break;
        }
    }
    assert_eq!(order.len(), 2, "both vehicles pass");
    let out = sim::into_output("test", String::new(), sim, 1200);
    assert!(verify::collisions(&out.recording).is_empty());
    order
}

#[test]
fn the_gap_rule_decides_who_crosses_first() {
    // B waits at the west stop line to go straight across A's path from the south.
    let order = |a_to_zone, gap| {
        passing_order(
            SceneKind::Intersection,
            "S->N (straight)",
            "W->E (straight)",
            a_to_zone,
            gap,
        )
    };
    // A far away leaves a gap that a driver accepting 1 s takes ...
    assert_eq!(order(60.0, 1.0), vec![2, 1]);
    // ... but a driver who wants 4 s lets A pass first.
    assert_eq!(order(60.0, 4.0), vec![1, 2]);
    // A nearer shrinks the gap below even 1 s: B waits.
    assert_eq!(order(25.0, 1.0), vec![1, 2]);
}

#[test]
fn entering_traffic_yields_to_circulating_traffic() {
    // A circulates past the east entry, where B waits to enter.
    let order = |a_to_zone, gap| {
        passing_order(
            SceneKind::Roundabout,
            "S->N (2nd exit)",
            "E->N (1st exit)",
            a_to_zone,
            gap,
        )
    };
    assert_eq!(order(10.0, 1.0), vec![1, 2]);
    assert_eq!(order(70.0, 1.0), vec![2, 1]);
    assert_eq!(order(70.0, 6.0), vec![1, 2]);
}
