//! Constant velocity in Cartesian coordinates, on recorded tracks. The extrapolation itself is
//! the engine's ([`cv_trajectory`]), so what `hatn eval` scores is what hatnd serves.

use super::Trajectory;
use crate::data::{Track, TrackPoint};
use crate::kinematics::cv_trajectory;
use crate::scene::motion::velocity;

/// From observation `current` of `track`, at its velocity from observed positions
/// ([`crate::scene::motion`]); what `hatn eval` scores.
pub fn constant_velocity_observed(track: &Track, current: usize) -> Trajectory {
    cv_trajectory(track.points[current].pos, velocity(track, current))
}

/// From one observation at its recorded velocity (for recordings, `vx, vy` lean on the next
/// position: see [`crate::scene::motion`]; prefer [`constant_velocity_observed`]).
pub fn constant_velocity(now: &TrackPoint) -> Trajectory {
    cv_trajectory(now.pos, now.vel)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    #[test]
    fn extrapolates_the_last_displacement() {
        let point = |f: i64, x: f64| TrackPoint {
            frame: f,
            timestamp_ms: f * 100,
            pos: DVec2::new(x, 2.0),
            // A recorded velocity that disagrees with the positions must not be used.
            vel: DVec2::new(100.0, 0.0),
            yaw: 0.0,
        };
        let track = Track {
            id: 1,
            kind: hatn_types::AgentKind::Car,
            length: 4.0,
            width: 2.0,
            points: vec![point(0, 0.0), point(1, 0.3)],
        };
        let t = constant_velocity_observed(&track, 1);
        assert!((t[0] - DVec2::new(0.6, 2.0)).length() < 1e-12);
        assert!((t[29] - DVec2::new(9.3, 2.0)).length() < 1e-12);
    }
}
