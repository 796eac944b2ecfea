//! Shared inputs of the benches: synthetic scenes of `n` vehicles.

use hatn_core::engine::{ConstantVelocity, Engine, EngineConfig};
use hatn_types::{AgentState, LAYOUT_VERSION, MAX_AGENTS, PerceptionSnapshot, PredictionFrame};

pub const TICK_NS: u64 = 100_000_000;

/// `n` cars on parallel lanes at step `seq`, moving at 8-12 m/s (heap, never on the stack).
pub fn scene(seq: u64, n: usize) -> Box<PerceptionSnapshot> {
    let mut s = Box::new(PerceptionSnapshot {
        layout_version: LAYOUT_VERSION,
        len: 0,
        seq,
        stamp_ns: seq * TICK_NS,
        agents: [AgentState::default(); MAX_AGENTS],
    });
    let t = seq as f32 * 0.1;
    for i in 0..n.min(MAX_AGENTS) {
        let v = 8.0 + (i % 5) as f32;
        s.push(AgentState {
            track_id: 1000 + i as u32,
            kind: 1,
            x: v * t,
            y: 3.5 * i as f32,
            vx: v,
            vy: 0.0,
            yaw: 0.0,
            length: 4.5,
            width: 1.8,
            ..Default::default()
        });
    }
    s
}

/// A zeroed frame on the heap.
pub fn frame() -> Box<PredictionFrame> {
    // SAFETY: all-zero bytes are a valid PredictionFrame (integers and floats only).
    unsafe { Box::<PredictionFrame>::new_zeroed().assume_init() }
}

/// The engine as hatnd runs it without a map (constant velocity), with `threads` compute
/// threads.
pub fn engine(threads: usize) -> Engine {
    let cfg = EngineConfig {
        threads,
        ..EngineConfig::default()
    };
    match Engine::new(cfg, ConstantVelocity::default(), None) {
        Ok(e) => e,
        Err(e) => panic!("starting the engine: {e}"),
    }
}
