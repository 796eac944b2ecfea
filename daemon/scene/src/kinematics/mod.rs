//! Kinematic predictors shared by everything above them: constant velocity, and constant speed
//! along the paths route inference finds ([`path_follow`]). The engine serves them, the
//! baselines and `eval` score them, and the learned model's modes are planned with them; they
//! depend on nothing above `scene`.

pub mod path_follow;

use glam::DVec2;

/// The positions at `t + DT, ..., t + T_F DT` from `pos` at constant `vel`: the one
/// constant-velocity extrapolation, served by the engine's `ConstantVelocity` and scored by
/// `hatn eval` (`baselines::cv`), so the two cannot drift apart.
pub fn cv_trajectory(pos: DVec2, vel: DVec2) -> crate::Trajectory {
    let dt = hatn_types::DT_S_F64;
    std::array::from_fn(|k| pos + vel * ((k + 1) as f64 * dt))
}
