//! Right of way: hold lines, the all-way stop's turns, gap acceptance, and the priority
//! order at conflicts.
//!
//! A vehicle is held at its entry's line (stop line or yield line) until it is *committed*.
//! When it may go (all-way stop: it has stopped, or rolls, and no conflicting vehicle that
//! arrived earlier is still waiting; yield: it is within decision distance), it looks at every
//! committed vehicle that has yet to clear a conflict zone on its route and, from both
//! drivers' arrival and clearing times, decides for each whether it can go in front of it
//! (the other arrives at least this driver's `accepted_gap` after it has cleared, and can
//! still stop comfortably) or behind it (it arrives at least `follow_gap` after the other has
//! cleared). It goes only if every such vehicle fits one way or the other and the resulting
//! order is consistent with the global priority keys; then it takes a key between those it
//! goes behind and those it goes in front of. Afterwards a vehicle never enters a zone that a
//! vehicle with a lower key has not cleared.

use super::driver::follow_accel;
use super::layout::HoldKind;
use super::network::{ConflictKind, Network};
use super::vehicle::{Phase, Vehicle, travel_time};

/// A yielding driver starts judging gaps this far before the yield line.
pub const YIELD_DECISION_DIST: f64 = 15.0;
/// Deceleration assumed when checking that a vehicle can still stop before a zone.
const YIELD_DECEL: f64 = 2.0;

/// Phase changes, commits and conflict-braking flags, vehicle by vehicle in a fixed order
/// (each decision sees the ones made before it in the same step).
pub(crate) fn update_phases(net: &Network, vehicles: &mut [Vehicle], t: f64) {
    for i in 0..vehicles.len() {
        let veh = &vehicles[i];
        let route = &net.routes[veh.spec.route];
        match veh.phase {
            Phase::Committed => {
                let braking = zones_to_brake_for(net, vehicles, i);
                vehicles[i].braking_for = braking;
            }
            Phase::Approaching => {
                if !front_of_queue(net, vehicles, i) {
                    continue;
                }
                let dist = route.hold_s - veh.front();
                let p = &veh.driver;
                let next = match route.hold {
                    HoldKind::AllWayStop => {
                        if veh.spec.rolls_stop && dist <= 2.5 && veh.v <= p.rolling_speed + 0.5 {
                            Some(Phase::AtLine {
                                arrived: t,
                                eligible_at: t,
                            })
                        } else if dist <= 1.5 && veh.v < 0.05 {
                            Some(Phase::AtLine {
                                arrived: t,
                                eligible_at: t + p.stop_duration,
                            })
                        } else {
                            None
                        }
                    }
                    HoldKind::Yield => (dist <= YIELD_DECISION_DIST).then_some(Phase::AtLine {
                        arrived: t,
                        eligible_at: t,
                    }),
                };
                if let Some(phase) = next {
                    vehicles[i].phase = phase;
                }
            }
            Phase::AtLine {
                arrived,
                eligible_at,
            } => {
                if t < eligible_at {
                    continue;
                }
                if route.hold == HoldKind::AllWayStop && !first_come(net, vehicles, i, arrived) {
                    continue;
                }
                if let Some((lower, upper)) = try_commit(net, vehicles, i) {
                    let key = pick_key(vehicles, lower, upper);
                    let veh = &mut vehicles[i];
                    veh.phase = Phase::Committed;
                    veh.key = key;
                }
            }
        }
    }
}

/// The braking a vehicle's right-of-way situation asks for: its hold line while it is not
/// committed, and the zones it has decided to stop before.
pub(crate) fn rule_accel(net: &Network, vehicles: &[Vehicle], i: usize) -> f64 {
    let me = &vehicles[i];
    let route = &net.routes[me.spec.route];
    let p = &me.driver;
    let mut a = f64::INFINITY;
    match me.phase {
        Phase::Approaching | Phase::AtLine { .. } => {
            let dist = route.hold_s - me.front();
            let rolling = me.spec.rolls_stop
                && route.hold == HoldKind::AllWayStop
                && me.phase == Phase::Approaching
                && dist > 2.0;
            if rolling {
                // Slow to rolling speed by the line instead of stopping at it.
                if dist < 30.0 && me.v > p.rolling_speed {
                    let vr = p.rolling_speed;
                    a = a.min((vr * vr - me.v * me.v) / (2.0 * (dist - 2.5).max(0.5)));
                }
            } else {
                a = a.min(follow_accel(p, me.v, dist - 0.2 + p.min_gap, 0.0, 0.0));
            }
        }
        Phase::Committed => {
            for c in &route.conflicts {
                if me.braking_for.contains(&c.conflict) {
                    let dist = c.lo - me.front();
                    a = a.min(follow_accel(p, me.v, dist - 0.5 + p.min_gap, 0.0, 0.0));
                }
            }
        }
    }
    a
}

/// Conflicts whose zone vehicle `i` must stop before now: a vehicle ordered before it has
/// not cleared the zone, and either it could not make it after that vehicle at its present
/// speed, or it is about to run out of room to stop comfortably (or it already started).
fn zones_to_brake_for(net: &Network, vehicles: &[Vehicle], i: usize) -> Vec<usize> {
    let me = &vehicles[i];
    let route = &net.routes[me.spec.route];
    let mut out = Vec::new();
    for c in &route.conflicts {
        if me.rear() > c.hi || me.front() > c.lo + 0.05 {
            continue;
        }
        let mut blocked = false;
        let mut t_clear = f64::NEG_INFINITY;
        for other in vehicles {
            if other.spec.route != c.other_route
                || other.phase != Phase::Committed
                || other.key >= me.key
                || other.rear() >= c.other_hi
            {
                continue;
            }
            blocked = true;
            let cap = other.profile_min(other.s, c.other_hi);
            t_clear = t_clear.max(travel_time(
                c.other_hi - other.rear(),
                other.v,
                0.5 * other.driver.max_accel,
                cap,
            ));
        }
        if !blocked {
            continue;
        }
        let dist = c.lo - me.front();
        let started = me.braking_for.contains(&c.conflict);
        let must = dist - 0.5 < me.v * me.v / (2.0 * 1.8) + 0.5 * me.v + 1.0;
        let t_arrive = if me.v > 0.1 {
            dist / me.v
        } else {
            f64::INFINITY
        };
        if started || must || t_arrive < t_clear + 0.5 {
            out.push(c.conflict);
        }
    }
    out
}

/// No vehicle from the same entry that is not yet committed is ahead of vehicle `i`.
fn front_of_queue(net: &Network, vehicles: &[Vehicle], i: usize) -> bool {
    let me = &vehicles[i];
    let entry = net.routes[me.spec.route].entry;
    !vehicles.iter().any(|o| {
        o.track_id != me.track_id
            && o.phase != Phase::Committed
            && net.routes[o.spec.route].entry == entry
            && o.s > me.s
    })
}

/// All-way stop: no vehicle waiting at another line, with a route conflicting with ours,
/// arrived before us.
fn first_come(net: &Network, vehicles: &[Vehicle], i: usize, arrived: f64) -> bool {
    let me = &vehicles[i];
    !vehicles.iter().any(|o| {
        let Phase::AtLine {
            arrived: theirs, ..
        } = o.phase
        else {
            return false;
        };
        o.track_id != me.track_id
            && (theirs, o.track_id) < (arrived, me.track_id)
            && net.conflicting[me.spec.route][o.spec.route]
    })
}

/// Gap acceptance for vehicle `i`; the open interval of keys it may take if it goes now.
pub(crate) fn try_commit(net: &Network, vehicles: &[Vehicle], i: usize) -> Option<(f64, f64)> {
    let me = &vehicles[i];
    let r = me.spec.route;
    let route = &net.routes[r];
    let p = &me.driver;
    let mut lower = f64::NEG_INFINITY;
    let mut upper = f64::INFINITY;

    // Committed vehicles on our lane keep their order: ahead of us stays ahead.
    for (q, couplings) in net.couplings[r].iter().enumerate() {
        for other in vehicles {
            if other.spec.route != q
                || other.phase != Phase::Committed
                || other.track_id == me.track_id
            {
                continue;
            }
            for c in couplings {
                let s_on_mine = other.s - c.offset;
                if s_on_mine < c.lo || s_on_mine > c.hi {
                    continue;
                }
                if s_on_mine > me.s {
                    lower = lower.max(other.key);
                } else {
                    upper = upper.min(other.key);
                }
            }
        }
    }

    // (vehicle index, can go in front of it, can go behind it)
    let mut claims: Vec<(usize, bool, bool)> = Vec::new();
    let accel = 0.9 * p.max_accel;
    for c in &route.conflicts {
        if me.rear() >= c.hi {
            continue;
        }
        let cap = me.profile_min(me.s, c.hi);
        let my_arrival = travel_time(c.lo - me.front(), me.v, accel, cap);
        let my_clearing = travel_time(c.hi - me.rear(), me.v, accel, cap);
        for (j, other) in vehicles.iter().enumerate() {
            if other.spec.route != c.other_route
                || other.phase != Phase::Committed
                || other.rear() >= c.other_hi
            {
                continue;
            }
            let cap_j = other.profile_min(other.s, c.other_hi);
            let dist_j = c.other_lo - other.front();
            let their_arrival = if dist_j <= 0.0 {
                0.0
            } else {
                travel_time(dist_j, other.v, other.driver.max_accel, cap_j)
            };
            let their_clearing = travel_time(
                c.other_hi - other.rear(),
                other.v,
                0.5 * other.driver.max_accel,
                cap_j,
            );
            let can_yield = dist_j - 0.5 >= other.v * other.v / (2.0 * YIELD_DECEL) + 0.3 * other.v;
            let before = can_yield && their_arrival - my_clearing >= p.accepted_gap;
            // Merging behind a vehicle: car following takes over once it is past the merge.
            let margin = match c.kind {
                ConflictKind::Crossing => p.follow_gap,
                ConflictKind::Merging => 0.5 * p.follow_gap,
            };
            let after = my_arrival >= their_clearing + margin;
            match claims.iter_mut().find(|c| c.0 == j) {
                Some(claim) => {
                    claim.1 &= before;
                    claim.2 &= after;
                }
                None => claims.push((j, before, after)),
            }
        }
    }
    let mut either = Vec::new();
    for &(j, before, after) in &claims {
        let key = vehicles[j].key;
        match (before, after) {
            (false, false) => return None,
            (true, false) => upper = upper.min(key),
            (false, true) => lower = lower.max(key),
            (true, true) => either.push(key),
        }
    }
    // Where both would do, let the other go first unless it is ordered after a vehicle we
    // must precede anyway.
    for key in either {
        if key < upper {
            lower = lower.max(key);
        }
    }
    (lower < upper).then_some((lower, upper))
}

/// A key strictly between `lower` and `upper` and unlike any committed vehicle's key;
/// renumbers all keys (keeping their order) when the interval has become too narrow.
fn pick_key(vehicles: &mut [Vehicle], mut lower: f64, mut upper: f64) -> f64 {
    for _ in 0..2 {
        let above = vehicles
            .iter()
            .filter(|v| v.phase == Phase::Committed && v.key > lower)
            .map(|v| v.key)
            .fold(f64::INFINITY, f64::min);
        let hi = upper.min(above);
        let key = match (lower.is_finite(), hi.is_finite()) {
            (true, true) => (lower + hi) / 2.0,
            (true, false) => lower + 1.0,
            (false, true) => hi - 1.0,
            (false, false) => 0.0,
        };
        if !(lower.is_finite() && hi.is_finite()) || hi - lower > 1e-6 {
            return key;
        }
        // Renumber 1, 2, 3, ... in key order and map the bounds along.
        let mut keys: Vec<f64> = vehicles
            .iter()
            .filter(|v| v.phase == Phase::Committed)
            .map(|v| v.key)
            .collect();
        keys.sort_by(f64::total_cmp);
        keys.dedup();
        let rank = |k: f64| keys.partition_point(|&x| x < k) as f64 + 1.0;
        for v in vehicles.iter_mut().filter(|v| v.phase == Phase::Committed) {
            v.key = rank(v.key);
        }
        if lower.is_finite() {
            lower = rank(lower);
        }
        if upper.is_finite() {
            upper = rank(upper);
        }
    }
    (lower + upper) / 2.0
}
