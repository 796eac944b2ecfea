//! One prediction frame as a scene update: each agent's box, id and status; each predicted
//! mode as a line whose width and opacity grow with its probability, with its 1-sigma tube;
//! the SGN's insertion probabilities per DIA; the frame's freshness as text.

use std::fmt::Write as _;
use std::time::Duration;

use foxglove::messages::{
    CubePrimitive, SceneEntity, SceneEntityDeletion, SceneUpdate, TextPrimitive, Vector3,
    line_primitive, scene_entity_deletion,
};
use glam::DVec2;
use hatn_client::{Freshness, StaleReason};
use hatn_core::map::Map;
use hatn_types::{
    AgentPrediction, AgentState, NO_ROUTE, PerceptionSnapshot, PredictionFrame, status,
};
use plotters::prelude::RGBColor;

use super::{FRAME_ID, kv, line_at, pose, rgba, timestamp};
use crate::render::style::track_color;

/// How a reader judged a frame when it took it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judged {
    pub freshness: Freshness,
    /// Publish to reading, plus compute and input wait (see `hatn_client::judge`).
    pub age: Option<Duration>,
}

/// Height of the boxes drawn for agents (perception sends no height).
const BOX_HEIGHT_M: f64 = 1.5;
/// Predictions float a little above the road so the map never hides them.
const LINE_Z: f64 = 0.05;

/// Turns frames into scene updates; knows where to put the frame's status text.
#[derive(Debug, Clone, Copy)]
pub struct FrameScene {
    text_at: DVec2,
}

/// The status bits' names, `|`-separated (`-` for none).
pub fn status_names(bits: u32) -> String {
    const NAMES: [(u32, &str); 10] = [
        (status::MODEL, "MODEL"),
        (status::KINEMATIC_FALLBACK, "KINEMATIC_FALLBACK"),
        (status::OFF_MAP, "OFF_MAP"),
        (status::NOT_VEHICLE, "NOT_VEHICLE"),
        (status::SHORT_HISTORY, "SHORT_HISTORY"),
        (status::ADAPTED, "ADAPTED"),
        (status::REJECTED_INVALID, "REJECTED_INVALID"),
        (status::REJECTED_DUPLICATE, "REJECTED_DUPLICATE"),
        (status::ROUTE_INFERRED, "ROUTE_INFERRED"),
        (status::TRACK_RESTARTED, "TRACK_RESTARTED"),
    ];
    let names: Vec<&str> = NAMES
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| *n)
        .collect();
    if names.is_empty() {
        "-".to_owned()
    } else {
        names.join("|")
    }
}

/// The freshness judgement in words.
pub fn freshness_text(j: &Judged) -> String {
    match j.freshness {
        Freshness::Fresh => match j.age {
            Some(a) => format!("fresh (age {:.1} ms)", a.as_secs_f64() * 1e3),
            None => "fresh".to_owned(),
        },
        Freshness::Stale(StaleReason::DaemonSilent { silent_for })
            if silent_for == Duration::MAX =>
        {
            "STALE: no heartbeat from hatnd yet".to_owned()
        }
        Freshness::Stale(StaleReason::DaemonSilent { silent_for }) => format!(
            "STALE: hatnd silent for {:.0} ms",
            silent_for.as_secs_f64() * 1e3
        ),
        Freshness::Stale(StaleReason::OtherInstance { .. }) => {
            "STALE: written by another hatnd instance".to_owned()
        }
        Freshness::Stale(StaleReason::TooOld { age }) => {
            format!("STALE: too old ({:.0} ms)", age.as_secs_f64() * 1e3)
        }
        Freshness::Stale(StaleReason::Lagging { ticks }) => {
            format!("STALE: {ticks} ticks behind hatnd")
        }
        Freshness::Stale(StaleReason::OtherMap {
            frame_map,
            expected,
        }) => format!(
            "STALE: predicted on map {} instead of {}",
            hatn_types::map_id_hex(frame_map),
            hatn_types::map_id_hex(expected)
        ),
    }
}

fn entity(id: String, stamp_ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: FRAME_ID.to_owned(),
        id,
        // Replaced by the next frame's update (which deletes everything older first).
        lifetime: None,
        frame_locked: true,
        ..Default::default()
    }
}

fn text(at: DVec2, z: f64, s: String, color: RGBColor, size: f64) -> TextPrimitive {
    TextPrimitive {
        pose: Some(pose(at.x, at.y, z, 0.0)),
        billboard: true,
        font_size: size,
        scale_invariant: true,
        color: Some(rgba(color, 1.0)),
        text: s,
    }
}

/// The outline of the band `sigma[k]` to either side of `pts[k]`: left edge out, right back.
fn sigma_tube(pts: &[DVec2], sigma: &[f32]) -> Vec<DVec2> {
    let n = pts.len().min(sigma.len());
    if n < 2 {
        return Vec::new();
    }
    let normal = |k: usize| {
        let (a, b) = if k + 1 < n {
            (pts[k], pts[k + 1])
        } else {
            (pts[k - 1], pts[k])
        };
        (b - a).try_normalize().map_or(DVec2::ZERO, |d| d.perp())
    };
    let edge = |k: usize, side: f64| pts[k] + normal(k) * side * sigma[k].max(0.0) as f64;
    let mut out: Vec<DVec2> = (0..n).map(|k| edge(k, 1.0)).collect();
    out.extend((0..n).rev().map(|k| edge(k, -1.0)));
    out
}

fn insertion_text(a: &AgentPrediction) -> String {
    let mut s = String::new();
    for (i, p) in a.insertion().iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        let _ = write!(s, "A{i} {p:.2}");
    }
    s
}

impl FrameScene {
    /// Status text at the map's top-left corner (the origin without a map).
    pub fn new(map: Option<&Map>) -> Self {
        let text_at = map.map_or(DVec2::ZERO, |m| DVec2::new(m.min.x, m.max.y + 5.0));
        Self { text_at }
    }

    /// The scene of `frame`, stamped `stamp_ns` (Unix nanoseconds). `source` is the snapshot
    /// the frame answers, when the reader has it: it gives the boxes (a frame carries only
    /// predictions); without it an agent is marked where its prediction starts.
    pub fn update(
        &self,
        frame: &PredictionFrame,
        source: Option<&PerceptionSnapshot>,
        judged: Judged,
        stamp_ns: u64,
    ) -> SceneUpdate {
        let mut entities = Vec::with_capacity(1 + frame.agents().len() * 4);
        let predicted = frame.agents().iter().filter(|a| a.is_predicted()).count();
        let fresh = judged.freshness == Freshness::Fresh;

        let mut head = entity("frame".to_owned(), stamp_ns);
        let summary = format!(
            "hatnd frame {} (snapshot {}): {} agents, {} predicted, {} rejected\n{}\ncompute {:.2} ms, input wait {:.2} ms",
            frame.seq,
            frame.source_seq,
            frame.agents().len(),
            predicted,
            frame.rejected_agents,
            freshness_text(&judged),
            frame.compute_ns as f64 / 1e6,
            frame.input_wait_ns as f64 / 1e6,
        );
        let head_color = if fresh {
            RGBColor(20, 20, 20)
        } else {
            RGBColor(200, 0, 0)
        };
        head.texts
            .push(text(self.text_at, 1.0, summary, head_color, 14.0));
        head.metadata = vec![
            kv("seq", frame.seq),
            kv("source_seq", frame.source_seq),
            kv("instance", frame.instance),
            kv("fresh", fresh),
            kv("freshness", freshness_text(&judged)),
            kv(
                "age_ms",
                judged
                    .age
                    .map_or(String::new(), |a| format!("{:.3}", a.as_secs_f64() * 1e3)),
            ),
            kv("compute_ns", frame.compute_ns),
            kv("input_wait_ns", frame.input_wait_ns),
            kv("agents", frame.agents().len()),
            kv("predicted", predicted),
            kv("rejected_agents", frame.rejected_agents),
            kv("flags", frame.flags),
        ];
        entities.push(head);

        for a in frame.agents() {
            let state: Option<&AgentState> =
                source.and_then(|s| s.agents().iter().find(|x| x.track_id == a.track_id));
            let origin = match (state, a.modes().first()) {
                (Some(s), _) => DVec2::new(s.x as f64, s.y as f64),
                (None, Some(m)) => DVec2::new(m.points[0][0] as f64, m.points[0][1] as f64),
                (None, None) => continue,
            };
            let color = track_color(a.track_id);
            let rejected = a.status & status::REJECTED_ANY != 0;
            let mut e = entity(format!("agent/{}", a.track_id), stamp_ns);
            if let Some(s) = state {
                e.cubes.push(CubePrimitive {
                    pose: Some(pose(
                        s.x as f64,
                        s.y as f64,
                        BOX_HEIGHT_M / 2.0,
                        s.yaw as f64,
                    )),
                    size: Some(Vector3 {
                        x: (s.length as f64).max(0.3),
                        y: (s.width as f64).max(0.3),
                        z: BOX_HEIGHT_M,
                    }),
                    color: Some(rgba(color, if rejected { 0.3 } else { 0.8 })),
                });
            }
            let mut label = format!("{} {}", a.track_id, status_names(a.status));
            if a.num_insertion > 0 {
                label.push('\n');
                label.push_str(&insertion_text(a));
            }
            let label_color = if rejected {
                RGBColor(200, 0, 0)
            } else {
                RGBColor(30, 30, 30)
            };
            e.texts
                .push(text(origin, BOX_HEIGHT_M + 1.0, label, label_color, 11.0));
            e.metadata = vec![
                kv("track_id", a.track_id),
                kv("status", status_names(a.status)),
                kv("status_bits", format!("{:#x}", a.status)),
                kv("modes", a.modes().len()),
                kv("goal_distance_m", a.goal_distance_m),
                kv("insertion", insertion_text(a)),
                kv("source_stamp_ns", a.source_stamp_ns),
            ];
            entities.push(e);
            if !a.is_predicted() {
                continue;
            }
            for (k, m) in a.modes().iter().enumerate() {
                let p = (m.probability as f64).clamp(0.0, 1.0);
                let pts: Vec<DVec2> = m
                    .points
                    .iter()
                    .map(|q| DVec2::new(q[0] as f64, q[1] as f64))
                    .collect();
                let mut line = vec![origin];
                line.extend_from_slice(&pts);
                let mut me = entity(format!("agent/{}/mode/{k}", a.track_id), stamp_ns);
                me.lines.push(line_at(
                    LINE_Z,
                    line_primitive::Type::LineStrip,
                    &line,
                    0.08 + 0.35 * p,
                    color,
                    0.25 + 0.75 * p,
                ));
                let tube = sigma_tube(&pts, &m.sigma);
                if !tube.is_empty() {
                    me.lines.push(line_at(
                        LINE_Z,
                        line_primitive::Type::LineLoop,
                        &tube,
                        0.04,
                        color,
                        0.15 + 0.45 * p,
                    ));
                }
                me.metadata = vec![
                    kv("track_id", a.track_id),
                    kv("mode", k),
                    kv("probability", format!("{:.4}", m.probability)),
                    kv(
                        "route_id",
                        if m.route_id == NO_ROUTE {
                            "none".to_owned()
                        } else {
                            m.route_id.to_string()
                        },
                    ),
                    kv("sigma_3s_m", format!("{:.3}", m.sigma[m.sigma.len() - 1])),
                ];
                entities.push(me);
            }
        }

        SceneUpdate {
            // Everything of the previous frame goes: agents that left must not linger.
            deletions: vec![SceneEntityDeletion {
                timestamp: Some(timestamp(stamp_ns)),
                r#type: scene_entity_deletion::Type::All as i32,
                id: String::new(),
            }],
            entities,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hatn_types::{LAYOUT_VERSION, MAX_AGENTS, Mode};

    fn frame_of(agents: &[AgentPrediction]) -> Box<PredictionFrame> {
        use crate::recording::wire::Wire;
        let mut f = PredictionFrame::zeroed();
        f.layout_version = LAYOUT_VERSION;
        f.seq = 5;
        f.source_seq = 9;
        f.len = agents.len() as u32;
        assert!(agents.len() <= MAX_AGENTS);
        f.agents[..agents.len()].copy_from_slice(agents);
        f
    }

    #[test]
    fn a_frame_becomes_entities_with_metadata() {
        let mut a = AgentPrediction {
            track_id: 7,
            status: status::MODEL | status::ROUTE_INFERRED,
            num_modes: 2,
            num_insertion: 2,
            ..Default::default()
        };
        a.insertion[..2].copy_from_slice(&[0.75, 0.25]);
        for k in 0..2 {
            let mut m = Mode {
                probability: if k == 0 { 0.8 } else { 0.2 },
                route_id: k,
                ..Default::default()
            };
            for (i, p) in m.points.iter_mut().enumerate() {
                *p = [i as f32, k as f32];
            }
            m.sigma = [0.5; 30];
            a.modes[k as usize] = m;
        }
        let f = frame_of(&[a]);
        let judged = Judged {
            freshness: Freshness::Fresh,
            age: Some(Duration::from_millis(3)),
        };
        let u = FrameScene::new(None).update(&f, None, judged, 1_000_000_000);
        let ids: Vec<&str> = u.entities.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(
            ids,
            ["frame", "agent/7", "agent/7/mode/0", "agent/7/mode/1"]
        );
        assert_eq!(u.deletions.len(), 1);
        let label = &u.entities[1].texts[0].text;
        assert!(label.contains("MODEL|ROUTE_INFERRED"), "{label}");
        assert!(label.contains("A0 0.75 A1 0.25"), "{label}");
        let mode0 = &u.entities[2];
        assert_eq!(mode0.lines[0].points.len(), 31);
        assert_eq!(mode0.lines[1].points.len(), 60);
        assert!(mode0.lines[0].thickness > u.entities[3].lines[0].thickness);
        assert!(
            mode0
                .metadata
                .iter()
                .any(|m| m.key == "probability" && m.value == "0.8000")
        );
        // It encodes as Foxglove's protobuf schema and decodes back.
        use foxglove::{Decode, Encode};
        let mut buf = Vec::new();
        u.encode(&mut buf).unwrap();
        assert_eq!(SceneUpdate::decode(&buf[..]).unwrap(), u);
    }

    #[test]
    fn stale_frames_say_why() {
        let j = Judged {
            freshness: Freshness::Stale(StaleReason::TooOld {
                age: Duration::from_millis(350),
            }),
            age: Some(Duration::from_millis(350)),
        };
        assert_eq!(freshness_text(&j), "STALE: too old (350 ms)");
        assert_eq!(status_names(0), "-");
    }
}
