//! The heartbeat as a flat JSON message, so Foxglove's Plot panel can draw each counter.

use foxglove::Schema;
use hatn_types::{Heartbeat, PredictionFrame};
use serde::Serialize;

/// What a heartbeat's plot takes from the newest frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameTimings {
    pub compute_ns: u64,
    pub input_wait_ns: u64,
    pub agents: u32,
}

impl FrameTimings {
    pub fn of(f: &PredictionFrame) -> Self {
        Self {
            compute_ns: f.compute_ns,
            input_wait_ns: f.input_wait_ns,
            agents: f.len,
        }
    }
}

/// One heartbeat, with the timings of the newest frame seen before it.
#[derive(Debug, Clone, Serialize)]
pub struct HeartbeatPlot {
    pub seq: u64,
    pub pid: u32,
    /// As a string: a u64 loses digits as a JSON (JavaScript) number.
    pub instance: String,
    pub ticks: u64,
    pub tracked_agents: u32,
    pub rejected_snapshots: u64,
    pub rejected_agents: u64,
    pub skipped_snapshots: u64,
    pub duplicate_snapshots: u64,
    pub last_source_seq: u64,
    /// The newest frame's `compute_ns` and `input_wait_ns` (0 before the first frame).
    pub compute_ns: u64,
    pub input_wait_ns: u64,
    /// Agents in that frame.
    pub frame_agents: u32,
}

impl HeartbeatPlot {
    pub fn new(hb: &Heartbeat, newest: Option<FrameTimings>) -> Self {
        let instance = hb.instance.to_string();
        let t = newest.unwrap_or_default();
        let (compute_ns, input_wait_ns, frame_agents) = (t.compute_ns, t.input_wait_ns, t.agents);
        Self {
            seq: hb.seq,
            pid: hb.pid,
            instance,
            ticks: hb.ticks,
            tracked_agents: hb.tracked_agents,
            rejected_snapshots: hb.rejected_snapshots,
            rejected_agents: hb.rejected_agents,
            skipped_snapshots: hb.skipped_snapshots,
            duplicate_snapshots: hb.duplicate_snapshots,
            last_source_seq: hb.last_source_seq,
            compute_ns,
            input_wait_ns,
            frame_agents,
        }
    }

    pub fn to_json(&self) -> Vec<u8> {
        // A struct of numbers and one string always serialises.
        serde_json::to_vec(self).unwrap_or_default()
    }
}

/// The JSON schema of [`HeartbeatPlot`] (encoding `jsonschema`, messages `json`).
pub fn heartbeat_schema() -> Schema {
    let int = serde_json::json!({"type": "integer"});
    let mut props = serde_json::Map::new();
    for name in [
        "seq",
        "pid",
        "ticks",
        "tracked_agents",
        "rejected_snapshots",
        "rejected_agents",
        "skipped_snapshots",
        "duplicate_snapshots",
        "last_source_seq",
        "compute_ns",
        "input_wait_ns",
        "frame_agents",
    ] {
        props.insert(name.to_owned(), int.clone());
    }
    props.insert("instance".to_owned(), serde_json::json!({"type": "string"}));
    let schema = serde_json::json!({
        "title": "hatn.HeartbeatPlot",
        "type": "object",
        "properties": props,
    });
    Schema::new(
        "hatn.HeartbeatPlot",
        "jsonschema",
        serde_json::to_vec(&schema).unwrap_or_default(),
    )
}
