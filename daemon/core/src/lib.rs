//! hatn-core: the HATN predictor's core, with no IPC, no plotting and no training.
//!
//! Modules follow the data flow, in the order data passes through them:
//! `map` (Lanelet2 -> lanelets, reference paths, conflict points) -> `frenet` (Cartesian <->
//! Frenet along a path) -> `data` (INTERACTION recordings, sample windows) -> `scene` (routes,
//! Dynamic Insertion Areas, semantic graphs) -> `baselines` and `eval` (the paper's
//! comparison methods and protocol) -> `engine` (one tick: snapshot -> histories -> routes ->
//! predictions -> frame); `ring` is the fixed ring both `scene` and `engine` keep pasts in.
//! The `hatnd` crate serves the engine over iceoryx2; the `hatn` tools crate adds simulation,
//! rendering and the command line. See docs/ARCHITECTURE.md.

pub mod baselines;
pub mod data;
pub mod engine;
pub mod eval;
pub mod frenet;
pub mod learned;
pub mod map;
pub mod ring;
pub mod scene;

/// T_F predicted positions, one per future step (t + 0.1 s, ..., t + 3 s), map frame, metres:
/// what every predictor, served or baseline, returns.
pub type Trajectory = [glam::DVec2; hatn_types::T_F];
