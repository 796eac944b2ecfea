//! Velocities from observed positions only.
//!
//! The INTERACTION `vx, vy` columns are not what an online tracker knows at time t: the
//! recorded velocity at frame t follows the *forward* difference (`x[t+1] - x[t]`) / dt more
//! closely than the backward one, so it carries part of the next position. Every feature and baseline here uses
//! the backward difference of positions instead (for a track's first point, the difference to
//! its second point, which is still no later than any window's current time).

use glam::DVec2;

use crate::data::{Track, TrackPoint};

/// Velocity at observation `index` of `track` from positions up to `index` (see the module
/// docs); the recorded velocity for a single-point track.
pub fn velocity(track: &Track, index: usize) -> DVec2 {
    velocity_in(&track.points, index)
}

/// [`velocity`] on a slice of consecutive observations.
pub fn velocity_in(points: &[TrackPoint], index: usize) -> DVec2 {
    let dt = hatn_types::DT_S_F64;
    match (index.checked_sub(1), points.get(index)) {
        (Some(prev), Some(p)) => (p.pos - points[prev].pos) / dt,
        (None, Some(p)) => points.get(1).map_or(p.vel, |q| (q.pos - p.pos) / dt),
        (_, None) => DVec2::ZERO,
    }
}
