//! INTERACTION-layout track CSV and the drivers sidecar.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::driver::DriverParams;
use hatn_core::data::Recording;

pub const HEADER: &str = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width";

/// The recording as INTERACTION writes it: one row per track and frame, tracks in id order,
/// values already rounded (Rust prints the shortest form, as the dataset's files do: `4.3`, `0`).
pub fn tracks_csv(rec: &Recording) -> String {
    let rows: usize = rec.tracks.iter().map(|t| t.points.len()).sum();
    let mut out = String::with_capacity(64 * (rows + 1));
    out.push_str(HEADER);
    out.push('\n');
    for t in &rec.tracks {
        for p in &t.points {
            let _ = writeln!(
                out,
                "{},{},{},car,{},{},{},{},{},{},{}",
                t.id,
                p.frame,
                p.timestamp_ms,
                p.pos.x,
                p.pos.y,
                p.vel.x,
                p.vel.y,
                p.yaw,
                t.length,
                t.width
            );
        }
    }
    out
}

/// A driver's behaviour change during its trip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BehaviourChange {
    /// Simulation time of the change (s) and the first frame recorded after it.
    pub time_s: f64,
    pub frame_id: i64,
    pub driver: DriverParams,
}

/// What the simulator knows about one track: its route and its driver (the ground truth the
/// recording alone does not show). Written as `vehicle_tracks_000.drivers.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriverRecord {
    pub track_id: u32,
    /// Movement label, e.g. `S->W (left)`.
    pub route: String,
    /// Index of the route in the simulator's network (entry-major order).
    pub route_index: usize,
    pub entry: String,
    pub exit: String,
    pub length: f64,
    pub width: f64,
    pub spawn_time_s: f64,
    pub driver: DriverParams,
    /// Whether this driver rolls through stop lines.
    pub rolls_stop: bool,
    /// Present for drivers who change behaviour mid-route; `None` for the others.
    pub change: Option<BehaviourChange>,
}

pub fn drivers_json(drivers: &[DriverRecord]) -> String {
    // Serialising plain structs of numbers and strings cannot fail.
    let mut s = serde_json::to_string_pretty(drivers).unwrap_or_else(|_| "[]".to_owned());
    s.push('\n');
    s
}
