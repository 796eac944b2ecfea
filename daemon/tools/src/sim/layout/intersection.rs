//! `SIM_Intersection`: an unsignalized four-arm intersection under all-way-stop rules.
//!
//! Arms point east, north, west and south. Each arm has one incoming and one outgoing lane
//! (right-hand traffic) sharing the centre line way, as Lanelet2 maps do; inside the junction
//! box a connector lanelet joins every incoming lane to the three other arms' outgoing lanes
//! (right turn, straight on, left turn), sharing the boundary nodes at both joints. The stop
//! lines are `ref_line`s of one `all_way_stop` regulatory element whose `yield` lanelets are
//! the incoming lanes, mirroring `DR_USA_Intersection_MA.osm`.

use glam::DVec2;

use super::{
    CENTER, EntryDef, HoldKind, Layout, MemberRef, RegElemDef, RouteDef, VIRTUAL, arc_points, dir,
    interior, line_points,
};

pub const NAME: &str = "SIM_Intersection";
pub const LANE_WIDTH: f64 = 3.5;
/// Lanes end (and connectors begin) this far from the centre.
pub const JUNCTION_HALF: f64 = 10.0;
/// The stop line lies this far before the end of each incoming lane.
pub const STOP_LINE_BEFORE_END: f64 = 1.0;

const ARM_NAMES: [&str; 4] = ["E", "N", "W", "S"];
const CENTRE_LINE: &[(&str, &str)] = &[("subtype", "solid"), ("type", "line_thin")];
const CURB: &[(&str, &str)] = &[("subtype", "low"), ("type", "curbstone")];

struct Arm {
    u: DVec2,
    n: DVec2,
    /// Centre-line node at the junction edge: incoming lane's left end, outgoing lane's left start.
    edge_left: usize,
    in_right_end: usize,
    out_right_start: usize,
    incoming: usize,
    outgoing: usize,
}

/// Builds the scene; `arm_length` is the length of each arm's lanes (metres).
pub fn build(arm_length: f64) -> Layout {
    let (w, r) = (LANE_WIDTH, JUNCTION_HALF);
    let mut m = Layout::new(NAME);
    let speed_limit = m.speed_limit("25mph");
    let all_way_stop = m.regulatory_element(RegElemDef {
        tags: vec![("subtype", "all_way_stop"), ("type", "regulatory_element")],
        members: Vec::new(),
    });

    let mut arms = Vec::with_capacity(4);
    for k in 0..4 {
        let u = dir(k as f64 * std::f64::consts::FRAC_PI_2);
        let n = u.perp();
        let outer = CENTER + u * (r + arm_length);
        let inner = CENTER + u * r;
        // Centre line, drawn in the incoming direction (outer -> junction edge).
        let axis_pts = line_points(outer, inner, 5.0);
        let axis_nodes = m.nodes_at(&axis_pts);
        let edge_left = *axis_nodes.last().unwrap_or(&0);
        let axis = m.way(axis_nodes, CENTRE_LINE);
        let in_right_pts = line_points(outer + n * w, inner + n * w, 5.0);
        let in_right_nodes = m.nodes_at(&in_right_pts);
        let in_right_end = *in_right_nodes.last().unwrap_or(&0);
        let in_right = m.way(in_right_nodes, CURB);
        let out_right_pts = line_points(inner - n * w, outer - n * w, 5.0);
        let out_right_nodes = m.nodes_at(&out_right_pts);
        let out_right_start = out_right_nodes[0];
        let out_right = m.way(out_right_nodes, CURB);

        let incoming = m.lanelet(
            axis,
            in_right,
            line_points(outer + n * (w / 2.0), inner + n * (w / 2.0), 0.5),
            vec![speed_limit, all_way_stop],
        );
        // The outgoing lane's left bound is the same centre-line way, run against its direction.
        let outgoing = m.lanelet(
            axis,
            out_right,
            line_points(inner - n * (w / 2.0), outer - n * (w / 2.0), 0.5),
            vec![speed_limit],
        );
        arms.push(Arm {
            u,
            n,
            edge_left,
            in_right_end,
            out_right_start,
            incoming,
            outgoing,
        });
    }

    // Connectors inside the junction box: right (k+1), straight (k+2), left (k+3).
    let mut connectors = [[usize::MAX; 4]; 4];
    for k in 0..4 {
        for turn in 1..4 {
            let j = (k + turn) % 4;
            let (a, b) = (&arms[k], &arms[j]);
            let start_c = CENTER + a.u * r + a.n * (w / 2.0);
            let (left_pts, right_pts, centre) = if turn == 2 {
                let end_c = CENTER + b.u * r - b.n * (w / 2.0);
                (
                    line_points(CENTER + a.u * r, CENTER + b.u * r, 2.0),
                    line_points(CENTER + a.u * r + a.n * w, CENTER + b.u * r - b.n * w, 2.0),
                    line_points(start_c, end_c, 0.5),
                )
            } else {
                // Quarter circle around the junction corner between the two arms.
                let o = CENTER + (a.u + b.u) * r;
                let a0 = (start_c - o).y.atan2((start_c - o).x);
                let end_dir = CENTER + b.u * r - o;
                let a1 = end_dir.y.atan2(end_dir.x);
                let sweep = hatn_core::frenet::wrap_angle(a1 - a0);
                let r_left = (CENTER + a.u * r - o).length();
                let r_right = (CENTER + a.u * r + a.n * w - o).length();
                (
                    arc_points(o, r_left, a0, sweep, 1.5),
                    arc_points(o, r_right, a0, sweep, 1.5),
                    arc_points(o, (r_left + r_right) / 2.0, a0, sweep, 0.25),
                )
            };
            let left = m.way_through(a.edge_left, interior(&left_pts), b.edge_left, VIRTUAL);
            let right = m.way_through(
                a.in_right_end,
                interior(&right_pts),
                b.out_right_start,
                VIRTUAL,
            );
            connectors[k][j] = m.lanelet(left, right, centre, vec![speed_limit]);
        }
    }

    // Stop lines and stop signs, one per incoming lane, in the all-way-stop element.
    let mut stop_lines = Vec::new();
    let mut signs = Vec::new();
    for a in &arms {
        let base = CENTER + a.u * (r + STOP_LINE_BEFORE_END);
        let l = m.node(base);
        let rn = m.node(base + a.n * w);
        stop_lines.push(m.way(vec![l, rn], &[("type", "stop_line")]));
        let sign_base = CENTER + a.u * (r + STOP_LINE_BEFORE_END + 0.5);
        let s0 = m.node(sign_base + a.n * (w + 0.7));
        let s1 = m.node(sign_base + a.n * (w + 1.3));
        signs.push(m.way(
            vec![s0, s1],
            &[("subtype", "usR1-1"), ("type", "traffic_sign")],
        ));
    }
    let members = &mut m.regulatory[all_way_stop].members;
    members.extend(stop_lines.iter().map(|&s| (MemberRef::Way(s), "ref_line")));
    members.extend(signs.iter().map(|&s| (MemberRef::Way(s), "refers")));
    members.extend(
        arms.iter()
            .map(|a| (MemberRef::Lanelet(a.incoming), "yield")),
    );

    for (k, a) in arms.iter().enumerate() {
        m.entries.push(EntryDef {
            name: ARM_NAMES[k].to_owned(),
            lanelet: a.incoming,
            hold: HoldKind::AllWayStop,
            hold_before_end: STOP_LINE_BEFORE_END,
        });
    }
    for k in 0..4 {
        for (turn, weight, what) in [(1, 0.25, "right"), (2, 0.5, "straight"), (3, 0.25, "left")] {
            let j = (k + turn) % 4;
            m.routes.push(RouteDef {
                entry: k,
                exit: j,
                lanelets: vec![arms[k].incoming, connectors[k][j], arms[j].outgoing],
                weight,
                label: format!("{}->{} ({what})", ARM_NAMES[k], ARM_NAMES[j]),
            });
        }
    }
    m
}
