//! hatn-core: the HATN predictor's core, with no IPC, no plotting and no training.
//!
//! Modules follow the data flow, in the order data passes through them:
//! `map` (Lanelet2 -> lanelets, reference paths, conflict points) -> `frenet` (Cartesian <->
//! Frenet along a path) -> `data` (INTERACTION recordings, sample windows) -> `scene` (routes,
//! Dynamic Insertion Areas, semantic graphs) -> `kinematics` (constant velocity, constant speed
//! along a path) -> `baselines` and `learned` (the paper's comparison methods; the served
//! networks) -> `eval` (the protocol) and `engine` (one tick: snapshot -> histories -> routes ->
//! predictions -> frame); `numeric` (dense kernels, Cholesky) and `ring` (the fixed ring pasts
//! are kept in) sit below them all, and no module imports one after it but `map`, which
//! takes `frenet`'s polylines. The `hatnd` crate serves the engine over iceoryx2; the `hatn`
//! tools crate adds simulation, rendering and the command line. See docs/ARCHITECTURE.md.

pub mod baselines;
pub mod data;
pub mod engine;
pub mod eval;
pub mod frenet;
pub mod kinematics;
pub mod learned;
pub mod map;
pub mod numeric;
pub mod ring;
pub mod scene;

/// T_F predicted positions, one per future step (t + 0.1 s, ..., t + 3 s), map frame, metres:
/// what every predictor, served or baseline, returns.
pub type Trajectory = [glam::DVec2; hatn_types::T_F];
