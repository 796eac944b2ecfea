//! Shared inputs of the benches: `n` cars on parallel lanes, and the vehicles of a simulated
//! intersection on its map. The snapshot and frame fixtures are the e2e tests' own.

use std::sync::Arc;

use hatn::sim::{SimConfig, simulate};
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
/// their tracks (those seen for at least 6 s).
pub fn simulated_vehicles() -> (Arc<Map>, Vec<Vec<AgentState>>) {
    let sim = match simulate(&SimConfig {
        duration_s: 60.0,
        ..SimConfig::default()
    }) {
        Ok(s) => s,
        Err(e) => panic!("simulating: {e}"),
    };
    let map = match Map::from_osm_str(&sim.scene_name, &sim.osm) {
        Ok(m) => Arc::new(m),
        Err(e) => panic!("loading the simulated map: {e}"),
    };
    let tracks: Vec<Vec<AgentState>> = sim
        .recording
        .tracks
        .iter()
        .filter(|t| t.points.len() >= 60)
        .map(|t| t.points.iter().map(|p| t.agent_state(p)).collect())
        .collect();
    assert!(!tracks.is_empty(), "the simulation kept no vehicle 6 s");
    (map, tracks)
}

/// `n` vehicles at step `k` (at most [`MAX_AGENTS`]): vehicle `i` replays track `i % tracks`,
/// shifted in time so they spread over the map (wrapping around at the end of its track).
/// Returns how many it wrote.
pub fn fill_from_tracks(
    s: &mut PerceptionSnapshot,
    k: u64,
    n: usize,
    tracks: &[Vec<AgentState>],
) -> usize {
    s.clear(k, k * TICK_NS);
    for i in 0..n.min(MAX_AGENTS) {
        let t = &tracks[i % tracks.len()];
        let a = t[(k as usize + 13 * i) % t.len()];
        s.push(AgentState {
            track_id: 7000 + i as u32,
            ..a
        });
    }
    s.len as usize
}
