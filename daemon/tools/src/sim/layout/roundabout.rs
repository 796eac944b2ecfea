//! `SIM_Roundabout`: a single-lane roundabout with four arms, counter-clockwise circulation.
//!
//! Each arm has an incoming and an outgoing lane separated by a splitter island. The ring is
//! cut into lanelets at every diverge (exit) and merge (entry) point; an entry lanelet ends on
//! the same two nodes as the ring lanelet it merges into (so both have the same successor),
//! an exit lanelet starts on the same two nodes as the ring lanelet it leaves from. Entering
//! traffic yields: one `right_of_way` regulatory element per arm, its `yield` member the
//! incoming lane (with a `ref_line` near its end) and its `right_of_way` member the ring
//! lanelet arriving at the merge, as `DR_USA_Roundabout_SR.osm` does.

use glam::DVec2;

use super::{
    CENTER, EntryDef, HoldKind, Layout, MemberRef, RegElemDef, RouteDef, VIRTUAL, arc_points, dir,
    hermite, interior, line_points,
};

pub const NAME: &str = "SIM_Roundabout";
pub const LANE_WIDTH: f64 = 3.5;
/// Radius of the ring's centreline.
pub const RING_RADIUS: f64 = 16.0;
pub const RING_WIDTH: f64 = 5.0;
/// Half-width of the splitter island between an arm's two lanes.
pub const SPLITTER_HALF: f64 = 1.0;
/// Arm lanes end (and entry/exit lanelets begin) at this distance from the centre.
pub const ARM_START: f64 = 24.0;
/// Angular offset of the merge (entry) and diverge (exit) points from the arm axis.
pub const MERGE_ANGLE_DEG: f64 = 25.0;
pub const DIVERGE_ANGLE_DEG: f64 = 25.0;
/// The yield line lies this far before the end of each incoming lane.
pub const YIELD_LINE_BEFORE_END: f64 = 1.0;

const ARM_NAMES: [&str; 4] = ["E", "N", "W", "S"];
const CURB: &[(&str, &str)] = &[("subtype", "high"), ("type", "curbstone")];

/// Builds the scene; `arm_length` is the length of each arm's lanes (metres).
pub fn build(arm_length: f64) -> Layout {
    let (w, hw_ring) = (LANE_WIDTH, RING_WIDTH / 2.0);
    let mut m = Layout::new(NAME);
    let speed_limit = m.speed_limit("25mph");

    // Ring cut points, counter-clockwise: diverge of arm b, then merge of arm b.
    let (de, dm) = (DIVERGE_ANGLE_DEG.to_radians(), MERGE_ANGLE_DEG.to_radians());
    let arm_angle = |b: usize| b as f64 * std::f64::consts::FRAC_PI_2;
    let mut cut_angles = Vec::with_capacity(8);
    for b in 0..4 {
        cut_angles.push(arm_angle(b) - de);
        cut_angles.push(arm_angle(b) + dm);
    }
    let inner_r = RING_RADIUS - hw_ring;
    let outer_r = RING_RADIUS + hw_ring;
    let inner_nodes: Vec<usize> = cut_angles
        .iter()
        .map(|&a| m.node(CENTER + dir(a) * inner_r))
        .collect();
    let outer_nodes: Vec<usize> = cut_angles
        .iter()
        .map(|&a| m.node(CENTER + dir(a) * outer_r))
        .collect();

    // Ring lanelets: segment i runs from cut i to cut i+1 (even i: past an arm's mouth).
    let mut ring = Vec::with_capacity(8);
    for i in 0..8 {
        let j = (i + 1) % 8;
        let a0 = cut_angles[i];
        let sweep = (cut_angles[j] - a0).rem_euclid(std::f64::consts::TAU);
        let left_pts = arc_points(CENTER, inner_r, a0, sweep, 1.5);
        let right_pts = arc_points(CENTER, outer_r, a0, sweep, 1.5);
        let left = m.way_through(inner_nodes[i], interior(&left_pts), inner_nodes[j], CURB);
        let right_tags = if i % 2 == 0 { VIRTUAL } else { CURB };
        let right = m.way_through(
            outer_nodes[i],
            interior(&right_pts),
            outer_nodes[j],
            right_tags,
        );
        let centre = arc_points(CENTER, RING_RADIUS, a0, sweep, 0.25);
        ring.push(m.lanelet(left, right, centre, vec![speed_limit]));
    }

    let mut incoming = [0usize; 4];
    let mut entry_ll = [0usize; 4];
    let mut exit_ll = [0usize; 4];
    let mut outgoing = [0usize; 4];
    let mut yield_lines = [0usize; 4];
    let mut signs = [0usize; 4];
    for b in 0..4 {
        let u = dir(arm_angle(b));
        let n = u.perp();
        let far = ARM_START + arm_length;
        // Incoming lane: offsets [SPLITTER_HALF, SPLITTER_HALF + w] to the right of travel (+n).
        let (in_l, in_r) = (SPLITTER_HALF, SPLITTER_HALF + w);
        let in_left_pts = line_points(
            CENTER + u * far + n * in_l,
            CENTER + u * ARM_START + n * in_l,
            5.0,
        );
        let in_right_pts = line_points(
            CENTER + u * far + n * in_r,
            CENTER + u * ARM_START + n * in_r,
            5.0,
        );
        let in_left_nodes = m.nodes_at(&in_left_pts);
        let in_right_nodes = m.nodes_at(&in_right_pts);
        let (in_left_end, in_right_end) = (
            *in_left_nodes.last().unwrap_or(&0),
            *in_right_nodes.last().unwrap_or(&0),
        );
        let in_left = m.way(in_left_nodes, CURB);
        let in_right = m.way(in_right_nodes, CURB);
        let mid = (in_l + in_r) / 2.0;
        incoming[b] = m.lanelet(
            in_left,
            in_right,
            line_points(
                CENTER + u * far + n * mid,
                CENTER + u * ARM_START + n * mid,
                0.5,
            ),
            vec![speed_limit],
        );
        // Outgoing lane: mirrored on the other side of the splitter.
        let out_left_pts = line_points(
            CENTER + u * ARM_START - n * in_l,
            CENTER + u * far - n * in_l,
            5.0,
        );
        let out_right_pts = line_points(
            CENTER + u * ARM_START - n * in_r,
            CENTER + u * far - n * in_r,
            5.0,
        );
        let out_left_nodes = m.nodes_at(&out_left_pts);
        let out_right_nodes = m.nodes_at(&out_right_pts);
        let (out_left_start, out_right_start) = (out_left_nodes[0], out_right_nodes[0]);
        let out_left = m.way(out_left_nodes, CURB);
        let out_right = m.way(out_right_nodes, CURB);
        outgoing[b] = m.lanelet(
            out_left,
            out_right,
            line_points(
                CENTER + u * ARM_START - n * mid,
                CENTER + u * far - n * mid,
                0.5,
            ),
            vec![speed_limit],
        );

        // Entry: from the incoming lane's end into the ring at the merge point, widening to the
        // ring's width; bounds are offsets of a Hermite centreline.
        let merge = 2 * b + 1;
        let p0 = CENTER + u * ARM_START + n * mid;
        let p1 = CENTER + dir(cut_angles[merge]) * RING_RADIUS;
        let t1 = dir(cut_angles[merge]).perp();
        let (left_pts, right_pts, centre) = offset_curve(p0, -u, p1, t1, w / 2.0, hw_ring);
        let left = m.way_through(
            in_left_end,
            interior(&left_pts),
            inner_nodes[merge],
            VIRTUAL,
        );
        let right = m.way_through(in_right_end, interior(&right_pts), outer_nodes[merge], CURB);
        entry_ll[b] = m.lanelet(left, right, centre, vec![speed_limit]);

        // Exit: from the diverge point out to the outgoing lane's start.
        let diverge = 2 * b;
        let q0 = CENTER + dir(cut_angles[diverge]) * RING_RADIUS;
        let s0 = dir(cut_angles[diverge]).perp();
        let q1 = CENTER + u * ARM_START - n * mid;
        let (left_pts, right_pts, centre) = offset_curve(q0, s0, q1, u, hw_ring, w / 2.0);
        let left = m.way_through(
            inner_nodes[diverge],
            interior(&left_pts),
            out_left_start,
            VIRTUAL,
        );
        let right = m.way_through(
            outer_nodes[diverge],
            interior(&right_pts),
            out_right_start,
            CURB,
        );
        exit_ll[b] = m.lanelet(left, right, centre, vec![speed_limit]);

        let line_at = CENTER + u * (ARM_START + YIELD_LINE_BEFORE_END);
        let yl = m.node(line_at + n * in_l);
        let yr = m.node(line_at + n * in_r);
        yield_lines[b] = m.way(vec![yl, yr], VIRTUAL);
        let sign_at = CENTER + u * (ARM_START + YIELD_LINE_BEFORE_END + 0.5);
        let s0n = m.node(sign_at + n * (in_r + 0.7));
        let s1n = m.node(sign_at + n * (in_r + 1.3));
        signs[b] = m.way(
            vec![s0n, s1n],
            &[("subtype", "usR1-2"), ("type", "traffic_sign")],
        );
    }

    // Right of way: entering traffic (the incoming lane) yields to the ring lanelet arriving
    // at its merge point (ring segment 2b runs from arm b's diverge to its merge).
    for b in 0..4 {
        let reg = m.regulatory_element(RegElemDef {
            tags: vec![("subtype", "right_of_way"), ("type", "regulatory_element")],
            members: vec![
                (MemberRef::Way(yield_lines[b]), "ref_line"),
                (MemberRef::Way(signs[b]), "refers"),
                (MemberRef::Lanelet(ring[2 * b]), "right_of_way"),
                (MemberRef::Lanelet(incoming[b]), "yield"),
            ],
        });
        m.lanelets[incoming[b]].regulatory.push(reg);
        m.lanelets[ring[2 * b]].regulatory.push(reg);
    }

    for b in 0..4 {
        m.entries.push(EntryDef {
            name: ARM_NAMES[b].to_owned(),
            lanelet: incoming[b],
            hold: HoldKind::Yield,
            hold_before_end: YIELD_LINE_BEFORE_END,
        });
    }
    for b in 0..4 {
        for (k, weight, what) in [
            (1, 0.35, "1st exit"),
            (2, 0.4, "2nd exit"),
            (3, 0.25, "3rd exit"),
        ] {
            let e = (b + k) % 4;
            let mut lanelets = vec![incoming[b], entry_ll[b], ring[2 * b + 1]];
            for step in 1..k {
                let a = (b + step) % 4;
                lanelets.push(ring[2 * a]);
                lanelets.push(ring[2 * a + 1]);
            }
            lanelets.push(exit_ll[e]);
            lanelets.push(outgoing[e]);
            m.routes.push(RouteDef {
                entry: b,
                exit: e,
                lanelets,
                weight,
                label: format!("{}->{} ({what})", ARM_NAMES[b], ARM_NAMES[e]),
            });
        }
    }
    m
}

/// A Hermite centreline from `p0` to `p1` and its two bounds, the half-width blending
/// smoothly from `hw0` to `hw1`; bound points every ~1.5 m, centreline every ~0.25 m.
fn offset_curve(
    p0: DVec2,
    t0: DVec2,
    p1: DVec2,
    t1: DVec2,
    hw0: f64,
    hw1: f64,
) -> (Vec<DVec2>, Vec<DVec2>, Vec<DVec2>) {
    let n = ((p0.distance(p1) * 1.3 / 0.25).ceil() as usize).max(8);
    let samples = hermite(p0, t0, p1, t1, n);
    let every = 6;
    let mut left = Vec::new();
    let mut right = Vec::new();
    let mut centre = Vec::with_capacity(samples.len());
    for (i, &(p, t)) in samples.iter().enumerate() {
        centre.push(p);
        if i % every == 0 || i == n {
            let f = i as f64 / n as f64;
            let blend = f * f * (3.0 - 2.0 * f);
            let hw = hw0 + (hw1 - hw0) * blend;
            left.push(p + t.perp() * hw);
            right.push(p - t.perp() * hw);
        }
    }
    (left, right, centre)
}
