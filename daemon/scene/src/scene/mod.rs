//! Scene understanding for one ego vehicle at one time: its reference path (oracle or inferred
//! from the past), its interacting vehicles, and its semantic graph of Dynamic Insertion Areas
//! (DIA) with features and labels, batched into padded tensors.
//!
//! Our reading of the paper (its Appendix A), as implemented here:
//! - [`routes`]: which reference path each vehicle follows. `oracle` is the offline assignment of
//!   the whole track (the paper's setting); `inferred` uses only the past (lanelet containment,
//!   heading, reachability from the past lanelets, and a short kinematic look-ahead).
//! - [`interaction`]: an *active conflict* is a crossing or merge of the ego's path with another
//!   path that the ego has not yet passed (or passed by at most [`SceneConfig::ego_passed_m`]),
//!   near enough to the ego ([`SceneConfig::near_m`] or [`SceneConfig::near_s`]), with at least
//!   one vehicle on the other path near it. Conflicts of several paths that cross the ego's path
//!   in the same lane at the same place (one entry lane, different exits) are one conflict.
//!   The ego's *leader* is the nearest vehicle physically on the ego's path ahead of it.
//! - [`graph`]: node 0 is the reference DIA, the ego's own front DIA (front boundary: the
//!   leader's rear, else the next stop line, else the path end; rear boundary: the ego's front).
//!   Each active conflict adds the gaps between consecutive vehicles on the other path ordered
//!   by distance to the conflict point, with the path end ahead of the first vehicle and the path
//!   start behind the last one as static boundaries.
//!
//! - [`motion`]: velocities from observed positions (the recordings' `vx, vy` lean on the next
//!   position, so no feature or baseline reads them).
//!
//! Features use only the past (T_H steps up to t); labels use the future.

pub mod batch;
pub mod graph;
pub mod interaction;
pub mod motion;
pub mod routes;

pub use batch::GraphBatch;
pub use graph::{Boundary, DiaNode, InsertionLabel, SemanticGraph, StaticKind};
pub use interaction::{
    ActiveConflict, ConflictVehicle, EgoScene, Leader, SceneBuffers, build_scene, build_scene_with,
};
pub use routes::{RouteMode, Routing, TrackPath};

/// Most nodes of one graph in the padded tensors; larger graphs are truncated (see
/// [`graph::SemanticGraph::from_scene`]).
pub const MAX_NODES: usize = 16;
/// Features per node per step: `d_f, d_r, l, v_f, v_r, heading_f, heading_r, static_f,
/// static_r` (see [`graph`]).
pub const NODE_FEATURES: usize = 9;
/// Index of `v_r`, the rear boundary's speed along its path, among the node features (what the
/// SGN's goal prior reads, `SgnConfig::goal_from_speed`).
pub const REAR_SPEED: usize = 4;
/// The continuous features (the first ones); the relative features subtract the reference
/// DIA's from these and copy the two static flags.
pub const CONTINUOUS_FEATURES: usize = 7;
/// Goal horizon: travelled distance over the next 3 s (30 steps).
pub const GOAL_STEPS: usize = 30;
/// The goal horizon in seconds.
pub const GOAL_HORIZON_S: f32 = GOAL_STEPS as f32 * hatn_types::DT_S;

/// Tunables of interaction and graph extraction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneConfig {
    /// A conflict (for the ego) or a vehicle (on the other path) is near enough within this
    /// distance of the conflict point...
    pub near_m: f64,
    /// ...or when it reaches it within this many seconds at its current speed.
    pub near_s: f64,
    /// A conflict the ego passed by at most this much is still active (its insertion is fresh).
    pub ego_passed_m: f64,
    /// Vehicles that passed the conflict point by at most this much still bound a DIA.
    pub other_passed_m: f64,
    /// A vehicle is on the ego's path (a leader candidate) within this lateral offset.
    pub lane_half_width_m: f64,
    /// ...and this heading difference to the path (radians).
    pub lane_heading_rad: f64,
    /// Conflicts closer than this along the ego path, in one lane, are merged into one.
    pub merge_conflicts_m: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            near_m: 50.0,
            near_s: 6.0,
            ego_passed_m: 5.0,
            other_passed_m: 10.0,
            lane_half_width_m: 1.8,
            lane_heading_rad: 45f64.to_radians(),
            merge_conflicts_m: 3.0,
        }
    }
}
