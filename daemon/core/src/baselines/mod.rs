//! Baselines scored beside the learned model on the same samples: constant velocity (CV),
//! IDM along the reference path, FSM-D and FSM-T (the paper's Table 2 rule-based methods), and
//! two linear models fitted by ridge regression, `ridge` (map-free) and `ridge_path` (Frenet).
//! `hatn eval` scores the served kinematic predictor, `path_cv`, beside them through the
//! engine's own [`crate::kinematics::path_follow`].
//!
//! Every predictor returns [`Trajectory`]: the T_F future positions (map frame, metres) at
//! t + 0.1 s, ..., t + 3 s.

pub mod cv;
pub mod idm;
pub mod ridge;

pub use cv::{constant_velocity, constant_velocity_observed};
pub use idm::{FsmRule, IdmParams, fsm, idm};
pub use ridge::{RidgeFit, RidgeModels, RidgePath, RidgePathModels, RidgePlain};

pub use crate::Trajectory;
