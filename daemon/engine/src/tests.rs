use super::*;
use hatn_e2e::{TICK_NS, frame, snapshot_at as snapshot};
use hatn_types::{AgentState, DT_S, NO_ROUTE, T_F};

/// The e2e fixture's car, on y = 0 (it puts every id on a lane of its own).
fn car(id: u32, x: f32, vx: f32) -> AgentState {
    AgentState {
        y: 0.0,
        ..hatn_e2e::car(id, x, vx)
    }
}

fn engine(threads: usize) -> Engine {
    let cfg = EngineConfig {
        threads,
        parallel_min_agents: 2,
        ..EngineConfig::default()
    };
    Engine::new(cfg, ConstantVelocity::default(), None).unwrap()
}

#[test]
fn constant_velocity_extrapolates() {
    let mut e = engine(1);
    let mut out = frame();
    let r = e
        .tick(&snapshot(1, TICK_NS, &[car(7, 10.0, 5.0)]), &mut out)
        .unwrap();
    assert_eq!(r.predicted, 1);
    let p = out.get(7).unwrap();
    assert!(p.is_predicted());
    assert_ne!(p.status & status::KINEMATIC_FALLBACK, 0);
    assert_ne!(p.status & status::SHORT_HISTORY, 0);
    let last = p.modes()[0].points[T_F - 1];
    let t = T_F as f32 * DT_S;
    assert!((last[0] - (10.0 + 5.0 * t)).abs() < 1e-4);
    assert_eq!(out.seq, 1);
    assert_eq!(out.source_seq, 1);

    // With two positions the velocity is their backward difference (0.6 m in 0.1 s), not the
    // reported 5 m/s, as `hatn eval`'s CV.
    e.tick(&snapshot(2, 2 * TICK_NS, &[car(7, 10.6, 5.0)]), &mut out)
        .unwrap();
    let last = out.get(7).unwrap().modes()[0].points[T_F - 1];
    assert!((last[0] - (10.6 + 6.0 * t)).abs() < 1e-3, "{last:?}");

    let cv = ConstantVelocity {
        velocity: CvVelocity::Reported,
        ..ConstantVelocity::default()
    };
    let mut e = Engine::new(EngineConfig::default(), cv, None).unwrap();
    e.tick(&snapshot(1, TICK_NS, &[car(7, 10.0, 5.0)]), &mut out)
        .unwrap();
    e.tick(&snapshot(2, 2 * TICK_NS, &[car(7, 10.6, 5.0)]), &mut out)
        .unwrap();
    let last = out.get(7).unwrap().modes()[0].points[T_F - 1];
    assert!((last[0] - (10.6 + 5.0 * t)).abs() < 1e-3, "{last:?}");
}

#[test]
fn bad_agents_are_flagged_and_the_rest_predicted() {
    let mut e = engine(1);
    let mut out = frame();
    let agents = [
        car(1, 0.0, 1.0),
        AgentState {
            x: f32::NAN,
            ..car(2, 0.0, 1.0)
        },
        AgentState {
            vy: f32::INFINITY,
            ..car(3, 0.0, 1.0)
        },
        car(1, 5.0, 1.0),
        car(4, 0.0, 1.0),
    ];
    let r = e.tick(&snapshot(1, TICK_NS, &agents), &mut out).unwrap();
    assert_eq!(r.rejected, 3);
    assert_eq!(out.rejected_agents, 3);
    assert_eq!(out.len, 5);
    let st: Vec<u32> = out.agents().iter().map(|a| a.status).collect();
    assert!(out.agents()[0].is_predicted());
    assert_ne!(st[1] & status::REJECTED_INVALID, 0);
    assert_ne!(st[2] & status::REJECTED_INVALID, 0);
    assert_ne!(st[3] & status::REJECTED_DUPLICATE, 0);
    assert!(out.agents()[4].is_predicted());
    assert!(!out.agents()[1].is_predicted());
    assert_eq!(e.tracks().active(), 2);
}

#[test]
fn bad_snapshots_are_skipped_and_counted() {
    let mut e = engine(1);
    let mut out = frame();
    e.tick(&snapshot(1, 5 * TICK_NS, &[car(1, 0.0, 1.0)]), &mut out)
        .unwrap();
    // Time going backwards is rejected; standing still is a duplicate, skipped.
    let err = e
        .tick(&snapshot(2, 4 * TICK_NS, &[car(1, 0.0, 1.0)]), &mut out)
        .unwrap_err();
    assert!(matches!(err, SnapshotRejection::TimeBackwards { .. }));
    let err = e
        .tick(&snapshot(2, 5 * TICK_NS, &[car(1, 0.0, 1.0)]), &mut out)
        .unwrap_err();
    assert!(matches!(err, SnapshotRejection::Duplicate { .. }));
    let mut s = snapshot(3, 6 * TICK_NS, &[car(1, 0.0, 1.0)]);
    s.layout_version = 999;
    assert!(matches!(
        e.tick(&s, &mut out),
        Err(SnapshotRejection::BadLayout { found: 999 })
    ));
    assert_eq!(e.stats().rejected_snapshots, 2);
    assert_eq!(e.stats().duplicate_snapshots, 1);
    assert_eq!(e.stats().ticks, 1);
    // The daemon goes on.
    e.tick(&snapshot(4, 6 * TICK_NS, &[car(1, 0.1, 1.0)]), &mut out)
        .unwrap();
    assert_eq!(
        e.tracks()
            .slot(e.tracks().slot_of(1).unwrap())
            .history
            .len(),
        2
    );
}

#[test]
fn a_reset_perception_clock_is_followed_after_a_streak() {
    let cfg = EngineConfig {
        threads: 1,
        clock_reset_after: 3,
        ..EngineConfig::default()
    };
    let mut e = Engine::new(cfg, ConstantVelocity::default(), None).unwrap();
    let mut out = frame();
    e.tick(&snapshot(1, 1000 * TICK_NS, &[car(1, 0.0, 1.0)]), &mut out)
        .unwrap();
    assert!(e.tick(&snapshot(2, TICK_NS, &[]), &mut out).is_err());
    assert!(e.tick(&snapshot(3, 2 * TICK_NS, &[]), &mut out).is_err());
    assert!(e.tick(&snapshot(4, 3 * TICK_NS, &[]), &mut out).is_ok());
    assert_eq!(e.stats().clock_resets, 1);
}

fn history_len(e: &Engine, id: u32) -> usize {
    e.tracks()
        .slot_of(id)
        .map_or(0, |s| e.tracks().slot(s).history.len())
}

/// Cars 1..=n driving at 10 m/s along x, at step `k`.
fn fleet(k: u64, n: u32) -> Vec<AgentState> {
    (1..=n)
        .map(|id| AgentState {
            y: 4.0 * id as f32,
            ..car(id, k as f32, 10.0)
        })
        .collect()
}

/// Steps `1..=last` of [`fleet`] with `n` cars, each accepted: histories to build on.
fn warm_up(e: &mut Engine, out: &mut PredictionFrame, last: u64, n: u32) {
    for k in 1..=last {
        e.tick(&snapshot(k, k * TICK_NS, &fleet(k, n)), out)
            .unwrap();
    }
}

#[test]
fn a_stalled_perception_repeating_its_stamp_wipes_nothing() {
    let mut e = engine(1);
    let mut out = frame();
    warm_up(&mut e, &mut out, 12, 5);
    // Stalled: the same snapshot again and again.
    for _ in 0..50 {
        let err = e
            .tick(&snapshot(12, 12 * TICK_NS, &fleet(12, 5)), &mut out)
            .unwrap_err();
        assert!(matches!(err, SnapshotRejection::Duplicate { .. }));
    }
    assert_eq!(e.stats().clock_resets, 0);
    assert_eq!(e.tracks().active(), 5);
    e.tick(&snapshot(13, 13 * TICK_NS, &fleet(13, 5)), &mut out)
        .unwrap();
    assert_eq!(history_len(&e, 3), 13, "the histories went on");
}

#[test]
fn one_snapshot_stamped_far_ahead_costs_nothing_but_itself() {
    let mut e = engine(1);
    let mut out = frame();
    warm_up(&mut e, &mut out, 10, 4);
    let err = e
        .tick(&snapshot(11, 3_600_000 * TICK_NS, &fleet(11, 4)), &mut out)
        .unwrap_err();
    assert!(matches!(err, SnapshotRejection::TimeJump { .. }));
    // The next second of real data is taken, on the same histories.
    for k in 11..=20 {
        e.tick(&snapshot(k + 1, k * TICK_NS, &fleet(k, 4)), &mut out)
            .unwrap();
    }
    assert_eq!(e.tracks().active(), 4);
    assert_eq!(history_len(&e, 2), 20);
    assert_eq!(e.stats().clock_resets, 0);
}

#[test]
fn a_teleport_or_a_reused_id_starts_a_new_track() {
    let mut e = engine(1);
    let mut out = frame();
    warm_up(&mut e, &mut out, 5, 3);
    let mut agents = fleet(6, 3);
    // Car 1 jumps 40 m; car 2's id now names a pedestrian elsewhere.
    agents[0].x += 40.0;
    agents[1] = AgentState {
        kind: 2,
        x: 200.0,
        vx: 1.0,
        ..agents[1]
    };
    e.tick(&snapshot(6, 6 * TICK_NS, &agents), &mut out)
        .unwrap();
    for id in [1, 2] {
        assert_ne!(out.get(id).unwrap().status & status::TRACK_RESTARTED, 0);
        assert_eq!(history_len(&e, id), 1, "track {id}");
    }
    assert_eq!(out.get(3).unwrap().status & status::TRACK_RESTARTED, 0);
    assert_eq!(history_len(&e, 3), 6);
    assert!(out.get(1).unwrap().is_predicted());
    assert_eq!(e.stats().track_restarts, 2);
}

#[test]
fn smooth_traffic_never_restarts_a_track() {
    let mut e = engine(1);
    let mut out = frame();
    // Braking at 8 m/s² with 0.3 m of position noise.
    let mut x = 0.0f32;
    let mut v = 20.0f32;
    for k in 1..=40u64 {
        let noise = if k % 2 == 0 { 0.3 } else { -0.3 };
        e.tick(&snapshot(k, k * TICK_NS, &[car(1, x + noise, v)]), &mut out)
            .unwrap();
        x += v * 0.1;
        v = (v - 0.8).max(0.0);
    }
    assert_eq!(e.stats().track_restarts, 0);
    assert_eq!(history_len(&e, 1), HISTORY_CAP);
}

#[test]
fn observed_snapshots_feed_the_histories_without_a_tick() {
    let mut e = engine(1);
    let mut out = frame();
    e.tick(&snapshot(1, TICK_NS, &fleet(1, 2)), &mut out)
        .unwrap();
    for k in 2..=5 {
        e.observe(&snapshot(k, k * TICK_NS, &fleet(k, 2))).unwrap();
    }
    e.tick(&snapshot(6, 6 * TICK_NS, &fleet(6, 2)), &mut out)
        .unwrap();
    assert_eq!(e.stats().ticks, 2);
    assert_eq!(e.stats().observed_only, 4);
    assert_eq!(out.seq, 2);
    assert_eq!(history_len(&e, 1), 6);
    // Observing judges time like a tick.
    assert!(e.observe(&snapshot(7, 6 * TICK_NS, &fleet(6, 2))).is_err());
}

#[test]
fn lying_len_is_clamped_and_flagged() {
    let mut e = engine(1);
    let mut out = frame();
    let mut s = snapshot(1, TICK_NS, &[]);
    for i in 0..MAX_AGENTS {
        s.push(car(i as u32, i as f32, 1.0));
    }
    s.len = 10_000;
    let r = e.tick(&s, &mut out).unwrap();
    assert!(r.truncated);
    assert_eq!(out.flags & frame_flags::TRUNCATED, frame_flags::TRUNCATED);
    assert_eq!(out.len as usize, MAX_AGENTS);
    assert_eq!(out.rejected_agents as usize, 10_000 - MAX_AGENTS);
}

#[test]
fn garbage_bytes_never_panic() {
    let mut e = engine(2);
    let mut out = frame();
    let mut rng = 0x9E37_79B9_7F4A_7C15u64;
    for k in 0..200u64 {
        let mut s = snapshot(k, (k + 1) * TICK_NS, &[]);
        // SAFETY: every bit pattern is a valid PerceptionSnapshot (integers and floats).
        let bytes = unsafe {
            std::slice::from_raw_parts_mut(
                (&mut *s as *mut PerceptionSnapshot).cast::<u8>(),
                size_of::<PerceptionSnapshot>(),
            )
        };
        for b in bytes.iter_mut() {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            *b = rng as u8;
        }
        if k % 2 == 0 {
            s.layout_version = LAYOUT_VERSION;
            s.stamp_ns = (k + 1) * TICK_NS;
        }
        let _ = e.tick(&s, &mut out);
        assert!(
            out.agents().iter().all(|a| a.is_predicted()
                || a.status & status::REJECTED_ANY != 0
                || a.num_modes == 0)
        );
    }
}

/// Constant velocity that splits across threads from 2 agents and counts, per track, how often
/// it predicted it (in its per-track state), reporting the count as `goal_distance_m`.
struct CountingCv;

impl Predictor for CountingCv {
    type TrackState = u32;
    fn name(&self) -> &'static str {
        "counting-cv"
    }
    fn parallel_min_agents(&self) -> usize {
        2
    }
    fn predict(&self, view: &TickView<'_>, i: usize, n: &mut u32, out: &mut AgentPrediction) {
        ConstantVelocity::default().predict(view, i, &mut (), out);
        *n += 1;
        out.goal_distance_m = *n as f32;
    }
}

fn counting(threads: usize) -> Engine<CountingCv> {
    let cfg = EngineConfig {
        threads,
        parallel_min_agents: 2,
        ..EngineConfig::default()
    };
    Engine::new(cfg, CountingCv, None).unwrap()
}

#[test]
fn two_threads_match_one_and_keep_per_track_state() {
    let mut e1 = counting(1);
    let mut e2 = counting(2);
    let (mut o1, mut o2) = (frame(), frame());
    for k in 1..=12u64 {
        // Track 1000 + k joins at step k, so counts differ per track.
        let agents: Vec<AgentState> = (0..100)
            .map(|i| car(i, i as f32 + k as f32 * 0.5, 5.0 + i as f32 * 0.01))
            .chain(std::iter::once(car(1000 + k as u32, 0.0, 1.0)))
            .collect();
        let s = snapshot(k, k * TICK_NS, &agents);
        e1.tick(&s, &mut o1).unwrap();
        e2.tick(&s, &mut o2).unwrap();
        assert_eq!(o1.agents(), o2.agents());
    }
    let p = o2.get(3).unwrap();
    assert_eq!(p.status & status::SHORT_HISTORY, 0);
    assert_eq!(p.goal_distance_m, 12.0);
    assert_eq!(o2.get(1012).unwrap().goal_distance_m, 1.0);
}

/// Constant velocity that counts every prediction it makes, across threads.
struct TallyCv(Arc<std::sync::atomic::AtomicUsize>);

impl Predictor for TallyCv {
    type TrackState = ();
    fn name(&self) -> &'static str {
        "tally-cv"
    }
    fn parallel_min_agents(&self) -> usize {
        2
    }
    fn predict(&self, view: &TickView<'_>, i: usize, _: &mut (), out: &mut AgentPrediction) {
        ConstantVelocity::default().predict(view, i, &mut (), out);
        self.0.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    }
}

#[test]
fn a_frame_is_announced_once_when_at_most_one_vehicle_per_thread_is_left() {
    use std::cell::Cell;
    use std::sync::atomic::Ordering::SeqCst;
    for threads in [1, 2] {
        let cfg = EngineConfig {
            threads,
            parallel_min_agents: 2,
            ..EngineConfig::default()
        };
        let predicted = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let mut e = Engine::new(cfg, TallyCv(predicted.clone()), None).unwrap();
        let mut out = frame();
        for (k, n) in [0u32, 1, 2, 3, 7, 64, 5].into_iter().enumerate() {
            let k = k as u64 + 1;
            let before = predicted.load(SeqCst);
            let calls = Cell::new(0);
            let done_when_called = Cell::new(0);
            let hook = || {
                calls.set(calls.get() + 1);
                done_when_called.set(predicted.load(SeqCst) - before);
            };
            let s = snapshot(k, k * TICK_NS, &fleet(k, n));
            e.tick_announcing(&s, &mut out, &hook).unwrap();
            let n = n as usize;
            assert_eq!(calls.get(), 1, "{threads} threads, {n} vehicles");
            assert!(
                done_when_called.get() + threads >= n,
                "{threads} threads, {n} vehicles: announced with {} done",
                done_when_called.get()
            );
            if threads == 1 && n > 0 {
                assert_eq!(
                    done_when_called.get(),
                    n - 1,
                    "announced before the last one"
                );
            }
        }
        // A rejected snapshot is not announced.
        let calls = Cell::new(0);
        let stale = snapshot(1, TICK_NS, &fleet(1, 3));
        assert!(
            e.tick_announcing(&stale, &mut out, &|| calls.set(calls.get() + 1))
                .is_err()
        );
        assert_eq!(calls.get(), 0);
    }
}

#[test]
fn unseen_tracks_are_forgotten() {
    let mut e = engine(1);
    let mut out = frame();
    e.tick(
        &snapshot(1, TICK_NS, &[car(1, 0.0, 1.0), car(2, 0.0, 1.0)]),
        &mut out,
    )
    .unwrap();
    let mut t = TICK_NS;
    for k in 0..30 {
        t += TICK_NS;
        e.tick(&snapshot(2 + k, t, &[car(1, 0.0, 1.0)]), &mut out)
            .unwrap();
    }
    assert!(e.tracks().slot_of(2).is_none());
    assert!(e.tracks().slot_of(1).is_some());
}

mod path_cv {
    use super::*;
    use crate::data::test_map::{osm, v};
    use crate::frenet::Frenet;

    /// A fork: an approach east along y = 0 to x = 0, then either a quarter circle of radius
    /// 20 turning north or straight on east (joined by the loader's geometric fallback).
    fn bend_map() -> Arc<Map> {
        let approach = vec![v(-60.0, 0.0), v(-30.0, 0.0), v(0.0, 0.0)];
        let mut bend = vec![v(0.0, 0.0)];
        for i in 1..=12 {
            let a = std::f64::consts::FRAC_PI_2 * i as f64 / 12.0;
            bend.push(v(20.0 * a.sin(), 20.0 - 20.0 * a.cos()));
        }
        bend.push(v(20.0, 60.0));
        let straight = vec![v(0.0, 0.0), v(30.0, 0.0), v(60.0, 0.0)];
        let map = Map::from_osm_str("fork", &osm(&[approach, bend, straight])).unwrap();
        assert_eq!(map.reference_paths.len(), 2);
        Arc::new(map)
    }

    fn path_engine(map: Option<Arc<Map>>) -> Engine<PathCv> {
        let cfg = EngineConfig {
            threads: 1,
            ..EngineConfig::default()
        };
        Engine::new(cfg, PathCv::default(), map).unwrap()
    }

    fn agent(id: u32, kind: u8, p: glam::DVec2, yaw: f64, speed: f64) -> AgentState {
        AgentState {
            track_id: id,
            kind,
            x: p.x as f32,
            y: p.y as f32,
            vx: (speed * yaw.cos()) as f32,
            vy: (speed * yaw.sin()) as f32,
            yaw: yaw as f32,
            length: 4.5,
            width: 1.8,
            ..Default::default()
        }
    }

    /// Feeds `steps` ticks of agents given by `at(step)`; returns the last frame.
    fn run(
        e: &mut Engine<PathCv>,
        steps: u64,
        at: impl Fn(u64) -> Vec<AgentState>,
    ) -> Box<PredictionFrame> {
        let mut out = frame();
        for k in 1..=steps {
            e.tick(&snapshot(k, k * TICK_NS, &at(k)), &mut out).unwrap();
        }
        out
    }

    fn turning_path(map: &Map) -> u32 {
        map.reference_paths
            .iter()
            .find(|p| p.line.point_at(p.length()).y > 30.0)
            .unwrap()
            .id
    }

    #[test]
    fn a_vehicle_in_a_bend_gets_modes_along_its_path() {
        let map = bend_map();
        let turn = turning_path(&map);
        let line = map.path(turn).line.clone();
        let s0 = line.project(v(0.0, 0.0)).s;
        let speed = 8.0;
        // Driving along the arc's centreline, 0.4 m left of it, heading with the path.
        let at = |k: u64| {
            let s = s0 + 2.0 + speed * (k as f64 * 0.1);
            let p = line.to_cartesian(Frenet { s, d: 0.4 });
            vec![agent(1, 1, p, line.heading_at(s), speed)]
        };
        let mut e = path_engine(Some(map.clone()));
        let out = run(&mut e, 12, at);
        let p = out.get(1).unwrap();
        assert_ne!(p.status & status::ROUTE_INFERRED, 0, "{:#x}", p.status);
        assert_eq!(p.status & (status::KINEMATIC_FALLBACK | status::MODEL), 0);
        assert_eq!(p.status & status::SHORT_HISTORY, 0);
        let m = &p.modes()[0];
        assert_eq!(m.route_id, turn);
        // Every point hands over from constant velocity to the arc 0.4 m off its centreline,
        // covering the last displacement's speed at that offset (arc length runs a little
        // faster there, on the inside of the bend), with weight exp(-t / tau) on CV.
        let (a, b) = (at(11)[0], at(12)[0]);
        let vel = v((b.x - a.x) as f64 / 0.1, (b.y - a.y) as f64 / 0.1);
        let now = v(b.x as f64, b.y as f64);
        let measured = vel.length();
        let s_now = line.project(now).s;
        let tau = crate::kinematics::path_follow::CV_BLEND_TAU_S;
        let mut s = s_now;
        for (k, q) in m.points.iter().enumerate() {
            let t = (k + 1) as f64 * 0.1;
            let half = s + 0.05 * measured / line.scale_at(Frenet { s, d: 0.4 });
            s += 0.1 * measured / line.scale_at(Frenet { s: half, d: 0.4 });
            let on_arc = line.to_cartesian(Frenet { s, d: 0.4 });
            let w = (-t / tau).exp();
            let expect = (now + vel * t) * w + on_arc * (1.0 - w);
            let got = v(q[0] as f64, q[1] as f64);
            assert!(
                got.distance(expect) < 0.02,
                "step {k}: {got:?} vs {expect:?}"
            );
        }
        // The end point has turned north: nothing like constant velocity.
        assert!(m.points[T_F - 1][1] > 15.0, "{:?}", m.points[T_F - 1]);
        assert!((p.goal_distance_m - (measured * 3.0) as f32).abs() < 0.01);
    }

    #[test]
    fn probabilities_sum_to_one_and_are_sorted() {
        let map = bend_map();
        let turn = turning_path(&map);
        // Straight east on the shared part, far enough before the fork that both paths fit,
        // close enough that they part within the 3 s horizon.
        let at = |k: u64| vec![agent(1, 1, v(-25.0 + 1.0 * k as f64, 0.0), 0.0, 10.0)];
        let mut e = path_engine(Some(map));
        let out = run(&mut e, 10, at);
        let p = out.get(1).unwrap();
        let modes = p.modes();
        assert_eq!(modes.len(), 2, "{modes:?}");
        let sum: f32 = modes.iter().map(|m| m.probability).sum();
        assert!((sum - 1.0).abs() < 1e-5, "{sum}");
        assert!(
            modes
                .windows(2)
                .all(|w| w[0].probability >= w[1].probability)
        );
        assert!(modes.iter().any(|m| m.route_id == turn));
        assert!(modes.iter().all(|m| m.route_id != NO_ROUTE));
        // Heading straight on with no yaw rate: the straight path is the more likely one.
        assert_ne!(modes[0].route_id, turn);
    }

    #[test]
    fn paths_that_agree_over_the_horizon_are_one_mode() {
        let map = bend_map();
        // Slow and far from the fork: both paths run through the same lanelets for 3 s.
        let at = |k: u64| vec![agent(1, 1, v(-55.0 + 0.2 * k as f64, 0.0), 0.0, 2.0)];
        let mut e = path_engine(Some(map));
        let out = run(&mut e, 10, at);
        let p = out.get(1).unwrap();
        assert_eq!(p.num_modes, 1);
        assert!((p.modes()[0].probability - 1.0).abs() < 1e-6);
    }

    #[test]
    fn off_map_pedestrian_and_new_vehicles_get_the_fallback_with_their_flags() {
        let map = bend_map();
        let at = |k: u64| {
            let x = k as f64;
            let mut a = vec![
                // Far from every lanelet.
                agent(1, 1, v(-40.0 + x, 200.0), 0.0, 10.0),
                // A pedestrian on the road.
                agent(2, 0, v(-40.0 + 0.1 * x, 0.0), 0.0, 1.0),
                // On the road but facing the wrong way.
                agent(3, 1, v(-10.0 - x, 0.0), std::f64::consts::PI, 10.0),
            ];
            if k == 10 {
                a.push(agent(4, 1, v(-40.0, 0.0), 0.0, 10.0));
            }
            a
        };
        let mut e = path_engine(Some(map));
        let out = run(&mut e, 10, at);
        let fallback = |id: u32| {
            let p = out.get(id).unwrap();
            assert!(p.is_predicted());
            assert_eq!(p.num_modes, 1);
            assert_eq!(p.modes()[0].route_id, NO_ROUTE);
            assert_ne!(p.status & status::KINEMATIC_FALLBACK, 0);
            assert_eq!(p.status & status::ROUTE_INFERRED, 0);
            p.status
        };
        assert_ne!(fallback(1) & status::OFF_MAP, 0);
        let ped = fallback(2);
        assert_ne!(ped & status::NOT_VEHICLE, 0);
        assert_eq!(ped & status::OFF_MAP, 0);
        assert_ne!(fallback(3) & status::OFF_MAP, 0);
        let new = fallback(4);
        assert_ne!(new & status::SHORT_HISTORY, 0);
        assert_eq!(new & status::OFF_MAP, 0);
    }

    #[test]
    fn without_a_map_it_serves_constant_velocity() {
        let mut e = path_engine(None);
        let out = run(&mut e, 3, |k| {
            vec![agent(1, 1, v(k as f64, 0.0), 0.0, 10.0)]
        });
        let p = out.get(1).unwrap();
        assert_ne!(p.status & status::KINEMATIC_FALLBACK, 0);
        assert_eq!(p.status & (status::OFF_MAP | status::ROUTE_INFERRED), 0);
    }
}
