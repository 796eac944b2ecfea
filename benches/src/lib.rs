//! Shared inputs of the benches: `n` cars on parallel lanes, and the vehicles of a simulated
//! intersection on its map. The snapshot and frame fixtures are the e2e tests' own.

use std::sync::Arc;

use hatn::cli::bench::traffic::Traffic;
use hatn_core::engine::{ConstantVelocity, Engine, EngineConfig};
use hatn_core::map::Map;
use hatn_types::{AgentState, MAX_AGENTS, PerceptionSnapshot};

pub use hatn_e2e::{TICK_NS, frame};

/// `n` cars on parallel lanes at step `seq`, moving at 8-12 m/s (heap, never on the stack).
pub fn parallel_lanes(seq: u64, n: usize) -> Box<PerceptionSnapshot> {
    let t = seq as f32 * 0.1;
    let cars: Vec<AgentState> = (0..n.min(MAX_AGENTS))
        .map(|i| {
            let v = 8.0 + (i % 5) as f32;
            AgentState {
                y: 3.5 * i as f32,
                ..hatn_e2e::car(1000 + i as u32, v * t, v)
            }
        })
        .collect();
    hatn_e2e::snapshot(seq, &cars)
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

/// The simulated intersection's map (60 s of traffic) and the states of its vehicles along
/// their tracks (those seen for at least 6 s): `hatn bench`'s own scene.
pub fn simulated_vehicles() -> (Arc<Map>, Vec<Vec<AgentState>>) {
    match Traffic::simulated() {
        Ok(t) => (t.map, t.tracks),
        Err(e) => panic!("{e:#}"),
    }
}

/// `n` vehicles at step `k`, as `hatn bench` replays them.
pub use hatn::cli::bench::traffic::fill_from_tracks;
