//! hatn-geometry: the bottom layer of HATN's predictor, where positions live: the Lanelet2 map
//! (lanelets, reference paths, conflict points, its projection and identity), Frenet frames
//! along a path, the dense numerics (f32 kernels, Cholesky) and the fixed ring pasts are kept
//! in. Nothing here knows of recordings, scenes or models. See docs/ARCHITECTURE.md.

pub mod frenet;
pub mod map;
pub mod numeric;
pub mod ring;

/// T_F predicted positions, one per future step (t + 0.1 s, ..., t + 3 s), map frame, metres:
/// what every predictor, served or baseline, returns.
pub type Trajectory = [glam::DVec2; hatn_types::T_F];
