//! What hatnd sees and says, as Foxglove messages in Foxglove's own schemas: the map as a scene
//! that stays, each prediction frame as a scene update, the heartbeat as a plottable message.
//! `hatn view` sends them over Foxglove's WebSocket protocol, `hatn record` writes the same
//! messages into its MCAP files, so a recording shows what the live view showed.

use foxglove::messages::{Color, Point3, Pose, Quaternion, Timestamp, Vector3};
use plotters::prelude::RGBColor;

mod frame;
mod heartbeat;
mod map;

pub use frame::{FrameScene, Judged};
pub use heartbeat::{FrameTimings, HeartbeatPlot, heartbeat_schema};
pub use map::map_update;

/// The map (`foxglove.SceneUpdate`, sent once; its entities never expire).
pub const MAP_TOPIC: &str = "/hatn/map";
/// One `foxglove.SceneUpdate` per prediction frame: agents, modes, sigma, status.
pub const SCENE_TOPIC: &str = "/hatn/scene";
/// The heartbeat and the newest frame's timings, JSON, for Foxglove's Plot panel.
pub const HEARTBEAT_TOPIC: &str = "/hatn/heartbeat";
/// The coordinate frame of everything: the map's local metric frame.
pub const FRAME_ID: &str = "map";

/// A Foxglove timestamp of `ns` nanoseconds since the Unix epoch.
pub fn timestamp(ns: u64) -> Timestamp {
    Timestamp::new(
        u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
        (ns % 1_000_000_000) as u32,
    )
}

/// Nanoseconds since the Unix epoch now.
pub fn unix_now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

fn rgba(c: RGBColor, a: f64) -> Color {
    Color {
        r: c.0 as f64 / 255.0,
        g: c.1 as f64 / 255.0,
        b: c.2 as f64 / 255.0,
        a,
    }
}

fn point(x: f64, y: f64, z: f64) -> Point3 {
    Point3 { x, y, z }
}

/// A pose at `(x, y, z)` turned by `yaw` about the vertical.
fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: (yaw / 2.0).sin(),
            w: (yaw / 2.0).cos(),
        }),
    }
}

/// A line of `kind` through `pts` at height `z`, `thickness` metres wide, colour `c` at
/// opacity `a`.
fn line_at(
    z: f64,
    kind: foxglove::messages::line_primitive::Type,
    pts: &[glam::DVec2],
    thickness: f64,
    c: RGBColor,
    a: f64,
) -> foxglove::messages::LinePrimitive {
    foxglove::messages::LinePrimitive {
        r#type: kind as i32,
        pose: Some(identity()),
        thickness,
        scale_invariant: false,
        points: pts.iter().map(|p| point(p.x, p.y, z)).collect(),
        color: Some(rgba(c, a)),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn identity() -> Pose {
    pose(0.0, 0.0, 0.0, 0.0)
}

fn kv(key: &str, value: impl ToString) -> foxglove::messages::KeyValuePair {
    foxglove::messages::KeyValuePair {
        key: key.to_owned(),
        value: value.to_string(),
    }
}
